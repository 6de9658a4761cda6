"""The analysis, ``inspect``, ``expr show`` and the worker backends on MountainCar-v0 and
Acrobot-v1 stores (issue 13): each run's env spec decides the variables, the probe box, the
measure (episode return) and the threshold; groups of different environments are never
compared."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cli import main

TINY = ["--set", "search.population=4", "--set", "search.generations=2",
        "--set", "training.phases=2",
        # 2 phases cannot reach the goal: the signal check would refuse (tests/test_search_signal.py)
        "--set", "search.signal_check=false"]


def invoke(*args: str):
    return CliRunner().invoke(main, list(args))


def _evolve(db: Path, env: str, *extra: str) -> None:
    res = invoke("evolve", "--env", env, *TINY, "--db", str(db), *extra)
    assert res.exit_code == 0, res.output


def _evaluations(db: Path) -> list[tuple]:
    with sqlite3.connect(db) as conn:
        return conn.execute(
            "SELECT generation, idx, parent_ids, operator, expr, canonical_key, train_seed, "
            "curve_json, components_json, fitness, trained, reused_from FROM evaluations "
            "ORDER BY eval_id").fetchall()


@pytest.fixture(scope="module")
def stores(tmp_path_factory) -> dict[str, Path]:
    """One tiny evolve per sparse environment (in-process)."""
    root = tmp_path_factory.mktemp("envs")
    out = {}
    for env in ("MountainCar-v0", "Acrobot-v1"):
        out[env] = root / f"{env}.db"
        _evolve(out[env], env, "--backend", "inprocess")
    return out


VARIABLES = {"MountainCar-v0": ("position", "velocity"),
             "Acrobot-v1": ("cos1", "sin1", "cos2", "sin2", "omega1", "omega2")}


@pytest.mark.parametrize("env", ["MountainCar-v0", "Acrobot-v1"])
def test_analyze_an_evolve_store_end_to_end(stores, tmp_path: Path, env: str) -> None:
    lx, fig = tmp_path / "latex", tmp_path / "fig"
    res = invoke("analyze", str(stores[env]), "--stats", "--json", "--latex", str(lx),
                 "--figures", str(fig), "--resamples", "200")
    assert res.exit_code == 0, res.output
    report = json.loads(res.output[res.output.index("{"):res.output.rindex("}") + 1])
    best = report["best_expressions"]
    assert best and all(r["env"] == env and r["status"] != "invalid" for r in best)
    used = " ".join(r["expr"] for r in best)
    assert any(v in used for v in VARIABLES[env])
    assert all(c["env"] == env for c in report["clusters"]["behaviour"])
    assert report["diversity"] and all(np.isfinite(r["semantic_diversity"])
                                       for r in report["diversity"])
    assert (lx / "best_expressions.tex").exists() and (fig / "best_tree.png").exists()
    text = invoke("analyze", str(stores[env]), "--resamples", "200")
    assert text.exit_code == 0, text.output
    assert "env" in text.output and env in text.output


@pytest.mark.parametrize("env", ["MountainCar-v0", "Acrobot-v1"])
def test_inspect_best_names_the_env_and_its_measure(stores, env: str) -> None:
    res = invoke("inspect", str(stores[env]), "--best", "2")
    assert res.exit_code == 0, res.output
    line = next(l for l in res.output.splitlines() if l.strip().startswith("env:"))
    assert env in line and ", ".join(VARIABLES[env]) in line
    assert "measure: episode return" in line
    data = json.loads(invoke("inspect", str(stores[env]), "--best", "1", "--json").output)
    assert data["best"][0]["env"] == env and data["best"][0]["simplified"]


def test_processes_backend_on_mountaincar_stores_what_inprocess_stores(stores,
                                                                       tmp_path: Path) -> None:
    db = tmp_path / "p.db"
    _evolve(db, "MountainCar-v0", "--backend", "processes", "--workers", "2")
    assert _evaluations(db) == _evaluations(stores["MountainCar-v0"])
    (config,) = [json.loads(r[0]) for r in sqlite3.connect(db).execute(
        "SELECT config_json FROM runs")]
    assert config["training"]["backend"] == "processes"


@pytest.fixture(scope="module")
def train_store(tmp_path_factory) -> Path:
    """Two groups of MountainCar trainings (returns of -200 per episode)."""
    db = tmp_path_factory.mktemp("train") / "t.db"
    for shaping in ("none", "manual"):
        res = invoke("train", "--env", "MountainCar-v0", "--shaping", shaping, "--steps", "4096",
                     "--seeds", "0-2", "--eval-every", "2048", "--eval-episodes", "2",
                     "--db", str(db), "--group", f"MC/{shaping}")
        assert res.exit_code == 0, res.output
    return db


def test_trainings_use_the_return_and_its_threshold(train_store: Path, tmp_path: Path) -> None:
    res = invoke("analyze", str(train_store), "--stats", "--json", "--figures",
                 str(tmp_path / "fig"), "--resamples", "200")
    assert res.exit_code == 0, res.output
    report = json.loads(res.output[res.output.index("{"):res.output.rindex("}") + 1])
    summary = report["training"]["summary"]
    assert [r["measure"] for r in summary] == ["return >= -110"] * 2
    # the unshaped return of an unsolved MountainCar episode is -200 (its length is 200)
    assert all(r["final_iqm"] == -200.0 for r in summary)
    assert all(r["auc_iqm"] == 0.0 for r in summary)  # the worst return throughout
    floors = {r["metric"]: r["floor"] for r in report["training"]["convergence"]
              if r["group"] == "MC/none"}
    assert floors["trailing-10"] < 7600  # not CartPole's 10 x 475 steps (16 envs x 1 step)
    assert (tmp_path / "fig" / "learning_curves_MC.png").exists()
    assert (tmp_path / "fig" / "eval_curves_MC.png").exists()


def test_learning_curve_axis_says_episode_return(train_store: Path, tmp_path: Path,
                                                 monkeypatch) -> None:
    from symreward.analysis import figures

    seen = []
    real = figures.learning_curves

    def spy(*args, **kwargs):
        seen.append((kwargs.get("ylabel"), kwargs.get("threshold")))
        return real(*args, **kwargs)

    monkeypatch.setattr(figures, "learning_curves", spy)
    res = invoke("analyze", str(train_store), "--figures", str(tmp_path / "fig"),
                 "--resamples", "200")
    assert res.exit_code == 0, res.output
    assert seen and all("episode return" in label and threshold == -110.0
                        for label, threshold in seen)


def test_groups_of_different_envs_are_never_compared(tmp_path: Path) -> None:
    db = tmp_path / "mixed.db"
    for env, group in (("CartPole", "X/cartpole"), ("MountainCar-v0", "X/mountaincar")):
        _evolve(db, env, "--backend", "inprocess", "--group", group, "--runs", "2")
    res = invoke("analyze", str(db), "--stats", "--json", "--resamples", "200")
    assert res.exit_code == 0, res.output
    report = json.loads(res.output[res.output.index("{"):res.output.rindex("}") + 1])
    assert report["evolution"]["comparisons"] == []
    assert any("compared only with groups of the same environment" in w
               for w in report["warnings"])
    envs = {r["env"] for r in report["best_expressions"]}
    assert envs == {"CartPole", "MountainCar-v0"}
    parsed = {r["env"]: r["status"] for r in report["best_expressions"]}
    assert "invalid" not in parsed.values()


def test_rl_spec_names_the_env_only_outside_cartpole() -> None:
    from symreward.backends.inprocess import TrainingEvaluator
    from symreward.backends.payload import rl_spec, task_env
    from symreward.config import load_config
    from symreward.envs.spec import ACROBOT, CARTPOLE

    cart = rl_spec(TrainingEvaluator.from_config(load_config()))
    assert "env_name" not in cart and task_env(cart) is CARTPOLE
    acro = rl_spec(TrainingEvaluator.from_config(load_config(options={"env": "Acrobot-v1"})))
    assert acro["env_name"] == "Acrobot-v1" and task_env(acro) is ACROBOT
    with pytest.raises(ValueError, match="unknown env_name"):
        task_env({"env_name": "LunarLander-v3"})


def test_worker_parses_and_trains_with_the_task_envs_variables() -> None:
    from symreward.backends.inprocess import TrainingEvaluator
    from symreward.backends.payload import decode_results, encode_task, rl_spec
    from symreward.backends.worker import train_batch
    from symreward.config import load_config

    cfg = load_config(options={"env": "MountainCar-v0"}, overrides=["training.phases=2"])
    spec = rl_spec(TrainingEvaluator.from_config(cfg))
    jobs = [("neg(velocity)", 3), ("mul(position, 0.5)", 4)]
    results = decode_results(train_batch(encode_task(spec, jobs)))
    assert [r.seed for r in results] == [3, 4]
    # MountainCar's unshaped reward: -1 per step, so each episode's return is minus its length
    assert all(np.array_equal(r.episode_returns, -r.episode_lengths) for r in results)
    cartpole = {k: v for k, v in spec.items() if k != "env_name"}
    with pytest.raises(ValueError, match="velocity"):
        train_batch(encode_task(cartpole, jobs))  # read with CartPole's variables


def test_memory_estimate_uses_the_envs_obs_size_and_actions() -> None:
    from symreward.backends import resources
    from symreward.config import load_config

    def mlp(sizes):
        return sum(a * b + b for a, b in zip(sizes, sizes[1:]))

    def sizes(t, row):
        """The terms of one fitness run's sizes (minibatch, records, episodes)."""
        steps = t.total_timesteps
        episodes = resources.EPISODE_BYTES * (steps // resources.EPISODE_STEPS)
        if t.algo == "ppo":
            p = t.ppo
            return (resources.ACTIVATION_BYTES * 2 * sum(p.hidden) * p.minibatch_size
                    + resources.RECORD_BYTES * t.phases + episodes)
        d = t.dqn
        return (d.batch_size * (row + resources.ACTIVATION_BYTES * 2 * sum(d.hidden))
                + resources.ROLLOUT_STEP_BYTES * d.num_envs * d.train_frequency
                + resources.RECORD_BYTES * (steps // d.num_envs // d.train_frequency + 1)
                + episodes)

    cfg = load_config(options={"env": "Acrobot-v1", "training.algo": "dqn"})
    d = cfg.training.dqn
    expected = (resources.AGENT_BYTES + resources.PARAM_BYTES * 2 * mlp((6, *d.hidden, 3))
                + 4 * (2 * 6 + 3) * d.buffer_size + sizes(cfg.training, 4 * (2 * 6 + 3)))
    assert resources.estimate_memory(cfg).agent_bytes == expected
    cfg = load_config(options={"env": "MountainCar-v0"})
    p = cfg.training.ppo
    expected = (resources.AGENT_BYTES + resources.PARAM_BYTES * (
        mlp((2, *p.hidden, 3)) + mlp((2, *p.hidden, 1)))
        + resources.ROLLOUT_STEP_BYTES * p.num_envs * p.num_steps + sizes(cfg.training, 0))
    assert resources.estimate_memory(cfg).agent_bytes == expected
    # CartPole: 4 inputs, 2 actions, 44-byte replay rows, as always
    cart = load_config(options={"training.algo": "dqn"})
    d = cart.training.dqn
    assert resources.estimate_memory(cart).agent_bytes == (
        resources.AGENT_BYTES + resources.PARAM_BYTES * 2 * mlp((4, *d.hidden, 2))
        + resources.REPLAY_ROW_BYTES * d.buffer_size
        + sizes(cart.training, resources.REPLAY_ROW_BYTES))


def test_expr_show_reads_an_envs_variables() -> None:
    res = invoke("expr", "show", "--env", "MountainCar-v0", "velocity * velocity + position")
    assert res.exit_code == 0, res.output
    assert "position + velocity ** 2" in res.output
    bad = invoke("expr", "show", "--env", "MountainCar-v0", "theta")
    assert bad.exit_code != 0 and "allowed variables (of MountainCar-v0)" in bad.output
