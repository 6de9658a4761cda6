"""Learning sanity: short runs improve over a random policy (random CartPole: ~22 steps)."""

from __future__ import annotations

import pytest

from symreward.rl import AgentSpec, DQNConfig, PPOConfig, train_population

RANDOM_POLICY_MEAN_LENGTH = 22.0


def test_short_ppo_run_improves_over_random() -> None:
    res = train_population("ppo", [AgentSpec(seed=0), AgentSpec(seed=1)],
                           config=PPOConfig(total_timesteps=512 * 40))
    for r in res:
        assert r.total_steps == 512 * 40
        assert r.final_mean_length > 2.5 * RANDOM_POLICY_MEAN_LENGTH
        assert r.episode_end_steps[-1] <= r.total_steps
        assert len(r.update_metrics["value_loss"]) == 40
        # entropy starts near log(2) and falls as the policy sharpens
        ent = r.update_metrics["entropy"]
        assert 0.68 < ent[0] <= 0.6932 and ent[-1] < ent[0]


def test_progress_callback_reports_agent_steps() -> None:
    seen: list[tuple[int, int]] = []
    train_population("ppo", [AgentSpec(seed=0)], config=PPOConfig(total_timesteps=1024),
                     progress=lambda d, t: seen.append((d, t)))
    assert seen == [(512, 1024), (1024, 1024)]
    seen.clear()
    train_population("dqn", [AgentSpec(seed=0)], config=DQNConfig(total_timesteps=100, learning_starts=50),
                     progress=lambda d, t: seen.append((d, t)))
    assert seen[-1] == (100, 100)


@pytest.mark.slow
def test_dqn_learns_in_100k_steps() -> None:
    res = train_population("dqn", [AgentSpec(seed=s) for s in range(4)],
                           config=DQNConfig(total_timesteps=100_000))
    assert sum(r.final_mean_length > 150 for r in res) >= 3


@pytest.mark.slow
def test_ppo_solves_cartpole_in_500k_steps() -> None:
    res = train_population("ppo", [AgentSpec(seed=s) for s in range(4)])
    assert sum(r.steps_to_threshold is not None for r in res) >= 3
