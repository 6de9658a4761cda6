/* Declarations shared by the kernel sources (see kernels.c for the layout of a stacked MLP). */
#ifndef SYMREWARD_NATIVE_COMMON_H
#define SYMREWARD_NATIVE_COMMON_H
#include <stdint.h>

/* The six parameter segments of n stacked two-hidden-layer MLPs I -> H1 -> H2 -> O. */
typedef struct {
    int64_t I, H1, H2, O;
    float *W1, *b1, *W2, *b2, *W3, *b3; /* segment starts (net 0) */
} mlp_t;

enum { ACT_TANH = 0, ACT_RELU = 1 };

/* kernels.c */
void mlp_fwd(const mlp_t *n, int64_t nets, int64_t net0, int64_t net_step, int64_t nets_per_in,
             int64_t M, const float *x, int64_t x_block_stride, int64_t x_row_stride, int act,
             const uint16_t *W2b, int round_z2, float *out);

/* env.c */
void cartpole_step(int64_t B, const double *state, const int64_t *elapsed, const uint8_t *push_right,
                   const double *params, const double *noise, double reset_low, double reset_high,
                   int64_t max_steps, double x_threshold, double theta_threshold,
                   double *new_state, int64_t *new_elapsed, float *obs, float *final_obs,
                   uint8_t *terminated, uint8_t *truncated, int64_t *episode_length);
#endif
