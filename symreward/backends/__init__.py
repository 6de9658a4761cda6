"""Where a generation's candidates train: one config key, ``training.backend``.

Every backend is an :class:`~symreward.search.evaluation.Evaluator`: the search hands it the
generation's jobs (trees and seeds) and gets one result per job back, in order.

* ``inprocess`` (default): :class:`~symreward.search.evaluation.TrainingEvaluator`, batches of
  ``training.max_batch`` agents in this process.
* ``processes``: :class:`~symreward.backends.processes.ProcessEvaluator`, ``training.workers``
  local processes (0: one per usable CPU), one torch thread and one population batch each.
* ``ray``: :class:`~symreward.backends.ray_cluster.RayEvaluator`, one Ray task per batch, on a
  local Ray or the cluster at ``training.ray_address``.

An agent's result depends only on its own spec and seed, never on the batch it trains in, so
the backend, the worker count and the batch size change speed only: the store gets the same
evaluations (``symreward.config.EXECUTION_KEYS`` lets ``--resume`` switch them). Trees cross
process boundaries as prefix strings (:mod:`symreward.backends.payload`).

What a run asks of the machine (device, local workers, memory) is checked before anything is
written or started: :mod:`symreward.backends.resources`.
"""

from __future__ import annotations

import os
from typing import Any

from symreward.backends.errors import BackendError

__all__ = ["BACKENDS", "BackendError", "usable_cpus", "make_evaluator"]

BACKENDS: tuple[str, ...] = ("inprocess", "processes", "ray")


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def make_evaluator(cfg: Any, *, start: bool = True) -> Any:
    """The evaluator ``cfg.training.backend`` names, configured from ``cfg`` (a
    :class:`symreward.config.RunConfig`). With ``start``, worker processes are started or Ray is
    joined now, so a bad address fails before anything is stored. Call ``close()`` on the
    result when done if it has one (inprocess has none).

    Raises:
        BackendError: unknown backend, ray missing, or Ray unreachable.
        ValueError: the training hyperparameters are invalid.
    """
    from symreward.search.evaluation import TrainingEvaluator

    t = cfg.training
    base = TrainingEvaluator.from_config(cfg)
    if t.backend == "inprocess":
        return base
    from symreward.backends.payload import rl_spec

    spec = rl_spec(base)
    evaluator: Any
    if t.backend == "processes":
        from symreward.backends.processes import ProcessEvaluator

        evaluator = ProcessEvaluator(spec=spec, workers=t.workers or usable_cpus(),
                                     max_batch=t.max_batch)
    elif t.backend == "ray":
        from symreward.backends.ray_cluster import RayEvaluator, import_ray

        import_ray()  # fail early with the install hint
        evaluator = RayEvaluator(spec=spec, workers=t.workers, max_batch=t.max_batch,
                                 address=t.ray_address)
    else:
        raise BackendError(f"unknown backend {t.backend!r}; choose one of {', '.join(BACKENDS)}")
    if start:
        try:
            evaluator.start()
        except BaseException:
            evaluator.close()
            raise
    return evaluator
