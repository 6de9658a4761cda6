"""Side-by-side throughput of the backends on one generation of real training.

Every backend trains the same generation (random trees, the search's seeds) in turn, round
after round, so the machine's drift hits them alike: round 0 is cold (worker processes import
torch, Ray workers start), the later rounds are the steady state a long study sees. Worker
startup (processes spawned, Ray started) is timed separately. Results are checked against the
in-process ones: every backend must train every agent identically.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

__all__ = ["BackendTiming", "choose_backends", "measure_backends", "generation_jobs"]


@dataclass
class BackendTiming:
    """One backend's figures; times in seconds, ``evals_per_hour`` from the median warm round."""

    backend: str
    workers: int
    batch_sizes: list[int]
    startup_s: float
    cold_generation_s: float
    generation_s: list[float] = field(default_factory=list)
    evals_per_hour: float = 0.0
    env_steps_per_s: float = 0.0
    identical_to_inprocess: bool | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def choose_backends(requested: Sequence[str]) -> tuple[list[str], dict[str, str]]:
    """The backends to measure, in order, and those left out with why: ``requested`` (none:
    all of :data:`symreward.backends.BACKENDS`, ray only where it is installed), with
    ``inprocess`` first where it is missing, the reference the others are checked against."""
    from symreward.backends import BACKENDS

    chosen = list(dict.fromkeys(requested or BACKENDS))
    skipped = {}
    if not requested and "ray" in chosen:
        try:
            import ray  # noqa: F401
        except ImportError:
            chosen.remove("ray")
            skipped["ray"] = "not installed (pip install 'symreward[ray]')"
    if "inprocess" not in chosen:
        chosen.insert(0, "inprocess")  # the reference the others are checked against
    return chosen, skipped


def generation_jobs(n: int, *, seed: int, generation: int = 0) -> list[Any]:
    """``n`` random candidates (the search's ``genHalfAndHalf``, depth 1-3) with the seeds the
    search would give them in ``generation`` of a run with ``seed``."""
    import random

    from symreward.backends.jobs import TrainJob
    from symreward.expr import default_pset
    from symreward.search.individual import Operators, rng_state, set_rng_state
    from symreward.search.loop import train_seed

    outer = rng_state()
    try:
        random.seed(seed)
        np.random.seed(seed)
        ops = Operators(default_pset(), init_depth=(1, 3), mut_depth=(0, 2), max_depth=17,
                        tournament=5)
        return [TrainJob(ops.generate(), train_seed(seed, generation, i)) for i in range(n)]
    finally:
        set_rng_state(outer)


def _same(a: Any, b: Any) -> bool:
    return (np.array_equal(a.episode_end_steps, b.episode_end_steps)
            and np.array_equal(a.episode_lengths, b.episode_lengths))


def measure_backends(
    backends: list[str],
    *,
    candidates: int = 32,
    phases: int = 16,
    workers: int = 0,
    max_batch: int = 64,
    rounds: int = 2,
    seed: int = 0,
    ray_address: str = "",
) -> tuple[list[BackendTiming], int]:
    """Time one generation of ``candidates`` PPO evaluations of ``phases`` phases on each
    backend, ``rounds`` warm rounds after a cold one. Returns the timings (in ``backends``
    order) and the env steps of one evaluation.

    Raises:
        BackendError: a backend cannot start (ray missing, cluster unreachable).
    """
    from symreward.backends import make_evaluator
    from symreward.backends.payload import split_batches
    from symreward.config import load_config

    jobs = generation_jobs(candidates, seed=seed)
    evaluators: dict[str, Any] = {}
    timings: dict[str, BackendTiming] = {}
    steps = 0
    try:
        for name in backends:
            cfg = load_config(options={
                "training.phases": phases, "training.backend": name,
                "training.workers": workers, "training.max_batch": max_batch,
                "training.ray_address": ray_address,
            })
            steps = cfg.training.total_timesteps
            start = time.perf_counter()
            ev = make_evaluator(cfg)
            startup = time.perf_counter() - start
            evaluators[name] = ev
            if name == "inprocess":
                n_workers = 1
                sizes = [len(r) for r in split_batches(candidates, workers=1, max_batch=max_batch)]
            else:
                n_workers = ev.batch_count() if name == "ray" else ev.workers
                sizes = [len(r) for r in split_batches(candidates, workers=n_workers,
                                                       max_batch=max_batch)]
            timings[name] = BackendTiming(name, n_workers, sizes, startup, 0.0)
        reference: list[Any] | None = None
        for rnd in range(rounds + 1):
            for name in backends:
                start = time.perf_counter()
                results = evaluators[name].train(jobs)
                wall = time.perf_counter() - start
                t = timings[name]
                if rnd == 0:
                    t.cold_generation_s = wall
                else:
                    t.generation_s.append(wall)
                if name == "inprocess" and reference is None:
                    reference = list(results)
                if reference is not None and name != "inprocess":
                    same = all(_same(a, b) for a, b in zip(reference, results))
                    t.identical_to_inprocess = same and (t.identical_to_inprocess is not False)
    finally:
        for ev in evaluators.values():
            close = getattr(ev, "close", None)
            if close is not None:
                close()
    out = []
    for name in backends:
        t = timings[name]
        warm = statistics.median(t.generation_s) if t.generation_s else t.cold_generation_s
        t.evals_per_hour = candidates / warm * 3600.0
        t.env_steps_per_s = candidates * steps / warm
        out.append(t)
    return out, steps
