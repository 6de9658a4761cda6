"""The figures of the trainings: learning and evaluation curves per family, speedups over
the baseline per family, and experiment V's fitness against the final trainings
(:func:`analysis.exports.write_figures` writes them with the search's figures)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import curves, figures
from .envs import spec_named
from .figures import slug
from .grouping import env_families, group_envs
from .measures import TRAILING
from .validity import SCORES

if TYPE_CHECKING:
    from .load import Store

__all__ = ["learning_curve_figures", "speedup_figures", "validity_figures"]


def learning_curve_figures(
    store: Store, directory: Path, *, sigma: float, points: int, n_resamples: int, seed: int
) -> list[Path]:
    """Per family of the trainings (split by environment), ``learning_curves_<family>.png``:
    the mean unshaped length (or return) of the last 100 training episodes per group,
    Gaussian-smoothed, with a 95% percentile bootstrap band over the runs; and
    ``eval_curves_<family>.png``, the greedy evaluations', where every training of a group has
    them (:func:`_eval_bands`)."""
    tr = store.trainings
    if tr.empty:
        return []
    written = []
    labels = list(dict.fromkeys(map(str, tr["group_label"])))
    env_of = group_envs(tr)
    for family, groups in env_families(labels, env_of).items():
        if "+" in env_of[groups[0]]:
            continue  # a group of several environments has no one measure to draw
        spec = spec_named(env_of[groups[0]])
        # the environment's measure: lengths (CartPole) or returns (analysis.envs)
        column = "episode_lengths" if spec.measure == "length" else "episode_measures"
        rows = tr[tr["group_label"].isin(groups)]
        grid = curves.step_grid(int(rows["total_steps"].max()), points=points)
        bands = {}
        for g in groups:
            part = rows[rows["group_label"] == g]
            runs = np.stack([
                curves.smooth(curves.trailing_mean_curve(e, n, grid=grid), sigma=sigma)
                for e, n in zip(part["episode_end_steps"], part[column], strict=True)
            ])
            mean, low, high = curves.mean_band(runs, n_resamples=n_resamples, seed=seed)
            bands[g] = (grid, mean, low, high)
        counts = {g: int((rows["group_label"] == g).sum()) for g in groups}
        spacing = float(grid[1] - grid[0]) if grid.size > 1 else 0.0
        band = f"95% percentile bootstrap CI of the mean over the runs ({n_resamples} resamples)"
        written.append(figures.learning_curves(
            bands, directory / f"learning_curves_{slug(family)}.png",
            title=f"learning curves ({TRAILING}): {family}", counts=counts,
            ylabel=("mean length of the last 100 training episodes (unshaped)"
                    if spec.measure == "length" else
                    "mean episode return of the last 100 training episodes (unshaped)"),
            threshold=spec.threshold,
            band=band,
            note=f"curves Gaussian-smoothed: sigma = {sigma:g} grid points "
                 f"= {sigma * spacing:,.0f} steps, {points} points"))
        evals = _eval_bands(rows, groups, grid, n_resamples=n_resamples, seed=seed,
                            measure=spec.measure)
        if evals:
            written.append(figures.learning_curves(
                evals, directory / f"eval_curves_{slug(family)}.png",
                title=f"greedy evaluation (eval): {family}", counts=counts,
                ylabel=("mean length of the greedy evaluation episodes"
                        if spec.measure == "length" else
                        "mean episode return of the greedy evaluation episodes"),
                threshold=spec.threshold,
                band=band,
                note="not smoothed: the latest evaluation at each step"))
    return written


def _eval_bands(rows: Any, groups: list[str], grid: np.ndarray, *, n_resamples: int,
                seed: int, measure: str = "length"
                ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Mean evaluation curve of ``measure`` with its band per group whose trainings all have
    one."""
    bands = {}
    if "eval" not in rows.columns:
        return bands
    for g in groups:
        points = list(rows.loc[rows["group_label"] == g, "eval"])
        if not points or any(p is None or not p.steps.size or p.means(measure) is None
                             for p in points):
            continue
        runs = np.stack([curves.eval_step_curve(p, grid=grid, measure=measure)
                         for p in points])
        mean, low, high = curves.mean_band(runs, n_resamples=n_resamples, seed=seed)
        bands[g] = (grid, mean, low, high)
    return bands


def speedup_figures(report: Mapping[str, Any], directory: Path) -> list[Path]:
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


def validity_figures(report: Mapping[str, Any], directory: Path) -> list[Path]:
    """Experiment V, per algorithm and score: the score (fitness, or its performance
    component) against the final KM median steps to threshold under the ``eval`` metric where
    every point has it, else ``trailing-10``; one panel per fitness setting, titled with its
    rho (see analysis.validity). Files ``fitness_validity_<algo>.png`` and
    ``fitness_validity_<algo>_performance.png``."""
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
