"""The SQLite store: one file per study holding every run, evaluation, generation and checkpoint.

The schema (``_SCHEMA`` below) is the contract with the analysis layer, which checks every
column it reads (:mod:`analysis.load`); additions over the first version:

* ``runs.eval_fingerprint`` (TEXT, NULL for ``train`` runs): :func:`symreward.canonical.
  evaluation_fingerprint` of the run, so equivalent trees reuse results across runs;
* indexes ``evaluations_by_key`` and ``runs_by_group``, and the unique ``runs_unique_seed`` (one
  evolve/random run per group and seed; added to older stores by their next writer);
* ``meta`` rows ``created_at``.

The file is in WAL mode, so readers can open it while a run writes. Every write is one
transaction (``BEGIN IMMEDIATE`` ... ``COMMIT``): a generation's evaluations, its statistics row
and the run's checkpoint land together or not at all, and a process killed at any point leaves
the last committed generation intact.

A new store is built in a temp file beside it and linked into place, so its name never shows a
half-made file (:meth:`Store._create`); a file an older version left half-made is finished by the
next writer. The runs of one study are checked, created and locked in one transaction
(:meth:`Store.transaction`, :meth:`Store.lock_runs`), so concurrent starts and resumes cannot
duplicate or interleave them. Faults of the file (read-only, disk full, corrupt, busy) surface as
one-line :class:`StoreError` s; a writer finds them when it opens the store, before any work.
A non-empty file without SQLite's header is refused, never replaced (SQLite itself would take a
short one for an empty database), and so is a store with a run whose ``config_json`` is not a
JSON object. A writer that is refused or only reads leaves the file, and a ``-wal`` a killed
writer left beside it, byte for byte as they were (:func:`_wal_guard`).
Beside the store live SQLite's ``-wal``/``-shm`` files while it is open, and ``<store>.lock``,
the (empty) file the run locks are taken on.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import functools
import glob
import json
import os
import secrets
import sqlite3
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from symreward.provenance import git_sha, package_versions

__all__ = [
    "APP",
    "SCHEMA_VERSION",
    "StoreError",
    "RunInfo",
    "EvaluationRecord",
    "StoredResult",
    "Store",
]

APP = "symreward"
SCHEMA_VERSION = "1"

_SCHEMA = """
CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT);
CREATE TABLE runs(run_id INTEGER PRIMARY KEY, kind TEXT NOT NULL,
     group_label TEXT NOT NULL, algo TEXT NOT NULL, env TEXT NOT NULL, seed INTEGER NOT NULL,
     config_json TEXT NOT NULL, versions_json TEXT NOT NULL, git_sha TEXT,
     status TEXT NOT NULL,
     created_at TEXT NOT NULL, finished_at TEXT,
     eval_fingerprint TEXT);
CREATE TABLE evaluations(eval_id INTEGER PRIMARY KEY, run_id INTEGER NOT NULL REFERENCES runs(run_id),
     generation INTEGER NOT NULL, idx INTEGER NOT NULL,
     parent_ids TEXT NOT NULL,
     operator TEXT NOT NULL,
     expr TEXT NOT NULL,
     canonical_key TEXT NOT NULL, size INTEGER NOT NULL, depth INTEGER NOT NULL,
     train_seed INTEGER NOT NULL,
     curve_json TEXT NOT NULL,
     components_json TEXT NOT NULL,
     fitness REAL NOT NULL, wall_time_s REAL NOT NULL,
     trained INTEGER NOT NULL,
     reused_from INTEGER,
     UNIQUE(run_id, generation, idx));
CREATE TABLE generations(run_id INTEGER NOT NULL, generation INTEGER NOT NULL,
     members_json TEXT NOT NULL,
     stats_json TEXT NOT NULL,
     PRIMARY KEY(run_id, generation));
CREATE TABLE checkpoints(run_id INTEGER PRIMARY KEY, generation INTEGER NOT NULL, state_json TEXT NOT NULL);
CREATE TABLE trainings(training_id INTEGER PRIMARY KEY, run_id INTEGER NOT NULL REFERENCES runs(run_id),
     algo TEXT NOT NULL, env TEXT NOT NULL, shaping TEXT NOT NULL,
     seed INTEGER NOT NULL, total_steps INTEGER NOT NULL,
     episode_end_steps_json TEXT NOT NULL, episode_lengths_json TEXT NOT NULL,
     episode_returns_json TEXT NOT NULL, metrics_json TEXT NOT NULL,
     steps_to_threshold INTEGER, final_mean_length REAL NOT NULL,
     eval_json TEXT);
