/* Fused CPU kernels for stacked two-hidden-layer MLPs (symreward.rl.native).
 *
 * Everything here works on the flat parameter layout of symreward.rl.network.StackedMLP: six
 * segments W1 (n, I, H1), b1 (n, H1), W2 (n, H1, H2), b2 (n, H2), W3 (n, H2, O), b3 (n, O), each
 * row-major and contiguous over the n networks. The big hidden-to-hidden matmuls are left to
 * torch (oneDNN, bf16 on AMX where asked); these kernels do everything around them in one pass
 * per network: the input layer, the activations, the output layer, the losses, all backward
 * passes but the hidden-to-hidden one, per-agent gradient clipping and Adam.
 *
 * The code is plain C99 with GCC vector extensions for the inner loops, so it compiles (and
 * vectorises) for whatever CPU it is built on. bf16 values are stored as uint16_t (the upper half
 * of an IEEE float32; rounding to nearest even, as torch does).
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

typedef struct {
    int64_t I, H1, H2, O;
    float *W1, *b1, *W2, *b2, *W3, *b3; /* segment starts (net 0) */
} mlp_t;

enum { ACT_TANH = 0, ACT_RELU = 1 };

/* The thesis's networks (4 -> 64 -> 64 -> 2) get their own copy of each kernel with the sizes as
 * constants (fully unrolled inner loops, no aliasing checks): about 2x faster. */
#define STANDARD(n) ((n)->I == 4 && (n)->H1 == 64 && (n)->H2 == 64 && (n)->O == 2)
#define INLINE static inline __attribute__((always_inline))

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

/* ---------------------------------------------------------------------------------------------
 * Input layer: h1 = act(x @ W1 + b1) for nets p = net0 + j * net_step, j < nets.
 * Net j reads input block j / nets_per_in: x + block * x_block_stride, row m at m * x_row_stride.
 * h1 (nets, M, H1) fp32 (always, for the backward pass); h1b the same in bf16 when not NULL. */
INLINE void hidden1_fwd_body(const mlp_t *n, int64_t nets, int64_t net0, int64_t net_step, int64_t nets_per_in,
                 int64_t M, const float *x, int64_t x_block_stride, int64_t x_row_stride, int act,
                 float *h1, uint16_t *h1b,
    const int64_t I, const int64_t H) {
    for (int64_t j = 0; j < nets; j++) {
        const int64_t p = net0 + j * net_step;
        const float *W = n->W1 + p * I * H, *b = n->b1 + p * H;
        const float *xb = x + (j / nets_per_in) * x_block_stride;
        for (int64_t m = 0; m < M; m++) {
            const float *xr = xb + m * x_row_stride;
            float *hr = h1 + (j * M + m) * H;
            for (int64_t o = 0; o < H; o++) hr[o] = b[o];
            for (int64_t i = 0; i < I; i++) {
                const float xv = xr[i];
                const float *w = W + i * H;
                for (int64_t o = 0; o < H; o++) hr[o] += xv * w[o];
            }
            for (int64_t o = 0; o < H; o++) hr[o] = act_f(hr[o], act);
            if (h1b) {
                uint16_t *hb = h1b + (j * M + m) * H;
                for (int64_t o = 0; o < H; o++) hb[o] = f2bf(hr[o]);
            }
        }
    }
}

void hidden1_fwd(const mlp_t *n, int64_t nets, int64_t net0, int64_t net_step, int64_t nets_per_in,
                 int64_t M, const float *x, int64_t x_block_stride, int64_t x_row_stride, int act,
                 float *h1, uint16_t *h1b) {
    if (STANDARD(n))
        hidden1_fwd_body(n, nets, net0, net_step, nets_per_in, M, x, x_block_stride, x_row_stride, act, h1, h1b, 4, 64);
    else
        hidden1_fwd_body(n, nets, net0, net_step, nets_per_in, M, x, x_block_stride, x_row_stride, act, h1, h1b, n->I, n->H1);
}

/* Output layer after torch's hidden matmul: h2 = act(z2 + b2), out = h2 @ W3 + b3.
 * z2 (nets, M, H2) fp32 or bf16; h2 (nets, M, H2) fp32 or NULL; out (nets, M, O). */
