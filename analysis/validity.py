"""Fitness validity (experiment V): does a tree's fitness rank trees as their final trainings do?

Experiment V (:mod:`symreward.experiments.validity`) stores, per algorithm, candidates' fitness
under several settings (fitness groups: schedule ``final`` or ``compressed`` x a fitness budget)
and one ``train`` run per candidate over the final budget and several seeds, whose config's
``validity`` entry names the candidate (its canonical key), the fitness groups and the unshaped
reference group. Here, per algorithm, setting and final measure:

* Final measures of a candidate, each oriented so that **higher is better**:

  - ``trailing-100``, ``trailing-10``, ``eval``: minus the Kaplan-Meier median over the
    candidate's seeds of the steps to threshold under that convergence metric
    (:mod:`symreward.convergence`), right-censored at the budget. A median that is not reached
    (half or more of the seeds never got there) ranks below every reached one, all such
    candidates tied.
  - ``auc``: the mean over the seeds of the normalised area under the trailing-100 learning
    curve (:func:`analysis.curves.normalized_auc`: the curve's mean over an even grid of the
    training, as a fraction of 500; 1 = a perfect agent from the first step).

* Scores of a candidate in a setting: its ``fitness`` (the total the search ranks by) and its
  ``performance`` component (the learning curve alone, before the domain and constant
  penalties, which a setting does not change).
* Spearman's rank correlation rho between a score and the measure (``scipy.stats.
  spearmanr``) with a paired percentile bootstrap 95% CI over the candidates
  (``scipy.stats.bootstrap``, ``paired=True``, a fixed seed). rho > 0: a higher fitness goes
  with a better final training; rho = 1: the fitness orders the candidates exactly as the final
  training does. With fewer than 3 candidates, or a constant fitness or measure, rho is
  undefined: ``n/a`` with a warning.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as st

from . import stats
from .errors import AnalysisError
from .measures import convergence_times, training_measures

__all__ = ["MEASURES", "SCORES", "MIN_CANDIDATES", "spearman_ci", "has_validity", "empty_section",
           "validity_section", "validity_table", "report_section"]

#: Final measures, name -> what it is (higher is better for each; see the module docstring).
MEASURES: Mapping[str, str] = {
    "trailing-100": "minus the KM median of steps to threshold (trailing-100)",
    "trailing-10": "minus the KM median of steps to threshold (trailing-10)",
    "eval": "minus the KM median of steps to threshold (eval)",
    "auc": "mean normalised area under the trailing-100 learning curve",
}
#: What is correlated with the final measures: the fitness, and its learning-curve component.
SCORES: tuple[str, ...] = ("fitness", "performance")
#: Fewest candidates a rank correlation is computed for.
MIN_CANDIDATES = 3



def empty_section() -> dict[str, Any]:
    """The section of a store without experiment V."""
    return {"measures": dict(MEASURES), "rows": [], "table": [], "viable_rows": [],
            "viable_table": [], "points": [], "baselines": []}


# ------------------------------------------------------------------------------- statistics
def _rank_correlation(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """Spearman's rho along ``axis`` (Pearson's r of the ranks, ties averaged), vectorised for
    the bootstrap; NaN where a resample is constant."""
    rx, ry = st.rankdata(x, axis=axis), st.rankdata(y, axis=axis)
    return st.pearsonr(rx, ry, axis=axis).statistic


def spearman_ci(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray, *,
                n_resamples: int = 2000, confidence: float = 0.95,
                seed: int = 0) -> dict[str, Any]:
    """Spearman's rank correlation of paired samples with a bootstrap CI.

    Args:
        x, y: (n,) finite values, pair i = (x[i], y[i]).
        n_resamples, confidence, seed: the paired percentile bootstrap (pairs resampled
            together); ``n_resamples = 0``: no CI.
    Returns:
        ``n``, ``rho``, ``p`` (spearmanr's two-sided p-value), ``ci_low``, ``ci_high``,
        ``degenerate_resamples`` (resamples whose x or y was constant, left out of the CI) and
        ``reason``: None, or why rho is undefined (then rho, p and the CI are None).
    """
    xa, ya = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    if xa.shape != ya.shape:
        raise ValueError("x and y must have the same length")
    if not (np.isfinite(xa).all() and np.isfinite(ya).all()):
        raise ValueError("x and y must be finite")
    out: dict[str, Any] = {"n": int(xa.size), "rho": None, "p": None, "ci_low": None,
                           "ci_high": None, "degenerate_resamples": 0, "reason": None}
    if xa.size < MIN_CANDIDATES:
        out["reason"] = f"{xa.size} candidates, fewer than {MIN_CANDIDATES}"
    elif np.all(xa == xa[0]) or np.all(ya == ya[0]):
        out["reason"] = "constant " + ("fitness" if np.all(xa == xa[0]) else "final measure")
    if out["reason"]:
        return out
    result = st.spearmanr(xa, ya)
    out["rho"], out["p"] = float(result.statistic), float(result.pvalue)
    if n_resamples < 1:
        return out
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        boot = st.bootstrap((xa, ya), _rank_correlation, paired=True, vectorized=True,
                            method="percentile", n_resamples=n_resamples,
                            confidence_level=confidence, rng=np.random.default_rng(seed))
    dist = np.asarray(boot.bootstrap_distribution, dtype=float)
    ok = np.isfinite(dist)
    out["degenerate_resamples"] = int((~ok).sum())
    low, high = float(boot.confidence_interval.low), float(boot.confidence_interval.high)
    if not (math.isfinite(low) and math.isfinite(high)) and ok.any():
        # scipy's percentile is NaN once a resample is constant; the CI of the others
        tail = 50.0 * (1.0 - confidence)
        low, high = (float(v) for v in np.percentile(dist[ok], [tail, 100.0 - tail]))
    out["ci_low"] = low if math.isfinite(low) else None
    out["ci_high"] = high if math.isfinite(high) else None
    return out


# ---------------------------------------------------------------------------- reading the store
def _validity_entry(config: Any) -> Mapping[str, Any] | None:
    entry = config.get("validity") if isinstance(config, Mapping) else None
    return entry if isinstance(entry, Mapping) else None


def has_validity(store: Any) -> bool:
    """Whether the store holds final trainings of experiment V."""
    if "config" not in store.runs.columns:
        return False
    return any("candidate" in (_validity_entry(c) or {}) for c in store.runs["config"])


def _bad(run_id: int, what: str) -> AnalysisError:
    return AnalysisError(f"run {run_id}: its config_json 'validity' entry {what}")


def _candidate_runs(store: Any) -> pd.DataFrame:
    """One row per V final-training run: run_id, group, algo, candidate index, key, expr, the
    fitness groups and the baseline group, each checked (a store is data from outside).

    Raises:
        AnalysisError: a malformed ``validity`` entry, naming the run and the field.
    """
    rows = []
    for _, r in store.runs.iterrows():
        entry = _validity_entry(r["config"])
        if r["kind"] != "train" or entry is None or "candidate" not in entry:
            continue
        run_id, cand = int(r["run_id"]), entry["candidate"]
        if not (isinstance(cand, Mapping) and isinstance(cand.get("canonical_key"), str)
                and isinstance(cand.get("expr"), str) and type(cand.get("index")) is int):
            raise _bad(run_id, "has no candidate with an int index, an expr and a canonical_key")
        groups = entry.get("fitness_groups")
        if not (isinstance(groups, list) and groups and all(isinstance(g, str) for g in groups)):
            raise _bad(run_id, "has no fitness_groups list of group labels")
        baseline = entry.get("baseline_group")
        if baseline is not None and not isinstance(baseline, str):
            raise _bad(run_id, "has a baseline_group that is not a group label")
        rows.append({"run_id": run_id, "group": str(r["group_label"]), "algo": str(r["algo"]),
                     "index": cand["index"], "key": cand["canonical_key"], "expr": cand["expr"],
                     "fitness_groups": tuple(groups), "baseline": baseline})
    return pd.DataFrame(rows, columns=["run_id", "group", "algo", "index", "key", "expr",
                                       "fitness_groups", "baseline"])


def _setting_of(store: Any, group: str) -> dict[str, Any]:
    """Schedule and fitness-run steps of a fitness group, from its first run's stored config
    (read with the meaning of its time); the label where the config cannot say."""
    from symreward.config import ConfigError, from_dict, with_legacy_values

    runs = store.runs[store.runs["group_label"] == group]
    out = {"group": group, "setting": group.rsplit("/", 1)[-1], "schedule": None, "steps": None}
    if runs.empty:
        return out
    try:
        cfg = from_dict(with_legacy_values(runs.iloc[0]["config"]), stored=True)
    except (ConfigError, TypeError, ValueError):
        return out
    steps = cfg.training.total_timesteps
    f = cfg.fitness
    label = (f"{f.schedule}, {steps:,} steps" + (f", {f.seeds} seeds" if f.seeds > 1 else "")
             + (", relative" if f.relative else ""))
    return {**out, "schedule": f.schedule, "steps": steps, "setting": label}


def _scores_by_key(store: Any, group: str) -> dict[str, dict[str, float | None]]:
    """canonical key -> its first evaluation's scores in ``group`` (SCORES; ``performance``
    None where the evaluation has no such component)."""
    ev = store.evaluations
    part = ev[ev["group_label"] == group].sort_values("eval_id").drop_duplicates("canonical_key")
    return {str(k): {"fitness": float(f), "performance": c.get("performance")}
            for k, f, c in zip(part["canonical_key"], part["fitness"], part["components"])}


# ----------------------------------------------------------------------------- final measures
def _median_of(part: pd.DataFrame) -> tuple[float, bool]:
    """(KM median of steps to threshold, censored): censored where the median is not reached."""
    median = stats.km_median(part["time"].to_numpy(dtype=float), part["reached"].to_numpy(bool))
    return median, math.isinf(median)


def _final_measures(runs: pd.DataFrame, trainings: pd.DataFrame, times: pd.DataFrame,
                    auc: pd.DataFrame) -> dict[int, dict[str, Any]]:
    """run_id -> per measure: value (higher is better; see MEASURES), km_median / censored for
    the step metrics, and the budget. A metric some of the run's trainings lack is left out."""
    run_of = dict(zip(trainings["training_id"].astype(int), trainings["run_id"].astype(int)))
    times = times.assign(run_id=times["training_id"].map(run_of))
    auc = auc.assign(run_id=auc["training_id"].map(run_of))
    out: dict[int, dict[str, Any]] = {}
    for run_id in runs:
        n = int((trainings["run_id"] == run_id).sum())
        mine = times[times["run_id"] == run_id]
        entry: dict[str, Any] = {"n_seeds": n}
        for metric in ("trailing-100", "trailing-10", "eval"):
            part = mine[mine["metric"] == metric]
            if n == 0 or len(part) != n:
                continue
            median, censored = _median_of(part)
            budget = float(part["budget"].max())
            entry[metric] = {"km_median": None if censored else median, "censored": censored,
                             "budget": budget,
                             # not reached: below every reached median (all such tied)
                             "value": -(2.0 * budget + 1.0) if censored else -median}
        values = auc.loc[auc["run_id"] == run_id, "auc"].to_numpy(dtype=float)
        if n and values.size == n:
            entry["auc"] = {"value": float(values.mean())}
        out[run_id] = entry
    return out


