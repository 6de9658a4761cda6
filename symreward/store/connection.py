"""The base of :class:`symreward.store.Store`: one connection to a store file, its
transactions, and the check that the file is a store of ours."""

from __future__ import annotations

import contextlib
import os
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Self

from symreward.schema import APP, SCHEMA_VERSION

from .faults import BUSY_TIMEOUT_S, StoreError, reported, unwritable


class StoreBase:
    """A connection to one store file (``path``); the parts of :class:`Store` build on it."""

    def __init__(self, conn: sqlite3.Connection, path: Path) -> None:
        self._conn = conn
        self.path = path
        self._lock_fd: int | None = None
        #: see :func:`symreward.store.files.wal_guard`; closed after ``_conn`` unless this Store
        #: wrote something
        self._guard: sqlite3.Connection | None = None
        self._changes_at_open: int | None = None

    # -- connecting ---------------------------------------------------------------------------

    @staticmethod
    def _connect(path: Path) -> sqlite3.Connection:
        conn = sqlite3.connect(str(path), isolation_level=None, timeout=BUSY_TIMEOUT_S)
        conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
        return conn

    @staticmethod
    def _connect_read_only(path: Path) -> sqlite3.Connection:
        """A connection that cannot write: ``mode=ro``, or ``immutable=1`` where SQLite cannot
        create the WAL index beside a WAL store (read-only media; a ``-wal`` file is then
        ignored, so archive a store closed cleanly)."""
        uri = path.resolve().as_uri()
        conn = sqlite3.connect(f"{uri}?mode=ro", uri=True, isolation_level=None,
                               timeout=BUSY_TIMEOUT_S)
        try:
            conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
            return conn
        except sqlite3.OperationalError as exc:
            conn.close()
            cannot_open = (getattr(exc, "sqlite_errorname", "") or "").startswith("SQLITE_CANTOPEN")
            if not (cannot_open and unwritable(path)):
                raise
        return sqlite3.connect(f"{uri}?immutable=1", uri=True, isolation_level=None)

    # -- is it ours ---------------------------------------------------------------------------

    def _classify(self) -> bool:
        """True for a store an interrupted creation left without tables; otherwise checks that
        it is ours (:meth:`_check_meta`)."""
        tables = self._conn.execute(
            "SELECT COUNT(*), COALESCE(SUM(name = 'meta'), 0) FROM sqlite_master WHERE type = 'table'"
        ).fetchone()
        if tables[0] == 0:
            return True
        if not tables[1]:
            raise StoreError(f"{str(self.path)!r} is not a symreward store (it has no meta table)")
        self._check_meta(self._conn, self.path)
        return False

    @staticmethod
    def _check_meta(conn: sqlite3.Connection, p: Path) -> None:
        """Refuse a store whose ``meta`` is not ours (app) or of another schema version."""
        try:
            rows = dict(conn.execute("SELECT key, value FROM meta").fetchall())
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{str(p)!r} is not a symreward store ({exc})") from None
        if rows.get("app") != APP:
            raise StoreError(f"{str(p)!r} is not a symreward store (meta.app = {rows.get('app')!r})")
        if rows.get("schema_version") != SCHEMA_VERSION:
            raise StoreError(
                f"{str(p)!r} has schema version {rows.get('schema_version')!r}; "
                f"this symreward reads version {SCHEMA_VERSION}"
            )

    # -- closing ------------------------------------------------------------------------------

    def close(self) -> None:
        """Close the connection and drop this process's run locks (:meth:`Store.lock_runs`). A
        store that wrote nothing since :meth:`Store.open` leaves a write-ahead log it found as
        it was (:func:`symreward.store.files.wal_guard`); one that wrote is checkpointed by
        SQLite as usual."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None
        guard, self._guard = self._guard, None
        try:
            wrote = (self._changes_at_open is not None
                     and self._conn.total_changes != self._changes_at_open)
        except sqlite3.ProgrammingError:  # closed already
            wrote = False
        if guard is not None and wrote:
            guard.close()
            guard = None
        try:
            self._conn.close()
        finally:
            if guard is not None:
                guard.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- transactions -------------------------------------------------------------------------

    @contextlib.contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        """One ``BEGIN IMMEDIATE`` transaction; inside another one, part of it."""
        if self._conn.in_transaction:
            yield self._conn
            return
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            yield self._conn
            self._conn.execute("COMMIT")
        except BaseException:
            if self._conn.in_transaction:  # SQLite rolls back by itself on e.g. a full disk
                with contextlib.suppress(sqlite3.Error):
                    self._conn.execute("ROLLBACK")
            raise

    @contextlib.contextmanager
    def transaction(self) -> Iterator[None]:
        """Several store calls as one write transaction (they join it): a check of the store and
        the writes it allows, with no other writer in between."""
        with reported(self.path), self._tx():
            yield
