"""The agent seeds a search trains with: per candidate (the thesis's one seed each), shared by a
generation (common random numbers), and held out for re-scoring a run's picks.

All are 31-bit, drawn from numpy's SeedSequence, so they are a pure function of the run seed
and the position, the same on every machine and in every backend.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = ["train_seed", "common_seeds", "held_out_seeds"]

_MASK = 0x7FFFFFFF
_COMMON, _HELD_OUT = 1, 2  # SeedSequence spawn keys: streams apart from train_seed's


def train_seed(run_seed: int, generation: int, idx: int) -> int:
    """Agent seed of candidate ``idx`` in ``generation`` (31-bit, from numpy's SeedSequence)."""
    ss = np.random.SeedSequence([int(run_seed), int(generation), int(idx)])
    return int(ss.generate_state(1, dtype=np.uint32)[0]) & _MASK


def _distinct(ss: np.random.SeedSequence, n: int, exclude: frozenset[int]) -> list[int]:
    """The first ``n`` distinct 31-bit words of ``ss``'s stream that are not in ``exclude``."""
    want = n + len(exclude) + 8
    while True:
        out: list[int] = []
        for word in ss.generate_state(want, dtype=np.uint32):
            seed = int(word) & _MASK
            if seed not in exclude and seed not in out:
                out.append(seed)
                if len(out) == n:
                    return out
        want *= 2  # (collisions: practically never)


def common_seeds(run_seed: int, generation: int, n: int) -> list[int]:
    """The ``n`` distinct agent seeds every candidate of ``generation`` trains on, and the
    unshaped baseline with them (common random numbers). A prefix of a longer list is the
    shorter list, so racing's rungs add seeds without changing the first ones."""
    if n < 1:
        raise ValueError("n must be >= 1")
    ss = np.random.SeedSequence([int(run_seed), int(generation)], spawn_key=(_COMMON,))
    return _distinct(ss, n, frozenset())


def held_out_seeds(run_seed: int, n: int, exclude: Iterable[int]) -> list[int]:
    """``n`` distinct agent seeds for re-scoring run ``run_seed``'s picks, none of them in
    ``exclude`` (every seed the search trained with), so the re-score is an estimate the
    selection never saw."""
    if n < 1:
        raise ValueError("n must be >= 1")
    ss = np.random.SeedSequence([int(run_seed)], spawn_key=(_HELD_OUT,))
    return _distinct(ss, n, frozenset(int(s) for s in exclude))
