"""What the batched CartPole, MountainCar and Acrobot share: state and episode bookkeeping,
resets from caller noise, same-step autoreset, action checks, and the choice between the torch
step and the fused C step (``symreward/native/classic.c``; CartPole's own C step in ``env.c``).

A subclass supplies the physics (:meth:`BatchedClassicEnv.dynamics`), the reset state drawn from
uniform noise, the observation of a state and the reward; this class never changes their
floating-point operations. Results come as :class:`StepResult` (with the subclass's observation
width), so code written for CartPole's batches reads the others the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar, NamedTuple

import torch
from torch import Tensor

from symreward.native import abi

__all__ = ["BatchedClassicEnv", "StepResult"]


class StepResult(NamedTuple):
    """Result of a batched env's ``step`` (all tensors on the env's device).

    obs: (B, OBS_DIM) float32, already reset where the episode ended.
    reward: (B,) float32, the env's reward (CartPole: 1.0 everywhere, terminating step included).
    terminated: (B,) bool, the episode reached a terminal state (CartPole: pole angle beyond 12
        degrees or cart beyond 2.4).
    truncated: (B,) bool, the episode reached ``max_episode_steps`` (may be True together with
        ``terminated``, exactly like gymnasium's ``TimeLimit``).
    final_obs: (B, OBS_DIM) float32, the observation this step produced, before any reset.
    episode_length: (B,) int64, length of the episode that ended this step, 0 where none ended.
    """

    obs: Tensor
    reward: Tensor
    terminated: Tensor
    truncated: Tensor
    final_obs: Tensor
    episode_length: Tensor


class BatchedClassicEnv:
    """``B`` environments with discrete actions ``0..NUM_ACTIONS-1`` as one tensor program.

    Subclasses set the class attributes and implement :meth:`dynamics`, :meth:`_fresh_states`,
    :meth:`_observe`, :meth:`_reward` and :meth:`_packed_row`; ``self._packed`` (B, P) float64
    holds the per-env constants the C step reads (row layout in ``common.h``).

    Args:
        params: one ``PARAMS_TYPE`` per environment (``B = len(params)``); an int ``B`` means B
            copies of the defaults.
        device: torch device of every tensor this env holds and returns.
        max_episode_steps: truncation length (gymnasium's TimeLimit).
        seed: seed of the env's own ``torch.Generator``, used only when :meth:`step` is called
            without ``reset_noise``. None seeds it non-deterministically.
        reset_low, reset_high: bounds of the reset state, ``low + (high - low) * u``.
    """

    NAME: ClassVar[str] = ""
    STATE_DIM: ClassVar[int] = 0
    OBS_DIM: ClassVar[int] = 0
    NOISE_DIM: ClassVar[int] = 0  # uniforms one reset takes (gymnasium's draws, in order)
    NUM_ACTIONS: ClassVar[int] = 3
    NATIVE_STEP: ClassVar[str] = ""  # name of the Kernels method that steps this env in C
    #: the rollout kernel's env kind (``abi.ENV_*``; rollout_t.env_kind), None where the fused
    #: rollout (symreward.rl.fused) cannot step this env
    NATIVE_KIND: ClassVar[int | None] = None
    #: the unshaped reward is 1 on every step, so an episode's return is its length (the fused
    #: greedy rollout then keeps no rewards)
    UNIT_REWARD: ClassVar[bool] = False
    PARAMS_TYPE: ClassVar[type] = object  # the frozen dataclass of one env's parameters

    @classmethod
    def _checked_params(cls, params: object, params_type: type) -> tuple:
        """``params`` as a non-empty tuple of ``params_type`` (an int ``B``: B default copies).

        Raises:
            ValueError: no environments. TypeError: an element of another type.
        """
        name = f"Batched{cls.NAME}"
        if isinstance(params, int) and not isinstance(params, bool):
            if params < 1:
                raise ValueError(f"{name} needs at least one env, got {params}")
            params = [params_type()] * params
        params = tuple(params)  # type: ignore[arg-type]
        if not params:
            raise ValueError(f"{name} needs at least one {params_type.__name__}")
        for p in params:
            if not isinstance(p, params_type):
                raise TypeError(f"params must be {params_type.__name__}, got {type(p).__name__}")
        return params

    def __init__(self, params: Sequence[Any] | int, *, device: str | torch.device,
                 max_episode_steps: int, seed: int | None, reset_low: float,
                 reset_high: float) -> None:
        params = self._checked_params(params, self.PARAMS_TYPE)
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int):
            raise TypeError(f"max_episode_steps must be an int, got {max_episode_steps!r}")
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        if not (math.isfinite(reset_low) and math.isfinite(reset_high) and reset_low <= reset_high):
            raise ValueError(f"need finite reset_low <= reset_high, got {reset_low}, {reset_high}")
        self.params: tuple[Any, ...] = params
        self.num_envs: int = len(params)
        self.device = torch.device(device)
        self.max_episode_steps = max_episode_steps
        self.reset_low = float(reset_low)
        self.reset_high = float(reset_high)
        self._generator = torch.Generator(device=self.device)
        if seed is None:
            self._generator.seed()
        else:
            self._generator.manual_seed(int(seed))
        self._state: Tensor | None = None
        self._elapsed = torch.zeros(self.num_envs, dtype=torch.int64, device=self.device)
        self._packed = torch.tensor([self._packed_row(p) for p in params], dtype=torch.float64,
                                    device=self.device).contiguous()
        self._native: object | None = None if self.device.type == "cpu" else False

    # ---------------------------------------------------------------- physics (subclasses)
    @staticmethod
    def _packed_row(p: Any) -> list[float]:
        """One env's row of the (B, P) constants the C step reads (layout: ``common.h``)."""
        raise NotImplementedError

    def dynamics(self, state: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        """One step of the physics; pure. state (B, STATE_DIM) float64, actions (B,) int64 in
        ``0..NUM_ACTIONS-1``; returns next_state (B, STATE_DIM) float64, terminated (B,) bool."""
        raise NotImplementedError

    def _fresh_states(self, noise: Tensor) -> Tensor:
        """(B, STATE_DIM) float64 reset states from (B, NOISE_DIM) float64 uniforms."""
        raise NotImplementedError

    def _observe(self, state: Tensor) -> Tensor:
        """(B, OBS_DIM) float32 observation of a stepped (float64) state."""
        raise NotImplementedError

    def _reset_observations(self, fresh: Tensor) -> Tensor:
        """(B, OBS_DIM) float32 observation gymnasium's ``reset`` returns for ``fresh``."""
        return self._observe(fresh)

    def _reward(self, terminated: Tensor) -> Tensor:
        """(B,) float32 reward of a step that ended in ``terminated``."""
        raise NotImplementedError

    # ---------------------------------------------------------------- state access
    @property
    def state(self) -> Tensor:
        """(B, STATE_DIM) float64 physical state (a copy can be assigned)."""
        if self._state is None:
            raise RuntimeError(f"{type(self).__name__}: call reset_states(noise) before using "
                               "the state")
        return self._state

    @state.setter
    def state(self, value: Tensor) -> None:
        value = torch.as_tensor(value, dtype=torch.float64, device=self.device)
        if value.shape != (self.num_envs, self.STATE_DIM):
            raise ValueError(f"state must have shape ({self.num_envs}, {self.STATE_DIM}), got "
                             f"{tuple(value.shape)}")
        self._state = value.clone()

    @property
    def elapsed(self) -> Tensor:
        """(B,) int64 steps taken in each environment's current episode."""
        return self._elapsed

    @elapsed.setter
    def elapsed(self, value: Tensor) -> None:
        value = torch.as_tensor(value, dtype=torch.int64, device=self.device)
        if value.shape != (self.num_envs,):
            raise ValueError(f"elapsed must have shape ({self.num_envs},), got "
                             f"{tuple(value.shape)}")
        self._elapsed = value.clone()

    def observations(self) -> Tensor:
        """(B, OBS_DIM) float32 observation of the current state."""
        return self._observe(self.state)

    # ---------------------------------------------------------------- reset
    def _check_noise(self, noise: Tensor) -> Tensor:
        if not isinstance(noise, Tensor) or noise.device != self.device:
            noise = torch.as_tensor(noise, device=self.device)
        if noise.shape != (self.num_envs, self.NOISE_DIM):
            raise ValueError(f"reset noise must have shape ({self.num_envs}, {self.NOISE_DIM}), "
                             f"got {tuple(noise.shape)}")
        if not noise.is_floating_point():
            raise TypeError(f"reset noise must be a floating-point tensor, got {noise.dtype}")
        return noise.to(torch.float64)

    def _uniform(self, noise: Tensor) -> Tensor:
        # numpy's Generator.uniform computes low + (high - low) * u; same operations here.
        return self.reset_low + (self.reset_high - self.reset_low) * noise

    def reset_states(self, noise: Tensor, *, mask: Tensor | None = None) -> Tensor:
        """Reset environments from uniform noise.

        Args:
            noise: (B, NOISE_DIM) floats uniform in [0, 1); row i gives env i's reset state.
            mask: optional (B,) bool; only those rows reset (requires an earlier full reset).

        Returns:
            (B, OBS_DIM) float32 observations of all environments after the reset.
        """
        fresh = self._fresh_states(self._check_noise(noise))
        if mask is None:
            self._state = fresh
            self._elapsed = torch.zeros(self.num_envs, dtype=torch.int64, device=self.device)
            return self._reset_observations(fresh)
        mask = torch.as_tensor(mask, dtype=torch.bool, device=self.device)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"mask must have shape ({self.num_envs},), got {tuple(mask.shape)}")
        obs = torch.where(mask[:, None], self._reset_observations(fresh), self._observe(self.state))
        self._state = torch.where(mask[:, None], fresh, self.state)
        self._elapsed = torch.where(mask, 0, self._elapsed)
        return obs

    # ---------------------------------------------------------------- step
    def _check_actions(self, actions: Tensor) -> Tensor:
        """(B,) int64 actions, or TypeError / ValueError naming what is wrong."""
        if not isinstance(actions, Tensor) or actions.device != self.device:
            actions = torch.as_tensor(actions, device=self.device)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got "
                             f"{tuple(actions.shape)}")
        if actions.is_floating_point() or actions.is_complex() or actions.dtype == torch.bool:
            raise TypeError(f"actions must be an integer tensor, got {actions.dtype}")
        return actions.to(torch.int64)

    def _bad_action(self, index: int, value: int) -> ValueError:
        return ValueError(f"{self.NAME} actions must be in 0..{self.NUM_ACTIONS - 1}, got "
                          f"{value} at index {index}")

    def _check_action_values(self, actions: Tensor) -> None:
        bad = (actions < 0) | (actions >= self.NUM_ACTIONS)
        if bool(bad.any()):
            i = int(bad.nonzero()[0, 0])
            raise self._bad_action(i, int(actions[i]))

    def _noise(self, reset_noise: Tensor | None) -> Tensor:
        if reset_noise is None:
            return torch.rand((self.num_envs, self.NOISE_DIM), generator=self._generator,
                              dtype=torch.float64, device=self.device)
        return self._check_noise(reset_noise)

    def step(self, actions: Tensor, reset_noise: Tensor | None = None) -> StepResult:
        """Step all B environments, resetting those whose episode ends (same-step autoreset).

        Args:
            actions: (B,) integer tensor of actions in ``0..NUM_ACTIONS-1``.
            reset_noise: (B, NOISE_DIM) floats uniform in [0, 1); only rows whose episode ends
                use it. None draws it from the env's own generator (see ``seed``).

        Returns:
            :class:`StepResult`: obs / final_obs (B, OBS_DIM) float32, reward (B,) float32,
            terminated / truncated (B,) bool, episode_length (B,) int64.
        """
        actions = self._check_actions(actions)
        native = self._native_kernels()
        if native:
            return self._native_step(native, actions, reset_noise)
        self._check_action_values(actions)
        next_state, terminated = self.dynamics(self.state, actions)
        noise = self._noise(reset_noise)
        elapsed = self._elapsed + 1
        truncated = elapsed >= self.max_episode_steps
        done = terminated | truncated
        fresh = self._fresh_states(noise)
        final_obs = self._observe(next_state)
        self._state = torch.where(done[:, None], fresh, next_state)
        self._elapsed = torch.where(done, 0, elapsed)
        return StepResult(
            obs=torch.where(done[:, None], self._reset_observations(fresh), final_obs),
            reward=self._reward(terminated),
            terminated=terminated,
            truncated=truncated,
            final_obs=final_obs,
            episode_length=torch.where(done, elapsed, 0),
        )

    # ---------------------------------------------------------------- the C step
    def native_rollout_views(self) -> tuple[Tensor, Tensor, Tensor]:
        """(state (B, STATE_DIM) float64, elapsed (B,) int64, per-env constants (B, P) float64)
        as contiguous tensors that a native rollout (symreward.rl.fused.FusedMLPTrainer.rollout)
        advances in place, so this env stays in step with it."""
        self._state = self.state.contiguous()
        self._elapsed = self._elapsed.contiguous()
        return self._state, self._elapsed, self._packed

    def native_consts(self) -> abi.EnvConsts:
        """The constants the rollout kernel reads besides the per-env rows (``env_consts_t``):
        the reset box and the truncation length; the termination thresholds are 0 (only
        CartPole's C step reads them)."""
        return abi.EnvConsts(reset_low=self.reset_low, reset_high=self.reset_high,
                             x_threshold=0.0, theta_threshold=0.0,
                             max_steps=self.max_episode_steps)

    def _native_kernels(self) -> object | None:
        """The C kernels (symreward.native) on the CPU, else False; looked up once."""
        if self._native is None:
            from symreward.native import kernels

            self._native = kernels() or False
        return self._native

    def _native_step(self, native: object, actions: Tensor,
                     reset_noise: Tensor | None) -> StepResult:
        """:meth:`step` in one C call (classic.c: the same float64 operations in the same order)."""
        noise = self._noise(reset_noise).contiguous()
        out = getattr(native, self.NATIVE_STEP)(
            self.state.contiguous(), self._elapsed.contiguous(), actions.contiguous(),
            self._packed, noise, reset_low=self.reset_low, reset_high=self.reset_high,
            max_steps=self.max_episode_steps)
        if isinstance(out, int):
            raise self._bad_action(out, int(actions[out]))
        state, elapsed, obs, final_obs, reward, terminated, truncated, length = out
        self._state, self._elapsed = state, elapsed
        return StepResult(obs=self._fix_reset_observations(obs, state, length), reward=reward,
                          terminated=terminated, truncated=truncated, final_obs=final_obs,
                          episode_length=length)

    def _fix_reset_observations(self, obs: Tensor, state: Tensor, length: Tensor) -> Tensor:
        """Hook for observations of reset rows that C cannot round as gymnasium does."""
        return obs

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_envs={self.num_envs}, device={str(self.device)!r})"
