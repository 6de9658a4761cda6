"""Imports between the modules that once formed circles run one way only, and the names that
moved down stay importable from where they were."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import symreward

ROOT = Path(symreward.__file__).parent

#: (module file, module it must not import, anywhere: top level, functions or TYPE_CHECKING).
ONE_WAY = [
    ("backends/inprocess.py", "symreward.search.evaluation"),
    ("backends/jobs.py", "symreward.search"),
    ("experiments/validity.py", "symreward.experiments.runner"),
    ("experiments/setup.py", "symreward.experiments.runner"),
    ("experiments/setup.py", "symreward.experiments.validity"),
    ("bench/parallel.py", "symreward.bench.training"),
    ("bench/workload.py", "symreward.bench.training"),
    ("bench/workload.py", "symreward.bench.parallel"),
]


def _imported_modules(path: Path) -> set[str]:
    """Every module named by an import statement anywhere in ``path``."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize(("module", "forbidden"), ONE_WAY)
def test_imports_run_one_way(module: str, forbidden: str) -> None:
    imported = _imported_modules(ROOT / module)
    assert not {m for m in imported if m == forbidden or m.startswith(forbidden + ".")}


def test_moved_names_are_the_same_objects_at_their_old_paths() -> None:
    import symreward.backends.jobs as jobs
    import symreward.experiments.runner as runner
    import symreward.experiments.setup as setup
    import symreward.bench.training as bench
    import symreward.bench.workload as workload
    import symreward.search as search
    import symreward.search.evaluation as evaluation

    for name in ("TrainJob", "rl_config_of", "shaping_clip_of"):
        assert getattr(evaluation, name) is getattr(jobs, name)
    assert search.TrainJob is jobs.TrainJob
    assert runner.ExperimentContext is setup.ExperimentContext
    assert runner._search_config is setup.search_config
    assert bench.bench_agents is workload.bench_agents
    assert bench.bench_config is workload.bench_config
