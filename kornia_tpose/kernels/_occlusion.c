/*
 * kornia_tpose.kernels._occlusion: per-texel occlusion by ray casting in screen space, the
 * CPU kernel behind kornia_tpose.texture.texel_occlusion.
 *
 * Texel m of view b, at screen position (u, v) and depth z, is occluded when a face of the
 * view's mesh covers (u, v) (its three barycentric weights, from signed areas, all >= 0;
 * faces of zero area, with a non-finite corner or, for a perspective camera, a corner at
 * depth <= 0 cover nothing) and the face's depth there (the weights' combination of its
 * corners' depths; of their inverses for a perspective camera) is below z - tol[b].
 * Only the texels with query[b][m] set are looked at; out[b][m] is 1 for those occluded.
 *
 * Everything is computed in double with the operations of the loop reference
 * (kornia_tpose.texture.visibility.texel_occlusion_naive), in its order, and compiled
 * without contraction into FMAs: the result is that loop's, bit for bit. Finding the
 * faces that may cover a texel: per view, the queried texels are sorted into a uniform
 * grid over their bounding box (two cells per texel); each face tests the texels of the
 * cells its screen bounding box (widened far beyond rounding) overlaps. The views are
 * shared out over the caller's OpenMP team (_team.h).
 *
 * The Python wrapper (kornia_tpose/kernels/occlusion.py) checks every argument (dtype,
 * device, shapes, contiguity, face indices) before passing raw pointers here.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#include "_team.h"

/* Grid cells per queried texel (fewer cells: more texels visited per face; more: more
 * cell rows per face), and the most along one axis. */
#define CELLS_PER_TEXEL 2.0
#define MAX_CELLS_PER_AXIS 2048

typedef struct {
    Py_ssize_t B, M, N, F;
    int is_double, perspective;
    const char *texels, *verts, *tol; /* (B, M, 3), (B, N, 3), (B,): float or double */
    const int64_t *faces;             /* (F, 3) */
    const uint8_t *query;             /* (B, M) */
    uint8_t *out;                     /* (B, M) */
    int failed;                       /* set when a view's scratch memory was refused */
} OcclusionJob;

static inline double
value(const char *data, Py_ssize_t i, int is_double)
{
    return is_double ? ((const double *)data)[i] : (double)((const float *)data)[i];
}

static inline double
min3(double a, double b, double c)
{
    double m = a < b ? a : b;
    return m < c ? m : c;
}

static inline double
max3(double a, double b, double c)
{
    double m = a > b ? a : b;
    return m > c ? m : c;
}

/* Whether num / area (area finite and nonzero, num finite) is below zero for sure: of
 * the opposite sign and of a magnitude above 1e-300, so never rounded to -0 (which the
 * reference, testing the quotient, counts as >= 0). Without branches. */
static inline int
surely_negative(double num, double area)
{
    return ((num < 0.0) != (area < 0.0)) & (fabs(num) > fabs(area) * 1e-300);
}

/* The grid cell of coordinate x (clamped to the grid: monotone in x). Truncation is the
 * floor for the positive values converted (and no call into libm). */
static inline Py_ssize_t
cell_of(double x, double lo, double inv, Py_ssize_t cells)
{
    double c = (x - lo) * inv;
    if (!(c > 0.0)) /* also NaN */
        return 0;
    if (c >= (double)(cells - 1))
        return cells - 1;
    return (Py_ssize_t)c;
}

