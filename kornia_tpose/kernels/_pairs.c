/*
 * kornia_tpose.kernels._pairs: the sums of the texture-consistency loss over pairs of
 * frames, forward and backward, for the CPU (kornia_tpose.kernels.pairs is the wrapper).
 *
 * For pair p = (i, j) of frames with texture A (B, C, T) and texel weights w (B, T):
 *
 *   m_t      = w[i][t] w[j][t]                       (only texels with m_t > 0 count)
 *   x_ct     = g[p][c] A[i][c][t] + h[p][c] - A[j][c][t]   (g = 1, h = 0 without a gain)
 *   num[p]   = sum_{c, t : m_t > 0} m_t rho(x_ct)
 *   den[p]   = sum_{t : m_t > 0} m_t
 *
 * (i != j in every pair, every index in [0, B - 1], C <= MAX_CHANNELS: the wrapper
 * checks; C is checked here too). rho is |x| (penalty 0), x^2 (1) or
 * sqrt(x^2 + eps^2) - eps (2); the backward (out zeroed first) adds
 * G[p] m_t rho'(x_ct) g[p][c] to grad[i][c][t] and subtracts G[p] m_t rho'(x_ct) from
 * grad[j][c][t] (rho' = sign(x), 2 x, x / sqrt(x^2 + eps^2)). Computed in double; the
 * work is cut into slabs of texels, shared out over the caller's OpenMP team (_team.h),
 * each slab over every pair in order: the sums are reduced slab by slab in order and the
 * gradient of a texel is written by one slab only, so the results do not depend on the
 * team. (Out of the co-visibility a texel's value is selected away: a NaN there reaches
 * neither the sums nor the gradient.)
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_team.h"

/* Texels per slab. */
#define SLAB 2048
/* The most channels: each pair's gain and bias per channel are held in arrays of this
 * size on the stack (the wrapper takes the PyTorch expression for more). */
#define MAX_CHANNELS 64

typedef struct {
    Py_ssize_t B, C, T, P;
    int is_double, penalty;
    double eps;
    const char *tex, *w, *gain, *bias; /* gain and bias (P, C) or NULL */
    const int64_t *i, *j;
    double *partial;    /* forward: (slabs, 2, P) sums of each slab */
    const double *grad; /* backward: (P,) upstream gradient of num */
    char *out;          /* backward: (B, C, T) gradient, zeroed */
} PairJob;

static inline double
rho(double x, int penalty, double eps)
{
    if (penalty == 0)
        return fabs(x);
    if (penalty == 1)
        return x * x;
    return sqrt(x * x + eps * eps) - eps;
}

static inline double
rho_prime(double x, int penalty, double eps)
{
    if (penalty == 0)
        return (double)(x > 0.0) - (double)(x < 0.0);
    if (penalty == 1)
        return 2.0 * x;
    return x / sqrt(x * x + eps * eps);
}

/* Pair p's gain and bias per channel (1 and 0 without them), from (P, C) arrays of
 * floats or doubles (size: the element size). */
static inline void
pair_gains(const char *gains, const char *biases, size_t size, Py_ssize_t p, Py_ssize_t C,
           double *g, double *h)
{
    for (Py_ssize_t c = 0; c < C; ++c) {
        const Py_ssize_t k = p * C + c;
        g[c] = !gains ? 1.0 : size == sizeof(double) ? ((const double *)gains)[k]
                                                      : (double)((const float *)gains)[k];
        h[c] = !biases ? 0.0 : size == sizeof(double) ? ((const double *)biases)[k]
                                                       : (double)((const float *)biases)[k];
    }
}

/* The slab loops for one element type (float or double). The texels outside the
 * co-visibility (m <= 0, whatever they hold) are skipped: visibility comes in large
 * connected regions, so the branch is well predicted. Each pair's loop is inlined with
 * the penalty and, for three channels, the channel count as constants (2x faster than
 * testing them per texel, on the EPYC measured). */