def _baseline(group: str, trainings: pd.DataFrame, times: pd.DataFrame) -> dict[str, Any]:
    """KM median per metric of the unshaped reference group (None where not reached)."""
    ids = set(trainings.loc[trainings["group_label"] == group, "training_id"].astype(int))
    mine = times[times["training_id"].isin(ids)]
    out: dict[str, Any] = {"group": group, "n": len(ids)}
    for metric in ("trailing-100", "trailing-10", "eval"):
        part = mine[mine["metric"] == metric]
        if len(ids) and len(part) == len(ids):
            median, censored = _median_of(part)
            out[metric] = None if censored else median
            out[f"{metric}_censored"] = censored
    return out


# --------------------------------------------------------------------------------- the section
def validity_section(store: Any, *, times: pd.DataFrame, auc: pd.DataFrame,
                     n_resamples: int = 2000, seed: int = 0,
                     warn: Callable[[str], None] = lambda _msg: None) -> dict[str, Any]:
    """The report's ``validity`` section.

    Args:
        store: an :class:`analysis.load.Store`.
        times: :func:`analysis.measures.convergence_times` of the store (per training and
            metric).
        auc: :func:`analysis.measures.training_measures` of its trainings (column ``auc``).
        n_resamples, seed: the bootstrap of the CIs (0: none).
        warn: gets one line per correlation that is n/a, and per candidate left out.
    Returns:
        ``rows`` (one per algo, setting, score and measure: rho, CI, p, n), ``table`` (one
        per algo, setting and score, the measures as text), ``points`` (per algo, setting and
        candidate: the scores and the final measures, for the scatter figure), ``baselines``
        (the unshaped reference's KM medians per algo) and ``measures``.
    """
    cands = _candidate_runs(store)
    if cands.empty:
        return empty_section()
    finals = _final_measures(list(cands["run_id"]), store.trainings, times, auc)
    rows, viable, points, baselines = [], [], [], []
    for algo, mine in cands.groupby("algo", sort=False):
        baseline = next((b for b in mine["baseline"] if b), None)
        if baseline is not None:
            baselines.append({"algo": str(algo), **_baseline(baseline, store.trainings, times)})
        groups = list(dict.fromkeys(g for gs in mine["fitness_groups"] for g in gs))
        for group in groups:
            setting = _setting_of(store, group)
            pts = _points(str(algo), setting, mine, _scores_by_key(store, group), finals, warn)
            points += pts
            rows += _correlations(str(algo), setting, pts, n_resamples=n_resamples, seed=seed,
                                  warn=warn)
            viable += _correlations(str(algo), setting, pts, n_resamples=n_resamples,
                                    seed=seed, warn=warn, viable=True)
    return {"measures": dict(MEASURES), "rows": rows, "table": validity_table(rows),
            "viable_rows": viable, "viable_table": validity_table(viable, with_n=True),
            "points": points, "baselines": baselines}


