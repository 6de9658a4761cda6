"""LaTeX tables (booktabs) from DataFrames, every cell and header escaped.

pandas' Styler does the rendering and the escaping (``escape="latex"`` for cells *and* for the
column headers: ``DataFrame.to_latex`` leaves headers raw by default). pandas does not escape ``<``
and ``>``, which print as other glyphs in the default OT1 font encoding, so they are written as
``\\textless{}`` / ``\\textgreater{}`` after pandas has escaped the rest (its formatter runs after
its escaping).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any
from collections.abc import Sequence

import pandas as pd


# Placeholders for cells that must reach LaTeX unescaped; pandas' escaping leaves them intact.
_NA, _POS_INF, _NEG_INF = "\x00na\x00", "\x00+inf\x00", "\x00-inf\x00"
_SPECIALS = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
    "<": r"\textless{}", ">": r"\textgreater{}",
}


def _after_pandas(text: str, *, na_rep: str) -> str:
    text = text.replace("<", r"\textless{}").replace(">", r"\textgreater{}")
    return text.replace(_NA, na_rep).replace(_POS_INF, r"$\infty$").replace(_NEG_INF, r"$-\infty$")


def _cell(value: Any, *, float_format: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return _NA
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isinf(value):
            return _POS_INF if value > 0 else _NEG_INF
        return float_format % value
    return str(value)


def latex_escape(text: str) -> str:
    """Escape text for LaTeX outside a table (captions): the same characters pandas escapes,
    plus ``<`` and ``>``."""
    return "".join(_SPECIALS.get(ch, ch) for ch in str(text))


def to_latex_table(
    frame: pd.DataFrame, *, caption: str | None = None, label: str | None = None,
    float_format: str = "%.3g", na_rep: str = "--", math_columns: Sequence[str] = (),
) -> str:
    """A booktabs ``table`` environment for ``frame`` (index dropped), every cell and header
    escaped. Floats use ``float_format``; NaN/None cells print ``na_rep``; inf prints as infinity.

    ``math_columns`` hold LaTeX math made by sympy from parsed trees (so it contains only
    operators, variables and numbers): their cells are set as ``$...$`` without escaping.
    """
    # Cells become strings first so pandas' escaping (applied before the formatter) covers them.
    cells = pd.DataFrame(
        {c: [_cell(v, float_format=float_format) for v in frame[c]] for c in frame.columns},
        columns=frame.columns, dtype=object,
    )
    text = [c for c in frame.columns if c not in math_columns]
    math = [c for c in frame.columns if c in math_columns]
    styler = cells.style.hide(axis="index")
    if text:
        styler = styler.format(lambda s: _after_pandas(s, na_rep=na_rep), escape="latex",
                               subset=text)
    if math:
        styler = styler.format(lambda s: na_rep if s == _NA else f"${s}$", subset=math)
    styler = styler.format_index(lambda s: _after_pandas(str(s), na_rep=na_rep), escape="latex",
                                 axis=1)
    column_format = "".join(
        "r" if pd.api.types.is_numeric_dtype(frame[c]) else "l" for c in frame.columns
    )
    return styler.to_latex(
        hrules=True, column_format=column_format, position_float="centering",
        caption=latex_escape(caption) if caption else None, label=label, environment="table",
    )


def write_latex_table(frame: pd.DataFrame, path: str | Path, **options: Any) -> Path:
    """Write :func:`to_latex_table` to ``path`` (parents created). Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(to_latex_table(frame, **options), encoding="utf-8")
    return path
