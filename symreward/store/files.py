"""The files of a store beside the database: atomic creation and SQLite's write-ahead log.

A new store is built in ``.<name>.<random>.creating`` beside it, then linked into place, so its
name never shows a half-made file; the temp files of creations that were killed are removed by
a later creation. A ``-wal`` a killed writer left is kept byte for byte by a writer that is
refused or only reads (:func:`wal_guard`).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import glob
import os
import secrets
import sqlite3
import time
from pathlib import Path

from .faults import BUSY_TIMEOUT_S

#: A creation builds the store in ``.<name>.<random>.creating`` beside it, then links it into place.
TEMP_SUFFIX = ".creating"
#: A temp file this old whose flock is free belongs to a creation that was killed.
ABANDONED_AFTER_S = 60.0
#: Side files SQLite may keep beside a database file.
SIDE_SUFFIXES = ("-wal", "-shm", "-journal")


def wal_guard(path: Path) -> sqlite3.Connection | None:
    """A read-only connection to ``path`` where a non-empty ``-wal`` lies beside it (what a
    killed writer leaves), else None. While it is open, a writer that closes is not the store's
    last connection, so SQLite does not checkpoint that log into the file on close; a
    read-only connection never does. So a writer that is refused, or only reads, leaves the
    store and its log byte for byte as they were (:meth:`Store.close`)."""
    wal = path.with_name(path.name + "-wal")
    try:
        if wal.stat().st_size == 0:
            return None
    except OSError:
        return None
    conn = None
    try:
        conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True,
                               isolation_level=None, timeout=BUSY_TIMEOUT_S)
        conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchall()
        return conn
    except (sqlite3.Error, OSError):
        if conn is not None:
            conn.close()
        return None  # the writer's own open reports what is wrong


def remove_with_side_files(path: Path) -> None:
    """Delete ``path`` and SQLite's side files beside it, those that exist."""
    for p in (path, *(path.with_name(path.name + s) for s in SIDE_SUFFIXES)):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def remove_abandoned_temps(store: Path) -> None:
    """Delete the temp files of creations of ``store`` that were killed: older than
    :data:`ABANDONED_AFTER_S` and not flocked (the OS drops a flock with its process)."""
    now = time.time()
    for tmp in store.parent.glob(f".{glob.escape(store.name)}.*{TEMP_SUFFIX}"):
        with contextlib.suppress(OSError):
            if now - tmp.stat().st_mtime < ABANDONED_AFTER_S:
                continue
            fd = os.open(tmp, os.O_RDONLY | os.O_CLOEXEC)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                remove_with_side_files(tmp)
            finally:
                os.close(fd)


def new_temp(store: Path) -> tuple[int, Path]:
    """A new, empty, flocked temp file beside ``store`` (mode 0666 less the umask, as SQLite
    would create the store itself), as ``(descriptor, path)``."""
    while True:
        tmp = store.with_name(f".{store.name}.{secrets.token_hex(6)}{TEMP_SUFFIX}")
        try:
            fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        except FileExistsError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:
            os.close(fd)
            remove_with_side_files(tmp)
            raise
        return fd, tmp


def fsync_folder(folder: Path) -> None:
    """Sync a folder, so a new name in it survives a crash."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def link_into_place(tmp: Path, store: Path) -> None:
    """Give the finished temp file the store's name without replacing a store that appeared
    meanwhile (a concurrent creator that links first wins; its store is then used)."""
    try:
        os.link(tmp, store)
    except FileExistsError:
        return
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP):
            raise
        # no hard links on this filesystem (FAT, some network mounts): a rename, which replaces
        # a store that appears between this check and the rename
        if store.exists():
            return
        os.rename(tmp, store)
    fsync_folder(store.parent)