INLINE void head_fwd_body(const mlp_t *n, int64_t nets, int64_t net0, int64_t net_step, int64_t M,
              const void *z2, int z2_bf16, int act, float *h2, float *out,
    const int64_t H, const int64_t O) {
    float hr_local[H];
    float w3t[O * H];
    for (int64_t j = 0; j < nets; j++) {
        const int64_t p = net0 + j * net_step;
        const float *b2 = n->b2 + p * H, *W3 = n->W3 + p * H * O, *b3 = n->b3 + p * O;
        for (int64_t k = 0; k < H; k++)
            for (int64_t o = 0; o < O; o++) w3t[o * H + k] = W3[k * O + o];
        for (int64_t m = 0; m < M; m++) {
            const int64_t row = (j * M + m) * H;
            float *hr = h2 ? h2 + row : hr_local;
            if (z2_bf16) {
                const uint16_t *z = (const uint16_t *)z2 + row;
                for (int64_t k = 0; k < H; k++) hr[k] = act_f(bf2f(z[k]) + b2[k], act);
            } else {
                const float *z = (const float *)z2 + row;
                for (int64_t k = 0; k < H; k++) hr[k] = act_f(z[k] + b2[k], act);
            }
            for (int64_t o = 0; o < O; o++) out[(j * M + m) * O + o] = b3[o] + dot(hr, w3t + o * H, H);
        }
    }
}

void head_fwd(const mlp_t *n, int64_t nets, int64_t net0, int64_t net_step, int64_t M,
              const void *z2, int z2_bf16, int act, float *h2, float *out) {
    if (STANDARD(n))
        head_fwd_body(n, nets, net0, net_step, M, z2, z2_bf16, act, h2, out, 64, 2);
    else
        head_fwd_body(n, nets, net0, net_step, M, z2, z2_bf16, act, h2, out, n->H2, n->O);
}

/* Whole forward pass in fp32 for small M (rollouts): out (nets, M, O).
 * W2b: when not NULL, the hidden matmul uses these bf16 weights (n, H1, H2) and bf16-rounded h1,
 * accumulates in fp32 and rounds z2 to bf16, which is what the bf16 training path computes.
 * Rows go in blocks of 4 so that each row of W2 is loaded (and converted) once per block. */
#define RB 4
static inline __attribute__((always_inline)) void mlp_fwd_body(
    const mlp_t *n, int64_t nets, int64_t net0, int64_t net_step, int64_t nets_per_in, int64_t M,
    const float *x, int64_t x_block_stride, int64_t x_row_stride, int act, const uint16_t *W2b,
    float *out, const int64_t I, const int64_t H1, const int64_t H2, const int64_t O) {
    float h1[RB][H1], z[RB][H2], w[H2], w3t[O * H2];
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
                for (int64_t o = 0; o < H1; o++) h1[r][o] = b1[o];
                for (int64_t i = 0; i < I; i++) {
                    const float xv = xr[i];
                    for (int64_t o = 0; o < H1; o++) h1[r][o] += xv * W1[i * H1 + o];
                }
                for (int64_t o = 0; o < H1; o++) h1[r][o] = act_f(h1[r][o], act);
                if (W2h)
                    for (int64_t o = 0; o < H1; o++) h1[r][o] = bf2f(f2bf(h1[r][o]));
                for (int64_t o = 0; o < H2; o++) z[r][o] = 0.0f;
            }
            for (int64_t i = 0; i < H1; i++) {
                if (W2h)
                    for (int64_t o = 0; o < H2; o++) w[o] = bf2f(W2h[i * H2 + o]);
                else
                    for (int64_t o = 0; o < H2; o++) w[o] = W2[i * H2 + o];
                for (int64_t r = 0; r < R; r++) {
                    const float hv = h1[r][i];
                    for (int64_t o = 0; o < H2; o++) z[r][o] += hv * w[o];
                }
            }
            for (int64_t r = 0; r < R; r++) {
                if (W2h)
                    for (int64_t o = 0; o < H2; o++) z[r][o] = bf2f(f2bf(z[r][o]));
                for (int64_t o = 0; o < H2; o++) z[r][o] = act_f(z[r][o] + b2[o], act);
                for (int64_t o = 0; o < O; o++)
                    out[(j * M + m0 + r) * O + o] = b3[o] + dot(z[r], w3t + o * H2, H2);
            }
        }
    }
}

