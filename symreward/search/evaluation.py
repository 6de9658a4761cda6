"""Where candidates are trained: the :class:`Evaluator` protocol and its implementations.

The search hands an evaluator one batch per generation, the candidates that need training (after
deduplication), and gets one learning-curve source per candidate back. An evaluator must return
for job ``k`` a result that depends only on ``jobs[k]`` and the evaluator's own settings, never
on the batch's size or the other jobs; that makes a resumed run equal an uninterrupted one.

* :class:`TrainingEvaluator`: in-process, population-batched PPO/DQN through
  :func:`symreward.rl.train_population` (one AgentSpec per candidate). Built from a run config
  (:meth:`TrainingEvaluator.from_config`), it trains each candidate as the first ``phases``
  phases of the final training (``fitness.schedule = "final"``) or on a schedule compressed
  into the fitness run (``"compressed"``), with the configured shaping mode and range clip.
* :class:`SyntheticEvaluator`: no training; a cheap deterministic stand-in for tests and for
  timing the search machinery itself. Its "curves" mean nothing.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

__all__ = [
    "shaping_clip_of",
    "rl_config_of",
    "TrainJob",
    "CurveSource",
    "Evaluator",
    "SyntheticResult",
    "SyntheticEvaluator",
    "TrainingEvaluator",
]


@dataclass(frozen=True)
class TrainJob:
    """One candidate to train: a GP tree and the seed of its agent."""

    tree: Any
    seed: int


class CurveSource(Protocol):
    """What the fitness needs from a training result (``symreward.rl.TrainingResult`` is one).
    ``episode_end_steps`` (E,) int64, ``episode_lengths`` (E,) int64 unshaped; results may also
    carry ``shaping_mean`` / ``shaping_std`` (the shaping term's statistics, None: unknown)."""

    episode_end_steps: np.ndarray
    episode_lengths: np.ndarray


class Evaluator(Protocol):
    """Trains a batch of candidates; ``train(jobs)[k]`` belongs to ``jobs[k]``."""

    def train(self, jobs: Sequence[TrainJob]) -> Sequence[CurveSource]: ...


def shaping_clip_of(cfg: Any) -> tuple[float, float] | None:
    """The clip a :class:`symreward.config.RunConfig` puts on its shaping function while
    training: [0, 1] with ``fitness.domain = "clip"``, else ``training.shaping_clip`` (or
    none)."""
    from symreward.fitness import DOMAIN_RANGE

    if cfg.fitness.domain == "clip":
        return DOMAIN_RANGE
    clip = cfg.training.shaping_clip
    return (float(clip[0]), float(clip[1])) if clip else None


def rl_config_of(cfg: Any, *, total_timesteps: int | None = None) -> Any:
    """The PPOConfig / DQNConfig of a :class:`symreward.config.RunConfig`'s fitness runs.

    ``total_timesteps`` defaults to the fitness run's ``phases x phase_steps``. With
    ``fitness.schedule = "final"`` the schedules run over ``training.final_steps``, so the run
    is the beginning of the final training; with ``"compressed"`` over the run itself.
    """
    import dataclasses

    from symreward.rl import DQNConfig, PPOConfig

    t = cfg.training
    if t.algo == "ppo":
        section, rl_cls = dataclasses.asdict(t.ppo), PPOConfig
    else:
        section, rl_cls = dataclasses.asdict(t.dqn), DQNConfig
    steps = t.total_timesteps if total_timesteps is None else int(total_timesteps)
    horizon = t.final_steps if cfg.fitness.schedule == "final" else None
    if horizon is not None and horizon <= steps:
        horizon = None  # the run is the whole final training (or longer): its own schedule
    return rl_cls(total_timesteps=steps, schedule_timesteps=horizon, **section)


@dataclass
class SyntheticResult:
    """A fake training result: one episode ending at the end of every phase; the "shaping"
    statistics are those of f on the evaluator's fixed states."""

    seed: int
    total_steps: int
    episode_end_steps: np.ndarray
    episode_lengths: np.ndarray
    shaping_mean: float | None = None
    shaping_std: float | None = None


class SyntheticEvaluator:
    """Deterministic stand-in for training (tests, benchmarks of the search loop).

    Candidate quality q in (0, 1] is 1 / (1 + mean squared distance between f and the thesis's
    manual shaping on fixed states); the curve rises towards 20 + 480 q over the phases, plus
    seed-dependent noise. So the search has something to climb, and equal seeds give equal
    curves. ``delay_s`` sleeps per job to imitate training time.
    """

    def __init__(self, *, phase_steps: int, n_phases: int, delay_s: float = 0.0) -> None:
        self.phase_steps = phase_steps
        self.n_phases = n_phases
        self.delay_s = delay_s
        rng = np.random.default_rng(123)
        lo = np.array([-2.4, -2.0, -0.2095, -2.0])
        self._states = lo + (-2 * lo) * rng.random((64, 4))
        self._target = 1.0 - (
            np.abs(self._states[:, 2] / 0.2095) + np.abs(self._states[:, 0] / 2.4)
        ) / 2.0

    def train(self, jobs: Sequence[TrainJob]) -> list[SyntheticResult]:
        from symreward.expr import evaluate_numpy

        out = []
        for job in jobs:
            if self.delay_s:
                time.sleep(self.delay_s)
            f = np.clip(evaluate_numpy(job.tree, self._states), -10.0, 10.0)
            quality = 1.0 / (1.0 + float(np.mean((f - self._target) ** 2)))
            rng = np.random.default_rng(job.seed)
            ramp = (np.arange(self.n_phases) + 1.0) / self.n_phases
            lengths = 20.0 + 480.0 * quality * ramp + rng.normal(0.0, 5.0, self.n_phases)
            lengths = np.clip(np.round(lengths), 1, 500).astype(np.int64)
            ends = (np.arange(self.n_phases, dtype=np.int64) + 1) * self.phase_steps
            out.append(SyntheticResult(job.seed, self.n_phases * self.phase_steps, ends, lengths,
                                       float(np.mean(f)), float(np.std(f))))
        return out


class TrainingEvaluator:
    """Population-batched training in this process (:func:`symreward.rl.train_population`).

    Jobs are trained ``max_batch`` at a time, each as one agent
    ``AgentSpec(seed, Shaping(tree, clip, mode), env_params)``.
    """

    def __init__(
        self,
        *,
        algo: str,
        rl_config: Any,
        env_params: Any,
        clip: tuple[float, float] | None = None,
        device: str = "cpu",
        max_batch: int = 64,
        mode: str = "additive",
    ) -> None:
        self.algo = algo
        self.rl_config = rl_config
        self.env_params = env_params
        self.clip = clip
        self.device = device
        self.max_batch = max_batch
        self.mode = mode

    def train(self, jobs: Sequence[TrainJob]) -> list[Any]:
        from symreward.rl import AgentSpec, Shaping, train_population

        results: list[Any] = []
        for start in range(0, len(jobs), self.max_batch):
            chunk = jobs[start : start + self.max_batch]
            agents = [
                AgentSpec(
                    seed=job.seed, shaping=Shaping(tree=job.tree, clip=self.clip, mode=self.mode),
                    env=self.env_params,
                )
                for job in chunk
            ]
            results.extend(
                train_population(self.algo, agents, config=self.rl_config, device=self.device)
            )
        return results

    @classmethod
    def from_config(cls, cfg: Any) -> TrainingEvaluator:
        """Build from a :class:`symreward.config.RunConfig` (imports torch via symreward.rl):
        :func:`rl_config_of` (schedule), :func:`shaping_clip_of` (range) and
        ``training.shaping_mode``."""
        from symreward.envs import resolve_env

        t = cfg.training
        _, params = resolve_env(cfg.env)
        return cls(
            algo=t.algo, rl_config=rl_config_of(cfg), env_params=params,
            clip=shaping_clip_of(cfg), device=t.device, max_batch=t.max_batch,
            mode=t.shaping_mode,
        )
