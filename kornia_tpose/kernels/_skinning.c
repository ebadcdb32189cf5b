/*
 * kornia_tpose.kernels._skinning: sparse linear blend skinning fused with the placement of
 * the posed vertices, float32, for x86-64 CPUs with AVX-512F.
 *
 * The Python wrapper (kornia_tpose/kernels/_native.py) checks every argument (dtype,
 * device, shapes, contiguity) before passing raw pointers here; this file trusts them.
 *
 * For batch element b and vertex n, with slots q < K holding the vertex's joints idx[q][n]
 * and weights w[q][n] (zero weights in unused slots):
 *
 *   T        = sum_q w[q][n] table[b][:, idx[q][n]]      (the 12 blended transform entries)
 *   canon_i  = T[9 + i] + T[i] v0 + T[3 + i] v1 + T[6 + i] v2        (i < 3, v = v[b][:, n])
 *   verts_i  = sum_m rot[b][i][m] canon_m + (s[n] c0[b][i] + c1[b][i])
 *
 * table[b][r][j] (r = 3 k + i: row i of column k of joint j's [R | t], k = 3 the
 * translation) is padded to 32 joints, so that one two-register permutation looks up the
 * joints of 16 vertices at once. The loops run over the batch, then over vertices 16 at a
 * time (contiguous loads and stores; masked at the end of a row).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

#define MAX_SLOTS 8
#define TABLE_JOINTS 32

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define HAVE_AVX512_KERNEL 1
#include <immintrin.h>

__attribute__((target("avx512f"))) static void
skin_place_avx512(Py_ssize_t B, Py_ssize_t N, int K, const float *table, const int32_t *idx,
                  const float *w, const float *v, const float *rot, const float *c0,
                  const float *c1, const float *s, float *canon, float *verts)
{
    /* Interleaving three 16-lane planes (x, y, z of 16 vertices) into 48 floats (x y z x y
     * z ...): output vector q takes element e from plane (16 q + e) % 3 at lane
     * (16 q + e) / 3; planes 0 and 1 by a two-register permutation, plane 2 merged in. */
    int32_t first[3][16], second[3][16];
    __mmask16 from_z[3];
    for (int q = 0; q < 3; ++q) {
        from_z[q] = 0;
        for (int e = 0; e < 16; ++e) {
            int g = 16 * q + e, lane = g / 3, plane = g % 3;
            first[q][e] = plane == 0 ? lane : (plane == 1 ? 16 + lane : 0);
            second[q][e] = lane;
            if (plane == 2)
                from_z[q] |= (__mmask16)(1u << e);
        }
    }
    __m512i pick_xy[3], pick_z[3];
    for (int q = 0; q < 3; ++q) {
        pick_xy[q] = _mm512_loadu_si512((const void *)first[q]);
        pick_z[q] = _mm512_loadu_si512((const void *)second[q]);
    }
    for (Py_ssize_t b = 0; b < B; ++b) {
        const float *tb = table + b * 12 * TABLE_JOINTS;
        const float *vb = v + b * 3 * N;
        float *cb = canon + b * 3 * N;
        float *pb = verts + b * N * 3;
        __m512 r[9], off0[3], off1[3];
        for (int e = 0; e < 9; ++e)
            r[e] = _mm512_set1_ps(rot[b * 9 + e]);
        for (int i = 0; i < 3; ++i) {
            off0[i] = _mm512_set1_ps(c0[b * 3 + i]);
            off1[i] = _mm512_set1_ps(c1[b * 3 + i]);
        }
        for (Py_ssize_t n0 = 0; n0 < N; n0 += 16) {
            int rem = N - n0 < 16 ? (int)(N - n0) : 16;
            __mmask16 m = rem == 16 ? (__mmask16)0xFFFF : (__mmask16)((1u << rem) - 1);
            __m512i joint[MAX_SLOTS];
            __m512 weight[MAX_SLOTS];
            for (int q = 0; q < K; ++q) {
                joint[q] = _mm512_maskz_loadu_epi32(m, idx + q * N + n0);
                weight[q] = _mm512_maskz_loadu_ps(m, w + q * N + n0);
            }
            __m512 out[3];
            for (int k = 3; k >= 0; --k) { /* the translation column first, as T[9 + i] + ... */
                __m512 vk = k < 3 ? _mm512_maskz_loadu_ps(m, vb + k * N + n0) : _mm512_setzero_ps();
                for (int i = 0; i < 3; ++i) {
                    const float *row = tb + (3 * k + i) * TABLE_JOINTS;
                    __m512 lo = _mm512_loadu_ps(row), hi = _mm512_loadu_ps(row + 16);
                    __m512 t = _mm512_mul_ps(weight[0], _mm512_permutex2var_ps(lo, joint[0], hi));
                    for (int q = 1; q < K; ++q)
                        t = _mm512_fmadd_ps(weight[q], _mm512_permutex2var_ps(lo, joint[q], hi), t);
                    out[i] = k == 3 ? t : _mm512_fmadd_ps(t, vk, out[i]);
                }
            }
            for (int i = 0; i < 3; ++i)
                _mm512_mask_storeu_ps(cb + i * N + n0, m, out[i]);
            __m512 sn = _mm512_maskz_loadu_ps(m, s + n0);
            __m512 p[3];
            for (int i = 0; i < 3; ++i) {
                __m512 x = _mm512_mul_ps(r[3 * i], out[0]);
                x = _mm512_fmadd_ps(r[3 * i + 1], out[1], x);
                x = _mm512_fmadd_ps(r[3 * i + 2], out[2], x);
                p[i] = _mm512_add_ps(x, _mm512_fmadd_ps(sn, off0[i], off1[i]));
            }
            float *dst = pb + n0 * 3;
            int total = 3 * rem;
            for (int q = 0; q < 3; ++q) {
                int count = total - 16 * q;
                count = count < 0 ? 0 : (count > 16 ? 16 : count);
                __mmask16 mq = count == 16 ? (__mmask16)0xFFFF : (__mmask16)((1u << count) - 1);
                __m512 x = _mm512_permutex2var_ps(p[0], pick_xy[q], p[1]);
                x = _mm512_mask_permutexvar_ps(x, from_z[q], pick_z[q], p[2]);
                _mm512_mask_storeu_ps(dst + 16 * q, mq, x);
            }
        }
    }
}
#else
#define HAVE_AVX512_KERNEL 0
#endif

