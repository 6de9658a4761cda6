"""Every exported table of the report, each declared once (:mod:`analysis.table_spec`): the
terminal tables of ``symreward analyze`` (:func:`tables`) and the LaTeX files of ``--latex``
(:func:`publication_tables`) render from the same declarations, every value from the report
(so ``--json`` holds every number a table shows).

The declarations live by topic: :mod:`analysis.table_search` (runs, best expressions, the
unshaped baseline, Pareto fronts, the no-shaping tree's rank, clusters, diversity, bloat),
:mod:`analysis.table_stats` (groups, comparisons, convergence, speedups, reward-scale controls)
and :mod:`analysis.table_validity` (fitness validity, the winner's curse).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pandas as pd

from .table_search import SEARCH_TABLES
from .table_spec import TableSpec
from .table_stats import REWARD_SCALE_CONTROLS, STATS_TABLES
from .table_validity import VALIDITY_TABLES

__all__ = ["TABLES", "LATEX_ORDER", "CAPTIONS", "tables", "publication_tables"]

#: Every table, in the order the terminal prints them.
TABLES: Mapping[str, TableSpec] = {
    spec.name: spec
    for spec in (*SEARCH_TABLES, *STATS_TABLES, *VALIDITY_TABLES, REWARD_SCALE_CONTROLS)}

#: The order ``--latex`` writes (and lists) the files: the terminal's, but for the fitness
#: validity table, which follows the winner's curse (as the files were listed before).
LATEX_ORDER: tuple[str, ...] = (
    *[name for name in TABLES if name not in ("fitness_validity", "reward_scale_controls")],
    "fitness_validity", "reward_scale_controls")

#: Captions of the LaTeX tables, by table name.
CAPTIONS: Mapping[str, str] = {name: TABLES[name].caption for name in LATEX_ORDER}


def tables(report: Mapping[str, Any]) -> dict[str, pd.DataFrame]:
    """The report's terminal tables, name -> DataFrame (only non-empty ones), every value from
    ``report`` (:meth:`analysis.table_spec.TableSpec.frame`)."""
    out = {}
    for name, spec in TABLES.items():
        frame = spec.frame(report)
        if frame is not None:
            out[name] = frame
    return out


def publication_tables(report: Mapping[str, Any], *, captions: Mapping[str, str] = CAPTIONS
                       ) -> dict[str, str]:
    """name -> LaTeX of every non-empty table of the report, in :data:`LATEX_ORDER`
    (:meth:`analysis.table_spec.TableSpec.latex`; captions by name, the table's own where
    ``captions`` has none)."""
    out = {}
    for name in LATEX_ORDER:
        text = TABLES[name].latex(report, caption=captions.get(name, TABLES[name].caption))
        if text is not None:
            out[name] = text
    return out
