"""Shaping changes the reward used for learning, never the tracked (unshaped) returns."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from symreward.expr import parse_expr
from symreward.rl import AgentSpec, PPOConfig, Shaping
from symreward.rl.config import DQNConfig
from symreward.rl.dqn import train_dqn
from symreward.rl.ppo import train_ppo
from symreward.rl.shaping import PopulationShaping


def test_population_shaping_per_agent_values_and_clip() -> None:
    theta = Shaping(tree=parse_expr("mul(theta, 10)"))
    clipped = Shaping(tree=parse_expr("mul(x, 100)"), clip=(-1.0, 2.0))
    sh = PopulationShaping([Shaping(), theta, clipped, theta], device=torch.device("cpu"))
    assert sh.active
    obs = torch.randn(5, 4, 3, 4)  # (T, K, E, 4)
    out = sh(obs, agent_dim=1)
    assert out.shape == (5, 4, 3)
    torch.testing.assert_close(out[:, 0], torch.zeros(5, 3))
    torch.testing.assert_close(out[:, 1], obs[:, 1, :, 2] * 10)
    torch.testing.assert_close(out[:, 3], obs[:, 3, :, 2] * 10)
    torch.testing.assert_close(out[:, 2], (obs[:, 2, :, 0] * 100).clamp(-1.0, 2.0))
    assert not PopulationShaping([Shaping()], device=torch.device("cpu")).active


def test_shaping_clip_validated() -> None:
    with pytest.raises(ValueError):
        Shaping(tree=None, clip=(1.0, -1.0))


def test_ppo_shaping_changes_learning_signal_not_tracked_returns() -> None:
    cfg = PPOConfig(total_timesteps=512)  # one update: the rollout happens before any learning
    big = Shaping(tree=parse_expr("add(5, mul(theta, 20))"))
    plain, shaped = train_ppo([AgentSpec(seed=4), AgentSpec(seed=4, shaping=big)], cfg, keep_params=True)
    # same policy during the first rollout -> identical episodes, returns are unshaped (= length)
    np.testing.assert_array_equal(plain.episode_lengths, shaped.episode_lengths)
    np.testing.assert_array_equal(shaped.episode_returns, shaped.episode_lengths.astype(float))
    # but the learner saw different rewards
    assert shaped.update_metrics["value_loss"][0] > 2 * plain.update_metrics["value_loss"][0]
    assert not np.allclose(plain.params["critic.W2"], shaped.params["critic.W2"])


def test_dqn_shaping_changes_learning_signal_not_tracked_returns() -> None:
    cfg = DQNConfig(total_timesteps=600, learning_starts=500, buffer_size=1000)
    big = Shaping(tree=parse_expr("add(5, mul(theta, 20))"))
    plain, shaped = train_dqn([AgentSpec(seed=4), AgentSpec(seed=4, shaping=big)], cfg)
    np.testing.assert_array_equal(shaped.episode_returns, shaped.episode_lengths.astype(float))
    # TD losses differ from the first train on (targets include the shaping term)
    assert not np.allclose(plain.update_metrics["td_loss"][:1], shaped.update_metrics["td_loss"][:1])
    # before learning starts both agents act with identical nets and random streams
    n = int(np.searchsorted(plain.episode_end_steps, 500))
    np.testing.assert_array_equal(plain.episode_lengths[:n], shaped.episode_lengths[:n])
