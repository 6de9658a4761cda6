"""Issue 11, items 4-7 (writer side): race-free, atomic and honest stores.

Races are made deterministic by widening the window in a child process (a pause after the
read-only pre-check, or right after a creator connects to its file), so each test shows the
interleaving the issue observed instead of hoping for it. Read-only media are simulated with
``chattr +i`` (tests run as root, where chmod does not stop writes; without root, chmod does),
a full disk with SQLite's ``PRAGMA max_page_count`` on every connection the store makes, and a
corrupt store by overwriting whole pages in the middle of the file.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.config import load_config, to_dict
from symreward.search import SyntheticEvaluator, run_study
from symreward.store import Store, StoreError

OVERRIDES = ["search.population=8", "search.generations=4", "training.phases=4", "runs=2"]
SMALL = ["--set", "search.population=8", "--set", "search.generations=3",
         "--set", "training.phases=4"]
VOLATILE = {"runs": {"created_at", "finished_at"}, "evaluations": {"wall_time_s"}}


def dump(db) -> dict[str, list]:
    """Every table's rows, minus wall times and timestamps."""
    conn = sqlite3.connect(db)
    out = {}
    for (table,) in conn.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name"):
        cols = [r[1] for r in conn.execute(f"PRAGMA table_info({table})")]
        keep = [c for c in cols if c not in VOLATILE.get(table, set())]
        rows = conn.execute(f"SELECT {', '.join(keep)} FROM {table} ORDER BY 1, 2").fetchall()
        out[table] = [r for r in rows if table != "meta" or r[0] != "created_at"]
    conn.close()
    return out


def _ev(cfg, delay_s: float = 0.0) -> SyntheticEvaluator:
    return SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases,
                              delay_s=delay_s)


def _reference(tmp_path: Path, cfg, kind: str = "evolve") -> Path:
    ref = tmp_path / f"ref-{kind}.db"
    run_study(cfg, ref, kind=kind, evaluator=_ev(cfg))
    return ref


_CHILD = r"""
import json, sys, time
import symreward.search.loop as loop
from symreward.config import from_dict
from symreward.search import SyntheticEvaluator
from symreward.store import Store, StoreError

a = json.loads(sys.argv[1])
cfg = from_dict(a["cfg"])
if a.get("pause_after_check"):  # widen the check-then-act window
    real_check = loop.check_study
    def check_study(*args, **kw):
        real_check(*args, **kw)
        time.sleep(a["pause_after_check"])
    loop.check_study = check_study
if a.get("pause_after_connect"):  # stall right after connecting to the file being created
    real_connect = Store._connect
    def connect(*args, **kw):
        conn = real_connect(*args, **kw)
        time.sleep(a["pause_after_connect"])
        return conn
    Store._connect = staticmethod(connect)
ev = SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases,
                        delay_s=a.get("delay", 0.0))
while time.time() < a.get("start_at", 0.0):
    time.sleep(0.001)
try:
    loop.run_study(cfg, a["db"], kind=a.get("kind", "evolve"), evaluator=ev,
                   resume=a.get("resume", False))
except StoreError as exc:
    print(f"Error: {exc}", file=sys.stderr)
    sys.exit(2)
"""


def _child(cfg, db: Path, **kw) -> subprocess.Popen:
    arg = json.dumps({"cfg": to_dict(cfg), "db": str(db), **kw})
    return subprocess.Popen([sys.executable, "-c", _CHILD, arg], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _finish(child: subprocess.Popen) -> tuple[int, str]:
    _out, err = child.communicate(timeout=120)
    return child.returncode, err


def _count(db: Path, sql: str) -> int:
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            return int(conn.execute(sql).fetchone()[0])
        finally:
            conn.close()
    except sqlite3.Error:
        return 0


def _wait_for(db: Path, sql: str, at_least: int, child: subprocess.Popen) -> None:
    deadline = time.monotonic() + 60
    while _count(db, sql) < at_least and child.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert child.poll() is None, "the child ended before the point the test needs"


def _one_error_line(stderr: str) -> str:
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.startswith("Error:")]
    assert len(lines) == 1, stderr
    return lines[0]


