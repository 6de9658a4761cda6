"""``symreward analyze`` and ``symreward inspect``: read a store, print tables, export.

Only option parsing and printing live here; the work is in the other ``analysis`` modules,
imported inside the commands so that ``symreward --help`` stays fast.
"""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path
from typing import Any
from collections.abc import Callable, Iterator

import click

from symreward.analysis.comparisons import DEFAULT_HOLM_FAMILY, HOLM_FAMILIES
from symreward.analysis.options import REPORT_OPTIONS

_DB = click.Path(exists=True, dir_okay=False, path_type=Path)


def _at_least(option: str) -> Any:
    """The click type of report option ``option`` (:data:`analysis.options.REPORT_OPTIONS`,
    the rules ``symreward.analyze`` checks too)."""
    rule = REPORT_OPTIONS[option]
    if rule.kind == "int":
        return click.IntRange(min=None if rule.least is None else int(rule.least))
    return click.FloatRange(min=rule.least)


class CommandError(click.ClickException):
    """A store the command cannot read, or an output folder it cannot write: printed as one
    ``Error:`` line, exit code 2."""

    exit_code = 2

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(message.splitlines()))  # one line, whatever the message holds


def _open(db: Path) -> Any:
    from symreward.analysis.errors import AnalysisError
    from symreward.analysis.load import open_store

    try:
        return open_store(db)
    except AnalysisError as exc:
        raise CommandError(str(exc)) from None


def _output_dir(directory: Path | None, option: str) -> None:
    """Create an output folder before the work, so that one that cannot exist is refused early."""
    if directory is None:
        return
    from symreward.analysis.options import make_output_folder

    try:
        make_output_folder(directory, option)
    except ValueError as exc:
        raise CommandError(str(exc)) from None


@contextlib.contextmanager
def _writing(option: str, directory: Path) -> Iterator[None]:
    """Turn a failed write into the folder (disk full, read-only) into one error line."""
    try:
        yield
    except OSError as exc:
        where = exc.filename or directory
        raise CommandError(f"{option} {directory}: cannot write {where} ({exc.strerror})"
                           ) from None


