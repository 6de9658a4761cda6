"""Racing (successive halving): spend seeds where the decision is.

Every candidate of a generation trains on the first ``rungs[0]`` of the generation's common
seeds; the best ``keep`` fraction (at least one) goes on to ``rungs[1]`` seeds in all, the best
``keep`` of those to ``rungs[2]``, and so on. A candidate's score is its mean over the seeds of
the deepest rung it reached, and candidates rank by that rung first, then by the score
(:func:`rank_key`): a survivor measured on 16 seeds is never ranked below a candidate that one
lucky seed put ahead of it and that the race then dropped.

Pure Python: :func:`race` drives any ``train`` callback (the search's batched trainings, or a
simulation with known means in the tests).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from symreward.config import check_racing as check_rungs

__all__ = ["check_rungs", "promote", "race", "race_trainings", "rank_key"]


def promote(scores: Sequence[float], keep: float) -> list[int]:
    """Indices of the best ``ceil(keep * n)`` (at least 1) of ``scores``, ties to the lower
    index, in index order."""
    n = len(scores)
    m = max(1, math.ceil(keep * n - 1e-9))
    order = sorted(range(n), key=lambda i: (-scores[i], i))
    return sorted(order[:m])


def race(n: int, rungs: Sequence[int], keep: float,
         train: Callable[[list[int], int, int], Sequence[Sequence[float]]],
         score: Callable[[int, list[float]], float]) -> tuple[list[list[float]], list[int]]:
    """Race ``n`` candidates over ``rungs``.

    Args:
        train: ``train(candidates, lo, hi)`` trains each listed candidate on seeds
            ``lo .. hi-1`` (indices into the generation's common seeds) and returns, per
            candidate in that order, its ``hi - lo`` per-seed results.
        score: ``score(candidate, results so far)`` -> the number promotions rank by.

    Returns:
        ``(results, rung)``: per candidate its per-seed results (``rungs[rung]`` of them) and
        the index of the deepest rung it reached.
    """
    check_rungs(rungs, keep)
    results: list[list[float]] = [[] for _ in range(n)]
    reached = [0] * n
    alive = list(range(n))
    lo = 0
    for r, hi in enumerate(rungs):
        if not alive:
            break
        for c, new in zip(alive, train(alive, lo, hi), strict=True):
            if len(new) != hi - lo:
                raise RuntimeError(f"train returned {len(new)} results for {hi - lo} seeds")
            results[c].extend(new)
            reached[c] = r
        lo = hi
        if r + 1 < len(rungs):
            alive = [alive[i] for i in promote([score(c, results[c]) for c in alive], keep)]
    return results, reached


def race_trainings(n: int, rungs: Sequence[int], keep: float) -> int:
    """Trainings a race of ``n`` candidates takes: the compute to compare with plain selection's
    ``n * seeds``."""
    check_rungs(rungs, keep)
    total, alive, lo = 0, n, 0
    for r, hi in enumerate(rungs):
        total += alive * (hi - lo)
        lo = hi
        if r + 1 < len(rungs):
            alive = max(1, math.ceil(keep * alive - 1e-9)) if alive else 0
    return total


def rank_key(rung: int, fitness: float) -> tuple[int, float]:
    """What selection compares: the deepest rung reached, then the fitness there."""
    return (rung, fitness)
