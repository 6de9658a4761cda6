"""``symreward experiment list | show NAME | run NAME|all``: the thesis's experiments, one command each."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click


@click.group("experiment")
def experiment() -> None:
    """The thesis's experiments A1-A4, B and C, the fitness-validity experiment V and the
    sparse-reward experiment D, defined as data shipped with the package."""


@experiment.command("list")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list.")
def list_cmd(as_json: bool) -> None:
    """List the experiments."""
    from symreward.experiments import experiment_names, load_experiment

    rows = [load_experiment(n) for n in experiment_names()]
    if as_json:
        click.echo(json.dumps([{"name": e.name, "kind": e.kind, "title": e.title,
                                "thesis": e.thesis} for e in rows], indent=2))
        return
    for e in rows:
        click.echo(f"{e.name:<4} {e.kind:<11} {e.title}  [{e.thesis}]")


@experiment.command("show")
@click.argument("name")
@click.option("--scale", type=float, default=1.0, show_default=True,
              help="Show the groups and budgets at this scale.")
def show_cmd(name: str, scale: float) -> None:
    """Show an experiment's definition (its TOML) and the stages it runs."""
    from symreward.experiments import ExperimentError, load_experiment, planned_groups, scaled
    from symreward.experiments.plan import search_stages

    try:
        exp = load_experiment(name)
        run = scaled(exp, scale)
    except ExperimentError as exc:
        raise click.UsageError(str(exc)) from None
    click.echo(exp.source.rstrip())
    click.echo(f"\n# stages at scale {scale:g}" +
               (f" (preset {run.preset}):" if run.preset else ":"))
    for kind, group in planned_groups(run):
        click.echo(f"#   {kind:<7} {group}")
    for c in run.config_settings():
        click.echo(f"#   {c.group}: " + ", ".join(f"{k}={v}" for k, v in c.settings.items()))
    _echo_searches(search_stages(run))
    if run.kind in ("approaches", "validity") and run.search:
        click.echo("#   search: " + ", ".join(f"{k}={v}" for k, v in run.search.items()))
    for env, settings in run.search_env.items():
        click.echo(f"#   search on {env}: " + ", ".join(f"{k}={v}" for k, v in settings.items()))
    if run.kind == "validity":
        click.echo(f"#   candidates: {run.candidates} of a pool of {run.pool_population}; fitness "
                   f"settings: {', '.join(run.schedules)} x {', '.join(map(str, run.fitness_steps))}"
                   " steps" + "".join(f"; {run.schedules[0]} {run.fitness_steps[0]} steps on {k} "
                                      f"common seeds, {'relative' if rel else 'absolute'}"
                                      for k, rel in run.paired))
    if run.final_steps:
        first = run.final_seed_base
        seeds = f"{run.final_seeds} seeds ({first}-{first + run.final_seeds - 1})"
        if run.final_budget:
            for algo, cell in run.final_budget.items():
                for env, steps in cell.items():
                    click.echo(f"#   final training {env} {algo}: {seeds} x {steps} steps")
        else:
            click.echo(f"#   final training: {seeds} x {run.final_steps} steps")
        _note_scaled_final(exp, run, scale)
    from symreward.experiments.plan import primary_lines

    for line in primary_lines(run):
        click.echo(f"#   {line}")


def _echo_searches(stages: list[Any]) -> None:
    """Each search group's budget, run seeds and reuse scope, and whether the budgets agree."""
    from symreward.experiments.definitions import config_default

    scope = {"run": "within a run", "store": "across the store", "off": "off"}
    for st in stages:
        s = st.settings
        pop, gens = (s.get(k, config_default(k)) for k in ("search.population", "search.generations"))
        click.echo(f"#   {st.group} ({st.label}): {st.runs} runs x {pop} x {gens} = "
                   f"{st.evaluations} evaluations, seeds {st.seeds.start}-{st.seeds.stop - 1}, "
                   f"reuse {scope.get(s['search.reuse'], s['search.reuse'])}")
    budgets = {st.evaluations for st in stages}
    if budgets:
        click.echo("#   budget: " + (f"{budgets.pop()} evaluations per configuration (equal)"
                                     if len(budgets) == 1 else "UNEQUAL across configurations"))


