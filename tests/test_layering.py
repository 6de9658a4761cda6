"""Layers that run one way (issue 25, section 1): every import of the package points to its
own layer or a lower one, and no rooms import each other in a circle.

A room is a top-level part of the package: a subpackage (``symreward.rl``) or a module
(``symreward.config``); ``symreward`` itself is the package's ``__init__`` and ``cli`` the
checkout's top-level script. :data:`LAYERS` places every room, lowest first, once. The modules
are read with :mod:`ast`, nothing is imported: every ``import`` and ``from ... import``
anywhere in a file counts (module level, inside functions, under ``TYPE_CHECKING``), relative
ones resolved, and ``from pkg import mod`` names the module ``pkg.mod``. Importing a module
runs its parent packages' ``__init__`` too; that is not counted as an import of the parent
(else every module would import ``symreward``). Names loaded by ``importlib.import_module``
from strings (the env specs' ``params_class``) are not imports here.
"""

from __future__ import annotations

import ast
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Every room of the package, lowest layer first. A room may import rooms of its own layer and
#: of the layers below (within a layer only while no circle forms), never a higher one.
LAYERS: tuple[tuple[str, ...], ...] = (
    # 0: the expression language, the numbers every layer shares, the C kernels, the store's
    #    schema, output folders
    ("symreward.native", "symreward.expr", "symreward.hyperparams", "symreward.provenance",
     "symreward.presets", "symreward.fitness", "symreward.baselines", "symreward.schema",
     "symreward.folders"),
    # 1: the environments (and expressions over their variables), the store
    ("symreward.envs", "symreward.store"),
    # 2: the run config, the convergence metrics
    ("symreward.config", "symreward.convergence"),
    # 3: the trainers, the canonical keys, the trackers
    ("symreward.rl", "symreward.canonical", "symreward.tracking"),
    # 4: where candidates train
    ("symreward.backends",),
    # 5: the search, the training service (neither imports the other), the argument rules
    #    (their device check is the backends')
    ("symreward.search", "symreward.training", "symreward.arguments"),
    # 6: the thesis's experiments
    ("symreward.experiments",),
    # 7: the analysis, the benchmarks
    ("symreward.analysis", "symreward.bench"),
    # 8: the command line's commands, the Python API
    ("symreward.commands", "symreward.api"),
    # 9: the front doors
    ("symreward.cli", "symreward", "cli"),
)

#: Rooms of one layer that import each other in neither direction.
APART: tuple[tuple[str, str], ...] = (
    ("symreward.search", "symreward.training"),
)


@dataclass(frozen=True)
class Import:
    """One import statement's target: ``path:line`` in module ``source`` names ``target``."""

    path: Path
    line: int
    source: str
    target: str


def package_roots(root: Path = ROOT) -> dict[str, Path]:
    """Dotted package name -> its folder: ``symreward`` and what pyproject's ``package-dir``
    installs elsewhere (``symreward.analysis`` from ``analysis/``)."""
    tool = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    roots = {"symreward": root / "symreward"}
    roots.update({name: root / folder for name, folder in tool.get("package-dir", {}).items()})
    return roots


