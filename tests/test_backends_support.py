"""Shared helpers of the backend tests (no tests here): store dumps and worker tasks.

The task functions run inside worker processes and Ray workers, which import this module by
name (spawn passes ``sys.path`` on; the Ray fixture puts this directory on ``PYTHONPATH``).
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
from pathlib import Path
from typing import Any

from symreward.backends.worker import train_batch
from symreward.config import EXECUTION_KEYS, load_config

KILL_MARKER_ENV = "SYMREWARD_TEST_KILL_MARKER"
TESTS_DIR = str(Path(__file__).resolve().parent)

SMALL = ["search.population=10", "search.generations=3", "training.phases=4", "runs=2",
         "search.elitism=1", 'search.seed_exprs=["sub(1, abs(theta))"]', "training.max_batch=4"]
"""A synthetic study: 60 evaluations over 6 generations, 3+ batches per generation."""

VOLATILE = {"runs": {"created_at", "finished_at"}, "evaluations": {"wall_time_s"}}


def small_config(*extra: str) -> Any:
    return load_config(overrides=[*SMALL, *extra])


def _strip_execution(config_json: str) -> str:
    data = json.loads(config_json)
    for key in EXECUTION_KEYS:
        section, _, name = key.partition(".")
        data.get(section, {}).pop(name, None)
    return json.dumps(data, sort_keys=True)


def dump(db: str | Path) -> dict[str, list]:
    """Every table's rows in key order, minus wall times, timestamps and the execution keys
    recorded in ``runs.config_json`` (which say how a run was executed, not what it found)."""
    conn = sqlite3.connect(db)
    out: dict[str, list] = {}
    try:
        tables = [r[0] for r in conn.execute(
            "SELECT name FROM sqlite_master WHERE type='table' ORDER BY name")]
        for table in tables:
            cols = [r[1] for r in conn.execute(f"PRAGMA table_info({table})")]
            keep = [c for c in cols if c not in VOLATILE.get(table, set())]
            rows = conn.execute(f"SELECT {', '.join(keep)} FROM {table} ORDER BY 1, 2").fetchall()
            if table == "meta":
                rows = [r for r in rows if r[0] != "created_at"]
            if table == "runs":
                i = keep.index("config_json")
                rows = [r[:i] + (_strip_execution(r[i]),) + r[i + 1:] for r in rows]
            out[table] = rows
    finally:
        conn.close()
    return out


def evaluation_keys(db: str | Path) -> list[tuple[int, int, int]]:
    """(run_id, generation, idx) of every stored evaluation."""
    conn = sqlite3.connect(db)
    try:
        return conn.execute(
            "SELECT run_id, generation, idx FROM evaluations ORDER BY 1, 2, 3").fetchall()
    finally:
        conn.close()


def kill_once_task(payload: str) -> str:
    """Train the batch, except that the first call anywhere (the marker file in
    ``$SYMREWARD_TEST_KILL_MARKER`` does not exist yet) SIGKILLs its own process mid-task."""
    marker = os.environ[KILL_MARKER_ENV]
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return train_batch(payload)
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    os.kill(os.getpid(), signal.SIGKILL)
    raise AssertionError("unreachable")


def always_die_task(payload: str) -> str:
    """A worker that never finishes a batch."""
    os.kill(os.getpid(), signal.SIGKILL)
    raise AssertionError("unreachable")


def bad_task(payload: str) -> str:
    """An application error inside the worker (not a lost worker: never retried)."""
    raise ValueError("training blew up")


def assert_same_store(got: str | Path, reference: dict[str, list]) -> None:
    """Table by table, so a failure names the table that differs."""
    dumped = dump(got)
    assert sorted(dumped) == sorted(reference)
    for table in reference:
        assert dumped[table] == reference[table], f"table {table!r} differs"


def assert_killed_once(marker: Path, driver_pid: int) -> None:
    assert marker.exists(), "no worker was killed: the marker file is missing"
    text = marker.read_text()
    assert text.isdigit() and int(text) != driver_pid, f"marker holds {text!r}"
