"""Several shapings over the same seeds, trained as one population batch.

The one place a set of final trainings turns into agents: ``symreward train`` (one shaping),
the experiments' arms (B, C and D: several arms per batch, paired by seed) and experiment V's
candidates all call :func:`train_shapings`. Every agent's result depends only on its config,
seed, env and shaping, never on the batch it trained in (``symreward.rl.train_population``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["ShapingJob", "shaping_job", "train_shapings"]


@dataclass(frozen=True)
class ShapingJob:
    """One shaping to train: ``shaping`` (a :class:`symreward.rl.Shaping`, its tree None for no
    shaping) on the environment whose parameters are ``env_params``."""

    shaping: Any
    env_params: Any


def shaping_job(prefix: str | None, env: str, *, mode: str = "additive",
                clip: tuple[float, float] | None = None) -> ShapingJob:
    """The job of a stored shaping: ``prefix`` (None: no shaping) parsed over ``env``'s
    variables by the whitelist parser, applied in ``mode`` within ``clip``.

    Raises:
        symreward.expr.ExprError: the expression does not parse over ``env``'s variables.
        ValueError: an unknown environment."""
    from symreward.envs import resolve_env
    from symreward.envs.spec import env_spec
    from symreward.expr import parse_expr
    from symreward.rl import Shaping

    _, params = resolve_env(env)
    tree = parse_expr(prefix, env=env_spec(env)) if prefix else None
    return ShapingJob(Shaping(tree=tree, clip=clip, mode=mode), params)


def train_shapings(algo: str, jobs: Sequence[ShapingJob], seeds: Sequence[int], *,
                   config: Any, device: str = "cpu", progress: Any = None,
                   keep_params: bool = False,
                   train: Callable[..., list[Any]] | None = None) -> list[list[Any]]:
    """Train every job over ``seeds`` as one population of ``len(jobs) * len(seeds)`` agents.

    ``config``: the :class:`symreward.rl.PPOConfig` / ``DQNConfig`` every agent trains under.
    ``train``: a stand-in for :func:`symreward.rl.train_population` (tests), called as
    ``train(algo, agents, config=config)``. Returns one list of ``len(seeds)``
    :class:`symreward.rl.TrainingResult` per job, in the order of ``jobs``."""
    from symreward.rl import AgentSpec, train_population

    seeds = list(seeds)
    agents = [AgentSpec(seed=s, shaping=job.shaping, env=job.env_params)
              for job in jobs for s in seeds]
    if train is not None:
        flat = train(algo, agents, config=config)
    else:
        flat = train_population(algo, agents, config=config, device=device, progress=progress,
                                keep_params=keep_params)
    n = len(seeds)
    return [list(flat[i * n : (i + 1) * n]) for i in range(len(jobs))]
