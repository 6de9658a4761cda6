"""Batched MountainCar in torch (and C), step for step equal to gymnasium's ``MountainCar-v0``.

One :class:`BatchedMountainCar` holds ``B`` environments as one ``(B, 2)`` float64 state tensor
(columns ``position, velocity``), each with its own :class:`MountainCarParams`. The update, its
floating-point evaluation order, the clipping, the velocity reset at the left wall, the goal test,
the reward (-1.0 on every step, the terminating one included) and the 200-step truncation are
gymnasium's (``gymnasium/envs/classic_control/mountain_car.py`` plus its ``TimeLimit`` wrapper).
Observations are the float32 rounding of the float64 state, as in gymnasium.

A reset takes one uniform per env (gymnasium's one ``np_random.uniform`` draw): position
``reset_low + (reset_high - reset_low) * u``, velocity 0. Episodes that end are reset in the same
call, as :class:`symreward.envs.cartpole.BatchedCartPole` does.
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

__all__ = ["BatchedMountainCar", "MountainCarParams", "StepResult", "MAX_EPISODE_STEPS",
           "RESET_LOW", "RESET_HIGH"]

MAX_EPISODE_STEPS = 200
RESET_LOW = -0.6
RESET_HIGH = -0.4


@dataclass(frozen=True)
class MountainCarParams:
    """Physical parameters of one MountainCar (gymnasium's attribute names and defaults).

    ``force``, ``gravity`` and ``max_speed`` must be > 0 and
    ``min_position < goal_position <= max_position``; every field is a finite float.
    """

    force: float = 0.001
    gravity: float = 0.0025
    max_speed: float = 0.07
    min_position: float = -1.2
    max_position: float = 0.6
    goal_position: float = 0.5
    goal_velocity: float = 0.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise TypeError(f"MountainCarParams.{field.name} must be a real number, got "
                                f"{value!r}")
            if not math.isfinite(value):
                raise ValueError(f"MountainCarParams.{field.name} must be finite, got {value!r}")
            object.__setattr__(self, field.name, float(value))
        for name in ("force", "gravity", "max_speed"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"MountainCarParams.{name} must be > 0, got {getattr(self, name)}")
        if not self.min_position < self.goal_position <= self.max_position:
            raise ValueError("MountainCarParams needs min_position < goal_position <= "
                             f"max_position, got {self.min_position}, {self.goal_position}, "
                             f"{self.max_position}")

    def as_dict(self) -> dict[str, float]:
        """The seven parameters as a plain ``{name: float}`` dict (JSON-ready)."""
        return dataclasses.asdict(self)


def _packed_row(p: MountainCarParams) -> list[float]:
    """One env's row of the (B, MC_PARAMS) constants (layout: common.h)."""
    row = [0.0] * abi.MC_PARAMS
    row[abi.MC_FORCE] = p.force
    row[abi.MC_GRAVITY] = p.gravity
    row[abi.MC_MAX_SPEED] = p.max_speed
    row[abi.MC_MIN_POSITION] = p.min_position
    row[abi.MC_MAX_POSITION] = p.max_position
    row[abi.MC_GOAL_POSITION] = p.goal_position
    row[abi.MC_GOAL_VELOCITY] = p.goal_velocity
    return row


class BatchedMountainCar(BatchedClassicEnv):
    """``B`` MountainCar environments stepped as one tensor program (no Python loop over envs).

    Actions: 0 accelerates left, 1 does nothing, 2 accelerates right.

    Args:
        params: one :class:`MountainCarParams` per environment (``B = len(params)``); an int
            ``B`` means B copies of the defaults.
        device, max_episode_steps, seed, reset_low, reset_high: see
            :class:`symreward.envs.classic.BatchedClassicEnv` (defaults: gymnasium's).
    """

    NAME = "MountainCar"
    STATE_DIM = abi.MC_STATE_DIM
    OBS_DIM = abi.MC_OBS_DIM
    NOISE_DIM = abi.MC_NOISE_DIM
    PARAMS_TYPE = MountainCarParams
    _packed_row = staticmethod(_packed_row)
    params: tuple[MountainCarParams, ...]
    NATIVE_STEP = "mountaincar_step"
    NATIVE_KIND = abi.ENV_MOUNTAINCAR

    def __init__(
        self,
        params: Sequence[MountainCarParams] | int,
        *,
        device: str | torch.device = "cpu",
        max_episode_steps: int = MAX_EPISODE_STEPS,
        seed: int | None = None,
        reset_low: float = RESET_LOW,
        reset_high: float = RESET_HIGH,
    ) -> None:
        super().__init__(params, device=device, max_episode_steps=max_episode_steps, seed=seed,
                         reset_low=reset_low, reset_high=reset_high)
        col = self._packed.unbind(1)
        self._force = col[abi.MC_FORCE]
        self._neg_gravity = -col[abi.MC_GRAVITY]  # negation is exact: gymnasium's (-gravity)
        self._max_speed = col[abi.MC_MAX_SPEED]
        self._neg_max_speed = -col[abi.MC_MAX_SPEED]
        self._min_position = col[abi.MC_MIN_POSITION]
        self._max_position = col[abi.MC_MAX_POSITION]
        self._goal_position = col[abi.MC_GOAL_POSITION]
        self._goal_velocity = col[abi.MC_GOAL_VELOCITY]

    def dynamics(self, state: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        """One step of gymnasium's MountainCar update; pure (touches no env state).

        Args:
            state: (B, 2) float64 ``position, velocity``.
            actions: (B,) int64 in 0..2.

        Returns:
            next_state (B, 2) float64 and terminated (B,) bool.
        """
        position, velocity = state.unbind(1)
        push = (actions - 1).to(torch.float64) * self._force
        # velocity += (action - 1) * force + cos(3 * position) * (-gravity): the sum first
        velocity = velocity + (push + libm.cos(3 * position).to(state.device) * self._neg_gravity)
        velocity = torch.clamp(velocity, self._neg_max_speed, self._max_speed)
        position = torch.clamp(position + velocity, self._min_position, self._max_position)
        velocity = torch.where((position == self._min_position) & (velocity < 0), 0.0, velocity)
        terminated = (position >= self._goal_position) & (velocity >= self._goal_velocity)
        return torch.stack((position, velocity), 1), terminated

    def _fresh_states(self, noise: Tensor) -> Tensor:
        position = self._uniform(noise[:, 0])
        return torch.stack((position, torch.zeros_like(position)), 1)

    def _observe(self, state: Tensor) -> Tensor:
        return state.to(torch.float32)

    def _reward(self, terminated: Tensor) -> Tensor:
        return torch.full((self.num_envs,), -1.0, dtype=torch.float32, device=self.device)
