"""Cells of the exported tables (:mod:`analysis.table_spec`): how a record's fields become a
terminal cell (plain text, numbers as ``{:.4g}``) or a LaTeX cell (numbers left to the column's
kind, :mod:`analysis.latex`), the conditions under which a column shows, and the LaTeX tables'
section rows."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from .errors import AnalysisError
from .expressions import parse_stored
from .grouping import family_of
from .latex import Bound
from .table_spec import Cell, Record


# ------------------------------------------------------------------------------- terminal
def num(value: Any) -> str:
    """A number as the terminal shows it (``{:.4g}``); ``--`` for None; a text as it is."""
    if value is None:
        return "--"
    if isinstance(value, str):
        return value
    return f"{value:.4g}"


def ci_text(low: Any, high: Any) -> str:
    """``[low, high]``; "" where a bound is None."""
    if low is None or high is None:
        return ""
    return f"[{num(low)}, {num(high)}]"


def ci_cell(prefix: str) -> Cell:
    """``[low, high]`` of ``<prefix>_ci_low/high``; "n/a" where the CI was asked for but is
    undefined (a group of one run), "" where it was not computed (no --stats)."""
    def cell(row: Record) -> str:
        low, high = row.get(f"{prefix}_ci_low"), row.get(f"{prefix}_ci_high")
        if f"{prefix}_ci_low" in row and (low is None or high is None):
            return "n/a"
        return ci_text(low, high)
    return cell


def success_ci(row: Record) -> str:
    """The success rate's Wilson CI as ``[low, high]``."""
    return ci_text(row["success_ci_low"], row["success_ci_high"])


def censored_text(key: str) -> Cell:
    """A KM median or ERT for the terminal: the number, '> budget' where the median lies
    beyond the budget, 'n/a' where no run reached the threshold."""
    def cell(row: Record) -> Any:
        if row.get(key) is not None:
            return row[key]
        if not row.get("successes"):
            return "n/a"
        return f"> {num(row.get('budget'))}"
    return cell


def named(key: str) -> Cell:
    """A group of a comparison by the setting that tells it apart where one does
    (``<key>_setting``), else its label."""
    return lambda row: row.get(f"{key}_setting") or row[key]


# ---------------------------------------------------------------------------------- LaTeX
def ci(key: str, low: str | None = None, high: str | None = None) -> Cell:
    """(estimate, low, high) of ``key`` (bounds ``<key>_ci_low/high`` unless named)."""
    low, high = low or f"{key}_ci_low", high or f"{key}_ci_high"
    return lambda r: (r.get(key), r.get(low), r.get(high))


def censored(key: str) -> Cell:
    """A KM median or ERT: the number, '> budget' where it lies beyond the budget, 'n/a' where
    no run reached the threshold."""
    def cell(r: Record) -> Any:
        if r.get(key) is not None:
            return r[key]
        if not r.get("successes"):
            return "n/a"
        return Bound("> ", r["budget"]) if r.get("budget") is not None else "n/a"
    return cell


def _setting_key(key: str) -> str:
    """The record key of the setting that names the group under ``key``
    (:func:`analysis.settings.name_groups`)."""
    return "setting" if key in ("group", "group_label") else f"{key}_setting"


def member(key: str) -> Cell:
    """A group by the setting that tells it apart (``mutation = 0.2``) where one does, else its
    label without its family (the table's section row names the family)."""
    def cell(r: Record) -> Any:
        if r.get(_setting_key(key)):
            return r[_setting_key(key)]
        label = str(r.get(key))
        family = str(r.get("family") or family_of(label))
        inside = family and label[:len(family) + 1] in (family + "/", family + "-")
        return label[len(family) + 1:] if inside else label
    return cell


def group_named(r: Record) -> str:
    """A group outside a family section: its label, or its family and the setting that tells
    it apart (``A2: mutation = 0.2``)."""
    label = str(r.get("group"))
    return f"{r.get('family') or family_of(label)}: {r['setting']}" if r.get("setting") else label


def speedup_cell(name: str) -> Cell:
    """A speedup cell from the report's numbers, in the meaning of stats.Estimate.text: 'at
    least <estimate>' only where the estimate itself is a speedup at the metric's limit
    (``floor_limited``), CI ends already capped at that limit, marked '(capped)'."""
    def cell(r: Record) -> Any:
        if r.get(f"speedup_{name}") == "n/a" or r.get(f"speedup_{name}_estimate") is None:
            return "n/a"
        est = r[f"speedup_{name}_estimate"]
        low, high = r.get(f"speedup_{name}_ci_low"), r.get(f"speedup_{name}_ci_high")
        if r.get(f"speedup_{name}_floor_limited"):
            return Bound("at least ", est)
        if not r.get(f"speedup_{name}_bounded", True):
            return Bound("> ", r.get(f"speedup_{name}_lower_bound"))
        if r.get(f"speedup_{name}_ci_capped") and low is not None and high is not None:
            return (est, low, high, "(capped)")
        return (est, low, high)
    return cell


def expression_latex(prefix: str, latex_text: str | None, env: str | None = None
                     ) -> str | None:
    """The expression as LaTeX math: sympy's simplified form where it agrees with the tree,
    else the tree's own (symreward.expr.to_latex, read with ``env``'s variables; None:
    CartPole's); None for a text that does not parse."""
    if latex_text:
        return latex_text
    from symreward.expr import to_latex

    try:
        return to_latex(parse_stored(prefix, env))
    except (AnalysisError, ValueError, TypeError):
        return None


def math(prefix_key: str, latex_key: str | None = None) -> Cell:
    """A math cell: the LaTeX of the record's ``latex_key`` where it has one, else of the tree
    ``prefix_key`` read with the variables of the record's ``env``
    (:func:`expression_latex`)."""
    return lambda r: expression_latex(r[prefix_key], r.get(latex_key) if latex_key else None,
                                      r.get("env"))


def join_run_env(records: Sequence[Record], fronts: Sequence[Record]) -> list[Record]:
    """Copies of ``records`` with the ``env`` of their run (``run_id``) where they name none,
    from records that do (the Pareto front's, one or more per evaluated run); the report's
    records stay as they are."""
    envs: Mapping[Any, Any] = {f["run_id"]: f["env"] for f in fronts if "env" in f}
    return [r if "env" in r or r.get("run_id") not in envs else {**r, "env": envs[r["run_id"]]}
            for r in records]


# ------------------------------------------------------------------------------ conditions
def present(key: str) -> Callable[[Sequence[Record]], bool]:
    """Where some record carries ``key`` (the env columns of stores beyond CartPole)."""
    return lambda records: any(key in r for r in records)


def first_has(key: str) -> Callable[[Sequence[Record]], bool]:
    """Where the first record carries ``key`` (the fitness components a store records)."""
    return lambda records: bool(records) and key in records[0]


def some(key: str) -> Callable[[Sequence[Record]], bool]:
    """Where some record's ``key`` is set (``setting``: some group is named by its settings)."""
    return lambda records: any(r.get(key) for r in records)


def beyond(key: str, default: str) -> Callable[[Sequence[Record]], bool]:
    """Where some record's ``key`` is not ``default`` (an environment beyond CartPole)."""
    return lambda records: any(r.get(key) != default for r in records)


# ---------------------------------------------------------------------------- LaTeX sections
def family_section(r: Record) -> str:
    """``family A2``: the record's family (of its ``group_label`` where it names none)."""
    return f"family {r.get('family') or family_of(str(r.get('group_label')))}"


def family_metric_section(r: Record) -> str:
    """``family C/X, metric trailing-100``."""
    return f"family {r.get('family')}, metric {r.get('metric')}"