def find_modules(roots: dict[str, Path], scripts: dict[str, Path] | None = None
                 ) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under ``roots`` (a package's
    ``__init__.py`` is the package) and the top-level ``scripts``."""
    modules: dict[str, Path] = dict(scripts or {})
    for package, folder in roots.items():
        for path in sorted(folder.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            parts = path.relative_to(folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join((package, *parts))] = path
    return modules


def collect_imports(modules: dict[str, Path], prefixes: tuple[str, ...]) -> list[Import]:
    """Every import in ``modules`` of a module whose name is one of ``prefixes`` or under
    one."""
    out = []
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = ""
                if node.level:
                    parts = package.split(".")
                    if node.level - 1 >= len(parts) or not package:
                        raise ValueError(f"{path}:{node.lineno}: relative import beyond the "
                                         "top-level package")
                    base = ".".join(parts[:len(parts) - (node.level - 1)])
                module = ".".join(p for p in (base, node.module or "") if p)
                # ``from pkg import mod`` imports the module pkg.mod; other names come from pkg
                subs = [f"{module}.{a.name}" for a in node.names if f"{module}.{a.name}" in modules]
                targets = subs if len(subs) == len(node.names) else [module, *subs]
            else:
                continue
            out.extend(Import(path, node.lineno, name, t) for t in targets
                       if any(t == p or t.startswith(p + ".") for p in prefixes))
    return out


def room(module: str) -> str:
    """The room of a dotted module name: its first two parts (``symreward.rl`` for
    ``symreward.rl.ppo``), or the name itself when it has one part."""
    return ".".join(module.split(".")[:2])


def layer_of(layers: tuple[tuple[str, ...], ...]) -> dict[str, int]:
    """Room -> layer index; refuses a room placed twice."""
    out: dict[str, int] = {}
    for i, rooms in enumerate(layers):
        for r in rooms:
            if r in out:
                raise ValueError(f"{r} is placed on layers {out[r]} and {i}")
            out[r] = i
    return out


def unplaced_rooms(modules: dict[str, Path], imports: list[Import],
                   layers: tuple[tuple[str, ...], ...]) -> list[str]:
    """Rooms of modules or import targets that no layer places."""
    placed = layer_of(layers)
    found = {room(m) for m in modules} | {room(i.target) for i in imports}
    return sorted(found - placed.keys())


def upward_imports(imports: list[Import], layers: tuple[tuple[str, ...], ...],
                   root: Path) -> list[str]:
    """One line per import that points to a higher layer: ``file:line: room (layer i)
    imports target (room, layer j)``."""
    placed = layer_of(layers)
    out = []
    for i in imports:
        src, dst = room(i.source), room(i.target)
        if src == dst or src not in placed or dst not in placed:
            continue
        if placed[dst] > placed[src]:
            out.append(f"{i.path.relative_to(root)}:{i.line}: {src} (layer {placed[src]}) "
                       f"imports {i.target} ({dst}, layer {placed[dst]})")
    return out


def crossings(imports: list[Import], apart: tuple[tuple[str, str], ...], root: Path
              ) -> list[str]:
    """One line per import between two rooms that ``apart`` keeps apart."""
    pairs = {frozenset(p) for p in apart}
    return [f"{i.path.relative_to(root)}:{i.line}: {room(i.source)} imports {i.target}"
            for i in imports if frozenset((room(i.source), room(i.target))) in pairs]


def room_circles(imports: list[Import], root: Path) -> list[str]:
    """Each circle of rooms that import each other (rooms in order, then one import line of
    every arrow of it), or [] when the rooms' arrows form no circle."""
    arrows: dict[str, dict[str, Import]] = {}
    for i in imports:
        src, dst = room(i.source), room(i.target)
        if src != dst:
            arrows.setdefault(src, {}).setdefault(dst, i)
            arrows.setdefault(dst, {})
    # Tarjan's strongly connected components: every one of more than one room holds a circle
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(arrows[node]):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(arrows):
        if node not in index:
            visit(node)
    out = []
    for component in components:
        members = set(component)
        lines = [f"{i.path.relative_to(root)}:{i.line}: {src} imports {i.target}"
                 for src in component for dst, i in sorted(arrows[src].items()) if dst in members]
        out.append(" <-> ".join(component) + ": " + "; ".join(lines))
    return out


# ------------------------------------------------------------------------- the package's graph
MODULES = find_modules(package_roots(), {"cli": ROOT / "cli.py"})
IMPORTS = collect_imports(MODULES, ("symreward", "cli"))


def test_the_graph_is_read() -> None:
    """The reader finds the package, the analysis under its installed name, and imports of all
    kinds (module level, in functions, relative)."""
    assert {"symreward", "symreward.analysis", "symreward.analysis.stats", "symreward.rl.ppo",
            "cli"} <= MODULES.keys()
    targets = {(i.source, i.target) for i in IMPORTS}
    assert ("cli", "symreward.cli") in targets
    assert ("symreward.expr.parser", "symreward.expr.pset") in targets  # from .pset import
    assert any(s.startswith("symreward.analysis.") and t.startswith("symreward.analysis.")
               for s, t in targets)  # analysis/ read under its installed name
    assert ("symreward.search.preflight", "symreward.backends.resources") in targets  # in a function
    assert len(IMPORTS) > 300


