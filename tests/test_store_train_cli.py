"""``symreward train --db PATH --group LABEL`` adds train runs to a study store."""

from __future__ import annotations

import json
import sqlite3

from click.testing import CliRunner

from cli import main


def test_train_runs_land_in_the_store_beside_each_other(tmp_path) -> None:
    db = tmp_path / "study.db"
    runner = CliRunner()
    res = runner.invoke(main, ["train", "--steps", "512", "--seeds", "0-1", "--db", str(db),
                               "--group", "B/none", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["db_run_id"] == 1
    res = runner.invoke(main, ["train", "--steps", "512", "--seeds", "5", "--shaping", "manual",
                               "--db", str(db), "--group", "B/manual"])
    assert res.exit_code == 0, res.output
    conn = sqlite3.connect(db)
    assert conn.execute("SELECT run_id, kind, group_label, status FROM runs").fetchall() == [
        (1, "train", "B/none", "finished"), (2, "train", "B/manual", "finished")]
    rows = conn.execute("SELECT run_id, seed, shaping, total_steps, episode_lengths_json"
                        " FROM trainings ORDER BY training_id").fetchall()
    assert [(r[0], r[1]) for r in rows] == [(1, 0), (1, 1), (2, 5)]
    assert rows[0][2] == "none" and rows[2][2].startswith("sub(1, div(")
    assert rows[0][3] == 512 and sum(json.loads(rows[0][4])) <= 512
    config = json.loads(conn.execute("SELECT config_json FROM runs WHERE run_id=2").fetchone()[0])
    assert config["seeds"] == [5] and config["algo"] == "ppo"


def test_train_refuses_a_file_that_is_not_a_store(tmp_path) -> None:
    db = tmp_path / "notes.db"
    db.write_text("not sqlite")
    res = CliRunner().invoke(main, ["train", "--steps", "512", "--seeds", "0", "--db", str(db)])
    assert res.exit_code == 2 and "not a symreward store" in res.stderr
    assert db.read_text() == "not sqlite"