#define PAIR_LOOPS(TYPE, NAME)                                                                 \
    /* One pair's sums over a slab (see backward_pair_). */                             \
    static inline __attribute__((always_inline)) void forward_pair_##NAME(               \
        const TYPE *wi, const TYPE *wj, const TYPE *ai, const TYPE *aj, const double *g,   \
        const double *h, Py_ssize_t T, Py_ssize_t t0, Py_ssize_t t1, const int penalty,    \
        const double eps, const Py_ssize_t C, double *num, double *den)                    \
    {                                                                                      \
        double n = 0.0, d = 0.0;                                                           \
        for (Py_ssize_t t = t0; t < t1; ++t) {                                             \
            const double m = (double)wi[t] * (double)wj[t];                                \
            if (!(m > 0.0))                                                                \
                continue;                                                                  \
            double r = 0.0;                                                                \
            for (Py_ssize_t c = 0; c < C; ++c)                                             \
                r += rho(g[c] * (double)ai[c * T + t] + h[c] - (double)aj[c * T + t],      \
                         penalty, eps);                                                    \
            d += m;                                                                        \
            n += m * r;                                                                    \
        }                                                                                  \
        *num = n;                                                                          \
        *den = d;                                                                          \
    }                                                                                      \
                                                                                           \
    static void forward_##NAME(const PairJob *job, Py_ssize_t s)                           \
    {                                                                                      \
        const Py_ssize_t T = job->T, C = job->C, P = job->P;                               \
        const Py_ssize_t t0 = s * SLAB, t1 = t0 + SLAB < T ? t0 + SLAB : T;                \
        const TYPE *tex = (const TYPE *)job->tex, *w = (const TYPE *)job->w;               \
        const double eps = job->eps;                                                       \
        double *num = job->partial + s * 2 * P, *den = num + P;                            \
        for (Py_ssize_t p = 0; p < P; ++p) {                                               \
            const TYPE *wi = w + job->i[p] * T, *wj = w + job->j[p] * T;                   \
            const TYPE *ai = tex + job->i[p] * C * T, *aj = tex + job->j[p] * C * T;       \
            double g[MAX_CHANNELS], h[MAX_CHANNELS]; /* C <= MAX_CHANNELS: checked */ \
            pair_gains(job->gain, job->bias, sizeof(TYPE), p, C, g, h);                    \
            if (C == 3 && job->penalty == 0)                                               \
                forward_pair_##NAME(wi, wj, ai, aj, g, h, T, t0, t1, 0, eps, 3, num + p, den + p); \
            else if (C == 3 && job->penalty == 1)                                          \
                forward_pair_##NAME(wi, wj, ai, aj, g, h, T, t0, t1, 1, eps, 3, num + p, den + p); \
            else if (C == 3)                                                               \
                forward_pair_##NAME(wi, wj, ai, aj, g, h, T, t0, t1, 2, eps, 3, num + p, den + p); \
            else                                                                           \
                forward_pair_##NAME(wi, wj, ai, aj, g, h, T, t0, t1, job->penalty, eps, C, \
                                    num + p, den + p);                                     \
        }                                                                                  \
    }                                                                                      \
                                                                                           \
    /* One pair's rows of a slab; inlined with the penalty and the channel count as     \
     * constants where they are known, so that neither is tested per texel. */           \
    static inline __attribute__((always_inline)) void backward_pair_##NAME(              \
        const TYPE *wi, const TYPE *wj, const TYPE *restrict ai, const TYPE *restrict aj,  \
        TYPE *restrict oi, TYPE *restrict oj, const double *g, const double *h, double G,  \
        Py_ssize_t T, Py_ssize_t t0, Py_ssize_t t1, const int penalty, const double eps,   \
        const Py_ssize_t C)                                                                \
    {                                                                                      \
        for (Py_ssize_t t = t0; t < t1; ++t) {                                             \
            const double m = (double)wi[t] * (double)wj[t];                                \
            if (!(m > 0.0))                                                                \
                continue;                                                                  \
            const double gm = G * m;                                                       \
            for (Py_ssize_t c = 0; c < C; ++c) {                                           \
                const double x = g[c] * (double)ai[c * T + t] + h[c] - (double)aj[c * T + t]; \
                const double v = gm * rho_prime(x, penalty, eps);                          \
                oi[c * T + t] += (TYPE)(v * g[c]);                                         \
                oj[c * T + t] -= (TYPE)v;                                                  \
            }                                                                              \
        }                                                                                  \
    }                                                                                      \
                                                                                           \
    static void backward_##NAME(const PairJob *job, Py_ssize_t s)                          \
    {                                                                                      \
        const Py_ssize_t T = job->T, C = job->C, P = job->P;                               \
        const Py_ssize_t t0 = s * SLAB, t1 = t0 + SLAB < T ? t0 + SLAB : T;                \
        const TYPE *tex = (const TYPE *)job->tex, *w = (const TYPE *)job->w;               \
        const double eps = job->eps;                                                       \
        TYPE *out = (TYPE *)job->out;                                                      \
        for (Py_ssize_t k = 0; k < job->B * C; ++k) /* the slab's share of out, zeroed */ \
            memset(out + k * T + t0, 0, (size_t)(t1 - t0) * sizeof(TYPE));                \
        for (Py_ssize_t p = 0; p < P; ++p) {                                               \
            const double G = job->grad[p];                                                 \
            if (G == 0.0)                                                                  \
                continue;                                                                  \
            const TYPE *wi = w + job->i[p] * T, *wj = w + job->j[p] * T;                   \
            const TYPE *ai = tex + job->i[p] * C * T, *aj = tex + job->j[p] * C * T;       \
            TYPE *oi = out + job->i[p] * C * T; /* i != j: the caller checked */           \
            TYPE *oj = out + job->j[p] * C * T;                                            \
            double g[MAX_CHANNELS], h[MAX_CHANNELS]; /* C <= MAX_CHANNELS: checked */ \
            pair_gains(job->gain, job->bias, sizeof(TYPE), p, C, g, h);                    \
            if (C == 3 && job->penalty == 0)                                               \
                backward_pair_##NAME(wi, wj, ai, aj, oi, oj, g, h, G, T, t0, t1, 0, eps, 3); \
            else if (C == 3 && job->penalty == 1)                                          \
                backward_pair_##NAME(wi, wj, ai, aj, oi, oj, g, h, G, T, t0, t1, 1, eps, 3); \
            else if (C == 3)                                                               \
                backward_pair_##NAME(wi, wj, ai, aj, oi, oj, g, h, G, T, t0, t1, 2, eps, 3); \
            else                                                                           \
                backward_pair_##NAME(wi, wj, ai, aj, oi, oj, g, h, G, T, t0, t1,           \
                                     job->penalty, eps, C);                                \
        }                                                                                  \
    }

