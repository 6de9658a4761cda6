"""The SQLite store: the schema contract (symreward.schema), WAL, transactions, reuse lookups
(symreward.store)."""

from __future__ import annotations

import hashlib
import json
import sqlite3
from types import SimpleNamespace

import numpy as np
import pytest

from symreward import schema
from symreward.analysis import load
from symreward.store import EvaluationRecord, Store, StoreError

#: sha256 of the statements a new store is created with. SQLite keeps each in sqlite_master
#: verbatim, so a change to this text (even of its line breaks) makes new stores differ from the
#: existing ones of schema version 1: change it only with a new schema version.
CREATE_SQL_SHA256 = "1f740df3daa85c328ecca45596836c9cb07294129fcb5cd36b39734df1691616"


def schema_differences(conn: sqlite3.Connection) -> list[str]:
    """How the tables and indexes of the store behind ``conn`` differ from what
    :mod:`symreward.schema` declares (columns in order, with their types and NOT NULL; every
    index): one line per table or index, none where the store holds the contract."""
    out = []
    for table in schema.TABLES.values():
        have = [(r[1], r[2], bool(r[3])) for r in conn.execute(f"PRAGMA table_info({table.name})")]
        want = [(c.name, c.sql_type, "NOT NULL" in c.constraints) for c in table.columns]
        if have != want:
            out.append(f"{table.name}: holds {have}, declared {want}")
    indexes = dict(conn.execute("SELECT name, sql FROM sqlite_master WHERE type = 'index'"))
    for index in schema.INDEXES:
        if indexes.get(index.name) != index.sql():
            out.append(f"index {index.name}: holds {indexes.get(index.name)!r}")
    return out


def _record(idx: int, key: str, fitness: float, **kw) -> EvaluationRecord:
    base = dict(generation=0, idx=idx, parent_ids=(), operator="init", expr="x",
                canonical_key=key, size=1, depth=0, train_seed=idx,
                curve={"steps": [512], "mean_length": [fitness]},
                components={"performance": fitness}, fitness=fitness, wall_time_s=0.5,
                trained=True)
    base.update(kw)
    return EvaluationRecord(**base)


@pytest.fixture()
def store(tmp_path):
    s = Store.open(tmp_path / "s.db", create=True)
    yield s
    s.close()


def _run(store: Store, fingerprint: str = "fp", seed: int = 42) -> int:
    return store.create_run(kind="evolve", group_label="g", algo="ppo", env="CartPole", seed=seed,
                            config={"runs": 1}, eval_fingerprint=fingerprint)


def test_schema_holds_the_contract_columns_and_meta(store) -> None:
    conn = sqlite3.connect(store.path)
    assert schema_differences(conn) == []
    meta = dict(conn.execute("SELECT key, value FROM meta"))
    assert meta["app"] == "symreward" and meta["schema_version"] == "1"
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_a_new_store_keeps_the_create_statements_as_first_written(store) -> None:
    assert hashlib.sha256(schema.create_sql().encode()).hexdigest() == CREATE_SQL_SHA256
    stored = [sql for (sql,) in sqlite3.connect(store.path).execute(
        "SELECT sql FROM sqlite_master WHERE sql IS NOT NULL ORDER BY rowid")]
    on_open = [i.sql() for i in schema.INDEXES if i.on_open]
    assert stored == [*schema.create_statements(), *on_open]


@pytest.mark.parametrize("change, named", [
    ("ALTER TABLE runs RENAME COLUMN git_sha TO sha", "runs"),
    ("ALTER TABLE trainings DROP COLUMN eval_json", "trainings"),
    ("DROP INDEX runs_by_group", "index runs_by_group"),
])
def test_a_store_off_the_contract_is_named(store, change: str, named: str) -> None:
    conn = sqlite3.connect(store.path)
    conn.execute(change)
    differences = schema_differences(conn)
    assert len(differences) == 1 and differences[0].startswith(f"{named}:"), differences


def test_the_declared_kinds_are_the_ones_the_analysis_checks() -> None:
    assert set(load._EXPECTED) == schema.KINDS
    for table in schema.TABLES.values():
        for col in table.columns:
            assert col.kind is None or col.kind in schema.KINDS, (table.name, col.name)
            if col.kind is not None:  # a kind allows NULL where the column does
                assert col.kind.endswith("?") == col.nullable, (table.name, col.name)
            assert not col.added or col.nullable, (table.name, col.name)  # ADD COLUMN needs it
    assert dict(load.CHECKED_IN_SQL["evaluations"]) == {"curve_json": "curve"}


def test_run_records_versions_and_config(store) -> None:
    run_id = _run(store)
    row = sqlite3.connect(store.path).execute(
        "SELECT kind, group_label, status, config_json, versions_json FROM runs WHERE run_id=?",
        (run_id,)).fetchone()
    assert row[:3] == ("evolve", "g", "running")
    assert json.loads(row[3]) == {"runs": 1}
    versions = json.loads(row[4])
    assert "python" in versions and "numpy" in versions and "deap" in versions