CREATE INDEX evaluations_by_key ON evaluations(canonical_key, trained);
CREATE INDEX runs_by_group ON runs(kind, group_label);
"""

#: Operators of rows that are not members of a search's population: the unshaped baseline
#: trained on a generation's common seeds (``fitness.relative``; ``idx`` = the population size),
#: and a run's picks re-scored on held-out seeds after its last generation (``search.
#: rescore_top``; generation = the run's generations, ``parent_ids`` the pick's eval_id).
BASELINE, RESCORE = "baseline", "rescore"
OPERATORS = frozenset(
    {"init", "seed", "crossover", "mutation", "crossover+mutation", "copy", "elite", "random",
     BASELINE, RESCORE}
)
#: SQL condition on ``evaluations`` (alias ``e``) for the rows of a search's populations.
SEARCH_ROWS = f"e.operator NOT IN ('{BASELINE}', '{RESCORE}')"


class StoreError(Exception):
    """The file is not a usable symreward store, or a request does not fit its content."""


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# -- faults of the file, in one line each ------------------------------------------------------

_MAGIC = b"SQLite format 3\x00"
_BUSY_TIMEOUT_S = 60.0
#: A creation builds the store in ``.<name>.<random>.creating`` beside it, then links it into place.
_TEMP_SUFFIX = ".creating"
#: A temp file this old whose flock is free belongs to a creation that was killed.
_ABANDONED_AFTER_S = 60.0
#: Side files SQLite may keep beside a database file.
_SIDE_SUFFIXES = ("-wal", "-shm", "-journal")


def _is_sqlite(path: Path) -> bool:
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


def _refuse_foreign(path: Path) -> None:
    """Raise :class:`StoreError` for a file that :func:`is_foreign` calls foreign (a writer
    would replace it); an empty one is finished as an interrupted creation."""
    if is_foreign(path):
        raise StoreError(f"{str(path)!r} is not a symreward store (not an SQLite file)")


def _wal_guard(path: Path) -> sqlite3.Connection | None:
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
                               isolation_level=None, timeout=_BUSY_TIMEOUT_S)
        conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchall()
        return conn
    except (sqlite3.Error, OSError):
        if conn is not None:
            conn.close()
        return None  # the writer's own open reports what is wrong


def _unwritable(path: Path) -> str | None:
    """Why the store file ``path`` (or its folder, where SQLite keeps its WAL files) cannot be
    written, or None. ``os.access`` also answers for root, read-only mounts and ``chattr +i``."""
    if path.exists() and not os.access(path, os.W_OK):
        return "the file cannot be written"
    if not os.access(path.parent, os.W_OK):
        return f"its folder {str(path.parent)!r} cannot be written"
    return None


def _is_fault(exc: BaseException) -> bool:
    """A failure of the file or the disk (reported to the user), not of the caller's SQL."""
    return isinstance(exc, (sqlite3.OperationalError, OSError)) or type(exc) is sqlite3.DatabaseError


def _problem(exc: BaseException, path: Path) -> StoreError:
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
    reason = _unwritable(path)
    if name.startswith("SQLITE_READONLY") or (name.startswith("SQLITE_CANTOPEN") and reason):
        return StoreError(f"{where}: store is read-only ({reason or 'opened read-only'}; "
                          f"{detail}); copy it somewhere writable or choose another --db")
    if name.startswith("SQLITE_FULL"):
        return StoreError(f"disk full while writing {where} ({detail}); what was committed is "
                          "intact: free some space and run the command again")
    if name.startswith(("SQLITE_CORRUPT", "SQLITE_NOTADB")):
        if not _is_sqlite(path):
            return StoreError(f"{where} is not a symreward store (not an SQLite file)")
        return StoreError(f"{where}: store is corrupt ({detail}); restore it from a copy")
    if name.startswith(("SQLITE_BUSY", "SQLITE_LOCKED")):
        return StoreError(f"{where}: store is locked by another process for over "
                          f"{_BUSY_TIMEOUT_S:.0f} s ({detail})")
    if name.startswith("SQLITE_IOERR"):
        return StoreError(f"{where}: I/O error on the store ({detail})")
    return StoreError(f"{where}: {detail}")


@contextlib.contextmanager
def _reported(path: Path) -> Iterator[None]:
    """Turn faults of the store file at ``path`` into one-line :class:`StoreError` s."""
    try:
        yield
    except (sqlite3.DatabaseError, OSError) as exc:
        if not _is_fault(exc):
            raise
        raise _problem(exc, path) from None


_F = TypeVar("_F", bound=Callable[..., Any])


def _translated(method: _F) -> _F:
    """A :class:`Store` method whose file faults are reported by :func:`_problem`."""

    @functools.wraps(method)
    def wrapper(self: Store, *args: Any, **kwargs: Any) -> Any:
        with _reported(self.path):
            return method(self, *args, **kwargs)

    return wrapper  # type: ignore[return-value]


