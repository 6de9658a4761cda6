"""Issue 11, item 6: a corrupt checkpoint or crafted evaluation rows stop ``--resume`` with one
``Error:`` line (exit 2) naming the store, the run and what is wrong, never a traceback, and
leave the store as it was.

Each case starts from the same interrupted study (two of three generations committed, the run
marked failed), damages one thing in the store with plain SQL, then resumes through the CLI.
"""

from __future__ import annotations

import json
import sqlite3

import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.config import load_config
from symreward.search import SyntheticEvaluator, run_study

ARGS = ["--set", "search.population=8", "--set", "search.generations=3",
        "--set", "training.phases=4"]


class _StopAt(SyntheticEvaluator):
    """Trains like the synthetic evaluator until call ``stop``, which fails."""

    def __init__(self, stop: int, **kw) -> None:
        super().__init__(**kw)
        self.calls, self.stop = 0, stop

    def train(self, jobs):
        self.calls += 1
        if self.calls == self.stop:
            raise RuntimeError("interrupted")
        return super().train(jobs)


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """A store whose only run committed generations 0 and 1 of 3, then failed."""
    db = tmp_path_factory.mktemp("interrupted") / "s.db"
    cfg = load_config(overrides=[a for a in ARGS if a != "--set"])
    ev = _StopAt(3, phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)
    with pytest.raises(RuntimeError, match="interrupted"):
        run_study(cfg, db, kind="evolve", evaluator=ev)
    return db.read_bytes()


@pytest.fixture()
def synthetic(monkeypatch):
    def make(cfg):
        return SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)


def _copy(interrupted, tmp_path):
    db = tmp_path / "s.db"
    db.write_bytes(interrupted)
    return db


def _dump(db) -> dict[str, list]:
    conn = sqlite3.connect(db)
    try:
        return {t: conn.execute(f"SELECT * FROM {t} ORDER BY 1").fetchall()
                for t in ("runs", "evaluations", "generations", "checkpoints")}
    finally:
        conn.close()


def _state(db) -> dict:
    conn = sqlite3.connect(db)
    try:
        return json.loads(conn.execute("SELECT state_json FROM checkpoints").fetchone()[0])
    finally:
        conn.close()


def _write(db, sql: str, *args) -> None:
    conn = sqlite3.connect(db)
    try:
        with conn:
            conn.execute(sql, args)
    finally:
        conn.close()


def _resume(db):
    return CliRunner().invoke(main, ["evolve", "--db", str(db), *ARGS, "--resume"])


def _one_error_line(res, *needles: str) -> str:
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output, res.output
    errors = [line for line in res.stderr.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1, res.stderr
    for needle in needles:
        assert needle in errors[0], errors[0]
    return errors[0]


def _set_key(path: list, value):
    def edit(state: dict) -> dict:
        node = state
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = value
        return state
    return edit


def _drop_key(key: str):
    def edit(state: dict) -> dict:
        del state[key]
        return state
    return edit


CHECKPOINTS = {
    "bad JSON": "{\"format\": 1, \"rng\": ",
    "5000-deep nesting": "[" * 5000 + "]" * 5000,
    "deep nesting inside": "{\"format\": 1, \"rng\": " + "[" * 5000 + "]" * 5000 + "}",
    "not an object": "[1, 2, 3]",
    "missing rng": _drop_key("rng"),
    "missing population": _drop_key("population"),
    "missing generation": _drop_key("generation"),
    "rng not an object": _set_key(["rng"], "abc"),
    "python state too short": _set_key(["rng", "python", 1], [1, 2, 3]),
    "python state word too large": _set_key(["rng", "python", 1, 0], 2**40),
    "python state wrong version": _set_key(["rng", "python", 0], "3"),
    "numpy generator unknown": _set_key(["rng", "numpy", "bit_generator"], "PCG64"),
    "numpy key wrong type": _set_key(["rng", "numpy", "state", "key"], "abc"),
    "numpy pos negative": _set_key(["rng", "numpy", "state", "pos"], -1),
    "population not a list": _set_key(["population"], "abc"),
    "population too short": lambda s: _set_key(["population"], s["population"][:3])(s),
    "member not an object": _set_key(["population", 0], ["abs(x)", 1.0, 1]),
    "member eval_id a string": _set_key(["population", 0, "eval_id"], "x"),
    "member eval_id a bool": _set_key(["population", 0, "eval_id"], True),
    "member fitness a string": _set_key(["population", 0, "fitness"], "high"),
    "member fitness missing": lambda s: (s["population"][0].pop("fitness"), s)[1],
    "member expr not an expression": _set_key(["population", 0, "expr"],
                                              "__import__('os').system('true')"),
    "member expr a number": _set_key(["population", 0, "expr"], 5),
    "generation a string": _set_key(["generation"], "1"),
    "generation disagrees": _set_key(["generation"], 0),
    "kind disagrees": _set_key(["kind"], "random"),
}


@pytest.mark.parametrize("case", list(CHECKPOINTS))
def test_corrupt_checkpoint_is_one_error_line(interrupted, tmp_path, synthetic, case) -> None:
    db = _copy(interrupted, tmp_path)
    edit = CHECKPOINTS[case]
    text = edit if isinstance(edit, str) else json.dumps(edit(_state(db)))
    _write(db, "UPDATE checkpoints SET state_json = ?", text)
    before = _dump(db)
    res = _resume(db)
    _one_error_line(res, str(db), "run 1", "checkpoint")
    assert _dump(db) == before


def test_corrupt_checkpoint_message_says_what_is_wrong(interrupted, tmp_path, synthetic) -> None:
    db = _copy(interrupted, tmp_path)
    state = _state(db)
    state["population"][2]["expr"] = "add(x, __import__)"
    _write(db, "UPDATE checkpoints SET state_json = ?", json.dumps(state))
    line = _one_error_line(_resume(db), "population[2]", "__import__")
    assert "unknown name" in line


@pytest.mark.parametrize(("column", "value", "needle"), [
    ("components_json", "[1, 2]", "components_json"),
    ("components_json", "{\"performance\": \"x\"}", "components_json"),
    ("curve_json", "{not json", "curve_json"),
    ("fitness", "abc", "fitness"),
    ("train_seed", "big", "train_seed"),
])
def test_crafted_evaluation_columns_are_one_error_line(interrupted, tmp_path, synthetic, column,
                                                       value, needle) -> None:
    """Every trained evaluation damaged: the resumed generation reuses some of them."""
    db = _copy(interrupted, tmp_path)
    _write(db, f"UPDATE evaluations SET {column} = ? WHERE trained = 1", value)
    before = _dump(db)
    res = _resume(db)
    _one_error_line(res, str(db), needle)
    assert _dump(db) == before


def test_crafted_config_json_is_one_error_line(interrupted, tmp_path, synthetic) -> None:
    db = _copy(interrupted, tmp_path)
    _write(db, "UPDATE runs SET config_json = '{not json'")
    _one_error_line(_resume(db), str(db), "config_json")