@pytest.fixture()
def synthetic(monkeypatch):
    monkeypatch.setattr(evolve_cmd, "_make_evaluator", lambda cfg: _ev(cfg))


def invoke(*args: str):
    return CliRunner().invoke(main, list(args))


@pytest.fixture()
def read_only():
    """Make a file or folder unwritable even for root (``chattr +i``); undone afterwards."""
    done: list[Path] = []

    def apply(path: Path) -> None:
        if os.geteuid() == 0:
            if shutil.which("chattr") is None:
                pytest.skip("needs chattr to make a path read-only as root")
            if subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode:
                pytest.skip("chattr +i is not permitted here")
        else:
            path.chmod(0o555 if path.is_dir() else 0o444)
        done.append(path)

    yield apply
    for path in reversed(done):
        if os.geteuid() == 0:
            subprocess.run(["chattr", "-i", str(path)], check=True)
        else:
            path.chmod(0o755 if path.is_dir() else 0o644)


@pytest.fixture()
def full_disk(monkeypatch):
    """From now on, no connection the store opens can grow the file (SQLite reports that as
    ``database or disk is full``, as on a full disk)."""

    def apply() -> None:
        real = Store._connect

        def connect(*args, **kw):
            conn = real(*args, **kw)
            pages = conn.execute("PRAGMA page_count").fetchone()[0]
            conn.execute(f"PRAGMA max_page_count = {pages}")
            return conn

        monkeypatch.setattr(Store, "_connect", staticmethod(connect))

    return apply


# -- item 4: races ------------------------------------------------------------------------------


def test_two_evolve_starts_of_one_group_create_its_runs_once(tmp_path) -> None:
    cfg = load_config(overrides=OVERRIDES)
    db = tmp_path / "s.db"
    Store.open(db, create=True).close()
    start = time.time() + 1.0
    kids = [_child(cfg, db, pause_after_check=0.5, delay=0.02, start_at=start) for _ in range(2)]
    results = [_finish(k) for k in kids]
    codes = sorted(rc for rc, _ in results)
    assert codes == [0, 2], results
    err = next(e for rc, e in results if rc == 2)
    line = _one_error_line(err)
    assert "another process" in line or "pass --resume" in line, line
    seeds = [r[0] for r in sqlite3.connect(db).execute(
        "SELECT seed FROM runs WHERE kind='evolve' AND group_label=?", (cfg.group,))]
    assert sorted(seeds) == [cfg.seed_base, cfg.seed_base + 1]
    assert dump(db) == dump(_reference(tmp_path, cfg))


def test_a_second_resumer_is_refused_and_a_killed_one_leaves_no_lock(tmp_path) -> None:
    cfg = load_config(overrides=[*OVERRIDES, "runs=1", "search.generations=6"])
    ref = _reference(tmp_path, cfg)
    db = tmp_path / "s.db"
    with pytest.raises(RuntimeError):
        run_study(cfg, db, kind="evolve", evaluator=_Failing(cfg, fail_at=3))
    first = _child(cfg, db, resume=True, delay=0.25)  # seconds per generation left to refuse in
    _wait_for(db, "SELECT COUNT(*) FROM generations", 3, first)
    rc, err = _finish(_child(cfg, db, resume=True))
    assert rc == 2 and "run 1 is being resumed by another process" in _one_error_line(err), err
    assert first.poll() is None, "the first resumer ended before the second was refused"
    first.send_signal(signal.SIGKILL)
    first.wait()
    run_study(cfg, db, kind="evolve", evaluator=_ev(cfg), resume=True)  # its lock died with it
    assert dump(db) == dump(ref)


def test_a_store_being_created_is_never_seen_half_made(tmp_path) -> None:
    """Two groups on a fresh store: the creator stalls after connecting; the other still works."""
    cfg = load_config(overrides=[*OVERRIDES, "runs=1"])
    db = tmp_path / "fresh.db"
    slow = _child(cfg, db, pause_after_connect=1.0)
    time.sleep(0.5)
    other_cfg = load_config(overrides=[*OVERRIDES, "runs=1", "group=other"])
    fast = _child(other_cfg, db)
    for child in (fast, slow):
        rc, err = _finish(child)
        assert rc == 0, err
    groups = sorted(r[0] for r in sqlite3.connect(db).execute("SELECT group_label FROM runs"))
    assert groups == sorted([cfg.group, "other"])