# -- schema steps every writer applies ---------------------------------------------------------


def _unique_search_seeds(conn: sqlite3.Connection) -> None:
    """At most one evolve/random run per (kind, group, seed); train runs of a group may repeat
    (``train --db --group`` adds seeds). The guard behind :meth:`Store.create_run`'s message; a
    store written by an older version that already holds such duplicates (from starts that
    raced) keeps working without it."""
    with contextlib.suppress(sqlite3.IntegrityError):
        conn.execute("CREATE UNIQUE INDEX IF NOT EXISTS runs_unique_seed"
                     " ON runs(kind, group_label, seed) WHERE kind IN ('evolve', 'random')")


#: Idempotent schema steps a writer applies on open, in order, in one transaction. Append new
#: ones; each must be a no-op on a store that already has it (``IF NOT EXISTS``, or a look at
#: ``PRAGMA table_info`` before an ``ALTER TABLE``).
_MIGRATIONS: tuple[Callable[[sqlite3.Connection], None], ...] = (_unique_search_seeds,)


# -- atomic creation ---------------------------------------------------------------------------


def _remove_with_side_files(path: Path) -> None:
    for p in (path, *(path.with_name(path.name + s) for s in _SIDE_SUFFIXES)):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def _remove_abandoned_temps(store: Path) -> None:
    """Delete the temp files of creations of ``store`` that were killed: older than
    :data:`_ABANDONED_AFTER_S` and not flocked (the OS drops a flock with its process)."""
    now = time.time()
    for tmp in store.parent.glob(f".{glob.escape(store.name)}.*{_TEMP_SUFFIX}"):
        with contextlib.suppress(OSError):
            if now - tmp.stat().st_mtime < _ABANDONED_AFTER_S:
                continue
            fd = os.open(tmp, os.O_RDONLY | os.O_CLOEXEC)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                _remove_with_side_files(tmp)
            finally:
                os.close(fd)


def _new_temp(store: Path) -> tuple[int, Path]:
    """A new, empty, flocked temp file beside ``store`` (mode 0666 less the umask, as SQLite
    would create the store itself)."""
    while True:
        tmp = store.with_name(f".{store.name}.{secrets.token_hex(6)}{_TEMP_SUFFIX}")
        try:
            fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        except FileExistsError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:
            os.close(fd)
            _remove_with_side_files(tmp)
            raise
        return fd, tmp