def test_generation_commit_is_atomic(store) -> None:
    run_id = _run(store)
    bad = [_record(0, "k0", 1.0), _record(1, "k1", 2.0, operator="teleport")]
    with pytest.raises(ValueError):
        store.commit_generation(run_id, 0, bad, stats={}, checkpoint={"g": 0})
    conn = sqlite3.connect(store.path)
    assert conn.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0] == 0
    assert conn.execute("SELECT COUNT(*) FROM generations").fetchone()[0] == 0
    assert store.load_checkpoint(run_id) is None


def test_commit_links_batch_reuse_and_checkpoint_sees_ids(store) -> None:
    run_id = _run(store)
    recs = [_record(0, "k0", 1.0), _record(1, "k0", 1.0, trained=False, reused_from_batch=0)]
    ids = store.commit_generation(run_id, 0, recs, stats={"best": 1.0},
                                  checkpoint=lambda ids: {"members": ids})
    conn = sqlite3.connect(store.path)
    assert conn.execute("SELECT reused_from FROM evaluations WHERE eval_id=?",
                        (ids[1],)).fetchone()[0] == ids[0]
    assert json.loads(conn.execute("SELECT members_json FROM generations").fetchone()[0]) == ids
    assert store.load_checkpoint(run_id) == (0, {"members": ids})
    assert store.count_evaluations([run_id]) == (2, 1)


def test_reader_sees_only_committed_generations(store) -> None:
    run_id = _run(store)
    store.commit_generation(run_id, 0, [_record(0, "k0", 1.0)], stats={}, checkpoint=None)
    writer = sqlite3.connect(store.path, isolation_level=None)
    writer.execute("BEGIN IMMEDIATE")
    writer.execute("DELETE FROM evaluations")
    reader = sqlite3.connect(store.path, timeout=1.0)  # opens while the write is in flight
    assert reader.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0] == 1
    writer.execute("ROLLBACK")


def test_find_reusable_takes_earliest_trained_with_same_fingerprint(store) -> None:
    a = _run(store, "fp")
    b = _run(store, "other", seed=43)  # one evolve run per (group, seed)
    ids_a = store.commit_generation(a, 0, [_record(0, "k0", 1.0), _record(1, "k0", 9.0)],
                                    stats={}, checkpoint=None)
    store.commit_generation(b, 0, [_record(0, "k1", 3.0)], stats={}, checkpoint=None)
    found = store.find_reusable("fp", ["k0", "k1"])
    assert set(found) == {"k0"} and found["k0"].eval_id == ids_a[0]
    assert found["k0"].fitness == 1.0
    assert store.find_reusable("fp", ["k0"], run_id=b) == {}
    assert store.best_evaluation([a])["fitness"] == 9.0


def test_not_a_store_is_refused(tmp_path) -> None:
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StoreError, match="not a symreward store"):
        Store.open(junk)
    other = tmp_path / "other.db"
    sqlite3.connect(other).execute("CREATE TABLE t(x)")
    with pytest.raises(StoreError, match="not a symreward store"):
        Store.inspect(other)
    with pytest.raises(StoreError, match="no store"):
        Store.open(tmp_path / "missing.db")
    assert not (tmp_path / "missing.db").exists()


def test_record_trainings_writes_a_train_run(store) -> None:
    res = SimpleNamespace(
        seed=7, total_steps=1024, episode_end_steps=np.array([20, 600]),
        episode_lengths=np.array([20, 145]), episode_returns=np.array([20.0, 145.0]),
        update_metrics={"step": np.array([512, 1024]), "entropy": np.array([0.69, 0.6])},
        steps_to_threshold=None, final_mean_length=82.5)
    run_id = store.record_trainings(group_label="B/none", algo="ppo", env="CartPole",
                                    config={"total_timesteps": 1024}, shaping="none",
                                    results=[res, res])
    conn = sqlite3.connect(store.path)
    kind, status, seed = conn.execute(
        "SELECT kind, status, seed FROM runs WHERE run_id=?", (run_id,)).fetchone()
    assert (kind, status, seed) == ("train", "finished", 7)
    rows = conn.execute("SELECT shaping, episode_lengths_json, metrics_json, steps_to_threshold,"
                        " final_mean_length FROM trainings WHERE run_id=?", (run_id,)).fetchall()
    assert len(rows) == 2
    assert rows[0][0] == "none" and json.loads(rows[0][1]) == [20, 145]
    assert json.loads(rows[0][2])["entropy"] == [0.69, 0.6]
    assert rows[0][3] is None and rows[0][4] == 82.5
