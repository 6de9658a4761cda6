"""LaTeX tables (booktabs) from DataFrames, every cell and header escaped.

pandas' Styler does the rendering and the escaping (``escape="latex"`` for cells *and* for the
column headers: ``DataFrame.to_latex`` leaves headers raw by default). pandas does not escape ``<``
and ``>``, which print as other glyphs in the default OT1 font encoding, so they are written as
``\\textless{}`` / ``\\textgreater{}`` after pandas has escaped the rest (its formatter runs after
its escaping).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Callable, Mapping, Sequence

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


# ------------------------------------------------------------------------ publication tables
#: Column kinds of :class:`Column`: how a number is written (text and math cells are not numbers).
KINDS = ("text", "math", "int", "num", "p", "rate")


@dataclass(frozen=True)
class Column:
    """One column of a publication table.

    ``value`` maps a record to the cell: None (``--``), a number (written as ``kind`` says), a
    tuple ``(estimate, low, high)`` (``"est [low, high]"``, each written as ``kind`` says; a
    None bound leaves the CI out; a fourth item is a note written after the CI, escaped:
    ``(est, low, high, "(capped)")``) or a string (a finished text such as ``"n/a"``,
    escaped).
    ``header`` is plain text; ``"\\n"`` breaks it into lines. ``width``: a fraction of the line
    width for a wrapping column (expressions), None for a column as wide as its widest cell.
    """

    header: str
    value: Callable[[Mapping[str, Any]], Any]
    kind: str = "text"
    width: float | None = None
    #: where every row holds the same value, drop the column and name the value in the caption
    shared: bool = False

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"column {self.header!r}: kind {self.kind!r} is not one of {KINDS}")


def format_number(value: float | int, *, digits: int = 3) -> str:
    """A number for a table column, one notation for every size a column holds: integers and
    ``|v| >= 10**(digits - 1)`` rounded to a whole number, smaller values to ``digits``
    significant digits (trailing zeros kept, so a column aligns), and only beyond 1e6 or below
    1e-3 the LaTeX math ``m \\times 10^{e}``."""
    v = float(value)
    if not math.isfinite(v):
        return r"$\infty$" if v > 0 else (r"$-\infty$" if v < 0 else "--")
    if v == 0:
        return "0"
    if abs(v) >= 1e6 or abs(v) < 1e-3:
        mantissa, exponent = f"{v:.{digits - 1}e}".split("e")
        return rf"${mantissa} \times 10^{{{int(exponent)}}}$"
    if isinstance(value, int) or abs(v) >= 10 ** (digits - 1):
        return f"{round(v):d}".replace("-", "$-$")
    return f"{v:#.{digits}g}".rstrip(".").replace("-", "$-$")


@dataclass(frozen=True)
class Bound:
    """A cell for a number known only as a bound: ``prefix`` ("> ", "at least ") then the
    number, written as its column's kind says."""

    prefix: str
    value: float


def _format_p(value: float) -> str:
    return r"$<$0.001" if value < 1e-3 else f"{value:.3f}"


