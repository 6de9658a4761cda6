"""What crosses a process or node boundary: plain JSON text, nothing else.

A *batch task* is one population batch for one worker: the training spec (algorithm, RL
hyperparameters, env physics, shaping clip, device; outside CartPole also ``env_name``, the
environment's spec name, whose variables the worker parses with) and the jobs as ``[prefix expression, seed]``
pairs. GP trees travel as prefix strings and are parsed in the worker with
:func:`symreward.expr.parse_expr`; no Python object is pickled by this project. The worker
answers with JSON text too: one result per job, the episode record the fitness needs.

Floats survive the round trip exactly (JSON numbers are written with ``repr``), so a tree parsed
in a worker is the tree the driver holds, and a decoded result equals the trained one.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from symreward.hyperparams import config_to_dict

__all__ = [
    "PAYLOAD_VERSION",
    "EvalResult",
    "rl_spec",
    "task_env",
    "synthetic_spec",
    "encode_task",
    "decode_task",
    "encode_results",
    "decode_results",
    "split_batches",
    "batch_tasks",
    "assemble",
]

PAYLOAD_VERSION = 1


@dataclass
class EvalResult:
    """One agent's training outcome as the driver receives it from a worker.

    ``episode_end_steps`` (E,) int64 and ``episode_lengths`` (E,) int64 (unshaped) are what the
    fitness reads (a :class:`symreward.backends.jobs.CurveSource`); ``episode_returns`` (E,)
    float64 unshaped; ``shaping_mean`` / ``shaping_std`` the shaping term's statistics (None:
    not recorded).
    """

    seed: int
    total_steps: int
    episode_end_steps: np.ndarray
    episode_lengths: np.ndarray
    episode_returns: np.ndarray
    steps_to_threshold: int | None
    final_mean_length: float
    shaping_mean: float | None = None
    shaping_std: float | None = None


def rl_spec(evaluator: Any) -> dict[str, Any]:
    """The spec of real training, taken from a configured
    :class:`symreward.backends.inprocess.TrainingEvaluator` (so every backend trains alike)."""
    from symreward.envs.spec import spec_of_params

    spec = {
        "trainer": "rl",
        "algo": evaluator.algo,
        "rl_config": config_to_dict(evaluator.rl_config),
        "env": evaluator.env_params.as_dict(),
        "clip": None if evaluator.clip is None else [float(c) for c in evaluator.clip],
        "mode": getattr(evaluator, "mode", "additive"),
        "device": evaluator.device,
    }
    name = spec_of_params(evaluator.env_params).stored_name()
    if name is not None:  # the legacy default's (CartPole's) tasks name none, as they always did
        spec["env_name"] = name
    return spec


def task_env(spec: dict[str, Any]) -> Any:
    """The :class:`symreward.envs.spec.EnvSpec` a batch task's ``spec`` trains (its
    ``env_name``; absent: the legacy default, CartPole, :func:`symreward.envs.spec.
    unnamed_env_spec`).

    Raises:
        ValueError: an ``env_name`` that names no built-in environment.
    """
    from symreward.envs.spec import ENV_SPECS, unnamed_env_spec

    name = spec.get("env_name")
    if name is None:
        return unnamed_env_spec()
    if not isinstance(name, str) or name not in ENV_SPECS:
        raise ValueError(f"unknown env_name {name!r} in batch task (known: "
                         f"{', '.join(ENV_SPECS)})")
    return ENV_SPECS[name]


def synthetic_spec(*, phase_steps: int, n_phases: int, delay_s: float = 0.0) -> dict[str, Any]:
    """The spec of :class:`symreward.backends.synthetic.SyntheticEvaluator` (no training)."""
    return {"trainer": "synthetic", "phase_steps": int(phase_steps), "n_phases": int(n_phases),
            "delay_s": float(delay_s)}


def encode_task(spec: dict[str, Any], jobs: Sequence[tuple[str, int]]) -> str:
    """JSON text of one batch task; ``jobs`` are ``(prefix expression, seed)`` pairs."""
    return json.dumps({"v": PAYLOAD_VERSION, "spec": spec,
                       "jobs": [[str(p), int(s)] for p, s in jobs]})


def decode_task(text: str) -> tuple[dict[str, Any], list[tuple[str, int]]]:
    """Inverse of :func:`encode_task`; checks the shape of the data, not the expressions.

    Raises:
        ValueError: not a batch task of this version.
    """
    task = json.loads(text)
    if not isinstance(task, dict) or task.get("v") != PAYLOAD_VERSION:
        raise ValueError("not a symreward batch task of payload version 1")
    spec, jobs = task.get("spec"), task.get("jobs")
    if not isinstance(spec, dict) or not isinstance(jobs, list):
        raise ValueError("batch task needs a 'spec' object and a 'jobs' list")
    out = []
    for job in jobs:
        if (not isinstance(job, list) or len(job) != 2 or not isinstance(job[0], str)
                or isinstance(job[1], bool) or not isinstance(job[1], int)):
            raise ValueError(f"batch job must be [prefix, seed], got {job!r}")
        out.append((job[0], job[1]))
    return spec, out


def encode_results(results: Sequence[Any]) -> str:
    """JSON text of training results (anything with the :class:`EvalResult` fields; a
    ``SyntheticResult`` has no returns, which are then sent as zeros)."""
    rows = []
    for r in results:
        lengths = np.asarray(r.episode_lengths, dtype=np.int64)
        returns = getattr(r, "episode_returns", None)
        rows.append({
            "seed": int(r.seed),
            "total_steps": int(r.total_steps),
            "episode_end_steps": np.asarray(r.episode_end_steps, dtype=np.int64).tolist(),
            "episode_lengths": lengths.tolist(),
            "episode_returns": (np.zeros(lengths.shape) if returns is None
                                else np.asarray(returns, dtype=np.float64)).tolist(),
            "steps_to_threshold": getattr(r, "steps_to_threshold", None),
            "final_mean_length": float(getattr(r, "final_mean_length", 0.0)),
            "shaping_mean": _optional_float(getattr(r, "shaping_mean", None)),
            "shaping_std": _optional_float(getattr(r, "shaping_std", None)),
        })
    return json.dumps({"v": PAYLOAD_VERSION, "results": rows})


def decode_results(text: str) -> list[EvalResult]:
    """Inverse of :func:`encode_results`.

    Raises:
        ValueError: not a result list of this version.
    """
    data = json.loads(text)
    if not isinstance(data, dict) or data.get("v") != PAYLOAD_VERSION:
        raise ValueError("not a symreward batch result of payload version 1")
    return [
        EvalResult(
            seed=int(r["seed"]), total_steps=int(r["total_steps"]),
            episode_end_steps=np.asarray(r["episode_end_steps"], dtype=np.int64),
            episode_lengths=np.asarray(r["episode_lengths"], dtype=np.int64),
            episode_returns=np.asarray(r["episode_returns"], dtype=np.float64),
            steps_to_threshold=r["steps_to_threshold"],
            final_mean_length=float(r["final_mean_length"]),
            shaping_mean=_optional_float(r.get("shaping_mean")),
            shaping_std=_optional_float(r.get("shaping_std")),
        )
        for r in data["results"]
    ]


def _optional_float(value: Any) -> float | None:
    return None if value is None else float(value)


def split_batches(n_jobs: int, *, workers: int, max_batch: int) -> list[range]:
    """Contiguous population batches for ``workers`` workers: at least one per worker, none
    over ``max_batch`` agents, a multiple of ``workers`` batches where there are enough jobs,
    sizes differing by at most one (so every worker gets an even share of the generation).

    An agent's result does not depend on its batch (``symreward.rl.train_population``), so the
    split changes speed only.
    """
    if n_jobs <= 0:
        return []
    workers, max_batch = max(1, workers), max(1, max_batch)
    per_worker = -(-(-(-n_jobs // max_batch)) // workers)  # ceil(ceil(n / max_batch) / workers)
    n_batches = min(n_jobs, per_worker * workers)
    base, extra = divmod(n_jobs, n_batches)
    out, start = [], 0
    for b in range(n_batches):
        size = base + (1 if b < extra else 0)
        out.append(range(start, start + size))
        start += size
    return out


def batch_tasks(
    spec: dict[str, Any], jobs: Sequence[Any], *, workers: int, max_batch: int
) -> tuple[list[range], list[str]]:
    """Split ``jobs`` (:class:`symreward.backends.jobs.TrainJob`) with
    :func:`split_batches` and encode one task per batch (trees as prefix strings)."""
    from symreward.expr import to_prefix

    batches = split_batches(len(jobs), workers=workers, max_batch=max_batch)
    payloads = [
        encode_task(spec, [(to_prefix(jobs[i].tree), int(jobs[i].seed)) for i in batch])
        for batch in batches
    ]
    return batches, payloads


def assemble(
    jobs: Sequence[Any], batches: Sequence[range], done: dict[int, list[EvalResult]]
) -> list[EvalResult]:
    """Results in job order from ``done[b]`` (batch ``b``'s results); every batch exactly once,
    one result per job, each carrying its job's seed.

    Raises:
        RuntimeError: a batch is missing or a worker answered for other jobs.
    """
    out: list[EvalResult] = []
    for b, batch in enumerate(batches):
        if b not in done:
            raise RuntimeError(f"batch {b} has no result")
        results = done[b]
        if len(results) != len(batch):
            raise RuntimeError(f"batch {b}: {len(results)} results for {len(batch)} jobs")
        for i, res in zip(batch, results):
            if res.seed != int(jobs[i].seed):
                raise RuntimeError(f"batch {b}: result for seed {res.seed}, job seed {jobs[i].seed}")
            out.append(res)
    return out
