"""The figures of the searches: best-of-run fitness per family, population fitness per
generation, diversity and bloat over generations, each run's size / fitness Pareto front and
the best expression's tree (:func:`analysis.exports.write_figures` writes them with the
trainings' figures)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from . import figures
from .expressions import parse_stored
from .figures import slug
from .grouping import env_families, group_envs
from .settings import parameter_labels

if TYPE_CHECKING:
    from .load import Store

__all__ = ["fitness_figures", "population_figures"]


def fitness_figures(store: Store, report: Mapping[str, Any], directory: Path) -> list[Path]:
    """``fitness_<family>.png`` (best-of-run fitness, one box per group, named by the setting
    that tells the groups apart where one does) per family, then
    ``fitness_by_generation_<group>.png`` (population fitness per generation, trees with a
    domain penalty apart) per group."""
    written: list[Path] = []
    best_of_run = report["evolution"]["best_of_run"]
    for family, labels in env_families(list(best_of_run), group_envs(store.evaluations)).items():
        names = parameter_labels(store, labels)
        by_setting = any(names[g] != g for g in labels)
        written.append(figures.fitness_boxplot(
            {names[g]: best_of_run[g] for g in labels}, directory / f"fitness_{slug(family)}.png",
            title=f"best-of-run fitness: {family}",
            xlabel="the setting in which the groups' configs differ" if by_setting else "group"))
    ev = store.evaluations
    for label, part in ev.groupby("group_label", sort=False):
        clean, penalised = _split_penalised(store, part)
        written.append(figures.fitness_by_generation(
            clean, penalised, directory / f"fitness_by_generation_{slug(str(label))}.png",
            title=str(label)))
    return written


def population_figures(report: Mapping[str, Any], directory: Path) -> list[Path]:
    """``diversity.png`` and ``bloat.png`` (measures over generations per group), then
    ``pareto_<group>.png`` (each run's size / fitness front) per group, then ``best_tree.png``
    (the best expression that parses)."""
    written: list[Path] = []
    if report["diversity"]:
        table = pd.DataFrame(report["diversity"])
        measures = [c for c in table.columns if c not in ("run_id", "group_label", "generation")]
        table[measures] = table[measures].astype(float)  # None (NaN in the report) -> NaN
        written.append(figures.over_generations(
            table, ["unique_trees", "unique_keys", "semantic_diversity", "fitness_entropy"],
            directory / "diversity.png", title="diversity"))
        written.append(figures.over_generations(
            table, ["size_mean", "size_max", "depth_mean", "bloat", "size_fitness_cov"],
            directory / "bloat.png", title="size and bloat"))
    front = report.get("pareto", [])
    for label in dict.fromkeys(r["group_label"] for r in front):
        runs: dict[int, list[tuple[int, float]]] = {}
        for r in front:
            if r["group_label"] == label:
                runs.setdefault(int(r["run_id"]), []).append((int(r["size"]), float(r["fitness"])))
        written.append(figures.pareto_fronts(runs, directory / f"pareto_{slug(str(label))}.png",
                                             title=f"size / fitness Pareto front: {label}"))
    drawable = [r for r in report["best_expressions"] if r.get("status") != "invalid"]
    if drawable:
        best = drawable[0]
        written.append(figures.draw_tree(
            parse_stored(best["expr"], best.get("env")), directory / "best_tree.png",
            title=f"best (fitness {best['fitness']:.4g}): {best['expr']}"))
    return written


def _split_penalised(store: Store, part: Any) -> tuple[dict[int, np.ndarray],
                                                       dict[int, np.ndarray]]:
    """Per generation, the fitness of the trees without a domain penalty and of those with
    one (``domain`` component > 0 under ``fitness.domain = penalty``, the default)."""
    configs = (dict(zip(store.runs["run_id"].astype(int), store.runs["config"]))
               if "config" in store.runs.columns else {})
    clean: dict[int, np.ndarray] = {}
    penalised: dict[int, np.ndarray] = {}
    for gen, rows in part.groupby("generation", sort=True):
        mask = np.array([_is_penalised(c, configs.get(int(r)))
                         for c, r in zip(rows["components"], rows["run_id"], strict=True)],
                        dtype=bool)
        fitness = rows["fitness"].to_numpy(dtype=float)
        clean[int(gen)], penalised[int(gen)] = fitness[~mask], fitness[mask]
    return clean, penalised


def _is_penalised(components: Any, config: Any) -> bool:
    fitness = config.get("fitness") if isinstance(config, Mapping) else None
    mode = fitness.get("domain", "penalty") if isinstance(fitness, Mapping) else "penalty"
    domain = components.get("domain") if isinstance(components, Mapping) else None
    return mode == "penalty" and isinstance(domain, (int, float)) and domain > 0
