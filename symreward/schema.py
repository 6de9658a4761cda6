"""The schema of a symreward store, declared once: every table, column and index of the file.

Everything else derives from :data:`TABLES` and :data:`INDEXES`:

* :mod:`symreward.store` creates a new store with :func:`create_statements`, adds the
  :func:`added_columns` to an older store and creates the ``on_open`` indexes when a writer
  opens it;
* :mod:`analysis.load` checks every column whose :attr:`Column.kind` is set, as that kind says;
* ``tests/test_store_schema.py`` checks a real store's tables against the declaration.

SQLite keeps each ``CREATE`` statement in ``sqlite_master`` verbatim, so the statements are
generated exactly as schema version 1 first wrote them, line breaks included
(:attr:`Table.layout`): a new store's ``sqlite_master`` is byte for byte that of older ones.

Additions over the first version:

* ``runs.eval_fingerprint`` (TEXT, NULL for ``train`` runs): :func:`symreward.canonical.
  evaluation_fingerprint` of the run, so equivalent trees reuse results across runs;
* indexes ``evaluations_by_key`` and ``runs_by_group``, and the unique ``runs_unique_seed`` (one
  evolve/random run per group and seed; added to older stores by their next writer);
* ``trainings.eval_json`` (added to older stores by their next writer; NULL there);
* ``meta`` rows ``created_at``.

This module imports nothing from symreward: it is the lowest layer of the store.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from types import MappingProxyType

__all__ = [
    "APP",
    "SCHEMA_VERSION",
    "BASELINE",
    "RESCORE",
    "OPERATORS",
    "KINDS",
    "Column",
    "Table",
    "Index",
    "TABLES",
    "INDEXES",
    "create_statements",
    "create_sql",
    "added_columns",
]

#: ``meta`` rows ``app`` and ``schema_version`` of every store.
APP = "symreward"
SCHEMA_VERSION = "1"

#: Operators of rows that are not members of a search's population: the unshaped baseline
#: trained on a generation's common seeds (``fitness.relative``; ``idx`` = the population size),
#: and a run's picks re-scored on held-out seeds after its last generation (``search.
#: rescore_top``; generation = the run's generations, ``parent_ids`` the pick's eval_id).
BASELINE, RESCORE = "baseline", "rescore"
#: What ``evaluations.operator`` may hold: how a search made each evaluated tree.
OPERATORS = frozenset(
    {"init", "seed", "crossover", "mutation", "crossover+mutation", "copy", "elite", "random",
     BASELINE, RESCORE}
)

#: The kinds of value a reader checks a column for (:attr:`Column.kind`; the checks are
#: :mod:`analysis.load`'s). Scalars: ``int``, ``int>=0``, ``int>=1``, ``real`` (a finite number),
#: ``text`` and ``operator`` (one of :data:`OPERATORS`), with a trailing ``?`` where NULL is
#: allowed. JSON text: ``ids`` and ``steps`` (lists of 64-bit integers), ``object`` (a JSON
#: object), ``scores`` (an object of finite numbers) and ``curve`` (an object of lists of finite
#: numbers).
KINDS = frozenset(
    {"int", "int?", "int>=0", "int>=1", "real", "text", "text?", "operator",
     "ids", "steps", "object", "scores", "curve"}
)


@dataclass(frozen=True)
class Column:
    """One column of a table.

    Attributes:
        name: the column's name.
        sql_type: its declared type: ``INTEGER``, ``REAL`` or ``TEXT``.
        constraints: the rest of its definition (``NOT NULL``, ``PRIMARY KEY``,
            ``REFERENCES ...``), or ``""``.
        kind: what a reader checks every row of it holds (one of :data:`KINDS`), or None where
            the analysis does not check it.
        added: added to the table after schema version 1 was first written: a writer adds it
            (``ALTER TABLE ... ADD COLUMN``, so it must be nullable) to an older store on open,
            whose old rows keep NULL there (= not recorded).
    """

    name: str
    sql_type: str
    constraints: str = ""
    kind: str | None = None
    added: bool = False

    @property
    def sql(self) -> str:
        """The column's definition in ``CREATE TABLE``, e.g. ``seed INTEGER NOT NULL``."""
        return " ".join(part for part in (self.name, self.sql_type, self.constraints) if part)

    @property
    def nullable(self) -> bool:
        """Whether the column may hold NULL (an ``INTEGER PRIMARY KEY`` is the rowid: never)."""
        return "NOT NULL" not in self.constraints and "PRIMARY KEY" not in self.constraints


