/*
 * kornia_tpose.kernels._skinning: sparse linear blend skinning fused with the placement of
 * the posed vertices for x86-64 CPUs: float32 with AVX-512F (16 vertices at a time) or
 * AVX2 + FMA (one vertex at a time, 8-lane FMAs over its transform), chosen at run time
 * (__builtin_cpu_supports), and float64 with AVX2 + FMA (4-lane FMAs); other CPUs use the
 * PyTorch path.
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
 * translation) is padded to 32 joints, so that in the AVX-512F variant one two-register
 * permutation looks up the
 * joints of 16 vertices at once. The loops run over the batch, then over vertices 16 at a
 * time (contiguous loads and stores; masked at the end of a row).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

#include "_cpu.h"
#include "_team.h"

#define MAX_SLOTS 8
#define TABLE_JOINTS 32
#define BACKWARD_COPIES 4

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
/* The same computation for x86-64 CPUs with AVX2 and FMA (and no AVX-512F), one vertex at a
 * time: the batch element's table is first laid out joint-major, 16 floats per joint (its
 * four columns, each padded to 4), so that a slot adds w * (the joint's whole transform) with
 * two 8-lane FMAs and no lookup permutation (measured 2x faster here than 8 vertices at a
 * time with the 32-joint lookup done by permutations and blends, and faster still than
 * gathers). It writes the canonical vertices as (B, N, 3), the posed ones' layout; 4-lane
 * stores whose fourth lane lands on the next vertex's x (written after it), masked for the
 * last vertex of a row. */
__attribute__((target("avx2,fma"))) static void
skin_place_avx2(Py_ssize_t B, Py_ssize_t N, int K, const float *table, const int32_t *idx,
                const float *w, const float *v, const float *rot, const float *c0,
                const float *c1, const float *s, float *canon, float *verts)
{
    if (K < 1 || K > MAX_SLOTS) /* checked by the caller; tells the compiler too */
        return;
    float joints[TABLE_JOINTS * 16] __attribute__((aligned(32)));
    const __m128i first3 = _mm_setr_epi32(-1, -1, -1, 0);
    for (Py_ssize_t b = 0; b < B; ++b) {
        const float *tb = table + b * 12 * TABLE_JOINTS;
        for (int j = 0; j < TABLE_JOINTS; ++j)
            for (int k = 0; k < 4; ++k) {
                for (int i = 0; i < 3; ++i)
                    joints[16 * j + 4 * k + i] = tb[(3 * k + i) * TABLE_JOINTS + j];
                joints[16 * j + 4 * k + 3] = 0.0f;
            }
        const float *vb = v + b * 3 * N;
        float *cb = canon + b * N * 3; /* (B, N, 3), like the posed vertices */
        float *pb = verts + b * N * 3;
        __m128 r0 = _mm_setr_ps(rot[b * 9 + 0], rot[b * 9 + 3], rot[b * 9 + 6], 0.0f);
        __m128 r1 = _mm_setr_ps(rot[b * 9 + 1], rot[b * 9 + 4], rot[b * 9 + 7], 0.0f);
        __m128 r2 = _mm_setr_ps(rot[b * 9 + 2], rot[b * 9 + 5], rot[b * 9 + 8], 0.0f);
        __m128 off0 = _mm_setr_ps(c0[b * 3 + 0], c0[b * 3 + 1], c0[b * 3 + 2], 0.0f);
        __m128 off1 = _mm_setr_ps(c1[b * 3 + 0], c1[b * 3 + 1], c1[b * 3 + 2], 0.0f);
        const __m128 one = _mm_set1_ps(1.0f);
        for (Py_ssize_t n = 0; n < N; ++n) {
            const float *row = joints + 16 * idx[n];
            __m256 wq = _mm256_broadcast_ss(w + n);
            __m256 lo = _mm256_mul_ps(wq, _mm256_load_ps(row));     /* columns 0 and 1 */
            __m256 hi = _mm256_mul_ps(wq, _mm256_load_ps(row + 8)); /* columns 2 and 3 */
            for (int q = 1; q < K; ++q) {
                row = joints + 16 * idx[q * N + n];
                wq = _mm256_broadcast_ss(w + q * N + n);
                lo = _mm256_fmadd_ps(wq, _mm256_load_ps(row), lo);
                hi = _mm256_fmadd_ps(wq, _mm256_load_ps(row + 8), hi);
            }
            /* [c0 v0 | c1 v1] + [c2 v2 | c3], then the two halves added */
            __m128 vx = _mm_broadcast_ss(vb + n), vy = _mm_broadcast_ss(vb + N + n);
            __m128 vz = _mm_broadcast_ss(vb + 2 * N + n);
            __m256 xy = _mm256_insertf128_ps(_mm256_castps128_ps256(vx), vy, 1);
            __m256 z1 = _mm256_insertf128_ps(_mm256_castps128_ps256(vz), one, 1);
            __m256 sum = _mm256_fmadd_ps(lo, xy, _mm256_mul_ps(hi, z1));
            __m128 c = _mm_add_ps(_mm256_castps256_ps128(sum), _mm256_extractf128_ps(sum, 1));
            __m128 sn = _mm_broadcast_ss(s + n);
            __m128 p = _mm_fmadd_ps(sn, off0, off1);
            p = _mm_fmadd_ps(r0, _mm_permute_ps(c, 0x00), p);
            p = _mm_fmadd_ps(r1, _mm_permute_ps(c, 0x55), p);
            p = _mm_fmadd_ps(r2, _mm_permute_ps(c, 0xAA), p);
            /* 4-lane stores: the fourth lane lands on the next vertex's x, written after;
             * the last vertex of a row is stored with a mask */
            if (n + 1 < N) {
                _mm_storeu_ps(pb + 3 * n, p);
                _mm_storeu_ps(cb + 3 * n, c);
            } else {
                _mm_maskstore_ps(pb + 3 * n, first3, p);
                _mm_maskstore_ps(cb + 3 * n, first3, c);
            }
        }
    }
}

