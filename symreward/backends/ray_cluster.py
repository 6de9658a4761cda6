"""Ray: each Ray task trains one population batch; the driver collects them with ``ray.wait``.

The driver (the ``evolve`` process) is the only one that touches the store: tasks take JSON text
(spec + prefix expressions + seeds) and give JSON text back, and :func:`symreward.search.
run_study` commits each generation once all of its batches are in. A task whose worker dies is
re-run by Ray (``max_retries``); the driver fills one slot per batch, so an evaluation is never
lost or counted twice, and a generation interrupted for good is simply trained again on
``--resume``.

Workers import ``symreward`` themselves: on a cluster, install the same version on every node.
``ray`` is an optional dependency (``pip install 'symreward[ray]'``, which includes
``ray[client]`` for ``ray://`` addresses). Before joining a cluster at ``host:port`` or
``ray://host:port`` the driver checks that something answers there, so an unreachable address
fails with "no Ray cluster at ADDRESS" rather than Ray's message about token authentication.
"""

from __future__ import annotations

import importlib.util
import os
import socket
import urllib.parse
from collections.abc import Callable, Sequence
from typing import Any

from symreward.backends.errors import BackendError
from symreward.backends.payload import EvalResult, assemble, batch_tasks, decode_results
from symreward.backends.worker import train_batch

__all__ = ["RayEvaluator", "import_ray", "check_address"]

_CONNECT_TIMEOUT_S = 5.0
_CLIENT_PREFIX = "ray://"


def import_ray() -> Any:
    """The ``ray`` module.

    Raises:
        BackendError: ray is not installed.
    """
    try:
        import ray
    except ImportError:
        raise BackendError(
            "backend 'ray' needs the ray package: pip install 'symreward[ray]' (or 'ray>=2.9')"
        ) from None
    return ray


def _endpoint(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of ``host:port`` or ``ray://host:port``; None for ``auto`` and the like."""
    parts = urllib.parse.urlsplit("//" + address.removeprefix(_CLIENT_PREFIX))
    try:
        port = parts.port
    except ValueError:  # not a number or out of range: left to ray.init to reject
        return None
    if not parts.hostname or port is None:
        return None
    return parts.hostname, port


def check_address(address: str) -> None:
    """Refuse a cluster address that cannot work before Ray is asked: a ``ray://`` address
    without Ray Client's dependencies, or a ``host:port`` where nothing accepts a connection.

    Raises:
        BackendError: naming the address and what to do.
    """
    if address.startswith(_CLIENT_PREFIX) and importlib.util.find_spec("grpc") is None:
        raise BackendError(
            f"the Ray address {address!r} uses Ray Client, which needs ray[client]: "
            "pip install 'symreward[ray]' (it includes ray[client]) or pip install 'ray[client]'"
        )
    endpoint = _endpoint(address)
    if endpoint is None:
        return
    try:
        with socket.create_connection(endpoint, timeout=_CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise BackendError(
            f"no Ray cluster at {address!r}: nothing answers on {endpoint[0]}:{endpoint[1]} "
            f"({exc.strerror or exc}); start one with 'ray start --head', or fix the address "
            "(--ray-address, training.ray_address or $RAY_ADDRESS)"
        ) from None


class RayEvaluator:
    """An :class:`~symreward.backends.jobs.Evaluator` that runs batches as Ray tasks.

    Args:
        spec: the training spec (see :mod:`symreward.backends.payload`).
        workers: batches per generation to spread over the cluster (0: the cluster's CPUs).
        max_batch: most agents per batch.
        address: cluster to join (``ray.init(address=...)``); ``""`` joins ``$RAY_ADDRESS`` if
            set, else starts a local Ray with ``workers`` CPUs (all CPUs for 0). Ignored when Ray
            is already initialised in this process.
        max_retries: Ray re-runs a task this often when its worker process dies.
        task: the module-level function a task runs on one payload (JSON text in and out).
    """

    def __init__(
        self,
        *,
        spec: dict[str, Any],
        workers: int = 0,
        max_batch: int = 64,
        address: str = "",
        max_retries: int = 3,
        task: Callable[[str], str] = train_batch,
    ) -> None:
        if workers < 0:
            raise ValueError(f"workers must be >= 0, got {workers}")
        self.spec = spec
        self.workers = workers
        self.max_batch = max_batch
        self.address = address
        self.max_retries = max_retries
        self.task = task
        self._remote: Any = None
        self._owns_ray = False

    def start(self) -> None:
        """Connect to (or start) Ray now; otherwise the first :meth:`train` does.

        Raises:
            BackendError: ray is missing or the cluster cannot be reached.
        """
        if self._remote is not None:
            return
        ray = import_ray()
        if not ray.is_initialized():
            joining = bool(self.address or os.environ.get("RAY_ADDRESS"))
            kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": "warning"}
            if joining:
                check_address(self.address or os.environ["RAY_ADDRESS"])
            elif self.workers:
                kwargs["num_cpus"] = self.workers
            try:
                ray.init(address=self.address or None, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = self.address or os.environ.get("RAY_ADDRESS") or "a local Ray"
                raise BackendError(f"cannot start or reach Ray at {where!r}: {exc}") from None
            self._owns_ray = True
        self._remote = ray.remote(num_cpus=1, max_retries=self.max_retries)(self.task)

    def batch_count(self) -> int:
        """Batches a generation is split into at least: ``workers``, or the cluster's CPUs."""
        if self.workers:
            return self.workers
        ray = import_ray()
        return max(1, int(ray.cluster_resources().get("CPU", 1)))

    def train(self, jobs: Sequence[Any]) -> list[EvalResult]:
        """Results in job order; see :class:`~symreward.backends.jobs.Evaluator`.

        Raises:
            BackendError: a task's worker died more than ``max_retries`` times.
        """
        self.start()
        ray = import_ray()
        batches, payloads = batch_tasks(
            self.spec, jobs, workers=self.batch_count(), max_batch=self.max_batch
        )
        refs = {self._remote.remote(p): b for b, p in enumerate(payloads)}
        pending = list(refs)
        done: dict[int, list[EvalResult]] = {}
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    b = refs[ref]
                    if b in done:  # cannot happen with Ray's semantics; never store twice
                        raise RuntimeError(f"batch {b} came back twice")
                    done[b] = decode_results(ray.get(ref))
        except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                ray.exceptions.OutOfMemoryError, ray.exceptions.ObjectLostError) as exc:
            self._cancel(pending)
            raise BackendError(
                f"Ray lost the worker of one batch {self.max_retries + 1} times "
                f"({type(exc).__name__}); the generation was not stored (continue with --resume)"
            ) from None
        except BaseException:
            self._cancel(pending)
            raise
        return assemble(jobs, batches, done)

    def close(self) -> None:
        """Shut Ray down if this evaluator started it (idempotent)."""
        if self._owns_ray:
            import_ray().shutdown()
            self._owns_ray = False
        self._remote = None

    def __enter__(self) -> RayEvaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def _cancel(refs: Sequence[Any]) -> None:
        ray = import_ray()
        for ref in refs:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # already finished or gone: nothing to stop
                pass
