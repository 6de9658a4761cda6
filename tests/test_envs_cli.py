"""MountainCar-v0 and Acrobot-v1 through ``symreward train`` / ``evolve`` / ``random-search``
at tiny budgets (issue 13 acceptance, scaled down)."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from cli import main

# 2 phases: every curve sits at the floor, which the signal check would refuse
# (tests/test_search_signal.py); these tests check the search's wiring outside CartPole
TINY_SEARCH = ["--set", "search.population=4", "--set", "search.generations=2",
               "--set", "training.phases=2", "--set", "search.signal_check=false",
               "--backend", "inprocess"]


def invoke(*args: str):
    return CliRunner().invoke(main, list(args))


def test_train_mountaincar_manual_twenty_seeds(tmp_path: Path) -> None:
    db = tmp_path / "s.db"
    res = invoke("train", "--env", "MountainCar-v0", "--shaping", "manual", "--seeds", "0-19",
                 "--steps", "512", "--eval-every", "0", "--db", str(db))
    assert res.exit_code == 0, res.output
    assert "ppo on MountainCar-v0, shaping div(add(mul(div(velocity, 0.07)" in res.output
    assert "solved (100-episode mean return >= -110): 0/20" in res.output
    (config,) = [json.loads(r[0]) for r in sqlite3.connect(db).execute(
        "SELECT config_json FROM runs")]
    assert config["env_spec"]["id"] == "MountainCar-v0"
    assert config["rl"]["num_envs"] == 16 and config["rl"]["gae_lambda"] == 0.98  # RL Zoo layer


def test_train_acrobot_json(tmp_path: Path) -> None:
    res = invoke("train", "--env", "Acrobot-v1", "--shaping", "manual", "--seeds", "0-1",
                 "--algo", "dqn", "--steps", "1200", "--eval-every", "600",
                 "--eval-episodes", "2", "--json")
    assert res.exit_code == 0, res.output
    (line,) = [ln for ln in res.output.splitlines() if ln.startswith("{")]
    summary = json.loads(line)
    # Acrobot trains on the fused C kernels, as CartPole does, wherever they build
    from symreward.native import kernels

    assert summary["env"] == "Acrobot-v1"
    assert summary["implementation"]["kernels"] == ("fused C" if kernels() else "torch")
    assert summary["num_seeds"] == 2


def test_train_refuses_cartpole_variables_for_mountaincar() -> None:
    res = invoke("train", "--env", "MountainCar-v0", "--shaping", "theta + 1", "--seeds", "0",
                 "--steps", "256")
    assert res.exit_code != 0
    assert "unknown name 'theta'" in res.output and "position, velocity" in res.output


def test_evolve_quick_acrobot_and_resume(tmp_path: Path) -> None:
    db = tmp_path / "e.db"
    args = ["evolve", "--quick", "--env", "Acrobot-v1", "--db", str(db), *TINY_SEARCH,
            "--set", "training.ppo.num_steps=16", "--set", "training.ppo.num_minibatches=4"]
    res = invoke(*args)
    assert res.exit_code == 0, res.output
    conn = sqlite3.connect(db)
    (env, config_json), = conn.execute("SELECT env, config_json FROM runs").fetchall()
    assert env == "Acrobot-v1" and json.loads(config_json)["env_spec"]["variables"][0] == "cos1"
    rows = conn.execute("SELECT canonical_key, curve_json FROM evaluations WHERE trained = 1").fetchall()
    assert rows and all(k.startswith("sem1@Acrobot-v1:") for k, _ in rows)
    for _, curve in rows:  # no Acrobot episode ends within 2 x 256 steps: the worst return
        assert json.loads(curve)["mean_return"] == [-500.0, -500.0]
    res = invoke(*args, "--resume")
    assert res.exit_code == 0, res.output


def test_random_search_mountaincar_dqn_scores_returns(tmp_path: Path) -> None:
    db = tmp_path / "r.db"
    res = invoke("random-search", "--quick", "--env", "MountainCar-v0", "--algo", "dqn",
                 "--db", str(db), *TINY_SEARCH, "--set", "training.dqn.learning_starts=0")
    assert res.exit_code == 0, res.output
    rows = sqlite3.connect(db).execute(
        "SELECT curve_json, components_json FROM evaluations WHERE trained = 1").fetchall()
    for curve_json, comps_json in rows:
        curve, comps = json.loads(curve_json), json.loads(comps_json)
        assert np.all(np.asarray(curve["mean_return"]) == -200.0)  # -1 per step, 200-step limit
        assert comps["performance"] == -400.0


def test_evolve_runs_the_sparse_tasks_on_the_worker_backends(tmp_path: Path) -> None:
    res = invoke("evolve", "--env", "MountainCar-v0", "--db", str(tmp_path / "x.db"),
                 *TINY_SEARCH[:-2], "--backend", "processes", "--workers", "2")
    assert res.exit_code == 0, res.output
