"""Batched CartPole in torch, step-for-step equal to gymnasium's ``CartPole-v1``.

One :class:`BatchedCartPole` holds ``B`` environments as one ``(B, 4)`` float64 state tensor
(columns ``x, x_dot, theta, theta_dot``), each with its own physical parameters. The equations,
their floating-point evaluation order, the Euler integrator, the thresholds, the reward (1.0 on
every step, the terminating one included) and the 500-step truncation are gymnasium's
(``gymnasium/envs/classic_control/cartpole.py`` plus its ``TimeLimit`` wrapper). Observations
are the float32 rounding of the float64 state, as in gymnasium.

Episodes that end are reset in the same call (same-step autoreset): ``StepResult.obs`` is already
the first observation of the next episode and ``StepResult.final_obs`` holds the last observation
of the one that ended. Reset noise is uniform ``[0, 1)`` noise supplied by the caller, so a caller
that owns one RNG stream per agent gets results that do not depend on the batch size.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
import torch
from torch import Tensor

from symreward.envs.classic import BatchedClassicEnv, StepResult
from symreward.envs.params import CartPoleParams
from symreward.native import abi

__all__ = [
    "BatchedCartPole",
    "StepResult",
    "X_THRESHOLD",
    "THETA_THRESHOLD",
    "MAX_EPISODE_STEPS",
    "RESET_LOW",
    "RESET_HIGH",
]

X_THRESHOLD = 2.4
THETA_THRESHOLD = 12 * 2 * math.pi / 360  # gymnasium's expression, same rounding
MAX_EPISODE_STEPS = 500
RESET_LOW = -0.05
RESET_HIGH = 0.05


def _packed_row(p: CartPoleParams) -> list[float]:
    """One env's row of the (B, 7) constants the C step reads (env.c); the derived ones are
    computed in Python exactly as gymnasium's ``__init__`` does."""
    return [p.force_mag, p.masspole * p.length, p.masspole + p.masscart, p.gravity, p.length,
            p.masspole, p.tau]