static void
occlude_view(void *data, Py_ssize_t b)
{
    OcclusionJob *job = (OcclusionJob *)data;
    const Py_ssize_t M = job->M, F = job->F;
    const int dbl = job->is_double;
    const uint8_t *query = job->query + b * M;
    uint8_t *out = job->out + b * M;
    const Py_ssize_t t0 = b * M * 3, v0 = b * job->N * 3;

    Py_ssize_t P = 0;
    double umin = INFINITY, umax = -INFINITY, vmin = INFINITY, vmax = -INFINITY;
    for (Py_ssize_t m = 0; m < M; ++m) {
        if (!query[m])
            continue;
        double u = value(job->texels, t0 + 3 * m, dbl), v = value(job->texels, t0 + 3 * m + 1, dbl);
        umin = u < umin ? u : umin;
        umax = u > umax ? u : umax;
        vmin = v < vmin ? v : vmin;
        vmax = v > vmax ? v : vmax;
        ++P;
    }
    if (P == 0 || F == 0)
        return;

    /* A grid of about CELLS_PER_TEXEL * P cells over the texels' bounding box. */
    double width = umax - umin, height = vmax - vmin;
    double side = sqrt((width > 0 ? width : 1.0) * (height > 0 ? height : 1.0) / (CELLS_PER_TEXEL * (double)P));
    Py_ssize_t nu = width > 0 ? (Py_ssize_t)fmin(width / side + 1.0, MAX_CELLS_PER_AXIS) : 1;
    Py_ssize_t nv = height > 0 ? (Py_ssize_t)fmin(height / side + 1.0, MAX_CELLS_PER_AXIS) : 1;
    double inv_u = width > 0 ? (double)nu / width : 0.0;
    double inv_v = height > 0 ? (double)nv / height : 0.0;
    Py_ssize_t cells = nu * nv;

    Py_ssize_t *start = (Py_ssize_t *)calloc((size_t)cells + 1, sizeof(Py_ssize_t));
    Py_ssize_t *ids = (Py_ssize_t *)malloc((size_t)P * sizeof(Py_ssize_t));
    double *pts = (double *)malloc((size_t)P * 3 * sizeof(double)); /* u, v, z - tol */
    uint8_t *hidden = (uint8_t *)calloc((size_t)P, 1);
    Py_ssize_t *cell = (Py_ssize_t *)malloc((size_t)P * sizeof(Py_ssize_t));
    if (!start || !ids || !pts || !hidden || !cell) {
        __atomic_store_n(&job->failed, 1, __ATOMIC_RELAXED);
        goto done;
    }
    /* Counting sort of the texels by cell. */
    Py_ssize_t k = 0;
    for (Py_ssize_t m = 0; m < M; ++m) {
        if (!query[m])
            continue;
        double u = value(job->texels, t0 + 3 * m, dbl), v = value(job->texels, t0 + 3 * m + 1, dbl);
        cell[k] = cell_of(v, vmin, inv_v, nv) * nu + cell_of(u, umin, inv_u, nu);
        ++start[cell[k] + 1];
        ++k;
    }
    for (Py_ssize_t c = 0; c < cells; ++c)
        start[c + 1] += start[c];
    {
        Py_ssize_t *fill = (Py_ssize_t *)malloc((size_t)cells * sizeof(Py_ssize_t));
        if (!fill) {
            __atomic_store_n(&job->failed, 1, __ATOMIC_RELAXED);
            goto done;
        }
        for (Py_ssize_t c = 0; c < cells; ++c)
            fill[c] = start[c];
        const double tol = value(job->tol, b, dbl);
        k = 0;
        for (Py_ssize_t m = 0; m < M; ++m) {
            if (!query[m])
                continue;
            Py_ssize_t at = fill[cell[k++]]++;
            ids[at] = m;
            pts[3 * at] = value(job->texels, t0 + 3 * m, dbl);
            pts[3 * at + 1] = value(job->texels, t0 + 3 * m + 1, dbl);
            pts[3 * at + 2] = value(job->texels, t0 + 3 * m + 2, dbl) - tol;
        }
        free(fill);
    }

    for (Py_ssize_t f = 0; f < F; ++f) {
        const int64_t *corner = job->faces + 3 * f;
        const Py_ssize_t ia = v0 + 3 * corner[0], ib = v0 + 3 * corner[1], ic = v0 + 3 * corner[2];
        const double ax = value(job->verts, ia, dbl), ay = value(job->verts, ia + 1, dbl),
                     az = value(job->verts, ia + 2, dbl);
        const double bx = value(job->verts, ib, dbl), by = value(job->verts, ib + 1, dbl),
                     bz = value(job->verts, ib + 2, dbl);
        const double cx = value(job->verts, ic, dbl), cy = value(job->verts, ic + 1, dbl),
                     cz = value(job->verts, ic + 2, dbl);
        if (!(isfinite(ax) && isfinite(ay) && isfinite(az) && isfinite(bx) && isfinite(by) &&
              isfinite(bz) && isfinite(cx) && isfinite(cy) && isfinite(cz)))
            continue;
        const double area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
        if (area == 0.0)
            continue;
        if (job->perspective && !(az > 0.0 && bz > 0.0 && cz > 0.0))
            continue;
        /* The bounding box, widened far beyond the rounding of the weights near it. */
        double ulo = min3(ax, bx, cx), uhi = max3(ax, bx, cx);
        double vlo = min3(ay, by, cy), vhi = max3(ay, by, cy);
        const double margin = 1e-6 * (1.0 + fmax(fmax(fabs(ulo), fabs(uhi)),
                                                 fmax(fabs(vlo), fabs(vhi))));
        ulo -= margin, uhi += margin, vlo -= margin, vhi += margin;
        if (uhi < umin || ulo > umax || vhi < vmin || vlo > vmax)
            continue;
        const Py_ssize_t cu0 = cell_of(ulo, umin, inv_u, nu), cu1 = cell_of(uhi, umin, inv_u, nu);
        const Py_ssize_t cv0 = cell_of(vlo, vmin, inv_v, nv), cv1 = cell_of(vhi, vmin, inv_v, nv);
        for (Py_ssize_t cv = cv0; cv <= cv1; ++cv) {
            const Py_ssize_t first = start[cv * nu + cu0], last = start[cv * nu + cu1 + 1];
            for (Py_ssize_t at = first; at < last; ++at) {
                /* The weights' numerators first, for every texel of the run without a
                 * branch (the texels of a run are mostly outside the face): one of the
                 * opposite sign to the area gives a negative weight. */
                const double u = pts[3 * at], v = pts[3 * at + 1];
                const double na = (bx - u) * (cy - v) - (by - v) * (cx - u);
                const double nb = (cx - u) * (ay - v) - (cy - v) * (ax - u);
                const double nc = (ax - u) * (by - v) - (ay - v) * (bx - u);
                if (hidden[at] | surely_negative(na, area) | surely_negative(nb, area) |
                    surely_negative(nc, area))
                    continue;
                /* then the weights as the reference computes them */
                const double wa = na / area, wb = nb / area, wc = nc / area;
                if (!(wa >= 0.0 && wb >= 0.0 && wc >= 0.0))
                    continue;
                const double depth = job->perspective ? 1.0 / (wa / az + wb / bz + wc / cz)
                                                      : wa * az + wb * bz + wc * cz;
                if (depth < pts[3 * at + 2])
                    hidden[at] = 1;
            }
        }
    }
    for (Py_ssize_t at = 0; at < P; ++at)
        out[ids[at]] = hidden[at];
done:
    free(start);
    free(ids);
    free(pts);
    free(hidden);
    free(cell);
}

