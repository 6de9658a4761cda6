"""Opening a store to write it: creating it atomically, checking it, and bringing an older one
up to the schema (:mod:`symreward.store.migrations`) before any work."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Self

from symreward.schema import APP, SCHEMA_VERSION, create_statements

from . import migrations
from .connection import StoreBase
from .faults import StoreError, refuse_foreign, reported, translated, unwritable
from .files import (link_into_place, new_temp, remove_abandoned_temps, remove_with_side_files,
                    wal_guard)
from .records import now, run_config


class Opening(StoreBase):
    """How a :class:`Store` is opened to write (:meth:`open`) and checked first."""

    #: see :data:`symreward.store.migrations.ADDED_COLUMNS`
    _ADDED_COLUMNS = migrations.ADDED_COLUMNS

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, create: bool = False) -> Self:
        """Open a store to write it (``create=True``: making it first where it is missing).

        Before anything else is written, the store is checked: a foreign file, another schema
        version, a corrupt file (``PRAGMA quick_check``) and a store that cannot be written
        (a write that is rolled back) are refused. A file an interrupted creation left without
        tables (0 bytes, or an SQLite header only) is initialised; the
        :data:`~symreward.store.migrations.MIGRATIONS` and :attr:`_ADDED_COLUMNS` are applied.

        Raises:
            StoreError: one line naming the problem (missing, not ours, read-only, disk full,
                corrupt, another schema version).
        """
        p = Path(path)
        if not p.exists():
            if not create:
                raise StoreError(f"no store at {str(p)!r}")
            cls._create(p)
        refuse_foreign(p)
        guard = wal_guard(p)
        try:
            with reported(p):
                conn = cls._connect(p)
        except BaseException:
            if guard is not None:
                guard.close()
            raise
        store = cls(conn, p)
        store._guard = guard
        try:
            store._prepare_for_writing()
        except BaseException:
            store.close()
            raise
        store._changes_at_open = conn.total_changes
        return store

    @staticmethod
    def check_can_create(path: str | os.PathLike[str]) -> None:
        """Refuse now, before any work, a store that ``open(path, create=True)`` could not make.

        Raises:
            StoreError: its folder is missing or cannot be written.
        """
        p = Path(path)
        if not p.parent.is_dir():
            raise StoreError(f"cannot create {str(p)!r}: directory {str(p.parent)!r} does not exist")
        reason = unwritable(p)
        if reason:
            raise StoreError(f"cannot create {str(p)!r}: {reason} (read-only)")

    def _prepare_for_writing(self) -> None:
        """The checks and schema steps of :meth:`open`, in that order: nothing is written (not
        even the journal mode) before the file is known to be ours and its runs' configs to be
        JSON objects (:meth:`check_run_configs`)."""
        with reported(self.path):
            unfinished = self._classify()
            if not unfinished:
                self.check_run_configs()
            self._conn.execute("PRAGMA journal_mode = WAL")
            self._conn.execute("PRAGMA synchronous = NORMAL")
            self._conn.execute("PRAGMA foreign_keys = ON")
            if unfinished:
                self._initialise()
            else:
                self._check_integrity()
            self._migrate()
            self._probe_write()

    @translated
    def check_run_configs(self) -> None:
        """Check that every run's ``config_json`` is a JSON object, as :meth:`Store.runs` reads
        it (every writer does this on open, before it writes anything).

        Raises:
            StoreError: the first run (in run_id order) whose config_json is not one.
        """
        for run_id, text in self._conn.execute("SELECT run_id, config_json FROM runs"
                                               " ORDER BY run_id"):
            run_config(self.path, run_id, text)

    def _initialise(self) -> None:
        """Create the schema (:func:`symreward.schema.create_statements`) in a file without
        tables, in one transaction; a no-op where another writer got there first."""
        with self._tx() as c:
            if c.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()[0] == 0:
                for statement in create_statements():
                    c.execute(statement)
                c.executemany(
                    "INSERT INTO meta(key, value) VALUES (?, ?)",
                    [("app", APP), ("schema_version", SCHEMA_VERSION), ("created_at", now())],
                )
        self._check_meta(self._conn, self.path)

    def _migrate(self) -> None:
        """Apply :data:`~symreward.store.migrations.MIGRATIONS` (one transaction) and
        :attr:`_ADDED_COLUMNS`."""
        with self._tx() as c:
            for step in migrations.MIGRATIONS:
                step(c)
        migrations.add_missing_columns(self._conn, self.path, self._ADDED_COLUMNS)

    def _check_integrity(self) -> None:
        problems = [row[0] for row in self._conn.execute("PRAGMA quick_check(3)")]
        if problems != ["ok"]:
            raise StoreError(f"{str(self.path)!r}: store is corrupt (sqlite quick_check: "
                             f"{'; '.join(problems)}); restore it from a copy")

    def _probe_write(self) -> None:
        """Fail now, before any work, where the store cannot be written: a write rolled back."""
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            self._conn.execute("UPDATE meta SET value = value WHERE key = 'app'")
        finally:
            if self._conn.in_transaction:
                self._conn.execute("ROLLBACK")

    @classmethod
    def _create(cls, p: Path) -> None:
        """Build a new store in a temp file beside ``p``, sync it and link it into place, so the
        name ``p`` never shows a half-made store (a kill leaves at most a hidden temp file,
        removed by a later creation)."""
        if p.parent and not p.parent.is_dir():
            raise StoreError(f"directory {str(p.parent)!r} does not exist")
        with reported(p):
            remove_abandoned_temps(p)
            fd, tmp = new_temp(p)
            try:
                conn = cls._connect(tmp)
                try:
                    # a private file until it is linked: nothing to recover, one sync below
                    conn.execute("PRAGMA journal_mode = OFF")
                    conn.execute("PRAGMA synchronous = OFF")
                    fresh = cls(conn, tmp)
                    fresh._initialise()
                    fresh._migrate()
                    conn.execute("PRAGMA journal_mode = WAL")  # kept in the file's header
                finally:
                    conn.close()
                os.fsync(fd)
                link_into_place(tmp, p)
            finally:
                os.close(fd)
                remove_with_side_files(tmp)
