"""Issue 22 (hardening, second round): refusals change nothing, crafted inputs do not crash.

1. ``--resume`` refusing a crafted checkpoint or crafted evaluations leaves the store byte for
   byte as it was (the .db file and its -wal), also when the run it refuses is still marked
   ``running`` (a killed process) and other runs of the study could have continued first.
2. A non-empty file that is not a symreward store is refused by every command that opens a
   store, for writing or reading, and left as it was (SQLite takes a file shorter than its
   header for an empty database, so a writer used to build a new store over a 1-byte file).
3. ``inspect`` and ``analyze`` refuse, with one ``Error:`` line naming table, row and column,
   a stored ``env_spec.variables`` that is no identifier, a crafted ``curve_json``, an unknown
   ``operator`` and a size or depth below what a tree can have.
4. The ``--resume`` hint for a stored env that names a module says that module is imported.
5. ``train --db`` refuses a store whose run configs ``evolve`` refuses, before it writes.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3
import sys
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

import analysis_fixtures as F
import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.config import load_config
from symreward.search import SyntheticEvaluator, run_study
from symreward.store import Store, StoreError

SMALL = ["--set", "search.population=8", "--set", "search.generations=3",
         "--set", "training.phases=4"]
TWO_RUNS = [*SMALL, "--set", "runs=2"]
FAST = ["--no-simplify", "--no-semantic", "--resamples", "100"]
DEEP = "[" * 5000 + "]" * 5000


def invoke(*args: str) -> Any:
    return CliRunner().invoke(main, list(args))


def one_error_line(res: Any, *needles: str) -> str:
    """Exit code 2, no traceback, exactly one ``Error:`` line on stderr, holding ``needles``."""
    assert res.exit_code == 2, (res.output, repr(res.exception))
    assert "Traceback" not in res.output, res.output
    errors = [line for line in res.stderr.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1, res.stderr
    for needle in needles:
        assert needle in errors[0], (needle, errors[0])
    return errors[0]


def hashes(db: Path) -> dict[str, str]:
    """sha256 of the store and of the SQLite files beside it that exist."""
    files = [db, *(db.with_name(db.name + s) for s in ("-wal", "-journal"))]
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in files if p.exists()}


def execute(db: Path, sql: str, *args: Any) -> None:
    conn = sqlite3.connect(db)
    try:
        with conn:
            conn.execute(sql, args)
    finally:
        conn.close()


def query(db: Path, sql: str) -> list[tuple]:
    conn = sqlite3.connect(db)  # closed last, it leaves no -wal behind (mode=ro would)
    try:
        return conn.execute(sql).fetchall()
    finally:
        conn.close()


@pytest.fixture()
def synthetic(monkeypatch: pytest.MonkeyPatch) -> None:
    def make(cfg: Any) -> SyntheticEvaluator:
        return SyntheticEvaluator(phase_steps=cfg.training.phase_steps,
                                  n_phases=cfg.training.phases)

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)


# -- 1: a refused --resume writes nothing --------------------------------------------------------


class _StopAt(SyntheticEvaluator):
    def __init__(self, stop: int, **kw: Any) -> None:
        super().__init__(**kw)
        self.calls, self.stop = 0, stop

    def train(self, jobs: Any) -> Any:
        self.calls += 1
        if self.calls == self.stop:
            raise RuntimeError("killed")
        return super().train(jobs)


@pytest.fixture(scope="module")
def killed(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """Two runs of three generations: run 1 finished, run 2 committed generations 0 and 1 and
    was killed, so it is still marked ``running``."""
    db = tmp_path_factory.mktemp("killed") / "s.db"
    cfg = load_config(overrides=[a for a in TWO_RUNS if a != "--set"])
    ev = _StopAt(6, phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)
    with pytest.raises(RuntimeError, match="killed"):
        run_study(cfg, db, kind="evolve", evaluator=ev)
    execute(db, "UPDATE runs SET status = 'running' WHERE run_id = 2")  # as SIGKILL leaves it
    assert query(db, "SELECT run_id, status, (SELECT COUNT(*) FROM generations g"
                     " WHERE g.run_id = r.run_id) FROM runs r") == [
        (1, "finished", 3), (2, "running", 2)]
    assert not Path(f"{db}-wal").exists()
    return db.read_bytes()


def _state(db: Path, run_id: int) -> dict:
    (text,), = query(db, f"SELECT state_json FROM checkpoints WHERE run_id = {run_id}")
    return json.loads(text)


def _set(path: list, value: Any):
    def edit(state: dict) -> dict:
        node = state
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = value
        return state
    return edit


#: case -> (run whose checkpoint is crafted, new state_json text or an edit of the state)
CHECKPOINTS: dict[str, tuple[int, Any]] = {
    "bad JSON": (2, '{"format": 1, "rng": '),
    "deeply nested": (2, DEEP),
    "not an object": (2, "[1, 2, 3]"),
    "member fitness of the wrong type": (2, _set(["population", 0, "fitness"], "high")),
    "member eval_id of the wrong type": (2, _set(["population", 1, "eval_id"], True)),
    "population of the wrong size": (2, lambda s: _set(["population"], s["population"][:3])(s)),
    "python RNG state of the wrong shape": (2, _set(["rng", "python", 1], [1, 2, 3])),
    "numpy RNG key of the wrong type": (2, _set(["rng", "numpy", "state", "key"], "abc")),
    "member expr not an expression": (2, _set(["population", 0, "expr"],
                                              "__import__('os').system('true')")),
    "member eval_id of another run": (2, _set(["population", 0, "eval_id"], 1)),
    "checkpoint of an earlier generation": (2, "earlier"),
    "no checkpoint": (2, None),
    "finished run's checkpoint": (1, _set(["rng", "numpy", "state", "pos"], -1)),
}


@pytest.mark.parametrize("case", list(CHECKPOINTS))
def test_a_refused_checkpoint_leaves_the_store_byte_for_byte(killed: bytes, tmp_path: Path,
                                                             synthetic: None, case: str) -> None:
    db = tmp_path / "s.db"
    db.write_bytes(killed)
    run_id, edit = CHECKPOINTS[case]
    if edit is None:
        execute(db, "DELETE FROM checkpoints WHERE run_id = ?", run_id)
    elif edit == "earlier":  # generation 0's row and state, while generation 1 is committed
        state = _set(["generation"], 0)(_state(db, run_id))
        execute(db, "UPDATE checkpoints SET generation = 0, state_json = ? WHERE run_id = ?",
                json.dumps(state), run_id)
    else:
        text = edit if isinstance(edit, str) else json.dumps(edit(_state(db, run_id)))
        execute(db, "UPDATE checkpoints SET state_json = ? WHERE run_id = ?", text, run_id)
    before = hashes(db)
    one_error_line(invoke("evolve", "--db", str(db), *TWO_RUNS, "--resume"), str(db),
                   f"run {run_id}", "checkpoint")
    assert hashes(db) == before
    assert query(db, "SELECT status FROM runs ORDER BY run_id") == [("finished",), ("running",)]


@pytest.mark.parametrize(("column", "value"), [
    ("fitness", "abc"),
    ("train_seed", "big"),
    ("components_json", "[1, 2]"),
    ("curve_json", "{not json"),
    ("curve_json", DEEP),
])
@pytest.mark.parametrize("status", ["running", "failed"])
def test_refused_evaluations_leave_the_store_byte_for_byte(killed: bytes, tmp_path: Path,
                                                           synthetic: None, column: str,
                                                           value: str, status: str) -> None:
    """One trained evaluation of the finished run 1 is crafted: refused before run 2 (which
    might reuse it) changes its status or anything else."""
    db = tmp_path / "s.db"
    db.write_bytes(killed)
    execute(db, f"UPDATE evaluations SET {column} = ? WHERE eval_id ="
                " (SELECT MAX(eval_id) FROM evaluations WHERE run_id = 1 AND trained = 1)", value)
    execute(db, "UPDATE runs SET status = ? WHERE run_id = 2", status)
    before = hashes(db)
    one_error_line(invoke("evolve", "--db", str(db), *TWO_RUNS, "--resume"), str(db), column,
                   "evaluation")
    assert hashes(db) == before
    assert query(db, "SELECT status FROM runs WHERE run_id = 2") == [(status,)]


def test_an_intact_store_still_resumes(killed: bytes, tmp_path: Path, synthetic: None) -> None:
    db = tmp_path / "s.db"
    db.write_bytes(killed)
    res = invoke("evolve", "--db", str(db), *TWO_RUNS, "--resume", "--json")
    assert res.exit_code == 0, res.output
    assert query(db, "SELECT status FROM runs ORDER BY run_id") == [("finished",), ("finished",)]


def commit_to_wal_only(db: Path, sql: str, *args: Any) -> None:
    """Commit ``sql`` to ``db`` so that it lies in its -wal only, not yet checkpointed into the
    file: what a writer killed between its last commit and its checkpoint leaves."""
    src = db.with_name(f"writer-{db.name}")
    shutil.copy(db, src)
    writer = sqlite3.connect(src, isolation_level=None)
    try:
        writer.execute("PRAGMA wal_autocheckpoint = 0")
        writer.execute(sql, args)
        for side in ("", "-wal", "-shm"):
            shutil.copy(f"{src}{side}", f"{db}{side}")
    finally:
        writer.close()
    for side in ("", "-wal", "-shm"):
        Path(f"{src}{side}").unlink(missing_ok=True)
    assert Path(f"{db}-wal").stat().st_size > 0


#: case -> (the crafted change, committed to the -wal only; the command; what its line names)
PENDING = {
    "checkpoint": ("UPDATE checkpoints SET state_json = '[1]' WHERE run_id = 2",
                   ["evolve", *TWO_RUNS, "--resume"], "checkpoint"),
    "evaluation": ("UPDATE evaluations SET fitness = 'abc' WHERE eval_id = 5",
                   ["evolve", *TWO_RUNS, "--resume"], "fitness"),
    "config differs": ("UPDATE runs SET status = 'failed' WHERE run_id = 2",
                       ["evolve", *TWO_RUNS, "--set", "search.mutation=0.5", "--resume"],
                       "differs"),
    "config not JSON, train": ("UPDATE runs SET config_json = '{oops' WHERE run_id = 1",
                               ["train", "--steps", "512", "--seeds", "0"], "config_json"),
}


@pytest.mark.parametrize("case", list(PENDING))
def test_a_refusal_leaves_a_pending_wal_as_it_was(killed: bytes, tmp_path: Path,
                                                  synthetic: None, case: str) -> None:
    """A writer that is refused closes while a read-only connection holds the store, so SQLite
    does not checkpoint the log a killed writer left into the file."""
    db = tmp_path / "s.db"
    db.write_bytes(killed)
    sql, command, needle = PENDING[case]
    commit_to_wal_only(db, sql)
    before = hashes(db)
    assert set(before) == {"s.db", "s.db-wal"}
    one_error_line(invoke(*command, "--db", str(db)), needle)
    assert hashes(db) == before


def test_a_resume_that_writes_checkpoints_the_log_as_before(killed: bytes, tmp_path: Path,
                                                            synthetic: None) -> None:
    db = tmp_path / "s.db"
    db.write_bytes(killed)
    commit_to_wal_only(db, "UPDATE runs SET status = 'failed' WHERE run_id = 2")
    res = invoke("evolve", "--db", str(db), *TWO_RUNS, "--resume")
    assert res.exit_code == 0, res.output
    assert not Path(f"{db}-wal").exists()  # the last writer closed it cleanly
    assert query(db, "SELECT status FROM runs ORDER BY run_id") == [("finished",), ("finished",)]


# -- 2: a file that is not a store is refused everywhere, left as it was --------------------------


FOREIGN = {"one byte": b"x", "a prefix of the header": b"SQLite", "notes": b"my notes\n"}
COMMANDS = {
    "evolve": ["evolve", *SMALL],
    "random-search": ["random-search", *SMALL],
    "train": ["train", "--steps", "512", "--seeds", "0"],
    "experiment run": ["experiment", "run", "A1"],
}


def _listing(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("content", list(FOREIGN))
@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_foreign_file_is_refused_by_every_writer(tmp_path: Path, synthetic: None, command: str,
                                                   content: str) -> None:
    db = tmp_path / "notes.db"
    db.write_bytes(FOREIGN[content])
    before = _listing(tmp_path)
    one_error_line(invoke(*COMMANDS[command], "--db", str(db)), "not a symreward store")
    assert _listing(tmp_path) == before  # no store built over it, nothing beside it


@pytest.mark.parametrize("content", list(FOREIGN))
def test_a_foreign_file_is_refused_by_every_reader(tmp_path: Path, content: str) -> None:
    db = tmp_path / "notes.db"
    db.write_bytes(FOREIGN[content])
    before = _listing(tmp_path)
    one_error_line(invoke("inspect", str(db)), "not a symreward store")
    one_error_line(invoke("analyze", str(db), *FAST), "not a symreward store")
    with pytest.raises(StoreError, match="not a symreward store"):
        Store.inspect(db)
    with pytest.raises(StoreError, match="not a symreward store"):
        Store.open(db, create=True)
    assert _listing(tmp_path) == before


def test_an_empty_file_is_still_made_a_store(tmp_path: Path, synthetic: None) -> None:
    """What an interrupted creation left (0 bytes) is finished, as before."""
    db = tmp_path / "s.db"
    db.write_bytes(b"")
    assert invoke("evolve", "--db", str(db), *SMALL).exit_code == 0
    assert [r.kind for r in Store.inspect(db)] == ["evolve"]


# -- 3: crafted values the analysis used to print or crash on ------------------------------------


def _gym_store(path: Path, variables: Any) -> Path:
    """One evolve run of an adapted gymnasium environment whose stored spec record lists
    ``variables``, with two evaluations over o1."""
    conn = F.create_store(path)
    record = {"id": "SymrewardHardeningToy-v0", "variables": variables, "low": [-1.0, -1.0],
              "high": [1.0, 1.0],
              "actions": 2, "measure": "return", "threshold": 1.0, "episode_limit": 40}
    run = F.add_run(conn, env="gym:SymrewardHardeningToy-v0")
    conn.execute("UPDATE runs SET config_json = ? WHERE run_id = ?",
                 (json.dumps({"env": "SymrewardHardeningToy-v0", "env_spec": record}), run))
    ids = [F.add_evaluation(conn, run, generation=0, idx=i, expr=e, fitness=f)
           for i, (e, f) in enumerate([("o1", 1.0), ("add(o1, 1)", 2.0)])]
    F.add_generation(conn, run, 0, ids)
    conn.commit()
    conn.close()
    return path


def _refused_by_both(db: Path, *needles: str) -> None:
    before = db.read_bytes()
    one_error_line(CliRunner().invoke(main, ["inspect", str(db), "--no-simplify"]), *needles)
    one_error_line(CliRunner().invoke(main, ["analyze", str(db), "--json", *FAST]), *needles)
    assert db.read_bytes() == before
    wal = db.with_name(db.name + "-wal")  # a read-only reader may leave SQLite's empty log
    assert not wal.exists() or wal.stat().st_size == 0


@pytest.mark.parametrize("variables", [
    ["\\input{/etc/passwd}", "o1"], ["o0", "import"], ["o0", "add"], ["o0", "o0"], ["o0", 5],
    "o0, o1", ["o0", "action"],
])
def test_stored_variables_that_are_no_identifiers_are_refused(tmp_path: Path,
                                                              variables: Any) -> None:
    db = _gym_store(tmp_path / "s.db", variables)
    _refused_by_both(db, "runs.config_json of row run_id=1", "env_spec")


def test_a_stored_record_with_identifiers_is_still_read(tmp_path: Path) -> None:
    db = _gym_store(tmp_path / "s.db", ["o0", "o1"])
    res = CliRunner().invoke(main, ["inspect", str(db), "--no-simplify"])
    assert res.exit_code == 0, res.output
    assert "raw:        add(o1, 1)" in res.output


def _cartpole_store(path: Path) -> Path:
    conn = F.create_store(path)
    run = F.add_run(conn)
    ids = [F.add_evaluation(conn, run, generation=0, idx=i, expr=e, fitness=f)
           for i, (e, f) in enumerate([("x", 1.0), ("mul(theta, theta)", 3.0), ("sub(x, x)", 2.0)])]
    F.add_generation(conn, run, 0, ids)
    conn.commit()
    conn.close()
    return path


@pytest.mark.parametrize(("column", "value", "expected"), [
    ("curve_json", DEEP, "a JSON object of lists of finite numbers"),
    ("curve_json", '{"a": ' * 3000 + "1" + "}" * 3000, "a JSON object of lists of finite numbers"),
    ("curve_json", "{oops", "a JSON object of lists of finite numbers"),
    ("curve_json", "[1, 2]", "a JSON object of lists of finite numbers"),
    ("curve_json", '{"steps": [1, [2]]}', "a JSON object of lists of finite numbers"),
    ("curve_json", '{"steps": [1e999]}', "a JSON object of lists of finite numbers"),
    ("curve_json", '{"steps": ["1"]}', "a JSON object of lists of finite numbers"),
    ("operator", "\\input{/etc/passwd}", "one of the operators"),
    ("operator", "teleport", "one of the operators"),
    ("size", -3, "an integer >= 1"),
    ("size", 0, "an integer >= 1"),
    ("depth", -1, "an integer >= 0"),
])
def test_crafted_evaluation_columns_are_refused_at_load(tmp_path: Path, column: str, value: Any,
                                                        expected: str) -> None:
    db = _cartpole_store(tmp_path / "s.db")
    execute(db, f"UPDATE evaluations SET {column} = ? WHERE eval_id = 2", value)
    _refused_by_both(db, f"evaluations.{column} of row eval_id=2", f"expected {expected}")


def test_the_analysis_knows_the_operators_the_search_writes() -> None:
    from symreward.analysis.load import OPERATORS as READ
    from symreward.store import OPERATORS as WRITTEN

    assert READ == WRITTEN


# -- 4: the --resume hint says which module a stored env imports ---------------------------------


MODULE = "symreward_hint_probe_mod"


def test_the_resume_hint_names_the_module_it_would_import(tmp_path: Path,
                                                          synthetic: None) -> None:
    db = tmp_path / "s.db"
    assert invoke("evolve", "--db", str(db), *SMALL).exit_code == 0
    (text,), = query(db, "SELECT config_json FROM runs")
    config = json.loads(text)
    config["env"] = f"gym:{MODULE}:Env-v0"
    execute(db, "UPDATE runs SET config_json = ?", json.dumps(config))
    line = one_error_line(invoke("evolve", "--db", str(db), *SMALL, "--resume"),
                          f"--set env=gym:{MODULE}:Env-v0",
                          f"names the Python module {MODULE!r}", "import", "trust")
    assert line.index("--set env=") < line.index("names the Python module")
    assert MODULE not in sys.modules


def test_a_plain_env_hint_has_no_import_note(tmp_path: Path, synthetic: None) -> None:
    db = tmp_path / "s.db"
    assert invoke("evolve", "--db", str(db), *SMALL, "--env", "HighGravity").exit_code == 0
    line = one_error_line(invoke("evolve", "--db", str(db), *SMALL, "--resume"),
                          "--set env=HighGravity")
    assert "module" not in line


# -- 5: train --db checks the stored configs as evolve does, before writing -----------------------


@pytest.mark.parametrize("config_json", ["{not json", "[1]", DEEP])
def test_train_refuses_a_store_whose_configs_evolve_refuses(tmp_path: Path, synthetic: None,
                                                            config_json: str) -> None:
    db = tmp_path / "s.db"
    assert invoke("evolve", "--db", str(db), *SMALL).exit_code == 0
    execute(db, "UPDATE runs SET config_json = ?", config_json)
    before = hashes(db)
    one_error_line(invoke("evolve", "--db", str(db), *SMALL, "--resume"), "config_json")
    one_error_line(invoke("train", "--steps", "512", "--seeds", "0", "--db", str(db),
                          "--group", "other"), "--db", "run 1", "config_json")
    assert hashes(db) == before
    assert query(db, "SELECT COUNT(*) FROM runs") == [(1,)]


def test_a_config_crafted_during_training_is_refused_when_it_is_stored(tmp_path: Path,
                                                                      synthetic: None) -> None:
    """The store's writer checks the configs on open, just before it writes the trainings."""
    from symreward.commands.train import run_training, store_run

    db = tmp_path / "s.db"
    assert invoke("evolve", "--db", str(db), *SMALL).exit_code == 0
    run = run_training(algo="ppo", env="CartPole", shaping_tree=None, shaping_label="none",
                       seeds=[0], steps=512)
    execute(db, "UPDATE runs SET config_json = '{not json'")
    before = hashes(db)
    with pytest.raises(StoreError, match="run 1 has a config_json that is not JSON"):
        store_run(run, db, "other")
    assert hashes(db) == before
