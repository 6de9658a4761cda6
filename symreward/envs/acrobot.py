"""Batched Acrobot in torch (and C), step for step equal to gymnasium's ``Acrobot-v1``.

One :class:`BatchedAcrobot` holds ``B`` environments as one ``(B, 4)`` float64 state tensor
(columns ``theta1, theta2, dtheta1, dtheta2``), each with its own :class:`AcrobotParams`. The
dynamics are gymnasium's ``book`` equations (``book_or_nips = "book"``, its default), integrated
by its one-step RK4 over ``dt`` in float64 with the same association order; then the angles are
wrapped into [-pi, pi] and the velocities bounded to +-4 pi, +-9 pi exactly as its ``wrap`` and
``bound`` do. The reward is -1.0 per step and 0.0 on the terminating one (the tip above the bar:
``-cos(theta1) - cos(theta2 + theta1) > 1.0``); episodes are truncated at 500 steps. The torque
noise is 0 (gymnasium's default); this class has none.

gymnasium's reset state is float32 (``uniform(-0.1, 0.1, 4).astype(float32)``), so the first step
starts from those float32 values and the reset observation's cos/sin are numpy's float32 ones;
after a step the state is float64. Observations are ``(cos t1, sin t1, cos t2, sin t2, dt1, dt2)``
in float32. The trig and the squares are the C library's, as numpy's float64 scalars compute them
(see :mod:`symreward.envs.libm`): on the CPU both the torch path and the C step reproduce
gymnasium's trajectories bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from symreward.envs import libm
from symreward.envs.classic import BatchedClassicEnv, StepResult
from symreward.native import abi

__all__ = ["AcrobotParams", "BatchedAcrobot", "StepResult", "MAX_EPISODE_STEPS", "RESET_LOW",
           "RESET_HIGH"]

MAX_EPISODE_STEPS = 500
RESET_LOW = -0.1
RESET_HIGH = 0.1
_PI = math.pi


@dataclass(frozen=True)
class AcrobotParams:
    """Physical parameters of one Acrobot (gymnasium's class attributes, lower-cased; both links
    share ``link_moi``; ``LINK_LENGTH_2`` only matters for rendering and is left out).

    Every field is a finite float > 0.
    """

    dt: float = 0.2
    link_length_1: float = 1.0
    link_mass_1: float = 1.0
    link_mass_2: float = 1.0
    link_com_pos_1: float = 0.5
    link_com_pos_2: float = 0.5
    link_moi: float = 1.0
    gravity: float = 9.8
    max_vel_1: float = 4 * _PI
    max_vel_2: float = 9 * _PI

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise TypeError(f"AcrobotParams.{field.name} must be a real number, got {value!r}")
            value = float(value)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"AcrobotParams.{field.name} must be finite and > 0, got "
                                 f"{value!r}")
            object.__setattr__(self, field.name, value)

    def as_dict(self) -> dict[str, float]:
        """The ten parameters as a plain ``{name: float}`` dict (JSON-ready)."""
        return dataclasses.asdict(self)


def _packed_row(p: AcrobotParams) -> list[float]:
    """One env's row of the (B, AC_PARAMS) constants (layout: common.h). Each product is the
    prefix of a product in gymnasium's ``_dsdt``, evaluated left to right as Python does there."""
    m1, m2, l1 = p.link_mass_1, p.link_mass_2, p.link_length_1
    lc1, lc2, I1, I2, g = p.link_com_pos_1, p.link_com_pos_2, p.link_moi, p.link_moi, p.gravity
    row = [0.0] * abi.AC_PARAMS
    row[abi.AC_DT] = p.dt
    row[abi.AC_D1_CONST] = m1 * lc1**2
    row[abi.AC_D1_SQ] = l1**2 + lc2**2
    row[abi.AC_D1_COS] = 2 * l1 * lc2
    row[abi.AC_M2] = m2
    row[abi.AC_I1] = I1
    row[abi.AC_I2] = I2
    row[abi.AC_D2_SQ] = lc2**2
    row[abi.AC_D2_COS] = l1 * lc2
    row[abi.AC_PHI2] = m2 * lc2 * g
    row[abi.AC_PHI1_SQ] = -m2 * l1 * lc2
    row[abi.AC_PHI1_CROSS] = 2 * m2 * l1 * lc2
    row[abi.AC_PHI1_COS] = (m1 * lc1 + m2 * l1) * g
    row[abi.AC_DD2_SQ] = m2 * l1 * lc2
    row[abi.AC_DD2_DEN] = m2 * lc2**2 + I2
    row[abi.AC_MAX_VEL_1] = p.max_vel_1
    row[abi.AC_MAX_VEL_2] = p.max_vel_2
    return row


