"""Periodic greedy evaluation: it equals a hand-run greedy rollout of the same weights, it
never perturbs training, and it lands on the documented steps."""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np
import pytest
import torch

from symreward.envs.cartpole import RESET_HIGH, RESET_LOW
from symreward.rl import AgentSpec, DQNConfig, PPOConfig, train_population
from symreward.rl.config import EvalConfig
from symreward.rl.evaluation import eval_reset_noise
from symreward.rl.fused import kernels

IMPLEMENTATIONS = ["torch", "auto"] if kernels() is not None else ["torch"]


def _config(algo: str, *, eval_every: int | None, **kw) -> PPOConfig | DQNConfig:
    ev = None if eval_every is None else EvalConfig(every=eval_every, episodes=3)
    if algo == "ppo":
        return PPOConfig(total_timesteps=512 * 8, eval=ev, **kw)
    return DQNConfig(total_timesteps=3000, learning_starts=500, eval=ev, **kw)


def _reference_net(params: dict[str, np.ndarray], net: str, activation: type) -> torch.nn.Module:
    """torch.nn.Sequential of a result's stored weights (W (in, out) is Linear's weight.T)."""
    layers: list[torch.nn.Module] = []
    n = sum(1 for k in params if k.startswith(f"{net}.W"))
    for i in range(n):
        lin = torch.nn.Linear(*params[f"{net}.W{i}"].shape)
        with torch.no_grad():
            lin.weight.copy_(torch.from_numpy(params[f"{net}.W{i}"]).T)
            lin.bias.copy_(torch.from_numpy(params[f"{net}.b{i}"]))
        layers += [lin, activation()] if i < n - 1 else [lin]
    return torch.nn.Sequential(*layers)


def _hand_greedy_length(policy: torch.nn.Module, start: np.ndarray) -> int:
    """One gymnasium CartPole-v1 episode from ``start`` acting by argmax of ``policy``."""
    env = gymnasium.make("CartPole-v1")
    env.reset(seed=0)
    env.unwrapped.state = start.copy()
    obs = np.asarray(start, dtype=np.float32)
    for length in range(1, 501):
        with torch.no_grad():
            action = int(policy(torch.from_numpy(obs)).argmax())
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            return length
    raise AssertionError("CartPole-v1 truncates at 500 steps")


@pytest.mark.parametrize("implementation", IMPLEMENTATIONS)
@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_last_evaluation_equals_a_hand_run_greedy_rollout(algo: str, implementation: str) -> None:
    """With ``every`` = the budget, the one evaluation runs on the final weights: replay it with
    gymnasium's CartPole and a torch.nn copy of those weights from the documented start states."""
    seeds = [3, 11]
    cfg = _config(algo, eval_every=None, precision="fp32")
    cfg = dataclasses.replace(cfg, eval=EvalConfig(every=cfg.total_timesteps, episodes=4))
    res = _train_keep(algo, seeds, cfg, implementation)
    starts = RESET_LOW + (RESET_HIGH - RESET_LOW) * eval_reset_noise(seeds, 0, 4).numpy()
    net, act = ("actor", torch.nn.Tanh) if algo == "ppo" else ("q", torch.nn.ReLU)
    for k, r in enumerate(res):
        curve = r.eval_curve
        assert curve.steps.tolist() == [cfg.total_timesteps]
        policy = _reference_net(r.params, net, act)
        hand = [_hand_greedy_length(policy, starts[k, j]) for j in range(4)]
        assert curve.lengths[0].tolist() == hand
        assert curve.returns[0].tolist() == [float(h) for h in hand]  # CartPole: 1 per step


def _train_keep(algo: str, seeds: list[int], cfg, implementation: str) -> list:
    from symreward.rl.dqn import train_dqn
    from symreward.rl.ppo import train_ppo

    train = train_ppo if algo == "ppo" else train_dqn
    return train([AgentSpec(seed=s) for s in seeds], cfg, keep_params=True,
                 implementation=implementation)


