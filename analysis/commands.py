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

from .comparisons import DEFAULT_HOLM_FAMILY, HOLM_FAMILIES
from .options import REPORT_OPTIONS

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
    from .errors import AnalysisError
    from .load import open_store

    try:
        return open_store(db)
    except AnalysisError as exc:
        raise CommandError(str(exc)) from None


def _output_dir(directory: Path | None, option: str) -> None:
    """Create an output folder before the work, so that one that cannot exist is refused early."""
    if directory is None:
        return
    from symreward.folders import make_folder

    try:
        make_folder(directory, option)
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
    from .exports import write_figures, write_latex
    from .inspection import plural
    from .report import build_report, tables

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
    click.echo(f"{info['path']}: {plural(info['n_runs'], 'run')}, "
               f"{plural(info['n_evaluations'], 'evaluation')}, "
               f"{plural(info['n_trainings'], 'training')}, groups: "
               + ", ".join(g["group"] for g in report["groups"]))
    _print_tables(tables(report))
    if report.get("baseline", {}).get("note"):
        click.echo(f"\nbaseline: {report['baseline']['note']}")
    for warning in report["warnings"]:
        click.echo(f"warning: {warning}", err=True)
    if files:
        click.echo(f"\nwrote {plural(len(files), 'file')}:")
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
    from .inspection import (baseline_trained, inspect_selection, no_shaping_lines, plural,
                             record_lines)

    store = _open(db)
    runs = [int(r) for r in store.runs["run_id"]]
    if run_id is not None and run_id not in runs:
        raise click.BadParameter(f"no run {run_id} in {db} (runs: {_short(runs)})",
                                 param_hint="'--run'")
    groups = list(dict.fromkeys(map(str, store.runs["group_label"])))
    if group is not None and group not in groups:
        raise click.BadParameter(f"no group {group!r} in {db} (groups: {_short(groups)})",
                                 param_hint="'--group'")
    selected, found = inspect_selection(store, run=run_id, group=group, n_best=n_best,
                                        timeout_s=timeout_s, simplify=simplify)
    records, note = found["best"], found["baseline_note"]
    if as_json:
        click.echo(json.dumps({"store": str(db), "run": run_id, "group": group,
                               "n_evaluations": int(len(selected)), **found},
                              indent=2, allow_nan=False))
        return
    if not records:
        click.echo(f"{db}: no evaluations" + (" match the selection" if len(store.evaluations)
                                              else " stored yet"))
        return
    click.echo(f"{db}: {plural(len(selected), 'evaluation')}, best "
               f"{plural(len(records), 'distinct expression')}")
    for r in records:
        for line in record_lines(r):
            click.echo(line)
    for line in no_shaping_lines(found["no_shaping"], records,
                                 trained=baseline_trained(store, selected)):
        click.echo(line)
    if note:
        click.echo(f"\nbaseline: {note}")


def _short(items: list[Any], limit: int = 20) -> str:
    text = ", ".join(map(str, items[:limit]))
    return text + (", ..." if len(items) > limit else "") if items else "none"
