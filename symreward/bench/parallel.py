"""The whole-machine training rate: one population's training spread over worker processes.

The K agents are split as evenly as possible over ``min(processes, K)`` spawned processes (one
torch thread each, as ``--backend processes`` trains), all of them start their measured window
together (a barrier at their first progress report, so imports, kernel loading and env setup
are left out), and the rate is the env steps of all windows over the union of the windows:
``sum(steps) / (last end - first start)``. A process that finishes early leaves its CPU idle
until the last one ends, as it would in a generation, so the figure never flatters the split.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any

from symreward.bench.workload import bench_agents, bench_config

__all__ = ["split_agents", "MachinePool", "machine_pool", "processes_for", "train_share"]

#: Seconds a process waits at the start barrier for the others before giving up.
BARRIER_TIMEOUT_S = 600.0


def split_agents(agents: int, processes: int) -> list[int]:
    """Agents per process, as even as possible, for ``min(processes, agents)`` processes:
    ``split_agents(5, 2) == [3, 2]``."""
    if agents < 1 or processes < 1:
        raise ValueError("agents and processes must be >= 1")
    n = min(agents, processes)
    return [agents // n + (i < agents % n) for i in range(n)]


def train_share(algo: str, first_seed: int, agents: int, steps: int, precision: str,
                implementation: str, barrier: Any, env: str | None = None
                ) -> tuple[float, float, int]:
    """Train agents ``first_seed .. first_seed + agents - 1`` for ``steps`` each on the CPU and
    return ``(start, end, env steps)`` of the measured window (``time.monotonic`` seconds, the
    same clock in every process). The window starts when every process of the measurement has
    reached ``barrier`` at its first progress report. ``env``: the environment (None:
    CartPole). Runs in a worker process."""
    from symreward.rl.population import train_population

    stamps: list[tuple[float, int]] = []

    def progress(done: int, total: int) -> None:
        if not stamps:
            barrier.wait(BARRIER_TIMEOUT_S)
        stamps.append((time.monotonic(), done))

    specs = bench_agents(first_seed, agents, env)
    kwargs = {} if implementation == "auto" else {"implementation": implementation}
    train_population(algo, specs, config=bench_config(algo, steps, precision), progress=progress,
                     **kwargs)
    (t0, d0), (t1, d1) = stamps[0], stamps[-1]
    return t0, t1, agents * (d1 - d0)


class MachinePool:
    """``processes`` warm worker processes (spawned, one torch thread each) for
    :meth:`training_rate`. Use through :func:`machine_pool`, which shuts them down."""

    def __init__(self, processes: int) -> None:
        from symreward.backends.worker import init_worker

        if processes < 2:
            raise ValueError("a machine pool needs at least 2 processes")
        self.processes = processes
        ctx = multiprocessing.get_context("spawn")
        self._manager = ctx.Manager()
        self._pool = ProcessPoolExecutor(max_workers=processes, mp_context=ctx,
                                         initializer=init_worker, initargs=(True, os.getpid()))

    def training_rate(self, algo: str, agents: int, steps: int, *, precision: str = "auto",
                      implementation: str = "auto", env: str | None = None
                      ) -> tuple[float, list[int]]:
        """Aggregate env-steps/s of ``agents`` agents split over the processes (see the module
        docstring) in ``env`` (None: CartPole), and the agents of each process used."""
        shares = split_agents(agents, self.processes)
        barrier = self._manager.Barrier(len(shares))
        firsts = [sum(shares[:i]) for i in range(len(shares))]
        futures = [self._pool.submit(train_share, algo, first, n, steps, precision,
                                     implementation, barrier, env)
                   for first, n in zip(firsts, shares, strict=True)]
        windows = [f.result() for f in futures]
        start = min(w[0] for w in windows)
        end = max(w[1] for w in windows)
        done = sum(w[2] for w in windows)
        if end <= start or done <= 0:
            raise ValueError("measurement too short: raise --steps")
        return done / (end - start), shares

    def close(self, *, terminate: bool = False) -> None:
        """Stop the workers (``terminate``: kill them, after an error or Ctrl-C)."""
        from symreward.backends.processes import shutdown_pool

        shutdown_pool(self._pool, terminate=terminate)
        self._manager.shutdown()


@contextmanager
def machine_pool(processes: int) -> Iterator[MachinePool]:
    """A :class:`MachinePool` of ``processes`` workers, shut down on leaving."""
    pool = MachinePool(processes)
    try:
        yield pool
    except BaseException:
        pool.close(terminate=True)
        raise
    pool.close()


def processes_for(agents: Sequence[int], cpus: int) -> int:
    """Worker processes a pool needs for rows of ``agents``: at most ``cpus``."""
    return min(cpus, max(agents))
