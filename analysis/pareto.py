"""The complexity / fitness Pareto front of each run (as PySR shows its hall of fame): for each
tree size, the best fitness any tree of at most that size reached, listed where it improves on
every smaller size, so the table reads "what one more node buys".

A point (size s, fitness f) is on a run's front when no evaluated tree of that run is at most
as large and at least as fit with one of the two strictly better; among trees of one size the
fittest (ties: the earliest evaluation) represents it.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

__all__ = ["pareto_fronts", "pareto_section"]


def pareto_fronts(evaluations: pd.DataFrame) -> list[dict[str, Any]]:
    """One record per front point of each run, runs in id order, sizes increasing: ``run_id``,
    ``group_label``, ``env`` (where the column exists), ``size``, ``fitness``, ``expr``,
    ``eval_id``, ``generation``."""
    if evaluations.empty:
        return []
    out: list[dict[str, Any]] = []
    ordered = evaluations.sort_values(["run_id", "size", "fitness", "eval_id"],
                                      ascending=[True, True, False, True], kind="stable")
    for run_id, part in ordered.groupby("run_id", sort=True):
        best_so_far = float("-inf")
        for _, row in part.drop_duplicates("size", keep="first").iterrows():
            fitness = float(row["fitness"])
            if fitness <= best_so_far:
                continue
            best_so_far = fitness
            record = {"run_id": int(run_id), "group_label": str(row["group_label"]),
                      "size": int(row["size"]), "fitness": fitness, "expr": str(row["expr"]),
                      "eval_id": int(row["eval_id"]), "generation": int(row["generation"])}
            if "env_spec" in part.columns:
                record["env"] = str(row["env_spec"])
            out.append(record)
    return out


def pareto_section(evaluations: pd.DataFrame) -> list[dict[str, Any]]:
    """:func:`pareto_fronts` with each tree's infix form (``expression``; the raw text where it
    does not parse)."""
    from .errors import AnalysisError
    from .expressions import parse_stored
    from symreward.expr import to_infix

    rows = pareto_fronts(evaluations)
    for r in rows:
        try:
            r["expression"] = to_infix(parse_stored(r["expr"], r.get("env")))
        except AnalysisError:
            r["expression"] = r["expr"]
    return rows
