/* The C interface of symreward.native: the sizes and row layouts the kernels assume, the
 * structs they take, and every exported function (each source includes this header, so the
 * compiler checks each definition against its declaration here).
 *
 * The Python side mirrors this file once, in symreward/native/abi.py (ctypes Structures with
 * the same field names, the constants, the function signatures); tests/test_native_abi.py checks
 * that mirror against the table abi.c exports (offsetof, sizeof and the type of every field) and
 * against the prototypes below. Arrays are row-major and contiguous unless a stride is given;
 * bf16 values are stored as uint16_t. Long argument lists are structs (one pointer per call). */
#ifndef SYMREWARD_NATIVE_COMMON_H
#define SYMREWARD_NATIVE_COMMON_H
#include <stdint.h>

/* --- sizes and layouts ------------------------------------------------------------------- */

enum { OBS_DIM = 4 }; /* a CartPole observation (and state): x, x_dot, theta, theta_dot */

/* Columns of the (B, CP_PARAMS) float64 physics parameters, one row per environment. */
enum cartpole_param {
    CP_FORCE_MAG, CP_POLEMASS_LENGTH, CP_TOTAL_MASS, CP_GRAVITY, CP_LENGTH, CP_MASSPOLE, CP_TAU,
    CP_PARAMS
};

/* Columns of a PPO minibatch row (PPO_ROW floats): observation, action (0/1), old log
 * probability, advantage, return, old value. */
enum ppo_column {
    PPO_OBS = 0, PPO_ACTION = OBS_DIM, PPO_LOGPROB, PPO_ADVANTAGE, PPO_RETURN, PPO_VALUE, PPO_ROW
};

/* Columns of a DQN replay row (DQN_ROW floats): observation, next observation, action (0/1),
 * reward, terminated (0/1). */
enum dqn_column {
    DQN_OBS = 0, DQN_NEXT_OBS = OBS_DIM, DQN_ACTION = 2 * OBS_DIM, DQN_REWARD, DQN_TERMINATED,
    DQN_ROW
};

enum { ACT_TANH = 0, ACT_RELU = 1 }; /* hidden activations */

/* The thesis's networks, 4 -> 64 -> 64 -> 2, and those of the same hidden sizes for the other
 * environments' observation and action counts (inputs 2, 4 or 6, outputs 2 or 3: MountainCar
 * 2 -> 3, Acrobot 6 -> 3): the kernels have a copy of each loop nest with these sizes as
 * constants (SIZE_DISPATCH in kernels.c), and only they take the AMX path. STD_I and STD_O are
 * CartPole's; STD_O_MAX the most outputs a standard net has (the AMX workspace is sized for it). */
enum { STD_I = OBS_DIM, STD_H1 = 64, STD_H2 = 64, STD_O = 2, STD_O_MAX = 3 };

/* The row layouts above are CartPole's (I = OBS_DIM inputs). A net with I inputs reads rows of
 * the same columns, shifted: the observation is I wide (DQN: both observations). */
#define PPO_ROW_FLOATS(I) ((I) + PPO_ROW - OBS_DIM)
#define PPO_COL(c, I) ((c) + (I) - OBS_DIM) /* column c >= PPO_ACTION */
#define DQN_ROW_FLOATS(I) (2 * (I) + DQN_ROW - 2 * OBS_DIM)
#define DQN_COL(c, I) ((c) + 2 * ((I) - OBS_DIM)) /* column c >= DQN_ACTION */

/* The environments a rollout can step (rollout_t.env_kind): CartPole (env.c), MountainCar-v0
 * and Acrobot-v1 (classic.c). */
enum env_kind { ENV_CARTPOLE = 0, ENV_MOUNTAINCAR = 1, ENV_ACROBOT = 2 };

/* The AMX steps take minibatches of a multiple of AMX_ROWS rows (the fp32 steps of a multiple
 * of 4). Their workspace (see amx_workspace_floats) holds two slots of AMX_SLOT_FLOATS(M)
 * floats, one per net trained at once: h1, h2, dh1 (M x 64 fp32 each), out (M x STD_O_MAX
 * fp32), then h1, h1^T, dz2 and dz2 in VNNI layout as bf16 (M x 64 each, two per float; the
 * fp32 steps keep their fp32 dz2 there instead), and AMX_SLOT_PAD floats of padding; after
 * the slots, the loss gradients LOSS_ROWS_FLOATS(M, STD_O_MAX). */
