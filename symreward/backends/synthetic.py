""":class:`SyntheticEvaluator`: no training; a cheap deterministic stand-in for tests and for
timing the search machinery itself. Its "curves" mean nothing.

A backend like the others (an :class:`~symreward.backends.jobs.Evaluator`): the worker
processes run it for batch tasks whose trainer is ``synthetic``
(:func:`symreward.backends.payload.synthetic_spec`).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from symreward.backends.jobs import TrainJob

__all__ = ["SyntheticResult", "SyntheticEvaluator"]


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
