"""``symreward evolve`` and ``symreward random-search``: run a study into a store."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import Any

import click

def _options(func: Callable[..., Any]) -> Callable[..., Any]:
    opts = [
        click.option("--config", "config_path", type=click.Path(dir_okay=False),
                     help="TOML file with config keys (tables [search], [fitness], [training])."),
        click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                     help="Override one config key, e.g. --set search.population=64 (repeatable)."),
        click.option("--algo", type=click.Choice(["ppo", "dqn"]), default=None,
                     help="Training algorithm (training.algo)."),
        click.option("--env", default=None, help="Environment, e.g. CartPole, HighGravity, "
                     "MountainCar-v0, Acrobot-v1 (env; the last two with the RL Zoo's tuned "
                     "training settings and their own variables), or any gymnasium id with "
                     "discrete actions as gym:ID (e.g. gym:Acrobot-v1 or a third-party id, through "
                     "gymnasium's vector API; slower)."),
        click.option("--runs", type=click.IntRange(min=1), default=None,
                     help="Independent runs; run i uses seed seed_base + i (runs)."),
        click.option("--seed-expr", "seed_exprs", multiple=True, metavar="EXPR",
                     help="Manual individual for the first population (search.seed_exprs; repeatable)."),
        click.option("--group", default=None,
                     help="Group label stored with the runs (group; default: 'default' for "
                          "evolve, 'random' for random-search)."),
        click.option("--db", required=True, type=click.Path(dir_okay=False),
                     help="SQLite store to write (created if missing)."),
        click.option("--resume", is_flag=True, help="Continue the runs of this group in --db."),
        click.option("--backend", type=click.Choice(["inprocess", "processes", "ray"]), default=None,
                     help="Where candidates train (training.backend; results are the same). "
                          "Default: processes with one worker per usable CPU where 2 or more "
                          "of them are idle, else inprocess."),
        click.option("--workers", type=click.IntRange(min=0), default=None,
                     help="Worker processes or Ray batches per generation; 0 = one per CPU "
                          "(training.workers). Local workers are at most the usable CPUs "
                          "unless --force-workers."),
        click.option("--force-workers", is_flag=True, default=None,
                     help="Allow more local workers than usable CPUs (training.workers_force); "
                          "the run must still fit in memory."),
        click.option("--ray-address", default=None, metavar="ADDR",
                     help="Ray cluster to join, e.g. auto or ray://host:10001 "
                          "(training.ray_address; default: $RAY_ADDRESS or a local Ray)."),
        click.option("--quick", is_flag=True,
                     help="Small preset for a first look: population 48 x 6 generations, "
                          "each candidate trained for 25 PPO phases (12,800 steps), so 288 "
                          "evaluations (duplicates reuse a stored result)."),
        click.option("--preset", default=None, metavar="NAME",
                     help="Named config preset applied right after the defaults, e.g. thesis "
                          "(the thesis's ARENA trainers; see symreward.presets)."),
        click.option("--tensorboard", "tensorboard", default=None, metavar="DIR",
                     type=click.Path(file_okay=False),
                     help="Write TensorBoard event files into DIR/<group>/run<id>, one step "
                          "per generation: the fitness histogram, best, median, distinct keys "
                          "and reuse (tracking.tensorboard; needs pip install "
                          "'symreward[tensorboard]')."),
        click.option("--json", "as_json", is_flag=True, help="Print one JSON object at the end."),
    ]
    for opt in reversed(opts):
        func = opt(func)
    return func


def _make_evaluator(cfg: Any) -> Any:
    """The evaluator of ``training.backend`` (tests replace this function)."""
    from symreward.backends import make_evaluator

    return make_evaluator(cfg)


#: The config key each shortcut option sets, and the option's parameter and flag, so that an
#: error about a value the user typed as an option names the option.
_SHORTCUTS: dict[str, tuple[str, str]] = {
    "training.algo": ("algo", "--algo"),
    "env": ("env", "--env"),
    "runs": ("runs", "--runs"),
    "group": ("group", "--group"),
    "search.seed_exprs": ("seed_exprs", "--seed-expr"),
    "training.backend": ("backend", "--backend"),
    "training.workers": ("workers", "--workers"),
    "training.workers_force": ("force_workers", "--force-workers"),
    "training.ray_address": ("ray_address", "--ray-address"),
    "tracking.tensorboard": ("tensorboard", "--tensorboard"),
}


#: The group ``random-search`` writes its runs to where none is named (``evolve``: the config's
#: default, ``default``), so the two kinds' runs in one store are two groups that
#: ``analyze --stats`` compares.
RANDOM_GROUP = "random"


def names_group(*, group: str | None, overrides: Any = (), config_path: Any = None) -> bool:
    """Whether a layer names the group: the ``--group`` option (``group``), a ``--set group=``
    item or the TOML file's top-level ``group`` (an unreadable file names none: loading it
    reports the file)."""
    import tomllib

    if group is not None:
        return True
    if any(str(item).split("=", 1)[0].strip() == "group" for item in overrides):
        return True
    if config_path is None:
        return False
    try:
        with open(config_path, "rb") as fh:
            return "group" in tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError):
        return False


def default_group(kind: str, *, db: Any, resume: bool, named: bool) -> tuple[str | None, str | None]:
    """The group a study of ``kind`` takes where no layer names one, and a note to print:
    ``(None, None)`` for ``evolve`` or a named group; ``random`` for random search, except that
    ``--resume`` of a store whose random-search runs are in group ``default`` (stores made
    before random search had its own group) and none in ``random`` resumes those, with a note."""
    from pathlib import Path

    if kind != "random" or named:
        return None, None
    if resume and Path(db).exists():
        from symreward.store import Store, StoreError

        try:
            stored = {(r.kind, r.group_label) for r in Store.inspect(db)}
        except StoreError:
            return RANDOM_GROUP, None  # the store's own check reports it
        if ("random", RANDOM_GROUP) not in stored and ("random", "default") in stored:
            return "default", (f"note: resuming the random-search runs of group 'default' (made "
                               f"before random search defaulted to group '{RANDOM_GROUP}'); "
                               "--group chooses another")
    return RANDOM_GROUP, None


def _resolve(params: dict[str, Any], group: str | None = None) -> tuple[Any, bool]:
    """The run's config, and whether its backend was chosen automatically (none was named).
    ``group``: the group where no layer names one (:func:`default_group`; None: the config's)."""
    from symreward.backends import load_run_config
    from symreward.config import ConfigError
    from symreward.search.loop import validate_config

    options = {key: params[name] for key, (name, _) in _SHORTCUTS.items()}
    options["search.seed_exprs"] = list(params["seed_exprs"]) or None
    if group is not None and options["group"] is None:
        options["group"] = group
    try:
        cfg, auto = load_run_config(path=params["config_path"], overrides=params["overrides"],
                                    options=options, quick=params["quick"],
                                    preset=params["preset"])
        if auto:
            cfg = _inprocess_outside_cartpole(cfg)
        validate_config(cfg)
    except ConfigError as exc:
        raise click.UsageError(_config_error_message(exc, options, params["overrides"])) from None
    return cfg, auto


def _inprocess_outside_cartpole(cfg: Any) -> Any:
    """An automatically chosen backend falls back to ``inprocess`` for environments the worker
    backends do not carry (anything but the built-in ones of ``ENV_SPECS``)."""
    import dataclasses

    from symreward.envs.spec import ENV_SPECS, env_spec

    try:
        spec = env_spec(cfg.env)
    except ValueError:
        return cfg  # the preflight names the unknown env
    if ENV_SPECS.get(spec.name) is spec or cfg.training.backend == "inprocess":
        return cfg
    return dataclasses.replace(cfg, training=dataclasses.replace(cfg.training, backend="inprocess"))


def _echo_auto_backend(cfg: Any) -> None:
    """Say which backend the run chose, and how to choose another."""
    from symreward.backends import usable_cpus

    if cfg.training.backend == "inprocess":
        click.echo(f"backend: inprocess ({usable_cpus()} usable CPUs, fewer than 2 of them idle; "
                   "--backend processes starts one worker per CPU anyway)", err=True)
        return
    workers = cfg.training.workers or usable_cpus()
    click.echo(f"backend: {cfg.training.backend}, {_count(workers, 'worker')} (one per usable "
               "CPU; --backend inprocess trains in this process)", err=True)


def _config_error_message(exc: Any, options: dict[str, Any], overrides: tuple[str, ...]) -> str:
    """``str(exc)``, with ``config key 'env'`` replaced by ``--env`` when the value at fault is
    the one the user gave as that option (:func:`symreward.config.named_by_option`)."""
    from symreward.config import named_by_option

    return named_by_option(exc, options, overrides,
                           {key: flag for key, (_, flag) in _SHORTCUTS.items()})


class _Progress:
    """Progress per generation: one tqdm bar per run on a terminal, otherwise (a log file, a
    pipe, ``--json``) one line per generation on stderr, as ``experiment run`` prints."""

    def __init__(self, runs: int, bar: bool) -> None:
        self.runs = runs
        self.use_bar = bar
        self.bar: Any = None

    def __call__(self, rep: Any) -> None:
        if self.use_bar:
            self._update_bar(rep)
        elif rep.stats is not None:
            click.echo(self._line(rep), err=True)

    def _line(self, rep: Any) -> str:
        s = rep.stats
        n = s["trained"] + s["reused"]
        return (f"run {rep.run_index + 1}/{self.runs} generation {rep.generation + 1}/"
                f"{rep.generations}: best {s['best']:.1f}, median {s['median']:.1f}, "
                f"{s['unique']} unique, {s['reused']} reused, "
                f"{n / max(rep.wall_s, 1e-9):.1f} eval/s")

    def _update_bar(self, rep: Any) -> None:
        from tqdm import tqdm

        if rep.stats is None:  # a run starts (or resumes) at rep.generation
            self.close()
            self.bar = tqdm(total=rep.generations, initial=rep.generation, unit="gen",
                            desc=f"run {rep.run_index + 1}/{self.runs}", file=sys.stderr,
                            dynamic_ncols=True)
            return
        s = rep.stats
        n = s["trained"] + s["reused"]
        self.bar.set_postfix(best=f"{s['best']:.1f}", median=f"{s['median']:.1f}",
                             unique=s["unique"],
                             reused=s["reused"], **{"eval/s": f"{n / max(rep.wall_s, 1e-9):.1f}"})
        self.bar.update(rep.generation + 1 - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _count(n: int, noun: str) -> str:
    """``"1 run"``, ``"3 runs"``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _simplified(expr: str, env: str | None = None) -> str:
    """Simplified infix form of a stored tree of ``env`` (None: CartPole)."""
    from symreward.envs.spec import env_name, env_spec
    from symreward.expr import parse_expr, simplify_tree, to_infix

    tree = parse_expr(expr, env=env_spec(env_name(env)))
    info = simplify_tree(tree)
    return info.simplified if info.simplified is not None else to_infix(tree)


def _tracking_dir(cfg: Any) -> str:
    from symreward.tracking import tracking_dir

    return tracking_dir(cfg)


def _check_tracking(cfg: Any, params: dict[str, Any]) -> None:
    """Refuse, before anything is trained, tracking without the tensorboard package or into a
    folder that cannot be created (one ``Error:`` line naming the option or config key)."""
    from symreward.tracking import TrackingError, check_folder, tracking_dir

    directory = tracking_dir(cfg)
    if not directory:
        return
    option = ("--tensorboard" if params.get("tensorboard") is not None
              and directory == str(params["tensorboard"]) else "tracking.tensorboard")
    try:
        check_folder(directory, option)
    except TrackingError as exc:
        raise click.UsageError(str(exc)) from None


def _run(kind: str, params: dict[str, Any]) -> None:
    """``symreward evolve`` / ``random-search``: check, run the study, report its best."""
    db = params["db"]
    cfg, evaluator = _prepare(kind, params)
    result = _run_study(kind, params, cfg, evaluator)
    from symreward.baselines import paired_baseline

    best = result.best
    simplified = _simplified(best["expr"], cfg.env) if best else None
    baseline = paired_baseline(best["components"]) if best else None
    if params["as_json"]:
        click.echo(json.dumps(_json_report(kind, db, cfg, result, simplified, baseline)))
        return
    _echo_report(kind, db, cfg, result, simplified, baseline)


def _prepare(kind: str, params: dict[str, Any]) -> tuple[Any, Any]:
    """The study's resolved config and its evaluator, everything checked before anything is
    trained (one ``Error:`` line each)."""
    from symreward.backends import BackendError
    from symreward.search.loop import check_study
    from symreward.store import StoreError

    db = params["db"]
    group, note = default_group(kind, db=db, resume=params["resume"], named=names_group(
        group=params["group"], overrides=params["overrides"], config_path=params["config_path"]))
    cfg, auto_backend = _resolve(params, group)
    if note:
        click.echo(note, err=True)
    try:
        check_study(db, cfg, kind=kind, resume=params["resume"])
    except StoreError as exc:
        raise click.UsageError(str(exc)) from None
    _check_tracking(cfg, params)
    try:
        evaluator = _make_evaluator(cfg)
    except (ValueError, TypeError) as exc:
        raise click.UsageError(f"training config: {exc}") from None
    except BackendError as exc:
        raise click.UsageError(str(exc)) from None
    if auto_backend:
        _echo_auto_backend(cfg)
    return cfg, evaluator


def _run_study(kind: str, params: dict[str, Any], cfg: Any, evaluator: Any) -> Any:
    """Run the study through ``evaluator`` (closed afterwards) with the progress shown; an
    interruption exits 130 with a note that ``--resume`` continues it."""
    from symreward.backends import BackendError
    from symreward.search.loop import run_study
    from symreward.store import StoreError

    db = params["db"]
    import torch

    torch.set_num_threads(1)
    progress = _Progress(cfg.runs, bar=sys.stdout.isatty() and not params["as_json"])
    from symreward.search.signal import NoSignalError, needs_signal_check
    from symreward.tracking import search_tracking

    if needs_signal_check(cfg, resume=params["resume"]):
        click.echo(f"signal check: training no shaping and the manual baseline at "
                   f"{cfg.training.phases} phases on 3 seeds (--set search.signal_check=false "
                   "skips it)", err=True)
    try:
        with search_tracking(cfg, kind=kind, forward=progress) as on_generation:
            return run_study(cfg, db, kind=kind, evaluator=evaluator, resume=params["resume"],
                             on_generation=on_generation)
    except (StoreError, NoSignalError) as exc:
        raise click.UsageError(str(exc)) from None
    except BackendError as exc:
        raise click.ClickException(str(exc)) from None
    except KeyboardInterrupt:
        progress.close()
        click.echo(f"interrupted: {db} keeps every finished generation; continue with --resume",
                   err=True)
        raise SystemExit(130) from None
    finally:
        progress.close()
        close = getattr(evaluator, "close", None)
        if close is not None:
            close()


def _json_report(kind: str, db: Any, cfg: Any, result: Any, simplified: str | None,
                 baseline: dict[str, Any] | None) -> dict[str, Any]:
    """What ``--json`` prints of a finished study: its best (``simplified``, its paired
    ``baseline``), the counts and every run's best."""
    from symreward.baselines import NO_BASELINE, paired_baseline

    best = result.best
    return {
        "kind": kind,
        "db": str(db),
        "best": None if best is None else {
            "expr": best["expr"], "simplified": simplified, "fitness": best["fitness"],
            "components": best["components"], "run_id": best["run_id"],
            "generation": best["generation"],
            **({"selected": best["selected"]} if "selected" in best else {}),
            "baseline": baseline,
            **({} if baseline is not None else {"baseline_note": NO_BASELINE}),
        },
        "evaluations": result.evaluations,
        "reused": result.reused,
        "runs": [
            {"run_id": r.run_id, "seed": r.seed, "evaluations": r.evaluations,
             "reused": r.reused, "best_fitness": r.best["fitness"] if r.best else None,
             "best_expr": r.best["expr"] if r.best else None,
             "best_baseline": paired_baseline(r.best["components"]) if r.best else None}
            for r in result.runs
        ],
        **({"tensorboard": _tracking_dir(cfg)} if _tracking_dir(cfg) else {}),
    }


def _echo_report(kind: str, db: Any, cfg: Any, result: Any, simplified: str | None,
                 baseline: dict[str, Any] | None) -> None:
    """Print a finished study: the counts, every run's best, the overall best (``simplified``,
    beside its paired ``baseline``) and where the TensorBoard events are."""
    from symreward.baselines import NO_BASELINE, describe, paired_baseline

    best = result.best
    share = 100.0 * result.reused / max(result.evaluations, 1)
    click.echo(f"{kind}: {_count(len(result.runs), 'run')}, "
               f"{_count(result.evaluations, 'evaluation')} "
               f"({result.reused} reused, {share:.1f}%), store {db}")
    for r in result.runs:
        if r.best:
            picked = (f" re-scored (selected at {r.best['selected']['fitness']:.2f})"
                      if "selected" in r.best else "")
            mine = paired_baseline(r.best["components"])
            beside = (f"; no shaping on the same seeds {mine['baseline']:.2f}, gain "
                      f"{mine['gain']:+.2f}" if mine is not None else "")
            click.echo(f"  run {r.run_id} (seed {r.seed}): best fitness {r.best['fitness']:.2f}"
                       + picked + beside)
    if best is not None and "selected" in best:
        gap = best["selected"]["fitness"] - best["fitness"]
        click.echo(f"best fitness: {best['fitness']:.2f} re-scored on "
                   f"{cfg.search.rescore_seeds} held-out seeds (run {best['run_id']}; the search "
                   f"selected it at {best['selected']['fitness']:.2f}: winner's curse {gap:+.2f})")
    elif best is not None:
        click.echo(f"best fitness: {best['fitness']:.2f} "
                   f"(run {best['run_id']}, generation {best['generation']})")
    if best is not None:
        click.echo(f"  expr:       {best['expr']}")
        click.echo(f"  simplified: {simplified}")
        click.echo(f"  baseline:   {describe(baseline) if baseline else NO_BASELINE}")
        if baseline is not None and not baseline["beats"]:
            click.echo("  the search's best does not beat the unshaped baseline on the same "
                       "seeds: no tree it found improves on no shaping there")
    if best is not None and cfg.fitness.relative:
        click.echo("  (fitness: the paired gain over no shaping trained on the same seeds, "
                   "less the function's penalties; 0 = no better than no shaping)")
    if _tracking_dir(cfg):
        click.echo(f"TensorBoard events in {_tracking_dir(cfg)} "
                   f"(tensorboard --logdir {_tracking_dir(cfg)})")


@click.command("evolve")
@_options
def evolve(**params: Any) -> None:
    """Evolve reward-shaping expressions by GP (thesis 5.2.3) and store every evaluation.

    Defaults are the thesis's final setup: population 500, 15 generations, tournament 5,
    mutation 0.3, crossover 0.5, fitness from 50 PPO phases. Config layers, later wins:
    defaults, --preset, --quick, --config, the shortcut options, --set.
    """
    _run("evolve", params)


@click.command("random-search")
@_options
def random_search(**params: Any) -> None:
    """Random search baseline: population x generations random trees, scored like evolve.

    Its runs go to group 'random' unless --group (or the config) names one, so an evolve and a
    random search in one store are two groups that analyze --stats compares.
    """
    _run("random", params)
