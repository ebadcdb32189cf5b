/*
 * kornia_tpose.kernels._skinning: sparse linear blend skinning fused with the placement of
 * the posed vertices, float32, for x86-64 CPUs with AVX-512F (16 lanes) or AVX2 + FMA
 * (8 lanes), chosen at run time (__builtin_cpu_supports); other CPUs use the PyTorch path.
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
#define HAVE_X86_KERNELS 1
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
/* The same computation, 8 vertices at a time, for x86-64 CPUs with AVX2 and FMA (and no
 * AVX-512F). A 32-joint table row is four 8-lane registers: the joint of each lane is looked
 * up in all four by one in-register permutation each (the low three bits of the joint), and
 * the right one kept by two blends (bits 3 and 4, moved to the sign bit once per slot). */
__attribute__((target("avx2,fma"), always_inline)) static inline __m256
lookup_avx2(const float *row, __m256i joint, __m256 bit3, __m256 bit4, const int groups)
{
    /* groups: the 8-joint registers the table's joints fill (1 to 4; a constant in each
     * specialised loop below, so that the unused permutations and blends disappear) */
    __m256 a = _mm256_permutevar8x32_ps(_mm256_loadu_ps(row), joint);
    if (groups == 1)
        return a;
    __m256 b = _mm256_permutevar8x32_ps(_mm256_loadu_ps(row + 8), joint);
    __m256 lo = _mm256_blendv_ps(a, b, bit3);
    if (groups == 2)
        return lo;
    __m256 c = _mm256_permutevar8x32_ps(_mm256_loadu_ps(row + 16), joint);
    if (groups == 3)
        return _mm256_blendv_ps(lo, c, bit4);
    __m256 d = _mm256_permutevar8x32_ps(_mm256_loadu_ps(row + 24), joint);
    return _mm256_blendv_ps(lo, _mm256_blendv_ps(c, d, bit3), bit4);
}

/* Stores the x, y, z planes of `rem` (<= 8) vertices interleaved (x y z x y z ...): output
 * vector q takes element e from plane (8 q + e) % 3 at lane (8 q + e) / 3. */
__attribute__((target("avx2,fma"))) static inline void
store_interleaved_avx2(float *dst, int rem, const __m256 *p, const __m256i *pick,
                       const __m256i *is_y, const __m256i *is_z, int32_t counts[9][8])
{
    int total = 3 * rem;
    for (int q = 0; q < 3; ++q) {
        int count = total - 8 * q;
        if (count <= 0)
            break;
        count = count > 8 ? 8 : count;
        __m256 x = _mm256_permutevar8x32_ps(p[0], pick[q]);
        x = _mm256_blendv_ps(x, _mm256_permutevar8x32_ps(p[1], pick[q]),
                             _mm256_castsi256_ps(is_y[q]));
        x = _mm256_blendv_ps(x, _mm256_permutevar8x32_ps(p[2], pick[q]),
                             _mm256_castsi256_ps(is_z[q]));
        if (count == 8)
            _mm256_storeu_ps(dst + 8 * q, x);
        else
            _mm256_maskstore_ps(dst + 8 * q, _mm256_loadu_si256((const __m256i *)counts[count]), x);
    }
}