/* The float64 computation, AVX2 + FMA (also the variant of AVX-512F CPUs, which all have
 * AVX2 + FMA): as skin_place_avx2, one vertex at a time from a joint-major copy of the
 * table (16 doubles per joint: four columns padded to 4), each slot adding w * (the joint's
 * whole transform) with four 4-lane FMAs; canonical and posed vertices written as (B, N, 3)
 * by 4-lane stores whose fourth lane lands on the next vertex's x (written after it), masked
 * for the last vertex of a row. */
__attribute__((target("avx2,fma"))) static void
skin_place_avx2_f64(Py_ssize_t B, Py_ssize_t N, int K, const double *table, const int32_t *idx,
                    const double *w, const double *v, const double *rot, const double *c0,
                    const double *c1, const double *s, double *canon, double *verts)
{
    if (K < 1 || K > MAX_SLOTS) /* checked by the caller; tells the compiler too */
        return;
    double joints[TABLE_JOINTS * 16] __attribute__((aligned(32)));
    const __m256i first3 = _mm256_setr_epi64x(-1, -1, -1, 0);
    for (Py_ssize_t b = 0; b < B; ++b) {
        const double *tb = table + b * 12 * TABLE_JOINTS;
        for (int j = 0; j < TABLE_JOINTS; ++j)
            for (int k = 0; k < 4; ++k) {
                for (int i = 0; i < 3; ++i)
                    joints[16 * j + 4 * k + i] = tb[(3 * k + i) * TABLE_JOINTS + j];
                joints[16 * j + 4 * k + 3] = 0.0;
            }
        const double *vb = v + b * 3 * N;
        double *cb = canon + b * N * 3;
        double *pb = verts + b * N * 3;
        __m256d r0 = _mm256_setr_pd(rot[b * 9 + 0], rot[b * 9 + 3], rot[b * 9 + 6], 0.0);
        __m256d r1 = _mm256_setr_pd(rot[b * 9 + 1], rot[b * 9 + 4], rot[b * 9 + 7], 0.0);
        __m256d r2 = _mm256_setr_pd(rot[b * 9 + 2], rot[b * 9 + 5], rot[b * 9 + 8], 0.0);
        __m256d off0 = _mm256_setr_pd(c0[b * 3 + 0], c0[b * 3 + 1], c0[b * 3 + 2], 0.0);
        __m256d off1 = _mm256_setr_pd(c1[b * 3 + 0], c1[b * 3 + 1], c1[b * 3 + 2], 0.0);
        for (Py_ssize_t n = 0; n < N; ++n) {
            const double *row = joints + 16 * idx[n];
            __m256d wq = _mm256_broadcast_sd(w + n);
            __m256d t0 = _mm256_mul_pd(wq, _mm256_load_pd(row));
            __m256d t1 = _mm256_mul_pd(wq, _mm256_load_pd(row + 4));
            __m256d t2 = _mm256_mul_pd(wq, _mm256_load_pd(row + 8));
            __m256d t3 = _mm256_mul_pd(wq, _mm256_load_pd(row + 12));
            for (int q = 1; q < K; ++q) {
                row = joints + 16 * idx[q * N + n];
                wq = _mm256_broadcast_sd(w + q * N + n);
                t0 = _mm256_fmadd_pd(wq, _mm256_load_pd(row), t0);
                t1 = _mm256_fmadd_pd(wq, _mm256_load_pd(row + 4), t1);
                t2 = _mm256_fmadd_pd(wq, _mm256_load_pd(row + 8), t2);
                t3 = _mm256_fmadd_pd(wq, _mm256_load_pd(row + 12), t3);
            }
            /* c = T[:, 3] + T[:, 0] v0 + T[:, 1] v1 + T[:, 2] v2, as the float32 variants */
            __m256d c = _mm256_fmadd_pd(t0, _mm256_broadcast_sd(vb + n), t3);
            c = _mm256_fmadd_pd(t1, _mm256_broadcast_sd(vb + N + n), c);
            c = _mm256_fmadd_pd(t2, _mm256_broadcast_sd(vb + 2 * N + n), c);
            __m256d p = _mm256_fmadd_pd(_mm256_broadcast_sd(s + n), off0, off1);
            p = _mm256_fmadd_pd(r0, _mm256_permute4x64_pd(c, 0x00), p);
            p = _mm256_fmadd_pd(r1, _mm256_permute4x64_pd(c, 0x55), p);
            p = _mm256_fmadd_pd(r2, _mm256_permute4x64_pd(c, 0xAA), p);
            if (n + 1 < N) {
                _mm256_storeu_pd(pb + 3 * n, p);
                _mm256_storeu_pd(cb + 3 * n, c);
            } else {
                _mm256_maskstore_pd(pb + 3 * n, first3, p);
                _mm256_maskstore_pd(cb + 3 * n, first3, c);
            }
        }
    }
}

