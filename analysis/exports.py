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
from analysis.report import TRAILING, families, tables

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
        f"Training: success rate (Wilson CI), Kaplan-Meier median and ERT of steps to "
        f"threshold under the {TRAILING} metric, final performance and AUC (IQM, 95% bootstrap "
        f"CI).",
    "convergence":
        "Steps to threshold under each convergence metric (trailing-100: mean length of the "
        "last 100 training episodes; trailing-10: of the last 10; eval: mean of the periodic "
        "greedy evaluation): success rate (Wilson CI), Kaplan-Meier median, ERT, and the "
        "metric's floor, the smallest step at which it can register at all.",
    "training_comparisons":
        "Training: two-sided Mann-Whitney U, Holm-corrected per family and measure, "
        "Vargha-Delaney A12.",
    "convergence_comparisons":
        "Steps to threshold, per convergence metric: log-rank test (Holm per family and "
        "metric) and speedup of new over base (ratio of KM medians, ratio of ERTs; 95% "
        "bootstrap CI; '>' marks a lower bound). A metric cannot register before its floor, so "
        "no speedup above base / floor ('max shown') can appear: 'at least' marks a speedup "
        "at that limit; n/a: the new group never reached the threshold.",
    "fitness_validity":
        "Fitness validity (experiment V): Spearman's rank correlation between each fitness "
        "setting (schedule, fitness-run steps) and the candidates' final trainings, with a "
        "paired bootstrap 95% CI over the candidates. Final measures: minus the Kaplan-Meier "
        "median over the seeds of the steps to threshold under each convergence metric (a "
        "median not reached ranks last) and the area under the trailing-100 learning curve; "
        "rho > 0: a higher fitness goes with a better final training; n/a: undefined (fewer "
        "than 3 candidates, or constant values).",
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
    - ``learning_curves_<family>.png``: mean unshaped length of the last 100 training episodes
      per group, Gaussian-smoothed (sigma in grid points), with a 95% percentile bootstrap band
      over the runs;
    - ``eval_curves_<family>.png``: the same for the periodic greedy evaluations (latest mean
      evaluation length, not smoothed), where every training of a group has them;
    - ``speedups_<family>.png``: speedups per convergence metric with their floor limits
      (with ``--stats``);
    - ``fitness_validity_<algo>.png``: experiment V's fitness against the final KM median steps
      to threshold, one panel per fitness setting (:func:`_validity_figures`);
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
    written += _speedup_figures(report, directory)
    written += _validity_figures(report, directory)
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
            title=f"learning curves ({TRAILING}): {family}",
            ylabel="mean length of the last 100 training episodes (unshaped)"))
        evals = _eval_bands(rows, groups, grid, n_resamples=n_resamples, seed=seed)
        if evals:
            written.append(figures.learning_curves(
                evals, directory / f"eval_curves_{slug(family)}.png",
                title=f"greedy evaluation (eval): {family}",
                ylabel="mean length of the greedy evaluation episodes"))
    return written


def _eval_bands(rows: Any, groups: list[str], grid: np.ndarray, *, n_resamples: int,
                seed: int) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Mean evaluation curve with its band per group whose trainings all have one."""
    bands = {}
    if "eval" not in rows.columns:
        return bands
    for g in groups:
        points = list(rows.loc[rows["group_label"] == g, "eval"])
        if not points or any(p is None or not p.steps.size for p in points):
            continue
        runs = np.stack([curves.eval_step_curve(p, grid=grid) for p in points])
        mean, low, high = curves.mean_band(runs, n_resamples=n_resamples, seed=seed)
        bands[g] = (grid, mean, low, high)
    return bands


def _speedup_figures(report: Mapping[str, Any], directory: Path) -> list[Path]:
    """One speedup chart per family with convergence comparisons (see figures.speedups)."""
    by_family: dict[str, list[dict[str, Any]]] = {}
    for r in report["training"]["convergence_comparisons"]:
        by_family.setdefault(r["family"], []).append({
            "label": f"{r['new']} / {r['base']}", "metric": r["metric"],
            "estimate": r.get("speedup_median_estimate"), "low": r.get("speedup_median_ci_low"),
            "high": r.get("speedup_median_ci_high"), "limit": r.get("max_speedup_median"),
            "text": r.get("speedup_median", "")})
    return [figures.speedups(rows, directory / f"speedups_{slug(family)}.png",
                             title=f"speedup over the baseline: {family}")
            for family, rows in by_family.items()]


def _validity_figures(report: Mapping[str, Any], directory: Path) -> list[Path]:
    """Experiment V, per algorithm and score: the score (fitness, or its performance
    component) against the final KM median steps to threshold under the ``eval`` metric where
    every point has it, else ``trailing-10``; one panel per fitness setting, titled with its
    rho (see analysis.validity). Files ``fitness_validity_<algo>.png`` and
    ``fitness_validity_<algo>_performance.png``."""
    from analysis.validity import SCORES

    section = report.get("validity") or {}
    points = section.get("points", [])
    written = []
    for algo in dict.fromkeys(p["algo"] for p in points):
        mine = [p for p in points if p["algo"] == algo]
        metric = next((m for m in ("eval", "trailing-10")
                       if all(p.get(f"{m}_censored") is not None for p in mine)), None)
        if metric is None:
            continue
        base = next((b for b in section.get("baselines", []) if b["algo"] == algo), {})
        seeds = max(p["n_seeds"] for p in mine)
        for score in SCORES:
            usable = [p for p in mine if p.get(score) is not None]
            if not usable:
                continue
            panels = [_validity_panel(section, [p for p in usable if p["group"] == g], score,
                                      metric) for g in dict.fromkeys(p["group"] for p in usable)]
            n = max(len(panel["x"]) for panel in panels)
            name = f"fitness_validity_{slug(algo)}" + ("" if score == "fitness" else f"_{score}")
            written.append(figures.validity_scatter(
                panels, directory / f"{name}.png", xlabel=score,
                title=f"{algo}: {score} vs final KM median steps to threshold ({metric}), "
                      f"n = {n} candidates x {seeds} seeds",
                ylabel=f"final KM median steps to threshold ({metric})",
                reference=base.get(metric)))
    return written


def _validity_panel(section: Mapping[str, Any], pts: list[Mapping[str, Any]], score: str,
                    metric: str) -> dict[str, Any]:
    """One setting's panel: its points and a title with rho [CI] of ``score`` vs ``metric``."""
    group = pts[0]["group"]
    row = next((r for r in section.get("rows", []) if r["group"] == group
                and r["score"] == score and r["measure"] == metric), None)
    rho = "n/a" if row is None or row.get("rho") is None else f"{row['rho']:.2f}"
    if row is not None and row.get("ci_low") is not None and row.get("ci_high") is not None:
        rho += f" [{row['ci_low']:.2f}, {row['ci_high']:.2f}]"
    return {"title": f"{pts[0]['setting']}: rho = {rho}",
            "x": [p[score] for p in pts],
            "y": [p[f"{metric}_budget"] if p[f"{metric}_censored"] else p[f"{metric}_km_median"]
                  for p in pts],
            "censored": [p[f"{metric}_censored"] for p in pts]}
