"""Open a symreward store read-only and take one consistent snapshot of it.

The store is the SQLite file that ``symreward.store`` writes (its schema is the contract; this
module only reads it, with sqlite3). A search may still be writing it in WAL mode: every table is
read inside one read transaction, so the snapshot is consistent (e.g. no evaluation row whose run
row is missing), whatever the writer does meanwhile. Nothing is ever written to the store.
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any
from collections.abc import Mapping

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError

APP = "symreward"
SUPPORTED_SCHEMA_VERSIONS = ("1",)

#: Columns the analysis reads, per table. A store lacking any of them is not one we can read.
REQUIRED_COLUMNS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "meta": ("key", "value"),
        "runs": ("run_id", "kind", "group_label", "algo", "env", "seed", "config_json", "status",
                 "created_at", "finished_at"),
        "evaluations": (
            "eval_id", "run_id", "generation", "idx", "parent_ids", "operator", "expr",
            "canonical_key", "size", "depth", "train_seed", "components_json", "fitness",
            "wall_time_s", "trained", "reused_from",
        ),
        "generations": ("run_id", "generation", "members_json", "stats_json"),
        "trainings": (
            "training_id", "run_id", "algo", "env", "shaping", "seed", "total_steps",
            "episode_end_steps_json", "episode_lengths_json", "steps_to_threshold",
            "final_mean_length",
        ),
    }
)


@dataclass(frozen=True)
class Store:
    """One consistent snapshot of a store, as pandas frames: one row per table row, the columns
    in REQUIRED_COLUMNS (curves, returns and metrics are not read).

    Attributes:
        path: the file read.
        meta: the ``meta`` table as a mapping.
        runs: ``runs`` rows, ordered by run_id.
        evaluations: ``evaluations`` rows ordered by eval_id, plus ``group_label`` (from the run),
            ``parents`` (list of eval_id) and ``components`` (dict of fitness components).
        generations: ``generations`` rows, plus ``members`` (list of eval_id) and ``stats`` (dict).
        trainings: ``trainings`` rows, plus ``group_label``, ``episode_end_steps`` and
            ``episode_lengths`` (1-D int64 arrays of shape (n_episodes,)).
    """

    path: Path
    meta: Mapping[str, str]
    runs: pd.DataFrame
    evaluations: pd.DataFrame
    generations: pd.DataFrame
    trainings: pd.DataFrame

    @property
    def running_runs(self) -> list[int]:
        """run_ids still marked 'running' when the snapshot was taken."""
        return [int(r) for r in self.runs.loc[self.runs["status"] == "running", "run_id"]]


def open_store(path: str | Path, *, check_integrity: bool = True) -> Store:
    """Read the whole store at ``path`` in one read-only transaction.

    Args:
        path: the SQLite file.
        check_integrity: run ``PRAGMA quick_check`` first (reads every page once).

    Raises:
        AnalysisError: the file is missing, not an SQLite database, not a symreward store, of an
            unsupported schema version, corrupt, or holds malformed JSON.
    """
    path = Path(path)
    if not path.exists():
        raise AnalysisError(f"{path}: no such file")
    if not path.is_file():
        raise AnalysisError(f"{path}: not a file (expected a symreward store, an SQLite file)")
    uri = path.resolve().as_uri() + "?mode=ro"
    try:
        conn = sqlite3.connect(uri, uri=True, timeout=30.0, isolation_level=None)
    except sqlite3.Error as exc:
        raise AnalysisError(f"{path}: cannot open: {exc}") from None
    try:
        return _read_snapshot(conn, path, check_integrity=check_integrity)
    except sqlite3.DatabaseError as exc:
        raise AnalysisError(_describe_sqlite_error(path, exc)) from None
    finally:
        conn.close()


def _describe_sqlite_error(path: Path, exc: sqlite3.Error) -> str:
    text = str(exc)
    if "not a database" in text:
        return f"{path}: not an SQLite database, so not a symreward store"
    if "malformed" in text or "corrupt" in text:
        return f"{path}: the store is corrupt ({text}); restore it from a copy"
    if "locked" in text or "busy" in text:
        return f"{path}: the store is locked by another process ({text}); try again"
    return f"{path}: cannot read the store ({text})"


def _read_snapshot(conn: sqlite3.Connection, path: Path, *, check_integrity: bool) -> Store:
    conn.execute("BEGIN")  # one read transaction: every SELECT below sees the same snapshot
    try:
        tables = {
            name: _columns(conn, name)
            for (name,) in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
        }
        if "meta" not in tables:
            raise AnalysisError(f"{path}: not a symreward store (it has no 'meta' table)")
        meta = {str(k): str(v) for k, v in conn.execute("SELECT key, value FROM meta")}
        if meta.get("app") != APP:
            raise AnalysisError(
                f"{path}: not a symreward store (meta 'app' is {meta.get('app')!r}, "
                f"expected {APP!r})"
            )
        version = meta.get("schema_version")
        if version not in SUPPORTED_SCHEMA_VERSIONS:
            raise AnalysisError(
                f"{path}: store schema version {version!r} is not supported "
                f"(this analysis reads {', '.join(SUPPORTED_SCHEMA_VERSIONS)})"
            )
        for table, needed in REQUIRED_COLUMNS.items():
            missing = [c for c in needed if c not in tables.get(table, ())]
            if table not in tables or missing:
                what = (f"table {table!r}" if table not in tables
                        else f"columns {missing} of {table!r}")
                raise AnalysisError(f"{path}: incomplete symreward store (missing {what})")
        if check_integrity:
            problems = [row[0] for row in conn.execute("PRAGMA quick_check")]
            if problems != ["ok"]:
                raise AnalysisError(
                    f"{path}: the store is corrupt ({problems[0]}); restore it from a copy"
                )
        # only the columns the analysis reads: curves, returns and metrics can dominate the file
        runs = _frame(conn, _select("runs", "run_id"))
        evaluations = _frame(conn, _select("evaluations", "eval_id"))
        generations = _frame(conn, _select("generations", "run_id, generation"))
        trainings = _frame(conn, _select("trainings", "training_id"))
    finally:
        conn.execute("COMMIT")
    groups = dict(zip(runs["run_id"].astype(int), runs["group_label"].astype(str), strict=True))
    evaluations = _parse_evaluations(evaluations, groups, path)
    generations = _parse_generations(generations, path)
    trainings = _parse_trainings(trainings, groups, path)
    return Store(
        path=path,
        meta=MappingProxyType(meta),
        runs=runs,
        evaluations=evaluations,
        generations=generations,
        trainings=trainings,
    )


def _select(table: str, order: str) -> str:
    return f"SELECT {', '.join(REQUIRED_COLUMNS[table])} FROM {table} ORDER BY {order}"


def _columns(conn: sqlite3.Connection, table: str) -> tuple[str, ...]:
    quoted = table.replace('"', '""')
    return tuple(row[1] for row in conn.execute(f'PRAGMA table_info("{quoted}")'))


def _frame(conn: sqlite3.Connection, sql: str) -> pd.DataFrame:
    cur = conn.execute(sql)
    columns = [d[0] for d in cur.description]
    return pd.DataFrame.from_records(cur.fetchall(), columns=columns)


def _json_column(frame: pd.DataFrame, column: str, table: str, keys: tuple[str, ...],
                 path: Path) -> list[Any]:
    """Decode one JSON column; a malformed value names its row by ``keys``."""
    values = []
    for i, text in enumerate(frame[column]):
        try:
            values.append(json.loads(text))
        except (TypeError, ValueError):
            row = ", ".join(f"{k}={frame[k].iloc[i]}" for k in keys)
            raise AnalysisError(
                f"{path}: malformed JSON in {table}.{column} of row {row}") from None
    return values


def _group_column(
    frame: pd.DataFrame, groups: Mapping[int, str], table: str, path: Path
) -> list[str]:
    labels = []
    for run_id in frame["run_id"]:
        if int(run_id) not in groups:
            raise AnalysisError(f"{path}: {table} refers to run {run_id}, which is not in 'runs'")
        labels.append(groups[int(run_id)])
    return labels


def _parse_evaluations(frame: pd.DataFrame, groups: Mapping[int, str], path: Path) -> pd.DataFrame:
    frame = frame.copy()
    frame["group_label"] = _group_column(frame, groups, "evaluations", path)
    parents = _json_column(frame, "parent_ids", "evaluations", ("eval_id",), path)
    frame["parents"] = [[int(p) for p in v] for v in parents]
    frame["components"] = _json_column(frame, "components_json", "evaluations", ("eval_id",), path)
    frame["fitness"] = frame["fitness"].astype(float)
    for column in ("eval_id", "run_id", "generation", "idx", "size", "depth"):
        frame[column] = frame[column].astype(np.int64)
    return frame


def _parse_generations(frame: pd.DataFrame, path: Path) -> pd.DataFrame:
    frame = frame.copy()
    keys = ("run_id", "generation")
    members = _json_column(frame, "members_json", "generations", keys, path)
    frame["members"] = [[int(m) for m in v] for v in members]
    frame["stats"] = _json_column(frame, "stats_json", "generations", keys, path)
    for column in ("run_id", "generation"):
        frame[column] = frame[column].astype(np.int64)
    return frame


def _parse_trainings(frame: pd.DataFrame, groups: Mapping[int, str], path: Path) -> pd.DataFrame:
    frame = frame.copy()
    frame["group_label"] = _group_column(frame, groups, "trainings", path)
    for column in ("episode_end_steps", "episode_lengths"):
        frame[column] = [
            np.asarray(v, dtype=np.int64)
            for v in _json_column(frame, f"{column}_json", "trainings", ("training_id",), path)
        ]
    frame["total_steps"] = frame["total_steps"].astype(np.int64)
    frame["final_mean_length"] = frame["final_mean_length"].astype(float)
    return frame