/* The backward of the skinning (the placement's is PyTorch's), for one batch element, from
 * its gradient g = dL/dcanon (element (i, n) at g[i * gc + n * gn]) and, as in the forward,
 * the blended transform T of vertex n and vh = (v0, v1, v2, 1):
 *
 *   grad_v[k][n]       = sum_i T[3 k + i] g_i                                   (k < 3)
 *   grad_flat[3k+i][j] = sum_n sum_q [idx[q][n] == j] w[q][n] g_i vh_k
 *
 * only each vertex's nonzero weights (the PyTorch path multiplies by all J of them). The
 * joints' sums are kept in BACKWARD_COPIES joint-major tables on the stack (vertex n adds
 * into table n % BACKWARD_COPIES), added up and written once: the same sums in the same
 * order on any thread, so the result does not depend on the team. grad_v may
 * be NULL (not wanted). J <= TABLE_JOINTS, 1 <= K <= MAX_SLOTS (checked by the caller). */
/* VEC: a vector type of LANES lanes of REAL; a joint's 16 entries are 16 / LANES vectors.
 * LOAD / STORE aligned, FMA(a, b, c) = a * b + c, SET1 a broadcast, OUTER the vertex's
 * g_i vh_k entries. */
#define DEFINE_SKIN_BACKWARD(NAME, REAL, VEC, LANES, LOAD, STORE, FMA, MUL, SET1, ZERO, OUTER) \
    __attribute__((target("avx2,fma"))) static void NAME(                                      \
        Py_ssize_t N, int K, int J, const REAL *flat, const int32_t *idx, const REAL *w,       \
        const REAL *v, const REAL *g, Py_ssize_t gc, Py_ssize_t gn, REAL *grad_flat,           \
        REAL *grad_v)                                                                          \
    {                                                                                          \
        enum { P = 16 / (LANES) };                                                             \
        if (K < 1 || K > MAX_SLOTS || J < 0 || J > TABLE_JOINTS)                               \
            return;                                                                            \
        /* 16 entries a joint (12 used: column k, row i at 4 k + i), and BACKWARD_COPIES      \
         * copies of the sums, vertex n adding into copy n % BACKWARD_COPIES: consecutive     \
         * vertices share joints, and one copy would chain their additions through memory */  \
        REAL tab[TABLE_JOINTS * 16] __attribute__((aligned(32)));                              \
        REAL acc[BACKWARD_COPIES * TABLE_JOINTS * 16] __attribute__((aligned(32)));            \
        for (int j = 0; j < TABLE_JOINTS; ++j)                                                 \
            for (int k = 0; k < 4; ++k)                                                        \
                for (int i = 0; i < 4; ++i)                                                    \
                    tab[16 * j + 4 * k + i] =                                                  \
                        j < J && i < 3 ? flat[(3 * k + i) * J + j] : (REAL)0;                  \
        for (int e = 0; e < BACKWARD_COPIES * TABLE_JOINTS * 16; e += LANES)                   \
            STORE(acc + e, ZERO());                                                            \
        for (Py_ssize_t n = 0; n < N; ++n) {                                                   \
            const REAL g0 = g[n * gn], g1 = g[gc + n * gn], g2 = g[2 * gc + n * gn];           \
            if (grad_v != NULL) {                                                              \
                REAL t[16] __attribute__((aligned(32)));                                       \
                VEC tv[P];                                                                     \
                VEC wq = SET1(w[n]);                                                           \
                const REAL *row = tab + 16 * idx[n];                                           \
                for (int c = 0; c < P; ++c)                                                    \
                    tv[c] = MUL(wq, LOAD(row + (LANES) * c));                                  \
                for (int q = 1; q < K; ++q) {                                                  \
                    wq = SET1(w[q * N + n]);                                                   \
                    row = tab + 16 * idx[q * N + n];                                           \
                    for (int c = 0; c < P; ++c)                                                \
                        tv[c] = FMA(wq, LOAD(row + (LANES) * c), tv[c]);                       \
                }                                                                              \
                for (int c = 0; c < P; ++c)                                                    \
                    STORE(t + (LANES) * c, tv[c]);                                             \
                for (int k = 0; k < 3; ++k)                                                    \
                    grad_v[k * N + n] = t[4 * k] * g0 + t[4 * k + 1] * g1 + t[4 * k + 2] * g2;  \
            }                                                                                  \
            VEC dv[P]; /* g_i vh_k at 4 k + i, made in registers (no store-to-load trip) */  \
            OUTER(dv, g0, g1, g2, v[n], v[N + n], v[2 * N + n]);                               \
            REAL *copy = acc + (n % BACKWARD_COPIES) * TABLE_JOINTS * 16;                      \
            for (int q = 0; q < K; ++q) {                                                      \
                const VEC wq = SET1(w[q * N + n]);                                             \
                REAL *a = copy + 16 * idx[q * N + n];                                          \
                for (int c = 0; c < P; ++c)                                                    \
                    STORE(a + (LANES) * c, FMA(wq, dv[c], LOAD(a + (LANES) * c)));             \
            }                                                                                  \
        }                                                                                      \
        for (int k = 0; k < 4; ++k)                                                            \
            for (int i = 0; i < 3; ++i)                                                        \
                for (int j = 0; j < J; ++j) {                                                  \
                    REAL sum = acc[16 * j + 4 * k + i];                                        \
                    for (int c = 1; c < BACKWARD_COPIES; ++c)                                  \
                        sum += acc[(c * TABLE_JOINTS + j) * 16 + 4 * k + i];                   \
                    grad_flat[(3 * k + i) * J + j] = sum;                                      \
                }                                                                              \
    }

