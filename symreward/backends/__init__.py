"""Where a generation's candidates train: one config key, ``training.backend``.

Every backend is an :class:`~symreward.backends.jobs.Evaluator`: the search hands it the
generation's jobs (trees and seeds) and gets one result per job back, in order.

* ``inprocess``: :class:`~symreward.backends.inprocess.TrainingEvaluator`, batches of
  ``training.max_batch`` agents in this process.
* ``processes``: :class:`~symreward.backends.processes.ProcessEvaluator`, ``training.workers``
  local processes (0: one per usable CPU), one torch thread and one population batch each.
* ``ray``: :class:`~symreward.backends.ray_cluster.RayEvaluator`, one Ray task per batch, on a
  local Ray or the cluster at ``training.ray_address``.

When no layer of the config names a backend, ``evolve`` and ``random-search`` use the whole
machine: :func:`auto_backend` picks ``processes`` with one worker per usable CPU where at least
two usable CPUs are idle (:func:`idle_cpus`), else ``inprocess`` (worker processes on cores that
other jobs hold ran slower than one process).

An agent's result depends only on its own spec and seed, never on the batch it trains in, so
the backend, the worker count and the batch size change speed only: the store gets the same
evaluations (``symreward.config.EXECUTION_KEYS`` lets ``--resume`` switch them). Trees cross
process boundaries as prefix strings (:mod:`symreward.backends.payload`).

What a run asks of the machine (device, local workers, memory) is checked before anything is
written or started: :mod:`symreward.backends.resources`.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from symreward.backends.errors import BackendError

__all__ = ["BACKENDS", "BackendError", "auto_backend", "experiment_overrides", "idle_cpus",
           "load_run_config", "make_evaluator", "usable_cpus"]

BACKENDS: tuple[str, ...] = ("inprocess", "processes", "ray")


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def auto_backend(*, option: str | None, config_path: str | Path | None,
                 overrides: Sequence[str]) -> str | None:
    """The backend to use when the user named none, or None when they did (``option``: the
    ``--backend`` value, ``config_path``: the ``--config`` TOML file, ``overrides``: ``--set``
    items). At least two idle usable CPUs: ``processes`` (``training.workers`` = 0 then starts
    one worker per usable CPU); otherwise ``inprocess``. Call it after the config loaded, so
    the file is valid."""
    if option is not None or _names_backend(config_path, overrides):
        return None
    return "processes" if idle_cpus() >= 2 else "inprocess"


def experiment_overrides(overrides: Sequence[str]) -> tuple[tuple[str, ...], str | None]:
    """``experiment run``'s ``--set`` items with the automatic backend of :func:`auto_backend`,
    and the line to print about it (None when a ``--set`` item names the backend).

    Where ``processes`` is chosen, ``training.backend=processes`` is appended, so every search
    and V's final trainings use one worker per usable CPU. Where ``inprocess`` is chosen nothing
    is appended: an experiment whose definition names its backend (V.toml: ``processes``) keeps
    it, the others train in this process as before. The backend changes speed only
    (``symreward.config.EXECUTION_KEYS``), so stores resume and compare equal either way."""
    items = tuple(overrides)
    auto = auto_backend(option=None, config_path=None, overrides=items)
    if auto is None:
        return items, None
    cpus = usable_cpus()
    if auto == "processes":
        named = any(item.split("=", 1)[0].strip() == "training.workers" for item in items)
        workers = ("the workers training.workers names" if named
                   else f"{cpus} workers, one per usable CPU")
        return (items + ("training.backend=processes",),
                f"backend: processes, {workers} (--set training.backend=inprocess trains in "
                "this process)")
    return items, (f"backend: inprocess ({cpus} usable CPU{'s' if cpus != 1 else ''}, fewer "
                   "than 2 of them idle; an experiment whose definition names a backend keeps "
                   "it; --set training.backend=processes starts one worker per CPU anyway)")


def idle_cpus() -> int:
    """Usable CPUs that other jobs are not keeping busy: :func:`usable_cpus` minus the 1-minute
    load average, rounded, at least 1 (the load average counts the whole system's runnable
    jobs, so this errs towards fewer)."""
    try:
        load = os.getloadavg()[0]
    except OSError:  # not available on this system
        load = 0.0
    return max(1, usable_cpus() - round(load))


def load_run_config(*, path: str | Path | None, overrides: Sequence[str],
                    options: dict[str, Any], quick: bool,
                    preset: str | None = None) -> tuple[Any, bool]:
    """:func:`symreward.config.load_config` (``preset``: its preset), with ``training.backend`` from :func:`auto_backend`
    where no layer names one (``options["training.backend"]`` is the ``--backend`` value).
    Returns the config and whether its backend was chosen automatically.

    Raises:
        symreward.config.ConfigError: as ``load_config``.
    """
    from symreward.config import load_config

    cfg = load_config(path=path, overrides=overrides, options=options, quick=quick,
                      preset=preset)
    auto = auto_backend(option=options.get("training.backend"), config_path=path,
                        overrides=overrides)
    if auto is None:
        return cfg, False
    if auto != cfg.training.backend:
        cfg = load_config(path=path, overrides=overrides,
                          options={**options, "training.backend": auto}, quick=quick,
                          preset=preset)
    return cfg, True


def _names_backend(config_path: str | Path | None, overrides: Sequence[str]) -> bool:
    """Whether ``--set`` items or the TOML file set ``training.backend``."""
    if any(item.split("=", 1)[0].strip() == "training.backend" for item in overrides):
        return True
    if config_path is None:
        return False
    with open(config_path, "rb") as fh:
        training = tomllib.load(fh).get("training", {})
    return isinstance(training, dict) and "backend" in training


def make_evaluator(cfg: Any, *, start: bool = True) -> Any:
    """The evaluator ``cfg.training.backend`` names, configured from ``cfg`` (a
    :class:`symreward.config.RunConfig`). With ``start``, worker processes are started or Ray is
    joined now, so a bad address fails before anything is stored. Call ``close()`` on the
    result when done (every :class:`~symreward.backends.jobs.Evaluator` has one).

    Raises:
        BackendError: unknown backend, ray missing, or Ray unreachable.
        ValueError: the training hyperparameters are invalid.
    """
    from symreward.backends.inprocess import TrainingEvaluator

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