def _chosen_envs(plans: list[Any], envs: tuple[str, ...]) -> tuple[str, ...] | None:
    """``--env`` as the canonical names of the plans' environments (None: all).

    Raises:
        ExperimentError: ``--env`` for an experiment without environments to choose, or an
            environment that is not one of its own.
    """
    from symreward.envs.spec import env_spec
    from symreward.experiments import ExperimentError

    if not envs:
        return None
    if any(not p.envs for p in plans):
        raise ExperimentError("--env is for experiment D (its environments), not "
                              + ", ".join(p.name for p in plans if not p.envs))
    known = {e for p in plans for e in p.envs}
    out = []
    for env in envs:
        try:
            name = env_spec(env).name
        except ValueError as exc:
            raise ExperimentError(str(exc)) from None
        if name not in known:
            raise ExperimentError(f"--env {env}: not an environment of "
                                  f"{', '.join(p.name for p in plans)} "
                                  f"({', '.join(sorted(known))})")
        out.append(name)
    return tuple(out)


def _note_scaled_final(exp: Any, run: Any, scale: float) -> None:
    """Say what --scale did to the final trainings: they are the experiment's measurement, and
    a shrunken budget leaves most of them short of the threshold (censored)."""
    if (run.final_steps, run.final_seeds, run.final_budget) == (
            exp.final_steps, exp.final_seeds, exp.final_budget):
        return
    click.echo(f"#   note: --scale shrank the final trainings from {exp.final_seeds} seeds x "
               f"{exp.final_steps} steps to {run.final_seeds} x {run.final_steps}: too short "
               f"for most trainings to reach the threshold, so steps to threshold and speedups "
               f"are mostly censored (n/a, '>'). To keep the definition's budget at this scale: "
               + (f"experiment run ... --scale {scale:g} --final-seeds {exp.final_seeds} keeps "
                  "the seeds; the per-cell budgets stay whole only at --scale 1 (--final-steps N "
                  "sets one budget for every cell)" if exp.final_budget else
                  f"experiment run ... --scale {scale:g} --final-steps "
                  f"{exp.final_steps} --final-seeds {exp.final_seeds}"))


@experiment.command("run")
@click.argument("name")
@click.option("--db", required=True, type=click.Path(dir_okay=False), help="Study store to write.")
@click.option("--scale", type=float, default=1.0, show_default=True,
              help="Keep the design, shrink the budget (0 < F <= 1): populations, final steps, seeds.")
@click.option("--resume", is_flag=True, help="Continue an experiment already in --db.")
@click.option("--expr", default=None, help="C only: the shaping function (default: B's best evolved).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override a search config key in every search, e.g. training.phases=20.")
@click.option("--final-steps", type=click.IntRange(min=1), default=None,
              help="B, C and V: env steps of each final training (default: the definition's, "
                   "scaled).")
@click.option("--final-seeds", type=click.IntRange(min=1), default=None,
              help="B, C and V: seeds of each final training (default: the definition's, scaled).")
@click.option("--candidates-from", default=None, metavar="GROUP",
              help="V only: take the candidates from this stored search group (e.g. "
                   "B/{algo}/search-random; {algo} is replaced per algorithm) instead of V's "
                   "own random pool.")
@click.option("--preset", default=None, metavar="NAME",
              help="Apply this config preset instead of the definition's (A1-A4, B and C: "
                   "thesis); 'none' runs without one. With 'all' it applies only to the "
                   "experiments whose definitions have a preset (A1-A4, B, C); D refuses one "
                   "(its cells train with each environment's Zoo layer).")
@click.option("--algo", "algos", multiple=True, type=click.Choice(["ppo", "dqn"]),
              help="B and D: run only this algorithm's searches and trainings (repeatable); "
                   "the seeds stay the whole design's, so a later --resume adds the rest.")
@click.option("--env", "envs", multiple=True, metavar="ENV",
              help="D only: run only this environment's searches and trainings (repeatable, "
                   "e.g. MountainCar-v0); the seeds stay the whole design's, so a later "
                   "--resume adds the rest.")
