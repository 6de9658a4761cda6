"""``symreward evolve`` / ``random-search`` through click's CliRunner and one real subprocess."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys

import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.search import SyntheticEvaluator

SMALL = ["--set", "search.population=8", "--set", "search.generations=3",
         "--set", "training.phases=4"]


@pytest.fixture()
def synthetic(monkeypatch):
    def make(cfg):
        return SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)


def invoke(*args: str):
    return CliRunner().invoke(main, list(args))


def test_json_output(tmp_path, synthetic) -> None:
    db = tmp_path / "s.db"
    res = invoke("evolve", "--db", str(db), *SMALL, "--runs", "2", "--json",
                 "--seed-expr", "sub(1, abs(theta))")
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["evaluations"] == 8 * 3 * 2
    assert 0 <= data["reused"] < data["evaluations"]
    assert set(data["best"]) >= {"expr", "simplified", "fitness"}
    best = sqlite3.connect(db).execute("SELECT expr, MAX(fitness) FROM evaluations").fetchone()
    assert (data["best"]["expr"], data["best"]["fitness"]) == best
    assert [r["seed"] for r in data["runs"]] == [42, 43]


def test_text_output_and_random_search(tmp_path, synthetic) -> None:
    db = tmp_path / "s.db"
    res = invoke("random-search", "--db", str(db), *SMALL)
    assert res.exit_code == 0, res.output
    assert "random: 1 run, 24 evaluations" in res.stdout
    assert "  expr:       " in res.stdout and "  simplified: " in res.stdout
    kinds = sqlite3.connect(db).execute("SELECT DISTINCT kind FROM runs").fetchall()
    assert kinds == [("random",)]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--set", "search.popsize=3"], "unknown config key 'search.popsize'"),
        (["--set", "search.mutation=2"], "config key 'search.mutation'"),
        (["--env", "MoonGravity"], "unknown environment 'MoonGravity'"),
        (["--seed-expr", "add(x, __import__)"], "config key 'search.seed_exprs[0]'"),
        (["--resume"], "no store at"),
        (["--db", "nowhere/s.db"], "directory 'nowhere' does not exist"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(tmp_path, synthetic, args, needle) -> None:
    db = tmp_path / "s.db"
    res = invoke("evolve", "--db", str(db), *SMALL, *args)
    assert res.exit_code == 2, res.output
    assert needle in res.stderr and "Traceback" not in res.output
    assert not db.exists()


def test_bad_config_file(tmp_path, synthetic) -> None:
    path = tmp_path / "c.toml"
    path.write_text("[search]\npopulation = 'many'\n")
    res = invoke("evolve", "--db", str(tmp_path / "s.db"), "--config", str(path))
    assert res.exit_code == 2 and "config key 'search.population'" in res.stderr


def test_existing_store_rules(tmp_path, synthetic) -> None:
    db = tmp_path / "s.db"
    assert invoke("evolve", "--db", str(db), *SMALL).exit_code == 0
    before = db.read_bytes()
    res = invoke("evolve", "--db", str(db), *SMALL)
    assert res.exit_code == 2 and "pass --resume" in res.stderr
    res = invoke("evolve", "--db", str(db), *SMALL, "--set", "search.tournament=3", "--resume")
    assert res.exit_code == 2 and "search.tournament: stored 5, given 3" in res.stderr
    assert db.read_bytes() == before
    res = invoke("evolve", "--db", str(db), *SMALL, "--resume", "--json")
    assert res.exit_code == 0 and json.loads(res.stdout)["evaluations"] == 24
    # a random search of the same group may live beside the evolution runs
    assert invoke("random-search", "--db", str(db), *SMALL).exit_code == 0


def test_not_a_store(tmp_path, synthetic) -> None:
    db = tmp_path / "s.db"
    db.write_text("hello")
    res = invoke("evolve", "--db", str(db), *SMALL)
    assert res.exit_code == 2 and "not a symreward store" in res.stderr
    assert db.read_text() == "hello"


def test_end_to_end_real_training(tmp_path) -> None:
    """Real PPO through the installed entry point: 4 x 2 evaluations of 2 phases."""
    db = tmp_path / "real.db"
    cmd = [sys.executable, "-c", "from cli import main; main()", "evolve", "--db", str(db),
           "--set", "search.population=4", "--set", "search.generations=2",
           "--set", "training.phases=2", "--json"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONHASHSEED": "0"})
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert data["evaluations"] == 8
    conn = sqlite3.connect(db)
    curve = json.loads(conn.execute("SELECT curve_json FROM evaluations WHERE trained=1 LIMIT 1")
                       .fetchone()[0])
    assert curve["steps"] == [512, 1024] and all(v > 0 for v in curve["mean_length"])
    assert conn.execute("SELECT status FROM runs").fetchall() == [("finished",)]