/* dv = the 16 entries g_i vh_k (4 k + i; lane 4 k + 3 zero), vh = (v0, v1, v2, 1) */
#define OUTER_F32(dv, g0, g1, g2, v0, v1, v2)                                                  \
    do {                                                                                       \
        const __m256 gq = _mm256_setr_ps(g0, g1, g2, 0.0f, g0, g1, g2, 0.0f);                  \
        (dv)[0] = _mm256_mul_ps(gq, _mm256_setr_ps(v0, v0, v0, v0, v1, v1, v1, v1));           \
        (dv)[1] = _mm256_mul_ps(gq, _mm256_setr_ps(v2, v2, v2, v2, 1.0f, 1.0f, 1.0f, 1.0f));   \
    } while (0)
#define OUTER_F64(dv, g0, g1, g2, v0, v1, v2)                                                  \
    do {                                                                                       \
        const __m256d gq = _mm256_setr_pd(g0, g1, g2, 0.0);                                    \
        (dv)[0] = _mm256_mul_pd(gq, _mm256_set1_pd(v0));                                       \
        (dv)[1] = _mm256_mul_pd(gq, _mm256_set1_pd(v1));                                       \
        (dv)[2] = _mm256_mul_pd(gq, _mm256_set1_pd(v2));                                       \
        (dv)[3] = gq;                                                                          \
    } while (0)

