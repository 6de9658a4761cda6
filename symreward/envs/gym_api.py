"""gymnasium front ends of the batched CartPole: one ``gymnasium.Env`` and one ``VectorEnv``.

Both take the six physical parameters as keyword floats (gymnasium's attribute names), so
``gymnasium.make("symreward/CartPole-v1", gravity=12.0)`` makes a custom variant.

* :class:`CartPoleEnv`: a single environment with gymnasium's ``CartPoleEnv`` behaviour; its
  dynamics are :meth:`BatchedCartPole.dynamics` with one row. Truncation comes from the
  ``TimeLimit`` wrapper that ``gymnasium.make`` adds (``max_episode_steps=500``).
* :class:`CartPoleVectorEnv`: ``num_envs`` environments backed by one :class:`BatchedCartPole`,
  numpy in and out, ``AutoresetMode.SAME_STEP``: when an episode ends, the returned observation is
  already the next episode's first one, and ``infos["final_obs"]`` (object array, ``None`` where
  no episode ended, mask ``infos["_final_obs"]``) holds the last observation of the ended episode,
  as gymnasium's ``SyncVectorEnv`` does in that mode. ``infos["final_info"]`` is an empty dict
  with mask ``infos["_final_info"]``, also as there.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

import gymnasium
from gymnasium import logger, spaces
from gymnasium.envs.classic_control import utils
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from symreward.envs.cartpole import (
    MAX_EPISODE_STEPS,
    RESET_HIGH,
    RESET_LOW,
    THETA_THRESHOLD,
    X_THRESHOLD,
    BatchedCartPole,
)
from symreward.envs.params import CartPoleParams

__all__ = ["CartPoleEnv", "CartPoleVectorEnv"]


def _observation_space() -> spaces.Box:
    # gymnasium's bounds: twice the termination thresholds, so a terminal observation is in bounds
    high = np.array(
        [X_THRESHOLD * 2, np.inf, THETA_THRESHOLD * 2, np.inf], dtype=np.float32
    )
    return spaces.Box(-high, high, dtype=np.float32)


def _checked_params(render_mode: str | None, **physics: float) -> CartPoleParams:
    """The front ends' shared constructor check: no rendering, and valid physical parameters."""
    if render_mode is not None:
        raise ValueError(f"render_mode {render_mode!r} is not supported (rendering: none)")
    return CartPoleParams(**physics)


class CartPoleEnv(gymnasium.Env[np.ndarray, int]):
    """One CartPole (gymnasium API). Observation (4,) float32, action ``Discrete(2)``.

    Seeded through ``reset(seed=...)``; ``reset`` draws ``np_random.uniform(low, high, size=4)``
    exactly as gymnasium does, so the same seed gives gymnasium's own start state.
    ``options={"low": ..., "high": ...}`` changes the reset bounds, as in gymnasium.
    """

    metadata: dict[str, Any] = {"render_modes": [], "render_fps": 50}

    def __init__(
        self,
        *,
        gravity: float = 9.8,
        masscart: float = 1.0,
        masspole: float = 0.1,
        length: float = 0.5,
        force_mag: float = 10.0,
        tau: float = 0.02,
        render_mode: str | None = None,
    ) -> None:
        self.params = _checked_params(render_mode, gravity=gravity, masscart=masscart,
                                      masspole=masspole, length=length, force_mag=force_mag,
                                      tau=tau)
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(2)
        self.observation_space = _observation_space()
        self._backend = BatchedCartPole([self.params], seed=0)
        self.state: np.ndarray | None = None  # (4,) float64, like gymnasium
        self.steps_beyond_terminated: int | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        low, high = utils.maybe_parse_reset_bounds(options, RESET_LOW, RESET_HIGH)
        self.state = self.np_random.uniform(low=low, high=high, size=(4,))
        self.steps_beyond_terminated = None
        return np.array(self.state, dtype=np.float32), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(f"{action!r} ({type(action)}) is not a valid action (0 or 1)")
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        state = torch.from_numpy(np.asarray(self.state, dtype=np.float64).reshape(1, 4))
        next_state, terminated_t = self._backend.dynamics(
            state, torch.tensor([int(action)], dtype=torch.int64)
        )
        self.state = next_state[0].numpy().copy()
        terminated = bool(terminated_t[0])
        if not terminated:
            reward = 1.0
        elif self.steps_beyond_terminated is None:
            self.steps_beyond_terminated = 0
            reward = 1.0
        else:
            if self.steps_beyond_terminated == 0:
                logger.warn(
                    "step() called after terminated=True; call reset() first. "
                    "Further steps are undefined behaviour (reward 0)."
                )
            self.steps_beyond_terminated += 1
            reward = 0.0
        return np.array(self.state, dtype=np.float32), reward, terminated, False, {}