def test_every_room_is_placed_on_a_layer() -> None:
    assert unplaced_rooms(MODULES, IMPORTS, LAYERS) == [], \
        "place these rooms in LAYERS (tests/test_layering.py)"


def test_no_import_points_to_a_higher_layer() -> None:
    upward = upward_imports(IMPORTS, LAYERS, ROOT)
    assert not upward, "imports that run back up:\n" + "\n".join(upward)


def test_the_search_and_the_training_service_stay_apart() -> None:
    across = crossings(IMPORTS, APART, ROOT)
    assert not across, "imports between rooms kept apart:\n" + "\n".join(across)


def test_rooms_import_each_other_in_no_circle() -> None:
    circles = room_circles(IMPORTS, ROOT)
    assert not circles, "rooms in a circle:\n" + "\n".join(circles)


# ------------------------------------------------------------------------ the checker itself
def _tree(tmp_path: Path, files: dict[str, str]) -> tuple[dict[str, Path], list[Import]]:
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    modules = find_modules({"pkg": tmp_path / "pkg", "pkg.side": tmp_path / "side"})
    return modules, collect_imports(modules, ("pkg",))


SMALL_LAYERS = (("pkg.low", "pkg.other"), ("pkg.high", "pkg.side"), ("pkg",))


def test_the_checker_names_an_upward_import_anywhere(tmp_path: Path) -> None:
    """Module level, in a function, relative and ``from pkg import mod``: each upward import is
    named with its file, line and both layers; downward ones pass."""
    modules, imports = _tree(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/low/__init__.py": "",
        "pkg/low/a.py": "import os\nimport pkg.high.b\n",
        "pkg/low/c.py": "def f():\n    from ..high import b\n    return b\n",
        "pkg/low/d.py": "from pkg import high\n",
        "pkg/low/e.py": "from . import a\nfrom pkg.other import z\n",
        "pkg/other.py": "",
        "pkg/high/__init__.py": "from pkg.low import a\n",
        "pkg/high/b.py": "from ..low.a import os\n",
        "side/__init__.py": "from . import s\n",
        "side/s.py": "from pkg.low import a\n",
    })
    assert {"pkg.low.a", "pkg.high", "pkg.side", "pkg.side.s"} <= modules.keys()
    assert unplaced_rooms(modules, imports, SMALL_LAYERS) == []
    assert upward_imports(imports, SMALL_LAYERS, tmp_path) == [
        "pkg/low/a.py:2: pkg.low (layer 0) imports pkg.high.b (pkg.high, layer 1)",
        "pkg/low/c.py:2: pkg.low (layer 0) imports pkg.high.b (pkg.high, layer 1)",
        "pkg/low/d.py:1: pkg.low (layer 0) imports pkg.high (pkg.high, layer 1)",
    ]
    # an arrow back up closes a circle with the arrows down (pkg.high imports pkg.low)
    assert room_circles(imports, tmp_path) == [
        "pkg.high <-> pkg.low: pkg/high/__init__.py:1: pkg.high imports pkg.low.a; "
        "pkg/low/a.py:2: pkg.low imports pkg.high.b"]


def test_the_checker_names_a_circle_and_an_unplaced_room(tmp_path: Path) -> None:
    modules, imports = _tree(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/low.py": "def f():\n    import pkg.other\n",
        "pkg/other.py": "from pkg import low\n",
        "pkg/high.py": "from pkg.new import x\n",
    })
    assert unplaced_rooms(modules, imports, SMALL_LAYERS) == ["pkg.new"]
    assert room_circles(imports, tmp_path) == [
        "pkg.low <-> pkg.other: pkg/low.py:2: pkg.low imports pkg.other; "
        "pkg/other.py:1: pkg.other imports pkg.low"]
    assert upward_imports(imports, SMALL_LAYERS, tmp_path) == []
    assert crossings(imports, (("pkg.other", "pkg.low"),), tmp_path) == [
        "pkg/low.py:2: pkg.low imports pkg.other", "pkg/other.py:1: pkg.other imports pkg.low"]


def test_a_room_placed_twice_is_refused() -> None:
    with pytest.raises(ValueError, match="pkg.a is placed on layers 0 and 1"):
        layer_of((("pkg.a",), ("pkg.a",)))
