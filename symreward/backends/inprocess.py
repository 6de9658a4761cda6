"""The ``inprocess`` backend: population-batched training in this process.

:class:`TrainingEvaluator` trains each job as one agent of :func:`symreward.rl.train_population`,
``max_batch`` agents per call. The ``processes`` and ``ray`` backends run the same evaluator in
their workers (:mod:`symreward.backends.worker`), configured from the same spec
(:func:`symreward.backends.payload.rl_spec`), so every backend trains alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from symreward.backends.jobs import TrainJob, rl_config_of, shaping_clip_of

__all__ = ["TrainingEvaluator"]


class TrainingEvaluator:
    """Population-batched training in this process (:func:`symreward.rl.train_population`).

    Jobs are trained ``max_batch`` at a time, each as one agent
    ``AgentSpec(seed, Shaping(tree, clip, mode), env_params)``.
    """

    def __init__(
        self,
        *,
        algo: str,
        rl_config: Any,
        env_params: Any,
        clip: tuple[float, float] | None = None,
        device: str = "cpu",
        max_batch: int = 64,
        mode: str = "additive",
    ) -> None:
        self.algo = algo
        self.rl_config = rl_config
        self.env_params = env_params
        self.clip = clip
        self.device = device
        self.max_batch = max_batch
        self.mode = mode

    def train(self, jobs: Sequence[TrainJob]) -> list[Any]:
        """One result per job, in order, trained ``max_batch`` at a time."""
        from symreward.rl import AgentSpec, Shaping, train_population

        results: list[Any] = []
        for start in range(0, len(jobs), self.max_batch):
            chunk = jobs[start : start + self.max_batch]
            agents = [
                AgentSpec(
                    seed=job.seed, shaping=Shaping(tree=job.tree, clip=self.clip, mode=self.mode),
                    env=self.env_params,
                )
                for job in chunk
            ]
            results.extend(
                train_population(self.algo, agents, config=self.rl_config, device=self.device)
            )
        return results

    def close(self) -> None:
        """Nothing to release: training runs in this process."""

    @classmethod
    def from_config(cls, cfg: Any) -> TrainingEvaluator:
        """Build from a :class:`symreward.config.RunConfig` (imports torch via symreward.rl):
        :func:`~symreward.backends.jobs.rl_config_of` (schedule),
        :func:`~symreward.backends.jobs.shaping_clip_of` (range) and
        ``training.shaping_mode``."""
        from symreward.envs import resolve_env

        t = cfg.training
        _, params = resolve_env(cfg.env)
        return cls(
            algo=t.algo, rl_config=rl_config_of(cfg), env_params=params,
            clip=shaping_clip_of(cfg), device=t.device, max_batch=t.max_batch,
            mode=t.shaping_mode,
        )
