"""The SQLite store: schema contract, WAL, transactions, reuse lookups (symreward.store)."""

from __future__ import annotations

import json
import sqlite3
from types import SimpleNamespace

import numpy as np
import pytest

from symreward.store import EvaluationRecord, Store, StoreError

CONTRACT = {
    "meta": ["key", "value"],
    "runs": ["run_id", "kind", "group_label", "algo", "env", "seed", "config_json",
             "versions_json", "git_sha", "status", "created_at", "finished_at"],
    "evaluations": ["eval_id", "run_id", "generation", "idx", "parent_ids", "operator", "expr",
                    "canonical_key", "size", "depth", "train_seed", "curve_json",
                    "components_json", "fitness", "wall_time_s", "trained", "reused_from"],
    "generations": ["run_id", "generation", "members_json", "stats_json"],
    "checkpoints": ["run_id", "generation", "state_json"],
    "trainings": ["training_id", "run_id", "algo", "env", "shaping", "seed", "total_steps",
                  "episode_end_steps_json", "episode_lengths_json", "episode_returns_json",
                  "metrics_json", "steps_to_threshold", "final_mean_length"],
}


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
    for table, columns in CONTRACT.items():
        have = [r[1] for r in conn.execute(f"PRAGMA table_info({table})")]
        assert have[: len(columns)] == columns, table
    meta = dict(conn.execute("SELECT key, value FROM meta"))
    assert meta["app"] == "symreward" and meta["schema_version"] == "1"
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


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
