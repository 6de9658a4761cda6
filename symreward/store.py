"""The SQLite store: one file per study holding every run, evaluation, generation and checkpoint.

The schema is the contract with the analysis layer (plan/INTERFACES.md); additions over it:

* ``runs.eval_fingerprint`` (TEXT, NULL for ``train`` runs): :func:`symreward.canonical.
  evaluation_fingerprint` of the run, so equivalent trees reuse results across runs;
* indexes ``evaluations_by_key`` and ``runs_by_group``;
* ``meta`` rows ``created_at``.

The file is in WAL mode, so readers can open it while a run writes. Every write is one
transaction (``BEGIN IMMEDIATE`` ... ``COMMIT``): a generation's evaluations, its statistics row
and the run's checkpoint land together or not at all, and a process killed at any point leaves
the last committed generation intact.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import sqlite3
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
     steps_to_threshold INTEGER, final_mean_length REAL NOT NULL);
CREATE INDEX evaluations_by_key ON evaluations(canonical_key, trained);
CREATE INDEX runs_by_group ON runs(kind, group_label);
"""

OPERATORS = frozenset(
    {"init", "seed", "crossover", "mutation", "crossover+mutation", "copy", "elite", "random"}
)


class StoreError(Exception):
    """The file is not a usable symreward store, or a request does not fit its content."""


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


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


