"""The unshaped baseline beside the results: per run, what no shaping scored on the same seeds
and the run's best tree's gain over it, and where the no-shaping tree itself ranks.

* Paired: a search with ``fitness.relative = true`` stores with every candidate its
  ``absolute`` and ``relative`` scores, so the baseline on exactly that candidate's seeds is
  ``absolute - relative`` (:func:`symreward.baselines.paired_baseline`); the baseline's own
  rows (operator ``baseline``) are :attr:`analysis.load.Store.controls`.
* Unpaired (the default one-seed search): no baseline was trained on the same seeds; the
  section says so and how to get one (:data:`symreward.baselines.NO_BASELINE`), rather than
  inventing a number.
* The no-shaping tree: the constant 0 and every tree with its canonical key (``sub(x, x)``,
  ``mul(v, 0)``, ...), where the search evaluated it, with its rank among the distinct trees
  of its environment.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from .envs import DEFAULT_ENV
from .load import Store
from symreward.baselines import NO_BASELINE, paired_baseline, verdict
from symreward.store import BASELINE

__all__ = ["zero_keys", "no_shaping_ranks", "baseline_section"]


def _division_of(config: Any) -> str:
    search = config.get("search") if isinstance(config, dict) else None
    value = search.get("division") if isinstance(search, dict) else None
    return value if isinstance(value, str) else "signed"


def zero_keys(store: Store) -> set[str]:
    """The canonical keys the no-shaping tree (the constant 0) has in this store's runs: one
    per (environment, primitive set) the runs use, plus the key of any stored row whose tree
    is the literal 0 (whatever key version wrote it)."""
    from symreward.canonical import key_from_values, probe_states

    keys: set[str] = set()
    runs = store.runs
    pairs = set()
    for env, config in zip(runs.get("env_spec", pd.Series(dtype=object)),
                           runs.get("config", pd.Series(dtype=object))):
        pairs.add((str(env), _division_of(config)))
    for env, division in pairs:
        try:
            which = None if env == DEFAULT_ENV else env
            n = len(probe_states(env=which))
            keys.add(key_from_values(np.zeros(n), division=division, env=which))
        except (ValueError, KeyError):
            continue
    for frame in (store.evaluations, store.controls):
        if len(frame):
            literal = frame["expr"].astype(str).str.strip().isin(["0", "0.0"])
            keys.update(map(str, frame.loc[literal, "canonical_key"]))
    return keys


def no_shaping_ranks(evaluations: pd.DataFrame, keys: set[str]) -> list[dict[str, Any]]:
    """Per environment where a search evaluated the no-shaping tree (``keys``:
    :func:`zero_keys`): its best row's fitness, its ``rank`` among the distinct trees (canonical
    keys) of that environment by best fitness (1 = best), how many there are (``of``) and how
    many distinct trees scored higher (``above``)."""
    if evaluations.empty or not keys:
        return []
    out = []
    envs = (evaluations["env_spec"] if "env_spec" in evaluations.columns
            else pd.Series(DEFAULT_ENV, index=evaluations.index))
    for env in dict.fromkeys(map(str, envs)):
        part = evaluations[envs.astype(str) == env]
        zero = part[part["canonical_key"].isin(keys)]
        if zero.empty:
            continue
        best_of_key = part.groupby("canonical_key")["fitness"].max()
        row = zero.sort_values(["fitness", "eval_id"], ascending=[False, True]).iloc[0]
        above = int((best_of_key > float(row["fitness"])).sum())
        record = {"env": env, "rank": above + 1, "of": int(len(best_of_key)), "above": above,
                  "fitness": float(row["fitness"]), "expr": str(row["expr"]),
                  "eval_id": int(row["eval_id"]), "run_id": int(row["run_id"]),
                  "group_label": str(row["group_label"]), "generation": int(row["generation"]),
                  "n_evaluations": int(len(zero))}
        performance = row["components"].get("performance")
        if isinstance(performance, (int, float)) and not isinstance(performance, bool):
            record["performance"] = float(performance)
        paired = paired_baseline(row["components"])
        if paired is not None:
            record["gain"] = paired["gain"]
        out.append(record)
    return out


def _per_run(store: Store) -> list[dict[str, Any]]:
    """Per search run scored against a baseline: its best row (by fitness) and the baseline on
    that row's seeds, the gain and the verdict."""
    ev = store.evaluations
    if ev.empty:
        return []
    kinds = dict(zip(store.runs["run_id"].astype(int), store.runs["kind"].astype(str)))
    rows = []
    for run_id, part in ev.groupby("run_id", sort=True):
        best = part.sort_values(["fitness", "eval_id"], ascending=[False, True]).iloc[0]
        info = paired_baseline(best["components"])
        if info is None:
            continue
        rows.append({"run_id": int(run_id), "group": str(best["group_label"]),
                     "kind": kinds.get(int(run_id), ""), "expr": str(best["expr"]),
                     "generation": int(best["generation"]), "fitness": float(best["fitness"]),
                     **info, "verdict": verdict(info)})
    return rows


def baseline_section(store: Store) -> dict[str, Any]:
    """``runs``: :func:`_per_run`; ``no_shaping``: :func:`no_shaping_ranks`; ``trained``:
    whether the store holds baseline rows (operator ``baseline``); ``note``: where some search
    run has no baseline on the same seeds, what that means and how to get one (None where
    every run has one, or the store holds no search)."""
    runs = _per_run(store)
    ev = store.evaluations
    n_search = int(ev["run_id"].nunique()) if len(ev) else 0
    controls = store.controls
    trained = bool(len(controls)) and bool((controls["operator"] == BASELINE).any())
    note = None
    if n_search and len(runs) < n_search:
        missing = n_search - len(runs)
        note = (NO_BASELINE if not runs else
                f"{missing} of {n_search} search runs: {NO_BASELINE}")  # n_search >= 2 here
    beaten = [r for r in runs if not r["beats"]]
    if beaten:
        text = (f"in {len(beaten)} of {len(runs)} run{'s' if len(runs) != 1 else ''} scored "
                f"against it the best tree does not "
                f"beat the unshaped baseline on the same seeds (run{'s' if len(beaten) != 1 else ''} "
                f"{', '.join(str(r['run_id']) for r in beaten)})")
        note = text if note is None else f"{note}; {text}"
    return {"runs": runs, "no_shaping": no_shaping_ranks(ev, zero_keys(store)),
            "trained": trained, "note": note}
