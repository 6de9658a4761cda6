"""One declaration per exported table, rendered for the terminal and for LaTeX.

A :class:`TableSpec` names the report's records it shows and its columns; each
:class:`Column` carries the record field it shows (``key``: what ``--json`` holds), its
terminal header and cell, and its LaTeX header, number format (:data:`analysis.latex.KINDS`)
and cell. The terminal table (:meth:`TableSpec.frame`) shows the columns with a terminal
header, the LaTeX table (:meth:`TableSpec.latex`) those with a LaTeX header, each in the order
declared; a field the two place differently is declared twice, once for each (``terminal=False``
for the LaTeX one). The terminal keeps every column (provenance such as parents and operators
included), the LaTeX table fewer, with headers in words, one number format per column and
expressions as math (:func:`analysis.latex.publication_table`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import pandas as pd

from .latex import KINDS, publication_table
from .latex import Column as LatexColumn

__all__ = ["Record", "Cell", "Column", "TableSpec"]

#: One record of a report section (a row of a table).
Record = Mapping[str, Any]
#: A cell from a record.
Cell = Callable[[Record], Any]


@dataclass(frozen=True)
class Column:
    """One column of an exported table.

    ``key``: the record field the column shows (the terminal frame's column before it is
    renamed to ``header``). ``header``: the terminal header (None: the key); ``latex``: the
    LaTeX header (plain text, ``"\\n"`` breaks it into lines; None: not in the LaTeX table).
    ``text``: the terminal cell (None: the record's ``key``); ``value``: the LaTeX cell (None:
    the record's ``key``), written as ``kind`` says (:class:`analysis.latex.Column`: a number,
    a ``(estimate, low, high)`` tuple, a :class:`analysis.latex.Bound` or a finished text).
    ``width``, ``shared``: as :class:`analysis.latex.Column` (a wrapping column; a column
    whose one value moves into the caption). ``terminal``: False for a LaTeX-only column.
    ``when``: the column shows (in both) only where ``when(records)`` is true (the ``env``
    columns of stores beyond CartPole).
    """

    key: str
    header: str | None = None
    latex: str | None = None
    kind: str = "text"
    text: Cell | None = None
    value: Cell | None = None
    width: float | None = None
    shared: bool = False
    terminal: bool = True
    when: Callable[[Sequence[Record]], bool] | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"column {self.key!r}: kind {self.kind!r} is not one of {KINDS}")
        if not self.terminal and self.latex is None:
            raise ValueError(f"column {self.key!r}: neither in the terminal nor in LaTeX")

    def shown(self, records: Sequence[Record]) -> bool:
        """Whether the column shows for these records (``when``)."""
        return self.when is None or self.when(records)

    def terminal_cell(self, record: Record) -> Any:
        """The terminal cell of one record."""
        return self.text(record) if self.text is not None else record.get(self.key)

    def publication(self) -> LatexColumn:
        """The LaTeX column (:class:`analysis.latex.Column`)."""
        if self.latex is None:
            raise ValueError(f"column {self.key!r} is not in the LaTeX table")
        key = self.key
        value = self.value if self.value is not None else (lambda r: r.get(key))
        return LatexColumn(self.latex, value, self.kind, self.width, shared=self.shared)


@dataclass(frozen=True)
class TableSpec:
    """One exported table: ``name`` (the terminal title, the file ``<name>.tex`` and the label
    ``tab:<name>``), ``records`` (its rows from the report), its ``columns``, the LaTeX
    ``caption`` and ``section`` (a record's section in the LaTeX table, e.g. its family: a
    section row names it; None: no sections)."""

    name: str
    records: Callable[[Mapping[str, Any]], Sequence[Record]]
    columns: tuple[Column, ...]
    caption: str
    section: Callable[[Record], str] | None = None

    def frame(self, report: Mapping[str, Any]) -> pd.DataFrame | None:
        """The terminal table: one row per record, the columns with a terminal header under
        it; None where the report holds no records for it."""
        records = list(self.records(report))
        if not records:
            return None
        columns = [c for c in self.columns if c.terminal and c.shown(records)]
        keys = [c.key for c in columns]
        frame = pd.DataFrame([{c.key: c.terminal_cell(r) for c in columns} for r in records],
                             columns=keys)
        return frame.rename(columns={c.key: c.header for c in columns if c.header is not None})

    def latex(self, report: Mapping[str, Any], caption: str | None = None) -> str | None:
        """The LaTeX table (:func:`analysis.latex.publication_table`), rows grouped by
        section; None where the report holds no records for it."""
        records = list(self.records(report))
        if not records:
            return None
        columns = [c.publication() for c in self.columns
                   if c.latex is not None and c.shown(records)]
        return publication_table(
            _grouped(records, self.section), columns,
            caption=self.caption if caption is None else caption, label=f"tab:{self.name}",
            section=self.section)


def _grouped(records: list[Record], section: Callable[[Record], str] | None) -> list[Record]:
    """The records with each section's rows together, sections in first-seen order (a stable
    sort: the order within a section is kept)."""
    if section is None:
        return records
    first: dict[str, int] = {}
    for r in records:
        first.setdefault(section(r), len(first))
    return sorted(records, key=lambda r: first[section(r)])
