"""Write a report's tables as LaTeX files and the store's figures as PNG files."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any
from collections.abc import Mapping

import numpy as np

from analysis import curves, figures, latex
from analysis.expressions import parse_stored
from analysis.load import Store
from analysis.report import families, tables

#: Captions of the LaTeX tables, by table name.
CAPTIONS = {
    "runs": "Runs in the store.",
    "best_expressions": "Best distinct expressions (simplified where sympy agrees with the tree).",
    "clusters_behaviour":
        "Expressions clustered by behaviour (RMS output distance on probe states).",
    "clusters_structure": "Expressions clustered by structure (tree edit distance).",
    "diversity": "Population diversity per generation (mean over runs).",
    "bloat": "Size, depth and bloat per generation (mean over runs).",
    "evolution_summary": "Best-of-run fitness per group (IQM with 95% bootstrap CI).",
    "evolution_comparisons":
        "Best-of-run fitness: two-sided Mann-Whitney U, Holm-corrected per family, "
        "Vargha-Delaney A12.",
    "training_summary":
        "Training: success rate (Wilson CI), Kaplan-Meier median and ERT of steps to "
        "threshold, final performance and AUC (IQM, 95% bootstrap CI).",
    "training_comparisons":
        "Training: two-sided Mann-Whitney U, Holm-corrected per family and measure, "
        "Vargha-Delaney A12.",
    "convergence_comparisons":
        "Steps to threshold: log-rank test (Holm per family) and speedup of new over base "
        "(ratio of KM medians, ratio of ERTs; 95% bootstrap CI; '>' marks a lower bound).",
}


def slug(text: str) -> str:
    """A file-name-safe version of a label."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "all"


def write_latex(report: Mapping[str, Any], directory: str | Path) -> list[Path]:
    """One ``<table>.tex`` per non-empty table of the report. Returns the files written."""
    directory = Path(directory)
    written = []
    for name, frame in tables(report).items():
        written.append(latex.write_latex_table(
            frame, directory / f"{name}.tex", caption=CAPTIONS.get(name, name),
            label=f"tab:{name}",
        ))
    best = [r for r in report["best_expressions"] if r.get("latex")]
    if best:
        import pandas as pd

        frame = pd.DataFrame({
            "rank": [r["rank"] for r in best], "fitness": [r["fitness"] for r in best],
            "size": [r["size"] for r in best], "expression": [r["latex"] for r in best],
        })
        written.append(latex.write_latex_table(
            frame, directory / "best_expressions_math.tex", math_columns=("expression",),
            caption=CAPTIONS["best_expressions"], label="tab:best_expressions_math",
        ))
    return written


def write_figures(
    store: Store, report: Mapping[str, Any], directory: str | Path, *, sigma: float = 2.0,
    points: int = 200, n_resamples: int = 1000, seed: int = 0,
) -> list[Path]:
    """All figures for the store. Returns the files written.

    - ``fitness_<family>.png``: best-of-run fitness per group (one box per group);
    - ``fitness_by_generation_<group>.png``: population fitness per generation;
    - ``learning_curves_<family>.png``: mean unshaped episode length per group, Gaussian-smoothed
      (sigma in grid points), with a 95% percentile bootstrap band over the runs;
    - ``diversity.png``, ``bloat.png``: measures over generations per group;
    - ``best_tree.png``: the best expression's tree.
    """
    directory = Path(directory)
    written: list[Path] = []
    best_of_run = report["evolution"]["best_of_run"]
    for family, labels in families(list(best_of_run)).items():
        written.append(figures.fitness_boxplot(
            {g: best_of_run[g] for g in labels}, directory / f"fitness_{slug(family)}.png",
            title=f"best-of-run fitness: {family}"))
    ev = store.evaluations
    for label, part in ev.groupby("group_label", sort=False):
        per_gen = {str(g): rows["fitness"].to_numpy(dtype=float)
                   for g, rows in part.groupby("generation", sort=True)}
        written.append(figures.fitness_boxplot(
            per_gen, directory / f"fitness_by_generation_{slug(str(label))}.png",
            title=f"fitness per generation: {label}", ylabel="fitness"))
    written += _learning_curve_figures(store, directory, sigma=sigma, points=points,
                                       n_resamples=n_resamples, seed=seed)
    if report["diversity"]:
        import pandas as pd

        table = pd.DataFrame(report["diversity"])
        measures = [c for c in table.columns if c not in ("run_id", "group_label", "generation")]
        table[measures] = table[measures].astype(float)  # None (NaN in the report) -> NaN
        written.append(figures.over_generations(
            table, ["unique_trees", "unique_keys", "semantic_diversity", "fitness_entropy"],
            directory / "diversity.png", title="diversity"))
        written.append(figures.over_generations(
            table, ["size_mean", "size_max", "depth_mean", "bloat", "size_fitness_cov"],
            directory / "bloat.png", title="size and bloat"))
    drawable = [r for r in report["best_expressions"] if r.get("status") != "invalid"]
    if drawable:
        best = drawable[0]
        written.append(figures.draw_tree(
            parse_stored(best["expr"]), directory / "best_tree.png",
            title=f"best (fitness {best['fitness']:.4g}): {best['expr']}"))
    return written


def _learning_curve_figures(
    store: Store, directory: Path, *, sigma: float, points: int, n_resamples: int, seed: int
) -> list[Path]:
    tr = store.trainings
    if tr.empty:
        return []
    written = []
    labels = list(dict.fromkeys(map(str, tr["group_label"])))
    for family, groups in families(labels).items():
        rows = tr[tr["group_label"].isin(groups)]
        grid = curves.step_grid(int(rows["total_steps"].max()), points=points)
        bands = {}
        for g in groups:
            part = rows[rows["group_label"] == g]
            runs = np.stack([
                curves.smooth(curves.trailing_mean_curve(e, n, grid=grid), sigma=sigma)
                for e, n in zip(part["episode_end_steps"], part["episode_lengths"], strict=True)
            ])
            mean, low, high = curves.mean_band(runs, n_resamples=n_resamples, seed=seed)
            bands[g] = (grid, mean, low, high)
        written.append(figures.learning_curves(
            bands, directory / f"learning_curves_{slug(family)}.png",
            title=f"learning curves: {family}"))
    return written