enum { AMX_ROWS = 32, AMX_SLOT_PAD = 32 };
#define AMX_SLOT_FLOATS(M) ((3 * STD_H2 + STD_O_MAX + 4 * STD_H2 / 2) * (M) + AMX_SLOT_PAD)

/* What kernels_build_features() reports: the instruction sets kernels.c was compiled for and
 * whether AddressSanitizer instruments it (tests check that a special build is what they ran). */
enum build_feature { BUILD_AVX512F = 1, BUILD_AVX512BF16 = 2, BUILD_AMX = 4, BUILD_ASAN = 8 };

/* Per-row scratch of a loss kernel with M rows and O outputs: the (normalised) advantages and
 * the gradients with respect to the actor's and the critic's outputs (DQN uses less). */
#define LOSS_ROWS_FLOATS(M, O) ((M) * (1 + 2 * (O)))

/* --- structs ----------------------------------------------------------------------------- */

/* The six parameter segments of n stacked two-hidden-layer MLPs I -> H1 -> H2 -> O:
 * W1 (n, I, H1), b1 (n, H1), W2 (n, H1, H2), b2 (n, H2), W3 (n, H2, O), b3 (n, O). */
typedef struct {
    int64_t I, H1, H2, O;
    float *W1, *b1, *W2, *b2, *W3, *b3; /* segment starts (net 0) */
} mlp_t;

/* A group of nets of one stacked MLP and the rows they read: nets p = net0 + j * net_step for
 * j < nets, M rows each; net j reads input block j / nets_per_in, whose row m starts at
 * x + block * x_block_stride + m * x_row_stride (feature axis contiguous). */
typedef struct {
    const mlp_t *net;
    int64_t nets, net0, net_step, nets_per_in, M;
    const float *x;
    int64_t x_block_stride, x_row_stride;
    int32_t act;
    float *scratch; /* kernel_scratch_floats(net, M) floats */
} nets_t;

/* A loss kernel's agents a0..a0+K-1: agent k's M rows at rows + k * agent_stride (PPO_ROW or
 * DQN_ROW floats each), its nets' h2 and out from head_fwd; writes the output-layer gradients
 * of those nets into grad, dz2 (nets, M, H2) (bf16 if dz2_bf16) and stats. */
typedef struct {
    const mlp_t *net, *grad;
    int64_t a0, K, M;
    const float *rows;
    int64_t agent_stride;
    const float *h2, *out; /* (nets, M, H2), (nets, M, O) */
    void *dz2;
    int32_t dz2_bf16, act;
    float *stats;   /* (K, 3) PPO: loss, value loss, entropy; (K, 2) DQN: TD loss, mean Q */
    float *scratch; /* kernel_scratch_floats(net, M) floats */
} loss_t;

/* What an optimiser step updates: parameters P from gradients G with Adam moments M1, M2, and
 * the copies of W2 a trainer keeps (NULL: not kept): bf16 W2b (n, H1, H2), its transpose W2tb
 * (n, H2, H1), the fp32 transpose W2t, and the AMX (VNNI) operands W2v and W2tv (see
 * write_shadows in kernels.c; W2tb, W2v and W2tv are built from W2b, so they need it). */
typedef struct {
    const mlp_t *P, *G, *M1, *M2;
    uint16_t *W2b, *W2tb;
    float *W2t;
    uint16_t *W2v, *W2tv;
} trainer_t;

/* An AMX step's agents a0..a0+K-1, M rows each (agent k's at rows + k * agent_stride), its
 * workspace ws (amx_workspace_floats(M) floats) and outputs stats, norms (see the functions). */
typedef struct {
    int64_t a0, K, M;
    const float *rows;
    int64_t agent_stride;
    float *ws, *stats, *norms;
} amx_batch_t;

typedef struct {
    float clip_coef, ent_coef, vf_coef;
    int32_t norm_adv, clip_vloss;
} ppo_coef_t;

/* Adam and per-agent clipping: no clipping when max_norm <= 0; step is Adam's t (from 1).
 * decay: AdamW's decoupled weight decay, the factor 1 - lr * weight_decay every parameter is
 * multiplied by before the Adam update (1: none, plain Adam). */
