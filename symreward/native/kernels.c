/* Fused CPU kernels for stacked two-hidden-layer MLPs (symreward.native, symreward.rl.fused).
 *
 * Everything here works on the flat parameter layout of symreward.rl.network.StackedMLP: six
 * segments W1 (n, I, H1), b1 (n, H1), W2 (n, H1, H2), b2 (n, H2), W3 (n, H2, O), b3 (n, O), each
 * row-major and contiguous over the n networks. Two ways to train:
 *  - around torch's bmm: torch does the three hidden-to-hidden matmuls of a group of agents, these
 *    kernels everything else in one pass per network (input layer, activations, output layer,
 *    losses, the other backward passes, per-agent clipping and Adam);
 *  - on AMX (the "AMX path" section at the end): one call trains agent after agent, the hidden
 *    matmuls on bf16 tiles, so each agent's data stays in cache.
 *
 * Plain C99: loops the compiler vectorises for the CPU it builds on, plus AVX-512 / AVX512-BF16 /
 * AMX intrinsics where those are available (#if guarded, with portable fallbacks). bf16 values
 * are stored as uint16_t (the upper half of an IEEE float32; round to nearest even, as torch).
 */
#define _GNU_SOURCE /* syscall() */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "common.h"

#define INLINE static inline __attribute__((always_inline))

/* The standard networks (STD_* in common.h: hidden 64-64, inputs 2, 4 or 6, outputs 2 or 3) get
 * their own copy of each kernel with the sizes as constants (fully unrolled inner loops, no
 * aliasing checks): about 2x faster. */
#define STD_IN(I) ((I) == 2 || (I) == 4 || (I) == 6)
#define STD_OUT(O) ((O) == 2 || (O) == 3)
#define STANDARD(n)                                                                                \
    (STD_IN((n)->I) && (n)->H1 == STD_H1 && (n)->H2 == STD_H2 && STD_OUT((n)->O))

/* The scratch arrays of each loop nest below, as X(name, floats) for nets of sizes
 * I -> H1 -> H2 -> O (an "X-macro": SIZE_DISPATCH declares, carves and passes them). */
#define RB 4 /* mlp_fwd_body's rows per block */
#define NO_ARRAYS(X, I, H1, H2, O)
#define HEAD_FWD_ARRAYS(X, I, H1, H2, O) X(w3t, (O) * (H2)) X(hrow, (H2))
#define MLP_FWD_ARRAYS(X, I, H1, H2, O)                                                            \
    X(h1, RB * (H1)) X(z, RB * (H2)) X(w, (H2)) X(w3t, (O) * (H2))
#define HEAD_BWD_ARRAYS(X, I, H1, H2, O)                                                           \
    X(w3t, (O) * (H2)) X(g3t, (O) * (H2)) X(gb, (H2)) X(dz, (H2))
#define HIDDEN1_BWD_ARRAYS(X, I, H1, H2, O) X(gw, (I) * (H1)) X(gb, (H1)) X(dz, (H1))

#define LOCAL_ARRAY_(name, floats) float name##_[floats];
#define CARVE_(name, floats) float *name##_ = cursor_; cursor_ += (floats);
#define ARG_(name, floats) name##_,
#define FLOATS_(name, floats) + (floats)

/* Run body(..., arrays..., I, H1, H2, O), the loop nest of an exported kernel, for the sizes of
 * net n: for a standard size (a dispatch table over (I, O), CartPole's first) with them as
 * constants and its ARRAYS as local arrays (a few kB, fixed), otherwise with n's sizes and the
 * arrays carved out of scratch, the caller's buffer of kernel_scratch_floats() floats. No stack
 * array depends on a size given at run time. */
#define SIZE_CASE_(n, I_, O_, ARRAYS, body, ...)                                                   \
    if ((n)->I == I_ && (n)->O == O_) {                                                            \
        ARRAYS(LOCAL_ARRAY_, I_, STD_H1, STD_H2, O_)                                               \
        body(__VA_ARGS__, ARRAYS(ARG_, I_, STD_H1, STD_H2, O_) I_, STD_H1, STD_H2, O_);            \
    } else
#define SIZE_DISPATCH(n, scratch, ARRAYS, body, ...)                                               \
    do {                                                                                           \
        if (STANDARD(n)) {                                                                         \
            SIZE_CASE_(n, 4, 2, ARRAYS, body, __VA_ARGS__)                                         \
            SIZE_CASE_(n, 2, 3, ARRAYS, body, __VA_ARGS__)                                         \
            SIZE_CASE_(n, 6, 3, ARRAYS, body, __VA_ARGS__)                                         \
            SIZE_CASE_(n, 2, 2, ARRAYS, body, __VA_ARGS__)                                         \
            SIZE_CASE_(n, 4, 3, ARRAYS, body, __VA_ARGS__)                                         \
            SIZE_CASE_(n, 6, 2, ARRAYS, body, __VA_ARGS__) {}                                      \
        } else {                                                                                   \
            const int64_t I_ = (n)->I, H1_ = (n)->H1, H2_ = (n)->H2, O_ = (n)->O;                  \
            float *cursor_ = (scratch);                                                            \
            (void)cursor_;                                                                         \
            ARRAYS(CARVE_, I_, H1_, H2_, O_)                                                       \
            body(__VA_ARGS__, ARRAYS(ARG_, I_, H1_, H2_, O_) I_, H1_, H2_, O_);                    \
        }                                                                                          \
    } while (0)

INLINE void act_row(float *h, const int64_t n, int act);
INLINE void f2bf_row(const float *src, uint16_t *dst, const int64_t n);

static inline float bf2f(uint16_t b) {
    uint32_t u = (uint32_t)b << 16;
    float f;
    memcpy(&f, &u, 4);
    return f;
}

static inline uint16_t f2bf(float f) {
    uint32_t u;
    memcpy(&u, &f, 4);
    if ((u & 0x7fffffffu) > 0x7f800000u) return (uint16_t)((u >> 16) | 0x40u); /* quiet NaN */
    u += 0x7fffu + ((u >> 16) & 1u);
    return (uint16_t)(u >> 16);
}

static inline float load(const void *p, int64_t i, int bf16) {
    return bf16 ? bf2f(((const uint16_t *)p)[i]) : ((const float *)p)[i];
}

static inline void store(void *p, int64_t i, float v, int bf16) {
    if (bf16) ((uint16_t *)p)[i] = f2bf(v);
    else ((float *)p)[i] = v;
}

/* tanh as a rational function (the float approximation Eigen uses: a 13/6 odd/even pair on
 * [-7.9, 7.9], exact to a few ulp; outside, +-1 in float). Branch-free, so loops vectorise. */
static inline float tanh_f(float x) {
    const float c = 7.90531110763549805f;
    float xc = x > c ? c : (x < -c ? -c : x);
    float x2 = xc * xc;
    float p = -2.76076847742355e-16f;
    p = p * x2 + 2.00018790482477e-13f;
    p = p * x2 + -8.60467152213735e-11f;
    p = p * x2 + 5.12229709037114e-08f;
    p = p * x2 + 1.48572235717979e-05f;
    p = p * x2 + 6.37261928875436e-04f;
    p = p * x2 + 4.89352455891786e-03f;
    p = p * xc;
    float q = 1.19825839466702e-06f;
    q = q * x2 + 1.18534705686654e-04f;
    q = q * x2 + 2.26843463243900e-03f;
    q = q * x2 + 4.89352518554385e-03f;
    float r = p / q;
    return fabsf(x) < 0.0004f ? x : r;
}

static inline float act_f(float x, int act) { return act == ACT_TANH ? tanh_f(x) : (x > 0.0f ? x : 0.0f); }

#if defined(__AVX512F__)
#include <immintrin.h>
/* tanh_f on 16 lanes, with the division done as a reciprocal estimate plus one Newton step
 * (relative error ~1e-8, below float precision): the division was the bottleneck. */
static inline __m512 tanh16(__m512 x) {
    const __m512 c = _mm512_set1_ps(7.90531110763549805f);
    const __m512 xc = _mm512_min_ps(_mm512_max_ps(x, _mm512_sub_ps(_mm512_setzero_ps(), c)), c);
    const __m512 x2 = _mm512_mul_ps(xc, xc);
    __m512 p = _mm512_set1_ps(-2.76076847742355e-16f);
    p = _mm512_fmadd_ps(p, x2, _mm512_set1_ps(2.00018790482477e-13f));
    p = _mm512_fmadd_ps(p, x2, _mm512_set1_ps(-8.60467152213735e-11f));
    p = _mm512_fmadd_ps(p, x2, _mm512_set1_ps(5.12229709037114e-08f));
    p = _mm512_fmadd_ps(p, x2, _mm512_set1_ps(1.48572235717979e-05f));
    p = _mm512_fmadd_ps(p, x2, _mm512_set1_ps(6.37261928875436e-04f));
    p = _mm512_fmadd_ps(p, x2, _mm512_set1_ps(4.89352455891786e-03f));
    p = _mm512_mul_ps(p, xc);
    __m512 q = _mm512_set1_ps(1.19825839466702e-06f);
    q = _mm512_fmadd_ps(q, x2, _mm512_set1_ps(1.18534705686654e-04f));
    q = _mm512_fmadd_ps(q, x2, _mm512_set1_ps(2.26843463243900e-03f));
    q = _mm512_fmadd_ps(q, x2, _mm512_set1_ps(4.89352518554385e-03f));
    __m512 r = _mm512_rcp14_ps(q);
    r = _mm512_mul_ps(r, _mm512_fnmadd_ps(q, r, _mm512_set1_ps(2.0f)));
    const __m512 t = _mm512_mul_ps(p, r);
    const __mmask16 tiny = _mm512_cmp_ps_mask(_mm512_abs_ps(x), _mm512_set1_ps(0.0004f), _CMP_LT_OQ);
    return _mm512_mask_blend_ps(tiny, t, x);
}
#endif

/* dst[i] = bf16(src[i]) for i < n (round to nearest even; AVX512-BF16 converts 16 at a time,
 * treating float denormals, below 1.2e-38, as zero) */
INLINE void f2bf_row(const float *src, uint16_t *dst, const int64_t n) {
    int64_t i = 0;
#if defined(__AVX512BF16__)
    for (; i + 16 <= n; i += 16)
        _mm256_storeu_si256((__m256i *)(dst + i), (__m256i)_mm512_cvtneps_pbh(_mm512_loadu_ps(src + i)));
#endif
    for (; i < n; i++) dst[i] = f2bf(src[i]);
}

/* h[i] = act(h[i]) for i < n */
INLINE void act_row(float *h, const int64_t n, int act) {
    if (act != ACT_TANH) {
        for (int64_t i = 0; i < n; i++) h[i] = h[i] > 0.0f ? h[i] : 0.0f;
        return;
    }
    int64_t i = 0;
#if defined(__AVX512F__)
    for (; i + 16 <= n; i += 16) _mm512_storeu_ps(h + i, tanh16(_mm512_loadu_ps(h + i)));
#endif
    for (; i < n; i++) h[i] = tanh_f(h[i]);
}