def _number(value: Any, kind: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "--"
    if isinstance(value, str):
        return latex_escape(value)
    if isinstance(value, Bound):
        return latex_escape(value.prefix) + _number(value.value, kind)
    if isinstance(value, bool):
        return "yes" if value else "no"
    if kind == "p":
        return _format_p(float(value))
    if kind == "rate":
        return f"{float(value):.2f}"
    if kind == "int" and math.isfinite(float(value)):
        return f"{round(float(value)):d}"
    return format_number(value)


def math_cell(latex: str) -> str:
    """Sympy LaTeX for a narrow column: ``\\left(``/``\\right)`` become plain delimiters, so TeX
    may break the formula after an operator inside them."""
    text = re.sub(r"\\(left|right)\.", "", latex)  # invisible delimiters
    text = re.sub(r"\\(?:left|right)(?=[()\[\]|]|\\[{}]|\\[lr]vert)", "", text)
    return f"${text}$"


def _publication_cell(value: Any, column: Column) -> str:
    if column.kind == "math":
        return "--" if not value else math_cell(str(value))
    if column.kind == "text":
        return "--" if value is None else latex_escape(str(value))
    if isinstance(value, tuple):
        est, low, high, *note = value
        if low is None or high is None:
            return _number(est, column.kind)
        after = "".join(" " + latex_escape(str(n)) for n in note)
        return (f"{_number(est, column.kind)} "
                f"[{_number(low, column.kind)}, {_number(high, column.kind)}]{after}")
    return _number(value, column.kind)


def _header(text: str) -> str:
    lines = [latex_escape(line) for line in text.split("\n")]
    if len(lines) == 1:
        return lines[0]
    # \relax: a line starting with "[" must not read as the optional argument of \\
    return r"\begin{tabular}[b]{@{}c@{}}" + r"\\\relax ".join(lines) + r"\end{tabular}"


def _spec(column: Column, *, long: bool) -> str:
    if column.width is None:
        return "l" if column.kind in ("text", "math") else "r"
    if long:  # longtable cannot stretch an X column
        return rf">{{\raggedright\arraybackslash}}p{{{column.width:.2f}\linewidth}}"
    return r">{\raggedright\arraybackslash}X"


#: Font sizes tried, largest first, with their size in pt (standard article at 10 pt).
FONTS = (("small", 9.0), ("footnotesize", 8.0), ("scriptsize", 7.0))
#: Space between two columns (twice ``\tabcolsep``) per font, in pt.
SEPARATION_PT = {"small": 6.0, "footnotesize": 6.0, "scriptsize": 5.0}
#: A standard article's text width in pt (10 pt, letter or A4 paper).
TEXT_WIDTH_PT = 345.0


def _visible(cell: str) -> str:
    """The characters a cell prints, roughly: commands and braces removed."""
    text = re.sub(r"\\(text|math)?[a-zA-Z]+\s*", "", cell)
    return re.sub(r"[{}$^_]", "", text)


def _em_width(columns: Sequence[Column], head: Sequence[Sequence[str]],
              rows: Sequence[Sequence[str]]) -> float:
    """Estimated width in em of the columns that do not wrap: 0.55 em a character of the
    widest cell or header line."""
    total = 0.0
    for i, column in enumerate(columns):
        if column.width is not None:
            continue
        widest = max([len(_visible(r[i])) for r in rows] + [len(line) for line in head[i]])
        total += 0.55 * widest
    return total


def _font(columns: Sequence[Column], rows: Sequence[Sequence[str]]) -> str:
    """The largest font of :data:`FONTS` at which the table's estimated width fits."""
    head = [c.header.split("\n") for c in columns]
    em = _em_width(columns, head, rows)
    wrapping = sum(c.width or 0.0 for c in columns) * TEXT_WIDTH_PT
    for name, size in FONTS:
        if em * size + wrapping + SEPARATION_PT[name] * len(columns) <= TEXT_WIDTH_PT:
            return name
    return FONTS[-1][0]


def _body(cells: Sequence[Sequence[str]], sections: Sequence[str | None], width: int
          ) -> list[str]:
    lines: list[str] = []
    current: str | None = None
    for row, name in zip(cells, sections, strict=True):
        if name is not None and name != current:
            if current is not None:
                lines.append(r"\addlinespace")
            title = rf"\textit{{{latex_escape(name)}}}"
            lines.append(rf"\multicolumn{{{width}}}{{@{{}}l}}{{{title}}} \\")
            current = name
        lines.append(" & ".join(row) + r" \\")
    return lines


def _shared_into_caption(records: Sequence[Mapping[str, Any]], columns: Sequence[Column],
                         caption: str) -> tuple[list[Column], str]:
    """Columns marked ``shared`` whose value is the same in every row leave the table; the
    caption names them instead ("All rows: env. CartPole.")."""
    kept, shared = [], []
    for c in columns:
        values = {str(c.value(r)) for r in records}
        if c.shared and len(values) == 1 and records:
            shared.append(f"{c.header.replace(chr(10), ' ')} {values.pop()}")
        else:
            kept.append(c)
    return kept, caption + (f" All rows: {', '.join(shared)}." if shared else "")


def publication_table(
    records: Sequence[Mapping[str, Any]], columns: Sequence[Column], *, caption: str,
    label: str, long_after: int = 25, section: Callable[[Mapping[str, Any]], str] | None = None,
) -> str:
    """A booktabs table that fits a standard article's text block: the largest of
    :data:`FONTS` its estimated width allows, tight column separation, wrapping expression
    columns (``tabularx``); more than ``long_after`` rows make a ``longtable`` (the header
    repeats on every page). ``section`` names each record's section (a family of groups): a
    new section starts with its name on a row of its own. Needs :data:`PREAMBLE`."""
    columns, caption = _shared_into_caption(records, columns, caption)
    long = len(records) > long_after
    spec = "@{}" + "".join(_spec(c, long=long) for c in columns) + "@{}"
    cells = [[_publication_cell(c.value(r), c) for c in columns] for r in records]
    head = " & ".join(_header(c.header) for c in columns) + r" \\"
    body = _body(cells, [section(r) if section else None for r in records], len(columns))
    font = _font(columns, cells)
    setup = [f"\\{font}", rf"\setlength{{\tabcolsep}}{{{SEPARATION_PT[font] / 2:g}pt}}"]
    caption_tex = latex_escape(caption)
    if long:
        lines = ["\\begingroup", *setup, f"\\begin{{longtable}}{{{spec}}}",
                 f"\\caption{{{caption_tex}}}\\label{{{label}}} \\\\", r"\toprule", head,
                 r"\midrule", r"\endfirsthead", r"\toprule", head, r"\midrule", r"\endhead",
                 r"\bottomrule", r"\endlastfoot", *body, r"\end{longtable}", "\\endgroup"]
    else:
        env = ("tabularx", r"{\linewidth}") if any(c.width for c in columns) else ("tabular", "")
        lines = [r"\begin{table}", r"\centering", *setup, f"\\caption{{{caption_tex}}}",
                 f"\\label{{{label}}}", f"\\begin{{{env[0]}}}{env[1]}{{{spec}}}", r"\toprule",
                 head, r"\midrule", *body, r"\bottomrule", f"\\end{{{env[0]}}}", r"\end{table}"]
    return "\n".join(lines) + "\n"


#: The preamble lines a document needs for :func:`publication_table`.
PREAMBLE = r"\usepackage{booktabs,array,longtable,tabularx,amsmath}"