def test_the_store_refuses_a_second_search_run_of_one_group_and_seed(tmp_path) -> None:
    db = tmp_path / "s.db"
    run = dict(kind="evolve", group_label="g", algo="ppo", env="CartPole", seed=7, config={})
    with Store.open(db, create=True) as store:
        store.create_run(**run)
        with pytest.raises(StoreError, match="already holds"):
            store.create_run(**run)
        store.create_run(**{**run, "kind": "train"})
        store.create_run(**{**run, "kind": "train"})  # train runs of a group may repeat
    # a store of an older version that already holds duplicates still opens
    conn = sqlite3.connect(db)
    conn.execute("DROP INDEX IF EXISTS runs_unique_seed")
    conn.execute("INSERT INTO runs(kind, group_label, algo, env, seed, config_json, versions_json,"
                 " status, created_at) SELECT kind, group_label, algo, env, seed, config_json,"
                 " versions_json, status, created_at FROM runs WHERE run_id = 1")
    conn.commit()
    conn.close()
    with Store.open(db) as store:
        assert len(store.runs(kind="evolve")) == 2


# -- item 5: a kill during creation -------------------------------------------------------------


def _empty_schema_file(path: Path) -> None:
    """What the old creation left when killed after its first write: a WAL header, no tables."""
    conn = sqlite3.connect(path)
    conn.execute("PRAGMA journal_mode = WAL")
    conn.close()


