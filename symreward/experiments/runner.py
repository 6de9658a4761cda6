"""Run an :class:`~symreward.experiments.definitions.Experiment` into one study store.

Group labels (what ``symreward analyze`` compares):

* A (grid): one group per configuration, e.g. ``A1-0``; evolution runs.
* B: ``B/<algo>/search-evolve`` and ``B/<algo>/search-random`` (the searches), then one ``train``
  group per approach: ``B/<algo>/none``, ``B/<algo>/manual``, ``B/<algo>/random``,
  ``B/<algo>/evolved``.
* C: ``C/<variant>/shaped`` and ``C/<variant>/none`` (``train`` groups).

Every stage commits as it finishes, so ``resume`` continues a killed experiment: finished
stages are skipped (their stored config must match), a half-finished search resumes from its
last generation checkpoint.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from symreward.experiments.definitions import Experiment, ExperimentError

__all__ = ["run_experiment", "planned_groups", "ExperimentContext"]

Echo = Callable[[str], None]


@dataclasses.dataclass(frozen=True)
class ExperimentContext:
    """How an experiment runs; nothing here changes its results.

    ``make_evaluator(cfg)`` builds the search's evaluator for a :class:`symreward.config.RunConfig`
    (default: the backend its ``training.backend`` names, e.g. ``--set training.backend=processes``). ``train(algo, agents, config)`` trains
    final agents (default :func:`symreward.rl.train_population`). ``overrides``: extra ``--set``
    items applied to every search config. ``expr``: C's function (default: B's best).
    """

    db: Path
    resume: bool = False
    overrides: tuple[str, ...] = ()
    expr: str | None = None
    make_evaluator: Callable[[Any], Any] | None = None
    train: Callable[..., list[Any]] | None = None
    echo: Echo = lambda _msg: None
    max_batch: int = 64


def planned_groups(exp: Experiment) -> list[tuple[str, str]]:
    """(kind, group label) of every stage, in run order. kind: evolve | random | train."""
    if exp.kind == "grid":
        return [("evolve", c.group) for c in exp.configs]
    if exp.kind == "approaches":
        out: list[tuple[str, str]] = []
        for algo in exp.algos:
            out += [("evolve", f"B/{algo}/search-evolve"), ("random", f"B/{algo}/search-random")]
            out += [("train", f"B/{algo}/{a}") for a in exp.approaches]
        return out
    return [("train", f"C/{v}/{arm}") for v in exp.variants for arm in ("shaped", "none")]


def run_experiment(exp: Experiment, ctx: ExperimentContext) -> dict[str, Any]:
    """Run every stage of ``exp`` into ``ctx.db``; returns a JSON-able summary.

    Raises:
        ExperimentError: a stage already stored without ``resume``, a stored config that differs,
            C without an expression.
        symreward.config.ConfigError: bad ``overrides``.
    """
    from symreward.store import Store

    _refuse_existing(exp, ctx)
    summary: dict[str, Any] = {"experiment": exp.name, "db": str(ctx.db), "stages": []}
    if exp.kind == "grid":
        for c in exp.configs:
            summary["stages"].append(_search(exp, ctx, "evolve", c.group, c.settings))
    elif exp.kind == "approaches":
        for algo in exp.algos:
            summary["stages"] += _approaches(exp, ctx, algo)
    else:
        summary["stages"] += _transfer(exp, ctx)
    with Store.open(ctx.db) as store:
        summary["runs"] = len(store.runs())
    return summary


# -- stages ---------------------------------------------------------------------------------


def _refuse_existing(exp: Experiment, ctx: ExperimentContext) -> None:
    """Without resume, nothing of this experiment may be in the store yet (nothing written)."""
    from symreward.store import Store

    if not ctx.db.exists():
        if not ctx.db.parent.is_dir():
            raise ExperimentError(f"cannot create {str(ctx.db)!r}: its directory does not exist")
        return
    if ctx.resume:
        return
    stored = {(r.kind, r.group_label) for r in Store.inspect(ctx.db)}
    clash = [g for k, g in planned_groups(exp) if (k, g) in stored]
    if clash:
        raise ExperimentError(
            f"{str(ctx.db)!r} already holds experiment {exp.name} groups ({', '.join(clash[:3])}"
            f"{', ...' if len(clash) > 3 else ''}); pass --resume to continue, or use another --db"
        )


def _search(exp: Experiment, ctx: ExperimentContext, kind: str, group: str,
            settings: Mapping[str, Any]) -> dict[str, Any]:
    """One evolution or random search (all its runs) as one group."""
    from symreward.config import load_config
    from symreward.search.loop import run_study
    from symreward.store import Store, StoreError

    options = {**settings, "group": group, "training.max_batch": ctx.max_batch}
    cfg = load_config(options=options, overrides=ctx.overrides)
    started = ctx.db.exists() and any(
        r.kind == kind and r.group_label == group for r in Store.inspect(ctx.db)
    )
    ctx.echo(f"[{exp.name}] {kind} {group}: {cfg.runs} run(s) x {cfg.search.population} x "
             f"{cfg.search.generations} evaluations" + (" (resuming)" if started else ""))
    evaluator = _evaluator(ctx, cfg)
    try:
        result = run_study(cfg, ctx.db, kind=kind, evaluator=evaluator, resume=started,
                           on_generation=lambda rep: _echo_generation(ctx, group, rep))
    except StoreError as exc:
        raise ExperimentError(str(exc)) from None
    finally:
        if hasattr(evaluator, "close"):
            evaluator.close()
    best = result.best or {}
    return {"kind": kind, "group": group, "evaluations": result.evaluations,
            "reused": result.reused, "best_expr": best.get("expr"), "best_fitness": best.get("fitness")}


def _echo_generation(ctx: ExperimentContext, group: str, rep: Any) -> None:
    if rep.stats is not None:
        s = rep.stats
        ctx.echo(f"  {group} run {rep.run_index + 1} generation {rep.generation + 1}/{rep.generations}:"
                 f" best {s['best']:.1f}, mean {s['mean']:.1f}, trained {s['trained']},"
                 f" reused {s['reused']}, {rep.wall_s:.1f} s")


def _approaches(exp: Experiment, ctx: ExperimentContext, algo: str) -> list[dict[str, Any]]:
    from symreward.expr import parse_expr, to_prefix

    settings = {**exp.search, "training.algo": algo}
    stages = [
        _search(exp, ctx, "evolve", f"B/{algo}/search-evolve", settings),
        _search(exp, ctx, "random", f"B/{algo}/search-random", settings),
    ]
    shaping = {
        "none": None,
        "manual": to_prefix(parse_expr(exp.manual)),
        "random": stages[1]["best_expr"],
        "evolved": stages[0]["best_expr"],
    }
    arms = [(f"B/{algo}/{a}", "CartPole", shaping[a]) for a in exp.approaches]
    stages += _train_arms(exp, ctx, algo, arms)
    return stages


def _transfer(exp: Experiment, ctx: ExperimentContext) -> list[dict[str, Any]]:
    from symreward.expr import parse_expr, to_prefix

    expr = ctx.expr or _best_of_group(ctx.db, exp.expr_from_group)
    if expr is None:
        raise ExperimentError(
            f"experiment {exp.name} needs a shaping function: run B first into the same --db "
            f"(its group {exp.expr_from_group!r}), or pass --expr, e.g. --expr '{exp.thesis_expr}'"
        )
    prefix = to_prefix(parse_expr(expr))
    ctx.echo(f"[{exp.name}] shaping function: {prefix}")
    arms = [(f"C/{v}/{arm}", v, prefix if arm == "shaped" else None)
            for v in exp.variants for arm in ("shaped", "none")]
    return _train_arms(exp, ctx, exp.algo, arms)


def _best_of_group(db: Path, group: str) -> str | None:
    from symreward.store import Store

    if not db.exists():
        return None
    with Store.open(db) as store:
        ids = [r.run_id for r in store.runs(kind="evolve", group_label=group)]
        best = store.best_evaluation(ids)
    return None if best is None else str(best["expr"])


def _train_arms(exp: Experiment, ctx: ExperimentContext, algo: str,
                arms: Sequence[tuple[str, str, str | None]]) -> list[dict[str, Any]]:
    """Train every (group, env, shaping) arm over the final seeds; arms run as one population
    batch per ``ctx.max_batch`` agents and each arm commits as one ``train`` run."""
    from symreward.store import Store

    todo = []
    stages = []
    with Store.open(ctx.db, create=True) as store:
        for group, env, prefix in arms:
            wanted = _arm_config(exp, algo, env, prefix)
            stored = store.runs(kind="train", group_label=group)
            if stored:
                if stored[0].config != wanted:
                    raise ExperimentError(
                        f"--resume: group {group!r} is stored with another config; use another --db"
                    )
                ctx.echo(f"[{exp.name}] {group}: already stored, skipped")
                stages.append({"kind": "train", "group": group, "skipped": True})
            else:
                todo.append((group, env, prefix, wanted))
    # Arms in one batch train together; every agent's result is independent of its batch.
    per_batch = max(1, ctx.max_batch // exp.final_seeds)
    for start in range(0, len(todo), per_batch):
        chunk = todo[start : start + per_batch]
        ctx.echo(f"[{exp.name}] training {', '.join(g for g, *_ in chunk)}: {exp.final_seeds} seeds "
                 f"x {exp.final_steps} steps")
        results = _train_chunk(ctx, algo, exp, chunk)
        with Store.open(ctx.db, create=True) as store:
            for (group, env, prefix, wanted), res in zip(chunk, results):
                store.record_trainings(group_label=group, algo=algo, env=env, config=wanted,
                                       shaping=prefix or "none", results=res)
                solved = sum(r.steps_to_threshold is not None for r in res)
                stages.append({"kind": "train", "group": group, "shaping": prefix or "none",
                               "seeds": len(res), "solved": solved})
    return stages


def _arm_config(exp: Experiment, algo: str, env: str, prefix: str | None) -> dict[str, Any]:
    from symreward.rl import config_to_dict

    return {
        "experiment": exp.name, "algo": algo, "env": env, "shaping": prefix or "none",
        "seeds": list(range(exp.final_seeds)), "rl": config_to_dict(_rl_config(algo, exp.final_steps)),
    }


def _rl_config(algo: str, steps: int) -> Any:
    from symreward.rl import DQNConfig, PPOConfig

    return PPOConfig(total_timesteps=steps) if algo == "ppo" else DQNConfig(total_timesteps=steps)


def _train_chunk(ctx: ExperimentContext, algo: str, exp: Experiment,
                 chunk: Sequence[tuple[str, str, str | None, Any]]) -> list[list[Any]]:
    from symreward.envs import resolve_env
    from symreward.expr import parse_expr
    from symreward.rl import AgentSpec, Shaping, train_population

    train = ctx.train or train_population
    agents = []
    for _group, env, prefix, _wanted in chunk:
        _, params = resolve_env(env)
        shaping = Shaping(tree=parse_expr(prefix) if prefix else None)
        agents += [AgentSpec(seed=s, shaping=shaping, env=params) for s in range(exp.final_seeds)]
    flat = train(algo, agents, config=_rl_config(algo, exp.final_steps))
    n = exp.final_seeds
    return [list(flat[i * n : (i + 1) * n]) for i in range(len(chunk))]


def _evaluator(ctx: ExperimentContext, cfg: Any) -> Any:
    """The search's evaluator: ``ctx.make_evaluator`` or the backend ``training.backend`` names."""
    if ctx.make_evaluator is not None:
        return ctx.make_evaluator(cfg)
    from symreward.backends import BackendError, make_evaluator

    try:
        return make_evaluator(cfg)
    except BackendError as exc:
        raise ExperimentError(str(exc)) from None
