"""The training section's comparisons (with ``--stats``): final performance, AUC and steps to
threshold per pair of groups, and per convergence metric the log-rank test (or the paired sign
test where the groups share their seeds) with the speedup of one group over the other, a TOST
of equivalence and the smallest speedup the comparison could detect.

Each comparison says which test it used and why (``test``, ``test_reason``), and Holm's
correction runs over the ``holm_family`` option's families of one measure or metric
(:mod:`analysis.comparisons`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import pandas as pd

from symreward import convergence as conv

from . import comparisons, stats
from .grouping import compare_families, comparison_families, is_baseline
from .table_cells import num

#: The power at which the minimum detectable speedup is stated.
MDE_POWER = 0.8


def measure_comparisons(
    m: pd.DataFrame, groups: list[str], *, alpha: float, holm_family: str,
    declared: Callable[[str, str], bool | None], env_of: Mapping[str, str],
    warn: Callable[[str], None],
) -> list[dict[str, Any]]:
    """Per family and measure (``final``, ``auc``, ``time``: steps to threshold with
    never-reached runs at the budget) every pair of groups (``m``: one row per training,
    :func:`analysis.measures.training_measures`), Holm-corrected per measure."""
    rows = []
    seeds = {g: m.loc[m["group"] == g, "seed"].to_numpy(dtype=np.int64) for g in groups}
    # "time": a conservative MWU that complements the log-rank test of the convergence
    # comparisons; paired: the sign test, which needs ``reached``
    reached = {g: m.loc[m["group"] == g, "reached"].to_numpy(dtype=bool) for g in groups}
    for measure in ("final", "auc", "time"):
        samples = {g: m.loc[m["group"] == g, measure].to_numpy(dtype=float) for g in groups}
        rows += compare_families(samples, measure, alpha=alpha, seeds=seeds, declared=declared,
                                 reached=reached if measure == "time" else None, env_of=env_of)
    if len(groups) > 1:
        note = comparisons.unmatched_note(
            "training", comparison_families(groups, env_of, seeds)[2], seeds)
        if note:
            warn(note)
    comparisons.apply_holm(rows, scope=holm_family, alpha=alpha, measure="measure")
    return rows


def pairs(labels: list[str]) -> list[tuple[str, str]]:
    """(base, new) of every pair of a family's groups: base is the one whose label names an
    unshaped baseline (last part in BASELINE_NAMES), else the first in store order."""
    out = []
    for i, a in enumerate(labels):
        for b in labels[i + 1:]:
            out.append((b, a) if is_baseline(b) and not is_baseline(a) else (a, b))
    return out


def time_test(tb: pd.DataFrame, tn: pd.DataFrame, declared: bool | None,
              logrank_p: float) -> dict[str, Any]:
    """The test of base (tb) against new (tn) steps to threshold: the log-rank test, or where
    the two share their seeds the paired sign test over the shared seeds (the log-rank test
    stratified by seed pair; :func:`analysis.stats.paired_sign_test` says why). Keys: test,
    test_reason, paired, n_pairs, p and, paired, ``base_first`` / ``new_first``: the pairs in
    which each arm reached the threshold first."""
    pair = stats.pairing(tb["seed"], tn["seed"], declared=declared)
    row: dict[str, Any] = {"test": stats.LOGRANK, "test_reason": pair.reason,
                           "paired": pair.paired, "n_pairs": len(pair.seeds), "p": logrank_p,
                           "base_first": None, "new_first": None}
    if pair.paired:
        def arm(t: pd.DataFrame, column: str) -> np.ndarray:
            return stats.matched(t[column].to_numpy(), t["seed"].to_numpy(), pair.seeds)

        base_first, new_first, p = stats.paired_sign_test(
            arm(tb, "time"), arm(tb, "reached"), arm(tn, "time"), arm(tn, "reached"))
        row.update(test=stats.SIGN, p=p, base_first=base_first, new_first=new_first)
    return row


def speedup_row(tb: pd.DataFrame, tn: pd.DataFrame, floor: int | None, *, n_resamples: int,
                seed: int, declared: bool | None = None) -> dict[str, Any]:
    """The test (:func:`time_test`), log-rank test and speedups of new (tn) over base (tb)
    under one metric, each speedup with the largest value the metric can show (base / new's
    floor) and its text: 'at least X' where it reaches that limit, 'n/a' where the new group
    never reached the threshold."""
    z, p = stats.logrank(tb["time"], tb["reached"], tn["time"], tn["reached"])
    row: dict[str, Any] = {"floor": floor, "logrank_z": z, "logrank_p": p,
                           **time_test(tb, tn, declared, p)}
    never = not tn["reached"].any()
    base_of = {"median": stats.km_median(tb["time"], tb["reached"]),
               "ert": stats.ert(tb["time"], tb["reached"])}
    sp = stats.speedup(tb["time"], tb["reached"], tn["time"], tn["reached"],
                       n_resamples=n_resamples, seed=seed, base_seeds=tb["seed"].to_numpy(),
                       new_seeds=tn["seed"].to_numpy(), declared=declared)
    row["speedup_bootstrap"] = sp["median"].bootstrap
    budget = float(tb["budget"].max())
    for name, raw in sp.items():
        limit = stats.speedup_limit(base_of[name], floor)
        est = raw.capped(limit)  # no CI end beyond what the metric can show
        row[f"max_speedup_{name}"] = limit
        # a baseline beyond its budget: the metric could show more than budget / floor
        bound = stats.speedup_limit(budget, floor)
        row[f"max_speedup_{name}_text"] = (num(limit) if limit is not None else
                                           f"> {num(bound)}" if bound is not None else "--")
        if never:
            row.update({f"speedup_{name}_{k}": None for k in est.as_dict()})
            row[f"speedup_{name}_floor_limited"] = False
            row[f"speedup_{name}"] = "n/a"
            continue
        row.update({f"speedup_{name}_{k}": v for k, v in est.as_dict().items()})
        row[f"speedup_{name}_floor_limited"] = est.at_limit(limit)
        row[f"speedup_{name}"] = est.text(limit=limit)
    row.update(tost_row(tb, tn, declared))
    return row


def tost_row(tb: pd.DataFrame, tn: pd.DataFrame, declared: bool | None,
             margin: float = stats.TOST_MARGIN) -> dict[str, Any]:
    """The TOST of base (tb) and new (tn) steps to threshold within ``margin`` (default
    +-10%; :func:`analysis.stats.tost_ratio`): paired over the shared seeds where the groups
    are paired as for the test (:func:`time_test`), else Welch; keys ``tost_*``."""
    pair = stats.pairing(tb["seed"], tn["seed"], declared=declared)
    if pair.paired:
        arms = [stats.matched(t[c].to_numpy(), t["seed"].to_numpy(), pair.seeds)
                for t in (tb, tn) for c in ("time", "reached")]
    else:
        arms = [t[c].to_numpy() for t in (tb, tn) for c in ("time", "reached")]
    res = stats.tost_ratio(*arms, paired=pair.paired, margin=margin)
    return {f"tost_{k}": v for k, v in res.items()}


def convergence_comparisons(
    times: pd.DataFrame, groups: list[str], floors: Mapping[tuple[str, str], int | None], *,
    n_resamples: int, seed: int, alpha: float, warn: Callable[[str], None],
    holm_family: str = comparisons.DEFAULT_HOLM_FAMILY,
    declared: Callable[[str, str], bool | None] = lambda _a, _b: None,
    env_of: Mapping[str, str] | None = None,
) -> list[dict[str, Any]]:
    """Per family, metric and pair: the test (log-rank, or paired sign test where the groups
    share their seeds), Holm-corrected over the ``holm_family`` families of each metric
    (``p_holm``; the log-rank p on its own, over the same families: ``logrank_p_holm``), and
    speedups of new over base (see :func:`pairs`, :func:`speedup_row`). ``times``: one row per
    training and metric (:func:`analysis.measures.convergence_times`)."""
    rows, bases = [], []
    group_seeds = {g: times.loc[times["group"] == g, "seed"].to_numpy(dtype=np.int64)
                   for g in groups} if "seed" in times.columns else {}
    found, skip, _ = comparison_families(groups, env_of, group_seeds)
    for family, labels in found.items():
        for metric in conv.METRICS:
            mine = times[times["metric"] == metric]
            for base, new in pairs(labels):
                tb, tn = mine[mine["group"] == base], mine[mine["group"] == new]
                if tb.empty or tn.empty or frozenset((base, new)) in skip.get(family, ()):
                    continue
                rows.append({"family": family, "metric": metric, "base": base, "new": new,
                             **speedup_row(tb, tn, floors.get((new, metric)),
                                           n_resamples=n_resamples, seed=seed,
                                           declared=declared(base, new))})
                bases.append((tb, len(tn)))
    _holm_and_verdicts(rows, bases, alpha=alpha, seed=seed, holm_family=holm_family)
    return rows


def _holm_and_verdicts(rows: list[dict[str, Any]], bases: list[tuple[pd.DataFrame, int]], *,
                       alpha: float, seed: int, holm_family: str) -> None:
    """Holm-correct the convergence comparisons' test, log-rank and TOST p-values, then give
    each row its verdict and its minimum detectable speedup (:func:`detectable`)."""
    comparisons.apply_holm(rows, scope=holm_family, alpha=alpha, measure="metric")
    comparisons.apply_holm(rows, scope=holm_family, alpha=alpha, measure="metric",
                           p_key="logrank_p", prefix="logrank_")
    comparisons.apply_holm(rows, scope=holm_family, alpha=alpha, measure="metric",
                           p_key="tost_p", prefix="tost_")
    cache: dict[tuple[Any, ...], dict[str, Any]] = {}
    for r, (tb, n_new) in zip(rows, bases, strict=True):
        faster = (r["new_first"] > r["base_first"]) if r["paired"] else r["logrank_z"] < 0
        r["verdict"] = stats.equivalence_verdict(
            different=r["reject"], faster=faster, equivalence_p=r["tost_p_holm"], alpha=alpha,
            margin=r["tost_margin"])
        r.update(detectable(tb, r, n_new, alpha=alpha, seed=seed, cache=cache))


def detectable(tb: pd.DataFrame, row: Mapping[str, Any], n_new: int, *, alpha: float,
                seed: int, cache: dict[tuple[Any, ...], dict[str, Any]]) -> dict[str, Any]:
    """The smallest speedup over base (tb) that the row's test detects with 80% power at
    alpha / (its Holm family's size): Bonferroni, Holm's first step, so conservative for the
    later ones. Paired: the paired sign test simulated from the baseline's own runs over the
    row's pairs (:func:`analysis.stats.min_detectable_speedup_sign`); unpaired: the normal
    approximation for log steps with the baseline's SD (censored runs at their budget, which
    understates the spread; :func:`analysis.stats.min_detectable_speedup_normal`). Keys
    ``mde_*``; ``mde_speedup`` None where no speedup up to 1000x is detected."""
    m = int(row.get("holm_family_size") or 1)
    paired = bool(row["paired"])
    n = int(row["n_pairs"]) if paired else len(tb)
    key = (row["base"], row["metric"], paired, n, n_new, m)
    if key not in cache:
        times, reached = tb["time"].to_numpy(dtype=float), tb["reached"].to_numpy(dtype=bool)
        if paired:
            value = stats.min_detectable_speedup_sign(times, reached, n, m, alpha=alpha,
                                                      power=MDE_POWER, seed=seed)
            method = f"simulated {stats.SIGN} ({n} pairs)"
        elif n >= 2 and n_new >= 1:
            value = stats.min_detectable_speedup_normal(
                float(np.std(np.log(times), ddof=1)), n, m, n_other=n_new, alpha=alpha,
                power=MDE_POWER)
            method = f"normal approximation, log steps ({n} vs {n_new} runs)"
        else:
            value, method = None, "n/a: fewer than 2 baseline runs"
        cache[key] = {"mde_speedup": value, "mde_method": method, "mde_power": MDE_POWER,
                      "mde_level": alpha / m, "mde_n": n}
    return dict(cache[key])


def power_table(rows: list[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One record per (family, metric, baseline, seeds, Holm family) of the convergence
    comparisons: the minimum detectable speedup there (:func:`detectable`)."""
    out: dict[tuple[Any, ...], dict[str, Any]] = {}
    for r in rows:
        key = (r["family"], r["metric"], r["base"], r["mde_n"], r.get("holm_family"),
               r.get("holm_family_size"), r["mde_method"])
        if key not in out:
            out[key] = {k: r.get(k) for k in (
                "family", "metric", "base", "holm_scope", "holm_family", "holm_family_size",
                "paired", "mde_n", "mde_level", "mde_power", "mde_speedup", "mde_method")}
    return list(out.values())
