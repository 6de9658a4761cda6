"""The Python API (symreward.api), through the README's example at a tiny size."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"

#: The README example's sizes, and the tiny ones this test runs instead.
TINY = {
    'quick=True': 'quick=True, overrides=["search.population=4", "search.generations=2", '
                  '"training.phases=2"]',
    'steps=100_000': 'steps=1024',
}


def readme_example() -> str:
    """The python block under the README's "Python API" heading."""
    text = README.read_text()
    section = text[text.index("## Python API"):]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match is not None, "README's Python API section has no python block"
    return match.group(1)


def tiny(code: str) -> str:
    for big, small in TINY.items():
        assert big in code, f"README example no longer has {big!r}"
        code = code.replace(big, small)
    return code


@pytest.mark.slow  # starts worker processes (the default backend on 2+ CPUs): ~40 s
def test_readme_example_runs(tmp_path: Path) -> None:
    script = tmp_path / "example.py"
    script.write_text(tiny(readme_example()))
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "study.db").is_file()
    assert any((tmp_path / "figures").glob("*.png"))
    lines = proc.stdout.splitlines()
    assert "run_id" in proc.stdout and "fitness" in proc.stdout
    assert any(re.search(r"\(0, (None|\d+), [0-9.]+\)", line) for line in lines), proc.stdout


def test_api_functions_are_lazy_and_keyword_only() -> None:
    code = ("import sys, inspect, symreward; assert 'torch' not in sys.modules; "
            "assert 'symreward.api' not in sys.modules; "
            "fs = [symreward.evolve, symreward.train, symreward.open_store, symreward.analyze]; "
            "ps = inspect.signature(symreward.evolve).parameters.values(); "
            "assert all(p.kind is p.KEYWORD_ONLY for p in ps); print('ok')")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr


def test_train_returns_one_result_per_seed() -> None:
    import symreward

    results = symreward.train(algo="ppo", env="CartPole", shaping="manual", steps=1024,
                              seeds=[3, 1], eval_every=0)
    assert [r.seed for r in results] == [1, 3]
    assert all(r.total_steps == 1024 for r in results)


def test_train_refuses_unknown_env() -> None:
    import symreward

    with pytest.raises(ValueError, match="did you mean 'HighGravity'"):
        symreward.train(env="HighGravty", steps=1024, seeds="0")


def test_open_store_reads_evaluations_as_dataframes(tmp_path: Path) -> None:
    import pandas as pd

    import symreward

    db = tmp_path / "s.db"
    study = symreward.evolve(db=db, quick=True, backend="inprocess",
                             overrides=["search.population=4", "search.generations=2",
                                        "training.phases=2"])
    store = symreward.open_store(db)
    assert isinstance(store.runs, pd.DataFrame) and isinstance(store.evaluations, pd.DataFrame)
    assert len(store.evaluations) == study.evaluations
    assert store.evaluations["fitness"].max() == pytest.approx(study.best["fitness"])
    report = symreward.analyze(db, stats=False, latex=tmp_path / "tables",
                               options={"semantic": False, "simplify": False})
    assert report["best_expressions"][0]["fitness"] == pytest.approx(study.best["fitness"])
    assert report["files"] and all(Path(f).is_file() for f in report["files"])