/* derivative of the activation, from its output h */
static inline float dact_f(float h, int act) { return act == ACT_TANH ? 1.0f - h * h : (h > 0.0f ? 1.0f : 0.0f); }

static inline float dot(const float *a, const float *b, int64_t n) {
    /* 16 partial sums: vectorises without -ffast-math (fixed summation order) */
    float acc[16] = {0};
    int64_t k = 0;
    for (; k + 16 <= n; k += 16)
        for (int j = 0; j < 16; j++) acc[j] += a[k + j] * b[k + j];
    float s = 0.0f;
    for (; k < n; k++) s += a[k] * b[k];
    for (int j = 0; j < 16; j++) s += acc[j];
    return s;
}

#if defined(__AVX512F__)
/* 64 activations in four registers: act, then stored fp32 (and bf16 when hb is not NULL) */
static inline void act_store64(__m512 v[4], int act, float *h, uint16_t *hb) {
    for (int q = 0; q < 4; q++) {
        v[q] = act == ACT_TANH ? tanh16(v[q]) : _mm512_max_ps(v[q], _mm512_setzero_ps());
        if (h) _mm512_storeu_ps(h + 16 * q, v[q]);
    }
    if (hb) {
#if defined(__AVX512BF16__)
        for (int q = 0; q < 4; q++)
            _mm256_storeu_si256((__m256i *)(hb + 16 * q), (__m256i)_mm512_cvtneps_pbh(v[q]));
#else
        float tmp[64];
        for (int q = 0; q < 4; q++) _mm512_storeu_ps(tmp + 16 * q, v[q]);
        for (int k = 0; k < 64; k++) hb[k] = f2bf(tmp[k]);
#endif
    }
}

/* The standard input layer (I -> 64, I = 2, 4 or 6: a constant where inlined) of one net with
 * its weights held in registers. */
INLINE void hidden1_std(const float *W, const float *b, const float *xb, int64_t x_row_stride,
                        int64_t M, int act, float *h1, uint16_t *h1b, const int64_t I) {
    __m512 w[6][4], bias[4];
    for (int q = 0; q < 4; q++) {
        bias[q] = _mm512_loadu_ps(b + 16 * q);
        for (int i = 0; i < I; i++) w[i][q] = _mm512_loadu_ps(W + i * 64 + 16 * q);
    }
    for (int64_t m = 0; m < M; m++) {
        const float *xr = xb + m * x_row_stride;
        __m512 acc[4] = {bias[0], bias[1], bias[2], bias[3]};
        for (int i = 0; i < I; i++) {
            const __m512 xv = _mm512_set1_ps(xr[i]);
            for (int q = 0; q < 4; q++) acc[q] = _mm512_fmadd_ps(xv, w[i][q], acc[q]);
        }
        act_store64(acc, act, h1 + m * 64, h1b ? h1b + m * 64 : NULL);
    }
}

/* The standard output layer (64 -> O, O = 2 or 3: a constant where inlined) of one net on z2
 * rows (fp32 or bf16). */
INLINE void head_std(const float *b2, const float *W3, const float *b3, const void *z2,
                     int z2_bf16, int64_t M, int act, float *h2, float *out, const int64_t O) {
    __m512 bias[4], c[3][4];
    float col[3][64];
    for (int k = 0; k < 64; k++)
        for (int o = 0; o < O; o++) col[o][k] = W3[O * k + o];
    for (int q = 0; q < 4; q++) {
        bias[q] = _mm512_loadu_ps(b2 + 16 * q);
        for (int o = 0; o < O; o++) c[o][q] = _mm512_loadu_ps(col[o] + 16 * q);
    }
    for (int64_t m = 0; m < M; m++) {
        __m512 v[4];
        for (int q = 0; q < 4; q++) {
            const __m512 z = z2_bf16
                ? _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(_mm256_loadu_si256(
                      (const __m256i *)((const uint16_t *)z2 + m * 64 + 16 * q))), 16))
                : _mm512_loadu_ps((const float *)z2 + m * 64 + 16 * q);
            v[q] = _mm512_add_ps(z, bias[q]);
        }
        act_store64(v, act, h2 ? h2 + m * 64 : NULL, NULL);
        for (int o = 0; o < O; o++) {
            __m512 so = _mm512_mul_ps(v[0], c[o][0]);
            for (int q = 1; q < 4; q++) so = _mm512_fmadd_ps(v[q], c[o][q], so);
            out[O * m + o] = b3[o] + _mm512_reduce_add_ps(so);
        }
    }
}
#endif

/* ---------------------------------------------------------------------------------------------
 * Input layer: h1 = act(x @ W1 + b1) for the nets of g (see nets_t in common.h).
 * h1 (nets, M, H1) fp32 (always, for the backward pass); h1b the same in bf16 when not NULL. */
INLINE void hidden1_fwd_body(const nets_t *g, float *h1, uint16_t *h1b, const int64_t I,
                             const int64_t H, const int64_t H2, const int64_t O) {
    (void)H2, (void)O;
    const mlp_t *n = g->net;
    const int64_t nets = g->nets, net0 = g->net0, net_step = g->net_step;
    const int64_t nets_per_in = g->nets_per_in, M = g->M;
    const int64_t x_block_stride = g->x_block_stride, x_row_stride = g->x_row_stride;
    const float *x = g->x;
    const int act = g->act;
    for (int64_t j = 0; j < nets; j++) {
        const int64_t p = net0 + j * net_step;
        const float *W = n->W1 + p * I * H, *b = n->b1 + p * H;
        const float *xb = x + (j / nets_per_in) * x_block_stride;
#if defined(__AVX512F__)
        if (STD_IN(I) && H == 64) {
            hidden1_std(W, b, xb, x_row_stride, M, act, h1 + j * M * H, h1b ? h1b + j * M * H : NULL,
                        I);
            continue;
        }
#endif
        for (int64_t m = 0; m < M; m++) {
            const float *xr = xb + m * x_row_stride;
            float *hr = h1 + (j * M + m) * H;
            for (int64_t o = 0; o < H; o++) hr[o] = b[o];
            for (int64_t i = 0; i < I; i++) {
                const float xv = xr[i];
                const float *w = W + i * H;
                for (int64_t o = 0; o < H; o++) hr[o] += xv * w[o];
            }
            act_row(hr, H, act);
            if (h1b) {
                uint16_t *hb = h1b + (j * M + m) * H;
                f2bf_row(hr, hb, H);
            }
        }
    }
}

void hidden1_fwd(const nets_t *g, float *h1, uint16_t *h1b) {
    SIZE_DISPATCH(g->net, g->scratch, NO_ARRAYS, hidden1_fwd_body, g, h1, h1b);
}

/* Output layer after torch's hidden matmul: h2 = act(z2 + b2), out = h2 @ W3 + b3 for the nets
 * of g (its x, nets_per_in unused). z2 (nets, M, H2) fp32 or bf16; h2 (nets, M, H2) fp32 or
 * NULL; out (nets, M, O). Scratch: w3t (O, H2) W3 transposed, hrow (H2) one row of h2. */
INLINE void head_fwd_body(const nets_t *g, const void *z2, int z2_bf16, float *h2, float *out,
                          float *restrict w3t, float *restrict hr_local, const int64_t I,
                          const int64_t H1, const int64_t H, const int64_t O) {
    (void)I, (void)H1;
    const mlp_t *n = g->net;
    const int64_t nets = g->nets, net0 = g->net0, net_step = g->net_step, M = g->M;
    const int act = g->act;
    for (int64_t j = 0; j < nets; j++) {
        const int64_t p = net0 + j * net_step;
        const float *b2 = n->b2 + p * H, *W3 = n->W3 + p * H * O, *b3 = n->b3 + p * O;
#if defined(__AVX512F__)
        if (H == 64 && STD_OUT(O)) {
            const void *z = z2_bf16 ? (const void *)((const uint16_t *)z2 + j * M * H)
                                    : (const void *)((const float *)z2 + j * M * H);
            head_std(b2, W3, b3, z, z2_bf16, M, act, h2 ? h2 + j * M * H : NULL, out + j * M * O,
                     O);
            continue;
        }
#endif
        for (int64_t k = 0; k < H; k++)
            for (int64_t o = 0; o < O; o++) w3t[o * H + k] = W3[k * O + o];
        for (int64_t m = 0; m < M; m++) {
            const int64_t row = (j * M + m) * H;
            float *hr = h2 ? h2 + row : hr_local;
            if (z2_bf16) {
                const uint16_t *z = (const uint16_t *)z2 + row;
                for (int64_t k = 0; k < H; k++) hr[k] = bf2f(z[k]) + b2[k];
            } else {
                const float *z = (const float *)z2 + row;
                for (int64_t k = 0; k < H; k++) hr[k] = z[k] + b2[k];
            }
            act_row(hr, H, act);
            for (int64_t o = 0; o < O; o++) out[(j * M + m) * O + o] = b3[o] + dot(hr, w3t + o * H, H);
        }
    }
}

void head_fwd(const nets_t *g, const void *z2, int z2_bf16, float *h2, float *out) {
    SIZE_DISPATCH(g->net, g->scratch, HEAD_FWD_ARRAYS, head_fwd_body, g, z2, z2_bf16, h2, out);
}

/* Whole forward pass in fp32 for small M (rollouts) of the nets of g: out (nets, M, O).
 * W2b: when not NULL, the hidden matmul uses these bf16 weights (n, H1, H2) and bf16-rounded h1,
 * accumulates in fp32 and, with round_z2, rounds z2 to bf16: what the bf16 training path computes
 * (torch's bf16 bmm rounds its output; the AMX path keeps it in fp32).
 * Rows go in blocks of RB so that each row of W2 is loaded (and converted) once per block.
 * Scratch: h1 (RB, H1) and z (RB, H2) of a block of rows, w a row of W2, w3t W3 transposed. */
