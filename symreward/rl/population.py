"""Entry point: train a population of agents of one algorithm in lockstep."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal

from symreward.rl.config import AgentSpec, DQNConfig, PPOConfig
from symreward.rl.results import TrainingResult

__all__ = ["train_population"]


def train_population(algo: Literal["ppo", "dqn"], agents: Sequence[AgentSpec], *,
                     config: PPOConfig | DQNConfig | None = None, device: str = "cpu",
                     progress: Callable[[int, int], None] | None = None,
                     num_threads: int | None = 1, implementation: str = "auto",
                     keep_params: bool = False) -> list[TrainingResult]:
    """Train ``len(agents)`` independent agents at once; result k depends only on
    ``(config, agents[k])`` (up to float rounding, see tests/test_rl_equivalence.py).

    Args:
        algo: "ppo" or "dqn".
        agents: seed, shaping and env parameters of each agent.
        config: hyperparameters (defaults: thesis appendix A).
        device: torch device ("cpu" or "cuda").
        progress: called as ``progress(agent_env_steps_done, agent_env_steps_total)``.
        num_threads: torch intra-op threads while training (restored afterwards). 1 by default:
            the small batched matmuls here run slower with more threads, and collapse when the
            cores are shared (measured on the 2-vCPU reference machine). None leaves it alone.
        implementation: "auto" (fused C kernels on the CPU where they build, in the config's
            ``precision``; agent by agent where the sizes allow), "bmm" (the fused kernels
            with torch's bmm for the hidden matmuls, to compare) or "torch" (the reference
            torch implementation, fp32).
        keep_params: put each agent's final network weights in ``TrainingResult.params``
            (PPO: actor and critic; DQN: the online Q-network), e.g. to save the agents.

    Returns:
        One :class:`TrainingResult` per agent, in order.
    """
    agents = list(agents)
    if not agents:
        raise ValueError("train_population needs at least one agent")
    for a in agents:
        if not isinstance(a, AgentSpec):
            raise TypeError(f"agents must be AgentSpec, got {type(a).__name__}")
    if algo == "ppo":
        from symreward.rl.ppo import train_ppo

        cfg = PPOConfig() if config is None else config
        if not isinstance(cfg, PPOConfig):
            raise TypeError("algo 'ppo' needs a PPOConfig")
        return train_ppo(agents, cfg, device=device, progress=progress, num_threads=num_threads,
                         implementation=implementation, keep_params=keep_params)
    if algo == "dqn":
        from symreward.rl.dqn import train_dqn

        cfg = DQNConfig() if config is None else config
        if not isinstance(cfg, DQNConfig):
            raise TypeError("algo 'dqn' needs a DQNConfig")
        return train_dqn(agents, cfg, device=device, progress=progress, num_threads=num_threads,
                         implementation=implementation, keep_params=keep_params)
    raise ValueError(f"algo must be 'ppo' or 'dqn', got {algo!r}")