@pytest.mark.parametrize("implementation", IMPLEMENTATIONS)
@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_training_is_bit_identical_with_evaluation_on_or_off(algo: str, implementation: str) -> None:
    seeds = [0, 5, 9]
    off = _train_keep(algo, seeds, _config(algo, eval_every=None), implementation)
    on = _train_keep(algo, seeds, _config(algo, eval_every=500), implementation)
    for a, b in zip(off, on, strict=True):
        assert a.eval_curve is None and b.eval_curve is not None and b.eval_curve.steps.size > 1
        for name in ("episode_end_steps", "episode_lengths", "episode_returns"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        for name, values in a.update_metrics.items():
            assert np.array_equal(values, b.update_metrics[name]), name
        for name, values in a.params.items():
            assert np.array_equal(values, b.params[name]), name
        assert a.steps_to_threshold == b.steps_to_threshold


def test_evaluation_points_land_on_the_first_update_at_or_after_each_multiple() -> None:
    # PPO updates every 512 steps: every 700 -> 1024 (>= 700), 1536 (>= 1400), 2560 (>= 2100),
    # 3072 (>= 2800), 3584 (>= 3500); DQN trains every 10 steps: every 500 -> 500, 1000, ...
    (ppo,) = train_population("ppo", [AgentSpec(seed=1)], config=_config("ppo", eval_every=700))
    assert ppo.eval_curve.steps.tolist() == [1024, 1536, 2560, 3072, 3584]
    assert ppo.eval_curve.lengths.shape == (5, 3)
    (dqn,) = train_population("dqn", [AgentSpec(seed=1)], config=_config("dqn", eval_every=1000))
    assert dqn.eval_curve.steps.tolist() == [1000, 2000, 3000]


def test_an_agents_evaluation_does_not_depend_on_its_population() -> None:
    cfg = _config("ppo", eval_every=1024)
    (alone,) = train_population("ppo", [AgentSpec(seed=7)], config=cfg)
    together = train_population("ppo", [AgentSpec(seed=s) for s in (2, 7, 4)], config=cfg)
    assert np.array_equal(alone.eval_curve.lengths, together[1].eval_curve.lengths)
    assert not np.array_equal(together[0].eval_curve.lengths, together[1].eval_curve.lengths)


def test_eval_start_states_are_the_agents_own_and_fresh_each_time() -> None:
    a = eval_reset_noise([1, 2], 0, 5)
    assert a.shape == (2, 5, 4) and float(a.min()) >= 0.0 and float(a.max()) < 1.0
    assert torch.equal(a[1], eval_reset_noise([2], 0, 5)[0])       # row k: agent k's seed only
    assert not torch.equal(a, eval_reset_noise([1, 2], 1, 5))      # a new draw per evaluation


def test_eval_config_is_checked_and_round_trips_through_a_dict() -> None:
    with pytest.raises(ValueError, match="every"):
        EvalConfig(every=0)
    cfg = PPOConfig(eval={"every": 1024, "episodes": 2})
    assert cfg.eval == EvalConfig(every=1024, episodes=2)
    from symreward.rl import config_to_dict

    assert config_to_dict(cfg)["eval"] == {"every": 1024, "episodes": 2}
    assert "eval" not in config_to_dict(PPOConfig())  # as configs were stored before


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_bench_measures_the_evaluation_overhead_with_full_length_episodes(algo: str) -> None:
    from symreward.bench.training import eval_overhead

    out = eval_overhead(algo, 2, 1024, repeats=1, eval_config=EvalConfig(every=512))
    assert out["env_steps_per_s_off"] > 0 and out["env_steps_per_s_on"] > 0
    # the worst case is timed on policies that last all 500 steps (it raises otherwise)
    assert out["full_length_eval_s"] > 0
    assert out["full_length_overhead"] == pytest.approx(
        out["full_length_eval_s"] / (512 * 2 / out["env_steps_per_s_off"]))