static int
kernel_available(void)
{
#if HAVE_AVX512_KERNEL
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx512f") ? 1 : 0;
#else
    return 0;
#endif
}

static PyObject *
py_available(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    return PyBool_FromLong(kernel_available());
}

static PyObject *
py_skin_place(PyObject *self, PyObject *args)
{
    (void)self;
    Py_ssize_t B, N;
    int K;
    unsigned long long table, idx, w, v, rot, c0, c1, s, canon, verts;
    if (!PyArg_ParseTuple(args, "nniKKKKKKKKKK", &B, &N, &K, &table, &idx, &w, &v, &rot, &c0,
                          &c1, &s, &canon, &verts))
        return NULL;
    if (!kernel_available()) {
        PyErr_SetString(PyExc_RuntimeError, "skin_place: this CPU has no AVX-512F");
        return NULL;
    }
    if (B < 0 || N < 0 || K < 1 || K > MAX_SLOTS) {
        PyErr_Format(PyExc_ValueError,
                     "skin_place: expected B >= 0, N >= 0 and 1 <= K <= %d, got %zd, %zd, %d",
                     MAX_SLOTS, B, N, K);
        return NULL;
    }
#if HAVE_AVX512_KERNEL
    Py_BEGIN_ALLOW_THREADS
    skin_place_avx512(B, N, K, (const float *)(uintptr_t)table, (const int32_t *)(uintptr_t)idx,
                      (const float *)(uintptr_t)w, (const float *)(uintptr_t)v,
                      (const float *)(uintptr_t)rot, (const float *)(uintptr_t)c0,
                      (const float *)(uintptr_t)c1, (const float *)(uintptr_t)s,
                      (float *)(uintptr_t)canon, (float *)(uintptr_t)verts);
    Py_END_ALLOW_THREADS
#endif
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"available", py_available, METH_NOARGS, "Whether the AVX-512F kernel can run here."},
    {"skin_place", py_skin_place, METH_VARARGS,
     "skin_place(B, N, K, table, idx, w, v, rot, c0, c1, s, canon, verts): raw pointers."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_skinning", "Fused sparse skinning and placement (AVX-512F).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC
PyInit__skinning(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddIntConstant(m, "MAX_SLOTS", MAX_SLOTS) < 0 ||
        PyModule_AddIntConstant(m, "TABLE_JOINTS", TABLE_JOINTS) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
