"""Issue 26, part 2: trained agents you can keep (train --save, load_agent, predict, evaluate)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

import symreward
from symreward.cli import main
from symreward.training import (Agent, AgentError, evaluate_agent, load_agent, run_training,
                                save_agents)
from symreward.training.agents import AGENT_FILE, WEIGHTS_FILE


def _run(algo: str = "ppo", steps: int = 1024, seeds=(0, 1), env: str = "CartPole", **kw):
    return run_training(algo=algo, env=env, shaping_tree=None, shaping_label="none",
                        seeds=list(seeds), steps=steps, keep_params=True, **kw)


def _reference_values(params: dict, net: str, obs: np.ndarray, activation: str) -> np.ndarray:
    """The training's own network class (StackedMLP) with the saved weights, on obs (n, D)."""
    from symreward.rl.network import StackedMLP

    layers = sum(1 for k in params if k.startswith(f"{net}.W"))
    sizes = [params[f"{net}.W0"].shape[0]] + [params[f"{net}.W{i}"].shape[1] for i in range(layers)]
    mlp = StackedMLP(1, sizes, activation=activation)
    with torch.no_grad():
        for i in range(layers):
            mlp.params[2 * i][0].copy_(torch.from_numpy(params[f"{net}.W{i}"]))
            mlp.params[2 * i + 1][0, 0].copy_(torch.from_numpy(params[f"{net}.b{i}"]))
        out = mlp.forward(torch.from_numpy(obs.astype(np.float32))[None])
    return out[0].numpy()


@pytest.mark.parametrize(("algo", "net", "activation"), [("ppo", "actor", "tanh"),
                                                         ("dqn", "q", "relu")])
def test_a_saved_agent_keeps_the_final_weights_and_acts_as_the_trained_network(
        tmp_path: Path, algo: str, net: str, activation: str) -> None:
    run = _run(algo, steps=1024 if algo == "ppo" else 600)
    folders = save_agents(run, tmp_path / "agents")
    assert [f.name for f in folders] == ["seed0", "seed1"]
    obs = np.random.default_rng(1).normal(size=(64, 4))
    for folder, result in zip(folders, run.results):
        agent = load_agent(folder)
        assert isinstance(agent, Agent) and agent.algo == algo and agent.seed == result.seed
        for i, (w, b) in enumerate(agent.layers):  # bit for bit
            np.testing.assert_array_equal(w, result.params[f"{net}.W{i}"])
            np.testing.assert_array_equal(b, result.params[f"{net}.b{i}"])
        expected = _reference_values(result.params, net, obs, activation)
        np.testing.assert_allclose(agent.action_values(obs), expected, rtol=1e-5, atol=1e-6)
        assert (agent.predict(obs) == expected.argmax(axis=1)).all()
        assert agent.predict(obs[0]) == int(expected[0].argmax())
        assert isinstance(agent.predict(obs[0]), int)
    # the two seeds trained differently, so their saved networks differ
    a, b = (load_agent(f) for f in folders)
    assert not np.array_equal(a.layers[0][0], b.layers[0][0])


def test_the_description_says_what_acting_and_reproducing_need(tmp_path: Path) -> None:
    run = _run("dqn", steps=600, seeds=(3,))
    (folder,) = save_agents(run, tmp_path)
    meta = json.loads((folder / AGENT_FILE).read_text())
    assert meta["algo"] == "dqn" and meta["env"] == "CartPole" and meta["seed"] == 3
    assert meta["variables"] == ["x", "v", "theta", "omega"] and meta["num_actions"] == 2
    assert meta["exploration_rate"] == run.config["end_e"] == 0.1
    assert meta["config"] == run.config and meta["shaping"] == "none"
    assert meta["versions"]["torch"] == torch.__version__
    assert not (folder / WEIGHTS_FILE).read_bytes().startswith(b"\x80")  # not a pickle


def _tiny_agent(**kw) -> Agent:
    """One linear layer: action values = the (normalised) observation itself."""
    eye = (np.eye(2, dtype=np.float32), np.zeros(2, dtype=np.float32))
    return Agent(algo=kw.pop("algo", "ppo"), env="CartPole", variables=("a", "b"),
                 num_actions=2, layers=(eye,), activation="tanh", **kw)


