"""DQN's ``gradient_steps`` (issue 24, section 2): TD updates per train, as SB3's
``gradient_steps`` (the RL Zoo's MountainCar-v0: 8 per 16 env steps).

Each gradient step draws its own minibatch (replay stream counter = the run's gradient step, so
one step per train draws what it always drew) and is one Adam step; the target network is still
copied every ``target_network_frequency`` trains; a train's ``td_loss`` / ``q_mean`` are the
means over its steps. The torch and fused implementations agree (as
tests/test_rl_classic_fused.py checks them with one step), an agent in a population equals the
agent alone, and the default (1) leaves the stored config and the fingerprint as they were.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from symreward.canonical import evaluation_fingerprint
from symreward.config import ConfigError, load_config, with_legacy_values
from symreward.envs.spec import ENV_SPECS
from symreward.expr import parse_expr
from symreward.hyperparams import DQNConfig, config_to_dict
from symreward.native import kernels
from symreward.rl import AgentSpec, Shaping
from symreward.rl.config import EvalConfig
from symreward.rl.dqn import train_dqn
from symreward.rl.dqn_impl import FusedDQN, TorchDQN

needs_kernels = pytest.mark.skipif(kernels() is None, reason="fused kernels not built here")


def _agents(name: str) -> list[AgentSpec]:
    spec = ENV_SPECS[name]
    p = spec.make_params()
    tree = parse_expr(spec.manual_shaping, env=spec)
    return [AgentSpec(seed=1, env=p), AgentSpec(seed=2, shaping=Shaping(tree=tree), env=p),
            AgentSpec(seed=3, env=p)]


def _cfg(**kw) -> DQNConfig:
    base = dict(total_timesteps=800, learning_starts=200, precision="fp32", gradient_steps=3,
                target_network_frequency=7)
    base.update(kw)
    return DQNConfig(**base)


@needs_kernels
@pytest.mark.parametrize("name", ["CartPole", "MountainCar-v0", "Acrobot-v1"])
def test_fused_and_torch_train_alike_with_several_gradient_steps(name: str) -> None:
    agents = _agents(name)
    cfg = _cfg(eval=EvalConfig(every=400, episodes=2), max_grad_norm=10.0)
    fused, ref = (train_dqn(agents, cfg, keep_params=True, implementation=how)
                  for how in ("auto", "torch"))
    for a, b in zip(fused, ref):
        np.testing.assert_array_equal(a.episode_lengths, b.episode_lengths)
        np.testing.assert_array_equal(a.episode_returns, b.episode_returns)
        np.testing.assert_array_equal(a.eval_curve.lengths, b.eval_curve.lengths)
        np.testing.assert_array_equal(a.update_metrics["step"], b.update_metrics["step"])
        np.testing.assert_allclose(a.update_metrics["td_loss"], b.update_metrics["td_loss"],
                                   rtol=1e-4, atol=1e-5)
        for key in a.params:
            np.testing.assert_allclose(a.params[key], b.params[key], rtol=0, atol=1e-5)


@pytest.mark.parametrize("implementation", ["torch", "auto"])
def test_each_train_takes_its_gradient_steps(implementation: str,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """G updates per train, Adam steps 1, 2, ... over the run, a fresh minibatch each; the
    target copied every ``target_network_frequency`` trains; the train's TD loss the mean of
    its steps'; the first step draws the minibatch one step per train draws."""
    calls: dict[int, list] = {}
    syncs: dict[int, int] = {}

    def spy(cls):
        update, sync = cls.update, cls.sync_target

        def spy_update(self, replay, rows, *, step, td, q):
            update(self, replay, rows, step=step, td=td, q=q)
            calls[G].append((step, rows.clone(), td.clone()))

        def spy_sync(self):
            syncs[G] += 1
            sync(self)

        monkeypatch.setattr(cls, "update", spy_update)
        monkeypatch.setattr(cls, "sync_target", spy_sync)

    spy(TorchDQN)
    spy(FusedDQN)  # (AgentStepDQN inherits it)
    results = {}
    for G in (1, 3):
        calls[G], syncs[G] = [], 0
        results[G] = train_dqn(_agents("CartPole"), _cfg(gradient_steps=G),
                               implementation=implementation)
    trains = len(results[1][0].update_metrics["step"])
    assert trains == len(results[3][0].update_metrics["step"]) > 14
    assert [c[0] for c in calls[3]] == list(range(1, 3 * trains + 1))
    assert [c[0] for c in calls[1]] == list(range(1, trains + 1))
    assert syncs[1] == syncs[3] == trains // 7
    assert torch.equal(calls[1][0][1], calls[3][0][1])        # gradient step 0: the same draw
    assert not torch.equal(calls[3][0][1], calls[3][1][1])    # then fresh minibatches
    td = torch.stack([c[2] for c in calls[3]]).view(trains, 3, -1).mean(1)  # (trains, K)
    for k, r in enumerate(results[3]):
        np.testing.assert_array_equal(r.update_metrics["td_loss"],
                                      td[:, k].numpy().astype(np.float64))


@pytest.mark.parametrize("implementation", ["torch", "auto"])
def test_an_agent_in_a_population_is_the_agent_alone(implementation: str) -> None:
    agents = _agents("MountainCar-v0")
    cfg = _cfg(gradient_steps=2)
    pop = train_dqn(agents, cfg, keep_params=True, implementation=implementation, agent_group=2)
    solo = train_dqn([agents[1]], cfg, keep_params=True, implementation=implementation)[0]
    np.testing.assert_array_equal(pop[1].episode_lengths, solo.episode_lengths)
    for key in solo.params:
        np.testing.assert_allclose(pop[1].params[key], solo.params[key], rtol=0, atol=1e-6)


def test_more_gradient_steps_change_the_training() -> None:
    one, eight = (train_dqn(_agents("CartPole")[:1], _cfg(gradient_steps=g), keep_params=True,
                            implementation="torch")[0] for g in (1, 8))
    assert any(not np.array_equal(one.params[k], eight.params[k]) for k in one.params)
    same = train_dqn(_agents("CartPole")[:1], _cfg(gradient_steps=1), keep_params=True,
                     implementation="torch")[0]
    for key in one.params:
        np.testing.assert_array_equal(one.params[key], same.params[key])


def test_the_key_its_default_and_the_fingerprint() -> None:
    assert DQNConfig().gradient_steps == 1
    assert "gradient_steps" not in config_to_dict(DQNConfig())
    assert config_to_dict(DQNConfig(gradient_steps=8))["gradient_steps"] == 8
    with pytest.raises(ConfigError, match="training.dqn.gradient_steps"):
        load_config(overrides=["training.dqn.gradient_steps=0"])
    with pytest.raises(ValueError, match="gradient_steps must be an int"):
        DQNConfig(gradient_steps=2.5)
    dqn = ["training.algo=dqn"]
    fp = evaluation_fingerprint(load_config(overrides=dqn), env_variant="CartPole")
    one = load_config(overrides=[*dqn, "training.dqn.gradient_steps=1"])
    eight = load_config(overrides=[*dqn, "training.dqn.gradient_steps=8"])
    assert evaluation_fingerprint(one, env_variant="CartPole") == fp
    assert evaluation_fingerprint(eight, env_variant="CartPole") != fp
    assert with_legacy_values({"training": {"dqn": {}}})["training"]["dqn"]["gradient_steps"] == 1
    from symreward.search.evaluation import rl_config_of

    rl = rl_config_of(load_config(overrides=[*dqn, "training.dqn.gradient_steps=8"], quick=True))
    assert isinstance(rl, DQNConfig) and rl.gradient_steps == 8