def _col(definition: str, kind: str | None = None, *, added: bool = False) -> Column:
    """A :class:`Column` from its SQL definition (``name TYPE constraints...``)."""
    name, sql_type, *constraints = definition.split(maxsplit=2)
    return Column(name, sql_type, constraints[0] if constraints else "", kind, added)


@dataclass(frozen=True)
class Table:
    """One table: its columns (in order) and table constraints.

    Attributes:
        name: the table's name.
        columns: its columns, in their order in the file.
        constraints: table constraints after the columns, e.g. ``UNIQUE(run_id, idx)``.
        layout: how many definitions (columns, then constraints) each line of its ``CREATE
            TABLE`` statement holds, as first written (``()``: one line); only the text that
            ``sqlite_master`` keeps depends on it.
    """

    name: str
    columns: tuple[Column, ...]
    constraints: tuple[str, ...] = ()
    layout: tuple[int, ...] = ()

    @property
    def column_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)

    def column(self, name: str) -> Column:
        """The column called ``name``.

        Raises:
            KeyError: the table has none.
        """
        for col in self.columns:
            if col.name == name:
                return col
        raise KeyError(f"{self.name}.{name}")

    @property
    def sql(self) -> str:
        """The table's ``CREATE TABLE`` statement (without ``;``), as ``sqlite_master`` keeps it."""
        items = [c.sql for c in self.columns] + list(self.constraints)
        counts = self.layout or (len(items),)
        if sum(counts) != len(items):
            raise ValueError(f"layout of {self.name} covers {sum(counts)} of {len(items)} items")
        lines, start = [], 0
        for n in counts:
            lines.append(", ".join(items[start:start + n]))
            start += n
        return f"CREATE TABLE {self.name}(" + ",\n     ".join(lines) + ")"


@dataclass(frozen=True)
class Index:
    """One index.

    Attributes:
        name, table, columns: what it indexes.
        unique: a ``UNIQUE`` index.
        where: the condition of a partial index, or None.
        on_open: made by every writer when it opens the store (``IF NOT EXISTS``), not by the
            statements that create a store, so older stores get it too; a unique one that an
            older store's rows already violate is left out, and that store works without it.
    """

    name: str
    table: str
    columns: tuple[str, ...]
    unique: bool = False
    where: str | None = None
    on_open: bool = False

    def sql(self, *, if_not_exists: bool = False) -> str:
        """The ``CREATE INDEX`` statement; without ``if_not_exists``, as ``sqlite_master``
        keeps it."""
        head = "CREATE UNIQUE INDEX" if self.unique else "CREATE INDEX"
        if if_not_exists:
            head += " IF NOT EXISTS"
        text = f"{head} {self.name} ON {self.table}({', '.join(self.columns)})"
        return text if self.where is None else f"{text} WHERE {self.where}"