def test_observation_normalisation_is_vecnormalize_s_by_hand() -> None:
    agent = _tiny_agent(obs_mean=np.array([1.0, -2.0]), obs_var=np.array([4.0, 0.25]),
                        clip_obs=1.5, norm_epsilon=0.0)
    # (3 - 1) / 2 = 1; (-2 - -2) / 0.5 = 0  |  (11 - 1) / 2 = 5 -> clipped to 1.5; (-3 + 2) / 0.5 = -2 -> -1.5
    np.testing.assert_allclose(agent.action_values([[3.0, -2.0], [11.0, -3.0]]),
                               [[1.0, 0.0], [1.5, -1.5]])
    assert agent.predict([3.0, -2.0]) == 0 and agent.predict([-3.0, 0.0]) == 1


def test_stochastic_actions_follow_the_policy_and_the_exploration_rate() -> None:
    n = 20_000
    ppo = _tiny_agent()  # logits (log 3, 0): action 0 with probability 3/4
    obs = np.tile([np.log(3.0), 0.0], (n, 1))
    actions = ppo.predict(obs, deterministic=False, rng=np.random.default_rng(0))
    assert abs((actions == 0).mean() - 0.75) < 0.01
    dqn = _tiny_agent(algo="dqn", exploration_rate=0.4)  # greedy 0; explores uniformly 40%
    actions = dqn.predict(obs, deterministic=False, rng=np.random.default_rng(0))
    assert abs((actions == 1).mean() - 0.2) < 0.01
    # the agent's own generator, seeded by its training seed: the same draws on every load
    assert (_tiny_agent(seed=5).predict(obs[:50], deterministic=False)
            == _tiny_agent(seed=5).predict(obs[:50], deterministic=False)).all()


def test_predict_refuses_observations_of_the_wrong_shape() -> None:
    with pytest.raises(ValueError, match=r"obs: expected shape \(2,\) or \(n, 2\) \(a, b\), got \(3,\)"):
        _tiny_agent().predict([1.0, 2.0, 3.0])


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("saved")
    save_agents(_run("ppo", steps=1024, seeds=(0,)), folder)
    return folder / "seed0"


def _copy(saved: Path, tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(saved, tmp_path / "agent"))


