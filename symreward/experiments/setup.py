"""What a stage of an experiment needs, shared by :mod:`symreward.experiments.runner` and
experiment V (:mod:`symreward.experiments.validity`): the run context
(:class:`ExperimentContext`), one search stage (:func:`search`, its config
:func:`search_config`), and how final trainings train (:class:`Setup`, :class:`Arm`, their
hyperparameters :func:`rl_config` and stored config :func:`arm_config`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from symreward.experiments.definitions import Experiment, ExperimentError, final_seed_list
from symreward.experiments.plan import SearchStage

__all__ = ["Arm", "Echo", "ExperimentContext", "Setup", "arm_config", "loader", "rl_config",
           "search", "search_config", "seed_range"]

Echo = Callable[[str], None]


@dataclasses.dataclass(frozen=True)
class ExperimentContext:
    """How an experiment runs; nothing here changes its results.

    ``make_evaluator(cfg)`` builds the search's evaluator for a :class:`symreward.config.RunConfig`
    (default: the backend its ``training.backend`` names, e.g. ``--set training.backend=processes``). ``train(algo, agents, config)`` trains
    final agents (default :func:`symreward.rl.train_population`). ``overrides``: extra ``--set``
    items applied to every search config. ``expr``: C's function (default: B's best).
    ``algos``: run only these algorithms of B and D (None: all); the others' stages are left
    for a later ``--resume``, and every stage keeps the seeds of the whole design. ``envs``:
    the same for D's environments.
    """

    db: Path
    resume: bool = False
    overrides: tuple[str, ...] = ()
    expr: str | None = None
    make_evaluator: Callable[[Any], Any] | None = None
    train: Callable[..., list[Any]] | None = None
    echo: Echo = lambda _msg: None
    max_batch: int = 64
    algos: tuple[str, ...] | None = None
    envs: tuple[str, ...] | None = None


def seed_range(seeds: Any) -> str:
    """``[42, 43, 44]`` -> ``"seeds 42-44"``; ``[42]`` -> ``"seed 42"``; else the list."""
    if isinstance(seeds, list) and seeds and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]}"
    return f"seeds {seeds!r}"


@dataclasses.dataclass(frozen=True)
class Arm:
    """One final-training arm: its group, env, shaping (prefix or None) and how the shaping is
    applied. ``control_of``: for a constant control, the arm whose mean it carries."""

    group: str
    env: str
    prefix: str | None
    mode: str = "additive"
    clip: tuple[float, float] | None = None
    control_of: str | None = None
    source: Mapping[str, Any] | None = None


@dataclasses.dataclass(frozen=True)
class Setup:
    """How an experiment's final trainings train: the search's RL hyperparameters (as a
    :class:`symreward.config.RunConfig`), its shaping mode and its range clip."""

    cfg: Any
    mode: str
    clip: tuple[float, float] | None

    @classmethod
    def of(cls, cfg: Any) -> Setup:
        """The setup of the search whose RunConfig is ``cfg``."""
        from symreward.backends.jobs import shaping_clip_of

        return cls(cfg, cfg.training.shaping_mode, shaping_clip_of(cfg))

    def arm(self, group: str, env: str, prefix: str | None) -> Arm:
        """A shaped (or, with prefix None, unshaped) arm trained like the search's candidates."""
        if prefix is None:
            return Arm(group, env, None)
        return Arm(group, env, prefix, self.mode, self.clip)


def search_config(exp: Experiment, ctx: ExperimentContext, group: str,
                  settings: Mapping[str, Any], *, echo: bool = True) -> Any:
    """The RunConfig of one search stage. With a final training (B), ``training.final_steps`` is
    its length, so the fitness runs are its beginning (at least the fitness run's own length:
    a fitness run longer than a scaled-down final training keeps its own schedule)."""
    load_config = loader(exp.preset)
    options = {**settings, "group": group, "training.max_batch": ctx.max_batch}
    if not exp.final_steps:
        return load_config(options=options, overrides=ctx.overrides)
    plain = load_config(options={**options, "fitness.schedule": "compressed"},
                        overrides=[o for o in ctx.overrides if not o.startswith("fitness.schedule")])
    final = max(exp.final_steps, plain.training.total_timesteps)
    if final != exp.final_steps and echo:
        ctx.echo(f"[{exp.name}] {group}: the fitness run ({plain.training.total_timesteps} steps) "
                 f"is longer than the final training ({exp.final_steps}); it keeps its own schedule")
    return load_config(options={**options, "training.final_steps": final}, overrides=ctx.overrides)


def loader(preset: str | None) -> Callable[..., Any]:
    """:func:`symreward.config.load_config` with ``preset`` applied (None: none)."""
    from symreward.config import load_config

    if preset is None:
        return load_config
    return lambda **kw: load_config(**kw, preset=preset)


