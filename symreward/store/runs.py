"""The runs of a store: creating, listing, locking and finishing them, and their checkpoints."""

from __future__ import annotations

import errno
import fcntl
import json
import os
import sqlite3
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from symreward.provenance import git_sha, package_versions

from .connection import StoreBase
from .faults import StoreError, refuse_foreign, reported, translated
from .records import RunInfo, now, run_config


class Runs(StoreBase):
    """The ``runs`` and ``checkpoints`` tables of a :class:`Store`."""

    @classmethod
    def inspect(cls, path: str | os.PathLike[str]) -> list[RunInfo]:
        """The runs of an existing store, read through a read-only connection (so read-only
        files, folders and media work); none for a file an interrupted creation left empty.

        Raises:
            StoreError: as :meth:`Store.open`.
        """
        p = Path(path)
        if not p.exists():
            raise StoreError(f"no store at {str(p)!r}")
        refuse_foreign(p)
        with reported(p):
            store = cls(cls._connect_read_only(p), p)
        try:
            with reported(p):
                if store._classify():
                    return []
            return store.runs()
        finally:
            store.close()

    @translated
    def create_run(
        self,
        *,
        kind: str,
        group_label: str,
        algo: str,
        env: str,
        seed: int,
        config: Mapping[str, Any],
        eval_fingerprint: str | None = None,
        status: str = "running",
    ) -> int:
        """Insert a run with this machine's versions and git SHA; returns its ``run_id``.

        Raises:
            StoreError: an evolve or random run of this group and seed exists already.
        """
        if kind not in ("evolve", "random", "train"):
            raise ValueError(f"unknown run kind {kind!r}")
        with self._tx() as c:
            try:
                cur = c.execute(
                    "INSERT INTO runs(kind, group_label, algo, env, seed, config_json, versions_json,"
                    " git_sha, status, created_at, eval_fingerprint) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                    (
                        kind, group_label, algo, env, int(seed), json.dumps(config, sort_keys=True),
                        json.dumps(package_versions(), sort_keys=True), git_sha(), status, now(),
                        eval_fingerprint,
                    ),
                )
            except sqlite3.IntegrityError:
                raise StoreError(
                    f"{str(self.path)!r} already holds a {kind} run of group {group_label!r} with "
                    f"seed {seed}"
                ) from None
            return int(cur.lastrowid)

    @translated
    def runs(self, *, kind: str | None = None, group_label: str | None = None) -> list[RunInfo]:
        """Runs in ``run_id`` order, optionally of one kind and group.

        Raises:
            StoreError: a ``config_json`` that is not a JSON object.
        """
        sql = ("SELECT run_id, kind, group_label, algo, env, seed, config_json, status,"
               " eval_fingerprint FROM runs WHERE 1=1")
        args: list[Any] = []
        if kind is not None:
            sql += " AND kind = ?"
            args.append(kind)
        if group_label is not None:
            sql += " AND group_label = ?"
            args.append(group_label)
        rows = self._conn.execute(sql + " ORDER BY run_id", args).fetchall()
        return [
            RunInfo(r[0], r[1], r[2], r[3], r[4], r[5], run_config(self.path, r[0], r[6]), r[7],
                    r[8])
            for r in rows
        ]

    @translated
    def generation_count(self, run_id: int) -> int:
        """How many generations of the run are committed (0: it has done no work yet)."""
        row = self._conn.execute(
            "SELECT COUNT(*) FROM generations WHERE run_id = ?", (run_id,)
        ).fetchone()
        return int(row[0])

    @translated
    def discard_runs(self, run_ids: Sequence[int]) -> None:
        """Delete those of the runs that hold nothing (no generation, evaluation or training):
        what a start that was killed or failed before its first commit left behind."""
        with self._tx() as c:
            for run_id in run_ids:
                c.execute(
                    "DELETE FROM runs WHERE run_id = ?"
                    " AND NOT EXISTS (SELECT 1 FROM generations WHERE run_id = ?)"
                    " AND NOT EXISTS (SELECT 1 FROM evaluations WHERE run_id = ?)"
                    " AND NOT EXISTS (SELECT 1 FROM trainings WHERE run_id = ?)",
                    (run_id,) * 4,
                )

    def lock_runs(self, run_ids: Sequence[int]) -> int | None:
        """Take this process's lock on each run until :meth:`close`; returns the first run that
        another process holds (its lock stays), or None.

        The locks are ``fcntl`` record locks on byte ``run_id`` of ``<store>.lock``: the OS drops
        them when the process ends, however it ends, so a killed run never leaves a stale lock.
        They belong to the process (POSIX), so they keep other processes out, not other
        :class:`Store` objects of the same process.

        Raises:
            StoreError: the lock file cannot be created (e.g. a read-only folder).
        """
        with reported(self.path):
            if self._lock_fd is None:
                self._lock_fd = os.open(f"{self.path}.lock",
                                        os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
            for run_id in run_ids:
                try:
                    fcntl.lockf(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB, 1, int(run_id))
                except OSError as exc:
                    if exc.errno not in (errno.EACCES, errno.EAGAIN):
                        raise
                    return int(run_id)
        return None

    @translated
    def mark_failed(self, run_ids: Sequence[int]) -> None:
        """Status ``failed`` for those of the runs that are not ``finished``."""
        with self._tx() as c:
            c.executemany(
                "UPDATE runs SET status = 'failed' WHERE run_id = ? AND status != 'finished'",
                [(int(i),) for i in run_ids],
            )

    @translated
    def set_status(self, run_id: int, status: str) -> None:
        """``running`` | ``finished`` | ``failed``; ``finished`` also stamps ``finished_at``."""
        if status not in ("running", "finished", "failed"):
            raise ValueError(f"unknown status {status!r}")
        with self._tx() as c:
            c.execute(
                "UPDATE runs SET status = ?, finished_at = ? WHERE run_id = ?",
                (status, now() if status == "finished" else None, run_id),
            )

    @translated
    def load_checkpoint(self, run_id: int) -> tuple[int, dict[str, Any]] | None:
        """``(generation, state)`` of the run's last checkpoint, or None."""
        row = self._conn.execute(
            "SELECT generation, state_json FROM checkpoints WHERE run_id = ?", (run_id,)
        ).fetchone()
        return None if row is None else (int(row[0]), json.loads(row[1]))
