"""`symreward inspect` and `symreward analyze` on crafted and read-only stores (issue 11).

A crafted column value must stop both commands before any analysis with one ``Error:`` line that
names the table, the row, the column and what was expected (exit code 2), never a traceback, and
nothing may be written. A store on read-only media (here: a folder made immutable with
``chattr +i``, which binds root too) must be analysed without SQLite creating anything beside it.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

import analysis_fixtures as F
from symreward.analysis.commands import analyze, inspect_cmd


FAST = ["--no-simplify", "--no-semantic", "--resamples", "100"]
DEEP_LIST = "[" * 5000 + "]" * 5000
DEEP_OBJECT = '{"a": ' * 5000 + "1" + "}" * 5000


def base_store(path: Path, schema: str = F.SCHEMA_SQL) -> Path:
    """Run 1 (evolve): evaluations 1-3 in generation 0; run 2 (train): training 1."""
    conn = sqlite3.connect(path)
    conn.executescript(schema)
    conn.executemany("INSERT INTO meta(key, value) VALUES (?, ?)",
                     [("app", "symreward"), ("schema_version", "1")])
    evolve = F.add_run(conn, kind="evolve", group="A1-0")
    ids = [F.add_evaluation(conn, evolve, generation=0, idx=i, expr=e, fitness=f)
           for i, (e, f) in enumerate([("x", 1.0), ("mul(theta, theta)", 3.0), ("sub(x, x)", 2.0)])]
    F.add_generation(conn, evolve, 0, ids)
    train = F.add_run(conn, kind="train", group="ppo/none")
    F.add_training(conn, train, seed=0, total_steps=3000, steps_to_threshold=None)
    conn.commit()
    conn.close()
    return path


class SQL(str):
    """A crafted value spliced into the UPDATE as an SQL literal (a blob, an overflowing REAL)."""


EVAL = ("evaluations", "eval_id = 2", "eval_id=2")
RUN = ("runs", "run_id = 1", "run_id=1")
GEN = ("generations", "run_id = 1 AND generation = 0", "run_id=1, generation=0")
TRAIN = ("trainings", "training_id = 1", "training_id=1")

#: case -> ((table, WHERE, the row as the message names it), {column: value}, what is expected).
#: Values are bound as parameters unless SQL; the message names the last column set.
CRAFTED = {
    "parents not ids": (EVAL, {"parent_ids": '["x"]'}, "a JSON list of 64-bit integers"),
    "parents an object": (EVAL, {"parent_ids": '{"a": 1}'}, "a JSON list of 64-bit integers"),
    "parents nested": (EVAL, {"parent_ids": "[[1], 2]"}, "a JSON list of 64-bit integers"),
    "parents deeply nested": (EVAL, {"parent_ids": DEEP_LIST}, "a JSON list of 64-bit integers"),
    "components a list": (EVAL, {"components_json": "[1,2]"}, "a JSON object of finite numbers"),
    "components text": (EVAL, {"components_json": '{"performance": "high"}'},
                        "a JSON object of finite numbers"),
    "components NaN": (EVAL, {"components_json": '{"performance": NaN}'},
                       "a JSON object of finite numbers"),
    "components deeply nested": (EVAL, {"components_json": DEEP_OBJECT},
                                 "a JSON object of finite numbers"),
    "fitness text": (EVAL, {"fitness": "abc"}, "a finite number"),
    "fitness inf": (EVAL, {"fitness": SQL("1e999")}, "a finite number"),
    "fitness near overflow": (EVAL, {"fitness": 1e308}, "a finite number (|x| < 1e+300)"),
    "size text": (EVAL, {"size": "big"}, "an integer"),
    "depth fractional": (EVAL, {"depth": 1.5}, "an integer"),
    "generation text": (EVAL, {"generation": "g"}, "an integer"),
    "expr a blob": (EVAL, {"expr": SQL("x'00ff'")}, "text"),
    "config malformed": (RUN, {"config_json": "{oops"}, "a JSON object"),
    "config a list": (RUN, {"config_json": "[1]"}, "a JSON object"),
    "run seed text": (RUN, {"seed": "abc"}, "an integer"),
    "members not ids": (GEN, {"members_json": '["x"]'}, "a JSON list of 64-bit integers"),
    "generation stats a list": (GEN, {"stats_json": "[]"}, "a JSON object"),
    "episode lengths strings": (TRAIN, {"episode_lengths_json": '["10", "20"]'},
                                "a JSON list of 64-bit integers"),
    "episode ends an object": (TRAIN, {"episode_end_steps_json": '{"a": 1}'},
                               "a JSON list of 64-bit integers"),
    "episode lengths too few": (TRAIN, {"episode_lengths_json": "[10]"},
                                "one length per episode end"),
    "episode ends decrease": (TRAIN, {"episode_lengths_json": "[10, 10, 10]",
                                      "episode_end_steps_json": "[30, 20, 10]"},
                              "the env step at which each episode ended, in order"),
    "episode ends beyond int64": (TRAIN, {"episode_lengths_json": "[10]",
                                          "episode_end_steps_json": "[9999999999999999999]"},
                                  "a JSON list of 64-bit integers"),
    "total steps text": (TRAIN, {"total_steps": "abc"}, "an integer"),
    "final length text": (TRAIN, {"final_mean_length": "abc"}, "a finite number"),
    "final length -inf": (TRAIN, {"final_mean_length": SQL("-1e999")}, "a finite number"),
    "steps to threshold text": (TRAIN, {"steps_to_threshold": "soon"}, "an integer or NULL"),
}


def craft(path: Path, table: str, where: str, values: dict[str, Any]) -> None:
    conn = sqlite3.connect(path)
    sets = ", ".join(f"{c} = {v if isinstance(v, SQL) else '?'}" for c, v in values.items())
    params = [v for v in values.values() if not isinstance(v, SQL)]
    assert conn.execute(f"UPDATE {table} SET {sets} WHERE {where}", params).rowcount == 1
    conn.commit()
    conn.close()


def refused(result: Any, *fragments: str) -> str:
    """The command stopped with exit 2 and exactly one ``Error:`` line holding ``fragments``."""
    assert result.exit_code == 2, (result.output, repr(result.exception))
    assert isinstance(result.exception, SystemExit)  # no traceback escaped
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


@pytest.mark.parametrize("case", list(CRAFTED), ids=list(CRAFTED))
def test_crafted_column_is_one_error_line_from_inspect_and_analyze(tmp_path: Path,
                                                                   case: str) -> None:
    (table, where, row), values, expected = CRAFTED[case]
    db = base_store(tmp_path / "s.db")
    craft(db, table, where, values)
    column = list(values)[-1]  # the column the message names
    fragments = (f"{table}.{column} of row {row}", f"expected {expected}")
    refused(CliRunner().invoke(inspect_cmd, [str(db)]), *fragments)
    tex, figs = tmp_path / "tex", tmp_path / "figs"
    args = [str(db), "--stats", "--latex", str(tex), "--figures", str(figs), "--json", *FAST]
    result = CliRunner().invoke(analyze, args)
    refused(result, *fragments)
    assert result.stdout == "" and not tex.exists() and not figs.exists()


def test_error_line_shows_the_value_it_refused(tmp_path: Path) -> None:
    db = base_store(tmp_path / "s.db")
    craft(db, "evaluations", "eval_id = 3", {"fitness": "abc"})
    line = refused(CliRunner().invoke(inspect_cmd, [str(db)]))
    assert line == (f"Error: {db}: evaluations.fitness of row eval_id=3 is 'abc'; "
                    f"expected a finite number (|x| < 1e+300)")


def test_a_run_listed_twice_is_refused_not_merged(tmp_path: Path) -> None:
    # a store written by something else may lack the schema's keys; labels must not be guessed
    schema = F.SCHEMA_SQL.replace("run_id INTEGER PRIMARY KEY", "run_id INTEGER")
    db = base_store(tmp_path / "s.db", schema=schema)
    conn = sqlite3.connect(db)
    conn.execute("UPDATE runs SET run_id = rowid")  # no longer an alias of the rowid
    conn.execute("INSERT INTO runs SELECT 1, kind, 'B', algo, env, seed, config_json,"
                 " versions_json, git_sha, status, created_at, finished_at FROM runs"
                 " WHERE run_id = 1")
    conn.commit()
    conn.close()
    refused(CliRunner().invoke(analyze, [str(db), *FAST]), "runs holds two rows with run_id=1")


# ------------------------------------------------------------------------ read-only archives
@contextmanager
def immutable(folder: Path) -> Iterator[None]:
    """``folder`` made immutable (nothing can be created, renamed or removed in it, even by
    root), or the test skipped where chattr is unavailable or the filesystem refuses it."""
    if shutil.which("chattr") is None:
        pytest.skip("chattr is not installed")
    made = subprocess.run(["chattr", "+i", str(folder)], capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"cannot make a folder immutable here: {made.stderr.strip()}")
    try:
        yield
    finally:
        subprocess.run(["chattr", "-i", str(folder)], check=True)


def listing(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_wal_store_in_a_read_only_folder_is_analysed_without_writing(tmp_path: Path) -> None:
    archive = tmp_path / "archive"
    archive.mkdir()
    db = base_store(archive / "s.db")
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA journal_mode=WAL").fetchone() == ("wal",)
    before = listing(archive)
    assert list(before) == ["s.db"]
    with immutable(archive):
        with pytest.raises(PermissionError):
            (archive / "probe").touch()  # really read-only, for root too
        out = CliRunner().invoke(inspect_cmd, [str(db), "--no-simplify"])
        assert out.exit_code == 0, out.output
        assert "raw:        mul(theta, theta)" in out.output
        result = CliRunner().invoke(analyze, [str(db), "--stats", *FAST])
        assert result.exit_code == 0, result.output
        assert "2 runs, 3 evaluations, 1 training," in result.output
        assert listing(archive) == before  # no -shm, no -wal, the store byte for byte


def pending_wal_copy(tmp_path: Path) -> Path:
    """A copy, taken while its writer was open, of a WAL store whose last commit (run 'late')
    is only in the -wal file; the copy's folder holds s.db, s.db-shm and s.db-wal."""
    source = tmp_path / "live"
    source.mkdir()
    db = base_store(source / "s.db")
    writer = sqlite3.connect(db)
    writer.execute("PRAGMA journal_mode=WAL")
    writer.execute("PRAGMA wal_autocheckpoint=0")
    late = F.add_run(writer, group="late")
    F.add_evaluation(writer, late, generation=0, idx=0, expr="neg(abs(omega))", fitness=9.0)
    writer.commit()
    copy = tmp_path / "archive"
    shutil.copytree(source, copy)
    writer.close()
    assert sorted(p.name for p in copy.iterdir()) == ["s.db", "s.db-shm", "s.db-wal"]
    return copy / "s.db"


