"""A killed run resumed from its checkpoint ends with the same store as an uninterrupted one."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from symreward.config import load_config, to_dict
from symreward.search import SyntheticEvaluator, run_study

OVERRIDES = ["search.population=12", "search.generations=5", "training.phases=4", "runs=2",
             "search.elitism=1", 'search.seed_exprs=["abs(theta)"]']

VOLATILE = {"runs": {"created_at", "finished_at"}, "evaluations": {"wall_time_s"},
            "meta": set()}


def dump(db) -> dict[str, list]:
    """Every table's rows, minus wall times and timestamps."""
    conn = sqlite3.connect(db)
    out = {}
    for (table,) in conn.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name"):
        cols = [r[1] for r in conn.execute(f"PRAGMA table_info({table})")]
        keep = [c for c in cols if c not in VOLATILE.get(table, set())]
        rows = conn.execute(f"SELECT {', '.join(keep)} FROM {table} ORDER BY 1, 2").fetchall()
        if table == "meta":
            rows = [r for r in rows if r[0] != "created_at"]
        out[table] = rows
    return out


class FailingEvaluator(SyntheticEvaluator):
    def __init__(self, *, fail_at: int, **kw) -> None:
        super().__init__(**kw)
        self.calls = 0
        self.fail_at = fail_at

    def train(self, jobs):
        self.calls += 1
        if self.calls == self.fail_at:
            raise RuntimeError("node lost")
        return super().train(jobs)


def _ev(cfg, **kw):
    return SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases,
                              **kw)


@pytest.mark.parametrize("fail_at", [1, 4, 7])
def test_resume_after_a_crash_matches_uninterrupted(tmp_path, fail_at) -> None:
    cfg = load_config(overrides=OVERRIDES)
    ref = tmp_path / "ref.db"
    run_study(cfg, ref, kind="evolve", evaluator=_ev(cfg))
    db = tmp_path / "crash.db"
    failing = FailingEvaluator(fail_at=fail_at, phase_steps=cfg.training.phase_steps,
                               n_phases=cfg.training.phases)
    with pytest.raises(RuntimeError, match="node lost"):
        run_study(cfg, db, kind="evolve", evaluator=failing)
    assert "failed" in {r[0] for r in sqlite3.connect(db).execute("SELECT status FROM runs")}
    result = run_study(cfg, db, kind="evolve", evaluator=_ev(cfg), resume=True)
    assert dump(db) == dump(ref)
    assert result.evaluations == 12 * 5 * 2


_CHILD = """
import json, sys
from symreward.config import from_dict
from symreward.search import SyntheticEvaluator, run_study
cfg = from_dict(json.loads(sys.argv[1]))
ev = SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases,
                        delay_s=float(sys.argv[4]))
run_study(cfg, sys.argv[2], kind=sys.argv[5], evaluator=ev, resume=sys.argv[3] == "1")
"""


def _generations(db) -> int:
    if not os.path.exists(db):
        return 0
    try:
        conn = sqlite3.connect(db, timeout=5)
        return conn.execute("SELECT COUNT(*) FROM generations").fetchone()[0]
    except sqlite3.Error:
        return 0


@pytest.mark.parametrize("kind", ["evolve", "random"])
def test_sigkill_at_several_points_then_resume(tmp_path, kind) -> None:
    cfg = load_config(overrides=OVERRIDES)
    ref = tmp_path / "ref.db"
    run_study(cfg, ref, kind=kind, evaluator=_ev(cfg))
    db = tmp_path / "killed.db"
    blob = json.dumps(to_dict(cfg))
    kills = 0
    # kill after 1, 4 and 7 committed generations (of 10), at a moment inside a generation
    for target, extra in ((1, 0.05), (4, 0.13), (7, 0.0)):
        resume = "1" if os.path.exists(db) else "0"
        child = subprocess.Popen([sys.executable, "-c", _CHILD, blob, str(db), resume, "0.01", kind])
        deadline = time.monotonic() + 60
        while _generations(db) < target and child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(extra)
        if child.poll() is None:
            child.send_signal(signal.SIGKILL)
            kills += 1
        child.wait()
    assert kills >= 2
    assert _generations(db) < 10
    run_study(cfg, db, kind=kind, evaluator=_ev(cfg), resume=True)
    assert dump(db) == dump(ref)


@pytest.mark.slow
def test_sigkill_real_training_cli_then_resume(tmp_path) -> None:
    """The same guarantee through ``symreward evolve`` with real PPO (a tiny config)."""
    # enough generations that the kill lands mid-run even with fast training (~0.2 s each)
    args = ["--set", "search.population=8", "--set", "search.generations=15",
            "--set", "training.phases=4", "--json"]
    base = [sys.executable, "-c", "from cli import main; main()", "evolve"]
    ref, db = tmp_path / "ref.db", tmp_path / "killed.db"
    subprocess.run([*base, "--db", str(ref), *args], check=True, capture_output=True, timeout=600)
    child = subprocess.Popen([*base, "--db", str(db), *args], stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while _generations(db) < 2 and child.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.05)
    assert child.poll() is None, "the run ended before it could be killed"
    child.send_signal(signal.SIGKILL)
    child.wait()
    assert _generations(db) < 15
    subprocess.run([*base, "--db", str(db), "--resume", *args], check=True, capture_output=True,
                   timeout=600)
    assert dump(db) == dump(ref)
