"""The report's ``evolution`` section: best-of-run fitness per group, a summary per group and,
with ``--stats``, the comparisons of every pair of groups per family (Wilcoxon signed-rank over
the shared seeds where two groups share their run seeds, else Mann-Whitney U; Holm over the
``holm_family`` option's families, :mod:`analysis.comparisons`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from . import comparisons
from .grouping import (compare_families, comparison_families, family_of, group_envs, summary,
                       warn_mixed_envs, warn_one_run)

if TYPE_CHECKING:
    from .load import Store

__all__ = ["evolution_section"]


def evolution_section(
    store: Store, *, with_stats: bool, n_resamples: int, seed: int, alpha: float,
    holm_family: str = comparisons.DEFAULT_HOLM_FAMILY,
    warn: Callable[[str], None] = lambda _msg: None,
) -> dict[str, Any]:
    """``best_of_run``: group -> each run's best fitness (runs in id order);
    ``best_of_run_seeds``: group -> those runs' seeds; ``summary``: per group, n, median,
    mean, max, IQM (and its bootstrap CI with ``with_stats``); ``comparisons``: per family and
    pair of groups (``with_stats``)."""
    ev = store.evaluations
    if ev.empty:
        return {"best_of_run": {}, "best_of_run_seeds": {}, "summary": [], "comparisons": []}
    best_of_run: dict[str, np.ndarray] = {}
    seeds: dict[str, np.ndarray] = {}
    seed_of = comparisons.run_seeds(store)
    for label, part in ev.groupby("group_label", sort=False):
        best = part.groupby("run_id")["fitness"].max()
        best_of_run[str(label)] = best.to_numpy(dtype=float)
        seeds[str(label)] = np.array([seed_of[int(r)] for r in best.index], dtype=np.int64)
        warn_one_run("evolution", str(label), best_of_run[str(label)].size, warn)
    rows_summary = [
        {"group": label, "family": family_of(label),
         **summary(v, with_ci=with_stats, n_resamples=n_resamples, seed=seed)}
        for label, v in best_of_run.items()
    ]
    env_of = group_envs(ev)
    warn_mixed_envs(env_of, "evolution", warn)
    rows = (compare_families(best_of_run, "best_of_run_fitness", alpha=alpha, seeds=seeds,
                             declared=comparisons.declared_pairing(store), env_of=env_of)
            if with_stats else [])
    if with_stats and len(best_of_run) > 1:
        note = comparisons.unmatched_note(
            "evolution", comparison_families(list(best_of_run), env_of, seeds)[2], seeds)
        if note:
            warn(note)
    comparisons.apply_holm(rows, scope=holm_family, alpha=alpha, measure="measure")
    note = comparisons.paired_note(rows, "evolution")
    if note:
        warn(note)
    return {"best_of_run": {k: list(v) for k, v in best_of_run.items()},
            "best_of_run_seeds": {k: list(v) for k, v in seeds.items()},
            "summary": rows_summary, "comparisons": rows}
