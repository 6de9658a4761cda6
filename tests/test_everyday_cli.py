"""Everyday command-line use: one-line usage errors, "did you mean" for envs, errors that name
the option the user typed, progress on a non-terminal, the --steps rounding note, wording."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.search import SyntheticEvaluator

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--set", "search.population=8", "--set", "search.generations=3",
         "--set", "training.phases=4"]


@pytest.fixture()
def synthetic(monkeypatch):
    def make(cfg):
        return SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)


def invoke(*args: str):
    return CliRunner().invoke(main, list(args))


def one_error_line(res) -> str:
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.stderr
    return lines[0]


@pytest.mark.parametrize("args", [
    ["train", "--steps", "0"],
    ["evolv"],
    ["expr", "show", "add(x,"],
    ["evolve", "--db", "x.db", "--runs", "zero"],
])
def test_usage_errors_are_one_line(args) -> None:
    one_error_line(invoke(*args))


def test_usage_error_of_the_installed_script_is_one_line() -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "cli.py"), "train", "--steps", "0"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        "Error: Invalid value for '--steps': 0 is not in the range 1<=x<=10000000000."]


def test_env_typo_suggests_the_closest_variant() -> None:
    line = one_error_line(invoke("train", "--env", "HighGravty", "--steps", "512", "--seeds", "0"))
    assert "did you mean 'HighGravity'?" in line
    assert len(line) < 300


def test_evolve_env_error_names_the_option(tmp_path) -> None:
    line = one_error_line(invoke("evolve", "--db", str(tmp_path / "s.db"), "--env", "LowGravty"))
    assert line.startswith("Error: --env: unknown environment 'LowGravty'"), line
    assert "config key" not in line and "did you mean 'LowGravity'?" in line


def test_set_env_error_still_names_the_config_key(tmp_path) -> None:
    line = one_error_line(invoke("evolve", "--db", str(tmp_path / "s.db"), "--env", "CartPole",
                                 "--set", "env=Nope"))
    assert "config key 'env'" in line


def test_evolve_prints_a_line_per_generation_when_not_a_terminal(tmp_path, synthetic) -> None:
    res = invoke("evolve", "--db", str(tmp_path / "s.db"), *SMALL)
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("run 1/1 generation ")]
    assert [ln.split(":")[0] for ln in lines] == [f"run 1/1 generation {g}/3" for g in (1, 2, 3)]
    assert all("best " in ln and "eval/s" in ln for ln in lines)
    assert "evolve: 1 run, 24 evaluations" in res.stdout


def test_steps_not_a_multiple_of_the_rollout_says_so() -> None:
    assert "multiple of 512" in invoke("train", "--help").stdout
    res = invoke("train", "--steps", "1000", "--seeds", "0", "--eval-every", "0")
    assert res.exit_code == 0, res.output
    assert ("note: --steps 1000 is not a multiple of PPO's 512-step rollout; training 512 steps "
            "per seed (nearest valid values: 512 and 1024)") in res.stderr
    assert "512 steps per seed, 1 seed in " in res.stdout


@pytest.mark.parametrize(("expr", "wanted"), [
    ("(x + v", "at position 6: expected ')' to close '(' at position 0, found the end of the input"),
    ("add(x,", "unexpected end of input at position 6"),
])
def test_parse_errors_read_as_one_sentence(expr, wanted) -> None:
    line = one_error_line(invoke("expr", "show", expr))
    assert wanted in line
    assert line.count("at position") <= 2 and "at position 0 at position" not in line


def test_action_error_points_to_with_action() -> None:
    line = one_error_line(invoke("expr", "show", "add(x, action)"))
    assert "--with-action" in line
    assert "--with-action" not in one_error_line(invoke("expr", "show", "add(y, action)"))


@pytest.fixture()
def captured(monkeypatch):
    """The configs the command hands to its evaluator factory (a synthetic evaluator runs)."""
    seen = []

    def make(cfg):
        seen.append(cfg)
        return SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)
    return seen


@pytest.mark.parametrize(("cpus", "load", "backend"), [
    (1, 0.0, "inprocess"), (2, 0.0, "processes"), (8, 0.3, "processes"),
    (2, 1.0, "inprocess"),  # another job holds one of the two cores
    (8, 5.6, "processes"),  # two idle of eight
])
def test_default_backend_uses_every_usable_cpu(tmp_path, monkeypatch, captured, cpus, load,
                                               backend):
    import symreward.backends as backends

    monkeypatch.setattr(backends, "usable_cpus", lambda: cpus)
    monkeypatch.setattr(backends.os, "getloadavg", lambda: (load, load, load))
    res = invoke("evolve", "--db", str(tmp_path / "s.db"), *SMALL)
    assert res.exit_code == 0, res.output
    assert captured[0].training.backend == backend
    assert captured[0].training.workers == 0  # one worker per usable CPU
    assert (f"backend: processes, {cpus} workers" if backend == "processes"
            else "backend: inprocess") in res.stderr


@pytest.mark.parametrize("how", ["option", "set", "toml"])
def test_a_named_backend_is_kept_over_the_default(tmp_path, monkeypatch, captured, how):
    import symreward.backends as backends

    monkeypatch.setattr(backends, "usable_cpus", lambda: 2)
    monkeypatch.setattr(backends.os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    toml = tmp_path / "c.toml"
    toml.write_text('[training]\nbackend = "inprocess"\n')
    extra = {"option": ["--backend", "inprocess"], "set": ["--set", "training.backend=inprocess"],
             "toml": ["--config", str(toml)]}[how]
    res = invoke("evolve", "--db", str(tmp_path / "default.db"), *SMALL)
    assert res.exit_code == 0 and captured[-1].training.backend == "processes", res.output
    res = invoke("evolve", "--db", str(tmp_path / "s.db"), *SMALL, *extra)
    assert res.exit_code == 0, res.output
    assert captured[-1].training.backend == "inprocess"
    assert "backend:" not in res.stderr


def test_no_compiler_warning_is_one_line_without_internals(tmp_path) -> None:
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    env = {"PATH": str(Path(sys.executable).parent), "SYMREWARD_CACHE": str(cache),
           "HOME": str(tmp_path)}
    proc = subprocess.run([sys.executable, str(ROOT / "cli.py"), "train", "--steps", "512",
                           "--seeds", "0", "--eval-every", "0"], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    warned = [ln for ln in proc.stderr.splitlines() if "kernels unavailable" in ln]
    assert warned and warned[0].startswith("warning: symreward: fused CPU kernels unavailable")
    assert ".py:" not in proc.stderr and "warnings.warn" not in proc.stderr, proc.stderr
