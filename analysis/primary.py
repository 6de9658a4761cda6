"""The primary comparisons an experiment registered before it ran, tested as one family.

An experiment's TOML may name its primary metric and comparisons
(:mod:`symreward.experiments.preregistration`; B, C and D do). For every shipped experiment whose
groups are in the store, each registered comparison present there (arm and reference both
trained) is tested under the registered metric exactly as the secondary convergence
comparisons are (:func:`analysis.training_comparisons.speedup_row`: the paired sign test where
the arms share their seeds, the speedup of the arm over its reference with its paired bootstrap
CI, the TOST within the registered margin), but Holm's correction runs over the experiment's
primary comparisons alone, at the registered alpha, and the minimum detectable speedup is the
one of that family. Everything else the report prints is secondary.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

import pandas as pd

from . import stats
from .comparisons import experiment_of
from .training_comparisons import detectable, speedup_row, tost_row

__all__ = ["registered_comparisons", "primary_comparisons"]


def registered_comparisons(groups: Iterable[str]) -> list[tuple[str, Any, list[tuple[str, str]]]]:
    """(experiment, its :class:`~symreward.experiments.preregistration.Preregistration`, the
    (arm, reference) pairs whose two groups are both among ``groups``) for every shipped
    experiment that registers comparisons and has groups here, in the experiments' order."""
    from symreward.experiments import ExperimentError, experiment_names, load_experiment
    from symreward.experiments.plan import cell_prefixes

    present = set(groups)
    names = {experiment_of(g) for g in present}
    out = []
    for name in experiment_names():
        if name not in names:
            continue
        try:
            exp = load_experiment(name)
        except ExperimentError:  # pragma: no cover - the shipped definitions parse
            continue
        if exp.primary is None:
            continue
        pairs = [(a, b) for a, b in exp.primary.groups(cell_prefixes(exp))
                 if a in present and b in present]
        if pairs:
            out.append((name, exp.primary, pairs))
    return out


def primary_comparisons(
    times: pd.DataFrame, groups: list[str], floors: Mapping[tuple[str, str], int | None], *,
    n_resamples: int, seed: int, declared: Callable[[str, str], bool | None],
) -> list[dict[str, Any]]:
    """One record per registered comparison present in ``times`` (one row per training and
    metric, :func:`analysis.measures.convergence_times`): ``experiment``, ``metric``, ``base``
    (the reference), ``new`` (the arm), the test, speedup and TOST of
    :func:`~analysis.training_comparisons.speedup_row`, then ``p_holm`` / ``tost_p_holm`` over
    the experiment's primary family, ``verdict`` and ``mde_*`` at that family's size."""
    rows: list[dict[str, Any]] = []
    for name, prereg, pairs in registered_comparisons(groups):
        mine = times[times["metric"] == prereg.metric]
        family: list[tuple[dict[str, Any], pd.DataFrame, int]] = []
        for arm, ref in pairs:
            tb, tn = mine[mine["group"] == ref], mine[mine["group"] == arm]
            if tb.empty or tn.empty:
                continue
            row = {"experiment": name, "family": f"{name} primary", "metric": prereg.metric,
                   "base": ref, "new": arm,
                   **speedup_row(tb, tn, floors.get((arm, prereg.metric)),
                                 n_resamples=n_resamples, seed=seed,
                                 declared=declared(ref, arm))}
            row.update(tost_row(tb, tn, declared(ref, arm), margin=prereg.margin))
            family.append((row, tb, len(tn)))
        _correct(family, alpha=prereg.alpha, seed=seed)
        rows += [r for r, _, _ in family]
    return rows


def _correct(family: list[tuple[dict[str, Any], pd.DataFrame, int]], *, alpha: float,
             seed: int) -> None:
    """Holm over the family's test and TOST p-values, then verdicts and detectable speedups."""
    from statsmodels.stats.multitest import multipletests

    if not family:
        return
    m = len(family)
    for p_key, out_key, reject_key in (("p", "p_holm", "reject"),
                                       ("tost_p", "tost_p_holm", "tost_reject")):
        ps = [r[p_key] for r, _, _ in family]
        known = [i for i, p in enumerate(ps) if p is not None]
        adjusted: list[float | None] = [None] * m
        reject = [False] * m
        if known:
            rej, adj, _, _ = multipletests([ps[i] for i in known], alpha=alpha, method="holm")
            for i, a, r in zip(known, adj, rej):
                adjusted[i], reject[i] = float(a), bool(r)
        for (row, _, _), a, r in zip(family, adjusted, reject):
            row[out_key], row[reject_key] = a, r
    cache: dict[tuple[Any, ...], dict[str, Any]] = {}
    for row, tb, n_new in family:
        row.update(holm_scope="primary", holm_family=row["family"], holm_family_size=m,
                   alpha=alpha)
        faster = (row["new_first"] > row["base_first"]) if row["paired"] else row["logrank_z"] < 0
        row["verdict"] = stats.equivalence_verdict(
            different=row["reject"], faster=faster, equivalence_p=row["tost_p_holm"],
            alpha=alpha, margin=row["tost_margin"])
        row.update(detectable(tb, row, n_new, alpha=alpha, seed=seed, cache=cache))