DEFINE_SKIN_BACKWARD(skin_backward_f32, float, __m256, 8, _mm256_load_ps, _mm256_store_ps,
                     _mm256_fmadd_ps, _mm256_mul_ps, _mm256_set1_ps, _mm256_setzero_ps,
                     OUTER_F32)
DEFINE_SKIN_BACKWARD(skin_backward_f64, double, __m256d, 4, _mm256_load_pd, _mm256_store_pd,
                     _mm256_fmadd_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_setzero_pd,
                     OUTER_F64)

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
    if (cpu_has_avx512f())
        return ISA_AVX512;
    if (cpu_has_avx2_fma())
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

/* The batch elements are shared out over the caller's OpenMP team (_team.h). */
enum { KIND_F32_AVX2, KIND_F32_AVX512, KIND_F64_AVX2 };

typedef struct {
    int kind;
    Py_ssize_t B, N;
    int K;
    const char *table, *w, *v, *rot, *c0, *c1, *s;
    const int32_t *idx;
    char *canon, *verts;
} SkinJob;

/* Batch elements [b0, b1) of the job: every per-element array starts b0 elements on. */
static void
run_elements(const SkinJob *job, Py_ssize_t b0, Py_ssize_t b1)
{
#if HAVE_X86_KERNELS
    const size_t e = job->kind == KIND_F64_AVX2 ? sizeof(double) : sizeof(float);
    const Py_ssize_t B = b1 - b0, N = job->N, K = job->K;
    const char *table = job->table + b0 * 12 * TABLE_JOINTS * e, *v = job->v + b0 * 3 * N * e;
    const char *rot = job->rot + b0 * 9 * e, *c0 = job->c0 + b0 * 3 * e, *c1 = job->c1 + b0 * 3 * e;
    char *canon = job->canon + b0 * 3 * N * e, *verts = job->verts + b0 * 3 * N * e;
    if (job->kind == KIND_F64_AVX2)
        skin_place_avx2_f64(B, N, (int)K, (const double *)table, job->idx, (const double *)job->w,
                            (const double *)v, (const double *)rot, (const double *)c0,
                            (const double *)c1, (const double *)job->s, (double *)canon,
                            (double *)verts);
    else if (job->kind == KIND_F32_AVX512)
        skin_place_avx512(B, N, (int)K, (const float *)table, job->idx, (const float *)job->w,
                          (const float *)v, (const float *)rot, (const float *)c0,
                          (const float *)c1, (const float *)job->s, (float *)canon,
                          (float *)verts);
    else
        skin_place_avx2(B, N, (int)K, (const float *)table, job->idx, (const float *)job->w,
                        (const float *)v, (const float *)rot, (const float *)c0,
                        (const float *)c1, (const float *)job->s, (float *)canon,
                        (float *)verts);
#else
    (void)job;
    (void)b0;
    (void)b1;
#endif
}

/* The team's item: one batch element. */
static void
skin_element(void *data, Py_ssize_t b)
{
    run_elements((const SkinJob *)data, b, b + 1);
}