@pytest.mark.parametrize("leftover", ["zero-bytes", "empty-schema"])
def test_an_interrupted_creation_is_finished_by_the_next_writer(tmp_path, synthetic,
                                                                 leftover) -> None:
    db = tmp_path / "s.db"
    if leftover == "zero-bytes":
        db.write_bytes(b"")
    else:
        _empty_schema_file(db)
    res = invoke("evolve", "--db", str(db), *SMALL, "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["evaluations"] == 24
    assert [r.kind for r in Store.inspect(db)] == ["evolve"]


@pytest.mark.skipif(shutil.which("strace") is None, reason="needs strace")
def test_sigkill_at_the_first_sync_of_creation_leaves_a_usable_path(tmp_path) -> None:
    """One kill point here (the slow tests/test_store_faults.py tries every one)."""
    cfg = load_config(overrides=[*OVERRIDES, "runs=1"])
    db = tmp_path / "s.db"
    arg = json.dumps({"cfg": to_dict(cfg), "db": str(db)})
    killed = subprocess.run(["strace", "-o", os.devnull, "-e", "trace=fsync,fdatasync",
                             "-e", "inject=fsync,fdatasync:signal=SIGKILL:when=1",
                             sys.executable, "-c", _CHILD, arg], capture_output=True, timeout=120)
    if killed.returncode == 0:
        pytest.skip("strace could not inject a signal here")
    rc, err = _finish(_child(cfg, db))
    assert rc == 0, err
    assert dump(db) == dump(_reference(tmp_path, cfg))


# -- item 6: faults of the store file -----------------------------------------------------------


class _Failing(SyntheticEvaluator):
    def __init__(self, cfg, *, fail_at: int) -> None:
        super().__init__(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)
        self.calls = 0
        self.fail_at = fail_at

    def train(self, jobs):
        self.calls += 1
        if self.calls == self.fail_at:
            raise RuntimeError("node lost")
        return super().train(jobs)


def test_a_study_that_failed_before_any_work_leaves_no_running_rows_and_can_start_again(
        tmp_path) -> None:
    cfg = load_config(overrides=OVERRIDES)
    db = tmp_path / "s.db"
    with pytest.raises(RuntimeError, match="node lost"):
        run_study(cfg, db, kind="evolve", evaluator=_Failing(cfg, fail_at=1))
    statuses = [r[0] for r in sqlite3.connect(db).execute("SELECT status FROM runs")]
    assert "running" not in statuses
    run_study(cfg, db, kind="evolve", evaluator=_ev(cfg))  # no --resume needed
    assert dump(db) == dump(_reference(tmp_path, cfg))


def test_a_failure_while_creating_the_runs_leaves_none_of_them(tmp_path, monkeypatch) -> None:
    """The issue's seeds near 2**63: the second run's row cannot be stored. (Config validation
    now refuses such seeds earlier; here it is bypassed to reach the store.)"""
    import dataclasses

    import symreward.search.loop as loop

    monkeypatch.setattr(loop, "validate_config", lambda cfg: None)
    cfg = dataclasses.replace(load_config(overrides=OVERRIDES), seed_base=2**63 - 1)
    db = tmp_path / "s.db"
    with pytest.raises(OverflowError):
        run_study(cfg, db, kind="evolve", evaluator=_ev(cfg))
    assert sqlite3.connect(db).execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 0


def test_a_study_killed_before_its_first_generation_can_start_again(tmp_path) -> None:
    cfg = load_config(overrides=OVERRIDES)
    db = tmp_path / "s.db"
    child = _child(cfg, db, delay=0.5)
    _wait_for(db, "SELECT COUNT(*) FROM runs", 1, child)
    child.send_signal(signal.SIGKILL)
    child.wait()
    assert _count(db, "SELECT COUNT(*) FROM generations") == 0
    run_study(cfg, db, kind="evolve", evaluator=_ev(cfg))
    assert dump(db) == dump(_reference(tmp_path, cfg))


def _store_with_one_study(tmp_path: Path) -> Path:
    db = tmp_path / "s.db"
    assert invoke("evolve", "--db", str(db), *SMALL, "--group", "first").exit_code == 0
    return db


def test_a_read_only_store_file_is_named_as_such(tmp_path, synthetic, read_only) -> None:
    db = _store_with_one_study(tmp_path)
    before = db.read_bytes()
    read_only(db)
    res = invoke("evolve", "--db", str(db), *SMALL, "--group", "second")
    assert res.exit_code == 2 and "read-only" in _one_error_line(res.stderr), res.output
    res = invoke("train", "--steps", "512", "--seeds", "0", "--db", str(db))
    assert res.exit_code == 2 and "read-only" in _one_error_line(res.stderr), res.output
    assert "stored as run" not in res.output
    assert db.read_bytes() == before


def test_a_wal_store_in_a_read_only_folder_is_named_read_only(tmp_path, synthetic,
                                                              read_only) -> None:
    db = _store_with_one_study(tmp_path)
    assert not list(tmp_path.glob("s.db-*"))  # closed cleanly: no -wal/-shm
    read_only(tmp_path)
    res = invoke("evolve", "--db", str(db), *SMALL, "--group", "second")
    line = _one_error_line(res.stderr)
    assert res.exit_code == 2 and "read-only" in line and "not a symreward store" not in line


def test_a_new_store_in_a_read_only_folder_is_refused_before_training(tmp_path, synthetic,
                                                                     read_only) -> None:
    folder = tmp_path / "archive"
    folder.mkdir()
    read_only(folder)
    db = folder / "s.db"
    res = invoke("evolve", "--db", str(db), *SMALL)
    assert res.exit_code == 2 and "read-only" in _one_error_line(res.stderr), res.output
    res = invoke("train", "--steps", "512", "--seeds", "0", "--db", str(db), "--json")
    assert res.exit_code == 2 and "read-only" in _one_error_line(res.stderr), res.output
    assert res.stdout == ""  # refused before training, not after it
    assert not db.exists()


def test_experiment_run_into_a_read_only_store_says_so(tmp_path, read_only) -> None:
    import dataclasses

    from symreward.experiments import ExperimentContext, ExperimentError, load_experiment
    from symreward.experiments import run_experiment, scaled

    db = tmp_path / "s.db"
    Store.open(db, create=True).close()
    read_only(db)
    exp = scaled(load_experiment("A1"), 0.01)
    exp = dataclasses.replace(exp, configs=exp.configs[:1])
    ctx = ExperimentContext(db=db, overrides=("training.phases=4", "search.generations=2"),
                            make_evaluator=lambda cfg: _ev(cfg))
    with pytest.raises(ExperimentError, match="read-only"):
        run_experiment(exp, ctx)


def test_a_full_disk_is_one_error_line_and_the_study_can_run_again(tmp_path, synthetic,
                                                                   full_disk) -> None:
    db = tmp_path / "s.db"
    Store.open(db, create=True).close()
    full_disk()
    res = invoke("evolve", "--db", str(db), *SMALL)
    assert res.exit_code == 2, res.output
    assert "disk full while writing" in _one_error_line(res.stderr)
    res = invoke("train", "--steps", "2048", "--seeds", "0-3", "--db", str(db))
    assert res.exit_code == 2 and "disk full while writing" in _one_error_line(res.stderr)
    assert "stored as run" not in res.output
    assert "running" not in {r.status for r in Store.inspect(db)}


@pytest.mark.parametrize("spare_pages", [1, 4, 8])
def test_full_disk_then_space_again_gives_the_uninterrupted_result(tmp_path, monkeypatch,
                                                                   spare_pages) -> None:
    cfg = load_config(overrides=OVERRIDES)
    ref = _reference(tmp_path, cfg)
    db = tmp_path / "s.db"
    Store.open(db, create=True).close()
    limit = sqlite3.connect(db).execute("PRAGMA page_count").fetchone()[0] + spare_pages
    real = Store._connect

    def connect(*args, **kw):
        conn = real(*args, **kw)
        conn.execute(f"PRAGMA max_page_count = {limit}")
        return conn

    monkeypatch.setattr(Store, "_connect", staticmethod(connect))
    with pytest.raises(StoreError, match="disk full while writing"):
        run_study(cfg, db, kind="evolve", evaluator=_ev(cfg))
    monkeypatch.setattr(Store, "_connect", staticmethod(real))
    assert "running" not in {r.status for r in Store.inspect(db)}
    resume = _count(db, "SELECT COUNT(*) FROM generations") > 0
    run_study(cfg, db, kind="evolve", evaluator=_ev(cfg), resume=resume)
    assert dump(db) == dump(ref)


def _corrupt_middle(db: Path) -> None:
    """Overwrite two whole pages in the middle of the file (page 1, the header, stays)."""
    size = db.stat().st_size
    page = 4096
    assert size >= 8 * page, size
    middle = (size // page // 2) * page
    with db.open("r+b") as fh:
        fh.seek(middle)
        fh.write(os.urandom(2 * page))


def test_a_corrupt_store_is_refused_before_anything_is_written(tmp_path, synthetic) -> None:
    db = tmp_path / "s.db"
    big = ["--set", "search.population=16", "--set", "search.generations=4",
           "--set", "training.phases=4", "--runs", "2"]
    assert invoke("evolve", "--db", str(db), *big, "--group", "first").exit_code == 0
    _corrupt_middle(db)
    before = db.read_bytes()
    res = invoke("evolve", "--db", str(db), *SMALL, "--group", "second")
    assert res.exit_code == 2 and "store is corrupt" in _one_error_line(res.stderr), res.output
    res = invoke("train", "--steps", "512", "--seeds", "0", "--db", str(db))
    assert res.exit_code == 2 and "store is corrupt" in _one_error_line(res.stderr), res.output
    assert "stored as run" not in res.output
    assert db.read_bytes() == before


def test_a_run_with_a_malformed_config_is_one_error_line(tmp_path, synthetic) -> None:
    db = _store_with_one_study(tmp_path)
    conn = sqlite3.connect(db)
    conn.execute("UPDATE runs SET config_json = '{not json'")
    conn.commit()
    conn.close()
    res = invoke("evolve", "--db", str(db), *SMALL, "--group", "first", "--resume")
    line = _one_error_line(res.stderr)
    assert res.exit_code == 2 and "run 1" in line and "config_json" in line, res.output