def _fsync_folder(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _link_into_place(tmp: Path, store: Path) -> None:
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
    _fsync_folder(store.parent)


@dataclass(frozen=True)
class RunInfo:
    """One ``runs`` row; ``config`` is the decoded ``config_json``."""

    run_id: int
    kind: str
    group_label: str
    algo: str
    env: str
    seed: int
    config: dict[str, Any]
    status: str
    eval_fingerprint: str | None


@dataclass(frozen=True)
class EvaluationRecord:
    """One evaluation to write. ``reused_from`` is a stored eval_id; ``reused_from_batch`` the
    position of an earlier record of the same write (its eval_id is not known yet)."""

    generation: int
    idx: int
    parent_ids: tuple[int, ...]
    operator: str
    expr: str
    canonical_key: str
    size: int
    depth: int
    train_seed: int
    curve: Mapping[str, Sequence[float]]
    components: Mapping[str, float]
    fitness: float
    wall_time_s: float
    trained: bool
    reused_from: int | None = None
    reused_from_batch: int | None = None


@dataclass(frozen=True)
class StoredResult:
    """What a duplicate takes over from a stored, trained evaluation."""

    eval_id: int
    train_seed: int
    curve: dict[str, list]
    components: dict[str, float]
    fitness: float


def _eval_json(result: Any) -> str | None:
    """The ``trainings.eval_json`` of a result: its evaluation curve (EvalCurve.to_json), or
    None without one."""
    curve = getattr(result, "eval_curve", None)
    return None if curve is None else json.dumps(curve.to_json())


class Store:
    """A connection to one store file. Use :meth:`open` (or :meth:`create`), then ``close()`` or
    a ``with`` block."""

    def __init__(self, conn: sqlite3.Connection, path: Path) -> None:
        self._conn = conn
        self.path = path
        self._lock_fd: int | None = None
        #: see :func:`_wal_guard`; closed after ``_conn`` unless this Store wrote something
        self._guard: sqlite3.Connection | None = None
        self._changes_at_open: int | None = None

    # -- opening ---------------------------------------------------------------------------

    @staticmethod
    def _connect(path: Path) -> sqlite3.Connection:
        conn = sqlite3.connect(str(path), isolation_level=None, timeout=_BUSY_TIMEOUT_S)
        conn.execute(f"PRAGMA busy_timeout = {int(_BUSY_TIMEOUT_S * 1000)}")
        return conn

    @staticmethod
    def _connect_read_only(path: Path) -> sqlite3.Connection:
        """A connection that cannot write: ``mode=ro``, or ``immutable=1`` where SQLite cannot
        create the WAL index beside a WAL store (read-only media; a ``-wal`` file is then
        ignored, so archive a store closed cleanly)."""
        uri = path.resolve().as_uri()
        conn = sqlite3.connect(f"{uri}?mode=ro", uri=True, isolation_level=None,
                               timeout=_BUSY_TIMEOUT_S)
        try:
            conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
            return conn
        except sqlite3.OperationalError as exc:
            conn.close()
            cannot_open = (getattr(exc, "sqlite_errorname", "") or "").startswith("SQLITE_CANTOPEN")
            if not (cannot_open and _unwritable(path)):
                raise
        return sqlite3.connect(f"{uri}?immutable=1", uri=True, isolation_level=None)

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, create: bool = False) -> Store:
        """Open a store to write it (``create=True``: making it first where it is missing).

        Before anything else is written, the store is checked: a foreign file, another schema
        version, a corrupt file (``PRAGMA quick_check``) and a store that cannot be written
        (a write that is rolled back) are refused. A file an interrupted creation left without
        tables (0 bytes, or an SQLite header only) is initialised; the :data:`_MIGRATIONS` and
        :attr:`_ADDED_COLUMNS` are applied.

        Raises:
            StoreError: one line naming the problem (missing, not ours, read-only, disk full,
                corrupt, another schema version).
        """
        p = Path(path)
        if not p.exists():
            if not create:
                raise StoreError(f"no store at {str(p)!r}")
            cls._create(p)
        _refuse_foreign(p)
        guard = _wal_guard(p)
        try:
            with _reported(p):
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
        reason = _unwritable(p)
        if reason:
            raise StoreError(f"cannot create {str(p)!r}: {reason} (read-only)")

    def _prepare_for_writing(self) -> None:
        """The checks and schema steps of :meth:`open`, in that order: nothing is written (not
        even the journal mode) before the file is known to be ours and its runs' configs to be
        JSON objects (:meth:`check_run_configs`)."""
        with _reported(self.path):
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

    def _initialise(self) -> None:
        """Create the schema in a file without tables, in one transaction; a no-op where another
        writer got there first."""
        with self._tx() as c:
            if c.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()[0] == 0:
                for statement in _SCHEMA.split(";"):
                    if statement.strip():
                        c.execute(statement)
                c.executemany(
                    "INSERT INTO meta(key, value) VALUES (?, ?)",
                    [("app", APP), ("schema_version", SCHEMA_VERSION), ("created_at", _now())],
                )
        self._check_meta(self._conn, self.path)

    def _migrate(self) -> None:
        """Apply :data:`_MIGRATIONS` (one transaction) and :attr:`_ADDED_COLUMNS`."""
        with self._tx() as c:
            for step in _MIGRATIONS:
                step(c)
        self._add_missing_columns(self._conn, self.path)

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

    #: Nullable columns added after schema version 1 was first written: (table, column, type).
    #: A writer adds them to an older store on open; old rows keep NULL there (= not recorded).
    _ADDED_COLUMNS = (("trainings", "eval_json", "TEXT"),)

    @staticmethod
    def _add_missing_columns(conn: sqlite3.Connection, p: Path) -> None:
        """Idempotent migration: ``ALTER TABLE ... ADD COLUMN`` for each missing added column.

        Raises:
            StoreError: the store needs a column and cannot be written (says what to do).
        """
        def columns(table: str) -> set[str]:
            return {row[1] for row in conn.execute(f"PRAGMA table_info({table})")}

        for table, column, sql_type in Store._ADDED_COLUMNS:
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

    @classmethod
    def _create(cls, p: Path) -> None:
        """Build a new store in a temp file beside ``p``, sync it and link it into place, so the
        name ``p`` never shows a half-made store (a kill leaves at most a hidden temp file,
        removed by a later creation)."""
        if p.parent and not p.parent.is_dir():
            raise StoreError(f"directory {str(p.parent)!r} does not exist")
        with _reported(p):
            _remove_abandoned_temps(p)
            fd, tmp = _new_temp(p)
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
                _link_into_place(tmp, p)
            finally:
                os.close(fd)
                _remove_with_side_files(tmp)

    @staticmethod
    def _check_meta(conn: sqlite3.Connection, p: Path) -> None:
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

    @staticmethod
    def inspect(path: str | os.PathLike[str]) -> list[RunInfo]:
        """The runs of an existing store, read through a read-only connection (so read-only
        files, folders and media work); none for a file an interrupted creation left empty.

        Raises:
            StoreError: as :meth:`open`.
        """
        p = Path(path)
        if not p.exists():
            raise StoreError(f"no store at {str(p)!r}")
        _refuse_foreign(p)
        with _reported(p):
            store = Store(Store._connect_read_only(p), p)
        try:
            with _reported(p):
                if store._classify():
                    return []
            return store.runs()
        finally:
            store.close()

    def close(self) -> None:
        """Close the connection and drop this process's run locks (:meth:`lock_runs`). A store
        that wrote nothing since :meth:`open` leaves a write-ahead log it found as it was
        (:func:`_wal_guard`); one that wrote is checkpointed by SQLite as usual."""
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

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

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
        with _reported(self.path), self._tx():
            yield

    # -- runs --------------------------------------------------------------------------------

    @_translated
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
                        json.dumps(package_versions(), sort_keys=True), git_sha(), status, _now(),
                        eval_fingerprint,
                    ),
                )
            except sqlite3.IntegrityError:
                raise StoreError(
                    f"{str(self.path)!r} already holds a {kind} run of group {group_label!r} with "
                    f"seed {seed}"
                ) from None
            return int(cur.lastrowid)

    @_translated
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
            RunInfo(r[0], r[1], r[2], r[3], r[4], r[5], self._run_config(r[0], r[6]), r[7], r[8])
            for r in rows
        ]

    @_translated
    def check_run_configs(self) -> None:
        """Check that every run's ``config_json`` is a JSON object, as :meth:`runs` reads it
        (every writer does this on open, before it writes anything).

        Raises:
            StoreError: the first run (in run_id order) whose config_json is not one.
        """
        for run_id, text in self._conn.execute("SELECT run_id, config_json FROM runs"
                                               " ORDER BY run_id"):
            self._run_config(run_id, text)

    def _run_config(self, run_id: int, text: Any) -> dict[str, Any]:
        try:
            config = json.loads(text)
        except (TypeError, ValueError, RecursionError) as exc:
            problem = "nested too deeply" if isinstance(exc, RecursionError) else f"not JSON ({exc})"
            raise StoreError(f"{str(self.path)!r}: run {run_id} has a config_json that is "
                             f"{problem}") from None
        if not isinstance(config, dict):
            raise StoreError(f"{str(self.path)!r}: run {run_id} has a config_json that is not a "
                             "JSON object")
        return config

    @_translated
    def generation_count(self, run_id: int) -> int:
        """How many generations of the run are committed (0: it has done no work yet)."""
        row = self._conn.execute(
            "SELECT COUNT(*) FROM generations WHERE run_id = ?", (run_id,)
        ).fetchone()
        return int(row[0])

    @_translated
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
        with _reported(self.path):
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

    @_translated
    def mark_failed(self, run_ids: Sequence[int]) -> None:
        """Status ``failed`` for those of the runs that are not ``finished``."""
        with self._tx() as c:
            c.executemany(
                "UPDATE runs SET status = 'failed' WHERE run_id = ? AND status != 'finished'",
                [(int(i),) for i in run_ids],
            )

    @_translated
    def set_status(self, run_id: int, status: str) -> None:
        """``running`` | ``finished`` | ``failed``; ``finished`` also stamps ``finished_at``."""
        if status not in ("running", "finished", "failed"):
            raise ValueError(f"unknown status {status!r}")
        with self._tx() as c:
            c.execute(
                "UPDATE runs SET status = ?, finished_at = ? WHERE run_id = ?",
                (status, _now() if status == "finished" else None, run_id),
            )

    # -- generations -------------------------------------------------------------------------

    @_translated
    def commit_generation(
        self,
        run_id: int,
        generation: int,
        records: Sequence[EvaluationRecord],
        *,
        stats: Mapping[str, Any],
        checkpoint: Mapping[str, Any] | Callable[[list[int]], Mapping[str, Any]] | None,
        finish: bool = False,
    ) -> list[int]:
        """Write a generation in one transaction: its evaluations (in order; ``members_json`` is
        the eval_ids of its population, the baseline row left out), its statistics, the run's
        checkpoint and, with ``finish``, the run's ``finished`` status. Returns the new
        eval_ids (of every record).

        ``checkpoint`` may be a function of the new eval_ids (called inside the transaction)."""
        with self._tx() as c:
            ids = self._insert_evaluations(c, run_id, generation, records)
            members = [i for i, rec in zip(ids, records) if rec.operator not in (BASELINE, RESCORE)]
            c.execute(
                "INSERT INTO generations(run_id, generation, members_json, stats_json)"
                " VALUES (?,?,?,?)",
                (run_id, generation, json.dumps(members), json.dumps(dict(stats), sort_keys=True)),
            )
            if callable(checkpoint):
                checkpoint = checkpoint(ids)
            if checkpoint is not None:
                c.execute(
                    "INSERT OR REPLACE INTO checkpoints(run_id, generation, state_json)"
                    " VALUES (?,?,?)",
                    (run_id, generation, json.dumps(dict(checkpoint), sort_keys=True)),
                )
            if finish:
                self._finish(c, run_id)
        return ids

    @_translated
    def commit_rescores(self, run_id: int, generation: int,
                        records: Sequence[EvaluationRecord]) -> list[int]:
        """Write a run's re-scored picks (and their baseline) as evaluations of ``generation``
        (one past its last), and mark the run finished, in one transaction."""
        with self._tx() as c:
            ids = self._insert_evaluations(c, run_id, generation, records)
            self._finish(c, run_id)
        return ids

    @staticmethod
    def _finish(c: sqlite3.Connection, run_id: int) -> None:
        c.execute("UPDATE runs SET status = 'finished', finished_at = ? WHERE run_id = ?",
                  (_now(), run_id))

    @staticmethod
    def _insert_evaluations(c: sqlite3.Connection, run_id: int, generation: int,
                            records: Sequence[EvaluationRecord]) -> list[int]:
        ids: list[int] = []
        for rec in records:
            if rec.operator not in OPERATORS:
                raise ValueError(f"unknown operator {rec.operator!r}")
            reused = rec.reused_from
            if rec.reused_from_batch is not None:
                reused = ids[rec.reused_from_batch]
            cur = c.execute(
                "INSERT INTO evaluations(run_id, generation, idx, parent_ids, operator, expr,"
                " canonical_key, size, depth, train_seed, curve_json, components_json,"
                " fitness, wall_time_s, trained, reused_from)"
                " VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (
                    run_id, generation, rec.idx, json.dumps([int(i) for i in rec.parent_ids]),
                    rec.operator, rec.expr, rec.canonical_key, int(rec.size), int(rec.depth),
                    int(rec.train_seed), json.dumps(dict(rec.curve)),
                    json.dumps(dict(rec.components), sort_keys=True), float(rec.fitness),
                    float(rec.wall_time_s), int(bool(rec.trained)), reused,
                ),
            )
            ids.append(int(cur.lastrowid))
        return ids

    @_translated
    def evaluation_components(self, eval_ids: Sequence[int], name: str) -> dict[int, Any]:
        """Component ``name`` of each evaluation (None where its components_json has none or
        is not a JSON object), by eval_id."""
        out: dict[int, Any] = {}
        for start in range(0, len(eval_ids), 500):
            chunk = [int(i) for i in eval_ids[start:start + 500]]
            for eid, text in self._conn.execute(
                    "SELECT eval_id, components_json FROM evaluations WHERE eval_id IN "
                    f"({','.join('?' * len(chunk))})", chunk):
                try:
                    comps = json.loads(text)
                except (TypeError, ValueError, RecursionError):
                    comps = None
                out[int(eid)] = comps.get(name) if isinstance(comps, dict) else None
        return out

    @_translated
    def rescore_count(self, run_id: int) -> int:
        """How many re-scored picks the run has stored (0: not re-scored yet)."""
        row = self._conn.execute(
            "SELECT COUNT(*) FROM evaluations WHERE run_id = ? AND operator = ?",
            (run_id, RESCORE)).fetchone()
        return int(row[0])

    @_translated
    def top_distinct(self, run_id: int, k: int) -> list[dict[str, Any]]:
        """The run's ``k`` best population members with distinct canonical keys (by fitness,
        ties: the earliest) as ``{eval_id, expr, fitness}``: what its re-scoring takes."""
        out: list[dict[str, Any]] = []
        seen: set[str] = set()
        rows = self._conn.execute(
            "SELECT eval_id, expr, canonical_key, fitness FROM evaluations e"
            f" WHERE run_id = ? AND {SEARCH_ROWS} ORDER BY fitness DESC, eval_id", (run_id,))
        for eid, expr, key, fitness in rows:
            if key in seen:
                continue
            seen.add(key)
            out.append({"eval_id": int(eid), "expr": str(expr), "fitness": float(fitness)})
            if len(out) == k:
                break
        return out

    @_translated
    def load_checkpoint(self, run_id: int) -> tuple[int, dict[str, Any]] | None:
        """``(generation, state)`` of the run's last checkpoint, or None."""
        row = self._conn.execute(
            "SELECT generation, state_json FROM checkpoints WHERE run_id = ?", (run_id,)
        ).fetchone()
        return None if row is None else (int(row[0]), json.loads(row[1]))

    @_translated
    def generation_eval_ids(self, run_id: int, generation: int) -> list[int]:
        """The eval_ids of one generation of a run, in ``idx`` order (what its checkpoint's
        population refers to)."""
        rows = self._conn.execute(
            "SELECT eval_id FROM evaluations WHERE run_id = ? AND generation = ? ORDER BY idx",
            (run_id, generation),
        ).fetchall()
        return [int(r[0]) for r in rows]

    def reusable_rows(
        self, fingerprint: str, *, run_ids: Sequence[int] | None = None
    ) -> Iterator[tuple[Any, ...]]:
        """Every evaluation :meth:`find_reusable` may hand out for ``fingerprint`` (only of
        ``run_ids`` when given), undecoded, in eval_id order: ``(eval_id, run_id, train_seed,
        curve_json, components_json, fitness)``. Read in chunks, so a large store is checked
        without holding all of it.

        Raises:
            StoreError: a fault of the file.
        """
        sql = ("SELECT e.eval_id, e.run_id, e.train_seed, e.curve_json, e.components_json,"
               " e.fitness FROM evaluations e JOIN runs r ON r.run_id = e.run_id"
               " WHERE e.trained = 1 AND r.eval_fingerprint = ? AND e.eval_id > ?")
        if run_ids is not None:
            if not run_ids:
                return
            sql += f" AND e.run_id IN ({','.join('?' * len(run_ids))})"
        last = -(2**63)
        while True:
            with _reported(self.path):
                rows = self._conn.execute(
                    sql + " ORDER BY e.eval_id LIMIT 2000",
                    [fingerprint, last, *(int(i) for i in run_ids or ())],
                ).fetchall()
            if not rows:
                return
            yield from rows
            last = rows[-1][0]

    @_translated
    def find_reusable(
        self, fingerprint: str, keys: Iterable[str], *, run_id: int | None = None
    ) -> dict[str, StoredResult]:
        """For each canonical key, the earliest trained evaluation with it among runs with this
        fingerprint (only run ``run_id`` when given)."""
        wanted = sorted(set(keys))
        out: dict[str, StoredResult] = {}
        for start in range(0, len(wanted), 500):
            chunk = wanted[start : start + 500]
            marks = ",".join("?" * len(chunk))
            sql = (
                "SELECT e.canonical_key, e.eval_id, e.train_seed, e.curve_json, e.components_json,"
                " e.fitness FROM evaluations e JOIN runs r ON r.run_id = e.run_id"
                f" WHERE e.trained = 1 AND r.eval_fingerprint = ? AND e.canonical_key IN ({marks})"
            )
            args: list[Any] = [fingerprint, *chunk]
            if run_id is not None:
                sql += " AND e.run_id = ?"
                args.append(run_id)
            for key, eid, seed, curve, comps, fit in self._conn.execute(
                sql + " ORDER BY e.eval_id", args
            ):
                if key not in out:
                    out[key] = StoredResult(eid, seed, json.loads(curve), json.loads(comps), fit)
        return out

    @_translated
    def best_evaluation(self, run_ids: Sequence[int]) -> dict[str, Any] | None:
        """The highest-fitness evaluation over the runs (ties: the earliest), as a dict: among
        the re-scored picks where the runs have any (the best re-scored tree is a run's pick;
        ``selected`` then gives the search's row of it, ``{eval_id, fitness}``), else among the
        population members; never a baseline row."""
        if not run_ids:
            return None
        marks = ",".join("?" * len(run_ids))
        row = self._conn.execute(
            "SELECT eval_id, run_id, generation, idx, expr, fitness, components_json, parent_ids,"
            f" operator FROM evaluations e WHERE run_id IN ({marks}) AND operator != '{BASELINE}'"
            f" ORDER BY operator = '{RESCORE}' DESC, fitness DESC, eval_id LIMIT 1",
            list(run_ids),
        ).fetchone()
        if row is None:
            return None
        keys = ("eval_id", "run_id", "generation", "idx", "expr", "fitness")
        out = dict(zip(keys, row[:6]))
        out["components"] = json.loads(row[6])
        if row[8] == RESCORE:  # what the search selected it at: the winner's curse's other end
            (pick,) = json.loads(row[7])
            out["selected"] = {"eval_id": int(pick), "fitness": self._fitness(int(pick))}
        return out

    def _fitness(self, eval_id: int) -> float:
        return float(self._conn.execute("SELECT fitness FROM evaluations WHERE eval_id = ?",
                                        (eval_id,)).fetchone()[0])

    @_translated
    def evaluation_scores(self, run_ids: Sequence[int]) -> list[dict[str, Any]]:
        """Every population member of the runs as ``{eval_id, expr, canonical_key, fitness}``,
        in eval_id order (what experiment V chooses its candidates from)."""
        if not run_ids:
            return []
        marks = ",".join("?" * len(run_ids))
        rows = self._conn.execute(
            "SELECT eval_id, expr, canonical_key, fitness FROM evaluations e"
            f" WHERE run_id IN ({marks}) AND {SEARCH_ROWS} ORDER BY eval_id",
            [int(i) for i in run_ids],
        ).fetchall()
        keys = ("eval_id", "expr", "canonical_key", "fitness")
        return [dict(zip(keys, row)) for row in rows]

    @_translated
    def count_evaluations(self, run_ids: Sequence[int]) -> tuple[int, int]:
        """``(evaluations, reused)`` of the runs' populations (baseline and re-score rows not
        counted)."""
        if not run_ids:
            return 0, 0
        marks = ",".join("?" * len(run_ids))
        n, reused = self._conn.execute(
            "SELECT COUNT(*), COALESCE(SUM(1 - trained), 0) FROM evaluations e"
            f" WHERE run_id IN ({marks}) AND {SEARCH_ROWS}",
            list(run_ids),
        ).fetchone()
        return int(n), int(reused)

    @_translated
    def generation_stats(self, run_id: int) -> list[dict[str, Any]]:
        """Decoded ``stats_json`` of the run's generations, in order."""
        rows = self._conn.execute(
            "SELECT stats_json FROM generations WHERE run_id = ? ORDER BY generation", (run_id,)
        ).fetchall()
        return [json.loads(r[0]) for r in rows]

    # -- trainings (symreward train --db) ----------------------------------------------------

    @_translated
    def training_shaping_means(self, group_label: str) -> list[float | None]:
        """The recorded mean shaping term of every training of the ``train`` runs of a group,
        in training_id order (None where it was not recorded)."""
        rows = self._conn.execute(
            "SELECT t.metrics_json FROM trainings t JOIN runs r ON r.run_id = t.run_id"
            " WHERE r.kind = 'train' AND r.group_label = ? ORDER BY t.training_id",
            (group_label,),
        ).fetchall()
        out: list[float | None] = []
        for (text,) in rows:
            value = json.loads(text).get("shaping_mean")
            out.append(None if value is None else float(value))
        return out

    @_translated
    def record_trainings(
        self,
        *,
        group_label: str,
        algo: str,
        env: str,
        config: Mapping[str, Any],
        shaping: str,
        results: Sequence[Any],
        seed: int | None = None,
    ) -> int:
        """Store a ``train`` run and one ``trainings`` row per result, in one transaction.

        Args:
            shaping: prefix expression or ``"none"``.
            results: ``symreward.rl.TrainingResult``-like objects (seed, total_steps,
                episode_end_steps, episode_lengths, episode_returns, update_metrics,
                steps_to_threshold, final_mean_length).
            seed: the run's seed (default: the first result's seed).

        Returns the new run_id; its status is ``finished``.
        """
        run_seed = int(seed if seed is not None else (results[0].seed if results else 0))
        with self._tx() as c:
            cur = c.execute(
                "INSERT INTO runs(kind, group_label, algo, env, seed, config_json, versions_json,"
                " git_sha, status, created_at, finished_at) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                (
                    "train", group_label, algo, env, run_seed, json.dumps(config, sort_keys=True),
                    json.dumps(package_versions(), sort_keys=True), git_sha(), "finished",
                    _now(), _now(),
                ),
            )
            run_id = int(cur.lastrowid)
            for res in results:
                metrics = {k: [float(x) for x in v] for k, v in res.update_metrics.items()}
                for key in ("shaping_mean", "shaping_std"):  # scalars, where recorded
                    if getattr(res, key, None) is not None:
                        metrics[key] = float(getattr(res, key))
                c.execute(
                    "INSERT INTO trainings(run_id, algo, env, shaping, seed, total_steps,"
                    " episode_end_steps_json, episode_lengths_json, episode_returns_json,"
                    " metrics_json, steps_to_threshold, final_mean_length, eval_json)"
                    " VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
                    (
                        run_id, algo, env, shaping, int(res.seed), int(res.total_steps),
                        json.dumps([int(x) for x in res.episode_end_steps]),
                        json.dumps([int(x) for x in res.episode_lengths]),
                        json.dumps([float(x) for x in res.episode_returns]),
                        json.dumps(metrics, sort_keys=True),
                        None if res.steps_to_threshold is None else int(res.steps_to_threshold),
                        float(res.final_mean_length),
                        _eval_json(res),
                    ),
                )
        return run_id