@pytest.mark.parametrize(("damage", "needle"), [
    (lambda d: (d / AGENT_FILE).unlink(), "agent.json: missing"),
    (lambda d: (d / WEIGHTS_FILE).unlink(), "weights.safetensors: missing"),
    (lambda d: (d / AGENT_FILE).write_text("{"), "agent.json: not valid JSON"),
    (lambda d: (d / AGENT_FILE).write_text('{"format": "other"}'), "not a symreward agent"),
    (lambda d: _edit(d, format_version=2), "format_version 2; this symreward reads version 1"),
    (lambda d: _edit(d, algo="sac"), "algo 'sac' (known: ppo, dqn)"),
    (lambda d: _edit(d, num_actions=3), "must end in 3 outputs"),
    (lambda d: _edit(d, variables=["x", "v", "theta"]), "do not chain from width 3"),
    (lambda d: (d / WEIGHTS_FILE).write_bytes(b"\x80\x04junk"), "not a readable safetensors"),
])
def test_a_damaged_saved_agent_is_one_error_naming_the_file(saved, tmp_path, damage, needle) -> None:
    folder = _copy(saved, tmp_path)
    damage(folder)
    with pytest.raises(AgentError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        load_agent(folder)


def _edit(folder: Path, **changes) -> None:
    meta = json.loads((folder / AGENT_FILE).read_text())
    meta.update(changes)
    (folder / AGENT_FILE).write_text(json.dumps(meta))


def test_non_finite_weights_are_refused(saved, tmp_path) -> None:
    from safetensors.numpy import load_file, save_file

    folder = _copy(saved, tmp_path)
    tensors = load_file(folder / WEIGHTS_FILE)
    tensors["actor.b0"][3] = np.nan
    save_file(tensors, folder / WEIGHTS_FILE)
    with pytest.raises(AgentError, match="tensor 'actor.b0' must be finite float32"):
        load_agent(folder)


def test_evaluation_is_a_pure_function_of_its_seed_and_runs_unshaped(saved) -> None:
    agent = load_agent(saved)
    first = evaluate_agent(agent, episodes=4, seed=7)
    again = evaluate_agent(agent, episodes=4, seed=7)
    np.testing.assert_array_equal(first.returns, again.returns)
    np.testing.assert_array_equal(first.lengths, again.lengths)
    # CartPole's unshaped reward is 1 per step: the return is the length
    np.testing.assert_array_equal(first.returns, first.lengths.astype(float))
    other = evaluate_agent(agent, episodes=4, seed=8)
    assert not np.array_equal(first.lengths, other.lengths)
    summary = first.summary()
    assert summary["episodes"] == 4 and summary["mean_length"] == first.lengths.mean()


def test_an_env_that_does_not_fit_the_agent_is_refused(saved) -> None:
    with pytest.raises(AgentError, match=r"does not fit MountainCar-v0 \(\(2,\) observations, 3 actions\)"):
        evaluate_agent(load_agent(saved), env="MountainCar-v0", episodes=1)


def test_cli_train_save_then_evaluate(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "agents"
    res = runner.invoke(main, ["train", "--seeds", "0-1", "--steps", "1024", "--save", str(out),
                               "--eval-every", "0"])
    assert res.exit_code == 0, res.output
    assert f"saved 2 agents into {out}" in res.output
    res = runner.invoke(main, ["evaluate", str(out), "--episodes", "3", "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.output)["agents"]
    assert [Path(r["agent"]).name for r in rows] == ["seed0", "seed1"]
    assert all(r["episodes"] == 3 and r["env"] == "CartPole" for r in rows)
    # one agent, a CartPole variant: the physics of the variant
    res = runner.invoke(main, ["evaluate", str(out / "seed1"), "--env", "HighGravity",
                               "--episodes", "2"])
    assert res.exit_code == 0, res.output
    assert res.output.startswith("HighGravity, 2 greedy episodes per agent, unshaped")


@pytest.mark.parametrize(("args", "needle"), [
    (["evaluate", "{empty}"], "holds no saved agent"),
    (["evaluate", "{saved}", "--env", "MountainCar-v0"], "does not fit MountainCar-v0"),
    (["evaluate", "{saved}", "--env", "NoSuchEnv"], "unknown environment 'NoSuchEnv'"),
    (["train", "--save", "{file}", "--steps", "512", "--seeds", "0"], "is a file"),
])
def test_cli_refusals_are_one_error_line(tmp_path, saved, args, needle) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "file").write_text("x")
    args = [a.format(empty=tmp_path / "empty", saved=saved, file=tmp_path / "file") for a in args]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2, res.output
    errors = [line for line in res.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and needle in errors[0], res.output


def test_api_train_saves_stores_and_takes_config_layers(tmp_path: Path) -> None:
    db, save = tmp_path / "s.db", tmp_path / "agents"
    results = symreward.train(seeds=[0], steps=1024, eval_every=0, db=db, group="mine",
                              save=save, overrides=["training.ppo.learning_rate=0.001"])
    assert results[0].params is not None
    agent = symreward.load_agent(save / "seed0")
    assert agent.info["config"]["learning_rate"] == 0.001
    store = symreward.open_store(db)
    assert list(store.runs["group_label"]) == ["mine"]
    assert store.runs["config"].iloc[0]["rl"]["learning_rate"] == 0.001
    summary = symreward.evaluate(save / "seed0", episodes=2)
    assert summary["episodes"] == 2 and len(summary["lengths"]) == 2


@pytest.mark.slow
def test_an_agent_that_solved_in_training_solves_on_gymnasium(tmp_path: Path) -> None:
    """Seed 0's greedy evaluation during training reaches 500 on every episode by the end; the
    saved policy, on gymnasium's own resets, keeps CartPole's threshold."""
    from symreward.hyperparams import EvalConfig

    run = _run("ppo", steps=149_504, seeds=(0,), eval_config=EvalConfig(every=5_120, episodes=5))
    assert run.results[0].eval_curve.mean_lengths[-1] == 500
    (folder,) = save_agents(run, tmp_path)
    assert evaluate_agent(load_agent(folder), episodes=20, seed=0).summary()["solved"]


README = Path(__file__).resolve().parents[1] / "README.md"


def _tour_snippet() -> str:
    """The README tour's python block that trains, saves, loads and predicts."""
    import re

    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    (block,) = [b for b in blocks if "load_agent" in b]
    return block


def test_the_readme_tour_snippet_runs_on_gymnasium_s_own_cartpole(tmp_path, monkeypatch) -> None:
    """The tour's train -> save -> load -> predict, at 1,024 steps instead of the default."""
    code = _tour_snippet()
    assert 'save="agents/"' in code and "agent.predict(obs, deterministic=True)" in code
    code = code.replace("seeds=range(4)", "seeds=range(4), steps=1024, eval_every=0")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)  # the README's own code, not user data
    assert scope["action"] in (0, 1)
    assert sorted(p.name for p in (tmp_path / "agents").iterdir()) == [f"seed{i}" for i in range(4)]
