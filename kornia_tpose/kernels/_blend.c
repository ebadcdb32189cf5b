/*
 * kornia_tpose.kernels._blend: the blend-shape product out = a @ matrix for a batch a (B, K)
 * and a constant matrix (K, M) kept in panels, float32, AVX2 + FMA (x86-64, chosen at run
 * time by __builtin_cpu_supports); other CPUs use the PyTorch path.
 *
 * The Python wrapper (kornia_tpose/kernels/_packed.py) checks every argument (dtype, device,
 * shapes, contiguity, the panels' size) before passing raw pointers here; this file trusts
 * them.
 *
 * Layout of the panels (pack): the matrix's columns in panels of PANEL = 16, each panel the
 * K x 16 block of its columns, row after row (the last panel zero-padded):
 *
 *   panels[(p K + k) 16 + c] = matrix[k][16 p + c]    (0 where 16 p + c >= M)
 *
 * so that the 16 columns a register block needs at row k are two contiguous 8-lane loads,
 * and a panel (K 16 floats: 14 KB for SMPL's K = 218) stays in the L1 cache while every
 * row block of the batch goes past it. The batch is copied into slivers of ROWS = 6 rows,
 * column after column (sliver[k ROWS + r] = a[r0 + r][k], zero-padded), so that the six
 * broadcasts of a step are adjacent. A register block is 6 rows x 16 columns: twelve 8-lane
 * accumulators, two panel loads and six broadcasts per k. Each output entry is the sum over
 * k = 0 .. K - 1 in order, one FMA per term, on one thread: the values do not depend on the
 * number of threads.
 *
 * The work (row blocks of at most ROW_BLOCK rows x groups of GROUP panels) is shared out over
 * the caller's OpenMP team (_team.h).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#include "_cpu.h"
#include "_team.h"

#define PANEL 16
#define ROWS 6
#define ROW_BLOCK (16 * ROWS) /* rows whose slivers (ROW_BLOCK K floats) stay in the L2 */
#define GROUP 4               /* panels per work item */

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define HAVE_X86_KERNELS 1
#include <immintrin.h>

/* out[r][0:cols] = sum_k sliver[k][r] panel[k][0:cols] for r < rows (rows, a constant
 * after inlining, selects the accumulators: the compiler keeps all twelve in registers). */