/* The job of the raw pointers of the Python call, in the call's order. */
static SkinJob
job_of(int kind, Py_ssize_t B, Py_ssize_t N, int K, const unsigned long long p[10])
{
    SkinJob job = {kind, B, N, K,
                   (const char *)(uintptr_t)p[0], (const char *)(uintptr_t)p[2],
                   (const char *)(uintptr_t)p[3], (const char *)(uintptr_t)p[4],
                   (const char *)(uintptr_t)p[5], (const char *)(uintptr_t)p[6],
                   (const char *)(uintptr_t)p[7], (const int32_t *)(uintptr_t)p[1],
                   (char *)(uintptr_t)p[8], (char *)(uintptr_t)p[9]};
    return job;
}

static PyObject *
py_skin_place(PyObject *self, PyObject *args)
{
    (void)self;
    Py_ssize_t B, N;
    int K, isa = -1, threads = 1;
    /* table, idx, w, v, rot, c0, c1, s, canon, verts */
    unsigned long long p[10], team = 0;
    if (!PyArg_ParseTuple(args, "nniKKKKKKKKKK|iKi", &B, &N, &K, &p[0], &p[1], &p[2], &p[3],
                          &p[4], &p[5], &p[6], &p[7], &p[8], &p[9], &isa, &team, &threads))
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
    if (B < 0 || N < 0 || K < 1 || K > MAX_SLOTS) {
        PyErr_Format(PyExc_ValueError,
                     "skin_place: expected B >= 0, N >= 0 and 1 <= K <= %d, got %zd, %zd, %d",
                     MAX_SLOTS, B, N, K);
        return NULL;
    }
    SkinJob job = job_of(isa == ISA_AVX512 ? KIND_F32_AVX512 : KIND_F32_AVX2, B, N, K, p);
    Py_BEGIN_ALLOW_THREADS
    run_on_team(skin_element, &job, job.B, team, threads);
    Py_END_ALLOW_THREADS
    Py_RETURN_NONE;
}

static PyObject *
py_available_f64(PyObject *self, PyObject *args)
{
    (void)self;
    (void)args;
    return PyBool_FromLong(cpu_has_avx2_fma());
}

static PyObject *
py_skin_place_f64(PyObject *self, PyObject *args)
{
    (void)self;
    Py_ssize_t B, N;
    int K, threads = 1;
    unsigned long long p[10], team = 0; /* as skin_place's */
    if (!PyArg_ParseTuple(args, "nniKKKKKKKKKK|Ki", &B, &N, &K, &p[0], &p[1], &p[2], &p[3],
                          &p[4], &p[5], &p[6], &p[7], &p[8], &p[9], &team, &threads))
        return NULL;
    if (!cpu_has_avx2_fma()) {
        PyErr_SetString(PyExc_RuntimeError, "skin_place_f64: this CPU lacks AVX2 + FMA");
        return NULL;
    }
    if (B < 0 || N < 0 || K < 1 || K > MAX_SLOTS) {
        PyErr_Format(PyExc_ValueError,
                     "skin_place_f64: expected B >= 0, N >= 0 and 1 <= K <= %d, got %zd, %zd, %d",
                     MAX_SLOTS, B, N, K);
        return NULL;
    }
    SkinJob job = job_of(KIND_F64_AVX2, B, N, K, p);
    Py_BEGIN_ALLOW_THREADS
    run_on_team(skin_element, &job, job.B, team, threads);
    Py_END_ALLOW_THREADS
    Py_RETURN_NONE;
}

/* The backward's job: per batch element b, its rows of flat / grad_flat (12 J values), of v
 * and grad_v (3 N) and of g (at b * gb elements on, strides gc and gn). */
typedef struct {
    int f64;
    Py_ssize_t N;
    int K, J;
    const char *flat, *w, *v, *g;
    const int32_t *idx;
    Py_ssize_t gb, gc, gn;
    char *grad_flat, *grad_v;
} BackwardJob;