class BatchedCartPole(BatchedClassicEnv):
    """``B`` CartPole environments stepped as one tensor program (no Python loop over envs).

    Actions: 1 pushes right, any other value (and False) pushes left (gymnasium: 0/1); bool
    action tensors are accepted. The bookkeeping (state, resets, autoreset, the generator) is
    :class:`symreward.envs.classic.BatchedClassicEnv`'s.

    Args:
        params: one :class:`CartPoleParams` per environment (``B = len(params)``).
        device: torch device of every tensor this env holds and returns.
        max_episode_steps: truncation length (gymnasium's CartPole-v1: 500).
        seed: seed of the env's own ``torch.Generator``, used only when :meth:`step` is called
            without ``reset_noise``. None seeds it non-deterministically.
        reset_low, reset_high: bounds of the reset state, ``low + (high - low) * u``.
    """

    NAME = "CartPole"
    STATE_DIM = 4
    OBS_DIM = 4
    NOISE_DIM = 4
    NUM_ACTIONS = 2
    PARAMS_TYPE = CartPoleParams
    NATIVE_KIND = abi.ENV_CARTPOLE
    UNIT_REWARD = True
    _packed_row = staticmethod(_packed_row)
    params: tuple[CartPoleParams, ...]

    def __init__(
        self,
        params: Sequence[CartPoleParams],
        *,
        device: str | torch.device = "cpu",
        max_episode_steps: int = MAX_EPISODE_STEPS,
        seed: int | None = None,
        reset_low: float = RESET_LOW,
        reset_high: float = RESET_HIGH,
    ) -> None:
        # tuple() first: unlike MountainCar/Acrobot, an int B is not accepted
        super().__init__(tuple(params), device=device, max_episode_steps=max_episode_steps,
                         seed=seed, reset_low=reset_low, reset_high=reset_high)
        col = self._packed.unbind(1)
        self._force_mag, self._polemass_length, self._total_mass = col[0], col[1], col[2]
        self._gravity, self._length, self._masspole = col[3], col[4], col[5]
        self._neg_force_mag = -col[0]  # negation is exact
        self._tau = col[6][:, None]  # (B, 1), multiplies all four rates

    def native_consts(self) -> abi.EnvConsts:
        """The rollout kernel's constants, with CartPole's termination thresholds."""
        return abi.EnvConsts(reset_low=self.reset_low, reset_high=self.reset_high,
                             x_threshold=X_THRESHOLD, theta_threshold=THETA_THRESHOLD,
                             max_steps=self.max_episode_steps)

    # ---------------------------------------------------------------- hooks of the base class
    def _fresh_states(self, noise: Tensor) -> Tensor:
        return self._uniform(noise)

    def _observe(self, state: Tensor) -> Tensor:
        return state.to(torch.float32)

    def _reward(self, terminated: Tensor) -> Tensor:
        return torch.ones(self.num_envs, dtype=torch.float32, device=self.device)

    def _check_actions(self, actions: Tensor) -> Tensor:
        """(B,) integer or bool actions as given, or TypeError / ValueError."""
        if not isinstance(actions, Tensor) or actions.device != self.device:
            actions = torch.as_tensor(actions, device=self.device)
        self._check_action_tensor(actions)
        return actions

    def _check_action_tensor(self, actions: Tensor) -> None:
        if actions.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {tuple(actions.shape)}")
        if actions.is_floating_point() or actions.is_complex():
            raise TypeError(f"actions must be an integer or bool tensor, got {actions.dtype}")

    def _check_action_values(self, actions: Tensor) -> None:
        """Every value is valid: 1 pushes right, anything else pushes left."""

    # ---------------------------------------------------------------- dynamics
    def dynamics(self, state: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        """One Euler step of gymnasium's CartPole equations; pure (touches no env state).

        Args:
            state: (B, 4) float64.
            actions: (B,) integer; 1 pushes right, any other value pushes left (gymnasium: 0/1).

        Returns:
            next_state (B, 4) float64 and terminated (B,) bool.
        """
        self._check_action_tensor(actions)
        x, x_dot, theta, theta_dot = state.unbind(1)
        force = torch.where(actions == 1, self._force_mag, self._neg_force_mag)
        costheta = torch.cos(theta)
        sintheta = torch.sin(theta)
        # Same association order as gymnasium, so float64 results agree to rounding of cos/sin.
        temp = (force + self._polemass_length * torch.square(theta_dot) * sintheta) / self._total_mass
        thetaacc = (self._gravity * sintheta - costheta * temp) / (
            self._length * (4.0 / 3.0 - self._masspole * torch.square(costheta) / self._total_mass)
        )
        xacc = temp - self._polemass_length * thetaacc * costheta / self._total_mass
        # x + tau * x_dot, x_dot + tau * xacc, ... for all four columns in one multiply-add
        rates = torch.stack((x_dot, xacc, theta_dot, thetaacc), dim=1)
        next_state = state + self._tau * rates
        # |x| > t is exactly (x < -t) | (x > t), NaN included (False either way)
        terminated = (next_state[:, 0].abs() > X_THRESHOLD) | (
            next_state[:, 2].abs() > THETA_THRESHOLD
        )
        return next_state, terminated

    def _native_step(self, native: object, actions: Tensor, reset_noise: Tensor | None) -> StepResult:
        """:meth:`step` in one C call (env.c: the same float64 operations in the same order)."""
        push_right = actions if actions.dtype == torch.bool else actions == 1
        noise = self._noise(reset_noise).contiguous()
        state, elapsed, obs, final_obs, terminated, truncated, length = native.cartpole_step(
            self.state.contiguous(), self._elapsed.contiguous(), push_right.contiguous(),
            self._packed, noise, reset_low=self.reset_low, reset_high=self.reset_high,
            max_steps=self.max_episode_steps, x_threshold=X_THRESHOLD,
            theta_threshold=THETA_THRESHOLD)
        self._state, self._elapsed = state, elapsed
        return StepResult(obs=obs, reward=self._reward(terminated), terminated=terminated,
                          truncated=truncated, final_obs=final_obs, episode_length=length)
