"""What selection saw against what the picks are worth: per run, the fitness the search
selected its picks at beside their fitness re-scored on held-out seeds (the winner's curse),
and the unshaped baseline that paired scores are measured against.

Reads :attr:`analysis.load.Store.controls`: operator ``rescore`` rows (a pick re-trained on
seeds the search never used; ``parents`` = the pick's search row) and ``baseline`` rows (no
shaping, trained on a generation's common seeds). A search without ``search.rescore_top`` has
no re-scores and this section is empty; one without ``fitness.relative`` has no baselines.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from .load import Store
from symreward.store import BASELINE, RESCORE

__all__ = ["selection_section", "rescored_picks"]


def rescored_picks(store: Store) -> pd.DataFrame:
    """One row per re-scored pick: ``run_id``, ``group``, ``expr``, ``selected`` (the fitness
    the search stored for it), ``rescored`` (its fitness on the held-out seeds), ``gap``
    (selected - rescored: the winner's curse), ``seeds`` (held-out seeds) and ``is_pick``
    (the run's best re-scored tree, the run's pick)."""
    controls, evals = store.controls, store.evaluations
    columns = ["run_id", "group", "expr", "selected", "rescored", "gap", "seeds", "is_pick"]
    if controls.empty or not (controls["operator"] == RESCORE).any():
        return pd.DataFrame(columns=columns)
    fitness_of = pd.Series(evals["fitness"].to_numpy(), index=evals["eval_id"].to_numpy())
    rows = []
    for _, r in controls[controls["operator"] == RESCORE].iterrows():
        pick = int(r["parents"][0])
        selected = float(fitness_of.get(pick, np.nan))
        rows.append({"run_id": int(r["run_id"]), "group": str(r["group_label"]),
                     "expr": str(r["expr"]), "selected": selected,
                     "rescored": float(r["fitness"]), "gap": selected - float(r["fitness"]),
                     "seeds": int(r["components"].get("seeds", 1))})
    out = pd.DataFrame(rows, columns=columns[:-1])
    best = out.groupby("run_id")["rescored"].transform("max")
    out["is_pick"] = out["rescored"] == best
    out.loc[out.duplicated(["run_id", "is_pick"]) & out["is_pick"], "is_pick"] = False
    return out


def _baselines(store: Store) -> list[dict[str, Any]]:
    """Per run, the unshaped baseline's mean performance over its generations' common seeds
    (what every relative score there is measured against), and on the held-out seeds of its
    re-scoring (None where it was not re-scored)."""
    controls = store.controls
    if controls.empty:
        return []
    rows = []
    rescore_gen = controls[controls["operator"] == RESCORE].groupby("run_id")["generation"].max()
    for run_id, frame in controls[controls["operator"] == BASELINE].groupby("run_id", sort=True):
        perf = np.array([float(c.get("performance", np.nan)) for c in frame["components"]])
        held = (frame["generation"] == rescore_gen.get(run_id, -1)).to_numpy(dtype=bool)
        rows.append({"run_id": int(run_id), "group": str(frame["group_label"].iloc[0]),
                     "generations": int((~held).sum()),
                     "baseline_performance_mean": (float(perf[~held].mean()) if (~held).any()
                                                   else None),
                     "held_out_baseline_performance": (float(perf[held][0]) if held.any()
                                                       else None)})
    return rows


def selection_section(store: Store) -> dict[str, Any]:
    """``picks``: :func:`rescored_picks` as records; ``by_group``: per group, the runs, the
    mean selected and re-scored fitness of the runs' picks and the mean gap (the winner's curse
    of the method); ``baselines``: per run, the baseline's mean performance (search generations,
    held-out seeds)."""
    picks = rescored_picks(store)
    by_group = []
    chosen = picks[picks["is_pick"].astype(bool)] if len(picks) else picks
    for group, frame in chosen.groupby("group", sort=True):
        by_group.append({"group": str(group), "runs": int(len(frame)),
                         "selected_mean": float(frame["selected"].mean()),
                         "rescored_mean": float(frame["rescored"].mean()),
                         "gap_mean": float(frame["gap"].mean())})
    return {"picks": picks.to_dict("records"), "by_group": by_group,
            "baselines": _baselines(store)}
