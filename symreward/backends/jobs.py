"""What every backend trains: a job (:class:`TrainJob`) and the training settings a
:class:`symreward.config.RunConfig` gives it (:func:`rl_config_of`, :func:`shaping_clip_of`).

Every backend builds its training from these, so they sit below both the backends and the
search (:mod:`symreward.search.evaluation` re-exports them).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["TrainJob", "rl_config_of", "shaping_clip_of"]


@dataclass(frozen=True)
class TrainJob:
    """One candidate to train: a GP tree and the seed of its agent."""

    tree: Any
    seed: int


def shaping_clip_of(cfg: Any) -> tuple[float, float] | None:
    """The clip a :class:`symreward.config.RunConfig` puts on its shaping function while
    training: [0, 1] with ``fitness.domain = "clip"``, else ``training.shaping_clip`` (or
    none)."""
    from symreward.fitness import DOMAIN_RANGE

    if cfg.fitness.domain == "clip":
        return DOMAIN_RANGE
    clip = cfg.training.shaping_clip
    return (float(clip[0]), float(clip[1])) if clip else None


def rl_config_of(cfg: Any, *, total_timesteps: int | None = None) -> Any:
    """The PPOConfig / DQNConfig of a :class:`symreward.config.RunConfig`'s fitness runs.

    ``total_timesteps`` defaults to the fitness run's ``phases x phase_steps``. With
    ``fitness.schedule = "final"`` the schedules run over ``training.final_steps``, so the run
    is the beginning of the final training; with ``"compressed"`` over the run itself.
    """
    from symreward.hyperparams import build_rl_config

    t = cfg.training
    steps = t.total_timesteps if total_timesteps is None else int(total_timesteps)
    horizon = t.final_steps if cfg.fitness.schedule == "final" else None
    if horizon is not None and horizon <= steps:
        horizon = None  # the run is the whole final training (or longer): its own schedule
    hyper = t.ppo if t.algo == "ppo" else t.dqn
    return build_rl_config(t.algo, hyper, total_timesteps=steps, schedule_timesteps=horizon)
