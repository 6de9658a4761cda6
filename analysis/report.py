"""Assemble everything the analysis knows about a store into one JSON-able dict.

Every table the commands print or export is built from this dict (:func:`tables`, declared once
in :mod:`analysis.tables` for the terminal and for LaTeX), so ``--json`` holds every number a
table shows. :func:`build_report` composes the sections of :mod:`analysis.search_report` (the
store, its runs and what the searches found) and :mod:`analysis.stats_report` (groups, their
trainings and their comparisons). Sections:

- ``store``: path, schema version, counts, runs still being written;
- ``runs`` and ``groups``: one record per run / group label;
- ``best_expressions``: the best distinct expressions with forms, components and origin (and,
  scored against the unshaped baseline, ``baseline`` and ``gain``; :mod:`analysis.best`);
- ``baseline``: per search run scored against the unshaped baseline (``fitness.relative``),
  its best tree's score, the baseline's on the same seeds and the gain (``runs``); where the
  no-shaping tree (0 and its equivalents) was evaluated, its rank (``no_shaping``); and
  ``note``, where runs have no baseline on the same seeds, saying so and how to get one
  (:mod:`analysis.baselines`);
- ``pareto``: per run, the size / fitness Pareto front (for each size, the best fitness of any
  tree at most that large, where it improves on every smaller size; :mod:`analysis.pareto`);
- ``clusters``: ``behaviour`` and ``structure``, each a list of clusters (:mod:`analysis.best`);
- ``diversity``: one record per (run, generation); ``diversity_by_group``: the mean over the
  runs of each group per generation;
- ``selection``: the picks' selected fitness against their re-scores on held-out seeds (the
  winner's curse; :mod:`analysis.selection`);
- ``evolution``: best-of-run fitness per group, a summary per group, comparisons per family
  (:mod:`analysis.evolution`);
- ``validity``: experiment V's Spearman correlations between fitness settings and final
  results, per candidate points and the unshaped reference (:mod:`analysis.validity`);
- ``training`` (:mod:`analysis.training`): convergence, final performance and learning-curve
  area per group (``summary``: under the trailing-100 metric), ``convergence``: per group and
  convergence metric (trailing-100, trailing-10, eval; :mod:`symreward.convergence`) with the
  metric's floor, comparisons per family, and ``convergence_comparisons``: per family, metric
  and pair, the log-rank test and speedups with the largest speedup the metric can show (CIs
  from a bootstrap paired by seed where the test is paired, ``speedup_bootstrap``; ends capped
  at that largest value, ``*_ci_capped``), a TOST of equivalence within +-10% (``tost_*``), the
  verdict (faster / slower / equivalent within 10% / inconclusive) and the smallest speedup the
  comparison could detect (``mde_*``), with ``convergence_power`` listing the latter per table
  section;
- ``warnings``: sections that could not be computed, and why.

Groups come from ``runs.group_label`` (:mod:`analysis.grouping`). A *family* is the set of
groups whose labels agree up to the last ``/`` or ``-`` (``A1-0``, ``A1-1`` -> ``A1``;
``C/HighGravity/none``, ``C/HighGravity/shaped`` -> ``C/HighGravity``); groups are compared
within a family, and a group alone in its family is also compared with the groups trained on
exactly its seeds, whatever their labels (a family ``same seeds: none, abs_theta, mine``; a
group compared with nothing gets a warning saying why,
:func:`analysis.comparisons.seed_families`). Each comparison says which test it used and why
(``test``, ``test_reason``: paired by seed where the groups share their seeds,
:mod:`analysis.comparisons`), and Holm's correction runs over the ``holm_family`` option's
families of one measure (default: per experiment), each adjusted p with its family
(``holm_family``, ``holm_family_size``). Groups whose labels end in a bare index are also named
by the settings in which their configs differ (``setting``, ``a_setting``, ...;
:mod:`analysis.settings`).

Environments (:mod:`analysis.envs`): each run's stored ``env_spec`` (absent: CartPole) decides
the variables its expressions are read with, the box they are probed in, and the measure and
threshold of its trainings (episode length against 475 for CartPole; the episode return
against -110 / -100 for MountainCar-v0 / Acrobot-v1, where ``final`` is the mean return of the
last 100 episodes and ``auc`` the area from the worst return to 0). A store holding several
environments is analysed per environment: the best expressions and clusters are listed per
environment (``env`` column), a family whose groups train different environments is split
into one family per environment (``<family> [<env>]``), so groups of different environments
are never compared, and a warning says so. Stores of CartPole alone keep their output as it
was (no ``env`` / ``measure`` columns).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from .comparisons import DEFAULT_HOLM_FAMILY, HOLM_FAMILIES
from .grouping import family_of, is_baseline  # noqa: F401  (the report's names, kept here)
from .search_report import search_sections
from .stats_report import add_statistics
from .tables import tables  # noqa: F401  (the report's tables, kept here)

if TYPE_CHECKING:
    from .load import Store

__all__ = ["build_report", "tables", "to_jsonable", "family_of", "is_baseline"]


def to_jsonable(value: Any) -> Any:
    """Plain JSON types: numpy scalars/arrays unwrapped, NaN and +-inf -> None (numbers stay
    numbers; where inf means "never reached", a ``*_censored`` field or ``bounded`` says so)."""
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray, pd.Series)):
        return [to_jsonable(v) for v in list(value)]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if value is None or isinstance(value, str):
        return value
    if value is pd.NA or value is pd.NaT:
        return None
    return str(value)


def build_report(
    store: Store, *, with_stats: bool = False, n_best: int = 10, n_clusters: int = 5,
    cluster_max: int = 60, simplify: bool = True, timeout_s: float = 2.0,
    semantic: bool = True, n_resamples: int = 2000, seed: int = 0, alpha: float = 0.05,
    holm_family: str = DEFAULT_HOLM_FAMILY,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Everything about ``store`` as one JSON-able dict (see the module docstring): the
    sections of :func:`analysis.search_report.search_sections`, then those of
    :func:`analysis.stats_report.add_statistics`, the options (``settings``) and
    ``warnings``.

    Args:
        with_stats: bootstrap CIs, tests across groups and speedups (otherwise point summaries).
        n_best: best distinct expressions listed. n_clusters, cluster_max: clusters per method,
            and how many of the best distinct expressions are clustered (tree edit distance is
            quadratic in it). simplify: simplify shown expressions with sympy (else raw forms,
            status "skipped"). timeout_s: sympy time limit per expression. semantic: compute
            semantic diversity (evaluates every distinct tree; NaN when off). n_resamples, seed:
            bootstrap settings. alpha: family-wise error rate for Holm's correction.
            holm_family: which comparisons Holm corrects together, within one measure:
            ``experiment``, ``family``, ``all`` or ``none`` (:mod:`analysis.comparisons`).
            progress: called with (done, total) while the per-generation measures are computed.
    """
    if holm_family not in HOLM_FAMILIES:
        raise ValueError(f"holm_family {holm_family!r} is not one of {HOLM_FAMILIES}")
    warnings: list[str] = []
    report = search_sections(store, n_best=n_best, n_clusters=n_clusters,
                             cluster_max=cluster_max, simplify=simplify, timeout_s=timeout_s,
                             semantic=semantic, progress=progress, warnings=warnings)
    add_statistics(report, store, with_stats=with_stats, n_resamples=n_resamples, seed=seed,
                   alpha=alpha, holm_family=holm_family, warnings=warnings)
    report["settings"] = {"with_stats": with_stats, "n_best": n_best, "n_clusters": n_clusters,
                          "cluster_max": cluster_max, "simplify": simplify,
                          "timeout_s": timeout_s, "semantic": semantic,
                          "n_resamples": n_resamples, "seed": seed, "alpha": alpha,
                          "holm_family": holm_family}
    if store.running_runs:
        warnings.append(f"runs {store.running_runs} were still running: this is a snapshot")
    report["warnings"] = warnings
    return to_jsonable(report)