typedef struct {
    float max_norm, lr, beta1, beta2, eps, decay;
    int64_t step;
} adam_t;

typedef struct {
    double reset_low, reset_high, x_threshold, theta_threshold;
    int64_t max_steps;
} env_consts_t;

/* One step of B CartPoles: state (B, OBS_DIM) and elapsed (B) are read, new_state, new_elapsed
 * (may be state, elapsed) and the outputs written; params (B, CP_PARAMS); noise (B, OBS_DIM)
 * uniforms for the states of envs that reset. */
typedef struct {
    int64_t B;
    const double *state;
    const int64_t *elapsed;
    const uint8_t *push_right;
    const double *params, *noise;
    double *new_state;
    int64_t *new_elapsed;
    float *obs, *final_obs;          /* (B, OBS_DIM): after any reset; before it */
    uint8_t *terminated, *truncated; /* (B) */
    int64_t *episode_length;         /* (B): length of the episode that ended, else 0 */
} cartpole_step_t;

/* `steps` environment steps of K agents x E environments of kind env_kind (see rollout.c and
 * env_kind). Per-step arrays have `steps` rows of B = K * E entries (x I, the net's inputs =
 * the env's observation width, for observations; x O for logits; x the env's state width S and
 * reset-noise width N for state and noise: CartPole 4, 4; MountainCar 2, 1; Acrobot 4, 4). */
typedef struct {
    const mlp_t *net;
    int32_t kind, act; /* kind 0: PPO (actor = net 2k), 1: DQN (Q-network k), 2: PPO greedy */
    const uint16_t *W2b;
    int32_t round_z2;
    int64_t agents, envs, steps;
    float *obs;                 /* (B, I) current observations, updated */
    double *state;              /* (B, S) updated */
    int64_t *elapsed;           /* (B) updated */
    const double *params;       /* (B, CP_PARAMS / MC_PARAMS / AC_PARAMS) */
    const env_consts_t *consts; /* classic envs read reset_low, reset_high, max_steps */
    const float *u;             /* (steps, B) */
    const uint8_t *rand_a;      /* (steps, B) DQN */
    const float *eps;           /* (steps) DQN */
    const double *noise;        /* (steps, B, N) */
    float *xs, *logits;         /* (steps, B, I) observations acted on; PPO's (steps, B, O) */
    uint8_t *actions;           /* (steps, B) action indices */
    float *final_obs;
    uint8_t *terminated, *truncated;
    int64_t *lengths;
    float *qvalues;             /* (B, O): DQN's Q-values of the current step */
    float *scratch;             /* kernel_scratch_floats(net, envs) floats */
    float *rewards;             /* (steps, B) the env's rewards, or NULL (not kept) */
    int32_t env_kind;           /* enum env_kind */
} rollout_t;

/* One field of a struct above, as abi.c describes it: kind "i32", "i64", "f32", "f64" or "ptr";
 * a row with an empty field gives the size of the whole struct. */
typedef struct {
    const char *record, *field, *kind;
    int64_t offset, size;
} abi_field_t;

typedef struct {
    const char *name;
    int64_t value;
} abi_constant_t;

/* --- functions --------------------------------------------------------------------------- */

/* kernels.c (see there for what each computes) */
void hidden1_fwd(const nets_t *g, float *h1, uint16_t *h1b);
void head_fwd(const nets_t *g, const void *z2, int z2_bf16, float *h2, float *out);
void mlp_fwd(const nets_t *g, const uint16_t *W2b, int round_z2, float *out);
void hidden1_bwd(const nets_t *g, const mlp_t *grad, const float *h1, const void *dh1,
                 int dh1_bf16);
void ppo_loss_bwd(const loss_t *l, const ppo_coef_t *c);
void dqn_loss_bwd(const loss_t *l, const float *target_out, float gamma, float beta);
void clip_adam(const trainer_t *t, const adam_t *h, int64_t a0, int64_t K,
               int64_t nets_per_agent, const void *gW2, int gW2_bf16, float *norms);