def test_read_only_folder_with_pending_wal_is_read_whole_or_refused(tmp_path: Path) -> None:
    db = pending_wal_copy(tmp_path)
    with immutable(db.parent):  # with its -shm: the commits in the -wal are read
        out = CliRunner().invoke(inspect_cmd, [str(db), "--no-simplify", "--best", "1"])
        assert out.exit_code == 0 and "neg(abs(omega))" in out.output, out.output
    os.remove(f"{db}-shm")
    before = listing(db.parent)
    with immutable(db.parent):  # without it they cannot be read: refused, not silently dropped
        refused(CliRunner().invoke(inspect_cmd, [str(db), "--no-simplify"]),
                f"{db}: its write-ahead log s.db-wal holds changes", "copy s.db with s.db-wal")
        refused(CliRunner().invoke(analyze, [str(db), *FAST]), "s.db-wal")
        assert listing(db.parent) == before


# ------------------------------------------------------------------------ output folders
def test_output_folder_that_cannot_be_created_is_one_error_line(tmp_path: Path) -> None:
    db = base_store(tmp_path / "s.db")
    (tmp_path / "notes").write_text("a file, not a folder\n")
    result = CliRunner().invoke(analyze, [str(db), "--latex", str(tmp_path / "notes" / "tex"),
                                          *FAST])
    line = refused(result, "--latex", "notes/tex: cannot create the folder")
    assert result.stdout == "", line


def test_output_folder_that_cannot_be_written_is_one_error_line(tmp_path: Path) -> None:
    db = base_store(tmp_path / "s.db")
    figs = tmp_path / "figs"
    figs.mkdir()
    with immutable(figs):
        result = CliRunner().invoke(analyze, [str(db), "--figures", str(figs), *FAST])
    refused(result, f"--figures {figs}: cannot write {figs}/")