INLINE void mlp_fwd_body(const nets_t *g, const uint16_t *W2b, int round_z2, float *out,
                         float *restrict h1, float *restrict z, float *restrict w,
                         float *restrict w3t, const int64_t I, const int64_t H1, const int64_t H2,
                         const int64_t O) {
    const mlp_t *n = g->net;
    const int64_t nets = g->nets, net0 = g->net0, net_step = g->net_step;
    const int64_t nets_per_in = g->nets_per_in, M = g->M;
    const int64_t x_block_stride = g->x_block_stride, x_row_stride = g->x_row_stride;
    const float *x = g->x;
    const int act = g->act;
    for (int64_t j = 0; j < nets; j++) {
        const int64_t p = net0 + j * net_step;
        const float *W1 = n->W1 + p * I * H1, *b1 = n->b1 + p * H1;
        const float *W2 = n->W2 + p * H1 * H2, *b2 = n->b2 + p * H2;
        const uint16_t *W2h = W2b ? W2b + p * H1 * H2 : NULL;
        const float *W3 = n->W3 + p * H2 * O, *b3 = n->b3 + p * O;
        const float *xb = x + (j / nets_per_in) * x_block_stride;
        for (int64_t k = 0; k < H2; k++)
            for (int64_t o = 0; o < O; o++) w3t[o * H2 + k] = W3[k * O + o];
        for (int64_t m0 = 0; m0 < M; m0 += RB) {
            const int64_t R = M - m0 < RB ? M - m0 : RB;
            for (int64_t r = 0; r < R; r++) {
                const float *xr = xb + (m0 + r) * x_row_stride;
                for (int64_t o = 0; o < H1; o++) h1[r * H1 + o] = b1[o];
                for (int64_t i = 0; i < I; i++) {
                    const float xv = xr[i];
                    for (int64_t o = 0; o < H1; o++) h1[r * H1 + o] += xv * W1[i * H1 + o];
                }
                act_row(h1 + r * H1, H1, act);
                if (W2h)
                    for (int64_t o = 0; o < H1; o++) h1[r * H1 + o] = bf2f(f2bf(h1[r * H1 + o]));
                for (int64_t o = 0; o < H2; o++) z[r * H2 + o] = 0.0f;
            }
            for (int64_t i = 0; i < H1; i++) {
                if (W2h)
                    for (int64_t o = 0; o < H2; o++) w[o] = bf2f(W2h[i * H2 + o]);
                else
                    for (int64_t o = 0; o < H2; o++) w[o] = W2[i * H2 + o];
                for (int64_t r = 0; r < R; r++) {
                    const float hv = h1[r * H1 + i];
                    for (int64_t o = 0; o < H2; o++) z[r * H2 + o] += hv * w[o];
                }
            }
            for (int64_t r = 0; r < R; r++) {
                if (W2h && round_z2)
                    for (int64_t o = 0; o < H2; o++) z[r * H2 + o] = bf2f(f2bf(z[r * H2 + o]));
                for (int64_t o = 0; o < H2; o++) z[r * H2 + o] += b2[o];
                act_row(z + r * H2, H2, act);
                for (int64_t o = 0; o < O; o++)
                    out[(j * M + m0 + r) * O + o] = b3[o] + dot(z + r * H2, w3t + o * H2, H2);
            }
        }
    }
}

void mlp_fwd(const nets_t *g, const uint16_t *W2b, int round_z2, float *out) {
    SIZE_DISPATCH(g->net, g->scratch, MLP_FWD_ARRAYS, mlp_fwd_body, g, W2b, round_z2, out);
}

/* ---------------------------------------------------------------------------------------------
 * Backward through the output layer of one net, given dout (M, O) = d loss / d out:
 * gW3 (H2, O) and gb3 (O) are overwritten, dz2 (M, H2) = (dout @ W3^T) * act'(h2) is written
 * (fp32 or bf16) and gb2 (H2) = sum_m dz2. Scratch (HEAD_BWD_ARRAYS): W3 transposed and its
 * gradient (O, H2), gb2 and one row of dz2 (H2). */
#if defined(__AVX512F__)
/* head_bwd_net for H = 64, O = 2 or 3 (a constant where inlined) with every accumulator in
 * registers */
INLINE void head_bwd_std(int64_t M, const float *h2, const float *dout, const float *W3, int act,
                         float *gW3, float *gb3, void *dz2, int dz2_bf16, float *gb2,
                         const int64_t O) {
    __m512 w[3][4], g[3][4], gb[4];
    float col[3][64];
    for (int k = 0; k < 64; k++)
        for (int o = 0; o < O; o++) col[o][k] = W3[O * k + o];
    for (int q = 0; q < 4; q++) {
        for (int o = 0; o < O; o++) {
            w[o][q] = _mm512_loadu_ps(col[o] + 16 * q);
            g[o][q] = _mm512_setzero_ps();
        }
        gb[q] = _mm512_setzero_ps();
    }
    float bsum[3] = {0.0f, 0.0f, 0.0f};
    const __m512 one = _mm512_set1_ps(1.0f), zero = _mm512_setzero_ps();
    for (int64_t m = 0; m < M; m++) {
        __m512 vd[3];
        for (int o = 0; o < O; o++) {
            const float d = dout[O * m + o];
            bsum[o] += d;
            vd[o] = _mm512_set1_ps(d);
        }
        __m512 dz[4];
        for (int q = 0; q < 4; q++) {
            const __m512 h = _mm512_loadu_ps(h2 + m * 64 + 16 * q);
            for (int o = 0; o < O; o++) g[o][q] = _mm512_fmadd_ps(vd[o], h, g[o][q]);
            __m512 dh = _mm512_mul_ps(vd[0], w[0][q]);
            for (int o = 1; o < O; o++) dh = _mm512_fmadd_ps(vd[o], w[o][q], dh);
            const __m512 da = act == ACT_TANH ? _mm512_fnmadd_ps(h, h, one)
                                              : _mm512_mask_blend_ps(_mm512_cmp_ps_mask(h, zero, _CMP_GT_OQ), zero, one);
            dz[q] = _mm512_mul_ps(dh, da);
            gb[q] = _mm512_add_ps(gb[q], dz[q]);
            if (!dz2_bf16) _mm512_storeu_ps((float *)dz2 + m * 64 + 16 * q, dz[q]);
        }
        if (dz2_bf16) {
            float tmp[64];
            for (int q = 0; q < 4; q++) _mm512_storeu_ps(tmp + 16 * q, dz[q]);
            f2bf_row(tmp, (uint16_t *)dz2 + m * 64, 64);
        }
    }
    float t[3][64];
    for (int q = 0; q < 4; q++) {
        for (int o = 0; o < O; o++) _mm512_storeu_ps(t[o] + 16 * q, g[o][q]);
        _mm512_storeu_ps(gb2 + 16 * q, gb[q]);
    }
    for (int k = 0; k < 64; k++)
        for (int o = 0; o < O; o++) gW3[O * k + o] = t[o][k];
    for (int o = 0; o < O; o++) gb3[o] = bsum[o];
}
#endif

INLINE void head_bwd_net(int64_t M, int64_t H, int64_t O, const float *h2, const float *dout,
                         const float *W3, int act, float *gW3, float *gb3, void *dz2, int dz2_bf16,
                         float *gb2, float *restrict w3t, float *restrict g3t,
                         float *restrict gb, float *restrict dz) {
#if defined(__AVX512F__)
    if (H == 64 && STD_OUT(O)) {
        head_bwd_std(M, h2, dout, W3, act, gW3, gb3, dz2, dz2_bf16, gb2, O);
        return;
    }
#endif
    for (int64_t k = 0; k < H; k++)
        for (int64_t o = 0; o < O; o++) w3t[o * H + k] = W3[k * O + o];
    for (int64_t i = 0; i < O * H; i++) g3t[i] = 0.0f;
    for (int64_t k = 0; k < H; k++) gb[k] = 0.0f;
    for (int64_t o = 0; o < O; o++) gb3[o] = 0.0f;
    for (int64_t m = 0; m < M; m++) {
        const float *hr = h2 + m * H;
        const float *dr = dout + m * O;
        for (int64_t k = 0; k < H; k++) dz[k] = 0.0f;
        for (int64_t o = 0; o < O; o++) {
            const float d = dr[o];
            gb3[o] += d;
            float *g = g3t + o * H;
            const float *w = w3t + o * H;
            for (int64_t k = 0; k < H; k++) {
                g[k] += d * hr[k];
                dz[k] += d * w[k];
            }
        }
        for (int64_t k = 0; k < H; k++) {
            dz[k] *= dact_f(hr[k], act);
            gb[k] += dz[k];
        }
        if (dz2_bf16) {
            uint16_t *out = (uint16_t *)dz2 + m * H;
            f2bf_row(dz, out, H);
        } else {
            memcpy((float *)dz2 + m * H, dz, sizeof(float) * H);
        }
    }
    for (int64_t k = 0; k < H; k++)
        for (int64_t o = 0; o < O; o++) gW3[k * O + o] = g3t[o * H + k];
    memcpy(gb2, gb, sizeof(float) * H);
}

static inline float softplus_f(float d) { return d > 20.0f ? d : log1pf(expf(d)); }

/* PPO loss of one agent's minibatch and its gradient with respect to the two networks' outputs.
 * rows: row m at rows + m * PPO_ROW_FLOATS(I) (columns: see ppo_column and PPO_COL in
 * common.h; the action is an index 0..O-1); oa, oc (M, O): actor and critic outputs (the value
 * is the critic's output 0). Two actions: the thesis's Bernoulli form on logit1 - logit0; more:
 * a categorical distribution over softmax(oa), the same loss. Writes adv (M, the advantages used), dact, dcrit (M, O) and stats[0..2]:
 * loss, value loss, entropy (means over the minibatch). */
