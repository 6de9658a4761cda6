"""Open a symreward store read-only and take one consistent, validated snapshot of it.

The store is the SQLite file that ``symreward.store`` writes (its schema is the contract; this
module only reads it, with sqlite3). A search may still be writing it in WAL mode: every table is
read inside one read transaction, so the snapshot is consistent (e.g. no evaluation row whose run
row is missing), whatever the writer does meanwhile. Nothing is ever written to the store: it is
opened with ``mode=ro``, and with ``immutable=1`` where its folder is read-only (an archive on
read-only media), so that SQLite needs no ``-shm`` or ``-wal`` file beside it.

A store is data from outside, so every column read is checked against :data:`COLUMN_KINDS` before
any analysis sees it: a crafted or damaged value is refused with an :class:`AnalysisError` that
names the table, the row, the column and what was expected.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any
from collections.abc import Callable, Mapping

import numpy as np
import pandas as pd
from pandas.api.types import infer_dtype

from symreward.analysis.envs import spec_named, spec_of_config
from symreward.analysis.errors import AnalysisError
from symreward import schema
from symreward.schema import BASELINE, RESCORE
from symreward.store import is_foreign

APP = schema.APP
SUPPORTED_SCHEMA_VERSIONS = ("1",)

#: Kinds checked inside SQLite without the column being read into the snapshot (it can dominate
#: the file). ``curve``: a JSON object of lists of finite numbers (below REAL_LIMIT in
#: magnitude), e.g. ``{"steps": [...], "mean_length": [...]}``.
_CHECKED_IN_SQL_KINDS = frozenset({"curve"})


def _kinds(*, in_sql: bool) -> Mapping[str, Mapping[str, str]]:
    """Per table (in the schema's order, those with any), column -> kind of the columns the
    schema gives a kind (:attr:`symreward.schema.Column.kind`): the ones checked inside SQLite
    (``in_sql``) or the others."""
    out = {}
    for table in schema.TABLES.values():
        kinds = {c.name: c.kind for c in table.columns
                 if c.kind is not None and (c.kind in _CHECKED_IN_SQL_KINDS) == in_sql}
        if kinds:
            out[table.name] = MappingProxyType(kinds)
    return MappingProxyType(out)


#: What each column the analysis reads must hold, per table, as the schema declares it
#: (:mod:`symreward.schema`). Scalars: ``int``, ``int>=0`` and ``int>=1`` (integers at least 0
#: or 1), ``real`` (a finite number below REAL_LIMIT in magnitude), ``text`` and ``operator``
#: (one of :data:`OPERATORS`), with a trailing ``?`` where NULL is allowed. JSON text: ``ids``
#: (a list of 64-bit integers, decoded to a list), ``steps`` (the same, decoded to an int64
#: array), ``object`` (any JSON object) and ``scores`` (an object of numbers as ``real``).
#: ``evaluations.curve_json`` is not read, only checked in SQLite (:data:`CHECKED_IN_SQL`).
COLUMN_KINDS: Mapping[str, Mapping[str, str]] = _kinds(in_sql=False)

#: How a search records where each evaluated tree came from (declared once, by the schema).
OPERATORS = schema.OPERATORS

#: Columns checked without being read into the snapshot (they can dominate the file): per
#: table, column -> kind (:data:`_CHECKED_IN_SQL_KINDS`).
CHECKED_IN_SQL: Mapping[str, Mapping[str, str]] = _kinds(in_sql=True)

#: Columns the analysis reads, per table. A store lacking any of them is not one we can read.
REQUIRED_COLUMNS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {"meta": ("key", "value"), **{t: tuple(kinds) for t, kinds in COLUMN_KINDS.items()}}
)

#: The columns that name a row in error messages, per table.
ROW_KEYS: Mapping[str, tuple[str, ...]] = MappingProxyType({
    "runs": ("run_id",), "evaluations": ("eval_id",), "generations": ("run_id", "generation"),
    "trainings": ("training_id",),
})

#: Where a decoded JSON column goes (the text column is kept as read).
DECODED_AS: Mapping[str, str] = MappingProxyType({
    "config_json": "config", "parent_ids": "parents", "components_json": "components",
    "members_json": "members", "stats_json": "stats",
    "episode_end_steps_json": "episode_end_steps", "episode_lengths_json": "episode_lengths",
})

#: The largest magnitude a stored number may have: far above any fitness or episode length, and
#: far enough below float64's overflow that sums, spreads and plot margins stay finite.
REAL_LIMIT = 1e300

_EXPECTED = MappingProxyType({
    "int": "an integer", "int?": "an integer or NULL",
    "int>=0": "an integer >= 0", "int>=1": "an integer >= 1",
    "operator": f"one of the operators {', '.join(sorted(OPERATORS))}",
    "curve": f"a JSON object of lists of finite numbers (|x| < {REAL_LIMIT:g})",
    "real": f"a finite number (|x| < {REAL_LIMIT:g})", "text": "text", "text?": "text or NULL",
    "ids": "a JSON list of 64-bit integers", "steps": "a JSON list of 64-bit integers",
    "object": "a JSON object", "scores": f"a JSON object of finite numbers (|x| < {REAL_LIMIT:g})",
})

# JSON's own whitespace, and integers of at most 19 digits (those of 19 are checked for int64)
_WS = "[ \t\n\r]*"
_INT = "-?(?:0|[1-9][0-9]{0,18})"
_INT_LIST = f"{_WS}\\[{_WS}(?:{_INT}(?:{_WS},{_WS}{_INT})*)?{_WS}\\]{_WS}"
_INT64 = (-(2**63), 2**63 - 1)


@dataclass(frozen=True)
class Store:
    """One consistent snapshot of a store, as pandas frames: one row per table row, the columns
    in REQUIRED_COLUMNS (curves, returns and metrics are not read), each checked against
    COLUMN_KINDS.

    Attributes:
        path: the file read.
        meta: the ``meta`` table as a mapping.
        runs: ``runs`` rows, ordered by run_id, plus ``config`` (dict) and ``env_spec`` (the
            spec name of the run's environment, from ``env`` and ``config["env_spec"]``; CartPole
            where absent: :func:`analysis.envs.spec_of_config`).
        evaluations: ``evaluations`` rows of the searches' populations ordered by eval_id,
            plus ``group_label`` and ``env_spec`` (from the run), ``parents`` (list of eval_id)
            and ``components`` (dict of fitness components).
        controls: the other ``evaluations`` rows, in the same form: the unshaped baseline on
            each generation's common seeds (operator ``baseline``) and the picks re-scored on
            held-out seeds (``rescore``, parents = the pick).
        generations: ``generations`` rows, plus ``members`` (list of eval_id) and ``stats`` (dict).
        trainings: ``trainings`` rows, plus ``group_label`` and ``env_spec`` (from the run),
            ``episode_end_steps`` and ``episode_lengths`` (1-D int64 arrays of shape
            (n_episodes,)), ``episode_measures`` ((n_episodes,) float64: the lengths, or the
            stored unshaped returns where the environment's measure is the return) and ``eval`` (the
            periodic greedy evaluations, :class:`analysis.curves.EvalPoints`, or None: not
            recorded, e.g. in a store made before they were).
    """

    path: Path
    meta: Mapping[str, str]
    runs: pd.DataFrame
    evaluations: pd.DataFrame
    generations: pd.DataFrame
    trainings: pd.DataFrame
    controls: pd.DataFrame

    @property
    def running_runs(self) -> list[int]:
        """run_ids still marked 'running' when the snapshot was taken."""
        return [int(r) for r in self.runs.loc[self.runs["status"] == "running", "run_id"]]


def open_store(path: str | Path, *, check_integrity: bool = True) -> Store:
    """Read the whole store at ``path`` in one read-only transaction, and validate it.

    Args:
        path: the SQLite file.
        check_integrity: run ``PRAGMA quick_check`` first (reads every page once).

    Raises:
        AnalysisError: the file is missing, not an SQLite database, not a symreward store, of an
            unsupported schema version, corrupt, unreadable where it lies, or holds a value its
            column cannot hold (COLUMN_KINDS).
    """
    path = Path(path)
    if not path.exists():
        raise AnalysisError(f"{path}: no such file")
    if not path.is_file():
        raise AnalysisError(f"{path}: not a file (expected a symreward store, an SQLite file)")
    _refuse_foreign(path)
    uri = read_only_uri(path)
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


def _refuse_foreign(path: Path) -> None:
    """Refuse a non-empty file that does not start with SQLite's header
    (:func:`symreward.store.is_foreign`); an empty file is refused later, as a store without
    tables."""
    if is_foreign(path):
        raise AnalysisError(f"{path}: not an SQLite database, so not a symreward store")


def read_only_uri(path: Path) -> str:
    """The SQLite URI that reads ``path`` without writing anything.

    ``mode=ro`` normally. A WAL database also needs its ``-shm`` (and ``-wal``) file, which SQLite
    creates beside it; in a folder nobody may write to (read-only media, an immutable folder) that
    fails with "unable to open database file", so there the store is opened ``immutable=1``: no
    locks and no side files, which is safe because no writer can change a store there either.
    Immutable mode ignores a ``-wal`` file, so one that holds changes must be read through its
    ``-shm`` file, or the store is refused rather than read without them.

    Raises:
        AnalysisError: the folder is read-only and a non-empty ``-wal`` lies beside the store
            without its ``-shm``.
    """
    real = path.resolve()
    uri = real.as_uri() + "?mode=ro"
    if os.access(real.parent, os.W_OK):
        return uri
    wal, shm = Path(f"{real}-wal"), Path(f"{real}-shm")
    if not (wal.is_file() and wal.stat().st_size > 0):
        return uri + "&immutable=1"
    if shm.is_file():
        return uri  # SQLite reads an existing -wal through an existing -shm, read-only
    raise AnalysisError(
        f"{path}: its write-ahead log {wal.name} holds changes, and SQLite cannot read them in a "
        f"read-only folder without {shm.name}; copy {path.name} with {wal.name} to a writable "
        f"folder and analyse the copy"
    )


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
            needed = (*needed, *CHECKED_IN_SQL.get(table, {}))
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
        eval_texts = _optional_column(conn, tables, "trainings", "eval_json", "training_id")
        return_texts = _optional_column(conn, tables, "trainings", "episode_returns_json",
                                        "training_id")
        bad_curve = _first_bad_curve(conn)
    finally:
        conn.execute("COMMIT")
    runs = _validated(runs, "runs", path)
    runs["env_spec"] = [
        spec_of_config(c, env=e, where=f"{path}: runs.config_json of row run_id={int(r)}").name
        for r, c, e in zip(runs["run_id"], runs["config"], runs["env"])]
    groups = pd.Series(runs["group_label"].to_numpy(), index=runs["run_id"].to_numpy())
    envs = pd.Series(runs["env_spec"].to_numpy(), index=runs["run_id"].to_numpy())
    evaluations = _validated(evaluations, "evaluations", path)
    if bad_curve is not None:
        _refuse_first(np.ones(1, dtype=bool), pd.DataFrame([bad_curve], columns=[
            "eval_id", "curve_json"]), "evaluations", "curve_json", "curve", path)
    evaluations["group_label"] = _group_column(evaluations, groups, "evaluations", path)
    evaluations["env_spec"] = _group_column(evaluations, envs, "evaluations", path)
    side = evaluations["operator"].isin([BASELINE, RESCORE]).to_numpy(dtype=bool)
    controls = evaluations[side].reset_index(drop=True)
    evaluations = evaluations[~side].reset_index(drop=True)
    generations = _validated(generations, "generations", path)
    trainings = _validated(trainings, "trainings", path)
    _check_episodes(trainings, path)
    trainings["group_label"] = _group_column(trainings, groups, "trainings", path)
    trainings["env_spec"] = _group_column(trainings, envs, "trainings", path)
    trainings["episode_measures"] = _episode_measures(return_texts, trainings, path)
    trainings["eval"] = _eval_curves(eval_texts, trainings, path)
    return Store(
        path=path,
        meta=MappingProxyType(meta),
        runs=runs,
        evaluations=evaluations,
        generations=generations,
        trainings=trainings,
        controls=controls,
    )


#: The first evaluation (by eval_id) whose curve_json is not a JSON object of lists of finite
#: numbers, found inside SQLite (CASE evaluates lazily: json_each only sees valid JSON).
_BAD_CURVE_SQL = """
SELECT eval_id, curve_json FROM evaluations WHERE CASE
  WHEN typeof(curve_json) != 'text' OR NOT json_valid(curve_json) THEN 1
  WHEN json_type(curve_json) != 'object' THEN 1
  ELSE EXISTS (SELECT 1 FROM json_each(evaluations.curve_json) AS a
               WHERE a.type != 'array' OR EXISTS (
                   SELECT 1 FROM json_each(a.value) AS b
                   WHERE b.type NOT IN ('integer', 'real') OR NOT abs(b.value) < ?))
END ORDER BY eval_id LIMIT 1
"""


def _first_bad_curve(conn: sqlite3.Connection) -> tuple[Any, Any] | None:
    """``(eval_id, curve_json)`` of the first evaluation whose curve_json is not
    :data:`CHECKED_IN_SQL`'s ``curve``, or None. The curves stay in the file: SQLite's JSON
    functions check them (without them, they are read one by one)."""
    try:
        row = conn.execute(_BAD_CURVE_SQL, (REAL_LIMIT,)).fetchone()
        return None if row is None else (row[0], row[1])
    except sqlite3.OperationalError as exc:
        if "no such function" not in str(exc):
            raise
    for eval_id, text in conn.execute("SELECT eval_id, curve_json FROM evaluations"
                                      " ORDER BY eval_id"):
        value = _loads(text)
        if not (isinstance(value, dict) and all(
                isinstance(v, list) and all(_finite_number(x) for x in v)
                for v in value.values())):
            return eval_id, text
    return None


def _optional_column(conn: sqlite3.Connection, tables: Mapping[str, tuple[str, ...]], table: str,
                     column: str, order: str) -> list[Any] | None:
    """A column added to the schema later (``symreward.store`` adds it on open), in ``order``;
    None where this store predates it."""
    if column not in tables.get(table, ()):
        return None
    return [row[0] for row in conn.execute(f"SELECT {column} FROM {table} ORDER BY {order}")]


def _eval_curves(texts: list[Any] | None, trainings: pd.DataFrame, path: Path) -> list[Any]:
    """``trainings.eval_json`` decoded (analysis.curves.EvalPoints, None where NULL or absent)."""
    from symreward.analysis.curves import parse_eval_curve

    if texts is None:
        return [None] * len(trainings)
    out = []
    for i, text in enumerate(texts):
        try:
            out.append(None if text is None else parse_eval_curve(text))
        except ValueError as exc:
            raise AnalysisError(f"{path}: trainings.eval_json of row "
                                f"{_row(trainings, 'trainings', i)} {exc}") from None
    return out


def _episode_measures(texts: list[Any] | None, trainings: pd.DataFrame, path: Path) -> list[Any]:
    """Per training, the unshaped measure of every episode, (n_episodes,) float64: its lengths
    where its environment's measure is the length (CartPole), else its stored returns
    (``episode_returns_json``, checked: finite numbers, one per episode)."""
    out = []
    for i, (name, lengths) in enumerate(zip(trainings["env_spec"], trainings["episode_lengths"])):
        if spec_named(name).measure == "length":
            out.append(np.asarray(lengths, dtype=np.float64))
            continue
        where = f"{path}: trainings.episode_returns_json of row {_row(trainings, 'trainings', i)}"
        value = None if texts is None else _loads(texts[i])
        if not (isinstance(value, list) and len(value) == len(lengths)
                and all(_finite_number(v) for v in value)):
            raise AnalysisError(f"{where} is not a list of {len(lengths)} finite numbers (one "
                                f"unshaped return per episode, the measure of {name})")
        out.append(np.asarray(value, dtype=np.float64))
    return out


def _select(table: str, order: str) -> str:
    return f"SELECT {', '.join(REQUIRED_COLUMNS[table])} FROM {table} ORDER BY {order}"


def _columns(conn: sqlite3.Connection, table: str) -> tuple[str, ...]:
    quoted = table.replace('"', '""')
    return tuple(row[1] for row in conn.execute(f'PRAGMA table_info("{quoted}")'))


def _frame(conn: sqlite3.Connection, sql: str) -> pd.DataFrame:
    cur = conn.execute(sql)
    columns = [d[0] for d in cur.description]
    return pd.DataFrame.from_records(cur.fetchall(), columns=columns)


# ------------------------------------------------------------------------------- validation
def _validated(frame: pd.DataFrame, table: str, path: Path) -> pd.DataFrame:
    """A copy of one table's frame with every column checked against COLUMN_KINDS: non-NULL
    integers as int64, numbers as float64, JSON columns decoded into their DECODED_AS column.

    Raises:
        AnalysisError: the first row (in the table's order) whose value its column cannot hold.
    """
    out = frame.copy()
    for column, kind in COLUMN_KINDS[table].items():
        if kind in _SCALAR_CHECKS:
            _refuse_first(_SCALAR_CHECKS[kind](frame[column]), frame, table, column, kind, path)
            if kind in _SCALAR_DTYPES:
                out[column] = frame[column].astype(_SCALAR_DTYPES[kind])
        else:
            out[DECODED_AS[column]] = _decode_json(frame, table, column, kind, path)
    if table == "runs":
        out["config"] = [_config_of_today(c) for c in out["config"]]
    twice = out.duplicated(list(ROW_KEYS[table])).to_numpy()
    if twice.any():
        row = _row(out, table, int(np.flatnonzero(twice)[0]))
        raise AnalysisError(f"{path}: {table} holds two rows with {row}; expected one")
    return out


def _config_of_today(config: Any) -> Any:
    """A run's config in today's shape: ``symreward train`` runs stored before their training
    config moved to ``rl`` (the key experiment runs use) kept it under ``config``."""
    if (isinstance(config, dict) and config.get("command") == "train" and "rl" not in config
            and isinstance(config.get("config"), dict)):
        return {**{k: v for k, v in config.items() if k != "config"}, "rl": config["config"]}
    return config


def _bad_int(values: pd.Series, *, nullable: bool) -> np.ndarray:
    """Rows that do not hold an integer (or NULL, when ``nullable``)."""
    kind = values.dtype.kind
    if kind in "iu":
        return np.zeros(len(values), dtype=bool)
    if kind == "f":  # integers mixed with NULLs, or REAL values
        a = values.to_numpy(dtype=float)
        with np.errstate(invalid="ignore"):
            whole = np.isfinite(a) & (a == np.round(a)) & (np.abs(a) < 2.0**63)
        return ~(whole | np.isnan(a)) if nullable else ~whole
    return np.array([not (type(v) is int or (nullable and _is_null(v))) for v in values],
                    dtype=bool)


def _bad_real(values: pd.Series) -> np.ndarray:
    """Rows that do not hold a finite number (NaN can only be a NULL here: SQLite stores no NaN)."""
    kind = values.dtype.kind
    if kind in "iu":
        return np.zeros(len(values), dtype=bool)
    if kind == "f":
        return ~(np.abs(values.to_numpy(dtype=float)) < REAL_LIMIT)  # NaN compares False
    return np.array([not _finite_number(v) for v in values], dtype=bool)


def _bad_text(values: pd.Series, *, nullable: bool) -> np.ndarray:
    """Rows that do not hold text (or NULL, when ``nullable``)."""
    if infer_dtype(values, skipna=True) in ("string", "empty"):
        return np.zeros(len(values), dtype=bool) if nullable else values.isna().to_numpy()
    return np.array([not (isinstance(v, str) or (nullable and _is_null(v))) for v in values],
                    dtype=bool)


def _bad_int_from(values: pd.Series, least: int) -> np.ndarray:
    """Rows that do not hold an integer of at least ``least``."""
    bad = _bad_int(values, nullable=False)
    numbers = pd.to_numeric(values.where(~bad, least), errors="coerce")
    return bad | ~(numbers >= least).to_numpy(dtype=bool)


def _bad_operator(values: pd.Series) -> np.ndarray:
    """Rows that do not hold one of :data:`OPERATORS`."""
    return ~values.map(lambda v: isinstance(v, str) and v in OPERATORS).to_numpy(dtype=bool)


_SCALAR_CHECKS: Mapping[str, Callable[[pd.Series], np.ndarray]] = MappingProxyType({
    "int": lambda v: _bad_int(v, nullable=False),
    "int?": lambda v: _bad_int(v, nullable=True),
    "int>=0": lambda v: _bad_int_from(v, 0),
    "int>=1": lambda v: _bad_int_from(v, 1),
    "real": _bad_real,
    "text": lambda v: _bad_text(v, nullable=False),
    "text?": lambda v: _bad_text(v, nullable=True),
    "operator": _bad_operator,
})
_SCALAR_DTYPES = MappingProxyType({"int": np.int64, "int>=0": np.int64, "int>=1": np.int64,
                                   "real": float})


def _decode_json(frame: pd.DataFrame, table: str, column: str, kind: str, path: Path) -> list[Any]:
    """One JSON column decoded per row, after checking that each row holds a ``kind`` value."""
    texts = frame[column]
    if kind in ("ids", "steps"):
        # one vectorised regex fixes the shape, so decoding can neither fail nor nest
        _refuse_first(~_full_matches(texts, _INT_LIST), frame, table, column, kind, path)
        lists = [json.loads(t) for t in texts]
        long = texts.str.contains("[0-9]{19}", regex=True).to_numpy(dtype=bool)
        beyond = np.array([long[i] and not all(_INT64[0] <= x <= _INT64[1] for x in v)
                           for i, v in enumerate(lists)], dtype=bool)
        _refuse_first(beyond, frame, table, column, kind, path)
        return lists if kind == "ids" else [np.asarray(v, dtype=np.int64) for v in lists]
    values = [_loads(t) for t in texts]
    numbers = kind == "scores"
    bad = np.array([not (isinstance(v, dict) and (not numbers or
                                                  all(map(_finite_number, v.values()))))
                    for v in values], dtype=bool)
    _refuse_first(bad, frame, table, column, kind, path)
    return values


def _full_matches(texts: pd.Series, pattern: str) -> np.ndarray:
    """Rows whose value is text that matches ``pattern`` in full (any other value: False)."""
    if len(texts) == 0:
        return np.zeros(0, dtype=bool)
    if infer_dtype(texts, skipna=False) != "string":
        texts = texts.map(lambda v: v if isinstance(v, str) else "").astype(str)
    return texts.str.fullmatch(pattern).eq(True).to_numpy(dtype=bool)


_MALFORMED = object()


def _loads(text: Any) -> Any:
    """Decoded JSON text, or _MALFORMED (not text, not JSON, or nested too deeply to decode)."""
    if not isinstance(text, str):
        return _MALFORMED
    try:
        return json.loads(text)
    except (ValueError, RecursionError):
        return _MALFORMED


def _finite_number(value: Any) -> bool:
    """An int or float (not a bool) below REAL_LIMIT in magnitude."""
    return type(value) in (int, float) and abs(value) < REAL_LIMIT


def _is_null(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _refuse_first(bad: np.ndarray, frame: pd.DataFrame, table: str, column: str, kind: str,
                  path: Path) -> None:
    """Raise for the first ``bad`` row: its table, key, column, value and what was expected."""
    if not bad.any():
        return
    i = int(np.flatnonzero(bad)[0])
    value = frame[column].iloc[i]
    where = f"{table}.{column} of row {_row(frame, table, i)}"
    expected = _EXPECTED[kind]
    if kind in ("ids", "steps", "object", "scores", "curve") and _loads(value) is _MALFORMED:
        raise AnalysisError(f"{path}: malformed JSON in {where} ({_show(value)}); "
                            f"expected {expected}")
    raise AnalysisError(f"{path}: {where} is {_show(value)}; expected {expected}")


def _row(frame: pd.DataFrame, table: str, i: int) -> str:
    return ", ".join(f"{k}={_show(frame[k].iloc[i], quote=False)}" for k in ROW_KEYS[table])


def _show(value: Any, *, quote: bool = True, limit: int = 60) -> str:
    """A short one-line rendering of a stored value for an error message."""
    if _is_null(value):
        return "NULL"
    if isinstance(value, bytes):
        return f"a {len(value)}-byte blob"
    if isinstance(value, (np.integer, np.floating)):
        value = value.item()
    text = repr(value) if quote or not isinstance(value, (int, float)) else str(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _group_column(
    frame: pd.DataFrame, groups: pd.Series, table: str, path: Path
) -> np.ndarray:
    """The group label of each row's run (``groups``: run_id -> label)."""
    labels = frame["run_id"].map(groups)
    orphans = labels.isna().to_numpy()
    if orphans.any():
        run_id = frame["run_id"].iloc[int(np.flatnonzero(orphans)[0])]
        raise AnalysisError(f"{path}: {table} refers to run {run_id}, which is not in 'runs'")
    return labels.to_numpy(dtype=object)


def _check_episodes(trainings: pd.DataFrame, path: Path) -> None:
    """Each training has one length per episode end, and its end steps never decrease."""
    pairs = zip(trainings["episode_end_steps"], trainings["episode_lengths"], strict=True)
    for i, (ends, lengths) in enumerate(pairs):
        if ends.shape != lengths.shape:
            raise AnalysisError(
                f"{path}: trainings.episode_lengths_json of row "
                f"{_row(trainings, 'trainings', i)} holds {lengths.size} episodes but "
                f"episode_end_steps_json holds {ends.size}; expected one length per episode end")
        if ends.size > 1 and bool(np.any(np.diff(ends) < 0)):
            raise AnalysisError(
                f"{path}: trainings.episode_end_steps_json of row "
                f"{_row(trainings, 'trainings', i)} decreases; expected "
                f"the env step at which each episode ended, in order")
