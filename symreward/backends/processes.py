"""Local worker processes: one population batch per task, one torch thread per worker.

A generation's jobs are split into per-worker batches (:func:`~symreward.backends.payload.
split_batches`) and sent to a :class:`concurrent.futures.ProcessPoolExecutor` started with the
``spawn`` context (no fork of a process that holds torch's thread pools). The pool lives across
generations, so the workers import torch once. If a worker dies mid-task the pool breaks; the
batches that had not come back are sent again to a fresh pool, up to ``max_retries`` times.
On Linux the workers die with the driver, even one killed with SIGKILL
(:func:`~symreward.backends.worker.die_with_parent`).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from symreward.backends.errors import BackendError
from symreward.backends.payload import EvalResult, assemble, batch_tasks, decode_results
from symreward.backends.worker import init_worker, ping, train_batch

__all__ = ["ProcessEvaluator", "shutdown_pool", "spawnable_main"]



def shutdown_pool(pool: ProcessPoolExecutor, *, terminate: bool) -> None:
    """Shut ``pool`` down; with ``terminate`` (interrupted or failed) kill its workers instead of
    waiting for batches nobody will read. The executor has no public terminate, hence
    ``_processes``."""
    if not terminate:
        pool.shutdown(wait=True, cancel_futures=True)
        return
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout=5)

@contextlib.contextmanager
def spawnable_main() -> Iterator[None]:
    """While workers are started: a ``__main__`` whose ``__file__`` is no real file (a script
    read from stdin, ``python - <<EOF``: ``'<stdin>'``) is not re-imported by spawn's workers,
    which would fail with ``FileNotFoundError`` (the workers need only symreward's own
    functions). A real script, ``python -c``, ``python -m`` and notebooks are left as they are."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if (main is None or not isinstance(path, str) or getattr(main, "__spec__", None) is not None
            or os.path.isfile(path)):
        yield
        return
    del main.__file__
    try:
        yield
    finally:
        main.__file__ = path


class ProcessEvaluator:
    """An :class:`~symreward.backends.jobs.Evaluator` over ``workers`` local processes.

    Args:
        spec: the training spec (:func:`~symreward.backends.payload.rl_spec` or
            :func:`~symreward.backends.payload.synthetic_spec`).
        workers: worker processes (>= 1).
        max_batch: most agents per batch.
        context: ``"spawn"`` or ``"forkserver"``.
        max_retries: fresh pools per ``train`` call after a worker died.
        task: the module-level function a worker runs on one batch payload (JSON text in and
            out); :func:`~symreward.backends.worker.train_batch` unless a test swaps it.
    """

    def __init__(
        self,
        *,
        spec: dict[str, Any],
        workers: int,
        max_batch: int = 64,
        context: str = "spawn",
        max_retries: int = 2,
        task: Callable[[str], str] = train_batch,
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if context not in ("spawn", "forkserver"):
            raise ValueError(f"context must be 'spawn' or 'forkserver', got {context!r}")
        self.spec = spec
        self.workers = workers
        self.max_batch = max_batch
        self.context = context
        self.max_retries = max_retries
        self.task = task
        self._pool: ProcessPoolExecutor | None = None

    def start(self) -> None:
        """Start the worker processes and wait until they are up (torch imported for real
        training); otherwise the first :meth:`train` does."""
        if self._pool is not None:
            return
        # spawn's workers are this process's children; forkserver's are the server's, which
        # itself exits with this process, so only spawn's parent can be checked by pid
        parent = os.getpid() if self.context == "spawn" else None
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers, mp_context=multiprocessing.get_context(self.context),
            initializer=init_worker, initargs=(self.spec.get("trainer") == "rl", parent),
        )
        try:
            # a spawn pool starts a process per submit while none is idle: one ping each
            with spawnable_main():
                pings = [self._pool.submit(ping) for _ in range(self.workers)]
            for fut in pings:
                fut.result()
        except BrokenProcessPool:
            self._discard(terminate=False)
            raise BackendError("local worker processes died while starting") from None

    def train(self, jobs: Sequence[Any]) -> list[EvalResult]:
        """Results in job order; see :class:`~symreward.backends.jobs.Evaluator`.

        Raises:
            BackendError: workers kept dying (more than ``max_retries`` broken pools).
        """
        batches, payloads = batch_tasks(
            self.spec, jobs, workers=self.workers, max_batch=self.max_batch
        )
        done: dict[int, list[EvalResult]] = {}
        broken = 0
        while len(done) < len(batches):
            self.start()
            assert self._pool is not None
            try:
                with spawnable_main():  # a submit may start a worker
                    futures: dict[Future[str], int] = {
                        self._pool.submit(self.task, payloads[b]): b
                        for b in range(len(batches)) if b not in done
                    }
                for fut in as_completed(futures):
                    done[futures[fut]] = decode_results(fut.result())
            except BrokenProcessPool:
                broken += 1
                self._discard(terminate=False)
                if broken > self.max_retries:
                    raise BackendError(
                        f"local worker processes died {broken} times during one generation; "
                        "the generation was not stored (continue with --resume)"
                    ) from None
            except BaseException:
                self._discard(terminate=True)
                raise
        return assemble(jobs, batches, done)

    def close(self) -> None:
        """Stop the workers (idempotent)."""
        self._discard(terminate=False)

    def __enter__(self) -> ProcessEvaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _discard(self, *, terminate: bool) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        shutdown_pool(pool, terminate=terminate)
