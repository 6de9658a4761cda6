"""Training configurations (thesis appendix A defaults), shaping and per-agent specs."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from symreward.envs.params import CartPoleParams

__all__ = ["PPOConfig", "DQNConfig", "EvalConfig", "Shaping", "AgentSpec", "config_to_dict",
           "SHAPING_MODES"]

#: How a shaping expression enters the reward (see :class:`Shaping`).
SHAPING_MODES = ("additive", "potential")


def _check_positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise ValueError(f"{type(obj).__name__}.{name} must be > 0, got {value!r}")


def _check_unit(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
            raise ValueError(f"{type(obj).__name__}.{name} must be in [0, 1], got {value!r}")


PRECISIONS = ("auto", "bf16", "fp32")


def _check_precision(obj: Any) -> None:
    """``precision``: of the hidden-to-hidden matmuls in the fused CPU kernels (symreward.rl.fused):
    "bf16" (about 4x faster where the CPU has AMX or AVX512-BF16), "fp32", or "auto" (bf16 where
    the CPU has those instructions). The torch fallback path always computes in fp32."""
    if obj.precision not in PRECISIONS:
        raise ValueError(f"{type(obj).__name__}.precision must be one of {', '.join(PRECISIONS)}, "
                         f"got {obj.precision!r}")


def _check_schedule(obj: Any) -> None:
    """``schedule_timesteps``: None, or an int >= ``total_timesteps`` (a schedule shorter than
    the run would drive PPO's learning rate below zero)."""
    horizon = obj.schedule_timesteps
    if horizon is None:
        return
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < obj.total_timesteps:
        raise ValueError(f"{type(obj).__name__}.schedule_timesteps must be None or an int >= "
                         f"total_timesteps ({obj.total_timesteps}), got {horizon!r}")


@dataclass(frozen=True)
class EvalConfig:
    """Periodic greedy evaluation during training (rl-zoo's ``EvalCallback`` convention).

    Every ``every`` env steps of an agent (checked after each PPO update / DQN train, so a point
    lands on the first update at or after each multiple of ``every``), ``episodes`` episodes of
    the agent's current policy, acting greedily (argmax of the actor's logits / of Q), run on envs
    of their own, unshaped. Their start states come from a stream of the agent's seed that
    training never draws from, so training results are bit-identical with and without evaluation
    (see :mod:`symreward.rl.evaluation`).
    """

    every: int = 5120
    episodes: int = 5

    def __post_init__(self) -> None:
        for name in ("every", "episodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"EvalConfig.{name} must be an int >= 1, got {value!r}")


def _check_eval(obj: Any) -> None:
    """``eval``: None (no evaluation) or an :class:`EvalConfig`; a dict (a config read back from
    JSON) becomes one."""
    if isinstance(obj.eval, dict):
        object.__setattr__(obj, "eval", EvalConfig(**obj.eval))
    if obj.eval is not None and not isinstance(obj.eval, EvalConfig):
        raise ValueError(f"{type(obj).__name__}.eval must be None or an EvalConfig, got {obj.eval!r}")


def _check_hidden(obj: Any) -> None:
    hidden = tuple(obj.hidden)
    if not hidden or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in hidden):
        raise ValueError(f"{type(obj).__name__}.hidden must be one or more positive ints, got {obj.hidden!r}")
    object.__setattr__(obj, "hidden", hidden)


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters; defaults are the thesis's appendix A.2 (CleanRL ``ppo.py`` except
    ``vf_coef``). Truncated episodes are treated as terminal (CleanRL's convention).

    ``schedule_timesteps``: the horizon of the learning-rate annealing (None: ``total_timesteps``).
    With ``schedule_timesteps = S > total_timesteps = N`` the run is the first N steps of an
    S-step run, stopped early (``fitness.schedule = "final"``)."""

    total_timesteps: int = 500_000
    num_envs: int = 4
    num_steps: int = 128
    num_minibatches: int = 4
    update_epochs: int = 4
    learning_rate: float = 2.5e-4
    anneal_lr: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_coef: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.25
    max_grad_norm: float = 0.5
    norm_adv: bool = True
    clip_vloss: bool = True
    hidden: tuple[int, ...] = (64, 64)
    adam_eps: float = 1e-5
    precision: str = "auto"
    schedule_timesteps: int | None = None
    eval: EvalConfig | None = None  # periodic greedy evaluation (None: off, as in fitness runs)

    def __post_init__(self) -> None:
        _check_precision(self)
        _check_schedule(self)
        _check_eval(self)
        _check_positive(self, "total_timesteps", "num_envs", "num_steps", "num_minibatches",
                        "update_epochs", "learning_rate", "max_grad_norm", "adam_eps")
        _check_unit(self, "gamma", "gae_lambda")
        for name in ("clip_coef", "ent_coef", "vf_coef"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"PPOConfig.{name} must be >= 0")
        _check_hidden(self)
        if self.batch_size % self.num_minibatches:
            raise ValueError("PPOConfig: num_envs * num_steps must be divisible by num_minibatches")
        if self.num_updates < 1:
            raise ValueError("PPOConfig.total_timesteps must be >= num_envs * num_steps")

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def num_updates(self) -> int:
        return self.total_timesteps // self.batch_size

    @property
    def schedule_updates(self) -> int:
        """Updates over which the learning rate anneals to 0 (``num_updates`` by default)."""
        if self.schedule_timesteps is None:
            return self.num_updates
        return self.schedule_timesteps // self.batch_size


@dataclass(frozen=True)
class DQNConfig:
    """DQN hyperparameters; defaults are the thesis's appendix A.1 (learning starts when the
    buffer is full, target network copied every 100 trains). Q-network: ReLU MLP, torch's
    default ``nn.Linear`` initialisation, MSE TD loss, Adam; truncation bootstraps.

    ``schedule_timesteps``: the horizon of the epsilon schedule (None: ``total_timesteps``);
    epsilon reaches ``end_e`` at ``exploration_fraction * schedule_timesteps``. As for PPO, a
    run with a longer schedule is the beginning of that longer run. ``learning_starts`` is an
    absolute step count either way."""

    total_timesteps: int = 500_000
    num_envs: int = 1
    buffer_size: int = 10_000
    batch_size: int = 128
    learning_rate: float = 2.5e-4
    gamma: float = 0.99
    train_frequency: int = 10
    target_network_frequency: int = 100  # in trains
    start_e: float = 1.0
    end_e: float = 0.1
    exploration_fraction: float = 0.2
    learning_starts: int = 10_000
    hidden: tuple[int, ...] = (64, 64)
    adam_eps: float = 1e-8
    precision: str = "auto"
    max_grad_norm: float | None = None
    schedule_timesteps: int | None = None
    eval: EvalConfig | None = None  # periodic greedy evaluation (None: off, as in fitness runs)

    def __post_init__(self) -> None:
        _check_precision(self)
        _check_schedule(self)
        _check_eval(self)
        _check_positive(self, "total_timesteps", "num_envs", "buffer_size", "batch_size",
                        "learning_rate", "train_frequency", "target_network_frequency", "adam_eps")
        _check_unit(self, "gamma", "start_e", "end_e", "exploration_fraction")
        if isinstance(self.learning_starts, bool) or self.learning_starts < 0:
            raise ValueError("DQNConfig.learning_starts must be >= 0")
        if self.max_grad_norm is not None and not self.max_grad_norm > 0:
            raise ValueError("DQNConfig.max_grad_norm must be > 0 or None")
        _check_hidden(self)
        if self.num_iterations < 1:
            raise ValueError("DQNConfig.total_timesteps must be >= num_envs")

    @property
    def num_iterations(self) -> int:
        return self.total_timesteps // self.num_envs

    @property
    def schedule_horizon(self) -> int:
        """Env steps over which epsilon decays (``total_timesteps`` by default)."""
        return self.total_timesteps if self.schedule_timesteps is None else self.schedule_timesteps


@dataclass(frozen=True)
class Shaping:
    """How a symreward.expr tree f over (x, v, theta, omega) changes the reward.

    * ``mode="additive"``: reward' = env reward + clip(f(s')).
    * ``mode="potential"`` (Ng, Harada & Russell 1999): f is a potential Phi = clip(f) and
      reward' = env reward + gamma * Phi(s') - Phi(s), with Phi(s') = 0 when the step
      terminated the episode. On truncation s' is the real last observation and Phi(s') counts.
      gamma is the training algorithm's discount.

    ``s'`` is the observation the step returned before any autoreset, ``s`` the one acted on.
    ``clip`` bounds f (not the env reward). ``tree=None`` means no shaping.
    """

    tree: Any = None  # deap.gp.PrimitiveTree | None
    clip: tuple[float, float] | None = None
    mode: str = "additive"

    def __post_init__(self) -> None:
        if self.mode not in SHAPING_MODES:
            raise ValueError(f"Shaping.mode must be one of {', '.join(SHAPING_MODES)}, got {self.mode!r}")
        if self.clip is not None:
            lo, hi = (float(c) for c in self.clip)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"Shaping.clip must be finite (low, high) with low <= high, got {self.clip!r}")
            object.__setattr__(self, "clip", (lo, hi))

    @property
    def key(self) -> str | None:
        """Identity used to evaluate one expression once for all agents that share it."""
        if self.tree is None:
            return None
        return f"{self.tree}|{self.clip}|{self.mode}"


@dataclass(frozen=True)
class AgentSpec:
    """One agent of a population: its seed, shaping and environment parameters."""

    seed: int
    shaping: Shaping = field(default_factory=Shaping)
    env: CartPoleParams = field(default_factory=CartPoleParams)

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise TypeError(f"AgentSpec.seed must be an int, got {self.seed!r}")


def config_to_dict(config: PPOConfig | DQNConfig) -> dict[str, Any]:
    """JSON-ready dict of a config (tuples become lists). ``schedule_timesteps`` is left out
    when it is None (the run's own length), and so is ``eval`` (no evaluation), so configs
    stored before they existed still compare equal to the same config now."""
    out = dataclasses.asdict(config)
    if out.get("schedule_timesteps") is None:
        out.pop("schedule_timesteps", None)
    if out.get("eval") is None:  # likewise: no evaluation is how configs were stored before
        out.pop("eval", None)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}