static void
backward_element(void *data, Py_ssize_t b)
{
#if HAVE_X86_KERNELS
    const BackwardJob *job = (const BackwardJob *)data;
    const size_t e = job->f64 ? sizeof(double) : sizeof(float);
    const Py_ssize_t N = job->N, J = job->J;
    const char *flat = job->flat + b * 12 * J * e, *v = job->v + b * 3 * N * e;
    const char *g = job->g + b * job->gb * e;
    char *grad_flat = job->grad_flat + b * 12 * J * e;
    char *grad_v = job->grad_v == NULL ? NULL : job->grad_v + b * 3 * N * e;
    if (job->f64)
        skin_backward_f64(N, job->K, job->J, (const double *)flat, job->idx,
                          (const double *)job->w, (const double *)v, (const double *)g, job->gc,
                          job->gn, (double *)grad_flat, (double *)grad_v);
    else
        skin_backward_f32(N, job->K, job->J, (const float *)flat, job->idx,
                          (const float *)job->w, (const float *)v, (const float *)g, job->gc,
                          job->gn, (float *)grad_flat, (float *)grad_v);
#else
    (void)data;
    (void)b;
#endif
}

static PyObject *
py_skin_backward(PyObject *self, PyObject *args)
{
    (void)self;
    Py_ssize_t B, N, gb, gc, gn;
    int K, J, f64, threads = 1;
    /* flat, idx, w, v, g, grad_flat, grad_v (0: not wanted) */
    unsigned long long p[7], team = 0;
    if (!PyArg_ParseTuple(args, "nniiiKKKKKnnnKK|Ki", &B, &N, &K, &J, &f64, &p[0], &p[1], &p[2],
                          &p[3], &p[4], &gb, &gc, &gn, &p[5], &p[6], &team, &threads))
        return NULL;
    if (!cpu_has_avx2_fma()) {
        PyErr_SetString(PyExc_RuntimeError, "skin_backward: this CPU lacks AVX2 + FMA");
        return NULL;
    }
    if (B < 0 || N < 0 || K < 1 || K > MAX_SLOTS || J < 1 || J > TABLE_JOINTS) {
        PyErr_Format(PyExc_ValueError,
                     "skin_backward: expected B >= 0, N >= 0, 1 <= K <= %d and 1 <= J <= %d, "
                     "got %zd, %zd, %d, %d", MAX_SLOTS, TABLE_JOINTS, B, N, K, J);
        return NULL;
    }
    BackwardJob job = {f64 != 0, N, K, J,
                       (const char *)(uintptr_t)p[0], (const char *)(uintptr_t)p[2],
                       (const char *)(uintptr_t)p[3], (const char *)(uintptr_t)p[4],
                       (const int32_t *)(uintptr_t)p[1], gb, gc, gn,
                       (char *)(uintptr_t)p[5], (char *)(uintptr_t)p[6]};
    Py_BEGIN_ALLOW_THREADS
    run_on_team(backward_element, &job, B, team, threads);
    Py_END_ALLOW_THREADS
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"available", py_available, METH_NOARGS, "Whether a variant of the kernel runs on this CPU."},
    {"isa", py_isa, METH_NOARGS, "The best variant this CPU runs: 'avx512', 'avx2' or None."},
    {"skin_place", py_skin_place, METH_VARARGS,
     "skin_place(B, N, K, table, idx, w, v, rot, c0, c1, s, canon, verts[, isa[, team, "
     "threads]]): raw pointers; isa 1 (AVX2: canon is (B, N, 3)) or 2 (AVX-512F: canon is "
     "(B, 3, N)), -1 (default) the best the CPU runs; team the address of GOMP_parallel "
     "(0: none) to share the batch out over threads threads."},
    {"available_f64", py_available_f64, METH_NOARGS,
     "Whether the float64 variant (AVX2 + FMA) runs on this CPU."},
    {"skin_place_f64", py_skin_place_f64, METH_VARARGS,
     "skin_place_f64(B, N, K, table, idx, w, v, rot, c0, c1, s, canon, verts[, team, "
     "threads]): raw pointers to float64 data (idx int32); canon and verts are (B, N, 3); "
     "team and threads as skin_place's."},
    {"skin_backward", py_skin_backward, METH_VARARGS,
     "skin_backward(B, N, K, J, f64, flat, idx, w, v, g, gb, gc, gn, grad_flat, grad_v[, "
     "team, threads]): the skinning's backward (AVX2 + FMA), raw pointers: flat and grad_flat "
     "(B * 12, J), v and grad_v (B, 3, N) contiguous (grad_v 0: not wanted), g element "
     "(b, i, n) at b gb + i gc + n gn; float64 when f64; team and threads as skin_place's."},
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
