"""Issue 11, item 2: bounded resources, checked before anything is written or started.

Local workers are at most the usable CPUs unless forced, population and batch sizes have upper
bounds, a run whose estimated memory does not fit is refused in one line, and worker processes
die with their driver even when it is SIGKILLed.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.config import load_config
from symreward.search import SyntheticEvaluator

GIB = 2**30
SMALL = ["--set", "search.population=4", "--set", "search.generations=1",
         "--set", "training.phases=2"]


@pytest.fixture()
def built(monkeypatch):
    """Replaces the evaluator factory; records the configs it was asked to build."""
    seen = []

    def make(cfg):
        seen.append(cfg)
        return SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)
    return seen


@pytest.fixture()
def refused(monkeypatch):
    """The evaluator factory fails the test if it is reached: the config must be refused first."""
    def make(cfg):
        raise AssertionError("the evaluator must not be built for a config that is refused")

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)


def _error_line(res) -> str:
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    errors = [line for line in res.stderr.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1, res.stderr
    return errors[0]


def test_workers_over_the_usable_cpus_are_refused_before_anything_starts(tmp_path, refused) -> None:
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *SMALL, "--backend", "processes",
                                    "--workers", "1000"])
    line = _error_line(res)
    assert "training.workers" in line and "--force-workers" in line
    assert f"{len(os.sched_getaffinity(0))} usable CPUs" in line
    assert not db.exists()


def test_force_workers_allows_more_workers_than_cpus(tmp_path, built) -> None:
    workers = len(os.sched_getaffinity(0)) + 1
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *SMALL, "--backend", "processes",
                                    "--workers", str(workers), "--force-workers"])
    assert res.exit_code == 0, res.output
    assert built[0].training.workers == workers and built[0].training.workers_force
    assert "--force-workers" in CliRunner().invoke(main, ["evolve", "--help"]).output


def test_forced_workers_still_have_to_fit_in_memory(tmp_path, refused, monkeypatch) -> None:
    monkeypatch.setattr("symreward.backends.resources.available_memory", lambda: 8 * GIB)
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *SMALL, "--backend", "processes",
                                    "--workers", "1000", "--force-workers"])
    line = _error_line(res)
    assert "1001 processes x ~240 MiB" in line and "8.0 GiB available" in line, line
    assert not db.exists()


@pytest.mark.parametrize(("key", "value"), [
    ("search.population", 10**9),
    ("training.max_batch", 10**6),
])
def test_population_and_batch_have_upper_bounds(tmp_path, refused, key, value) -> None:
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), "--set", f"{key}={value}"])
    line = _error_line(res)
    assert f"config key {key!r}: must be <=" in line
    assert not db.exists()


def test_a_run_that_does_not_fit_in_memory_is_refused_in_one_line(tmp_path, refused,
                                                                 monkeypatch) -> None:
    monkeypatch.setattr("symreward.backends.resources.available_memory", lambda: 24 * GIB)
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *SMALL, "--algo", "dqn",
                                    "--set", "training.dqn.buffer_size=1000000000"])
    line = _error_line(res)
    assert line.startswith("Error: the run needs ~") and "24.0 GiB available" in line, line
    assert "4 agents training at once" in line and "training.dqn.buffer_size" in line
    assert not db.exists()


@pytest.mark.parametrize("overrides", [
    [],
    ["training.backend=processes"],
    ["training.backend=processes", "training.algo=dqn"],
    ["training.backend=ray"],
])
def test_defaults_and_the_thesis_run_fit_a_24_gib_machine_with_16_cpus(monkeypatch,
                                                                       overrides) -> None:
    monkeypatch.setattr("symreward.backends.resources.usable_cpus", lambda: 16)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    from symreward.backends import resources

    cfg = load_config(overrides=overrides)  # population 500 x 15, max_batch 64
    assert (cfg.search.population, cfg.search.generations) == (500, 15)
    resources.check_workers(cfg)
    resources.check_memory(cfg, available=24 * GIB)
    assert resources.estimate_memory(cfg).total_bytes < 8 * GIB


def test_available_memory_reads_meminfo(tmp_path) -> None:
    from symreward.backends import resources

    path = tmp_path / "meminfo"
    path.write_text("MemTotal:       24683588 kB\nMemAvailable:    1048576 kB\n")
    assert resources.available_memory(path) == GIB
    assert resources.available_memory(tmp_path / "missing") is None


_DRIVER = """
import sys, time
from symreward.backends.payload import synthetic_spec
from symreward.backends.processes import ProcessEvaluator
ev = ProcessEvaluator(spec=synthetic_spec(phase_steps=8, n_phases=2), workers=2)
ev.start()
print(" ".join(str(pid) for pid in ev._pool._processes), flush=True)
time.sleep(600)
"""


def _alive(pid: int) -> bool:
    """Running (a zombie left unreaped by an absent init does not count)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rpartition(")")[2].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_workers_die_when_their_driver_is_sigkilled() -> None:
    driver = subprocess.Popen([sys.executable, "-c", _DRIVER], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in driver.stdout.readline().split()]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
    finally:
        driver.send_signal(signal.SIGKILL)
        driver.wait()
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    survivors = [p for p in pids if _alive(p)]
    for pid in survivors:  # do not leave them behind if the test fails
        os.kill(pid, signal.SIGKILL)
    assert not survivors, "worker processes outlived their SIGKILLed driver"


def test_a_worker_whose_parent_is_already_gone_exits(tmp_path) -> None:
    """The race PR_SET_PDEATHSIG leaves open: the parent died before the worker asked."""
    code = ("from symreward.backends.worker import init_worker\n"
            "init_worker(False, parent_pid=1)\n"   # pid 1 is never this process's parent here
            "print('still running')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 1 and "still running" not in proc.stdout
    assert proc.stderr == ""  # exited on purpose, not with a traceback