class Store:
    """A connection to one store file. Use :meth:`open` (or :meth:`create`), then ``close()`` or
    a ``with`` block."""

    def __init__(self, conn: sqlite3.Connection, path: Path) -> None:
        self._conn = conn
        self.path = path

    # -- opening ---------------------------------------------------------------------------

    @staticmethod
    def _connect(path: Path) -> sqlite3.Connection:
        conn = sqlite3.connect(str(path), isolation_level=None, timeout=60.0)
        conn.execute("PRAGMA busy_timeout = 60000")
        return conn

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, create: bool = False) -> Store:
        """Open an existing store (``create=True``: or make a new one at ``path``).

        Raises:
            StoreError: missing file (without ``create``), not SQLite, not a symreward store, or
                another schema version.
        """
        p = Path(path)
        if not p.exists():
            if not create:
                raise StoreError(f"no store at {str(p)!r}")
            return cls._create(p)
        conn = cls._connect(p)
        try:
            cls._check_meta(conn, p)
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute("PRAGMA synchronous = NORMAL")
            conn.execute("PRAGMA foreign_keys = ON")
        except BaseException:
            conn.close()
            raise
        return cls(conn, p)

    @classmethod
    def _create(cls, p: Path) -> Store:
        if p.parent and not p.parent.exists():
            raise StoreError(f"directory {str(p.parent)!r} does not exist")
        conn = cls._connect(p)
        conn.execute("PRAGMA journal_mode = WAL")
        conn.execute("PRAGMA synchronous = NORMAL")
        conn.execute("PRAGMA foreign_keys = ON")
        store = cls(conn, p)
        with store._tx():
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    conn.execute(statement)
            conn.executemany(
                "INSERT INTO meta(key, value) VALUES (?, ?)",
                [("app", APP), ("schema_version", SCHEMA_VERSION), ("created_at", _now())],
            )
        return store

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
        """The runs of an existing store, read without writing anything.

        Raises:
            StoreError: as :meth:`open`.
        """
        p = Path(path)
        if not p.exists():
            raise StoreError(f"no store at {str(p)!r}")
        conn = Store._connect(p)
        try:
            Store._check_meta(conn, p)
            return Store(conn, p).runs()
        finally:
            conn.close()

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextlib.contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            yield self._conn
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        self._conn.execute("COMMIT")

    # -- runs --------------------------------------------------------------------------------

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
        """Insert a run with this machine's versions and git SHA; returns its ``run_id``."""
        if kind not in ("evolve", "random", "train"):
            raise ValueError(f"unknown run kind {kind!r}")
        with self._tx() as c:
            cur = c.execute(
                "INSERT INTO runs(kind, group_label, algo, env, seed, config_json, versions_json,"
                " git_sha, status, created_at, eval_fingerprint) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                (
                    kind, group_label, algo, env, int(seed), json.dumps(config, sort_keys=True),
                    json.dumps(package_versions(), sort_keys=True), git_sha(), status, _now(),
                    eval_fingerprint,
                ),
            )
            return int(cur.lastrowid)

    def runs(self, *, kind: str | None = None, group_label: str | None = None) -> list[RunInfo]:
        """Runs in ``run_id`` order, optionally of one kind and group."""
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
            RunInfo(r[0], r[1], r[2], r[3], r[4], r[5], json.loads(r[6]), r[7], r[8]) for r in rows
        ]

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
        their eval_ids), its statistics, the run's checkpoint and, with ``finish``, the run's
        ``finished`` status. Returns the new eval_ids.

        ``checkpoint`` may be a function of the new eval_ids (called inside the transaction)."""
        ids: list[int] = []
        with self._tx() as c:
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
            c.execute(
                "INSERT INTO generations(run_id, generation, members_json, stats_json)"
                " VALUES (?,?,?,?)",
                (run_id, generation, json.dumps(ids), json.dumps(dict(stats), sort_keys=True)),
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
                c.execute(
                    "UPDATE runs SET status = 'finished', finished_at = ? WHERE run_id = ?",
                    (_now(), run_id),
                )
        return ids

    def load_checkpoint(self, run_id: int) -> tuple[int, dict[str, Any]] | None:
        """``(generation, state)`` of the run's last checkpoint, or None."""
        row = self._conn.execute(
            "SELECT generation, state_json FROM checkpoints WHERE run_id = ?", (run_id,)
        ).fetchone()
        return None if row is None else (int(row[0]), json.loads(row[1]))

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

    def best_evaluation(self, run_ids: Sequence[int]) -> dict[str, Any] | None:
        """The highest-fitness evaluation over the runs (ties: the earliest), as a dict."""
        if not run_ids:
            return None
        marks = ",".join("?" * len(run_ids))
        row = self._conn.execute(
            "SELECT eval_id, run_id, generation, idx, expr, fitness, components_json"
            f" FROM evaluations WHERE run_id IN ({marks}) ORDER BY fitness DESC, eval_id LIMIT 1",
            list(run_ids),
        ).fetchone()
        if row is None:
            return None
        keys = ("eval_id", "run_id", "generation", "idx", "expr", "fitness")
        out = dict(zip(keys, row[:6]))
        out["components"] = json.loads(row[6])
        return out

    def count_evaluations(self, run_ids: Sequence[int]) -> tuple[int, int]:
        """``(evaluations, reused)`` over the runs."""
        if not run_ids:
            return 0, 0
        marks = ",".join("?" * len(run_ids))
        n, reused = self._conn.execute(
            f"SELECT COUNT(*), COALESCE(SUM(1 - trained), 0) FROM evaluations WHERE run_id IN ({marks})",
            list(run_ids),
        ).fetchone()
        return int(n), int(reused)

    def generation_stats(self, run_id: int) -> list[dict[str, Any]]:
        """Decoded ``stats_json`` of the run's generations, in order."""
        rows = self._conn.execute(
            "SELECT stats_json FROM generations WHERE run_id = ? ORDER BY generation", (run_id,)
        ).fetchall()
        return [json.loads(r[0]) for r in rows]

    # -- trainings (symreward train --db) ----------------------------------------------------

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
                c.execute(
                    "INSERT INTO trainings(run_id, algo, env, shaping, seed, total_steps,"
                    " episode_end_steps_json, episode_lengths_json, episode_returns_json,"
                    " metrics_json, steps_to_threshold, final_mean_length)"
                    " VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                    (
                        run_id, algo, env, shaping, int(res.seed), int(res.total_steps),
                        json.dumps([int(x) for x in res.episode_end_steps]),
                        json.dumps([int(x) for x in res.episode_lengths]),
                        json.dumps([float(x) for x in res.episode_returns]),
                        json.dumps(metrics, sort_keys=True),
                        None if res.steps_to_threshold is None else int(res.steps_to_threshold),
                        float(res.final_mean_length),
                    ),
                )
        return run_id