void mlp_fwd(const mlp_t *n, int64_t nets, int64_t net0, int64_t net_step, int64_t nets_per_in,
             int64_t M, const float *x, int64_t x_block_stride, int64_t x_row_stride, int act,
             const uint16_t *W2b, float *out) {
    if (STANDARD(n))
        mlp_fwd_body(n, nets, net0, net_step, nets_per_in, M, x, x_block_stride, x_row_stride, act,
                     W2b, out, 4, 64, 64, 2);
    else
        mlp_fwd_body(n, nets, net0, net_step, nets_per_in, M, x, x_block_stride, x_row_stride, act,
                     W2b, out, n->I, n->H1, n->H2, n->O);
}

/* ---------------------------------------------------------------------------------------------
 * Backward through the output layer of one net, given dout (M, O) = d loss / d out:
 * gW3 (H2, O) and gb3 (O) are overwritten, dz2 (M, H2) = (dout @ W3^T) * act'(h2) is written
 * (fp32 or bf16) and gb2 (H2) = sum_m dz2. */
INLINE void head_bwd_net(int64_t M, int64_t H, int64_t O, const float *h2, const float *dout,
                         const float *W3, int act, float *gW3, float *gb3, void *dz2, int dz2_bf16,
                         float *gb2) {
    float w3t[O * H], g3t[O * H], gb[H], dz[H];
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
            for (int64_t k = 0; k < H; k++) out[k] = f2bf(dz[k]);
        } else {
            memcpy((float *)dz2 + m * H, dz, sizeof(float) * H);
        }
    }
    for (int64_t k = 0; k < H; k++)
        for (int64_t o = 0; o < O; o++) gW3[k * O + o] = g3t[o * H + k];
    memcpy(gb2, gb, sizeof(float) * H);
}

typedef struct {
    float clip_coef, ent_coef, vf_coef;
    int32_t norm_adv, clip_vloss;
} ppo_coef_t;

static inline float softplus_f(float d) { return d > 20.0f ? d : log1pf(expf(d)); }

/* PPO loss of agents a0..a0+K-1 (actor = net 2a, critic = net 2a+1) and its backward pass to
 * the hidden layer. mb: agent k's minibatch row m at mb + k * mb_agent_stride + m * 9, columns
 * obs(4), action, old logprob, advantage, return, old value. h2, out: (2K, M, H2), (2K, M, 2)
 * from head_fwd. Writes the output-layer gradients of those nets into g, dz2 (2K, M, H2) and
 * stats (K, 3): loss, value loss, entropy (means over the minibatch). */
INLINE void ppo_loss_bwd_body(const mlp_t *n, const mlp_t *g, int64_t a0, int64_t K, int64_t M,
                  const float *mb, int64_t mb_agent_stride, const float *h2, const float *out,
                  const ppo_coef_t *c, int act, void *dz2, int dz2_bf16, float *stats,
    const int64_t H, const int64_t O) {
    float adv[M], dact[M * O], dcrit[M * O];
    const float inv_m = 1.0f / (float)M, cc = c->clip_coef;
    for (int64_t k = 0; k < K; k++) {
        const float *rows = mb + k * mb_agent_stride;
        const int64_t ja = 2 * k, jc = 2 * k + 1; /* local net indices */
        for (int64_t m = 0; m < M; m++) adv[m] = rows[m * 9 + 6];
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
            const float *r = rows + m * 9;
            const float a = r[4], old_logp = r[5], ret = r[7], old_v = r[8];
            const float *oa = out + (ja * M + m) * O, *oc = out + (jc * M + m) * O;
            const float d = oa[1] - oa[0], v = oc[0];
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
            for (int64_t o = 0; o < O; o++) dact[m * O + o] = dcrit[m * O + o] = 0.0f;
            dact[m * O + 0] = -g_d;
            dact[m * O + 1] = g_d;
            dcrit[m * O + 0] = g_v;
        }
        const float pg = (float)(pg_sum / M), vl = (float)(v_sum / M), en = (float)(ent_sum / M);
        stats[k * 3 + 0] = pg - c->ent_coef * en + c->vf_coef * vl;
        stats[k * 3 + 1] = vl;
        stats[k * 3 + 2] = en;
        const int64_t nets[2] = {ja, jc};
        const float *douts[2] = {dact, dcrit};
        for (int t = 0; t < 2; t++) {
            const int64_t jl = nets[t], p = 2 * a0 + jl;
            const int64_t zoff = jl * M * H;
            void *dz = dz2_bf16 ? (void *)((uint16_t *)dz2 + zoff) : (void *)((float *)dz2 + zoff);
            head_bwd_net(M, H, O, h2 + zoff, douts[t], n->W3 + p * H * O, act, g->W3 + p * H * O,
                         g->b3 + p * O, dz, dz2_bf16, g->b2 + p * H);
        }
    }
}

