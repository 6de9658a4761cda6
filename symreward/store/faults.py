"""Faults of a store file, each reported as one line: :class:`StoreError` and what makes it.

A writer finds the faults (read-only, disk full, corrupt, busy) when it opens the store, before
any work; a fault during a write surfaces as the same one-line error, and the transaction it
interrupted is rolled back.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import os
import sqlite3
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

__all__ = ["StoreError", "is_foreign"]

_MAGIC = b"SQLite format 3\x00"
#: How long a write waits for another writer's transaction before it reports the store locked.
BUSY_TIMEOUT_S = 60.0


class StoreError(Exception):
    """The file is not a usable symreward store, or a request does not fit its content."""


def is_sqlite(path: Path) -> bool:
    """Whether the file starts with SQLite's header (a damaged store, not a foreign file)."""
    try:
        with path.open("rb") as fh:
            return fh.read(len(_MAGIC)) == _MAGIC
    except OSError:
        return False


def is_foreign(path: Path) -> bool:
    """Whether ``path`` is a non-empty file that does not start with SQLite's header: SQLite
    itself takes a file shorter than its header for an empty database, so a writer would build a
    new store over it and a reader would see an empty one. (An empty file is what an
    interrupted creation left.) A file that cannot be read is not called foreign: SQLite
    reports that fault."""
    try:
        with path.open("rb") as fh:
            head = fh.read(len(_MAGIC))
    except OSError:
        return False
    return bool(head) and head != _MAGIC


def refuse_foreign(path: Path) -> None:
    """Raise :class:`StoreError` for a file that :func:`is_foreign` calls foreign (a writer
    would replace it); an empty one is finished as an interrupted creation."""
    if is_foreign(path):
        raise StoreError(f"{str(path)!r} is not a symreward store (not an SQLite file)")


def unwritable(path: Path) -> str | None:
    """Why the store file ``path`` (or its folder, where SQLite keeps its WAL files) cannot be
    written, or None. ``os.access`` also answers for root, read-only mounts and ``chattr +i``."""
    if path.exists() and not os.access(path, os.W_OK):
        return "the file cannot be written"
    if not os.access(path.parent, os.W_OK):
        return f"its folder {str(path.parent)!r} cannot be written"
    return None


def is_fault(exc: BaseException) -> bool:
    """A failure of the file or the disk (reported to the user), not of the caller's SQL."""
    return isinstance(exc, (sqlite3.OperationalError, OSError)) or type(exc) is sqlite3.DatabaseError


def problem(exc: BaseException, path: Path) -> StoreError:
    """The one-line :class:`StoreError` for a failed SQLite or file operation on ``path``."""
    where = repr(str(path))
    if isinstance(exc, OSError):
        name = {errno.EROFS: "SQLITE_READONLY", errno.EACCES: "SQLITE_READONLY",
                errno.EPERM: "SQLITE_READONLY", errno.ENOSPC: "SQLITE_FULL",
                errno.EDQUOT: "SQLITE_FULL"}.get(exc.errno or 0, "")
        detail = f"{exc.strerror or exc}"
    else:
        name = getattr(exc, "sqlite_errorname", "") or ""
        detail = f"sqlite: {exc}"
    reason = unwritable(path)
    if name.startswith("SQLITE_READONLY") or (name.startswith("SQLITE_CANTOPEN") and reason):
        return StoreError(f"{where}: store is read-only ({reason or 'opened read-only'}; "
                          f"{detail}); copy it somewhere writable or choose another --db")
    if name.startswith("SQLITE_FULL"):
        return StoreError(f"disk full while writing {where} ({detail}); what was committed is "
                          "intact: free some space and run the command again")
    if name.startswith(("SQLITE_CORRUPT", "SQLITE_NOTADB")):
        if not is_sqlite(path):
            return StoreError(f"{where} is not a symreward store (not an SQLite file)")
        return StoreError(f"{where}: store is corrupt ({detail}); restore it from a copy")
    if name.startswith(("SQLITE_BUSY", "SQLITE_LOCKED")):
        return StoreError(f"{where}: store is locked by another process for over "
                          f"{BUSY_TIMEOUT_S:.0f} s ({detail})")
    if name.startswith("SQLITE_IOERR"):
        return StoreError(f"{where}: I/O error on the store ({detail})")
    return StoreError(f"{where}: {detail}")


@contextlib.contextmanager
def reported(path: Path) -> Iterator[None]:
    """Turn faults of the store file at ``path`` into one-line :class:`StoreError` s."""
    try:
        yield
    except (sqlite3.DatabaseError, OSError) as exc:
        if not is_fault(exc):
            raise
        raise problem(exc, path) from None


_F = TypeVar("_F", bound=Callable[..., Any])


def translated(method: _F) -> _F:
    """A store method (of an object with a ``path``) whose file faults are reported by
    :func:`problem`."""

    @functools.wraps(method)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
        with reported(self.path):
            return method(self, *args, **kwargs)

    return wrapper  # type: ignore[return-value]