INLINE void ppo_loss_rows(const float *rows, int64_t M, const float *oa, const float *oc,
                          const ppo_coef_t *c, float *adv, float *dact, float *dcrit,
                          float *stats, const int64_t I, const int64_t O) {
    const float inv_m = 1.0f / (float)M, cc = c->clip_coef;
    const int64_t row = PPO_ROW_FLOATS(I);
    for (int64_t m = 0; m < M; m++) adv[m] = rows[m * row + PPO_COL(PPO_ADVANTAGE, I)];
    if (c->norm_adv) {
        double s = 0.0, s2 = 0.0;
        for (int64_t m = 0; m < M; m++) s += adv[m];
        const double mean = s / (double)M;
        for (int64_t m = 0; m < M; m++) s2 += (adv[m] - mean) * (adv[m] - mean);
        const double sd = M > 1 ? sqrt(s2 / (double)(M - 1)) : NAN; /* torch.std: unbiased */
        for (int64_t m = 0; m < M; m++) adv[m] = (float)((adv[m] - mean) / (sd + 1e-8));
    }
    double pg_sum = 0.0, v_sum = 0.0, ent_sum = 0.0;
    for (int64_t m = 0; m < M; m++) {
        const float *r = rows + m * row;
        const float a = r[PPO_COL(PPO_ACTION, I)], old_logp = r[PPO_COL(PPO_LOGPROB, I)];
        const float ret = r[PPO_COL(PPO_RETURN, I)], old_v = r[PPO_COL(PPO_VALUE, I)];
        const float *l = oa + m * O, v = oc[m * O + 0];
        float *da = dact + m * O;
        /* two actions: the Bernoulli form of the thesis's code (d = logit1 - logit0); more: a
         * categorical over softmax(l), the same loss (its gradient is derived in the same way) */
        if (O == 2) {
            const float d = l[1] - l[0];
            const float logp0 = -softplus_f(d), logp1 = d + logp0;
            const float p1 = 1.0f / (1.0f + expf(-d)), p0 = 1.0f - p1;
            const float new_logp = logp0 + a * d;
            ent_sum += -(p0 * logp0 + p1 * logp1);
            const float ratio = expf(new_logp - old_logp);
            const float rc = ratio < 1.0f - cc ? 1.0f - cc : (ratio > 1.0f + cc ? 1.0f + cc : ratio);
            const float pg1 = -adv[m] * ratio, pg2 = -adv[m] * rc;
            pg_sum += pg1 > pg2 ? pg1 : pg2;
            const float g_logp = (pg1 >= pg2 ? -adv[m] : 0.0f) * ratio * inv_m;
            const float g_d = g_logp * (a - p1) + (c->ent_coef * inv_m) * (p0 * p1 * d);
            for (int64_t o = 0; o < O; o++) da[o] = 0.0f;
            da[0] = -g_d;
            da[1] = g_d;
        } else {
            float mx = l[0];
            for (int64_t o = 1; o < O; o++) mx = l[o] > mx ? l[o] : mx;
            float se = 0.0f;
            for (int64_t o = 0; o < O; o++) se += expf(l[o] - mx);
            const float logz = mx + logf(se);
            int64_t ai = (int64_t)(a + 0.5f);
            ai = ai < 0 ? 0 : (ai >= O ? O - 1 : ai);
            const float new_logp = l[ai] - logz;
            float ent = 0.0f;
            for (int64_t o = 0; o < O; o++) {
                const float lp = l[o] - logz;
                ent -= expf(lp) * lp;
            }
            ent_sum += ent;
            const float ratio = expf(new_logp - old_logp);
            const float rc = ratio < 1.0f - cc ? 1.0f - cc : (ratio > 1.0f + cc ? 1.0f + cc : ratio);
            const float pg1 = -adv[m] * ratio, pg2 = -adv[m] * rc;
            pg_sum += pg1 > pg2 ? pg1 : pg2;
            const float g_logp = (pg1 >= pg2 ? -adv[m] : 0.0f) * ratio * inv_m;
            const float ge = c->ent_coef * inv_m;
            /* d logp_a / d l_o = [o == a] - p_o; d entropy / d l_o = -p_o (logp_o + entropy) */
            for (int64_t o = 0; o < O; o++) {
                const float lp = l[o] - logz, po = expf(lp);
                da[o] = g_logp * ((o == ai ? 1.0f : 0.0f) - po) + ge * (po * (lp + ent));
            }
        }
        const float diff = v - ret;
        float g_v;
        if (c->clip_vloss) {
            const float dv = v - old_v;
            const float dvc = dv < -cc ? -cc : (dv > cc ? cc : dv);
            const float diff_c = old_v + dvc - ret;
            const float su = diff * diff, sc = diff_c * diff_c;
            v_sum += 0.5 * (su > sc ? su : sc);
            g_v = su >= sc ? diff : diff_c * (fabsf(dv) <= cc ? 1.0f : 0.0f);
        } else {
            v_sum += 0.5 * diff * diff;
            g_v = diff;
        }
        g_v *= c->vf_coef * inv_m;
        for (int64_t o = 0; o < O; o++) dcrit[m * O + o] = 0.0f;
        dcrit[m * O + 0] = g_v;
    }
    const float pg = (float)(pg_sum / M), vl = (float)(v_sum / M), en = (float)(ent_sum / M);
    stats[0] = pg - c->ent_coef * en + c->vf_coef * vl;
    stats[1] = vl;
    stats[2] = en;
}

/* PPO loss of the agents of l (actor = net 2a, critic = net 2a+1; see loss_t in common.h and
 * ppo_loss_rows) and its backward pass to the hidden layer: h2, out, dz2 are (2K, M, .).
 * l->scratch: the rows' scratch (LOSS_ROWS_FLOATS); the other four: head_bwd_net's. */
INLINE void ppo_loss_bwd_body(const loss_t *l, const ppo_coef_t *c, float *w3t, float *g3t,
                              float *gb, float *dz, const int64_t I, const int64_t H1,
                              const int64_t H, const int64_t O) {
    (void)H1;
    const mlp_t *n = l->net, *g = l->grad;
    const int64_t a0 = l->a0, K = l->K, M = l->M, mb_agent_stride = l->agent_stride;
    const float *mb = l->rows, *h2 = l->h2, *out = l->out;
    void *dz2 = l->dz2;
    const int dz2_bf16 = l->dz2_bf16, act = l->act;
    float *adv = l->scratch, *dact = adv + M, *dcrit = dact + M * O;
    for (int64_t k = 0; k < K; k++) {
        const int64_t ja = 2 * k, jc = 2 * k + 1; /* local net indices */
        ppo_loss_rows(mb + k * mb_agent_stride, M, out + ja * M * O, out + jc * M * O, c, adv,
                      dact, dcrit, l->stats + 3 * k, I, O);
        const int64_t nets[2] = {ja, jc};
        const float *douts[2] = {dact, dcrit};
        for (int t = 0; t < 2; t++) {
            const int64_t jl = nets[t], p = 2 * a0 + jl;
            const int64_t zoff = jl * M * H;
            void *dzn = dz2_bf16 ? (void *)((uint16_t *)dz2 + zoff) : (void *)((float *)dz2 + zoff);
            head_bwd_net(M, H, O, h2 + zoff, douts[t], n->W3 + p * H * O, act, g->W3 + p * H * O,
                         g->b3 + p * O, dzn, dz2_bf16, g->b2 + p * H, w3t, g3t, gb, dz);
        }
    }
}

void ppo_loss_bwd(const loss_t *l, const ppo_coef_t *c) {
    SIZE_DISPATCH(l->net, l->scratch + LOSS_ROWS_FLOATS(l->M, l->net->O), HEAD_BWD_ARRAYS,
                  ppo_loss_bwd_body, l, c);
}

/* DQN TD loss of one agent's batch and its gradient with respect to the Q-values.
 * rows: row m at rows + m * DQN_ROW_FLOATS(I) (columns: see dqn_column and DQN_COL in common.h;
 * the action is an index 0..O-1); q (M, O) online
 * Q-values, t (M, O) target Q-values of next_obs. beta: 0 for the squared error (mean of
 * err^2), > 0 for torch's smooth_l1_loss with that beta (SB3's DQN loss: 0.5 err^2 / beta where
 * |err| < beta, |err| - 0.5 beta elsewhere). Writes dout (M, O), stats[0..1]: TD loss, mean Q
 * of the taken actions. */
INLINE void dqn_loss_rows(const float *rows, int64_t M, const float *q, const float *t,
                          float gamma, float beta, float *dout, float *stats, const int64_t I,
                          const int64_t O) {
    const int64_t row = DQN_ROW_FLOATS(I);
    double l_sum = 0.0, q_sum = 0.0;
    for (int64_t m = 0; m < M; m++) {
        const float *r = rows + m * row;
        const float *tm = t + m * O, *qm = q + m * O;
        float tmax = tm[0];
        for (int64_t o = 1; o < O; o++) tmax = tm[o] > tmax ? tm[o] : tmax;
        const float target =
            r[DQN_COL(DQN_REWARD, I)] + gamma * tmax * (1.0f - r[DQN_COL(DQN_TERMINATED, I)]);
        int64_t a = (int64_t)(r[DQN_COL(DQN_ACTION, I)] + 0.5f); /* an index 0..O-1 */
        a = a < 0 ? 0 : (a >= O ? O - 1 : a);
        const float err = qm[a] - target;
        float g;
        if (beta <= 0.0f) {
            l_sum += (double)err * err;
            g = err * 2.0f;
        } else if (fabsf(err) < beta) {
            l_sum += 0.5 * (double)err * err / beta;
            g = err / beta;
        } else {
            l_sum += fabs((double)err) - 0.5 * (double)beta;
            g = err > 0.0f ? 1.0f : -1.0f;
        }
        q_sum += qm[a];
        for (int64_t o = 0; o < O; o++) dout[m * O + o] = 0.0f;
        dout[m * O + a] = g / (float)M;
    }
    stats[0] = (float)(l_sum / M);
    stats[1] = (float)(q_sum / M);
}

/* DQN TD loss of the agents of l (net a; see loss_t in common.h and dqn_loss_rows) and its
 * backward pass to the hidden layer; tout (K, M, O): the target nets' outputs on the next
 * observations. Scratch as in ppo_loss_bwd_body. */
INLINE void dqn_loss_bwd_body(const loss_t *l, const float *tout, float gamma, float beta,
                              float *w3t,
                              float *g3t, float *gb, float *dz, const int64_t I, const int64_t H1,
                              const int64_t H, const int64_t O) {
    (void)H1;
    const mlp_t *n = l->net, *g = l->grad;
    const int64_t a0 = l->a0, K = l->K, M = l->M, batch_agent_stride = l->agent_stride;
    const float *batch = l->rows, *h2 = l->h2, *out = l->out;
    void *dz2 = l->dz2;
    const int dz2_bf16 = l->dz2_bf16, act = l->act;
    float *dout = l->scratch;
    for (int64_t k = 0; k < K; k++) {
        dqn_loss_rows(batch + k * batch_agent_stride, M, out + k * M * O, tout + k * M * O, gamma,
                      beta, dout, l->stats + 2 * k, I, O);
        const int64_t p = a0 + k, zoff = k * M * H;
        void *dzn = dz2_bf16 ? (void *)((uint16_t *)dz2 + zoff) : (void *)((float *)dz2 + zoff);
        head_bwd_net(M, H, O, h2 + zoff, dout, n->W3 + p * H * O, act, g->W3 + p * H * O,
                     g->b3 + p * O, dzn, dz2_bf16, g->b2 + p * H, w3t, g3t, gb, dz);
    }
}

void dqn_loss_bwd(const loss_t *l, const float *target_out, float gamma, float beta) {
    SIZE_DISPATCH(l->net, l->scratch + LOSS_ROWS_FLOATS(l->M, l->net->O), HEAD_BWD_ARRAYS,
                  dqn_loss_bwd_body, l, target_out, gamma, beta);
}

#if defined(__AVX512F__)
/* hidden1_bwd_body for I = 2, 4 or 6 (a constant where inlined), H = 64 of one net,
 * accumulators in registers */