static inline __attribute__((always_inline, target("avx2,fma"))) void
block(const int rows, Py_ssize_t K, const float *sliver, const float *panel, float *out,
      Py_ssize_t ldo, int cols)
{
    const __m256 z = _mm256_setzero_ps();
    __m256 c00 = z, c01 = z, c10 = z, c11 = z, c20 = z, c21 = z;
    __m256 c30 = z, c31 = z, c40 = z, c41 = z, c50 = z, c51 = z;
    for (Py_ssize_t k = 0; k < K; ++k) {
        const __m256 b0 = _mm256_loadu_ps(panel + k * PANEL);
        const __m256 b1 = _mm256_loadu_ps(panel + k * PANEL + 8);
        const float *ak = sliver + k * ROWS;
        __m256 av;
#define STEP(r)                                                                            \
    if (rows > r) {                                                                        \
        av = _mm256_broadcast_ss(ak + r);                                                  \
        c##r##0 = _mm256_fmadd_ps(av, b0, c##r##0);                                        \
        c##r##1 = _mm256_fmadd_ps(av, b1, c##r##1);                                        \
    }
        STEP(0) STEP(1) STEP(2) STEP(3) STEP(4) STEP(5)
#undef STEP
    }
    if (cols == PANEL) {
#define PUT(r)                                                                             \
    if (rows > r) {                                                                        \
        _mm256_storeu_ps(out + r * ldo, c##r##0);                                          \
        _mm256_storeu_ps(out + r * ldo + 8, c##r##1);                                      \
    }
        PUT(0) PUT(1) PUT(2) PUT(3) PUT(4) PUT(5)
#undef PUT
    } else { /* the last panel of a row: only its cols < 16 real columns are written */
        float rest[ROWS][PANEL] __attribute__((aligned(32)));
#define PUT(r)                                                                             \
    _mm256_store_ps(rest[r], c##r##0);                                                     \
    _mm256_store_ps(rest[r] + 8, c##r##1);
        PUT(0) PUT(1) PUT(2) PUT(3) PUT(4) PUT(5)
#undef PUT
        for (int r = 0; r < rows; ++r)
            memcpy(out + r * ldo, rest[r], (size_t)cols * sizeof(float));
    }
}

__attribute__((target("avx2,fma"))) static void
block_any(int rows, Py_ssize_t K, const float *sliver, const float *panel, float *out,
          Py_ssize_t ldo, int cols)
{
    switch (rows) {
    case 6: block(6, K, sliver, panel, out, ldo, cols); break;
    case 5: block(5, K, sliver, panel, out, ldo, cols); break;
    case 4: block(4, K, sliver, panel, out, ldo, cols); break;
    case 3: block(3, K, sliver, panel, out, ldo, cols); break;
    case 2: block(2, K, sliver, panel, out, ldo, cols); break;
    default: block(1, K, sliver, panel, out, ldo, cols); break;
    }
}

/* The same entries for a sliver of rows < 4 rows over np consecutive full panels at once
 * (rows np <= 6, panels K 16 floats apart): with one panel such a block has only 2 rows
 * independent FMA chains, too few to hide the FMA latency (at one row the product ran at
 * half the plain product's speed); np panels give 2 rows np. Each entry is still the sum
 * over k in order, one FMA per term: the values are block()'s. */
static inline __attribute__((always_inline, target("avx2,fma"))) void
block_narrow(const int rows, const int np, Py_ssize_t K, const float *sliver,
             const float *panel, Py_ssize_t stride, float *out, Py_ssize_t ldo)
{
    const __m256 z = _mm256_setzero_ps();
#define DECLARE(r) __m256 c##r##00 = z, c##r##01 = z, c##r##10 = z, c##r##11 = z, \
                          c##r##20 = z, c##r##21 = z, c##r##30 = z, c##r##31 = z;
    DECLARE(0) DECLARE(1) DECLARE(2)
#undef DECLARE
    for (Py_ssize_t k = 0; k < K; ++k) {
        const float *ak = sliver + k * ROWS;
        __m256 b00 = z, b01 = z, b10 = z, b11 = z, b20 = z, b21 = z, b30 = z, b31 = z;
#define LOAD(q)                                                                            \
    if (np > q) {                                                                          \
        b##q##0 = _mm256_loadu_ps(panel + q * stride + k * PANEL);                         \
        b##q##1 = _mm256_loadu_ps(panel + q * stride + k * PANEL + 8);                     \
    }
        LOAD(0) LOAD(1) LOAD(2) LOAD(3)
#undef LOAD
#define FMA(r, q)                                                                          \
    if (np > q) {                                                                          \
        c##r##q##0 = _mm256_fmadd_ps(av, b##q##0, c##r##q##0);                             \
        c##r##q##1 = _mm256_fmadd_ps(av, b##q##1, c##r##q##1);                             \
    }
#define ROW(r)                                                                             \
    if (rows > r) {                                                                        \
        const __m256 av = _mm256_broadcast_ss(ak + r);                                     \
        FMA(r, 0) FMA(r, 1) FMA(r, 2) FMA(r, 3)                                            \
    }
        ROW(0) ROW(1) ROW(2)
#undef ROW
#undef FMA
    }
#define PUT(r, q)                                                                          \
    if (rows > r && np > q) {                                                              \
        _mm256_storeu_ps(out + r * ldo + q * PANEL, c##r##q##0);                           \
        _mm256_storeu_ps(out + r * ldo + q * PANEL + 8, c##r##q##1);                       \
    }
    PUT(0, 0) PUT(0, 1) PUT(0, 2) PUT(0, 3)
    PUT(1, 0) PUT(1, 1) PUT(1, 2) PUT(1, 3)
    PUT(2, 0) PUT(2, 1) PUT(2, 2) PUT(2, 3)
#undef PUT
}

/* The panels a narrow sliver of `rows` rows takes at once (rows np chains of two). */
#define NARROW_PANELS(rows) ((rows) == 1 ? 4 : 2)

__attribute__((target("avx2,fma"))) static void
block_narrow_any(int rows, Py_ssize_t K, const float *sliver, const float *panel,
                 Py_ssize_t stride, float *out, Py_ssize_t ldo)
{
    switch (rows) {
    case 3: block_narrow(3, 2, K, sliver, panel, stride, out, ldo); break;
    case 2: block_narrow(2, 2, K, sliver, panel, stride, out, ldo); break;
    default: block_narrow(1, 4, K, sliver, panel, stride, out, ldo); break;
    }
}
#else
#define HAVE_X86_KERNELS 0
#endif

typedef struct {
    Py_ssize_t B, K, M, panels, groups;
    const float *slivers, *packed;
    float *out;
} ProductJob;

static void
product_item(void *data, Py_ssize_t item)
{
#if HAVE_X86_KERNELS
    const ProductJob *job = (const ProductJob *)data;
    Py_ssize_t r_begin = (item / job->groups) * ROW_BLOCK;
    Py_ssize_t r_end = r_begin + ROW_BLOCK < job->B ? r_begin + ROW_BLOCK : job->B;
    Py_ssize_t p_begin = (item % job->groups) * GROUP;
    Py_ssize_t p_end = p_begin + GROUP < job->panels ? p_begin + GROUP : job->panels;
    Py_ssize_t stride = job->K * PANEL;
    /* the row block's last sliver, when it has fewer than 4 rows, goes by block_narrow */
    Py_ssize_t tail = (r_end - r_begin) % ROWS;
    Py_ssize_t r_full = tail > 0 && tail < 4 ? r_end - tail : r_end;
    for (Py_ssize_t p = p_begin; p < p_end; ++p) {
        Py_ssize_t c0 = p * PANEL;
        int cols = (int)(job->M - c0 < PANEL ? job->M - c0 : PANEL);
        const float *panel = job->packed + p * stride;
        for (Py_ssize_t r0 = r_begin; r0 < r_full; r0 += ROWS) {
            int rows = (int)(r_full - r0 < ROWS ? r_full - r0 : ROWS);
            block_any(rows, job->K, job->slivers + r0 * job->K, panel,
                      job->out + r0 * job->M + c0, job->M, cols);
        }
    }
    if (r_full < r_end) {
        int rows = (int)(r_end - r_full), np = NARROW_PANELS(rows);
        const float *sliver = job->slivers + r_full * job->K;
        Py_ssize_t p = p_begin;
        for (; p + np <= p_end && (p + np) * PANEL <= job->M; p += np)
            block_narrow_any(rows, job->K, sliver, job->packed + p * stride, stride,
                             job->out + r_full * job->M + p * PANEL, job->M);
        for (; p < p_end; ++p) {
            Py_ssize_t c0 = p * PANEL;
            int cols = (int)(job->M - c0 < PANEL ? job->M - c0 : PANEL);
            block_any(rows, job->K, sliver, job->packed + p * stride,
                      job->out + r_full * job->M + c0, job->M, cols);
        }
    }
#else
    (void)data;
    (void)item;
#endif
}

static PyObject *
py_available(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    return PyBool_FromLong(cpu_has_avx2_fma());
}

static PyObject *
py_avx512f(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    return PyBool_FromLong(cpu_has_avx512f());
}

static PyObject *
py_pack(PyObject *self, PyObject *args)
{
    (void)self;
    Py_ssize_t K, M;
    unsigned long long src, dst;
    if (!PyArg_ParseTuple(args, "nnKK", &K, &M, &src, &dst))
        return NULL;
    if (K < 0 || M < 0) {
        PyErr_Format(PyExc_ValueError, "pack: expected K >= 0 and M >= 0, got %zd, %zd", K, M);
        return NULL;
    }
    const float *matrix = (const float *)(uintptr_t)src;
    float *panels = (float *)(uintptr_t)dst;
    Py_ssize_t P = (M + PANEL - 1) / PANEL;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t p = 0; p < P; ++p) {
        Py_ssize_t c0 = p * PANEL, cols = M - c0 < PANEL ? M - c0 : PANEL;
        for (Py_ssize_t k = 0; k < K; ++k) {
            float *row = panels + (p * K + k) * PANEL;
            memcpy(row, matrix + k * M + c0, (size_t)cols * sizeof(float));
            for (Py_ssize_t c = cols; c < PANEL; ++c)
                row[c] = 0.0f;
        }
    }
    Py_END_ALLOW_THREADS
    Py_RETURN_NONE;
}

static PyObject *
py_product(PyObject *self, PyObject *args)
{
    (void)self;
    Py_ssize_t B, K, M;
    unsigned long long a_ptr, packed_ptr, out_ptr, scratch_ptr, team = 0;
    int threads = 1;
    if (!PyArg_ParseTuple(args, "nnnKKKK|Ki", &B, &K, &M, &a_ptr, &packed_ptr, &out_ptr,
                          &scratch_ptr, &team, &threads))
        return NULL;
    if (!cpu_has_avx2_fma()) {
        PyErr_SetString(PyExc_RuntimeError, "product: this CPU lacks AVX2 + FMA");
        return NULL;
    }
    if (B < 0 || K < 0 || M < 0) {
        PyErr_Format(PyExc_ValueError,
                     "product: expected B >= 0, K >= 0 and M >= 0, got %zd, %zd, %zd", B, K, M);
        return NULL;
    }
    const float *a = (const float *)(uintptr_t)a_ptr;
    float *slivers = (float *)(uintptr_t)scratch_ptr;
    Py_ssize_t panels = (M + PANEL - 1) / PANEL;
    Py_ssize_t groups = (panels + GROUP - 1) / GROUP;
    Py_ssize_t row_blocks = (B + ROW_BLOCK - 1) / ROW_BLOCK;
    ProductJob job = {B, K, M, panels, groups, slivers, (const float *)(uintptr_t)packed_ptr,
                      (float *)(uintptr_t)out_ptr};
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r0 = 0; r0 < B; r0 += ROWS) { /* the slivers (ceil(B / 6) 6 K floats) */
        Py_ssize_t rows = B - r0 < ROWS ? B - r0 : ROWS;
        float *sliver = slivers + r0 * K;
        for (Py_ssize_t k = 0; k < K; ++k)
            for (Py_ssize_t r = 0; r < ROWS; ++r)
                sliver[k * ROWS + r] = r < rows ? a[(r0 + r) * K + k] : 0.0f;
    }
    run_on_team(product_item, &job, row_blocks * groups, team, threads);
    Py_END_ALLOW_THREADS
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"available", py_available, METH_NOARGS, "Whether this CPU runs the kernel (AVX2 + FMA)."},
    {"avx512f", py_avx512f, METH_NOARGS, "Whether this CPU has AVX-512F."},
    {"pack", py_pack, METH_VARARGS,
     "pack(K, M, matrix, panels): raw pointers; writes the panels (ceil(M / 16) K 16 floats) "
     "of the float32 (K, M) matrix."},
    {"product", py_product, METH_VARARGS,
     "product(B, K, M, a, panels, out, scratch[, team, threads]): raw pointers; out (B, M) = "
     "a (B, K) @ the packed matrix; scratch holds ceil(B / 6) 6 K floats; team the address of "
     "GOMP_parallel (0: none) to share the work out over threads threads."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_blend", "The blend-shape product with a packed matrix (AVX2 + FMA).",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC
PyInit__blend(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddIntConstant(m, "PANEL", PANEL) < 0 ||
        PyModule_AddIntConstant(m, "ROWS", ROWS) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