class CartPoleVectorEnv(VectorEnv):
    """``num_envs`` CartPoles backed by :class:`BatchedCartPole` (gymnasium ``VectorEnv`` API).

    Observations (num_envs, 4) float32, rewards (num_envs,) float32 (1.0), terminations and
    truncations (num_envs,) bool, actions (num_envs,) integers 0/1 (``MultiDiscrete``).
    Autoreset: ``AutoresetMode.SAME_STEP`` (see the module docstring). Reset noise for the
    initial and the automatic resets comes from ``self.np_random`` (seeded by ``reset(seed=...)``).
    """

    metadata: dict[str, Any] = {
        "render_modes": [],
        "render_fps": 50,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        *,
        max_episode_steps: int = MAX_EPISODE_STEPS,
        gravity: float = 9.8,
        masscart: float = 1.0,
        masspole: float = 0.1,
        length: float = 0.5,
        force_mag: float = 10.0,
        tau: float = 0.02,
        device: str = "cpu",
        render_mode: str | None = None,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.params = _checked_params(render_mode, gravity=gravity, masscart=masscart,
                                      masspole=masspole, length=length, force_mag=force_mag,
                                      tau=tau)
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.max_episode_steps = max_episode_steps
        self._backend = BatchedCartPole(
            [self.params] * num_envs, device=device, max_episode_steps=max_episode_steps, seed=0
        )
        self.single_action_space = spaces.Discrete(2)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.single_observation_space = _observation_space()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._has_reset = False

    def _noise(self) -> torch.Tensor:
        return torch.from_numpy(self.np_random.random((self.num_envs, 4))).to(
            self._backend.device
        )

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if isinstance(seed, list):
            raise ValueError("CartPoleVectorEnv takes one int seed for all envs, not a list")
        super().reset(seed=seed)
        low, high = utils.maybe_parse_reset_bounds(options, RESET_LOW, RESET_HIGH)
        self._backend.reset_low, self._backend.reset_high = float(low), float(high)
        obs = self._backend.reset_states(self._noise())
        self._has_reset = True
        return obs.cpu().numpy(), {}

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or not self.action_space.contains(
            actions.astype(np.int64, copy=False)
        ) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(
                f"actions must be an integer array of shape ({self.num_envs},) with values 0/1, "
                f"got {actions!r}"
            )
        result = self._backend.step(
            torch.from_numpy(actions.astype(np.int64)).to(self._backend.device), self._noise()
        )
        terminated = result.terminated.cpu().numpy()
        truncated = result.truncated.cpu().numpy()
        done = terminated | truncated
        infos: dict[str, Any] = {}
        if done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            final_rows = result.final_obs.cpu().numpy()
            for i in np.flatnonzero(done):
                final_obs[i] = final_rows[i].copy()
            infos = {
                "final_obs": final_obs,
                "_final_obs": done.copy(),
                "final_info": {},
                "_final_info": done.copy(),
            }
        return (
            result.obs.cpu().numpy(),
            result.reward.cpu().numpy(),
            terminated,
            truncated,
            infos,
        )