INLINE void hidden1_bwd_std(int64_t M, const float *xb, int64_t x_row_stride, const float *h1,
                            const void *dh1, int dh1_bf16, int act, float *gW1, float *gb1,
                            const int64_t I) {
    __m512 gw[6][4], gb[4];
    const __m512 one = _mm512_set1_ps(1.0f), zero = _mm512_setzero_ps();
    for (int q = 0; q < 4; q++) {
        gb[q] = zero;
        for (int i = 0; i < I; i++) gw[i][q] = zero;
    }
    for (int64_t m = 0; m < M; m++) {
        const float *xr = xb + m * x_row_stride;
        __m512 xv[6];
        for (int i = 0; i < I; i++) xv[i] = _mm512_set1_ps(xr[i]);
        for (int q = 0; q < 4; q++) {
            const __m512 h = _mm512_loadu_ps(h1 + m * 64 + 16 * q);
            const __m512 d = dh1_bf16
                ? _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(_mm256_loadu_si256(
                      (const __m256i *)((const uint16_t *)dh1 + m * 64 + 16 * q))), 16))
                : _mm512_loadu_ps((const float *)dh1 + m * 64 + 16 * q);
            const __m512 da = act == ACT_TANH ? _mm512_fnmadd_ps(h, h, one)
                                              : _mm512_mask_blend_ps(_mm512_cmp_ps_mask(h, zero, _CMP_GT_OQ), zero, one);
            const __m512 dz = _mm512_mul_ps(d, da);
            gb[q] = _mm512_add_ps(gb[q], dz);
            for (int i = 0; i < I; i++) gw[i][q] = _mm512_fmadd_ps(xv[i], dz, gw[i][q]);
        }
    }
    for (int q = 0; q < 4; q++) {
        _mm512_storeu_ps(gb1 + 16 * q, gb[q]);
        for (int i = 0; i < I; i++) _mm512_storeu_ps(gW1 + i * 64 + 16 * q, gw[i][q]);
    }
}
#endif

/* Backward through the input layer of the nets of ng: dz1 = dh1 * act'(h1), gb1 = sum_m dz1,
 * gW1 = x^T dz1 into g. h1, dh1 (nets, M, H1). Scratch: gW1 (I, H1), gb1 and one row of dz1. */
INLINE void hidden1_bwd_body(const nets_t *ng, const mlp_t *g, const float *h1, const void *dh1,
                             int dh1_bf16, float *restrict gw, float *restrict gb,
                             float *restrict dz, const int64_t I, const int64_t H,
                             const int64_t H2, const int64_t O) {
    (void)H2, (void)O;
    const int64_t nets = ng->nets, net0 = ng->net0, net_step = ng->net_step;
    const int64_t nets_per_in = ng->nets_per_in, M = ng->M;
    const int64_t x_block_stride = ng->x_block_stride, x_row_stride = ng->x_row_stride;
    const float *x = ng->x;
    const int act = ng->act;
    for (int64_t j = 0; j < nets; j++) {
        const int64_t p = net0 + j * net_step;
        const float *xb = x + (j / nets_per_in) * x_block_stride;
#if defined(__AVX512F__)
        if (STD_IN(I) && H == 64) {
            const void *d = dh1_bf16 ? (const void *)((const uint16_t *)dh1 + j * M * H)
                                     : (const void *)((const float *)dh1 + j * M * H);
            hidden1_bwd_std(M, xb, x_row_stride, h1 + j * M * H, d, dh1_bf16, act,
                            g->W1 + p * I * H, g->b1 + p * H, I);
            continue;
        }
#endif
        for (int64_t i = 0; i < I * H; i++) gw[i] = 0.0f;
        for (int64_t o = 0; o < H; o++) gb[o] = 0.0f;
        for (int64_t m = 0; m < M; m++) {
            const int64_t row = (j * M + m) * H;
            const float *hr = h1 + row;
            if (dh1_bf16) {
                const uint16_t *d = (const uint16_t *)dh1 + row;
                for (int64_t o = 0; o < H; o++) dz[o] = bf2f(d[o]) * dact_f(hr[o], act);
            } else {
                const float *d = (const float *)dh1 + row;
                for (int64_t o = 0; o < H; o++) dz[o] = d[o] * dact_f(hr[o], act);
            }
            for (int64_t o = 0; o < H; o++) gb[o] += dz[o];
            const float *xr = xb + m * x_row_stride;
            for (int64_t i = 0; i < I; i++) {
                const float xv = xr[i];
                float *gwi = gw + i * H;
                for (int64_t o = 0; o < H; o++) gwi[o] += xv * dz[o];
            }
        }
        memcpy(g->W1 + p * I * H, gw, sizeof(float) * I * H);
        memcpy(g->b1 + p * H, gb, sizeof(float) * H);
    }
}

void hidden1_bwd(const nets_t *g, const mlp_t *grad, const float *h1, const void *dh1,
                 int dh1_bf16) {
    SIZE_DISPATCH(g->net, g->scratch, HIDDEN1_BWD_ARRAYS, hidden1_bwd_body, g, grad, h1, dh1,
                  dh1_bf16);
}

/* ---------------------------------------------------------------------------------------------
 * Per-agent gradient clipping and Adam for agents a0..a0+K-1 of t (see trainer_t in common.h),
 * each owning nets_per_agent consecutive nets. gW2 (K * nets_per_agent, H1, H2), fp32 or bf16,
 * is the hidden-layer weight gradient from torch; it is copied into t->G first (NULL: it is
 * there already). torch semantics: clip_grad_norm_ per agent (coef = max_norm / (norm + 1e-6),
 * at most 1; no clipping when max_norm <= 0), then Adam (lerp first moment, denom =
 * sqrt(v) / sqrt(1 - b2^t) + eps; the clipped gradient is not written back; with h->decay != 1
 * the parameters are first multiplied by it, torch's AdamW). Afterwards the
 * copies of W2 that t keeps are refreshed (see write_shadows). norms (K) receives the pre-clip
 * norms. */
static float seg_sq(const float *p, int64_t len) { return dot(p, p, len); }

static void adam_seg(float *p, float *gr, float *m, float *v, int64_t len, float coef,
                     float one_m_b1, float b2, float one_m_b2, float step_size, float bc2_sqrt,
                     float eps, float decay) {
    if (decay != 1.0f) /* AdamW (torch order: decay first, then the Adam update) */
        for (int64_t i = 0; i < len; i++) p[i] *= decay;
    for (int64_t i = 0; i < len; i++) {
        const float gg = gr[i] * coef; /* the clipped gradient is not stored back: unused */
        const float mi = m[i] + one_m_b1 * (gg - m[i]);
        const float vi = b2 * v[i] + one_m_b2 * gg * gg;
        m[i] = mi;
        v[i] = vi;
        p[i] -= step_size * mi / (sqrtf(vi) / bc2_sqrt + eps);
    }
}

/* VNNI layout of a (K, N) bf16 matrix for AMX: element (k, n) at (k / 2) * 2N + 2n + k % 2. */
static inline int64_t vnni(int64_t k, int64_t n, int64_t N) { return (k >> 1) * 2 * N + 2 * n + (k & 1); }

/* Each copy in its own loop nest, written in order (scattered writes are slow): row-major bf16
 * W2b first, then from it the transposed bf16 and the two VNNI operands (which is why those need
 * W2b: without it only the fp32 transpose is written), and the fp32 transpose from W. */
INLINE void write_shadows_body(const float *restrict W, int64_t base, uint16_t *restrict W2b,
                               uint16_t *restrict W2tb, float *restrict W2t,
                               uint16_t *restrict W2v, uint16_t *restrict W2tv, const int64_t H1,
                               const int64_t H2) {
    if (W2t)
        for (int64_t o = 0; o < H2; o++)
            for (int64_t i = 0; i < H1; i++) W2t[base + o * H1 + i] = W[i * H2 + o];
    if (!W2b) return;
    f2bf_row(W, W2b + base, H1 * H2);
    const uint16_t *wb = W2b + base;
    if (W2tb)
        for (int64_t o = 0; o < H2; o++)
            for (int64_t i = 0; i < H1; i++) W2tb[base + o * H1 + i] = wb[i * H2 + o];
    if (W2v) /* (H1, H2) operand: rows 2r and 2r + 1 interleaved */
        for (int64_t r = 0; r < H1 / 2; r++) {
            uint16_t *out = W2v + base + r * 2 * H2;
            const uint16_t *a = wb + 2 * r * H2, *b = a + H2;
            for (int64_t o = 0; o < H2; o++) {
                out[2 * o] = a[o];
                out[2 * o + 1] = b[o];
            }
        }
    if (W2tv) /* (H2, H1) operand of W2^T: columns 2r and 2r + 1 of W2 interleaved */
        for (int64_t r = 0; r < H2 / 2; r++) {
            uint16_t *out = W2tv + base + r * 2 * H1;
            for (int64_t i = 0; i < H1; i++) {
                out[2 * i] = wb[i * H2 + 2 * r];
                out[2 * i + 1] = wb[i * H2 + 2 * r + 1];
            }
        }
}

/* The W2 copies that t keeps, of net p, from its fp32 weights. */
static void write_shadows(const trainer_t *t, int64_t p) {
    const int64_t H1 = t->P->H1, H2 = t->P->H2;
    const float *W = t->P->W2 + p * H1 * H2;
    if (H1 == STD_H1 && H2 == STD_H2)
        write_shadows_body(W, p * STD_H1 * STD_H2, t->W2b, t->W2tb, t->W2t, t->W2v, t->W2tv, STD_H1,
                           STD_H2);
    else
        write_shadows_body(W, p * H1 * H2, t->W2b, t->W2tb, t->W2t, t->W2v, t->W2tv, H1, H2);
}

void clip_adam(const trainer_t *t, const adam_t *h, int64_t a0, int64_t K,
               int64_t nets_per_agent, const void *gW2, int gW2_bf16, float *norms) {
    const mlp_t *prm = t->P, *g = t->G, *m1 = t->M1, *m2 = t->M2;
    const int64_t I = prm->I, H1 = prm->H1, H2 = prm->H2, O = prm->O;
    const int64_t sizes[6] = {I * H1, H1, H1 * H2, H2, H2 * O, O};
    const float b1 = h->beta1, b2 = h->beta2;
    const float bc1 = 1.0f - powf(b1, (float)h->step), bc2 = 1.0f - powf(b2, (float)h->step);
    const float step_size = h->lr / bc1, bc2_sqrt = sqrtf(bc2);
    for (int64_t k = 0; k < K; k++) {
        double sq = 0.0;
        for (int64_t j = 0; j < nets_per_agent; j++) {
            const int64_t jl = k * nets_per_agent + j, p = (a0 + k) * nets_per_agent + j;
            float *dst = g->W2 + p * H1 * H2;
            if (gW2) /* NULL: already in g */
                for (int64_t i = 0; i < H1 * H2; i++) dst[i] = load(gW2, jl * H1 * H2 + i, gW2_bf16);
            float *gs[6] = {g->W1, g->b1, g->W2, g->b2, g->W3, g->b3};
            for (int s = 0; s < 6; s++) sq += seg_sq(gs[s] + p * sizes[s], sizes[s]);
        }
        const float norm = (float)sqrt(sq);
        norms[k] = norm;
        float coef = 1.0f;
        if (h->max_norm > 0.0f) {
            coef = h->max_norm / (norm + 1e-6f);
            if (coef > 1.0f) coef = 1.0f;
        }
        for (int64_t j = 0; j < nets_per_agent; j++) {
            const int64_t p = (a0 + k) * nets_per_agent + j;
            float *ps[6] = {prm->W1, prm->b1, prm->W2, prm->b2, prm->W3, prm->b3};
            float *gs[6] = {g->W1, g->b1, g->W2, g->b2, g->W3, g->b3};
            float *ms[6] = {m1->W1, m1->b1, m1->W2, m1->b2, m1->W3, m1->b3};
            float *vs[6] = {m2->W1, m2->b1, m2->W2, m2->b2, m2->W3, m2->b3};
            for (int s = 0; s < 6; s++) {
                const int64_t off = p * sizes[s];
                adam_seg(ps[s] + off, gs[s] + off, ms[s] + off, vs[s] + off, sizes[s], coef,
                         1.0f - b1, b2, 1.0f - b2, step_size, bc2_sqrt, h->eps, h->decay);
            }
            write_shadows(t, p);
        }
    }
}

