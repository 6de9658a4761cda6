"""The function a worker process or Ray task runs: one population batch, JSON in, JSON out.

Importing this module is cheap (no torch); the trainer is imported on the first task.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from typing import Any

from symreward.backends.payload import decode_task, encode_results

__all__ = ["train_batch", "init_worker", "die_with_parent", "ping"]


_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def die_with_parent(parent_pid: int | None) -> None:
    """Linux: have the kernel SIGKILL this process when its parent exits (``prctl(
    PR_SET_PDEATHSIG)``), so a driver killed outright leaves no orphaned workers holding memory.
    The parent may have died before the call took effect; if ``getppid()`` is no longer
    ``parent_pid`` this process exits now. Elsewhere (not Linux) nothing happens.

    The signal follows the *thread* that started the process: start workers from a thread that
    lives as long as they should (the driver's main thread does).
    """
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    args = (ctypes.c_ulong(int(signal.SIGKILL)), ctypes.c_ulong(0), ctypes.c_ulong(0),
            ctypes.c_ulong(0))
    if libc.prctl(_PR_SET_PDEATHSIG, *args) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_PDEATHSIG) failed: {os.strerror(err)}")
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)  # orphaned already: nobody will read this worker's results


def init_worker(preload_training: bool = False, parent_pid: int | None = None) -> None:
    """Set up a local worker process: killed with its parent (:func:`die_with_parent`; the
    driver passes its pid as ``parent_pid``), one torch intra-op thread (two are slower on the
    shared cores measured here; training also runs with ``num_threads=1``), Ctrl-C left to the
    driver, which stops the pool itself, and with ``preload_training`` torch and the trainer
    imported now rather than in the first task."""
    die_with_parent(parent_pid)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if preload_training:
        import torch

        import symreward.rl  # noqa: F401

        torch.set_num_threads(1)


def ping() -> int:
    """A no-op task (its process id), to wait until a worker is up."""
    return os.getpid()


def train_batch(payload: str) -> str:
    """Train one batch task (see :mod:`symreward.backends.payload`) and return its results.

    The expressions are parsed with :func:`symreward.expr.parse_expr` (a whitelist parser)
    over the variables of the task's environment (:func:`~symreward.backends.payload.task_env`);
    result ``k`` belongs to job ``k``.

    Raises:
        ValueError: a malformed task, an unknown trainer or an expression that does not parse.
    """
    from symreward.backends.payload import task_env
    from symreward.expr import parse_expr, reading_pset
    from symreward.backends.jobs import TrainJob

    spec, jobs = decode_task(payload)
    env = task_env(spec)
    # both divisions: the run's GP set decided which one its trees use
    pset = reading_pset(env=env)
    train_jobs = [TrainJob(parse_expr(prefix, pset), seed) for prefix, seed in jobs]
    trainer = spec.get("trainer")
    if trainer == "rl":
        results = _train_rl(spec, train_jobs, env)
    elif trainer == "synthetic":
        from symreward.backends.synthetic import SyntheticEvaluator

        results = SyntheticEvaluator(
            phase_steps=int(spec["phase_steps"]), n_phases=int(spec["n_phases"]),
            delay_s=float(spec.get("delay_s", 0.0)),
        ).train(train_jobs)
    else:
        raise ValueError(f"unknown trainer {trainer!r} in batch task (known: rl, synthetic)")
    return encode_results(results)


def _train_rl(spec: dict[str, Any], jobs: list[Any], env: Any) -> list[Any]:
    import torch

    from symreward.hyperparams import config_from_dict

    torch.set_num_threads(1)
    from symreward.backends.inprocess import TrainingEvaluator

    algo = spec["algo"]
    if algo not in ("ppo", "dqn"):
        raise ValueError(f"unknown algo {algo!r} in batch task")
    rl_config = config_from_dict(algo, spec["rl_config"])
    clip = spec.get("clip")
    evaluator = TrainingEvaluator(
        algo=algo, rl_config=rl_config, env_params=_params_class(env)(**spec["env"]),
        clip=None if clip is None else (float(clip[0]), float(clip[1])),
        device=str(spec.get("device", "cpu")), max_batch=max(1, len(jobs)),
        mode=str(spec.get("mode", "additive")),
    )
    return evaluator.train(jobs)


def _params_class(env: Any) -> Any:
    """The physical-parameters class of ``env`` (an EnvSpec), e.g. ``CartPoleParams``."""
    import importlib

    module, _, name = env.params_class.partition(":")
    return getattr(importlib.import_module(module), name)