def report_section(store: Any, *, n_resamples: int, seed: int,
                   warn: Callable[[str], None]) -> dict[str, Any]:
    """:func:`validity_section` of a store (an :class:`analysis.load.Store`) over its
    convergence times and training measures (:mod:`analysis.measures`); the empty section
    where the store holds no V final trainings."""
    if not has_validity(store):
        return empty_section()
    return validity_section(store, times=convergence_times(store),
                            auc=training_measures(store.trainings),
                            n_resamples=n_resamples, seed=seed, warn=warn)


def _points(algo: str, setting: Mapping[str, Any], cands: pd.DataFrame,
            scores: Mapping[str, Mapping[str, float | None]],
            finals: Mapping[int, Mapping[str, Any]],
            warn: Callable[[str], None]) -> list[dict[str, Any]]:
    """One point per candidate that has a fitness in this setting."""
    out = []
    for _, c in cands.sort_values("index").iterrows():
        if c["key"] not in scores:
            warn(f"validity: {algo} {setting['group']}: candidate {c['index']} ({c['expr']}) "
                 "has no fitness there; left out")
            continue
        final = finals[int(c["run_id"])]
        point = {"algo": algo, "group": setting["group"], "setting": setting["setting"],
                 "candidate": int(c["index"]), "expr": c["expr"], "run_id": int(c["run_id"]),
                 **scores[c["key"]], "n_seeds": final["n_seeds"]}
        for measure in MEASURES:
            m = final.get(measure)
            point[f"{measure}_value"] = None if m is None else m["value"]
            if m is not None and "censored" in m:
                point[f"{measure}_km_median"] = m["km_median"]
                point[f"{measure}_censored"] = m["censored"]
                point[f"{measure}_budget"] = m["budget"]
        out.append(point)
    return out


