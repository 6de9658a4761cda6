"""The environments and the expression language import each other one way only: data classes
and reserved names at the bottom, the name resolver above them, the gymnasium adapter above
those, the DEAP primitive set on top; and the names that moved down stay importable from where
they were."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import symreward

ROOT = Path(symreward.__file__).parent
PACKAGES = ("envs", "expr")

#: (module file, module it must not import, anywhere: top level, functions or TYPE_CHECKING).
ONE_WAY = [
    ("envs/adapter.py", "symreward.envs.spec"),
    ("envs/adapter.py", "symreward.envs.builtin"),
    ("envs/adapter.py", "symreward.envs.params"),
    ("envs/adapter.py", "symreward.envs.cartpole"),
    ("envs/adapter.py", "symreward.expr.pset"),
    ("envs/params.py", "symreward.envs.spec"),
    ("envs/params.py", "symreward.envs.builtin"),
    ("envs/params.py", "symreward.envs.envspec"),
    ("envs/envspec.py", "symreward.envs.spec"),
    ("envs/envspec.py", "symreward.envs.builtin"),
    ("envs/envspec.py", "symreward.envs.adapter"),
    ("envs/builtin.py", "symreward.envs.spec"),
    ("envs/builtin.py", "symreward.envs.adapter"),
    ("envs/classic.py", "symreward.envs"),
    ("expr/names.py", "symreward"),
    ("expr/primitives.py", "symreward.envs"),
]


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported_modules(path: Path) -> set[str]:
    """Every module named by an import statement anywhere in ``path`` (relative ones resolved;
    ``from pkg import mod`` names ``pkg.mod`` too)."""
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            module = ".".join(p for p in (base, node.module or "") if p)
            names.add(module)
            names.update(f"{module}.{a.name}" for a in node.names)
    return names


def _graph() -> dict[str, set[str]]:
    """Module -> the modules of :data:`PACKAGES` it imports (package ``__init__`` files, which
    only hand names on, left out)."""
    files = {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).glob("*.py")
             if p.name != "__init__.py"}
    return {name: _imported_modules(path) & files.keys() - {name} for name, path in files.items()}


def _find_cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import circle of ``graph`` (its modules in order), or []."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str]:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return []

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return []


@pytest.mark.parametrize(("module", "forbidden"), ONE_WAY)
def test_imports_run_one_way(module: str, forbidden: str) -> None:
    imported = _imported_modules(ROOT / module)
    assert not {m for m in imported if m == forbidden or m.startswith(forbidden + ".")}


def test_envs_and_expr_have_no_import_circle() -> None:
    graph = _graph()
    assert "symreward.envs.spec" in graph and "symreward.expr.pset" in graph
    assert _find_cycle(graph) == []


def test_the_cycle_finder_sees_a_circle() -> None:
    assert _find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": {"b"}, "b": set()}) == []


def test_moved_names_are_the_same_objects_at_their_old_paths() -> None:
    import symreward.envs as envs
    import symreward.envs.adapter as adapter
    import symreward.envs.builtin as builtin
    import symreward.envs.envspec as envspec
    import symreward.envs.spec as spec
    import symreward.expr.names as names
    import symreward.expr.pset as pset

    assert spec.EnvSpec is envspec.EnvSpec is envs.EnvSpec
    assert spec.MEASURES is envspec.MEASURES
    for name in ("CARTPOLE", "MOUNTAINCAR", "ACROBOT", "ENV_SPECS", "builtin_spec"):
        assert getattr(spec, name) is getattr(builtin, name)
    assert envs.resolve_env is spec.resolve_env
    assert envs.resolve_env("HighGravity")[0] == "HighGravity"
    assert pset.ACTION_NAME is names.ACTION_NAME and pset.ERC_NAME is names.ERC_NAME
    assert adapter.GYM_PREFIX == "gym:" and callable(adapter.registered_id)
    assert set(spec.__all__) <= set(dir(spec))
