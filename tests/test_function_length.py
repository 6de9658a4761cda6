"""Issue 25: no function of the package is longer than :data:`MOST_LINES` lines. Read with
:mod:`ast`, nothing imported: every function and method (nested ones too) of every module under
``symreward/``, from its ``def`` (decorators aside) to its last line, docstring included.
``symreward/analysis`` (the repository's ``analysis/``, installed under that name) is left to
tests/test_analysis_layout.py, which checks the same limit there."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "symreward"
#: The longest function, in lines (signature and docstring included).
MOST_LINES = 80


def _modules() -> list[Path]:
    """Every module of the package but those of ``symreward/analysis``."""
    return sorted(p for p in PACKAGE.rglob("*.py")
                  if p.relative_to(PACKAGE).parts[0] != "analysis")


def _lengths(path: Path) -> list[tuple[str, int]]:
    """``(qualified name, lines)`` of every function and method in ``path``."""
    found: list[tuple[str, int]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}{child.name}"
                found.append((name, child.end_lineno - child.lineno + 1))
                visit(child, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(path.read_text(), filename=str(path)), "")
    return found


def _too_long(limit: int) -> list[str]:
    """``"file: function (N lines)"`` for every function over ``limit`` lines."""
    return [f"{path.relative_to(ROOT).as_posix()}: {name} ({lines} lines)"
            for path in _modules() for name, lines in _lengths(path) if lines > limit]


def test_no_function_is_longer_than_the_limit() -> None:
    long = _too_long(MOST_LINES)
    assert not long, f"functions over {MOST_LINES} lines:\n" + "\n".join(long)


def test_the_check_reads_the_package() -> None:
    """The modules are found (the analysis's left out) and the lengths seen: at a low limit the
    check names functions, methods and nested functions with their modules."""
    modules = _modules()
    assert len(modules) > 50, modules
    assert PACKAGE / "rl" / "ppo.py" in modules
    assert not any("analysis" == p.relative_to(PACKAGE).parts[0] for p in modules)
    names = dict(_lengths(PACKAGE / "rl" / "dqn.py"))
    assert "_Replay.add" in names and names["train_dqn"] > 5
    assert any(line.startswith("symreward/rl/ppo.py: _train (") for line in _too_long(20))