@contextlib.contextmanager
def _progress_bar(what: str) -> Iterator[Callable[[int, int], None] | None]:
    """A tqdm bar on stderr fed with (done, total), only when stdout is a terminal."""
    if not sys.stdout.isatty():
        yield None
        return
    from tqdm import tqdm

    bar = tqdm(desc=what, file=sys.stderr, leave=False, unit="")

    def update(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    try:
        yield update
    finally:
        bar.close()


def _print_tables(frames: dict[str, Any]) -> None:
    import pandas as pd

    with pd.option_context("display.max_colwidth", 70, "display.width", 220,
                           "display.max_columns", 40, "display.float_format", "{:.4g}".format):
        for name, frame in frames.items():
            empty = [c for c in frame.columns if frame[c].isna().all()]
            frame = frame.astype({c: object for c in empty}).fillna({c: "--" for c in empty})
            click.echo(f"\n== {name.replace('_', ' ')} ==")
            click.echo(frame.to_string(index=False))


@click.command("analyze")
@click.argument("db", type=_DB)
@click.option("--stats", "with_stats", is_flag=True,
              help="Bootstrap CIs, tests across groups (Wilcoxon signed-rank or paired sign "
                   "test where groups share their seeds, else Mann-Whitney and log-rank; Holm; "
                   "A12) and speedups.")
@click.option("--holm-family", type=click.Choice(HOLM_FAMILIES),
              default=DEFAULT_HOLM_FAMILY, show_default=True,
              help="Which comparisons of one measure Holm corrects together: each experiment's "
                   "(A2's three; C's on all eight environments), each family of groups', all "
                   "of the store's, or none.")
@click.option("--latex", "latex_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Write every table as a booktabs LaTeX file into this directory.")
@click.option("--figures", "figures_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Write PNG figures into this directory.")
@click.option("--json", "as_json", is_flag=True, help="Print the whole report as JSON instead.")
@click.option("--best", "n_best", type=_at_least("n_best"), default=10, show_default=True,
              help="Best distinct expressions to list.")
@click.option("--clusters", "n_clusters", type=_at_least("n_clusters"), default=5,
              show_default=True, help="Clusters per clustering method.")
@click.option("--cluster-max", type=_at_least("cluster_max"), default=60, show_default=True,
              help="Best distinct expressions that are clustered (edit distance is quadratic).")
@click.option("--simplify/--no-simplify", default=True, show_default=True,
              help="Simplify the expressions shown with sympy.")
@click.option("--timeout", "timeout_s", type=_at_least("timeout_s"), default=2.0,
              show_default=True, help="Seconds sympy may spend simplifying one expression.")
@click.option("--semantic/--no-semantic", default=True, show_default=True,
              help="Semantic diversity per generation (evaluates every distinct tree on the "
                   "probe states, about 1 ms each).")
@click.option("--resamples", "n_resamples", type=_at_least("n_resamples"), default=2000,
              show_default=True, help="Bootstrap resamples.")
@click.option("--seed", type=int, default=0, show_default=True, help="Bootstrap seed.")
def analyze(
    db: Path, with_stats: bool, latex_dir: Path | None, figures_dir: Path | None, as_json: bool,
    n_best: int, n_clusters: int, cluster_max: int, simplify: bool, timeout_s: float,
    semantic: bool, n_resamples: int, seed: int, holm_family: str,
) -> None:
    """Analyse the store DB: best expressions, clusters, diversity, bloat and, with --stats,
    comparisons between groups (runs.group_label)."""
    from symreward.analysis.exports import write_figures, write_latex
    from symreward.analysis.report import build_report, tables

    store = _open(db)
    _output_dir(latex_dir, "--latex")
    _output_dir(figures_dir, "--figures")
    with _progress_bar("generations") as progress:
        report = build_report(store, with_stats=with_stats, n_best=n_best,
                              n_clusters=n_clusters, cluster_max=cluster_max, simplify=simplify,
                              timeout_s=timeout_s, semantic=semantic, n_resamples=n_resamples,
                              seed=seed, holm_family=holm_family, progress=progress)
    files: list[str] = []
    if latex_dir is not None:
        with _writing("--latex", latex_dir):
            files += [str(p) for p in write_latex(report, latex_dir)]
    if figures_dir is not None:
        with _writing("--figures", figures_dir):
            files += [str(p) for p in write_figures(store, report, figures_dir, seed=seed)]
    report["files"] = files
    if as_json:
        click.echo(json.dumps(report, indent=2, allow_nan=False))
        return
    info = report["store"]
    click.echo(f"{info['path']}: {_plural(info['n_runs'], 'run')}, "
               f"{_plural(info['n_evaluations'], 'evaluation')}, "
               f"{_plural(info['n_trainings'], 'training')}, groups: "
               + ", ".join(g["group"] for g in report["groups"]))
    _print_tables(tables(report))
    if report.get("baseline", {}).get("note"):
        click.echo(f"\nbaseline: {report['baseline']['note']}")
    for warning in report["warnings"]:
        click.echo(f"warning: {warning}", err=True)
    if files:
        click.echo(f"\nwrote {_plural(len(files), 'file')}:")
        for f in files:
            click.echo(f"  {f}")


@click.command("inspect")
@click.argument("db", type=_DB)
@click.option("--best", "n_best", type=click.IntRange(min=1), default=10, show_default=True,
              help="How many of the best distinct expressions.")
@click.option("--run", "run_id", type=int, help="Only this run (runs.run_id).")
@click.option("--group", type=str, help="Only this group (runs.group_label).")
@click.option("--timeout", "timeout_s", type=click.FloatRange(min=0.1), default=2.0,
              show_default=True, help="Seconds sympy may spend simplifying one expression.")
@click.option("--simplify/--no-simplify", default=True, show_default=True,
              help="Simplify the expressions with sympy.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
def inspect_cmd(
    db: Path, n_best: int, run_id: int | None, group: str | None, timeout_s: float,
    simplify: bool, as_json: bool,
) -> None:
    """The best distinct expressions in the store DB: raw and simplified forms, fitness and its
    components, and origin (run, generation, parents, operator); per environment where the
    store holds runs beyond CartPole (read with that environment's variables)."""
    from symreward.analysis.envs import spec_named
    from symreward.analysis.expressions import (COMPONENT_ORDER, describe_many,
                                                select_evaluations, with_forms)
    from symreward.analysis.report import best_per_env, env_of_exprs, to_jsonable

    store = _open(db)
    runs = [int(r) for r in store.runs["run_id"]]
    if run_id is not None and run_id not in runs:
        raise click.BadParameter(f"no run {run_id} in {db} (runs: {_short(runs)})",
                                 param_hint="'--run'")
    groups = list(dict.fromkeys(map(str, store.runs["group_label"])))
    if group is not None and group not in groups:
        raise click.BadParameter(f"no group {group!r} in {db} (groups: {_short(groups)})",
                                 param_hint="'--group'")
    selected = select_evaluations(store.evaluations, run=run_id, group=group)
    best = best_per_env(selected, n_best)  # each environment's own best: never compared
    infos = describe_many(list(best["expr"]) if len(best) else [], timeout_s=timeout_s,
                          simplify=simplify, env_of=env_of_exprs(selected))
    best = with_forms(best, timeout_s=timeout_s, simplify=simplify, infos=infos)
    from symreward.analysis.baselines import no_shaping_ranks, zero_keys
    from symreward.baselines import NO_BASELINE, describe, paired_baseline

    records = to_jsonable(best.to_dict(orient="records"))
    for r in records:
        r["weights"] = _fitness_weights(store, r.get("run_id"))
        r["baseline"] = paired_baseline({k: r.get(k) for k in ("absolute", "relative",
                                                               "relative_se", "seeds")})
    no_shaping = to_jsonable(no_shaping_ranks(selected, zero_keys(store)))
    note = (None if not records or any(r["baseline"] for r in records) else NO_BASELINE)
    if as_json:
        click.echo(json.dumps({"store": str(db), "run": run_id, "group": group,
                               "n_evaluations": int(len(selected)), "best": records,
                               "no_shaping": no_shaping, "baseline_note": note},
                              indent=2, allow_nan=False))
        return
    if not records:
        click.echo(f"{db}: no evaluations" + (" match the selection" if len(store.evaluations)
                                              else " stored yet"))
        return
    click.echo(f"{db}: {_plural(len(selected), 'evaluation')}, best "
               f"{_plural(len(records), 'distinct expression')}")
    for r in records:
        parts = [f"{k} {r[k]:.4g}" + (" (weight 0: not in the fitness)"
                                      if r["weights"].get(k) == 0 else "")
                 for k in COMPONENT_ORDER if isinstance(r.get(k), float)]
        click.echo(f"\n#{r['rank']}  fitness {r['fitness']:.4g}"
                   + (f"  ({', '.join(parts)})" if parts else ""))
        if r.get("env"):
            spec = spec_named(r["env"])
            click.echo(f"    env:        {spec.name} (variables {', '.join(spec.variables)}; "
                       f"measure: episode {spec.measure}, threshold {spec.threshold:g})")
        click.echo(f"    raw:        {r['expr']}")
        if r.get("infix"):
            click.echo(f"    infix:      {r['infix']}")
        simplified = r.get("simplified") or f"(not simplified: {r.get('status')})"
        click.echo(f"    simplified: {simplified}")
        if r.get("latex"):
            click.echo(f"    latex:      {r['latex']}")
        click.echo(f"    size {r['size']}, depth {r['depth']}; run {r['run_id']} "
                   f"(group {r['group_label']}), generation {r['generation']}, index {r['idx']}, "
                   f"operator {r['operator']}, parents {r['parents']}; "
                   f"{_plural(r['n_evaluations'], 'evaluation')} of this key, first in generation "
                   f"{r['first_generation']}")
        if r["baseline"]:
            click.echo(f"    baseline:   {describe(r['baseline'])}")
        if r.get("error"):
            click.echo(f"    note: {r['error']}")
    controls = store.controls
    trained = bool(len(controls)) and bool(
        ((controls["operator"] == "baseline")
         & controls["run_id"].isin(selected["run_id"].unique())).any())
    _echo_no_shaping(no_shaping, records, trained=trained)
    if note:
        click.echo(f"\nbaseline: {note}")


def _echo_no_shaping(ranks: list[dict[str, Any]], records: list[dict[str, Any]], *,
                     trained: bool) -> None:
    """Where the no-shaping tree (0 and its equivalents by canonical key) ranks among the
    distinct trees, or that the selection never evaluated it (``trained``: the unshaped
    baseline was trained beside the generations, not as a member)."""
    if not ranks:
        click.echo("\nno shaping (the tree 0 or an equivalent): not evaluated as a member of "
                   "this selection" + ("; the unshaped baseline was trained beside every "
                                       "generation (the baseline lines above)" if trained else ""))
        return
    for z in ranks:
        where = f" ({z['env']})" if len(ranks) > 1 else ""
        shown = any(r.get("eval_id") == z["eval_id"] for r in records)
        gain = f", gain {z['gain']:+.4g}" if z.get("gain") is not None else ""
        if z.get("performance") is not None:
            gain += f", performance {z['performance']:.4g}"
        click.echo(f"\nno shaping{where} (the tree 0 or an equivalent, here {z['expr']}): rank "
                   f"{z['rank']} of {z['of']} distinct trees, fitness {z['fitness']:.4g}{gain} "
                   f"(run {z['run_id']}, group {z['group_label']}, generation "
                   f"{z['generation']}); {_plural(z['above'], 'distinct tree')} scored higher"
                   + ("" if shown else ", so it is not among those listed"))


def _plural(n: int, noun: str) -> str:
    """``"1 distinct tree"``, ``"3 distinct trees"``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


#: The fitness weights (run config ``fitness.lambda_<component>``) of the penalty components.
_WEIGHTED = ("domain", "const", "forgetting", "volatility")


def _fitness_weights(store: Any, run_id: Any) -> dict[str, float]:
    """component -> its weight in the fitness of run ``run_id``, from the run's stored config
    (``fitness.lambda_<component>``; performance weighs 1); empty where the config does not
    say."""
    if run_id is None or "config" not in store.runs.columns:
        return {}
    rows = store.runs.loc[store.runs["run_id"] == int(run_id), "config"]
    config = rows.iloc[0] if len(rows) else None
    fitness = config.get("fitness") if isinstance(config, dict) else None
    if not isinstance(fitness, dict):
        return {}
    weights = {"performance": 1.0}
    for name in _WEIGHTED:
        value = fitness.get(f"lambda_{name}")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            weights[name] = float(value)
    return weights


def _short(items: list[Any], limit: int = 20) -> str:
    text = ", ".join(map(str, items[:limit]))
    return text + (", ..." if len(items) > limit else "") if items else "none"