void ppo_loss_bwd(const mlp_t *n, const mlp_t *g, int64_t a0, int64_t K, int64_t M,
                  const float *mb, int64_t mb_agent_stride, const float *h2, const float *out,
                  const ppo_coef_t *c, int act, void *dz2, int dz2_bf16, float *stats) {
    if (STANDARD(n))
        ppo_loss_bwd_body(n, g, a0, K, M, mb, mb_agent_stride, h2, out, c, act, dz2, dz2_bf16, stats, 64, 2);
    else
        ppo_loss_bwd_body(n, g, a0, K, M, mb, mb_agent_stride, h2, out, c, act, dz2, dz2_bf16, stats, n->H2, n->O);
}

/* DQN TD loss of agents a0..a0+K-1 (net a) and its backward pass to the hidden layer.
 * batch rows: obs(4), next_obs(4), action, reward, terminated at batch + k * stride + m * 11.
 * out (K, M, O) online Q-values, tout (K, M, O) target Q-values of next_obs. */
INLINE void dqn_loss_bwd_body(const mlp_t *n, const mlp_t *g, int64_t a0, int64_t K, int64_t M,
                  const float *batch, int64_t batch_agent_stride, float gamma, const float *h2,
                  const float *out, const float *tout, int act, void *dz2, int dz2_bf16, float *stats,
    const int64_t H, const int64_t O) {
    float dout[M * O];
    for (int64_t k = 0; k < K; k++) {
        const float *rows = batch + k * batch_agent_stride;
        double l_sum = 0.0, q_sum = 0.0;
        for (int64_t m = 0; m < M; m++) {
            const float *r = rows + m * 11;
            const float *t = tout + (k * M + m) * O, *q = out + (k * M + m) * O;
            float tmax = t[0];
            for (int64_t o = 1; o < O; o++) tmax = t[o] > tmax ? t[o] : tmax;
            const float target = r[9] + gamma * tmax * (1.0f - r[10]);
            const int64_t a = r[8] > 0.5f ? 1 : 0;
            const float err = q[a] - target;
            l_sum += (double)err * err;
            q_sum += q[a];
            for (int64_t o = 0; o < O; o++) dout[m * O + o] = 0.0f;
            dout[m * O + a] = err * (2.0f / (float)M);
        }
        stats[k * 2 + 0] = (float)(l_sum / M);
        stats[k * 2 + 1] = (float)(q_sum / M);
        const int64_t p = a0 + k, zoff = k * M * H;
        void *dz = dz2_bf16 ? (void *)((uint16_t *)dz2 + zoff) : (void *)((float *)dz2 + zoff);
        head_bwd_net(M, H, O, h2 + zoff, dout, n->W3 + p * H * O, act, g->W3 + p * H * O,
                     g->b3 + p * O, dz, dz2_bf16, g->b2 + p * H);
    }
}

void dqn_loss_bwd(const mlp_t *n, const mlp_t *g, int64_t a0, int64_t K, int64_t M,
                  const float *batch, int64_t batch_agent_stride, float gamma, const float *h2,
                  const float *out, const float *tout, int act, void *dz2, int dz2_bf16, float *stats) {
    if (STANDARD(n))
        dqn_loss_bwd_body(n, g, a0, K, M, batch, batch_agent_stride, gamma, h2, out, tout, act, dz2, dz2_bf16, stats, 64, 2);
    else
        dqn_loss_bwd_body(n, g, a0, K, M, batch, batch_agent_stride, gamma, h2, out, tout, act, dz2, dz2_bf16, stats, n->H2, n->O);
}

/* Backward through the input layer: dz1 = dh1 * act'(h1), gb1 = sum_m dz1, gW1 = x^T dz1, for
 * nets p = net0 + j, j < nets (input addressing as in hidden1_fwd). dh1 (nets, M, H1). */
