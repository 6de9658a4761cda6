"""The report's ``training`` section: convergence, final performance and learning-curve area per
group (``summary``: under the trailing-100 metric; :mod:`analysis.measures`), ``convergence``:
per group and convergence metric (trailing-100, trailing-10, eval;
:mod:`symreward.convergence`) with the metric's floor, the reward-scale controls
(:mod:`analysis.controls`) and, with ``--stats``, the comparisons per family, metric and pair
(:mod:`analysis.training_comparisons`) with ``convergence_power`` listing the smallest speedup
each could detect, and ``primary``: the comparisons the experiment registered, as one family
(:mod:`analysis.primary`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from symreward import convergence as conv

from . import comparisons, controls
from .grouping import family_of, group_envs, is_baseline, warn_mixed_envs
from .measures import (complete_metrics, convergence_times, group_summaries, metric_summary,
                       training_measures)
from .primary import primary_comparisons
from .training_comparisons import convergence_comparisons, measure_comparisons, power_table

if TYPE_CHECKING:
    from .load import Store

__all__ = ["training_section", "reward_scale_families"]


def training_section(
    store: Store, *, with_stats: bool, n_resamples: int, seed: int, alpha: float,
    holm_family: str = comparisons.DEFAULT_HOLM_FAMILY,
    warn: Callable[[str], None] = lambda _msg: None,
) -> dict[str, Any]:
    """The ``training`` section (see the module docstring); every list empty where the store
    holds no trainings."""
    tr = store.trainings
    empty = {"summary": [], "convergence": [], "comparisons": [], "convergence_comparisons": [],
             "metrics": dict(conv.METRICS), "reward_scale": [], "convergence_power": [],
             "primary": []}
    if tr.empty:
        return empty
    m = training_measures(tr)
    env_of = group_envs(tr)
    warn_mixed_envs(env_of, "training", warn)
    summary = group_summaries(store, m, env_of, with_stats=with_stats, n_resamples=n_resamples,
                              seed=seed, warn=warn)
    times = complete_metrics(convergence_times(store), m["group"].value_counts().to_dict(), warn)
    per_metric = metric_summary(times, warn)
    out = {**empty, "summary": summary, "convergence": per_metric,
           "reward_scale": controls.reward_scale_by_metric(
               times, family_of=family_of, is_baseline=is_baseline, alpha=alpha,
               declared=comparisons.declared_pairing(store))}
    if not with_stats:
        return out
    groups = list(dict.fromkeys(m["group"]))
    declared = comparisons.declared_pairing(store)
    rows = measure_comparisons(m, groups, alpha=alpha, holm_family=holm_family,
                               declared=declared, env_of=env_of, warn=warn)
    floors = {(r["group"], r["metric"]): r["floor"] for r in per_metric}
    out["comparisons"] = rows
    out["convergence_comparisons"] = convergence_comparisons(
        times, groups, floors, n_resamples=n_resamples, seed=seed, alpha=alpha,
        holm_family=holm_family, declared=declared, warn=warn, env_of=env_of)
    out["convergence_power"] = power_table(out["convergence_comparisons"])
    out["primary"] = primary_comparisons(times, groups, floors, n_resamples=n_resamples,
                                         seed=seed, declared=declared)
    for name, section in (("training", rows),
                          ("convergence", out["convergence_comparisons"])):
        note = comparisons.paired_note(section, name, logrank_beside=name == "convergence")
        if note:
            warn(note)
    return out


def reward_scale_families(rows: list[dict[str, Any]], holm_family: str,
                          warn: Callable[[str], None]) -> None:
    """State the Holm family of the reward-scale controls' p-values and their tests
    (:mod:`analysis.controls` corrects its two tests per arm over each family of groups and
    metric: the paired sign test where the groups share their seeds, else log-rank)."""
    sizes: dict[tuple[str, str], int] = {}
    for r in rows:
        sizes[(r["family"], r["metric"])] = sizes.get((r["family"], r["metric"]), 0) + 2
    for r in rows:
        used = list(dict.fromkeys((r["test_baseline"], r["test_control"])))
        reasons = list(dict.fromkeys((r["test_reason_baseline"], r["test_reason_control"])))
        r.update(holm_scope="family", holm_family=r["family"],
                 holm_family_size=sizes[(r["family"], r["metric"])], test=" / ".join(used),
                 test_reason=(reasons[0] if len(reasons) == 1 else
                              f"vs none: {reasons[0]}; vs constant: {reasons[1]}"),
                 paired=bool(r["paired_baseline"] and r["paired_control"]))
    if rows:
        other = "" if holm_family == "family" else f" (not per --holm-family {holm_family})"
        unpaired = sum(1 for r in rows if not (r["paired_baseline"] and r["paired_control"]))
        note = (f"; {unpaired} of {len(rows)} use the log-rank test, which treats the arms as "
                f"independent" if unpaired else "")
        warn(f"reward-scale controls: their p-values (the paired sign test where the groups "
             f"share their seeds, else log-rank) are Holm-corrected per family of groups and "
             f"metric{other}{note}")
