"""The unshaped baseline beside every result: evolve's summary, inspect and analyze show what no
shaping scored on the same seeds and each best tree's gain (searches with fitness.relative),
say so where no baseline was trained on the same seeds, and where the no-shaping tree ranks."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.search.evaluation import SyntheticResult

SMALL = ["--set", "search.population=6", "--set", "search.generations=2",
         "--set", "training.phases=4", "--set", "fitness.domain=off",
         "--set", "fitness.lambda_const=0"]
PAIRED = ["--set", "fitness.relative=true", "--set", "fitness.seeds=2"]


class Flat:
    """Every tree's curve is flat: ``shaped`` episodes long for any shaping, ``unshaped`` for
    the constant 0 (plus the seed, so seeds differ)."""

    def __init__(self, cfg, *, shaped: int, unshaped: int) -> None:
        self.phase_steps, self.n_phases = cfg.training.phase_steps, cfg.training.phases
        self.shaped, self.unshaped = shaped, unshaped

    def train(self, jobs):
        from symreward.expr import evaluate_numpy

        out = []
        for job in jobs:
            zero = not np.any(evaluate_numpy(job.tree, np.ones((3, 4)) * [[1], [2], [3]]))
            length = (self.unshaped if zero else self.shaped) + job.seed % 7
            ends = (np.arange(self.n_phases, dtype=np.int64) + 1) * self.phase_steps
            out.append(SyntheticResult(job.seed, self.n_phases * self.phase_steps, ends,
                                       np.full(self.n_phases, length, dtype=np.int64), 0.0, 0.0))
        return out

    def close(self) -> None:
        pass


def evolve(monkeypatch, *args, shaped=100, unshaped=50):
    monkeypatch.setattr(evolve_cmd, "_make_evaluator",
                        lambda cfg: Flat(cfg, shaped=shaped, unshaped=unshaped))
    return CliRunner().invoke(main, ["evolve", *SMALL, *args])


def test_default_search_says_no_baseline_was_trained_on_the_same_seeds(tmp_path,
                                                                       monkeypatch) -> None:
    res = evolve(monkeypatch, "--db", str(tmp_path / "s.db"))
    assert res.exit_code == 0, res.output
    line = [ln for ln in res.stdout.splitlines() if ln.strip().startswith("baseline:")]
    assert len(line) == 1 and "no unshaped baseline was trained on the same seeds" in line[0]
    assert "fitness.relative=true" in line[0] and "--shaping none" in line[0]
    best = json.loads(evolve(monkeypatch, "--db", str(tmp_path / "t.db"), "--json").stdout)["best"]
    assert best["baseline"] is None and "fitness.relative=true" in best["baseline_note"]


def _baseline_performance(db, generation: int) -> float:
    conn = sqlite3.connect(db)
    try:
        (text,) = conn.execute("SELECT components_json FROM evaluations WHERE operator = "
                               "'baseline' AND generation = ?", (generation,)).fetchone()
    finally:
        conn.close()
    return json.loads(text)["performance"]


def test_paired_search_shows_the_baseline_and_the_gain(tmp_path, monkeypatch) -> None:
    db = tmp_path / "s.db"
    res = evolve(monkeypatch, "--db", str(db), *PAIRED, "--json")
    assert res.exit_code == 0, res.output
    best = json.loads(res.stdout)["best"]
    info = best["baseline"]
    # the baseline's own row of that generation, on the same common seeds
    assert info["baseline"] == pytest.approx(_baseline_performance(db, best["generation"]))
    assert info["gain"] == pytest.approx(best["fitness"])
    assert info["gain"] == pytest.approx(info["absolute"] - info["baseline"])
    assert info["gain"] > 0 and info["beats"] and info["seeds"] == 2
    text = evolve(monkeypatch, "--db", str(tmp_path / "t.db"), *PAIRED).stdout
    assert f"no shaping scored {info['baseline']:.2f} on the same 2 seeds" in text
    assert "beats it" in text and "does not beat" not in text


def test_a_search_whose_best_does_not_beat_the_baseline_says_so(tmp_path, monkeypatch) -> None:
    res = evolve(monkeypatch, "--db", str(tmp_path / "s.db"), *PAIRED, shaped=40, unshaped=90)
    assert res.exit_code == 0, res.output
    assert "does not beat it" in res.stdout
    assert "the search's best does not beat the unshaped baseline on the same seeds" in res.stdout
    analyzed = CliRunner().invoke(main, ["analyze", str(tmp_path / "s.db"), "--no-semantic",
                                         "--no-simplify"])
    assert "== baseline ==" in analyzed.stdout and "does not beat it" in analyzed.stdout
    assert "the best tree does not beat the unshaped baseline" in analyzed.stdout


def test_inspect_and_analyze_show_the_baseline_of_a_paired_store(tmp_path, monkeypatch) -> None:
    db = tmp_path / "s.db"
    assert evolve(monkeypatch, "--db", str(db), *PAIRED).exit_code == 0
    out = CliRunner().invoke(main, ["inspect", str(db), "--best", "2", "--no-simplify"]).stdout
    assert out.count("baseline:   no shaping scored") == 2
    assert "no unshaped baseline was trained" not in out
    data = json.loads(CliRunner().invoke(main, ["inspect", str(db), "--json"]).stdout)
    assert data["baseline_note"] is None and data["best"][0]["baseline"]["seeds"] == 2
    report = json.loads(CliRunner().invoke(main, ["analyze", str(db), "--json", "--no-semantic",
                                                  "--no-simplify"]).stdout)
    assert report["baseline"]["trained"] and report["baseline"]["note"] is None
    (run,) = report["baseline"]["runs"]
    assert run["gain"] == pytest.approx(run["fitness"])
    assert report["best_expressions"][0]["gain"] == pytest.approx(
        report["best_expressions"][0]["fitness"])


def test_analyze_of_an_unpaired_store_says_how_to_get_a_baseline(tmp_path, monkeypatch) -> None:
    db = tmp_path / "s.db"
    assert evolve(monkeypatch, "--db", str(db)).exit_code == 0
    out = CliRunner().invoke(main, ["analyze", str(db), "--no-semantic", "--no-simplify"]).stdout
    assert "baseline: no unshaped baseline was trained on the same seeds" in out
    assert "== baseline ==" not in out


def _zero_store(path):
    """abs(theta) ranked first; 0 and sub(x, x), the same function, evaluated below it."""
    from analysis_fixtures import add_evaluation, add_generation, add_run, create_store
    from symreward.canonical import canonical_key
    from symreward.expr import parse_expr

    conn = create_store(path)
    run = add_run(conn, group="default", seed=42)
    rows = [("abs(theta)", 900.0), ("mul(x, theta)", 850.0), ("0", 800.0),
            ("sub(x, x)", 700.0), ("neg(v)", 100.0)]
    ids = [add_evaluation(conn, run, generation=0, idx=i, expr=e, fitness=f,
                          canonical_key=canonical_key(parse_expr(e)))
           for i, (e, f) in enumerate(rows)]
    add_generation(conn, run, 0, ids)
    conn.commit()
    conn.close()
    return path


def test_inspect_shows_where_the_no_shaping_tree_ranks(tmp_path) -> None:
    db = _zero_store(tmp_path / "z.db")
    out = CliRunner().invoke(main, ["inspect", str(db), "--best", "1", "--no-simplify"]).stdout
    line = [ln for ln in out.splitlines() if ln.startswith("no shaping")]
    assert len(line) == 1
    assert "here 0): rank 3 of 4 distinct trees, fitness 800" in line[0]
    assert "2 distinct trees scored higher, so it is not among those listed" in line[0]
    data = json.loads(CliRunner().invoke(main, ["inspect", str(db), "--json"]).stdout)
    (zero,) = data["no_shaping"]
    assert (zero["rank"], zero["of"], zero["n_evaluations"]) == (3, 4, 2)  # 0 and sub(x, x)
    out = CliRunner().invoke(main, ["analyze", str(db), "--no-semantic", "--no-simplify"]).stdout
    assert "== no shaping rank ==" in out


def test_inspect_says_when_the_no_shaping_tree_was_not_evaluated(tmp_path, monkeypatch) -> None:
    db = tmp_path / "s.db"
    assert evolve(monkeypatch, "--db", str(db)).exit_code == 0
    out = CliRunner().invoke(main, ["inspect", str(db), "--no-simplify"]).stdout
    assert "no shaping (the tree 0 or an equivalent): not evaluated" in out
