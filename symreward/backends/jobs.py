"""What every backend trains and returns: a job (:class:`TrainJob`), the training settings a
:class:`symreward.config.RunConfig` gives it (:func:`rl_config_of`, :func:`shaping_clip_of`),
and the protocols of a backend (:class:`Evaluator`) and of its results (:class:`CurveSource`).

The search hands an evaluator one batch per generation, the candidates that need training (after
deduplication), and gets one learning-curve source per candidate back. An evaluator must return
for job ``k`` a result that depends only on ``jobs[k]`` and the evaluator's own settings, never
on the batch's size or the other jobs; that makes a resumed run equal an uninterrupted one.

Every backend builds its training from these, so they sit in the backends' layer, below the
search (:mod:`symreward.search.evaluation` re-exports them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

__all__ = ["TrainJob", "CurveSource", "Evaluator", "rl_config_of", "shaping_clip_of"]


@dataclass(frozen=True)
class TrainJob:
    """One candidate to train: a GP tree and the seed of its agent."""

    tree: Any
    seed: int


class CurveSource(Protocol):
    """What the fitness needs from a training result (``symreward.rl.TrainingResult`` is one).
    ``episode_end_steps`` (E,) int64, ``episode_lengths`` (E,) int64 unshaped; results may also
    carry ``shaping_mean`` / ``shaping_std`` (the shaping term's statistics, None: unknown)."""

    episode_end_steps: np.ndarray
    episode_lengths: np.ndarray


class Evaluator(Protocol):
    """Trains a batch of candidates; ``train(jobs)[k]`` belongs to ``jobs[k]``. ``close()``
    releases what it holds (worker processes, a Ray connection); the search's callers call it
    once when the study ends, also on errors."""

    def train(self, jobs: Sequence[TrainJob]) -> Sequence[CurveSource]: ...

    def close(self) -> None: ...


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
    return build_rl_config(t.algo, t.hyperparams, total_timesteps=steps, schedule_timesteps=horizon)