/* Refresh the W2 copies that t keeps (see clip_adam) of nets net0..net0+nets-1 from the fp32
 * weights (only t->P is read). */
void refresh_shadows(const trainer_t *t, int64_t net0, int64_t nets) {
    for (int64_t p = net0; p < net0 + nets; p++) write_shadows(t, p);
}

/* Scratch floats that any kernel call on nets of n's sizes with M rows per net needs (the
 * scratch of nets_t, loss_t and rollout_t): the loss rows' scratch, then the largest loop
 * nest's (see SIZE_DISPATCH). */
int64_t kernel_scratch_floats(const mlp_t *n, int64_t M) {
    const int64_t I = n->I, H1 = n->H1, H2 = n->H2, O = n->O;
    const int64_t sizes[4] = {0 HEAD_FWD_ARRAYS(FLOATS_, I, H1, H2, O),
                              0 MLP_FWD_ARRAYS(FLOATS_, I, H1, H2, O),
                              0 HEAD_BWD_ARRAYS(FLOATS_, I, H1, H2, O),
                              0 HIDDEN1_BWD_ARRAYS(FLOATS_, I, H1, H2, O)};
    int64_t ws = 0;
    for (int i = 0; i < 4; i++) ws = sizes[i] > ws ? sizes[i] : ws;
    return LOSS_ROWS_FLOATS(M, O) + ws;
}

int kernels_build_features(void) {
    int f = 0;
#if defined(__AVX512F__)
    f |= BUILD_AVX512F;
#endif
#if defined(__AVX512BF16__)
    f |= BUILD_AVX512BF16;
#endif
#if defined(__AMX_TILE__) && defined(__AMX_BF16__)
    f |= BUILD_AMX;
#endif
#if defined(__SANITIZE_ADDRESS__)
    f |= BUILD_ASAN;
#endif
    return f;
}

/* ---------------------------------------------------------------------------------------------
 * Agent-by-agent steps: one agent at a time, from the input layer to Adam, so that its
 * activations (~300 kB) stay in cache; the hidden matmuls on AMX tiles (bf16) or by fp32 FMA
 * (below). Their workspace, one slot per net trained at once (see AMX_SLOT_FLOATS in common.h),
 * and the size dispatch they share: only the standard sizes (I -> 64 -> 64 -> O, see STANDARD)
 * take these paths; the exported steps return -2 (nothing done) for other sizes. */
typedef struct {
    float *h1, *h2, *dh1, *out;      /* (M, 64) x 3, (M, O) */
    uint16_t *h1b, *h1t, *dz2b, *dz2v; /* h1 bf16 (M, 64), its transpose (64, M), dz2 bf16 (M, 64)
                                          and dz2 in VNNI layout */
    float *dz2;                        /* the fp32 steps' dz2 (M, 64), over h1b and h1t */
} amx_ws_t;

/* workspace of one net inside a float buffer: AMX_SLOT_FLOATS(M) floats (see common.h) */
static amx_ws_t amx_slot(float *base, int64_t M) {
    amx_ws_t w;
    w.h1 = base;
    w.h2 = w.h1 + M * STD_H1;
    w.dh1 = w.h2 + M * STD_H2;
    w.out = w.dh1 + M * STD_H1;
    uint16_t *u = (uint16_t *)(w.out + M * STD_O_MAX);
    w.h1b = u;
    w.h1t = u + M * STD_H1;
    w.dz2b = u + 2 * M * STD_H1;
    w.dz2v = u + 3 * M * STD_H1;
    w.dz2 = (float *)u;
    return w;
}

/* the two slots, then the loss rows' scratch (common.h) */
int64_t amx_workspace_floats(int64_t M) {
    return 2 * AMX_SLOT_FLOATS(M) + LOSS_ROWS_FLOATS(M, STD_O_MAX);
}

/* The pieces of an AMX step's workspace ws for M rows: a slot per net, the loss rows' scratch. */
typedef struct {
    amx_ws_t net[2];
    float *adv, *dact, *dcrit; /* (M), (M, O), (M, O); DQN's dout is dact */
} amx_parts_t;

static amx_parts_t amx_parts(float *ws, int64_t M, int64_t O) {
    amx_parts_t w;
    w.net[0] = amx_slot(ws, M);
    w.net[1] = amx_slot(ws + AMX_SLOT_FLOATS(M), M);
    w.adv = ws + 2 * AMX_SLOT_FLOATS(M);
    w.dact = w.adv + M;
    w.dcrit = w.dact + M * O;
    return w;
}

/* net p alone, on rows x (row stride xrs), as the loop nests above take it */
static nets_t amx_net(const mlp_t *P, int64_t p, const float *x, int64_t xrs, int64_t M,
                      int act) {
    const nets_t g = {.net = P, .nets = 1, .net0 = p, .net_step = 1, .nets_per_in = 1, .M = M,
                      .x = x, .x_block_stride = 0, .x_row_stride = xrs, .act = act,
                      .scratch = NULL};
    return g;
}

/* Call body(..., I, O) with the standard sizes of net n as constants (see SIZE_DISPATCH);
 * evaluates to -2 for any other size. */
#define AMX_CASE_(n, I_, O_, body, ...) ((n)->I == I_ && (n)->O == O_) ? body(__VA_ARGS__, I_, O_) :
#define AMX_DISPATCH(n, body, ...)                                                                 \
    (!STANDARD(n) ? -2                                                                             \
     : AMX_CASE_(n, 4, 2, body, __VA_ARGS__) AMX_CASE_(n, 2, 3, body, __VA_ARGS__)                 \
       AMX_CASE_(n, 6, 3, body, __VA_ARGS__) AMX_CASE_(n, 2, 2, body, __VA_ARGS__)                 \
       AMX_CASE_(n, 4, 3, body, __VA_ARGS__) AMX_CASE_(n, 6, 2, body, __VA_ARGS__) -2)

/* ---------------------------------------------------------------------------------------------
 * AMX path (bf16 tiles, Intel Sapphire Rapids and later): one agent at a time, from the input
 * layer to Adam, so that its activations (~300 kB) stay in cache. Built when the compiler knows
 * the AMX intrinsics; used only where amx_enable() says the CPU and the kernel allow it. Only the
 * standard sizes (I -> 64 -> 64 -> O, see STANDARD) and batches of a multiple of 32 rows take
 * this path; the exported steps return -2 (nothing done) for other sizes. */
#if defined(__AMX_TILE__) && defined(__AMX_BF16__)
#include <immintrin.h>  /* (again: harmless, guarded) */
#include <sys/syscall.h>
#include <unistd.h>

static int amx_state = -1;
static pid_t amx_pid = -1;

/* 1 if AMX tiles can be used by this process: asks Linux for the tile data permission once per
 * process (again after a fork, to be safe: the permission belongs to a process). */
int amx_enable(void) {
    const pid_t pid = getpid();
    if (amx_state < 0 || pid != amx_pid) {
        amx_state = syscall(SYS_arch_prctl, 0x1023 /* ARCH_REQ_XCOMP_PERM */,
                            18 /* XFEATURE_XTILEDATA */) == 0;
        amx_pid = pid;
    }
    return amx_state;
}

typedef struct {
    uint8_t palette, start_row, reserved[14];
    uint16_t colsb[16];
    uint8_t rows[16];
} tile_config_t;

/* Palette 1, tiles 0-7 of 16 rows x 64 bytes. A constant object, not one filled in on the stack:
 * GCC 12's _tile_loadconfig tells the compiler that it reads only the first 8 bytes of the
 * config, so the stores filling in the rest of a local one can be dropped as dead (seen: a #GP
 * in ldtilecfg once amx_begin was inlined differently). */
static const tile_config_t TILES = {
    .palette = 1,
    .colsb = {64, 64, 64, 64, 64, 64, 64, 64},
    .rows = {16, 16, 16, 16, 16, 16, 16, 16},
};

/* 0 when the tiles are configured; -1 (and nothing done) where AMX is not permitted */
static int amx_begin(void) {
    if (!amx_enable()) return -1;
    _tile_loadconfig(&TILES);
    return 0;
}

/* C (M, 64) fp32 = A (M, K) bf16 (row stride lda bytes) @ B (K, 64), B in VNNI layout (see
 * vnni()). M a multiple of 16, K of 32. Tiles 0-3: C's 16 x 64 stripe; 4: A; 5-7: B. */
static void amx_mm64(const uint16_t *A, int64_t lda, const uint16_t *Bv, int64_t M, int64_t K,
                     float *C) {
    for (int64_t r = 0; r < M; r += 16) {
        _tile_zero(0); _tile_zero(1); _tile_zero(2); _tile_zero(3);
        for (int64_t kc = 0; kc < K; kc += 32) {
            _tile_loadd(4, (const char *)A + r * lda + kc * 2, lda);
            const uint16_t *b = Bv + (kc / 2) * 128;
            _tile_loadd(5, b, 256); _tile_dpbf16ps(0, 4, 5);
            _tile_loadd(6, b + 32, 256); _tile_dpbf16ps(1, 4, 6);
            _tile_loadd(7, b + 64, 256); _tile_dpbf16ps(2, 4, 7);
            _tile_loadd(5, b + 96, 256); _tile_dpbf16ps(3, 4, 5);
        }
        _tile_stored(0, C + r * 64, 256); _tile_stored(1, C + r * 64 + 16, 256);
        _tile_stored(2, C + r * 64 + 32, 256); _tile_stored(3, C + r * 64 + 48, 256);
    }
}

/* forward of net p (I inputs, O outputs: constants where inlined) on rows x (row stride xrs):
 * h1 (+ bf16 copies), z2 by AMX, h2, out */
