"""``symreward bench-backends``: evaluations per hour of one generation on each backend."""

from __future__ import annotations

import json
import os
import statistics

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
    from symreward.backends import BackendError, usable_cpus
    from symreward.backends.bench import measure_backends

    chosen = list(dict.fromkeys(backends or _ALL))
    skipped = {}
    if not backends and "ray" in chosen:
        try:
            import ray  # noqa: F401
        except ImportError:
            chosen.remove("ray")
            skipped["ray"] = "not installed (pip install 'symreward[ray]')"
    if "inprocess" not in chosen:
        chosen.insert(0, "inprocess")  # the reference the others are checked against
    import torch

    torch.set_num_threads(1)
    try:
        timings, steps = measure_backends(
            chosen, candidates=candidates, phases=phases, workers=workers,
            max_batch=max_batch, rounds=rounds, seed=seed, ray_address=ray_address,
        )
    except BackendError as exc:
        raise click.UsageError(str(exc)) from None
    base = timings[0].evals_per_hour
    if as_json:
        click.echo(json.dumps({
            "candidates": candidates, "phases": phases, "env_steps_per_evaluation": steps,
            "rounds": rounds, "usable_cpus": usable_cpus(), "load_avg_1m": _load(),
            "backends": [dict(t.to_dict(), speedup=t.evals_per_hour / base) for t in timings],
            "skipped": skipped,
        }))
        return
    click.echo(f"one generation: {candidates} candidates x {phases} PPO phases "
               f"({steps} env steps each); {usable_cpus()} usable CPUs, "
               f"load {_load():.2f}; median of {rounds} warm round(s)")
    click.echo(f"{'backend':<10} {'workers':>7} {'batches':<14} {'startup s':>9} "
               f"{'cold s':>7} {'warm s':>7} {'evals/h':>9} {'steps/s':>9} {'x':>5}  same")
    for t in timings:
        warm = statistics.median(t.generation_s) if t.generation_s else t.cold_generation_s
        same = "ref" if t.identical_to_inprocess is None else ("yes" if t.identical_to_inprocess else "NO")
        sizes = "+".join(str(s) for s in t.batch_sizes)
        click.echo(f"{t.backend:<10} {t.workers:>7} {sizes:<14} {t.startup_s:>9.2f} "
                   f"{t.cold_generation_s:>7.2f} {warm:>7.2f} {t.evals_per_hour:>9.0f} "
                   f"{t.env_steps_per_s:>9.0f} {t.evals_per_hour / base:>5.2f}  {same}")
    for name, why in skipped.items():
        click.echo(f"{name}: skipped, {why}")


def _load() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:  # pragma: no cover
        return float("nan")