PAIR_LOOPS(float, f32)
PAIR_LOOPS(double, f64)

static void
forward_slab(void *data, Py_ssize_t s)
{
    const PairJob *job = (const PairJob *)data;
    if (job->is_double)
        forward_f64(job, s);
    else
        forward_f32(job, s);
}

static void
backward_slab(void *data, Py_ssize_t s)
{
    const PairJob *job = (const PairJob *)data;
    if (job->is_double)
        backward_f64(job, s);
    else
        backward_f32(job, s);
}

/* The arguments both calls share; the caller checked them (kornia_tpose/kernels/pairs.py). */
static int
fill(PairJob *job, unsigned long long tex, unsigned long long w, unsigned long long gain,
     unsigned long long bias, unsigned long long i, unsigned long long j)
{
    if (job->B < 0 || job->C < 0 || job->T < 0 || job->P < 0 || job->penalty < 0 ||
        job->penalty > 2 || job->C > MAX_CHANNELS) {
        PyErr_Format(PyExc_ValueError,
                     "pairs: expected B, C, T, P >= 0, C <= %d and a penalty 0-2, got %zd, %zd, "
                     "%zd, %zd, %d",
                     MAX_CHANNELS, job->B, job->C, job->T, job->P, job->penalty);
        return 0;
    }
    job->tex = (const char *)(uintptr_t)tex;
    job->w = (const char *)(uintptr_t)w;
    job->gain = (const char *)(uintptr_t)gain;
    job->bias = (const char *)(uintptr_t)bias;
    job->i = (const int64_t *)(uintptr_t)i;
    job->j = (const int64_t *)(uintptr_t)j;
    return 1;
}

