"""Arithmetic cost of training, counted from a config: matmul FLOPs per agent env-step.

Only the dense layers count (2 FLOPs per multiply-add); elementwise work, the env and the
optimizer are left out (each is < 5 % here). The backward pass costs one weight-gradient matmul
per layer plus one input-gradient matmul per layer except the first.
"""

from __future__ import annotations

from symreward.rl.config import DQNConfig, PPOConfig

__all__ = ["mlp_macs", "ppo_flops_per_step", "dqn_flops_per_step"]

OBS_DIM = 4
N_ACTIONS = 2


def mlp_macs(sizes: tuple[int, ...]) -> int:
    """Multiply-adds of one forward pass of an MLP with layer widths ``sizes``."""
    return sum(a * b for a, b in zip(sizes[:-1], sizes[1:]))


def _fwd_bwd(sizes: tuple[int, ...]) -> tuple[int, int]:
    macs = mlp_macs(sizes)
    fwd = 2 * macs
    bwd = 2 * macs + 2 * (macs - sizes[0] * sizes[1])
    return fwd, bwd


def ppo_flops_per_step(cfg: PPOConfig, *, obs_dim: int = OBS_DIM, n_actions: int = N_ACTIONS
                       ) -> dict[str, float]:
    """FLOPs per agent env-step of PPO: rollout forward, bootstrap value, update epochs
    (``obs_dim`` inputs, ``n_actions`` actor outputs: CartPole's 4 and 2 by default)."""
    actor = (obs_dim, *cfg.hidden, n_actions)
    critic = (obs_dim, *cfg.hidden, 1)
    fa, ba = _fwd_bwd(actor)
    fc, bc = _fwd_bwd(critic)
    rollout = fa + fc + fc / cfg.num_steps
    update = cfg.update_epochs * (fa + ba + fc + bc)
    return {"rollout": float(rollout), "update": float(update), "total": float(rollout + update)}


def dqn_flops_per_step(cfg: DQNConfig, *, obs_dim: int = OBS_DIM, n_actions: int = N_ACTIONS
                       ) -> dict[str, float]:
    """FLOPs per agent env-step of DQN (steady state, after learning starts; ``obs_dim``
    inputs, ``n_actions`` outputs: CartPole's 4 and 2 by default; ``gradient_steps`` TD
    updates per train)."""
    q = (obs_dim, *cfg.hidden, n_actions)
    f, b = _fwd_bwd(q)
    rollout = f
    # per gradient step: target forward, online forward, backward
    per_train = cfg.gradient_steps * cfg.batch_size * (2 * f + b)
    update = per_train / (cfg.train_frequency * cfg.num_envs)
    return {"rollout": float(rollout), "update": float(update), "total": float(rollout + update)}
