"""``symreward bench-backends``: evaluations per hour of one generation on each backend. The
measuring and the report are :mod:`symreward.bench.backends` and :mod:`symreward.bench.report`;
this module is the command line's front."""

from __future__ import annotations

import json

import click

_ALL = ("inprocess", "processes", "ray")


@click.command("bench-backends")
@click.option("--backend", "backends", multiple=True, type=click.Choice(_ALL),
              help="Backend to measure (repeatable; default: all three, ray if installed).")
@click.option("--candidates", type=click.IntRange(min=1), default=32, show_default=True,
              help="Candidates in the generation.")
@click.option("--phases", type=click.IntRange(min=1), default=16, show_default=True,
              help="PPO phases (512 env steps each) per evaluation.")
@click.option("--workers", type=click.IntRange(min=0), default=0, show_default=True,
              help="Worker processes / Ray batches; 0 = one per CPU.")
@click.option("--max-batch", type=click.IntRange(min=1), default=64, show_default=True,
              help="Most agents per population batch (training.max_batch).")
@click.option("--rounds", type=click.IntRange(min=1), default=2, show_default=True,
              help="Warm generations per backend after the cold one.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the candidates.")
@click.option("--ray-address", default="", metavar="ADDR",
              help="Ray cluster to join (default: $RAY_ADDRESS or a local Ray).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def bench_backends(backends: tuple[str, ...], candidates: int, phases: int, workers: int,
                   max_batch: int, rounds: int, seed: int, ray_address: str,
                   as_json: bool) -> None:
    """Measure one generation of real PPO training on in-process, local processes and Ray,
    side by side, and report evaluations per hour (median of the warm rounds; the cold round
    and worker startup are shown apart). Also checks that every backend trains every agent
    exactly like in-process.
    """
    from symreward.backends import BackendError
    from symreward.bench.backends import choose_backends, measure_backends
    from symreward.bench.report import backends_lines, backends_record

    chosen, skipped = choose_backends(backends)
    import torch

    torch.set_num_threads(1)
    try:
        timings, steps = measure_backends(
            chosen, candidates=candidates, phases=phases, workers=workers,
            max_batch=max_batch, rounds=rounds, seed=seed, ray_address=ray_address,
        )
    except BackendError as exc:
        raise click.UsageError(str(exc)) from None
    shown = dict(candidates=candidates, phases=phases, steps=steps, rounds=rounds,
                 skipped=skipped)
    if as_json:
        click.echo(json.dumps(backends_record(timings, **shown)))
        return
    for line in backends_lines(timings, **shown):
        click.echo(line)