INLINE void amx_fwd_net(const mlp_t *P, int64_t p, const float *x, int64_t xrs, int64_t M,
                        int act, const uint16_t *W2v, amx_ws_t *w, int keep, const int64_t I,
                        const int64_t O) {
    const nets_t g = amx_net(P, p, x, xrs, M, act);
    float w3t_[STD_O_MAX * STD_H2], hrow_[STD_H2];
    hidden1_fwd_body(&g, w->h1, w->h1b, I, STD_H1, STD_H2, O);
    if (keep) /* transpose in blocks of 16 rows: each output row gets 32 contiguous bytes */
        for (int64_t m0 = 0; m0 < M; m0 += 16)
            for (int64_t o = 0; o < STD_H1; o++)
                for (int64_t j = 0; j < 16; j++)
                    w->h1t[o * M + m0 + j] = w->h1b[(m0 + j) * STD_H1 + o];
    amx_mm64(w->h1b, 2 * STD_H1, W2v + p * STD_H1 * STD_H2, M, STD_H1, w->h2);
    head_fwd_body(&g, w->h2, 0, keep ? w->h2 : NULL, w->out, w3t_, hrow_, I, STD_H1, STD_H2, O);
}

/* backward of net p from dout (M, O) = d loss / d out: every gradient of the net into G */
INLINE void amx_bwd_net(const mlp_t *P, const mlp_t *G, int64_t p, const float *x, int64_t xrs,
                        int64_t M, int act, const float *dout, const uint16_t *W2tv, amx_ws_t *w,
                        const int64_t I, const int64_t O) {
    const int64_t H = STD_H2, HH = STD_H1 * STD_H2;
    float w3t[STD_O_MAX * STD_H2], g3t[STD_O_MAX * STD_H2], gb2[STD_H2], dz[STD_H2];
    float gw1[6 * STD_H1], gb1[STD_H1], dz1[STD_H1];
    head_bwd_net(M, H, O, w->h2, dout, P->W3 + p * H * O, act, G->W3 + p * H * O, G->b3 + p * O,
                 w->dz2b, 1, G->b2 + p * H, w3t, g3t, gb2, dz);
    for (int64_t r = 0; r < M / 2; r++) { /* rows 2r and 2r + 1 interleaved */
        const uint16_t *a = w->dz2b + 2 * r * H, *b = a + H;
        uint16_t *out = w->dz2v + r * 2 * H;
        for (int64_t o = 0; o < H; o++) {
            out[2 * o] = a[o];
            out[2 * o + 1] = b[o];
        }
    }
    amx_mm64(w->dz2b, 2 * H, W2tv + p * HH, M, H, w->dh1);     /* dh1 = dz2 W2^T */
    amx_mm64(w->h1t, M * 2, w->dz2v, STD_H1, M, G->W2 + p * HH); /* gW2 = h1^T dz2 */
    const nets_t g = amx_net(P, p, x, xrs, M, act);
    hidden1_bwd_body(&g, G, w->h1, w->dh1, 0, gw1, gb1, dz1, I, STD_H1, STD_H2, O);
}

/* One PPO minibatch step of agent a (nets 2a, 2a + 1) of t: forward, loss, backward, clipping
 * and Adam. rows: its minibatch (M rows of PPO_ROW_FLOATS(I), see ppo_loss_rows). */
INLINE void ppo_agent_amx(const trainer_t *t, int64_t a, int64_t M, const float *rows,
                          const ppo_coef_t *c, const adam_t *h, amx_parts_t *w, float *stats,
                          float *norm, const int64_t I, const int64_t O) {
    const int64_t pa = 2 * a, row = PPO_ROW_FLOATS(I);
    const uint16_t *W2v = t->W2v, *W2tv = t->W2tv;
    amx_fwd_net(t->P, pa, rows, row, M, ACT_TANH, W2v, &w->net[0], 1, I, O);
    amx_fwd_net(t->P, pa + 1, rows, row, M, ACT_TANH, W2v, &w->net[1], 1, I, O);
    ppo_loss_rows(rows, M, w->net[0].out, w->net[1].out, c, w->adv, w->dact, w->dcrit, stats,
                  I, O);
    amx_bwd_net(t->P, t->G, pa, rows, row, M, ACT_TANH, w->dact, W2tv, &w->net[0], I, O);
    amx_bwd_net(t->P, t->G, pa + 1, rows, row, M, ACT_TANH, w->dcrit, W2tv, &w->net[1], I, O);
    clip_adam(t, h, a, 1, 2, NULL, 0, norm);
}

/* PPO minibatch step of the agents of b (see amx_batch_t, ppo_loss_bwd, clip_adam), agent by
 * agent. t: the trainer, whose W2b, W2v, W2tv Adam refreshes (its W2tb, W2t must be NULL).
 * stats (K, 3), norms (K). */
INLINE int ppo_agents_step_amx_body(const trainer_t *t, const amx_batch_t *b,
                                    const ppo_coef_t *c, const adam_t *h, const int64_t I,
                                    const int64_t O) {
    amx_parts_t w = amx_parts(b->ws, b->M, O);
    if (amx_begin()) return -1;
    for (int64_t k = 0; k < b->K; k++)
        ppo_agent_amx(t, b->a0 + k, b->M, b->rows + k * b->agent_stride, c, h, &w,
                      b->stats + 3 * k, b->norms + k, I, O);
    _tile_release();
    return 0;
}

int ppo_agents_step_amx(const trainer_t *t, const amx_batch_t *b, const ppo_coef_t *c,
                        const adam_t *h) {
    return AMX_DISPATCH(t->P, ppo_agents_step_amx_body, t, b, c, h);
}

/* A whole PPO update phase of the agents of b: agent k runs its n_mb minibatches (rows
 * [i * M, (i + 1) * M) of b->rows + k * agent_stride, Adam steps h->step + i) before agent k + 1
 * starts, so its parameters and Adam moments stay in cache for all of them (agents are
 * independent, so the order changes nothing else). stats (K, n_mb, 3), norms (K, n_mb). */
INLINE int ppo_update_amx_body(const trainer_t *t, const amx_batch_t *b, int64_t n_mb,
                               const ppo_coef_t *c, const adam_t *h, const int64_t I,
                               const int64_t O) {
    const int64_t M = b->M;
    amx_parts_t w = amx_parts(b->ws, M, O);
    if (amx_begin()) return -1;
    for (int64_t k = 0; k < b->K; k++)
        for (int64_t i = 0; i < n_mb; i++) {
            adam_t hi = *h;
            hi.step = h->step + i;
            ppo_agent_amx(t, b->a0 + k, M,
                          b->rows + k * b->agent_stride + i * M * PPO_ROW_FLOATS(I), c, &hi, &w,
                          b->stats + (k * n_mb + i) * 3, b->norms + k * n_mb + i, I, O);
        }
    _tile_release();
    return 0;
}

int ppo_update_amx(const trainer_t *t, const amx_batch_t *b, int64_t n_mb, const ppo_coef_t *c,
                   const adam_t *h) {
    return AMX_DISPATCH(t->P, ppo_update_amx_body, t, b, n_mb, c, h);
}

/* DQN step of the agents of b (see dqn_loss_bwd): the target networks target->P (their VNNI W2
 * in target->W2v) on the next observations, then as ppo_agents_step_amx. stats (K, 2). */
INLINE int dqn_agents_step_amx_body(const trainer_t *t, const amx_batch_t *b,
                                    const trainer_t *target, float gamma, float beta,
                                    const adam_t *h, const int64_t I, const int64_t O) {
    const int64_t M = b->M, row = DQN_ROW_FLOATS(I);
    amx_parts_t w = amx_parts(b->ws, M, O);
    if (amx_begin()) return -1;
    for (int64_t k = 0; k < b->K; k++) {
        const float *rows = b->rows + k * b->agent_stride;
        const int64_t p = b->a0 + k;
        amx_fwd_net(target->P, p, rows + I /* the next observation */, row, M, ACT_RELU,
                    target->W2v, &w.net[1], 0, I, O);
        amx_fwd_net(t->P, p, rows + DQN_OBS, row, M, ACT_RELU, t->W2v, &w.net[0], 1, I, O);
        dqn_loss_rows(rows, M, w.net[0].out, w.net[1].out, gamma, beta, w.dact, b->stats + 2 * k,
                      I, O);
        amx_bwd_net(t->P, t->G, p, rows, row, M, ACT_RELU, w.dact, t->W2tv, &w.net[0], I, O);
        clip_adam(t, h, p, 1, 1, NULL, 0, b->norms + k);
    }
    _tile_release();
    return 0;
}

int dqn_agents_step_amx(const trainer_t *t, const amx_batch_t *b, const trainer_t *target,
                        float gamma, float beta, const adam_t *h) {
    if (target->P->I != t->P->I || target->P->O != t->P->O) return -2;
    return AMX_DISPATCH(t->P, dqn_agents_step_amx_body, t, b, target, gamma, beta, h);
}
#else
int amx_enable(void) { return 0; }
int ppo_agents_step_amx(const trainer_t *t, const amx_batch_t *b, const ppo_coef_t *c,
                        const adam_t *h) {
    (void)t, (void)b, (void)c, (void)h;
    return -1;
}
int ppo_update_amx(const trainer_t *t, const amx_batch_t *b, int64_t n_mb, const ppo_coef_t *c,
                   const adam_t *h) {
    (void)t, (void)b, (void)n_mb, (void)c, (void)h;
    return -1;
}
int dqn_agents_step_amx(const trainer_t *t, const amx_batch_t *b, const trainer_t *target,
                        float gamma, float beta, const adam_t *h) {
    (void)t, (void)b, (void)target, (void)gamma, (void)beta, (void)h;
    return -1;
}
#endif

/* ---------------------------------------------------------------------------------------------
 * fp32 path of the agent-by-agent steps, for CPUs without AMX: the AMX steps' structure with the
 * three hidden matmuls of a net (z2 = h1 W2, dh1 = dz2 W2^T, gW2 = h1^T dz2) in fp32 by
 * register-blocked FMA microkernels. Built where the compiler targets AVX2 and FMA; elsewhere
 * the exported steps return -4 (nothing done) and the trainers keep torch's bmm. The trainer
 * keeps W2^T in fp32 (t->W2t, refreshed by clip_adam). */
#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>  /* (again: harmless, guarded) */

/* R rows (m..m+R-1) x 16 columns (n..n+15) of C = A @ B, R <= 6 (a constant where inlined): R x 2
 * ymm accumulators; per k two loads of B, kept in registers (the empty asm stops the compiler
 * from folding them into every FMA as a memory operand, which made the loop load-bound), and R
 * broadcasts of A. */
