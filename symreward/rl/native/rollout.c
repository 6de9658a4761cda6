#include <stdint.h>
#include <string.h>

#include "common.h"

/* Rollouts: `steps` environment steps of K agents x E CartPoles in one call (policy forward,
 * action, env step; cartpole_step is in env.c). kind 0 = PPO: the actor is net 2k, action 1 iff
 * u < logit1 - logit0 (u = logit of a uniform), logits (steps, K, E, O) are kept. kind 1 = DQN:
 * Q-network k, action = rand_a if u < eps[t] else argmax (ties -> 0). obs (K*E, 4) is the
 * current observation (updated); state, elapsed (the env's, updated in place) and params
 * (K*E, 7) as in cartpole_step. Per step t the outputs xs (obs acted on), final_obs,
 * actions, terminated, truncated, episode_length are written at row t. */
typedef struct {
    double reset_low, reset_high, x_threshold, theta_threshold;
    int64_t max_steps;
} env_consts_t;

void rollout(const mlp_t *n, int kind, int64_t K, int64_t E, int64_t steps, int act,
             const uint16_t *W2b, int round_z2, float *obs, double *state, int64_t *elapsed,
             const double *params, const env_consts_t *ec, const float *u, const uint8_t *rand_a,
             const float *eps, const double *noise, float *xs, float *logits, uint8_t *actions,
             float *final_obs, uint8_t *terminated, uint8_t *truncated, int64_t *lengths,
             float *scratch /* (K*E, O) */) {
    const int64_t B = K * E, O = n->O;
    for (int64_t t = 0; t < steps; t++) {
        memcpy(xs + t * B * 4, obs, sizeof(float) * B * 4);
        float *out = kind == 0 ? logits + t * B * O : scratch;
        mlp_fwd(n, K, 0, kind == 0 ? 2 : 1, 1, E, obs, E * 4, 4, act, W2b, round_z2, out);
        uint8_t *a = actions + t * B;
        const float *ut = u + t * B;
        for (int64_t b = 0; b < B; b++) {
            const float d = out[b * O + 1] - out[b * O + 0];
            if (kind == 0)
                a[b] = ut[b] < d;
            else
                a[b] = ut[b] < eps[t] ? rand_a[t * B + b] : (d > 0.0f);
        }
        cartpole_step(B, state, elapsed, a, params, noise + t * B * 4, ec->reset_low,
                      ec->reset_high, ec->max_steps, ec->x_threshold, ec->theta_threshold, state,
                      elapsed, obs, final_obs + t * B * 4, terminated + t * B, truncated + t * B,
                      lengths + t * B);
    }
}
