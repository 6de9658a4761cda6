"""Population-batched PPO and DQN: K independent agents trained in lockstep in one process.

See :func:`train_population`. Configs default to the thesis's appendix A hyperparameters.
"""

from __future__ import annotations

from symreward.rl.config import AgentSpec, DQNConfig, PPOConfig, Shaping, config_to_dict
from symreward.rl.population import train_population
from symreward.rl.results import TrainingResult, final_mean_length, steps_to_threshold

__all__ = [
    "AgentSpec",
    "DQNConfig",
    "PPOConfig",
    "Shaping",
    "TrainingResult",
    "config_to_dict",
    "final_mean_length",
    "steps_to_threshold",
    "train_population",
]
