"""Scores on several seeds, and the paired score against the unshaped baseline. Pure numpy.

A candidate trained on ``S`` seeds has one *curve score* per seed: the learning curve's part of
the fitness, ``performance - lambda_forgetting * forgetting - lambda_volatility * volatility``
(:mod:`symreward.fitness`). The function's own penalties, ``lambda_domain * domain +
lambda_const * const``, do not depend on the seed and are subtracted once. Then

* ``absolute`` = mean over seeds of the curve scores - penalties: the thesis's fitness
  (identical to it for one seed);
* ``relative`` = mean over seeds of (curve score - the baseline's curve score on the same seed)
  - penalties: the paired improvement over no shaping, trained on the same seeds (common random
  numbers: the same initial weights, environment noise and evaluation starts), so the seed's
  luck cancels in each difference;

each with its standard error (sample standard deviation over seeds / sqrt(S); none for one
seed, where it is not defined).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["curve_score", "function_penalty", "SeedSummary", "summarize_seeds"]


def curve_score(components: Mapping[str, float], fitness: Any) -> float:
    """The seed-dependent part of a fitness: ``performance - lambda_forgetting * forgetting -
    lambda_volatility * volatility`` from the raw components of :func:`symreward.fitness.score`
    under ``fitness`` (a :class:`symreward.config.FitnessConfig`)."""
    return (float(components["performance"])
            - fitness.lambda_forgetting * float(components["forgetting"])
            - fitness.lambda_volatility * float(components["volatility"]))


def function_penalty(components: Mapping[str, float], fitness: Any) -> float:
    """The seed-independent part: ``lambda_domain * domain + lambda_const * const`` (the domain
    weight counts only under ``fitness.domain = "penalty"``, as :func:`symreward.fitness.score`
    weighs it)."""
    lambda_domain = fitness.lambda_domain if fitness.domain == "penalty" else 0.0
    return (lambda_domain * float(components["domain"])
            + fitness.lambda_const * float(components["const"]))


def _mean_se(values: np.ndarray) -> tuple[float, float | None]:
    mean = float(values.mean())
    if values.size < 2:
        return mean, None
    return mean, float(values.std(ddof=1) / math.sqrt(values.size))


@dataclass(frozen=True)
class SeedSummary:
    """One candidate over its seeds; ``*_se`` None for a single seed, ``relative`` None without
    a baseline."""

    seeds: int
    absolute: float
    absolute_se: float | None
    relative: float | None
    relative_se: float | None

    def components(self) -> dict[str, float]:
        """The numbers stored among an evaluation's components (keys with a None left out)."""
        out = {"seeds": float(self.seeds), "absolute": self.absolute,
               "absolute_se": self.absolute_se, "relative": self.relative,
               "relative_se": self.relative_se}
        return {k: v for k, v in out.items() if v is not None}


def summarize_seeds(scores: Sequence[float] | np.ndarray, penalty: float,
                    baseline: Sequence[float] | np.ndarray | None = None) -> SeedSummary:
    """A candidate's absolute and (with ``baseline``) relative score.

    Args:
        scores: (S,) its curve scores, one per seed.
        penalty: its :func:`function_penalty`.
        baseline: (S,) the unshaped baseline's curve scores on the same seeds, in the same
            order.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 1 or s.size == 0:
        raise ValueError("scores must be a non-empty 1-d sequence")
    absolute, absolute_se = _mean_se(s)
    relative = relative_se = None
    if baseline is not None:
        b = np.asarray(baseline, dtype=np.float64)
        if b.shape != s.shape:
            raise ValueError(f"baseline has {b.size} scores for {s.size} seeds")
        relative, relative_se = _mean_se(s - b)
        relative -= penalty
    return SeedSummary(int(s.size), absolute - penalty, absolute_se, relative, relative_se)
