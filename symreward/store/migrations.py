"""Schema steps every writer applies when it opens a store, so older stores catch up.

Each step is idempotent (a no-op on a store that already has it), so a writer applies all of
them on every open; what they add is declared in :mod:`symreward.schema` (``on_open`` indexes,
``added`` columns).
"""

from __future__ import annotations

import contextlib
import sqlite3
from collections.abc import Callable, Sequence
from pathlib import Path

from symreward.schema import INDEXES, added_columns

from .faults import StoreError


def create_open_indexes(conn: sqlite3.Connection) -> None:
    """The ``on_open`` indexes of :data:`symreward.schema.INDEXES` a store lacks, e.g.
    ``runs_unique_seed`` (at most one evolve/random run per kind, group and seed: the guard
    behind :meth:`Store.create_run`'s message). A store written by an older version whose rows
    already violate a unique one (from starts that raced) keeps working without it."""
    for index in INDEXES:
        if index.on_open:
            with contextlib.suppress(sqlite3.IntegrityError):
                conn.execute(index.sql(if_not_exists=True))


#: Idempotent schema steps a writer applies on open, in order, in one transaction. Append new
#: ones; each must be a no-op on a store that already has it (``IF NOT EXISTS``, or a look at
#: ``PRAGMA table_info`` before an ``ALTER TABLE``).
MIGRATIONS: tuple[Callable[[sqlite3.Connection], None], ...] = (create_open_indexes,)

#: Nullable columns added after schema version 1 was first written: (table, column, type)
#: (:func:`symreward.schema.added_columns`). A writer adds them to an older store on open; old
#: rows keep NULL there (= not recorded).
ADDED_COLUMNS: tuple[tuple[str, str, str], ...] = tuple(
    (table, col.name, col.sql_type) for table, col in added_columns()
)


def add_missing_columns(conn: sqlite3.Connection, p: Path,
                        added: Sequence[tuple[str, str, str]] = ADDED_COLUMNS) -> None:
    """Idempotent migration: ``ALTER TABLE ... ADD COLUMN`` for each missing added column
    (``(table, column, type)``), each in its own transaction.

    Raises:
        StoreError: the store needs a column and cannot be written (says what to do).
    """
    def columns(table: str) -> set[str]:
        return {row[1] for row in conn.execute(f"PRAGMA table_info({table})")}

    for table, column, sql_type in added:
        if column in columns(table):
            continue
        try:
            conn.execute("BEGIN IMMEDIATE")
            try:  # re-check under the write lock: another writer may have just added it
                if column not in columns(table):
                    conn.execute(f"ALTER TABLE {table} ADD COLUMN {column} {sql_type}")
            except BaseException:
                conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")
        except sqlite3.OperationalError as exc:
            raise StoreError(
                f"{str(p)!r} predates column {table}.{column} and cannot be updated ({exc});"
                " make it writable and open it once with symreward (nothing in it changes)"
            ) from None
