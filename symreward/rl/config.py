"""Training configurations (thesis appendix A defaults), shaping and per-agent specs."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from symreward.envs.params import CartPoleParams

__all__ = ["PPOConfig", "DQNConfig", "Shaping", "AgentSpec", "config_to_dict"]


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


def _check_hidden(obj: Any) -> None:
    hidden = tuple(obj.hidden)
    if not hidden or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in hidden):
        raise ValueError(f"{type(obj).__name__}.hidden must be one or more positive ints, got {obj.hidden!r}")
    object.__setattr__(obj, "hidden", hidden)


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters; defaults are the thesis's appendix A.2 (CleanRL ``ppo.py`` except
    ``vf_coef``). Truncated episodes are treated as terminal (CleanRL's convention)."""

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

    def __post_init__(self) -> None:
        _check_precision(self)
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


@dataclass(frozen=True)
class DQNConfig:
    """DQN hyperparameters; defaults are the thesis's appendix A.1 (learning starts when the
    buffer is full, target network copied every 100 trains). Q-network: ReLU MLP, torch's
    default ``nn.Linear`` initialisation, MSE TD loss, Adam; truncation bootstraps."""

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

    def __post_init__(self) -> None:
        _check_precision(self)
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


@dataclass(frozen=True)
class Shaping:
    """reward' = env reward + clip(f(next_obs)), f a symreward.expr tree over (x, v, theta, omega).

    ``next_obs`` is the observation the step returned before any autoreset. ``clip`` bounds the
    shaping term f (not the env reward). ``tree=None`` means no shaping.
    """

    tree: Any = None  # deap.gp.PrimitiveTree | None
    clip: tuple[float, float] | None = None

    def __post_init__(self) -> None:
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
        return f"{self.tree}|{self.clip}"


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
    """JSON-ready dict of a config (tuples become lists)."""
    out = dataclasses.asdict(config)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}
