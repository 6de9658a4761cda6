"""The report's sections about groups and their trainings (the second half of
:func:`analysis.report.build_report`'s dict):

- ``evolution``: best-of-run fitness per group, a summary per group, comparisons per family
  (:mod:`analysis.evolution`);
- ``training``: convergence, final performance and learning-curve area per group, and with
  ``--stats`` the comparisons per family, metric and pair (:mod:`analysis.training`);
- ``validity``: experiment V's Spearman correlations between fitness settings and final
  results (:mod:`analysis.validity`);
- ``selection``: the picks' selected fitness against their re-scores on held-out seeds
  (:mod:`analysis.selection`).

Once they are in, every record that names a group gets the setting that tells it apart
(:func:`analysis.settings.name_groups`), and the reward-scale controls state their Holm
family (:func:`analysis.training.reward_scale_families`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from . import selection, validity
from .errors import guarded
from .evolution import evolution_section
from .settings import name_groups
from .training import reward_scale_families, training_section

if TYPE_CHECKING:
    from .load import Store

__all__ = ["add_statistics"]


def add_statistics(
    report: dict[str, Any], store: Store, *, with_stats: bool, n_resamples: int, seed: int,
    alpha: float, holm_family: str, warnings: list[str],
) -> None:
    """Add ``evolution``, ``training``, ``validity`` and ``selection`` to ``report`` (which
    holds :func:`analysis.search_report.search_sections` already), then name the groups in
    all of its records; warnings are appended to ``warnings``. The options are
    :func:`analysis.report.build_report`'s."""
    report["evolution"] = evolution_section(
        store, with_stats=with_stats, n_resamples=n_resamples, seed=seed, alpha=alpha,
        holm_family=holm_family, warn=warnings.append)
    report["training"] = training_section(
        store, with_stats=with_stats, n_resamples=n_resamples, seed=seed, alpha=alpha,
        holm_family=holm_family, warn=warnings.append)
    report["validity"] = guarded(warnings, "validity", lambda: validity.report_section(
        store, n_resamples=n_resamples if with_stats else 0, seed=seed, warn=warnings.append),
        validity.empty_section())
    report["selection"] = guarded(warnings, "selection",
                                  lambda: selection.selection_section(store),
                                  {"picks": [], "by_group": [], "baselines": []})
    name_groups(report, store)
    reward_scale_families(report["training"].get("reward_scale", []), holm_family,
                          warnings.append)