void refresh_shadows(const trainer_t *t, int64_t net0, int64_t nets);
int64_t kernel_scratch_floats(const mlp_t *n, int64_t M);
int kernels_build_features(void);
int amx_enable(void);
int64_t amx_workspace_floats(int64_t M);
int ppo_agents_step_amx(const trainer_t *t, const amx_batch_t *b, const ppo_coef_t *c,
                        const adam_t *h);
int ppo_update_amx(const trainer_t *t, const amx_batch_t *b, int64_t n_mb, const ppo_coef_t *c,
                   const adam_t *h);
int dqn_agents_step_amx(const trainer_t *t, const amx_batch_t *b, const trainer_t *target,
                        float gamma, float beta, const adam_t *h);
int ppo_agents_step_f32(const trainer_t *t, const amx_batch_t *b, const ppo_coef_t *c,
                        const adam_t *h);
int ppo_update_f32(const trainer_t *t, const amx_batch_t *b, int64_t n_mb, const ppo_coef_t *c,
                   const adam_t *h);
int dqn_agents_step_f32(const trainer_t *t, const amx_batch_t *b, const trainer_t *target,
                        float gamma, float beta, const adam_t *h);
int f32_steps_fma(void);

/* env.c */
void cartpole_step(const cartpole_step_t *s, const env_consts_t *c);

/* rollout.c */
void rollout(const rollout_t *r);

/* rng.c */
void hash32_fill(const int64_t *keys, int64_t K, int64_t counter, int64_t n, int64_t *out);
void permutations(const int64_t *bits, int64_t R, int64_t n, int64_t *out);

/* abi.c */
const abi_field_t *symreward_abi_fields(int64_t *count);
const abi_constant_t *symreward_abi_constants(int64_t *count);

/* --- classic.c: batched MountainCar-v0 and Acrobot-v1 ------------------------------------ */

/* state, observation and reset-noise widths (MountainCar: position, velocity; one uniform per
 * reset. Acrobot: theta1, theta2, dtheta1, dtheta2; cos/sin of both angles and both velocities) */
enum classic_sizes {
    MC_STATE_DIM = 2, MC_OBS_DIM = 2, MC_NOISE_DIM = 1,
    AC_STATE_DIM = 4, AC_OBS_DIM = 6, AC_NOISE_DIM = 4
};

/* Columns of the (B, MC_PARAMS) float64 MountainCar constants, one row per environment. */
enum mountaincar_param {
    MC_FORCE, MC_GRAVITY, MC_MAX_SPEED, MC_MIN_POSITION, MC_MAX_POSITION, MC_GOAL_POSITION,
    MC_GOAL_VELOCITY, MC_PARAMS
};

/* Columns of the (B, AC_PARAMS) float64 Acrobot constants: dt, then the products of gymnasium's
 * _dsdt that do not depend on the state (see _packed_row in symreward/envs/acrobot.py), the
 * velocity bounds. */
enum acrobot_param {
    AC_DT, AC_D1_CONST, AC_D1_SQ, AC_D1_COS, AC_M2, AC_I1, AC_I2, AC_D2_SQ, AC_D2_COS, AC_PHI2,
    AC_PHI1_SQ, AC_PHI1_CROSS, AC_PHI1_COS, AC_DD2_SQ, AC_DD2_DEN, AC_MAX_VEL_1, AC_MAX_VEL_2,
    AC_PARAMS
};

/* One step of B environments of one kind: state (B, S) and elapsed (B) are read, new_state,
 * new_elapsed (may be state, elapsed) and the outputs written; actions (B) in 0..2; params
 * (B, P); noise (B, N) uniforms for the states of envs that reset, as
 * reset_low + (reset_high - reset_low) * u; episodes truncate at max_steps. */
typedef struct {
    int64_t B;
    const double *state;
    const int64_t *elapsed, *actions;
    const double *params, *noise;
    double *new_state;
    int64_t *new_elapsed;
    float *obs, *final_obs;          /* (B, O): after any reset; before it */
    float *reward;                   /* (B) */
    uint8_t *terminated, *truncated; /* (B) */
    int64_t *episode_length;         /* (B): length of the episode that ended, else 0 */
    double reset_low, reset_high;
    int64_t max_steps;
} classic_step_t;

int64_t mountaincar_step(const classic_step_t *s);
int64_t acrobot_step(const classic_step_t *s);
#endif