def wrap(x: Tensor, m: float, M: float) -> Tensor:
    """gymnasium's ``wrap``: subtract ``M - m`` while above ``M``, then add it while below ``m``."""
    diff = M - m
    while bool((x > M).any()):
        x = torch.where(x > M, x - diff, x)
    while bool((x < m).any()):
        x = torch.where(x < m, x + diff, x)
    return x


def bound(x: Tensor, m: Tensor, M: Tensor) -> Tensor:
    """gymnasium's ``bound``, ``min(max(x, m), M)`` with Python's builtins (NaN stays NaN)."""
    x = torch.where(m > x, m, x)
    return torch.where(M < x, M, x)


class BatchedAcrobot(BatchedClassicEnv):
    """``B`` Acrobot environments stepped as one tensor program (no Python loop over envs).

    Actions: 0, 1, 2 apply torque -1, 0, +1 at the joint between the links.

    Args:
        params: one :class:`AcrobotParams` per environment (``B = len(params)``); an int ``B``
            means B copies of the defaults.
        device, max_episode_steps, seed, reset_low, reset_high: see
            :class:`symreward.envs.classic.BatchedClassicEnv` (defaults: gymnasium's).
    """

    NAME = "Acrobot"
    STATE_DIM = abi.AC_STATE_DIM
    OBS_DIM = abi.AC_OBS_DIM
    NOISE_DIM = abi.AC_NOISE_DIM
    PARAMS_TYPE = AcrobotParams
    _packed_row = staticmethod(_packed_row)
    params: tuple[AcrobotParams, ...]
    NATIVE_STEP = "acrobot_step"
    NATIVE_KIND = abi.ENV_ACROBOT

    def __init__(
        self,
        params: Sequence[AcrobotParams] | int,
        *,
        device: str | torch.device = "cpu",
        max_episode_steps: int = MAX_EPISODE_STEPS,
        seed: int | None = None,
        reset_low: float = RESET_LOW,
        reset_high: float = RESET_HIGH,
    ) -> None:
        super().__init__(params, device=device, max_episode_steps=max_episode_steps, seed=seed,
                         reset_low=reset_low, reset_high=reset_high)
        self._c = self._packed.unbind(1)
        dt = self._c[abi.AC_DT]
        self._dt, self._dt2, self._dt6 = dt, dt / 2.0, dt / 6.0
        self._torque = torch.tensor([-1.0, 0.0, 1.0], dtype=torch.float64, device=self.device)

    def _derivs(self, s: Tensor, a: Tensor) -> Tensor:
        """gymnasium's ``_dsdt`` (book): (B, 4) rates of state s (B, 4) under torque a (B,)."""
        c = self._c
        theta1, theta2, dtheta1, dtheta2 = s.unbind(1)
        cos2, sin2 = libm.cos(theta2), libm.sin(theta2)
        d1 = c[abi.AC_D1_CONST] + c[abi.AC_M2] * (c[abi.AC_D1_SQ] + c[abi.AC_D1_COS] * cos2)
        d1 = d1 + c[abi.AC_I1] + c[abi.AC_I2]
        d2 = c[abi.AC_M2] * (c[abi.AC_D2_SQ] + c[abi.AC_D2_COS] * cos2) + c[abi.AC_I2]
        phi2 = c[abi.AC_PHI2] * libm.cos(theta1 + theta2 - _PI / 2.0)
        phi1 = (c[abi.AC_PHI1_SQ] * libm.square(dtheta2) * sin2
                - c[abi.AC_PHI1_CROSS] * dtheta2 * dtheta1 * sin2
                + c[abi.AC_PHI1_COS] * libm.cos(theta1 - _PI / 2) + phi2)
        ddtheta2 = ((a + d2 / d1 * phi1 - c[abi.AC_DD2_SQ] * libm.square(dtheta1) * sin2 - phi2)
                    / (c[abi.AC_DD2_DEN] - libm.square(d2) / d1))
        ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
        return torch.stack((dtheta1, dtheta2, ddtheta1, ddtheta2), 1)

    def dynamics(self, state: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        """One RK4 step of gymnasium's Acrobot, then wrap / bound; pure (touches no env state).

        Args:
            state: (B, 4) float64 ``theta1, theta2, dtheta1, dtheta2``.
            actions: (B,) int64 in 0..2.

        Returns:
            next_state (B, 4) float64 and terminated (B,) bool.
        """
        a = self._torque[actions]
        dt, dt2 = self._dt[:, None], self._dt2[:, None]
        # the torque's rate is 0.0, so gymnasium's fifth state component stays a throughout
        k1 = self._derivs(state, a)
        k2 = self._derivs(state + dt2 * k1, a)
        k3 = self._derivs(state + dt2 * k2, a)
        k4 = self._derivs(state + dt * k3, a)
        ns = state + self._dt6[:, None] * (k1 + 2 * k2 + 2 * k3 + k4)
        theta1, theta2, dtheta1, dtheta2 = ns.unbind(1)
        c = self._c
        next_state = torch.stack((
            wrap(theta1, -_PI, _PI), wrap(theta2, -_PI, _PI),
            bound(dtheta1, -c[abi.AC_MAX_VEL_1], c[abi.AC_MAX_VEL_1]),
            bound(dtheta2, -c[abi.AC_MAX_VEL_2], c[abi.AC_MAX_VEL_2])), 1)
        s0, s1 = next_state[:, 0], next_state[:, 1]
        terminated = -libm.cos(s0) - libm.cos(s1 + s0) > 1.0
        return next_state, terminated.to(self.device)

    def _fresh_states(self, noise: Tensor) -> Tensor:
        # gymnasium: uniform(low, high, size=(4,)).astype(np.float32)
        return self._uniform(noise).to(torch.float32).to(torch.float64)

    def _observe(self, state: Tensor) -> Tensor:
        theta1, theta2, dtheta1, dtheta2 = state.unbind(1)
        return torch.stack((libm.cos(theta1), libm.sin(theta1), libm.cos(theta2),
                            libm.sin(theta2), dtheta1, dtheta2), 1).to(torch.float32)

    def _reset_observations(self, fresh: Tensor) -> Tensor:
        s = fresh.to(torch.float32)  # exact: fresh states are float32 values
        theta1, theta2, dtheta1, dtheta2 = s.unbind(1)
        return torch.stack((libm.cos_f32(theta1), libm.sin_f32(theta1), libm.cos_f32(theta2),
                            libm.sin_f32(theta2), dtheta1, dtheta2), 1).to(self.device)

    def _fix_reset_observations(self, obs: Tensor, state: Tensor, length: Tensor) -> Tensor:
        # C rounds cos/sin of the float32 reset state through float64; numpy's float32 loop
        # (what gymnasium's reset uses) differs by one float32 ulp on ~0.1% of inputs
        done = (length > 0).nonzero()[:, 0]
        if done.numel():
            obs[done] = self._reset_observations(state[done])
        return obs

    def _reward(self, terminated: Tensor) -> Tensor:
        return torch.where(terminated, 0.0, -1.0).to(torch.float32)