#define COMMON_FORMAT "nnnnKKKKKKiid"

static PyObject *
py_forward(PyObject *self, PyObject *args)
{
    (void)self;
    PairJob job = {0};
    unsigned long long tex, w, gain, bias, i, j, out, team = 0;
    int threads = 1;
    if (!PyArg_ParseTuple(args, COMMON_FORMAT "K|Ki", &job.B, &job.C, &job.T, &job.P, &tex, &w,
                          &gain, &bias, &i, &j, &job.is_double, &job.penalty, &job.eps, &out,
                          &team, &threads) ||
        !fill(&job, tex, w, gain, bias, i, j))
        return NULL;
    const Py_ssize_t slabs = (job.T + SLAB - 1) / SLAB;
    job.partial = (double *)calloc((size_t)(slabs > 0 ? slabs : 1) * 2 * (size_t)(job.P + 1),
                                   sizeof(double));
    if (!job.partial)
        return PyErr_NoMemory();
    double *sums = (double *)(uintptr_t)out; /* (P, 2): numerators, denominators */
    Py_BEGIN_ALLOW_THREADS
    run_on_team(forward_slab, &job, slabs, team, threads);
    for (Py_ssize_t p = 0; p < job.P; ++p) {
        double n = 0.0, d = 0.0;
        for (Py_ssize_t k = 0; k < slabs; ++k) {
            n += job.partial[k * 2 * job.P + p];
            d += job.partial[k * 2 * job.P + job.P + p];
        }
        sums[2 * p] = n;
        sums[2 * p + 1] = d;
    }
    Py_END_ALLOW_THREADS
    free(job.partial);
    Py_RETURN_NONE;
}

static PyObject *
py_backward(PyObject *self, PyObject *args)
{
    (void)self;
    PairJob job = {0};
    unsigned long long tex, w, gain, bias, i, j, grad, out, team = 0;
    int threads = 1;
    if (!PyArg_ParseTuple(args, COMMON_FORMAT "KK|Ki", &job.B, &job.C, &job.T, &job.P, &tex, &w,
                          &gain, &bias, &i, &j, &job.is_double, &job.penalty, &job.eps, &grad,
                          &out, &team, &threads) ||
        !fill(&job, tex, w, gain, bias, i, j))
        return NULL;
    job.grad = (const double *)(uintptr_t)grad;
    job.out = (char *)(uintptr_t)out;
    Py_BEGIN_ALLOW_THREADS
    run_on_team(backward_slab, &job, (job.T + SLAB - 1) / SLAB, team, threads);
    Py_END_ALLOW_THREADS
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"forward", py_forward, METH_VARARGS,
     "forward(B, C, T, P, tex, w, gain, bias, i, j, is_double, penalty, eps, out[, team, "
     "threads]): raw pointers: tex (B, C, T) and w (B, T) of one dtype (float64 when "
     "is_double, else float32), gain and bias (P, C) of that dtype or 0, i and j (P,) int64; "
     "writes out (P, 2) float64, each pair's numerator and denominator."},
    {"backward", py_backward, METH_VARARGS,
     "backward(B, C, T, P, tex, w, gain, bias, i, j, is_double, penalty, eps, grad, out[, "
     "team, threads]): writes the gradient of sum_p grad[p] num[p] (grad (P,) float64) "
     "into out (B, C, T), of the texture's dtype (its contents are overwritten)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_pairs", "Sums of the texture-consistency loss over pairs of frames.",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC
PyInit__pairs(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m && PyModule_AddIntConstant(m, "MAX_CHANNELS", MAX_CHANNELS) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
