/* Batched CartPole step (symreward.envs.cartpole.BatchedCartPole.step), compiled WITHOUT
 * fast-math and without FMA contraction, so every operation rounds as gymnasium's float64 numpy
 * code does (the same association order; cos/sin from the C library, as numpy's). */
#include <math.h>
#include <stdint.h>

#include "common.h"

/* params (B, 7): force_mag, polemass_length, total_mass, gravity, length, masspole, tau.
 * state (B, 4) and elapsed (B) are read; new_state, new_elapsed and the outputs are written
 * (new_state may be state and new_elapsed elapsed: each env is read before it is written). */
void cartpole_step(int64_t B, const double *state, const int64_t *elapsed, const uint8_t *push_right,
                   const double *params, const double *noise, double reset_low, double reset_high,
                   int64_t max_steps, double x_threshold, double theta_threshold,
                   double *new_state, int64_t *new_elapsed, float *obs, float *final_obs,
                   uint8_t *terminated, uint8_t *truncated, int64_t *episode_length) {
    const double span = reset_high - reset_low;
    for (int64_t b = 0; b < B; b++) {
        const double *s = state + 4 * b, *p = params + 7 * b;
        const double x = s[0], x_dot = s[1], theta = s[2], theta_dot = s[3];
        const double force = push_right[b] ? p[0] : -p[0];
        const double costheta = cos(theta), sintheta = sin(theta);
        const double temp = (force + p[1] * (theta_dot * theta_dot) * sintheta) / p[2];
        const double thetaacc = (p[3] * sintheta - costheta * temp) /
                                (p[4] * (4.0 / 3.0 - p[5] * (costheta * costheta) / p[2]));
        const double xacc = temp - p[1] * thetaacc * costheta / p[2];
        const double tau = p[6];
        const double nx[4] = {x + tau * x_dot, x_dot + tau * xacc, theta + tau * theta_dot,
                              theta_dot + tau * thetaacc};
        const int term = fabs(nx[0]) > x_threshold || fabs(nx[2]) > theta_threshold;
        const int64_t e = elapsed[b] + 1;
        const int trunc = e >= max_steps;
        const int done = term || trunc;
        double *ns = new_state + 4 * b;
        for (int i = 0; i < 4; i++) {
            ns[i] = done ? reset_low + span * noise[4 * b + i] : nx[i];
            obs[4 * b + i] = (float)ns[i];
            final_obs[4 * b + i] = (float)nx[i];
        }
        new_elapsed[b] = done ? 0 : e;
        terminated[b] = (uint8_t)term;
        truncated[b] = (uint8_t)trunc;
        episode_length[b] = done ? e : 0;
    }
}
