"""Issue 25: the analysis stays in small modules. Read with :mod:`ast`, nothing imported: every
module but ``load.py`` imports its siblings relatively (``from .stats import ...``), none
imports more than :data:`MOST_SIBLINGS` of them (anywhere in the file, ``TYPE_CHECKING``
included) and no function is longer than :data:`MOST_LINES` lines."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ANALYSIS = Path(__file__).resolve().parents[1] / "analysis"
MODULES = sorted(p for p in ANALYSIS.glob("*.py") if p.name != "load.py")
#: The most sibling modules one module imports (the report composes two parts, each a few
#: sections; the command line's front door one module per command's need).
MOST_SIBLINGS = 7
#: The longest function, in lines (signature and docstring included).
MOST_LINES = 80


def _siblings(path: Path) -> tuple[set[str], list[int]]:
    """The sibling modules ``path`` imports, and the lines importing ``symreward.analysis``
    absolutely."""
    found, absolute = set(), []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.ImportFrom):
            if isinstance(node, ast.Import) and any(
                    a.name.startswith("symreward.analysis") for a in node.names):
                absolute.append(node.lineno)
            continue
        if node.level == 1:
            found.update([node.module.split(".")[0]] if node.module else
                         [a.name for a in node.names])
        elif (node.module or "").startswith("symreward.analysis"):
            absolute.append(node.lineno)
    return found - {path.stem}, absolute


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_siblings_are_imported_relatively_and_few(path: Path) -> None:
    siblings, absolute = _siblings(path)
    assert not absolute, f"{path.name}: absolute imports of symreward.analysis on {absolute}"
    assert siblings <= {p.stem for p in ANALYSIS.glob("*.py")}, path.name
    assert len(siblings) <= MOST_SIBLINGS, (path.name, sorted(siblings))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_no_function_is_long(path: Path) -> None:
    long = [(n.name, n.end_lineno - n.lineno + 1) for n in ast.walk(ast.parse(path.read_text()))
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
            and n.end_lineno - n.lineno + 1 > MOST_LINES]
    assert not long, (path.name, long)


def test_the_report_keeps_its_names() -> None:
    """What code outside the analysis imports from the report and the exports stays there."""
    from symreward.analysis import exports, report

    for name in ("build_report", "tables", "family_of", "is_baseline", "to_jsonable"):
        assert callable(getattr(report, name)), name
    for name in ("write_latex", "write_figures", "publication_tables", "slug"):
        assert callable(getattr(exports, name)), name
