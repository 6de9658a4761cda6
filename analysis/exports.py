"""Write a report's tables as LaTeX files and the store's figures as PNG files.

The tables are those of :mod:`analysis.tables` (each declared once, for the terminal and for
LaTeX); the figures those of :mod:`analysis.search_figures` and
:mod:`analysis.training_figures`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .figures import slug
from .search_figures import fitness_figures, population_figures
from .tables import CAPTIONS, publication_tables
from .training_figures import learning_curve_figures, speedup_figures, validity_figures

if TYPE_CHECKING:
    from .load import Store

__all__ = ["CAPTIONS", "slug", "publication_tables", "write_latex", "write_figures"]


def write_latex(report: Mapping[str, Any], directory: str | Path) -> list[Path]:
    """One ``<table>.tex`` per non-empty table of the report, each sized for a standard
    article's text block (:func:`analysis.tables.publication_tables`; the document needs
    :data:`analysis.latex.PREAMBLE`). Returns the files written."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in publication_tables(report, captions=CAPTIONS).items():
        path = directory / f"{name}.tex"
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written


def write_figures(
    store: Store, report: Mapping[str, Any], directory: str | Path, *, sigma: float = 2.0,
    points: int = 200, n_resamples: int = 1000, seed: int = 0,
) -> list[Path]:
    """All figures for the store. Returns the files written.

    - ``fitness_<family>.png``: best-of-run fitness per group (one box per group);
    - ``fitness_by_generation_<group>.png``: population fitness per generation;
    - ``learning_curves_<family>.png``: mean unshaped length (return, where the environment
      measures the return; a family is split by environment) of the last 100 training episodes
      per group, Gaussian-smoothed (sigma in grid points), with a 95% percentile bootstrap band
      over the runs;
    - ``eval_curves_<family>.png``: the same for the periodic greedy evaluations (latest mean
      evaluation length, not smoothed), where every training of a group has them;
    - ``speedups_<family>.png``: speedups per convergence metric with their floor limits
      (with ``--stats``);
    - ``fitness_validity_<algo>.png``: experiment V's fitness against the final KM median steps
      to threshold, one panel per fitness setting
      (:func:`analysis.training_figures.validity_figures`);
    - ``diversity.png``, ``bloat.png``: measures over generations per group;
    - ``pareto_<group>.png``: each run's size / fitness Pareto front (:mod:`analysis.pareto`);
    - ``best_tree.png``: the best expression's tree.
    """
    directory = Path(directory)
    return [*fitness_figures(store, report, directory),
            *learning_curve_figures(store, directory, sigma=sigma, points=points,
                                    n_resamples=n_resamples, seed=seed),
            *speedup_figures(report, directory), *validity_figures(report, directory),
            *population_figures(report, directory)]