INLINE void mm_tile_f32(const float *restrict A, int64_t a_rs, int64_t a_ks,
                        const float *restrict B, int64_t K, float *restrict C, const int R) {
    __m256 c0[6], c1[6];
    for (int r = 0; r < R; r++) c0[r] = c1[r] = _mm256_setzero_ps();
    for (int64_t k = 0; k < K; k++) {
        __m256 b0 = _mm256_loadu_ps(B + k * 64), b1 = _mm256_loadu_ps(B + k * 64 + 8);
        __asm__("" : "+x"(b0), "+x"(b1));
        const float *a = A + k * a_ks;
        for (int r = 0; r < R; r++) {
            const __m256 x = _mm256_broadcast_ss(a + r * a_rs);
            c0[r] = _mm256_fmadd_ps(x, b0, c0[r]);
            c1[r] = _mm256_fmadd_ps(x, b1, c1[r]);
        }
    }
    for (int r = 0; r < R; r++) {
        _mm256_storeu_ps(C + r * 64, c0[r]);
        _mm256_storeu_ps(C + r * 64 + 8, c1[r]);
    }
}

/* C (M, 64) = A (M, K) @ B (K, 64), fp32; A[m][k] at A + m * a_rs + k * a_ks (so A may be a
 * transpose), B and C row-major. Tiles of 6 rows x 16 columns (12 accumulators, 8 loads per 12
 * FMAs: the two FMA pipes, not the loads, set the pace), the last M % 6 rows in one smaller
 * tile. */
static void mm64_f32(const float *restrict A, int64_t a_rs, int64_t a_ks,
                     const float *restrict B, int64_t M, int64_t K, float *restrict C) {
    int64_t m = 0;
    for (; m + 6 <= M; m += 6)
        for (int64_t n = 0; n < 64; n += 16)
            mm_tile_f32(A + m * a_rs, a_rs, a_ks, B + n, K, C + m * 64 + n, 6);
    const int rest = (int)(M - m);
    for (int64_t n = 0; n < 64 && rest; n += 16) {
        const float *a = A + m * a_rs;
        float *c = C + m * 64 + n;
        switch (rest) {
        case 1: mm_tile_f32(a, a_rs, a_ks, B + n, K, c, 1); break;
        case 2: mm_tile_f32(a, a_rs, a_ks, B + n, K, c, 2); break;
        case 3: mm_tile_f32(a, a_rs, a_ks, B + n, K, c, 3); break;
        case 4: mm_tile_f32(a, a_rs, a_ks, B + n, K, c, 4); break;
        default: mm_tile_f32(a, a_rs, a_ks, B + n, K, c, 5); break;
        }
    }
}

/* forward of net p on rows x (row stride xrs), as amx_fwd_net: h1, z2 = h1 W2 into h2, then
 * h2 = act(z2 + b2) and out */
INLINE void f32_fwd_net(const mlp_t *P, int64_t p, const float *x, int64_t xrs, int64_t M,
                        int act, amx_ws_t *w, const int64_t I, const int64_t O) {
    const nets_t g = amx_net(P, p, x, xrs, M, act);
    float w3t_[STD_O_MAX * STD_H2], hrow_[STD_H2];
    hidden1_fwd_body(&g, w->h1, NULL, I, STD_H1, STD_H2, O);
    mm64_f32(w->h1, STD_H1, 1, P->W2 + p * STD_H1 * STD_H2, M, STD_H1, w->h2);
    head_fwd_body(&g, w->h2, 0, w->h2, w->out, w3t_, hrow_, I, STD_H1, STD_H2, O);
}

/* backward of net p from dout (M, O), as amx_bwd_net: every gradient of the net into G; W2t
 * the trainer's fp32 W2^T of every net */
INLINE void f32_bwd_net(const mlp_t *P, const mlp_t *G, int64_t p, const float *x, int64_t xrs,
                        int64_t M, int act, const float *dout, const float *W2t, amx_ws_t *w,
                        const int64_t I, const int64_t O) {
    const int64_t H = STD_H2, HH = STD_H1 * STD_H2;
    float w3t[STD_O_MAX * STD_H2], g3t[STD_O_MAX * STD_H2], gb2[STD_H2], dz[STD_H2];
    float gw1[6 * STD_H1], gb1[STD_H1], dz1[STD_H1];
    head_bwd_net(M, H, O, w->h2, dout, P->W3 + p * H * O, act, G->W3 + p * H * O, G->b3 + p * O,
                 w->dz2, 0, G->b2 + p * H, w3t, g3t, gb2, dz);
    mm64_f32(w->dz2, H, 1, W2t + p * HH, M, H, w->dh1);      /* dh1 = dz2 W2^T */
    mm64_f32(w->h1, 1, STD_H1, w->dz2, STD_H1, M, G->W2 + p * HH); /* gW2 = h1^T dz2 */
    const nets_t g = amx_net(P, p, x, xrs, M, act);
    hidden1_bwd_body(&g, G, w->h1, w->dh1, 0, gw1, gb1, dz1, I, STD_H1, STD_H2, O);
}

/* One PPO minibatch step of agent a (nets 2a, 2a + 1), as ppo_agent_amx. */
INLINE void ppo_agent_f32(const trainer_t *t, int64_t a, int64_t M, const float *rows,
                          const ppo_coef_t *c, const adam_t *h, amx_parts_t *w, float *stats,
                          float *norm, const int64_t I, const int64_t O) {
    const int64_t pa = 2 * a, row = PPO_ROW_FLOATS(I);
    f32_fwd_net(t->P, pa, rows, row, M, ACT_TANH, &w->net[0], I, O);
    f32_fwd_net(t->P, pa + 1, rows, row, M, ACT_TANH, &w->net[1], I, O);
    ppo_loss_rows(rows, M, w->net[0].out, w->net[1].out, c, w->adv, w->dact, w->dcrit, stats,
                  I, O);
    f32_bwd_net(t->P, t->G, pa, rows, row, M, ACT_TANH, w->dact, t->W2t, &w->net[0], I, O);
    f32_bwd_net(t->P, t->G, pa + 1, rows, row, M, ACT_TANH, w->dcrit, t->W2t, &w->net[1], I, O);
    clip_adam(t, h, a, 1, 2, NULL, 0, norm);
}

/* The fp32 steps need the trainer's fp32 W2^T and M a multiple of 4: -3 (nothing done) if not. */
static int f32_usable(const trainer_t *t, int64_t M) { return t->W2t && M > 0 && M % 4 == 0; }

INLINE int ppo_agents_step_f32_body(const trainer_t *t, const amx_batch_t *b,
                                    const ppo_coef_t *c, const adam_t *h, const int64_t I,
                                    const int64_t O) {
    amx_parts_t w = amx_parts(b->ws, b->M, O);
    for (int64_t k = 0; k < b->K; k++)
        ppo_agent_f32(t, b->a0 + k, b->M, b->rows + k * b->agent_stride, c, h, &w,
                      b->stats + 3 * k, b->norms + k, I, O);
    return 0;
}

/* ppo_agents_step_amx in fp32 (t->W2t refreshed, its bf16 copies NULL). */
int ppo_agents_step_f32(const trainer_t *t, const amx_batch_t *b, const ppo_coef_t *c,
                        const adam_t *h) {
    if (!f32_usable(t, b->M)) return -3;
    return AMX_DISPATCH(t->P, ppo_agents_step_f32_body, t, b, c, h);
}

INLINE int ppo_update_f32_body(const trainer_t *t, const amx_batch_t *b, int64_t n_mb,
                               const ppo_coef_t *c, const adam_t *h, const int64_t I,
                               const int64_t O) {
    const int64_t M = b->M;
    amx_parts_t w = amx_parts(b->ws, M, O);
    for (int64_t k = 0; k < b->K; k++)
        for (int64_t i = 0; i < n_mb; i++) {
            adam_t hi = *h;
            hi.step = h->step + i;
            ppo_agent_f32(t, b->a0 + k, M,
                          b->rows + k * b->agent_stride + i * M * PPO_ROW_FLOATS(I), c, &hi, &w,
                          b->stats + (k * n_mb + i) * 3, b->norms + k * n_mb + i, I, O);
        }
    return 0;
}

/* ppo_update_amx in fp32: a whole update phase, agent by agent. */
int ppo_update_f32(const trainer_t *t, const amx_batch_t *b, int64_t n_mb, const ppo_coef_t *c,
                   const adam_t *h) {
    if (!f32_usable(t, b->M)) return -3;
    return AMX_DISPATCH(t->P, ppo_update_f32_body, t, b, n_mb, c, h);
}

INLINE int dqn_agents_step_f32_body(const trainer_t *t, const amx_batch_t *b,
                                    const trainer_t *target, float gamma, float beta,
                                    const adam_t *h, const int64_t I, const int64_t O) {
    const int64_t M = b->M, row = DQN_ROW_FLOATS(I);
    amx_parts_t w = amx_parts(b->ws, M, O);
    for (int64_t k = 0; k < b->K; k++) {
        const float *rows = b->rows + k * b->agent_stride;
        const int64_t p = b->a0 + k;
        f32_fwd_net(target->P, p, rows + I /* the next observation */, row, M, ACT_RELU,
                    &w.net[1], I, O);
        f32_fwd_net(t->P, p, rows + DQN_OBS, row, M, ACT_RELU, &w.net[0], I, O);
        dqn_loss_rows(rows, M, w.net[0].out, w.net[1].out, gamma, beta, w.dact, b->stats + 2 * k,
                      I, O);
        f32_bwd_net(t->P, t->G, p, rows, row, M, ACT_RELU, w.dact, t->W2t, &w.net[0], I, O);
        clip_adam(t, h, p, 1, 1, NULL, 0, b->norms + k);
    }
    return 0;
}

/* dqn_agents_step_amx in fp32: target->P's fp32 weights give the target values. */
int dqn_agents_step_f32(const trainer_t *t, const amx_batch_t *b, const trainer_t *target,
                        float gamma, float beta, const adam_t *h) {
    if (!f32_usable(t, b->M)) return -3;
    if (target->P->I != t->P->I || target->P->O != t->P->O) return -2;
    return AMX_DISPATCH(t->P, dqn_agents_step_f32_body, t, b, target, gamma, beta, h);
}

/* 1: the fp32 agent-by-agent steps are built (AVX2 + FMA) */
int f32_steps_fma(void) { return 1; }
#else
int ppo_agents_step_f32(const trainer_t *t, const amx_batch_t *b, const ppo_coef_t *c,
                        const adam_t *h) {
    (void)t, (void)b, (void)c, (void)h;
    return -4;
}
int ppo_update_f32(const trainer_t *t, const amx_batch_t *b, int64_t n_mb, const ppo_coef_t *c,
                   const adam_t *h) {
    (void)t, (void)b, (void)n_mb, (void)c, (void)h;
    return -4;
}
int dqn_agents_step_f32(const trainer_t *t, const amx_batch_t *b, const trainer_t *target,
                        float gamma, float beta, const adam_t *h) {
    (void)t, (void)b, (void)target, (void)gamma, (void)beta, (void)h;
    return -4;
}
int f32_steps_fma(void) { return 0; }
#endif
