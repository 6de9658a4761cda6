"""Where candidates are trained: the :class:`Evaluator` protocol and its implementations.

The search hands an evaluator one batch per generation, the candidates that need training (after
deduplication), and gets one learning-curve source per candidate back. An evaluator must return
for job ``k`` a result that depends only on ``jobs[k]`` and the evaluator's own settings, never
on the batch's size or the other jobs; that makes a resumed run equal an uninterrupted one.

* :class:`~symreward.backends.inprocess.TrainingEvaluator` (re-exported here): in-process,
  population-batched PPO/DQN, beside the other backends in :mod:`symreward.backends`. Its
  training config comes from :func:`rl_config_of` and :func:`shaping_clip_of`, which every
  backend shares; they and :class:`TrainJob` live in :mod:`symreward.backends.jobs` (re-exported
  here).
* :class:`SyntheticEvaluator`: no training; a cheap deterministic stand-in for tests and for
  timing the search machinery itself. Its "curves" mean nothing.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from symreward.backends.inprocess import TrainingEvaluator
from symreward.backends.jobs import TrainJob, rl_config_of, shaping_clip_of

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


class CurveSource(Protocol):
    """What the fitness needs from a training result (``symreward.rl.TrainingResult`` is one).
    ``episode_end_steps`` (E,) int64, ``episode_lengths`` (E,) int64 unshaped; results may also
    carry ``shaping_mean`` / ``shaping_std`` (the shaping term's statistics, None: unknown)."""

    episode_end_steps: np.ndarray
    episode_lengths: np.ndarray


class Evaluator(Protocol):
    """Trains a batch of candidates; ``train(jobs)[k]`` belongs to ``jobs[k]``. ``close()``
    releases what it holds (worker processes, a Ray connection); the search's callers call it
    once when the study ends, also on errors."""

    def train(self, jobs: Sequence[TrainJob]) -> Sequence[CurveSource]: ...

    def close(self) -> None: ...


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

    def close(self) -> None:
        """Nothing to release."""
