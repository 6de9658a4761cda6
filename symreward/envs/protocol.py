"""The interface the trainers use of a batch of ``B`` environments, as structural types.

:class:`BatchedEnv` is what every batched environment provides
(:class:`symreward.envs.cartpole.BatchedCartPole`, the MountainCar and Acrobot of
:mod:`symreward.envs.classic`, :class:`symreward.envs.adapter.BatchedGymEnv`);
:class:`NativeBatchedEnv` adds what the fused rollout kernel needs from the environments it
steps in C. ``D`` is the environment's observation width (CartPole's 4), ``N`` its reset-noise
width (``NOISE_DIM``). Importing this module does not import torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar, Protocol, runtime_checkable

if TYPE_CHECKING:
    import torch
    from torch import Tensor

    from symreward.envs.cartpole import StepResult
    from symreward.native.abi import EnvConsts

__all__ = ["BatchedEnv", "NativeBatchedEnv"]


@runtime_checkable
class BatchedEnv(Protocol):
    """``B = num_envs`` environments stepped together, with same-step autoreset."""

    num_envs: int
    device: torch.device
    max_episode_steps: int

    @property
    def elapsed(self) -> Tensor:
        """(B,) int64 steps taken in each environment's current episode."""
        ...

    def observations(self) -> Tensor:
        """(B, D) float32 observation of the current state."""
        ...

    def reset_states(self, noise: Tensor, *, mask: Tensor | None = None) -> Tensor:
        """Reset from uniform noise (B, N) (only the rows of the (B,) bool ``mask`` where one is
        given); returns the (B, D) float32 observations of all environments."""
        ...

    def step(self, actions: Tensor, reset_noise: Tensor | None = None) -> StepResult:
        """Step with actions (B,) int64, resetting ended episodes from ``reset_noise`` (B, N)
        (None: the env's own generator); obs / final_obs in the result are (B, D)."""
        ...


@runtime_checkable
class NativeBatchedEnv(BatchedEnv, Protocol):
    """A batched environment that the fused rollout kernel steps itself
    (:data:`symreward.rl.fused.NATIVE_ENV_CLASSES`)."""

    #: the rollout kernel's env kind (``symreward.native.abi.ENV_*``)
    NATIVE_KIND: ClassVar[int]
    reset_low: float
    reset_high: float

    def native_consts(self) -> EnvConsts:
        """The constants the kernel reads besides the per-env rows (reset box, truncation
        length, termination thresholds)."""
        ...

    def native_rollout_views(self) -> tuple[Tensor, Tensor, Tensor]:
        """(state (B, S) float64, elapsed (B,) int64, per-env constants (B, P) float64), contiguous
        tensors the kernel advances in place."""
        ...