__attribute__((target("avx2,fma"), always_inline)) static inline void
skin_place_avx2_groups(Py_ssize_t B, Py_ssize_t N, int K, const float *table,
                       const int32_t *idx, const float *w, const float *v, const float *rot,
                       const float *c0, const float *c1, const float *s, float *canon,
                       float *verts, int interleaved, const int groups)
{
    if (K < 1 || K > MAX_SLOTS) /* checked by the caller; tells the compiler too */
        return;
    /* Interleaving three 8-lane planes (x, y, z of 8 vertices) into 24 floats: output vector
     * q takes element e from plane (8 q + e) % 3 at lane (8 q + e) / 3. */
    int32_t lanes[3][8], planes[3][8], counts[9][8];
    for (int q = 0; q < 3; ++q)
        for (int e = 0; e < 8; ++e) {
            int g = 8 * q + e;
            lanes[q][e] = g / 3;
            planes[q][e] = g % 3;
        }
    for (int c = 0; c <= 8; ++c)
        for (int e = 0; e < 8; ++e)
            counts[c][e] = e < c ? -1 : 0;
    __m256i pick[3], is_y[3], is_z[3];
    for (int q = 0; q < 3; ++q) {
        __m256i plane = _mm256_loadu_si256((const __m256i *)planes[q]);
        pick[q] = _mm256_loadu_si256((const __m256i *)lanes[q]);
        is_y[q] = _mm256_cmpeq_epi32(plane, _mm256_set1_epi32(1));
        is_z[q] = _mm256_cmpeq_epi32(plane, _mm256_set1_epi32(2));
    }
    for (Py_ssize_t b = 0; b < B; ++b) {
        const float *tb = table + b * 12 * TABLE_JOINTS;
        const float *vb = v + b * 3 * N;
        float *cb = canon + b * 3 * N;
        float *pb = verts + b * N * 3;
        __m256 r[9], off0[3], off1[3];
        /* the canonical vertices (B, 3, N), or (B, N, 3) like the posed ones */
        for (int e = 0; e < 9; ++e)
            r[e] = _mm256_set1_ps(rot[b * 9 + e]);
        for (int i = 0; i < 3; ++i) {
            off0[i] = _mm256_set1_ps(c0[b * 3 + i]);
            off1[i] = _mm256_set1_ps(c1[b * 3 + i]);
        }
        for (Py_ssize_t n0 = 0; n0 < N; n0 += 8) {
            int rem = N - n0 < 8 ? (int)(N - n0) : 8;
            __m256i m = _mm256_loadu_si256((const __m256i *)counts[rem]);
            __m256i joint[MAX_SLOTS];
            __m256 weight[MAX_SLOTS], bit3[MAX_SLOTS], bit4[MAX_SLOTS];
            for (int q = 0; q < K; ++q) {
                joint[q] = _mm256_maskload_epi32((const int *)(idx + q * N + n0), m);
                weight[q] = _mm256_maskload_ps(w + q * N + n0, m);
                bit3[q] = _mm256_castsi256_ps(_mm256_slli_epi32(joint[q], 28));
                bit4[q] = _mm256_castsi256_ps(_mm256_slli_epi32(joint[q], 27));
            }
            __m256 out[3];
            for (int k = 3; k >= 0; --k) { /* the translation column first, as T[9 + i] + ... */
                __m256 vk = k < 3 ? _mm256_maskload_ps(vb + k * N + n0, m) : _mm256_setzero_ps();
                for (int i = 0; i < 3; ++i) {
                    const float *row = tb + (3 * k + i) * TABLE_JOINTS;
                    __m256 t = _mm256_mul_ps(weight[0], lookup_avx2(row, joint[0], bit3[0], bit4[0], groups));
                    for (int q = 1; q < K; ++q)
                        t = _mm256_fmadd_ps(weight[q], lookup_avx2(row, joint[q], bit3[q], bit4[q], groups), t);
                    out[i] = k == 3 ? t : _mm256_fmadd_ps(t, vk, out[i]);
                }
            }
            if (interleaved)
                store_interleaved_avx2(cb + n0 * 3, rem, out, pick, is_y, is_z, counts);
            else
                for (int i = 0; i < 3; ++i)
                    _mm256_maskstore_ps(cb + i * N + n0, m, out[i]);
            __m256 sn = _mm256_maskload_ps(s + n0, m);
            __m256 p[3];
            for (int i = 0; i < 3; ++i) {
                __m256 x = _mm256_mul_ps(r[3 * i], out[0]);
                x = _mm256_fmadd_ps(r[3 * i + 1], out[1], x);
                x = _mm256_fmadd_ps(r[3 * i + 2], out[2], x);
                p[i] = _mm256_add_ps(x, _mm256_fmadd_ps(sn, off0[i], off1[i]));
            }
            store_interleaved_avx2(pb + n0 * 3, rem, p, pick, is_y, is_z, counts);
        }
    }
}
/* joints: how many table columns are used (1 to TABLE_JOINTS). */
__attribute__((target("avx2,fma"))) static void
skin_place_avx2(Py_ssize_t B, Py_ssize_t N, int K, int joints, const float *table,
                const int32_t *idx, const float *w, const float *v, const float *rot,
                const float *c0, const float *c1, const float *s, float *canon, float *verts,
                int interleaved)
{
    int groups = (joints + 7) / 8;
    if (groups <= 1)
        skin_place_avx2_groups(B, N, K, table, idx, w, v, rot, c0, c1, s, canon, verts,
                               interleaved, 1);
    else if (groups == 2)
        skin_place_avx2_groups(B, N, K, table, idx, w, v, rot, c0, c1, s, canon, verts,
                               interleaved, 2);
    else if (groups == 3)
        skin_place_avx2_groups(B, N, K, table, idx, w, v, rot, c0, c1, s, canon, verts,
                               interleaved, 3);
    else
        skin_place_avx2_groups(B, N, K, table, idx, w, v, rot, c0, c1, s, canon, verts,
                               interleaved, 4);
}
#else
#define HAVE_X86_KERNELS 0
#endif

/* The instruction sets of the variants, best first: 2 AVX-512F, 1 AVX2 + FMA, 0 none. */
#define ISA_NONE 0
#define ISA_AVX2 1
#define ISA_AVX512 2

static int
best_isa(void)
{
#if HAVE_X86_KERNELS
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f"))
        return ISA_AVX512;
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma"))
        return ISA_AVX2;
#endif
    return ISA_NONE;
}

