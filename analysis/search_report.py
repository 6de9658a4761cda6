"""The report's sections about the store and what its searches found (the first half of
:func:`analysis.report.build_report`'s dict):

- ``store``: path, schema version, counts, runs still being written;
- ``runs`` and ``groups``: one record per run / group label;
- ``best_expressions`` and ``clusters`` (:mod:`analysis.best`);
- ``baseline``: the unshaped baseline beside each search run and the no-shaping tree's rank
  (:mod:`analysis.baselines`); ``pareto``: each run's size / fitness Pareto front
  (:mod:`analysis.pareto`);
- ``diversity``: one record per (run, generation); ``diversity_by_group``: the mean over the
  runs of each group per generation (:mod:`analysis.diversity`).

A section that cannot be computed (an :class:`analysis.errors.AnalysisError`) is left empty
with a warning.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import pandas as pd

from . import baselines, diversity, pareto
from .best import (best_per_env, best_records, clusters_section, describe_all, env_of_exprs,
                   name_clusters, records)
from .errors import guarded
from .grouping import groups_section

if TYPE_CHECKING:
    from .load import Store

__all__ = ["search_sections", "runs_section", "diversity_section"]


def runs_section(store: Store) -> list[dict[str, Any]]:
    """One record per run: id, kind, group, algorithm, environment, seed, status, counts of
    its evaluations, generations and trainings, its best fitness and the commit that wrote it."""
    ev, tr, gen = store.evaluations, store.trainings, store.generations
    out = []
    for _, r in store.runs.iterrows():
        run_id = int(r["run_id"])
        mine = ev[ev["run_id"] == run_id]
        out.append({
            "run_id": run_id, "kind": str(r["kind"]), "group": str(r["group_label"]),
            "algo": str(r["algo"]), "env": str(r["env"]), "seed": int(r["seed"]),
            "status": str(r["status"]), "n_evaluations": int(len(mine)),
            "n_generations": int((gen["run_id"] == run_id).sum()),
            "best_fitness": float(mine["fitness"].max()) if len(mine) else math.nan,
            "n_trainings": int((tr["run_id"] == run_id).sum()),
            # the commit that wrote the run: what every number exported from it comes from
            "git_sha": None if pd.isna(r.get("git_sha")) else str(r.get("git_sha")),
        })
    return out


def diversity_section(
    store: Store, *, semantic: bool, progress: Callable[[int, int], None] | None
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Per (run, generation) the diversity and bloat measures
    (:func:`analysis.diversity.generation_table`), and their mean over each group's runs per
    generation (with ``n_runs``)."""
    table = diversity.generation_table(store.evaluations, store.generations, semantic=semantic,
                                       progress=progress)
    if table.empty:
        return [], []
    measures = [c for c in table.columns if c not in ("run_id", "group_label", "generation")]
    by_group = table.groupby(["group_label", "generation"], sort=True)[measures].mean()
    by_group.insert(0, "n_runs", table.groupby(["group_label", "generation"]).size())
    return records(table), records(by_group.reset_index())


def search_sections(
    store: Store, *, n_best: int, n_clusters: int, cluster_max: int, simplify: bool,
    timeout_s: float, semantic: bool, progress: Callable[[int, int], None] | None,
    warnings: list[str],
) -> dict[str, Any]:
    """The sections ``store`` to ``diversity_by_group`` (see the module docstring), in the
    report's order; warnings are appended to ``warnings``. The options are
    :func:`analysis.report.build_report`'s."""
    runs = runs_section(store)
    best = best_per_env(store.evaluations, n_best)
    clusters = guarded(
        warnings, "clusters",
        lambda: clusters_section(store, n_clusters=n_clusters, cluster_max=cluster_max),
        {"behaviour": [], "structure": []})
    infos = describe_all(best, clusters, simplify=simplify, timeout_s=timeout_s,
                         env_of=env_of_exprs(store.evaluations))
    name_clusters(clusters, infos)
    diversity_rows, diversity_groups = guarded(
        warnings, "diversity",
        lambda: diversity_section(store, semantic=semantic, progress=progress), ([], []))
    return {
        "store": {
            "path": str(store.path), "app": store.meta.get("app"),
            "schema_version": store.meta.get("schema_version"), "n_runs": len(runs),
            "n_evaluations": int(len(store.evaluations)),
            "n_trainings": int(len(store.trainings)), "running_runs": store.running_runs,
        },
        "runs": runs,
        "groups": groups_section(runs),
        "best_expressions": best_records(best, infos),
        "baseline": guarded(warnings, "baseline", lambda: baselines.baseline_section(store),
                            {"runs": [], "no_shaping": [], "trained": False, "note": None}),
        "pareto": guarded(warnings, "pareto", lambda: pareto.pareto_section(store.evaluations),
                          []),
        "clusters": clusters,
        "diversity": diversity_rows,
        "diversity_by_group": diversity_groups,
    }