_TABLES = (
    Table("meta", (_col("key TEXT PRIMARY KEY"), _col("value TEXT"))),
    Table("runs", (
        _col("run_id INTEGER PRIMARY KEY", "int"),
        _col("kind TEXT NOT NULL", "text"),
        _col("group_label TEXT NOT NULL", "text"),
        _col("algo TEXT NOT NULL", "text"),
        _col("env TEXT NOT NULL", "text"),
        _col("seed INTEGER NOT NULL", "int"),
        _col("config_json TEXT NOT NULL", "object"),
        _col("versions_json TEXT NOT NULL"),
        _col("git_sha TEXT", "text?"),
        _col("status TEXT NOT NULL", "text"),
        _col("created_at TEXT NOT NULL", "text"),
        _col("finished_at TEXT", "text?"),
        _col("eval_fingerprint TEXT"),
    ), layout=(2, 4, 3, 1, 2, 1)),
    Table("evaluations", (
        _col("eval_id INTEGER PRIMARY KEY", "int"),
        _col("run_id INTEGER NOT NULL REFERENCES runs(run_id)", "int"),
        _col("generation INTEGER NOT NULL", "int"),
        _col("idx INTEGER NOT NULL", "int"),
        _col("parent_ids TEXT NOT NULL", "ids"),
        _col("operator TEXT NOT NULL", "operator"),
        _col("expr TEXT NOT NULL", "text"),
        _col("canonical_key TEXT NOT NULL", "text"),
        _col("size INTEGER NOT NULL", "int>=1"),
        _col("depth INTEGER NOT NULL", "int>=0"),
        _col("train_seed INTEGER NOT NULL", "int"),
        _col("curve_json TEXT NOT NULL", "curve"),
        _col("components_json TEXT NOT NULL", "scores"),
        _col("fitness REAL NOT NULL", "real"),
        _col("wall_time_s REAL NOT NULL", "real"),
        _col("trained INTEGER NOT NULL", "int"),
        _col("reused_from INTEGER", "int?"),
    ), constraints=("UNIQUE(run_id, generation, idx)",),
        layout=(2, 2, 1, 1, 1, 3, 1, 1, 1, 2, 1, 1, 1)),
    Table("generations", (
        _col("run_id INTEGER NOT NULL", "int"),
        _col("generation INTEGER NOT NULL", "int"),
        _col("members_json TEXT NOT NULL", "ids"),
        _col("stats_json TEXT NOT NULL", "object"),
    ), constraints=("PRIMARY KEY(run_id, generation)",), layout=(2, 1, 1, 1)),
    Table("checkpoints", (
        _col("run_id INTEGER PRIMARY KEY"),
        _col("generation INTEGER NOT NULL"),
        _col("state_json TEXT NOT NULL"),
    )),
    Table("trainings", (
        _col("training_id INTEGER PRIMARY KEY", "int"),
        _col("run_id INTEGER NOT NULL REFERENCES runs(run_id)", "int"),
        _col("algo TEXT NOT NULL", "text"),
        _col("env TEXT NOT NULL", "text"),
        _col("shaping TEXT NOT NULL", "text"),
        _col("seed INTEGER NOT NULL", "int"),
        _col("total_steps INTEGER NOT NULL", "int"),
        _col("episode_end_steps_json TEXT NOT NULL", "steps"),
        _col("episode_lengths_json TEXT NOT NULL", "steps"),
        _col("episode_returns_json TEXT NOT NULL"),  # checked by the analysis where it reads it
        _col("metrics_json TEXT NOT NULL"),
        _col("steps_to_threshold INTEGER", "int?"),
        _col("final_mean_length REAL NOT NULL", "real"),
        _col("eval_json TEXT", added=True),  # EvalCurve.to_json, or NULL: not recorded
    ), layout=(2, 3, 2, 2, 2, 2, 1)),
)

#: Every table, by name, in the order a new store creates them.
TABLES: Mapping[str, Table] = MappingProxyType({t.name: t for t in _TABLES})

#: Every index, in the order a new store gets them.
INDEXES: tuple[Index, ...] = (
    Index("evaluations_by_key", "evaluations", ("canonical_key", "trained")),
    Index("runs_by_group", "runs", ("kind", "group_label")),
    # one evolve/random run per (kind, group, seed); train runs of a group may repeat seeds
    Index("runs_unique_seed", "runs", ("kind", "group_label", "seed"), unique=True,
          where="kind IN ('evolve', 'random')", on_open=True),
)


def create_statements() -> Iterator[str]:
    """The statements (without ``;``) that create the tables and the indexes that are not
    ``on_open`` in an empty file, in order."""
    for table in TABLES.values():
        yield table.sql
    for index in INDEXES:
        if not index.on_open:
            yield index.sql()


def create_sql() -> str:
    """:func:`create_statements` as one script: each statement on its own lines, ended by
    ``;``."""
    return "\n" + "".join(f"{statement};\n" for statement in create_statements())


def added_columns() -> Iterator[tuple[str, Column]]:
    """``(table, column)`` of each column added after schema version 1 was first written."""
    for table in TABLES.values():
        for col in table.columns:
            if col.added:
                yield table.name, col