static PyObject *
py_occlude(PyObject *self, PyObject *args)
{
    (void)self;
    OcclusionJob job = {0};
    unsigned long long texels, verts, faces, tol, query, out, team = 0;
    int threads = 1;
    if (!PyArg_ParseTuple(args, "nnnnKKKKKKii|Ki", &job.B, &job.M, &job.N, &job.F, &texels,
                          &verts, &faces, &tol, &query, &out, &job.is_double,
                          &job.perspective, &team, &threads))
        return NULL;
    if (job.B < 0 || job.M < 0 || job.N < 0 || job.F < 0) {
        PyErr_Format(PyExc_ValueError,
                     "occlude: expected B, M, N, F >= 0, got %zd, %zd, %zd, %zd", job.B, job.M,
                     job.N, job.F);
        return NULL;
    }
    job.texels = (const char *)(uintptr_t)texels;
    job.verts = (const char *)(uintptr_t)verts;
    job.tol = (const char *)(uintptr_t)tol;
    job.faces = (const int64_t *)(uintptr_t)faces;
    job.query = (const uint8_t *)(uintptr_t)query;
    job.out = (uint8_t *)(uintptr_t)out;
    Py_BEGIN_ALLOW_THREADS
    run_on_team(occlude_view, &job, job.B, team, threads);
    Py_END_ALLOW_THREADS
    if (job.failed)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"occlude", py_occlude, METH_VARARGS,
     "occlude(B, M, N, F, texels, verts, faces, tol, query, out, is_double, perspective[, "
     "team, threads]): raw pointers to (B, M, 3) texels and (B, N, 3) vertices (float32, or "
     "float64 when is_double), (F, 3) int64 faces, (B,) tolerances of the same dtype, "
     "(B, M) bool query and out; team the address of GOMP_parallel (0: none) to share the "
     "views out over threads threads."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_occlusion", "Per-texel occlusion by ray casting in screen space.",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC
PyInit__occlusion(void)
{
    return PyModule_Create(&module);
}