def search(exp: Experiment, ctx: ExperimentContext, kind: str | SearchStage, group: str = "",
           settings: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One evolution or random search (all its runs) as one group: a planned
    :class:`~symreward.experiments.plan.SearchStage` (A, B), or its kind, group and settings
    (V). The summary's ``best_*`` is the best evaluation by fitness over all the group's runs,
    the function B's final trainings take from it (``selected``)."""
    from symreward.search.loop import run_study
    from symreward.store import Store, StoreError

    label = None
    if isinstance(kind, SearchStage):
        kind, group, settings, label = kind.kind, kind.group, kind.settings, kind.label
    cfg = search_config(exp, ctx, group, settings or {})
    started = ctx.db.exists() and any(
        r.kind == kind and r.group_label == group for r in Store.inspect(ctx.db)
    )
    ctx.echo(f"[{exp.name}] {kind} {group}" + (f" ({label})" if label else "") +
             f": {cfg.runs} run{'s' if cfg.runs != 1 else ''} x {cfg.search.population} x {cfg.search.generations} "
             f"evaluations, {seed_range(list(range(cfg.seed_base, cfg.seed_base + cfg.runs)))},"
             f" reuse {cfg.search.reuse}" + (" (resuming)" if started else ""))
    evaluator = _evaluator(ctx, cfg)
    from symreward.tracking import search_tracking

    try:
        with search_tracking(cfg, kind=kind,
                             forward=lambda rep: _echo_generation(ctx, group, rep)) as echo:
            result = run_study(cfg, ctx.db, kind=kind, evaluator=evaluator, resume=started,
                               on_generation=echo)
    except StoreError as exc:
        raise ExperimentError(str(exc)) from None
    finally:
        if hasattr(evaluator, "close"):
            evaluator.close()
    best = result.best or {}
    out = {"kind": kind, "group": group, "evaluations": result.evaluations,
           "reused": result.reused, "best_expr": best.get("expr"), "best_fitness": best.get("fitness"),
           "best_eval_id": best.get("eval_id"),
           "best_shaping_mean": (best.get("components") or {}).get("shaping_mean")}
    if label is not None:
        seeds = {r.run_id: r.seed for r in result.runs}
        out.update({
            "label": label, "runs": cfg.runs,
            "run_seeds": [cfg.seed_base, cfg.seed_base + cfg.runs - 1],
            "reuse": cfg.search.reuse,
            "selected": {"rule": f"best fitness over all {cfg.runs} runs", "expr": best.get("expr"),
                         "fitness": best.get("fitness"), "eval_id": best.get("eval_id"),
                         "run_seed": seeds.get(best.get("run_id"))},
        })
    return out


def _echo_generation(ctx: ExperimentContext, group: str, rep: Any) -> None:
    if rep.stats is not None:
        s = rep.stats
        ctx.echo(f"  {group} run {rep.run_index + 1} generation {rep.generation + 1}/{rep.generations}:"
                 f" best {s['best']:.1f}, median {s['median']:.1f}, trained {s['trained']},"
                 f" reused {s['reused']}, {rep.wall_s:.1f} s")


def arm_config(exp: Experiment, algo: str, arm: Arm, rl: Any) -> dict[str, Any]:
    """What a ``train`` arm stores as its config (and what resume compares): the
    :func:`symreward.training.storing.training_record` every training stores, with the
    experiment's keys. Always the experiment, algo, env, shaping, seeds
    (``final_seed_base + i``) and rl hyperparameters, and for B, C and D ``paired_by_seed``;
    ``preset`` where the experiment has one; ``env_spec`` outside CartPole; ``source``,
    ``shaping_mode`` (not additive), ``shaping_clip`` and ``control`` where they apply.
    Resume compares the whole dict, so an arm stored before ``paired_by_seed``, ``preset`` and
    the 42 + i seeds existed does not compare equal and ``--resume`` refuses its store (by its
    seeds already in :func:`symreward.experiments.runner._refuse_other_design`)."""
    from symreward.envs.spec import env_spec
    from symreward.rl import config_to_dict
    from symreward.training.storing import training_record

    extra: dict[str, Any] = {"experiment": exp.name}
    if exp.kind in ("approaches", "transfer"):
        extra["paired_by_seed"] = (arm.group.rsplit("/", 1)[0] if exp.kind == "approaches"
                                   else exp.name)
    if arm.source is not None:
        extra["source"] = dict(arm.source)
    if arm.control_of is not None:
        extra["control"] = {"kind": "constant", "of": arm.control_of}
    return training_record(algo=algo, env=arm.env, shaping=arm.prefix or "none",
                           seeds=final_seed_list(exp), rl=config_to_dict(rl),
                           shaping_mode=arm.mode, shaping_clip=arm.clip, preset=exp.preset,
                           env_spec=env_spec(arm.env).stored_record(), **extra)


def rl_config(algo: str, steps: int, cfg: Any | None = None) -> Any:
    """The final trainings' hyperparameters: the search's (``cfg``, a RunConfig) or the
    defaults, over ``steps`` env steps with their own schedule, and their periodic greedy
    evaluation (``training.eval_every`` / ``eval_episodes``; default every 5,120 steps)."""
    from symreward.hyperparams import build_rl_config

    hyper = None  # the defaults
    if cfg is not None and cfg.training.algo == algo:
        hyper = cfg.training.hyperparams
    return build_rl_config(algo, hyper, total_timesteps=steps, eval=_eval_config(cfg))


def _eval_config(cfg: Any | None) -> Any:
    """The final trainings' :class:`symreward.rl.EvalConfig` from a RunConfig (None: defaults);
    None where ``training.eval_every`` is 0 (off)."""
    from symreward.hyperparams import EvalConfig

    if cfg is None:
        return EvalConfig()
    every, episodes = cfg.training.eval_every, cfg.training.eval_episodes
    return EvalConfig(every=every, episodes=episodes) if every > 0 else None


def _evaluator(ctx: ExperimentContext, cfg: Any) -> Any:
    """The search's evaluator: ``ctx.make_evaluator`` or the backend ``training.backend`` names."""
    if ctx.make_evaluator is not None:
        return ctx.make_evaluator(cfg)
    from symreward.backends import BackendError, make_evaluator

    try:
        return make_evaluator(cfg)
    except BackendError as exc:
        raise ExperimentError(str(exc)) from None