static PyObject *
py_available(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    return PyBool_FromLong(best_isa() != ISA_NONE);
}

static PyObject *
py_isa(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    int isa = best_isa();
    if (isa == ISA_NONE)
        Py_RETURN_NONE;
    return PyUnicode_FromString(isa == ISA_AVX512 ? "avx512" : "avx2");
}

static PyObject *
py_skin_place(PyObject *self, PyObject *args)
{
    (void)self;
    Py_ssize_t B, N;
    int K, isa = -1, interleaved = 0, joints = TABLE_JOINTS;
    unsigned long long table, idx, w, v, rot, c0, c1, s, canon, verts;
    if (!PyArg_ParseTuple(args, "nniKKKKKKKKKK|iii", &B, &N, &K, &table, &idx, &w, &v, &rot,
                          &c0, &c1, &s, &canon, &verts, &isa, &interleaved, &joints))
        return NULL;
    int best = best_isa();
    if (best == ISA_NONE) {
        PyErr_SetString(PyExc_RuntimeError, "skin_place: this CPU has neither AVX-512F nor AVX2 + FMA");
        return NULL;
    }
    if (isa < 0)
        isa = best;
    if (isa < ISA_AVX2 || isa > best) {
        PyErr_Format(PyExc_ValueError,
                     "skin_place: isa: expected 1 (AVX2) to %d (the best this CPU runs), got %d",
                     best, isa);
        return NULL;
    }
    if (interleaved && isa != ISA_AVX2) {
        PyErr_SetString(PyExc_ValueError,
                        "skin_place: interleaved: the (B, N, 3) canonical layout is the AVX2 "
                        "variant's only (the AVX-512F one writes (B, 3, N))");
        return NULL;
    }
    if (joints < 1 || joints > TABLE_JOINTS) {
        PyErr_Format(PyExc_ValueError, "skin_place: joints: expected 1 to %d, got %d",
                     TABLE_JOINTS, joints);
        return NULL;
    }
    if (B < 0 || N < 0 || K < 1 || K > MAX_SLOTS) {
        PyErr_Format(PyExc_ValueError,
                     "skin_place: expected B >= 0, N >= 0 and 1 <= K <= %d, got %zd, %zd, %d",
                     MAX_SLOTS, B, N, K);
        return NULL;
    }
#if HAVE_X86_KERNELS
    Py_BEGIN_ALLOW_THREADS
    if (isa == ISA_AVX512)
        skin_place_avx512(B, N, K, (const float *)(uintptr_t)table, (const int32_t *)(uintptr_t)idx,
                          (const float *)(uintptr_t)w, (const float *)(uintptr_t)v,
                          (const float *)(uintptr_t)rot, (const float *)(uintptr_t)c0,
                          (const float *)(uintptr_t)c1, (const float *)(uintptr_t)s,
                          (float *)(uintptr_t)canon, (float *)(uintptr_t)verts);
    else
        skin_place_avx2(B, N, K, joints, (const float *)(uintptr_t)table, (const int32_t *)(uintptr_t)idx,
                        (const float *)(uintptr_t)w, (const float *)(uintptr_t)v,
                        (const float *)(uintptr_t)rot, (const float *)(uintptr_t)c0,
                        (const float *)(uintptr_t)c1, (const float *)(uintptr_t)s,
                        (float *)(uintptr_t)canon, (float *)(uintptr_t)verts, interleaved);
    Py_END_ALLOW_THREADS
#endif
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"available", py_available, METH_NOARGS, "Whether a variant of the kernel runs on this CPU."},
    {"isa", py_isa, METH_NOARGS, "The best variant this CPU runs: 'avx512', 'avx2' or None."},
    {"skin_place", py_skin_place, METH_VARARGS,
     "skin_place(B, N, K, table, idx, w, v, rot, c0, c1, s, canon, verts[, isa[, interleaved"
     "[, joints]]]): raw pointers; isa 1 (AVX2) or 2 (AVX-512F), -1 (default) the best the "
     "CPU runs; interleaved 1: canon is (B, N, 3) (AVX2 only), 0 (default): (B, 3, N); "
     "joints: the table columns in use (default 32; the joint indices must be below it)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_skinning", "Fused sparse skinning and placement (AVX-512F or AVX2 + FMA).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC
PyInit__skinning(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddIntConstant(m, "MAX_SLOTS", MAX_SLOTS) < 0 ||
        PyModule_AddIntConstant(m, "TABLE_JOINTS", TABLE_JOINTS) < 0 ||
        PyModule_AddIntConstant(m, "ISA_AVX2", ISA_AVX2) < 0 ||
        PyModule_AddIntConstant(m, "ISA_AVX512", ISA_AVX512) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
