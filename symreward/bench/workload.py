"""What a throughput measurement trains: its agents (:func:`bench_agents`) and their config
(:func:`bench_config`), shared by the one-core figures (:mod:`symreward.bench.training`) and the
whole-machine ones (:mod:`symreward.bench.parallel`)."""

from __future__ import annotations

from typing import Any

from symreward.hyperparams import build_rl_config
from symreward.rl.config import AgentSpec, DQNConfig, EvalConfig, PPOConfig

__all__ = ["bench_config", "bench_agents"]


def bench_config(algo: str, steps: int, precision: str = "auto",
                 eval_config: EvalConfig | None = None) -> PPOConfig | DQNConfig:
    """Default hyperparameters with ``steps`` per agent; DQN learns from the first chunk on, so
    the whole measurement is in its steady state (rollout + a train every 10 steps)."""
    overrides: dict[str, Any] = {"precision": precision}
    if algo == "dqn":
        overrides["learning_starts"] = 0
    return build_rl_config(algo, total_timesteps=steps, eval=eval_config, **overrides)


def bench_agents(first_seed: int, agents: int, env: str | None = None) -> list[AgentSpec]:
    """Unshaped agents of seeds ``first_seed ..`` in ``env``'s default physics (None:
    CartPole)."""
    if env is None:
        return [AgentSpec(seed=s) for s in range(first_seed, first_seed + agents)]
    from symreward.envs.spec import env_spec

    params = env_spec(env).make_params()
    return [AgentSpec(seed=s, env=params) for s in range(first_seed, first_seed + agents)]