@click.option("--tensorboard", "tensorboard", default=None, metavar="DIR",
              type=click.Path(file_okay=False),
              help="Write TensorBoard event files of every search into DIR/<group>/run<id> "
                   "(tracking.tensorboard; needs pip install 'symreward[tensorboard]').")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object at the end.")
def run_cmd(name: str, db: str, scale: float, resume: bool, expr: str | None,
            overrides: tuple[str, ...], final_steps: int | None, final_seeds: int | None,
            candidates_from: str | None, preset: str | None, algos: tuple[str, ...],
            envs: tuple[str, ...], as_json: bool, tensorboard: str | None = None) -> None:
    """Run experiment NAME (A1, A2, A3, A4, B, C, D, V) or 'all' into one store."""
    if tensorboard is not None:
        from symreward.tracking import TrackingError, check_folder

        try:
            check_folder(tensorboard, "--tensorboard")
        except TrackingError as exc:
            raise click.UsageError(str(exc)) from None
        overrides = (*overrides, f"tracking.tensorboard={json.dumps(str(tensorboard))}")
    import torch

    from symreward.config import ConfigError
    from symreward.experiments import (
        ExperimentContext, ExperimentError, check_seed_blocks, experiment_names, load_experiment,
        run_experiment, scaled, with_candidates_from, with_final_training, with_preset,
    )
    from symreward.experiments.plan import primary_lines
    from symreward.expr import ExprError, parse_expr

    torch.set_num_threads(1)
    try:
        every = name.lower() == "all"
        names = experiment_names() if every else [load_experiment(name).name]
        plans = [with_preset(with_final_training(scaled(load_experiment(n), scale),
                                                 steps=final_steps, seeds=final_seeds), preset,
                             only_with_preset=every)
                 for n in names]
        if candidates_from is not None:
            if name.lower() == "all":
                raise ExperimentError("--candidates-from is for experiment V, not 'all'")
            plans = [with_candidates_from(p, candidates_from) for p in plans]
        if expr is not None:
            parse_expr(expr)
        if algos and any(p.kind != "approaches" for p in plans):
            raise ExperimentError("--algo is for experiment B or D (the approaches), not "
                                  + ", ".join(p.name for p in plans if p.kind != "approaches"))
        envs = _chosen_envs(plans, envs)
    except (ExperimentError, ExprError) as exc:
        raise click.UsageError(str(exc)) from None
    from symreward.backends import experiment_overrides

    try:  # every plan's seed blocks, before the first experiment runs
        check_seed_blocks(plans, overrides)
    except (ExperimentError, ConfigError) as exc:
        raise click.UsageError(str(exc)) from None
    overrides, backend_line = experiment_overrides(overrides)  # the whole machine by default
    if backend_line is not None:
        click.echo(backend_line, err=True)
    ctx = ExperimentContext(db=Path(db), resume=resume, overrides=tuple(overrides), expr=expr,
                            echo=lambda msg: click.echo(msg, err=True),
                            algos=tuple(algos) or None, envs=envs)
    summaries = []
    try:
        for plan in plans:  # 'all' runs them in order (C reads B's best) into one store
            for line in primary_lines(plan):  # stated before anything runs
                click.echo(f"{plan.name}: {line}", err=True)
            summaries.append(run_experiment(plan, ctx))
    except (ExperimentError, ConfigError) as exc:
        raise click.UsageError(str(exc)) from None
    if as_json:
        click.echo(json.dumps({"scale": scale, "experiments": summaries}, indent=2))
        return
    for s in summaries:
        stages, runs = len(s["stages"]), s["runs"]
        click.echo(f"experiment {s['experiment']}: {stages} stage{'s' if stages != 1 else ''}, "
                   f"{runs} run{'s' if runs != 1 else ''} in {db}")
        width = max([24, *(len(st["group"]) for st in s["stages"])])
        for st in s["stages"]:
            extra = (f"best {st['best_fitness']:.1f}: {st['best_expr']}" if st.get("best_expr")
                     else f"{st.get('solved', '-')}/{st.get('seeds', '-')} seeds solved"
                     if not st.get("skipped") else "skipped (stored)")
            label = f" ({st['label']})" if st.get("label") else ""
            click.echo(f"  {st['kind']:<7} {st['group']:<{width}} {extra}{label}")