def _reached(point: Mapping[str, Any], measure: str) -> bool:
    """Whether the candidate's final training reached the threshold under ``measure`` (its KM
    median was reached; for ``auc``, under trailing-100)."""
    metric = "trailing-100" if measure == "auc" else measure
    return point.get(f"{metric}_censored") is False


def _correlations(algo: str, setting: Mapping[str, Any], points: Sequence[Mapping[str, Any]], *,
                  n_resamples: int, seed: int, warn: Callable[[str], None],
                  viable: bool = False) -> list[dict[str, Any]]:
    """One row per score and final measure: Spearman's rho of the score against the measure,
    with its CI; with ``viable``, over the candidates whose final training reached the
    threshold under that measure only (:func:`_reached`): the trees a search has to tell
    apart, where separating the catastrophic ones from the rest says nothing."""
    rows = []
    for score in SCORES:
        for measure in MEASURES:
            usable = [p for p in points if p.get(f"{measure}_value") is not None
                      and p.get(score) is not None and (not viable or _reached(p, measure))]
            x = [p[score] for p in usable]
            y = [p[f"{measure}_value"] for p in usable]
            result = spearman_ci(x, y, n_resamples=n_resamples, seed=seed)
            if result["reason"] and not viable:
                warn(f"validity: {algo} {setting['setting']}: {score} vs {measure}: rho is n/a "
                     f"({result['reason']})")
            censored = sum(bool(p.get(f"{measure}_censored")) for p in usable)
            rows.append({"algo": algo, "group": setting["group"], "setting": setting["setting"],
                         "schedule": setting["schedule"], "fitness_steps": setting["steps"],
                         "score": score, "measure": measure, "n_censored": censored,
                         "trees": "viable" if viable else "all", **result})
    return rows


def _rho_text(row: Mapping[str, Any]) -> str:
    if row["rho"] is None:
        return "n/a"
    ci = ("" if row["ci_low"] is None or row["ci_high"] is None
          else f" [{row['ci_low']:.2f}, {row['ci_high']:.2f}]")
    return f"{row['rho']:.2f}{ci}"


def validity_table(rows: Sequence[Mapping[str, Any]], *,
                   with_n: bool = False) -> list[dict[str, Any]]:
    """One record per (algo, setting, score): n and ``rho [CI]`` per measure (``n/a`` where
    undefined); ``with_n``: each measure's own n beside it (the viable subsets differ per
    measure), ``rho [CI] (n=N)``."""
    out: dict[tuple[str, str, str], dict[str, Any]] = {}
    for r in rows:
        rec = out.setdefault((r["algo"], r["group"], r["score"]), {
            "algo": r["algo"], "setting": r["setting"], "score": r["score"], "n": r["n"]})
        rec["n"] = max(rec["n"], r["n"])
        rec[r["measure"]] = _rho_text(r) + (f" (n={r['n']})" if with_n else "")
    return list(out.values())
