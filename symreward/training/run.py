"""One training of several seeds for one shaping, as one population batch.

:func:`run_training` trains; :class:`TrainRun` holds what it produced (the resolved inputs and
one :class:`symreward.rl.TrainingResult` per seed), which :mod:`symreward.training.run_dir`,
:mod:`symreward.training.storing` and :mod:`symreward.training.agents` write out.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from symreward.training.settings import train_hyperparams

__all__ = ["TrainRun", "run_training"]


@dataclass
class TrainRun:
    """Everything one ``symreward train`` produced: inputs (resolved) and per-seed results."""

    algo: str
    env: str
    env_params: dict[str, float]
    shaping: str
    shaping_clip: tuple[float, float] | None
    seeds: list[int]
    device: str
    config: dict[str, Any]
    results: list[Any]  # list[symreward.rl.TrainingResult]
    wall_time_s: float
    versions: dict[str, str] = field(default_factory=dict)
    implementation: dict[str, str] = field(default_factory=dict)
    shaping_mode: str = "additive"
    preset: str | None = None
    env_spec: dict[str, Any] | None = None

    def described(self) -> dict[str, Any]:
        """``{"preset": name}`` where a preset was applied and ``{"env_spec": record}`` outside
        CartPole (:meth:`symreward.envs.spec.EnvSpec.record`), else empty (so the stored config
        of a CartPole run without a preset is what it was before presets and specs existed)."""
        out: dict[str, Any] = {} if self.preset is None else {"preset": self.preset}
        if self.env_spec is not None:
            out["env_spec"] = self.env_spec
        return out

    @property
    def spec(self) -> Any:
        """The environment's :class:`symreward.envs.spec.EnvSpec`."""
        from symreward.envs.spec import env_spec

        return env_spec(self.env)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: run description plus per-seed figures."""
        seeds = [{"seed": r.seed, "steps_to_threshold": r.steps_to_threshold,
                  "final_mean_length": r.final_mean_length, "episodes": int(r.episode_lengths.size),
                  "shaping_mean": getattr(r, "shaping_mean", None),
                  "shaping_std": getattr(r, "shaping_std", None), **_convergence_of(r)}
                 for r in self.results]
        solved = sum(r.steps_to_threshold is not None for r in self.results)
        return {"algo": self.algo, "env": self.env, "shaping": self.shaping,
                "shaping_clip": list(self.shaping_clip) if self.shaping_clip else None,
                "shaping_mode": self.shaping_mode,
                "device": self.device, "total_steps": self.results[0].total_steps if self.results else 0,
                "num_seeds": len(self.results), "solved": solved,
                "wall_time_s": round(self.wall_time_s, 3), "implementation": self.implementation,
                "env_steps_per_s": (sum(r.total_steps for r in self.results) / self.wall_time_s
                                    if self.wall_time_s > 0 else None),
                "eval": self.config.get("eval"), "floors": self.floors(),
                "solved_by_metric": {m: sum(s[_METRIC_KEYS[m]] is not None for s in seeds)
                                     for m in self.floors()},
                "seeds": seeds}

    def floors(self) -> dict[str, int | None]:
        """Each convergence metric's floor, the smallest step it can register (eval: the first
        evaluation step; absent without evaluation). See :mod:`symreward.convergence`."""
        from symreward.convergence import SHORT_WINDOW, WINDOW, window_floor, window_metric

        envs = int(self.config.get("num_envs", 1))
        spec = self.spec
        if spec.measure == "length":
            out = {window_metric(w): window_floor(w, num_envs=envs, threshold=spec.threshold,
                                                  max_length=spec.episode_limit)
                   for w in (WINDOW, SHORT_WINDOW)}
        else:  # a return threshold bounds no length from below: every episode lasts >= 1 step
            out = {window_metric(w): window_floor(w, num_envs=envs, threshold=1.0,
                                                  max_length=spec.episode_limit)
                   for w in (WINDOW, SHORT_WINDOW)}
        curves = [r.eval_curve for r in self.results if getattr(r, "eval_curve", None) is not None]
        if curves:
            firsts = [int(c.steps[0]) for c in curves if c.steps.size]
            out["eval"] = min(firsts) if firsts else None
        return out


#: Per-seed summary key of each convergence metric's steps to threshold.
_METRIC_KEYS = {"trailing-100": "steps_to_threshold", "trailing-10": "steps_to_threshold_short",
                "eval": "eval_steps_to_threshold"}


def _convergence_of(result: Any) -> dict[str, Any]:
    """A result's short-window and evaluation metrics and its last evaluation's mean length
    (None where there was no evaluation)."""
    curve = getattr(result, "eval_curve", None)
    last = (float(curve.mean_lengths[-1]) if curve is not None and curve.steps.size else None)
    return {"steps_to_threshold_short": result.steps_to_threshold_short,
            "eval_steps_to_threshold": result.eval_steps_to_threshold,
            "final_eval_mean_length": last}


def run_training(*, algo: str, env: str, shaping_tree: Any, shaping_label: str, seeds: list[int],
                 steps: int, device: str = "cpu", shaping_clip: tuple[float, float] | None = None,
                 progress: Any = None, shaping_mode: str = "additive",
                 eval_config: Any = None, preset: str | None = None,
                 hyperparams: Any = None, keep_params: bool = False) -> TrainRun:
    """Train ``seeds`` as one population (the library call behind ``symreward train`` and
    :func:`symreward.train`). ``shaping_mode``: ``additive`` or ``potential`` (see
    :class:`symreward.rl.Shaping`). ``eval_config``: the periodic greedy evaluation
    (:class:`symreward.rl.EvalConfig`; None: none). ``preset``: a :mod:`symreward.presets` name
    whose ``training.<algo>`` values the trainer takes; ``hyperparams`` (a
    :class:`symreward.hyperparams.PPOHyperparams` / ``DQNHyperparams``, e.g. a resolved
    config's ``training.<algo>``) instead, where given. ``keep_params``: keep each seed's final
    weights in its result (``TrainingResult.params``), which :func:`save_agents` writes.

    Raises:
        symreward.config.ConfigError: an unknown preset."""
    from symreward.envs import resolve_env
    from symreward.envs.spec import env_spec
    from symreward.hyperparams import build_rl_config
    from symreward.provenance import package_versions
    from symreward.rl import Shaping, config_to_dict
    from symreward.rl.fused import describe_implementation
    from symreward.training.batch import ShapingJob, train_shapings

    canonical, params = resolve_env(env)
    spec = env_spec(env)
    hyper = hyperparams if hyperparams is not None else train_hyperparams(algo, preset, env)
    config = build_rl_config(algo, hyper, total_timesteps=steps, eval=eval_config)
    job = ShapingJob(Shaping(tree=shaping_tree, clip=shaping_clip, mode=shaping_mode), params)
    start = time.perf_counter()
    [results] = train_shapings(algo, [job], seeds, config=config, device=device,
                               progress=progress, keep_params=keep_params)
    wall = time.perf_counter() - start
    return TrainRun(algo=algo, env=canonical, env_params=params.as_dict(), shaping=shaping_label,
                    shaping_clip=shaping_clip, seeds=list(seeds), device=device,
                    config=config_to_dict(config), results=results, wall_time_s=wall,
                    versions=package_versions(),
                    implementation=describe_implementation(device, config.precision, env=spec),
                    shaping_mode=shaping_mode, preset=preset, env_spec=spec.stored_record())
