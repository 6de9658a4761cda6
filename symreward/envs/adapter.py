"""Any registered gymnasium environment with a Box observation and a Discrete action space, as a
batched environment with the interface of the built-in ones (:class:`BatchedGymEnv`), and its
:class:`symreward.envs.spec.EnvSpec` built from the environment itself (:func:`gym_spec`).

The environments are gymnasium's own, stepped through its vector API
(``gymnasium.make_vec(id, num_envs=B, vectorization_mode="sync")``, autoreset disabled: this
class resets ended episodes itself, in the same step, as the built-in batched envs do). The
spec's name is ``gym:<id>``; ``--env gym:<id>`` forces this path even for the ids that have a
fast built-in environment (``gym:Acrobot-v1``), and any other registered id takes it by itself;
gymnasium's ``module:id`` form imports ``module`` first, so a custom environment that registers
itself on import works from the command line (``--env mypkg.envs:MyEnv-v0``).

Spec, from the environment:

* variables ``o0 .. o{N-1}``, in observation order (N = the observation's length), or the
  run config's ``env_variables`` (:func:`with_variables`, a renamed copy of the cached spec);
* the variable box (the fitness's domain box and the canonical-key probe box):
  ``observation_space.low / high`` where finite (and at most :data:`MAX_BOUND` in magnitude);
  for the other columns the 1% and 99% quantiles of the observations of a random-policy rollout
  (:data:`PROBE_STEPS` steps, env and actions seeded with 0), widened to a width of at least
  1e-3;
* ``episode_limit``: the registry's ``max_episode_steps``; where it has none,
  :data:`DEFAULT_EPISODE_LIMIT` (applied with gymnasium's ``TimeLimit``);
* measure ``"return"``; ``threshold`` the registry's ``reward_threshold`` (the largest float where it has
  none: :data:`NO_THRESHOLD`, never "solved"); ``worst_return`` the lowest return of that rollout's finished episodes
  (else its mean step reward times the episode limit);
* no manual shaping baseline and no training layer (the defaults apply);
* ``noise_dim`` 1: each reset takes one uniform ``u`` in [0, 1) from the trainer's streams and
  resets the env with ``reset(seed=floor(u * 2**32))``, so every episode is a pure function of
  the agent's seed. The spec record (``env_spec`` of every stored config, and through it the
  canonical keys and fingerprints) holds the id, the gymnasium version, the variables and box.

Unsupported (one-line :class:`ValueError`): non-Box observations (Dict, Tuple, Discrete, ...),
image or other multi-dimensional Box observations, continuous (Box) and other non-Discrete
action spaces, ids that are not registered (with gymnasium's closest id) and environments whose
dependencies are missing (gymnasium's ``DependencyNotInstalled``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import functools
import keyword
import math
import re
import sys
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["GymEnvParams", "BatchedGymEnv", "gym_spec", "registered_id", "GYM_PREFIX", "SUPPORTED",
           "DEFAULT_EPISODE_LIMIT", "NO_THRESHOLD", "PROBE_STEPS", "MAX_BOUND", "episode_seeds",
           "default_variables", "with_variables", "CONSTANT_SPELLINGS"]

GYM_PREFIX = "gym:"
SUPPORTED = "a 1-D Box observation and a Discrete action space"
DEFAULT_EPISODE_LIMIT = 1000
PROBE_STEPS = 2000
MAX_BOUND = 1e6  # finite bounds beyond this (e.g. float32's max) are treated as unbounded
_SEED_SCALE = 4294967296.0  # 2**32
#: the success threshold of an environment gymnasium gives none: the largest float (finite,
#: as the stored config needs; no return reaches it, so such an env is never "solved")
NO_THRESHOLD = sys.float_info.max
#: names a variable may not take: they read as constants in formulas (and in printed trees)
CONSTANT_SPELLINGS = ("e", "pi", "inf", "nan")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")  # the expression parser's name token


@dataclass(frozen=True)
class GymEnvParams:
    """The "physical parameters" of an adapted environment: its gymnasium id (the physics are
    the environment's own)."""

    gym_id: str

    def as_dict(self) -> dict[str, str]:
        """``{"gym_id": id}`` (JSON-ready)."""
        return dataclasses.asdict(self)


def episode_seeds(noise: Any) -> list[int]:
    """The ``reset(seed=...)`` seeds of (B, 1) uniforms in [0, 1): ``floor(u * 2**32)``."""
    u = np.asarray(noise, dtype=np.float64).reshape(-1)
    return [int(s) for s in np.minimum(np.floor(u * _SEED_SCALE), _SEED_SCALE - 1)]


def _gymnasium() -> Any:
    import gymnasium

    return gymnasium


def registered_id(name: str) -> str | None:
    """``name`` if gymnasium's registry holds it, else None. gymnasium's ``module:id`` form
    imports ``module`` first (where a custom environment registers itself), as
    ``gymnasium.make`` does.

    Raises:
        ValueError: the module of a ``module:id`` cannot be imported.
    """
    gym = _gymnasium()
    module, _, bare = name.rpartition(":")
    if module:
        import importlib

        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ValueError(f"environment {name!r}: cannot import module {module!r} ({exc})"
                             ) from None
    return name if bare in gym.registry else None


def _registry_spec(gym_id: str) -> Any:
    """gymnasium's registry entry of ``gym_id``, or ValueError with the closest registered id."""
    gym = _gymnasium()
    if registered_id(gym_id) is not None:
        return gym.registry[gym_id.rpartition(":")[2]]
    close = difflib.get_close_matches(gym_id, list(gym.registry), n=1, cutoff=0.6)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ValueError(f"unknown environment {gym_id!r}{hint}: not a built-in environment "
                     "(CartPole and its variants, MountainCar-v0, Acrobot-v1) and not registered "
                     "with gymnasium")


class GymnasiumWarning(UserWarning):
    """A warning gymnasium gave while an environment was made (e.g. "The environment
    CartPole-v0 is out of date"), as plain text: shown once per process."""


_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_SHOWN: set[str] = set()


@contextlib.contextmanager
def _gym_warnings_once() -> Iterator[None]:
    """Around ``gymnasium.make`` / ``make_vec``: gymnasium's own warnings (colored with ANSI
    codes, repeated each time an env is made: once while the spec is probed, again for
    training) are shown once per process as plain :class:`GymnasiumWarning` text; any other
    warning passes on as it came."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    for w in caught:
        text = str(w.message)
        if "gymnasium" not in str(w.filename) and not _ANSI.search(text):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            continue
        plain = _ANSI.sub("", text).strip()
        plain = re.sub(r"^(WARN|ERROR):\s*", "", plain)
        if plain in _SHOWN:
            continue
        _SHOWN.add(plain)
        warnings.warn(f"gymnasium: {plain}", GymnasiumWarning, stacklevel=3)


def _make_kwargs(entry: Any) -> dict[str, Any]:
    return {} if entry.max_episode_steps is not None else {
        "max_episode_steps": DEFAULT_EPISODE_LIMIT}


def _make_one(gym_id: str) -> Any:
    """``gymnasium.make(gym_id)``, with missing dependencies as one ValueError line."""
    gym = _gymnasium()
    entry = _registry_spec(gym_id)
    try:
        with _gym_warnings_once():
            return gym.make(gym_id, **_make_kwargs(entry))
    except gym.error.DependencyNotInstalled as exc:
        raise ValueError(f"environment {gym_id!r} needs a package that is not installed: "
                         f"{_first_line(exc)}") from None
    except Exception as exc:  # a user's environment may fail in any way; say so in one line
        raise ValueError(f"environment {gym_id!r} could not be made: {type(exc).__name__}: "
                         f"{_first_line(exc)}") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def check_spaces(gym_id: str, observation_space: Any, action_space: Any) -> None:
    """ValueError (one line, naming what is supported) unless the spaces are a 1-D Box and a
    Discrete."""
    spaces = _gymnasium().spaces
    obs, act = observation_space, action_space
    if not isinstance(obs, spaces.Box):
        kind = type(obs).__name__
        raise ValueError(f"{gym_id}: {kind} observations are not supported; supported: {SUPPORTED}")
    if len(obs.shape) != 1:
        kind = "image" if len(obs.shape) == 3 or obs.dtype == np.uint8 else "multi-dimensional"
        raise ValueError(f"{gym_id}: {kind} observations (Box of shape {obs.shape}) are not "
                         f"supported; supported: {SUPPORTED}")
    if isinstance(act, spaces.Box):
        raise ValueError(f"{gym_id}: continuous actions ({act}) are not supported; supported: "
                         f"{SUPPORTED}")
    if not isinstance(act, spaces.Discrete):
        raise ValueError(f"{gym_id}: {type(act).__name__} actions are not supported; supported: "
                         f"{SUPPORTED}")
    if int(act.n) < 2:
        raise ValueError(f"{gym_id}: needs at least 2 actions, got Discrete({int(act.n)})")


def _probe_rollout(env: Any, steps: int) -> tuple[np.ndarray, list[float], float]:
    """Observations (steps + episodes, D) float64 of a random policy (env and actions seeded
    with 0), the returns of its finished episodes, and its mean step reward."""
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    seen, returns, total, ret = [np.asarray(obs, dtype=np.float64)], [], 0.0, 0.0
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        seen.append(np.asarray(obs, dtype=np.float64))
        ret += float(reward)
        total += float(reward)
        if terminated or truncated:
            returns.append(ret)
            ret = 0.0
            obs, _ = env.reset()
            seen.append(np.asarray(obs, dtype=np.float64))
    return np.stack(seen), returns, total / steps


def _box(low: np.ndarray, high: np.ndarray, seen: np.ndarray | None
         ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The variable box: the space's bounds where finite, else the rollout's quantiles."""
    lo_out, hi_out = [], []
    for i, (lo, hi) in enumerate(zip(low.tolist(), high.tolist())):
        if not (math.isfinite(lo) and abs(lo) <= MAX_BOUND):
            lo = None
        if not (math.isfinite(hi) and abs(hi) <= MAX_BOUND):
            hi = None
        if lo is None or hi is None:
            assert seen is not None
            q_lo, q_hi = np.quantile(seen[:, i], [0.01, 0.99]).tolist()
            lo = q_lo if lo is None else lo
            hi = q_hi if hi is None else hi
        if hi - lo < 1e-3:
            mid = (lo + hi) / 2.0
            lo, hi = mid - 5e-4, mid + 5e-4
        lo_out.append(float(lo))
        hi_out.append(float(hi))
    return tuple(lo_out), tuple(hi_out)


@functools.lru_cache(maxsize=None)
def gym_spec(gym_id: str) -> Any:
    """The :class:`symreward.envs.spec.EnvSpec` of gymnasium environment ``gym_id`` (built from
    the environment, see the module docstring; cached per process).

    Raises:
        ValueError: not registered, a dependency is missing, or unsupported spaces (one line).
    """
    from symreward.envs.envspec import EnvSpec

    gym = _gymnasium()
    env = _make_one(gym_id)
    try:
        check_spaces(gym_id, env.observation_space, env.action_space)
        entry = _registry_spec(gym_id)
        limit = int(entry.max_episode_steps or DEFAULT_EPISODE_LIMIT)
        low = np.asarray(env.observation_space.low, dtype=np.float64)
        high = np.asarray(env.observation_space.high, dtype=np.float64)
        seen, returns, mean_step = _probe_rollout(env, PROBE_STEPS)
        obs_low, obs_high = _box(low, high, seen)
        n = int(env.action_space.n)
    finally:
        env.close()
    threshold = (NO_THRESHOLD if entry.reward_threshold is None
                 else float(entry.reward_threshold))
    worst = min(returns) if returns else mean_step * limit
    names = default_variables(len(obs_low))
    return EnvSpec(
        name=GYM_PREFIX + gym_id, gym_id=gym_id, variables=names,
        obs_low=obs_low, obs_high=obs_high, probe_low=obs_low, probe_high=obs_high,
        num_actions=n, noise_dim=1, episode_limit=limit, measure="return", threshold=threshold,
        step_reward=0.0, terminal_reward=0.0, worst_return=float(worst), manual_shaping="",
        manual_source="", params_class="symreward.envs.adapter:GymEnvParams",
        env_class="symreward.envs.adapter:BatchedGymEnv", env_rewards=True,
        params_args={"gym_id": gym_id}, gymnasium_version=gym.__version__,
    )


_DEAP_ARGUMENT = re.compile(r"ARG[0-9]+")


def default_variables(n: int) -> tuple[str, ...]:
    """The variables of an adapted environment with ``n`` observation columns: ``o0 .. o{n-1}``."""
    return tuple(f"o{i}" for i in range(n))


def _name_problem(name: object, taken: set[str]) -> str | None:
    """Why ``name`` cannot be a variable of the expression language, or None."""
    from symreward.expr.names import ACTION_NAME, ERC_NAME
    from symreward.expr.primitives import PRIMITIVES

    if not isinstance(name, str) or not _NAME.fullmatch(name) or keyword.iskeyword(name):
        return "is not a name of the expression language ([A-Za-z_][A-Za-z0-9_]*, no keyword)"
    if name in PRIMITIVES or name in (ERC_NAME, ACTION_NAME):
        return "is the name of a function or terminal of the expression language"
    if name in CONSTANT_SPELLINGS:
        return "reads as a constant"
    if _DEAP_ARGUMENT.fullmatch(name):
        # DEAP names a set's arguments ARG0, ARG1, ... before renaming them one by one, so such a
        # name would collide with another column's placeholder and point at the wrong column
        return "is reserved (DEAP's argument placeholders ARG0, ARG1, ...)"
    if name in taken:
        return "is given twice"
    return None


def with_variables(spec: Any, names: Sequence[str]) -> Any:
    """``spec`` (an adapted environment's :class:`~symreward.envs.spec.EnvSpec`) with its
    variables renamed to ``names`` (one per observation column, in order); everything else,
    the box included, is the spec's own. ``spec`` itself (e.g. :func:`gym_spec`'s cached one) is
    left as it is.

    Raises:
        ValueError: a count other than ``spec.obs_dim`` (naming both), or a name that is not a
            valid, distinct variable name (naming it).
    """
    names = tuple(names)
    if len(names) != spec.obs_dim:
        raise ValueError(f"{spec.name} has {spec.obs_dim} observation columns, got "
                         f"{len(names)} variable names {list(names)}")
    taken: set[str] = set()
    for name in names:
        problem = _name_problem(name, taken)
        if problem:
            raise ValueError(f"variable name {name!r} {problem}")
        taken.add(name)
    return spec if names == spec.variables else dataclasses.replace(spec, variables=names)


class BatchedGymEnv:
    """``B`` copies of one gymnasium environment behind the batched-env interface
    (``reset_states(noise)``, ``step(actions, reset_noise)`` -> StepResult, ``observations``).

    Args:
        params: one :class:`GymEnvParams` per environment, all with the same id (an int ``B``
            is not accepted: the id is needed).
        device: torch device of the returned tensors (gymnasium steps on the CPU).
        seed: seed of the generator that draws reset noise when :meth:`step` gets none.
    """

    NOISE_DIM = 1

    def __init__(self, params: Sequence[GymEnvParams], *, device: Any = "cpu",
                 seed: int | None = None) -> None:
        import torch

        params = tuple(params)
        ids = {p.gym_id for p in params if isinstance(p, GymEnvParams)}
        if not params or len(ids) != 1 or not all(isinstance(p, GymEnvParams) for p in params):
            raise ValueError("BatchedGymEnv needs one or more GymEnvParams of one gymnasium id")
        gym = _gymnasium()
        from gymnasium.vector import AutoresetMode

        self.gym_id: str = ids.pop()
        spec = gym_spec(self.gym_id)
        self.params = params
        self.num_envs: int = len(params)
        self.device = torch.device(device)
        self.OBS_DIM: int = spec.obs_dim
        self.NUM_ACTIONS: int = spec.num_actions
        self.max_episode_steps: int = spec.episode_limit
        with _gym_warnings_once():
            self.vec = gym.make_vec(self.gym_id, num_envs=self.num_envs,
                                    vectorization_mode="sync",
                                    vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED},
                                    **_make_kwargs(_registry_spec(self.gym_id)))
        self._start = int(self.vec.single_action_space.start)
        self._generator = torch.Generator()
        if seed is None:
            self._generator.seed()
        else:
            self._generator.manual_seed(int(seed))
        self._obs: Any = None
        self._elapsed = torch.zeros(self.num_envs, dtype=torch.int64, device=self.device)

    def _tensor(self, obs: Any) -> Any:
        import torch

        return torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(self.num_envs, -1),
                               device=self.device).clone()

    def _check_noise(self, noise: Any) -> np.ndarray:
        import torch

        arr = noise.detach().cpu().numpy() if isinstance(noise, torch.Tensor) else np.asarray(noise)
        if arr.shape != (self.num_envs, self.NOISE_DIM):
            raise ValueError(f"reset noise must have shape ({self.num_envs}, {self.NOISE_DIM}), "
                             f"got {tuple(arr.shape)}")
        return arr

    @property
    def elapsed(self) -> Any:
        """(B,) int64 steps taken in each environment's current episode."""
        return self._elapsed

    def observations(self) -> Any:
        """(B, OBS_DIM) float32 observation of the current state."""
        if self._obs is None:
            raise RuntimeError("BatchedGymEnv: call reset_states(noise) first")
        return self._obs

    def reset_states(self, noise: Any, *, mask: Any = None) -> Any:
        """Reset environments with ``reset(seed=floor(u * 2**32))``.

        Args:
            noise: (B, 1) uniforms in [0, 1); row i seeds env i's new episode.
            mask: optional (B,) bool; only those rows reset (requires an earlier full reset).

        Returns:
            (B, OBS_DIM) float32 observations of all environments after the reset.
        """
        import torch

        seeds = episode_seeds(self._check_noise(noise))
        if mask is None:
            obs, _ = self.vec.reset(seed=seeds)
            self._elapsed = torch.zeros(self.num_envs, dtype=torch.int64, device=self.device)
        else:
            m = np.asarray(torch.as_tensor(mask).cpu(), dtype=np.bool_).reshape(-1)
            if m.shape != (self.num_envs,):
                raise ValueError(f"mask must have shape ({self.num_envs},), got {m.shape}")
            if self._obs is None:
                raise RuntimeError("BatchedGymEnv: a masked reset needs an earlier full reset")
            if not m.any():
                return self._obs
            obs, _ = self.vec.reset(seed=seeds, options={"reset_mask": m})
            self._elapsed = torch.where(torch.as_tensor(m, device=self.device), 0, self._elapsed)
        self._obs = self._tensor(obs)
        return self._obs

    def step(self, actions: Any, reset_noise: Any = None) -> Any:
        """Step all B environments, resetting those whose episode ends (same-step autoreset).

        Args:
            actions: (B,) integer tensor of action indices ``0..NUM_ACTIONS-1``.
            reset_noise: (B, 1) uniforms in [0, 1); only rows whose episode ends use them. None
                draws them from the env's own generator.

        Returns:
            :class:`symreward.envs.classic.StepResult`: obs / final_obs (B, OBS_DIM) float32,
            reward (B,) float32 (the environment's own), terminated / truncated (B,) bool,
            episode_length (B,) int64.
        """
        import torch

        from symreward.envs.classic import StepResult

        if self._obs is None:
            raise RuntimeError("BatchedGymEnv: call reset_states(noise) before step()")
        a = torch.as_tensor(actions).detach().cpu()
        if a.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {tuple(a.shape)}")
        if a.is_floating_point() or a.is_complex():
            raise TypeError(f"actions must be an integer tensor, got {a.dtype}")
        a = a.to(torch.int64).numpy()
        bad = (a < 0) | (a >= self.NUM_ACTIONS)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{self.gym_id} actions must be in 0..{self.NUM_ACTIONS - 1}, got "
                             f"{int(a[i])} at index {i}")
        obs, reward, terminated, truncated, _ = self.vec.step(a + self._start)
        dev = self.device
        term = torch.as_tensor(np.asarray(terminated, dtype=np.bool_), device=dev)
        trunc = torch.as_tensor(np.asarray(truncated, dtype=np.bool_), device=dev)
        done = term | trunc
        elapsed = self._elapsed + 1
        final_obs = self._tensor(obs)
        next_obs = final_obs
        if bool(done.any()):
            noise = (torch.rand((self.num_envs, 1), generator=self._generator,
                                dtype=torch.float64) if reset_noise is None else reset_noise)
            seeds = episode_seeds(self._check_noise(noise))
            fresh, _ = self.vec.reset(seed=seeds, options={"reset_mask": done.cpu().numpy()})
            next_obs = self._tensor(fresh)
        self._obs = next_obs
        self._elapsed = torch.where(done, 0, elapsed)
        return StepResult(
            obs=next_obs,
            reward=torch.as_tensor(np.asarray(reward, dtype=np.float32), device=dev),
            terminated=term, truncated=trunc, final_obs=final_obs,
            episode_length=torch.where(done, elapsed, 0),
        )

    def close(self) -> None:
        """Close the gymnasium environments."""
        self.vec.close()

    def __repr__(self) -> str:
        return f"BatchedGymEnv({self.gym_id!r}, num_envs={self.num_envs})"