INLINE void hidden1_bwd_body(const mlp_t *n, const mlp_t *g, int64_t nets, int64_t net0, int64_t nets_per_in,
                 int64_t M, const float *x, int64_t x_block_stride, int64_t x_row_stride,
                 const float *h1, const void *dh1, int dh1_bf16, int act,
    const int64_t I, const int64_t H) {
    float gw[I * H], gb[H], dz[H];
    for (int64_t j = 0; j < nets; j++) {
        const int64_t p = net0 + j;
        const float *xb = x + (j / nets_per_in) * x_block_stride;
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

void hidden1_bwd(const mlp_t *n, const mlp_t *g, int64_t nets, int64_t net0, int64_t nets_per_in,
                 int64_t M, const float *x, int64_t x_block_stride, int64_t x_row_stride,
                 const float *h1, const void *dh1, int dh1_bf16, int act) {
    if (STANDARD(n))
        hidden1_bwd_body(n, g, nets, net0, nets_per_in, M, x, x_block_stride, x_row_stride, h1, dh1, dh1_bf16, act, 4, 64);
    else
        hidden1_bwd_body(n, g, nets, net0, nets_per_in, M, x, x_block_stride, x_row_stride, h1, dh1, dh1_bf16, act, n->I, n->H1);
}

/* ---------------------------------------------------------------------------------------------
 * Per-agent gradient clipping and Adam for agents a0..a0+K-1, each owning nets_per_agent
 * consecutive nets. gW2 (K * nets_per_agent, H1, H2), fp32 or bf16, is the hidden-layer weight
 * gradient from torch; it is copied into g first. torch semantics: clip_grad_norm_ per agent
 * (coef = max_norm / (norm + 1e-6), at most 1; no clipping when max_norm <= 0), then Adam
 * (lerp first moment, denom = sqrt(v) / sqrt(1 - b2^t) + eps). Afterwards the bf16 copies of W2
 * (W2b, (n, H1, H2)) and of its transpose (W2tb, (n, H2, H1)) are refreshed when not NULL, and so
 * is the fp32 transpose W2t. norms (K) receives the pre-clip norms. */
typedef struct {
    float max_norm, lr, beta1, beta2, eps;
    int64_t step;
} adam_t;

static float seg_sq(const float *p, int64_t len) { return dot(p, p, len); }

static void adam_seg(float *p, float *gr, float *m, float *v, int64_t len, float coef,
                     float one_m_b1, float b2, float one_m_b2, float step_size, float bc2_sqrt,
                     float eps) {
    for (int64_t i = 0; i < len; i++) {
        const float gg = gr[i] * coef; /* the clipped gradient is not stored back: unused */
        const float mi = m[i] + one_m_b1 * (gg - m[i]);
        const float vi = b2 * v[i] + one_m_b2 * gg * gg;
        m[i] = mi;
        v[i] = vi;
        p[i] -= step_size * mi / (sqrtf(vi) / bc2_sqrt + eps);
    }
}

void clip_adam(const mlp_t *prm, const mlp_t *g, const mlp_t *m1, const mlp_t *m2, int64_t a0,
               int64_t K, int64_t nets_per_agent, const void *gW2, int gW2_bf16, const adam_t *h,
               uint16_t *W2b, uint16_t *W2tb, float *W2t, float *norms) {
    const int64_t I = prm->I, H1 = prm->H1, H2 = prm->H2, O = prm->O;
    const int64_t sizes[6] = {I * H1, H1, H1 * H2, H2, H2 * O, O};
    const float b1 = h->beta1, b2 = h->beta2;
    const float bc1 = 1.0f - powf(b1, (float)h->step), bc2 = 1.0f - powf(b2, (float)h->step);
    const float step_size = h->lr / bc1, bc2_sqrt = sqrtf(bc2);
    for (int64_t k = 0; k < K; k++) {
        double sq = 0.0;
        for (int64_t t = 0; t < nets_per_agent; t++) {
            const int64_t jl = k * nets_per_agent + t, p = (a0 + k) * nets_per_agent + t;
            float *dst = g->W2 + p * H1 * H2;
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
        for (int64_t t = 0; t < nets_per_agent; t++) {
            const int64_t p = (a0 + k) * nets_per_agent + t;
            float *ps[6] = {prm->W1, prm->b1, prm->W2, prm->b2, prm->W3, prm->b3};
            float *gs[6] = {g->W1, g->b1, g->W2, g->b2, g->W3, g->b3};
            float *ms[6] = {m1->W1, m1->b1, m1->W2, m1->b2, m1->W3, m1->b3};
            float *vs[6] = {m2->W1, m2->b1, m2->W2, m2->b2, m2->W3, m2->b3};
            for (int s = 0; s < 6; s++) {
                const int64_t off = p * sizes[s];
                adam_seg(ps[s] + off, gs[s] + off, ms[s] + off, vs[s] + off, sizes[s], coef,
                         1.0f - b1, b2, 1.0f - b2, step_size, bc2_sqrt, h->eps);
            }
            const float *W = prm->W2 + p * H1 * H2;
            if (W2b)
                for (int64_t i = 0; i < H1 * H2; i++) W2b[p * H1 * H2 + i] = f2bf(W[i]);
            if (W2tb)
                for (int64_t i = 0; i < H1; i++)
                    for (int64_t o = 0; o < H2; o++) W2tb[p * H1 * H2 + o * H1 + i] = f2bf(W[i * H2 + o]);
            if (W2t)
                for (int64_t i = 0; i < H1; i++)
                    for (int64_t o = 0; o < H2; o++) W2t[p * H1 * H2 + o * H1 + i] = W[i * H2 + o];
        }
    }
}

/* Refresh the W2 shadows (see clip_adam) of nets net0..net0+nets-1 from the fp32 weights. */
void refresh_shadows(const mlp_t *prm, int64_t net0, int64_t nets, uint16_t *W2b, uint16_t *W2tb,
                     float *W2t) {
    const int64_t H1 = prm->H1, H2 = prm->H2;
    for (int64_t p = net0; p < net0 + nets; p++) {
        const float *W = prm->W2 + p * H1 * H2;
        for (int64_t i = 0; i < H1; i++)
            for (int64_t o = 0; o < H2; o++) {
                const float w = W[i * H2 + o];
                if (W2b) W2b[p * H1 * H2 + i * H2 + o] = f2bf(w);
                if (W2tb) W2tb[p * H1 * H2 + o * H1 + i] = f2bf(w);
                if (W2t) W2t[p * H1 * H2 + o * H1 + i] = w;
            }
    }
}

/* ---------------------------------------------------------------------------------------------
 * Random numbers (bit-exact twins of symreward.rl.rng, see there). */
static inline uint64_t mix32(uint64_t x) {
    x ^= x >> 16;
    x = (x * 0x7FEB352Du) & 0xFFFFFFFFu;
    x ^= x >> 15;
    x = (x * 0x2C1B3C6Du) & 0xFFFFFFFFu;
    x ^= x >> 16;
    return x;
}

/* out (K, n) int64: hash32(keys[k], counter, lane i) for i < n. */
void hash32_fill(const int64_t *keys, int64_t K, int64_t counter, int64_t n, int64_t *out) {
    const uint64_t c_lo = ((uint64_t)counter * 0x61C88647u) & 0xFFFFFFFFu;
    const uint64_t c_hi = ((uint64_t)counter >> 32) & 0xFFFFFFFFu;
    for (int64_t k = 0; k < K; k++) {
        uint64_t base = mix32(((uint64_t)keys[k] + c_lo) & 0xFFFFFFFFu);
        base = mix32(base ^ c_hi);
        int64_t *o = out + k * n;
        for (int64_t i = 0; i < n; i++) {
            const uint64_t lane = mix32((((uint64_t)i & 0xFFFFFFFFu) * 0x297A2D39u + 0x9E37u) & 0xFFFFFFFFu);
            o[i] = (int64_t)mix32(base ^ lane);
        }
    }
}

/* Fisher-Yates shuffles: row r of out (R, n) becomes a permutation of 0..n-1 drawn with the
 * 32-bit numbers bits[r, :] (for i = n-1 .. 1: swap i with bits[r, i] mod (i + 1)). */
void permutations(const int64_t *bits, int64_t R, int64_t n, int64_t *out) {
    for (int64_t r = 0; r < R; r++) {
        int64_t *o = out + r * n;
        const int64_t *b = bits + r * n;
        for (int64_t i = 0; i < n; i++) o[i] = i;
        for (int64_t i = n - 1; i > 0; i--) {
            const int64_t j = (int64_t)((uint64_t)b[i] % (uint64_t)(i + 1));
            const int64_t t = o[i];
            o[i] = o[j];
            o[j] = t;
        }
    }
}
