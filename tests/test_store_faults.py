"""Issue 11 acceptance: ``symreward evolve`` killed (SIGKILL) at every store write of its store's
creation and of its first generation, then run again, ends with the store of an uninterrupted run.

The command is the real one (options, config, search loop, store) with its evaluator replaced by
the deterministic synthetic one, as in the CLI tests: what is under test is the store, and a run
then takes about a second.

The kill points come from one traced, uninterrupted run: every call of the syscalls that change
files (``openat`` included: it creates them) that the main thread makes on a path or file in the
store's folder, in order. strace counts calls per syscall, so a point is (syscall, N): the N-th
call of that syscall, to the store or not, and ``-e inject=SYSCALL:signal=SIGKILL:when=N`` kills
the process as it enters exactly that call. After each kill the same command runs again, with
``--resume`` where a generation was committed (a run that a kill left without work is replaced),
and the store must equal the uninterrupted one: runs, evaluations (expressions, fitness, curves,
components), generations and checkpoints, apart from timestamps and wall times.

Skipped where strace is missing or cannot trace (no ptrace).
"""

from __future__ import annotations

import os
import re
import shutil
import sqlite3
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(shutil.which("strace") is None, reason="needs strace")]

SYSCALLS = ("openat", "pwrite64", "write", "fsync", "fdatasync", "ftruncate", "link", "linkat",
            "unlink", "unlinkat", "rename", "renameat", "renameat2")
ARGS = ["--set", "search.population=4", "--set", "search.generations=2",
        "--set", "training.phases=2", "--json"]
ENV = {**os.environ, "PYTHONHASHSEED": "0", "PYTHONDONTWRITEBYTECODE": "1"}
EVOLVE = """
import symreward.commands.evolve as evolve
from symreward.search import SyntheticEvaluator
evolve._make_evaluator = lambda cfg: SyntheticEvaluator(phase_steps=cfg.training.phase_steps,
                                                        n_phases=cfg.training.phases)
from cli import main
main()
"""
# git_sha too: the checkout's HEAD may move during this long test; it is not the run's content
VOLATILE = {"runs": {"created_at", "finished_at", "git_sha"}, "evaluations": {"wall_time_s"}}


def dump(db: Path) -> dict[str, list]:
    """Every table's rows, minus timestamps and wall times."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    out = {}
    for (table,) in conn.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name"):
        cols = [r[1] for r in conn.execute(f"PRAGMA table_info({table})")]
        keep = [c for c in cols if c not in VOLATILE.get(table, set())]
        rows = conn.execute(f"SELECT {', '.join(keep)} FROM {table} ORDER BY 1, 2").fetchall()
        out[table] = [r for r in rows if table != "meta" or r[0] != "created_at"]
    conn.close()
    return out


def _evolve(db: Path, *extra: str, strace: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    cmd = [*strace, sys.executable, "-c", EVOLVE, "evolve",
           "--db", str(db), *ARGS, *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ENV)


def _store_calls(trace: Path, folder: Path) -> list[tuple[str, int]]:
    """(syscall, N) of every traced call on the folder's files, N counted per syscall."""
    counts: Counter[str] = Counter()
    points = []
    for line in trace.read_text(errors="replace").splitlines():
        match = re.match(r"(\w+)\(", line)
        if match is None or match.group(1) not in SYSCALLS:
            continue
        counts[match.group(1)] += 1
        if str(folder) in line:
            points.append((match.group(1), counts[match.group(1)]))
    return points


def _generations(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            return conn.execute("SELECT COUNT(*) FROM generations").fetchone()[0]
        finally:
            conn.close()
    except sqlite3.Error:
        return 0


def test_evolve_killed_at_every_store_write_then_run_again_equals_an_uninterrupted_run(
        tmp_path) -> None:
    if subprocess.run(["strace", "-o", os.devnull, "true"], capture_output=True).returncode:
        pytest.skip("strace cannot trace here")
    ref = tmp_path / "ref"
    ref.mkdir()
    trace = tmp_path / "trace.txt"
    done = _evolve(ref / "s.db", strace=("strace", "-o", str(trace), "-y",
                                         "-e", f"trace={','.join(SYSCALLS)}"))
    assert done.returncode == 0, done.stderr
    expected = dump(ref / "s.db")
    points = _store_calls(trace, ref)
    assert points[0][0] in ("openat", "link", "pwrite64") and len(points) > 30, points

    covered = []
    for i, (name, n) in enumerate(points):
        work = tmp_path / f"kill{i}"
        work.mkdir()
        db = work / "s.db"
        hit = _evolve(db, strace=("strace", "-o", os.devnull, "-e", f"trace={name}",
                                  "-e", f"inject={name}:signal=SIGKILL:when={n}"))
        assert hit.returncode != 0, f"the kill at {name} #{n} did not happen: {hit.stdout}"
        generations = _generations(db)
        again = _evolve(db, *(["--resume"] if generations else []))
        assert again.returncode == 0, f"after a kill at {name} #{n}: {again.stderr}"
        assert dump(db) == expected, f"after a kill at {name} #{n}"
        covered.append((name, n))
        shutil.rmtree(work)
        if generations:  # the first generation is committed: every write before it was a point
            break
    assert _generations(ref / "s.db") == 2 and len(covered) > 20, covered
