"""Selection on signal: candidates of a generation share their seeds (common random numbers)
with the unshaped baseline, the selection score is the paired gain over it, and a run's picks
are re-scored on seeds the search never used (symreward.search.scoring, .loop, .seeds).

A synthetic evaluator stands in for training (its curves depend on the tree and the seed), so
these run in seconds; the recording wrapper shows which seeds each tree trained on."""

from __future__ import annotations

import json
import sqlite3
from collections import defaultdict
from pathlib import Path

import pytest
from click.testing import CliRunner

import test_backends_support as S
from cli import main
from symreward.canonical import evaluation_fingerprint
from symreward.search import SyntheticEvaluator, run_study
from symreward.search.seeds import common_seeds, train_seed

PAIRED = ("fitness.seeds=3", "fitness.relative=true")
RESCORE = ("search.rescore_top=2", "search.rescore_seeds=4")


class Recording(SyntheticEvaluator):
    """A synthetic evaluator that records every (expr, seed) it trains, batch by batch;
    ``fail_after``: raise instead of training once that many batches were trained."""

    def __init__(self, cfg, *, fail_after: int | None = None) -> None:
        super().__init__(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)
        self.jobs: list[list[tuple[str, int]]] = []
        self.fail_after = fail_after

    def train(self, jobs):
        from symreward.expr import to_prefix

        if self.fail_after is not None and len(self.jobs) >= self.fail_after:
            raise RuntimeError("killed")
        self.jobs.append([(to_prefix(j.tree), j.seed) for j in jobs])
        return super().train(jobs)


def _study(tmp_path: Path, *overrides: str, evaluator=None, resume: bool = False,
           db: Path | None = None):
    cfg = S.small_config("runs=1", *overrides)
    db = db or tmp_path / "s.db"
    evaluator = evaluator or Recording(cfg)
    result = run_study(cfg, db, kind="evolve", evaluator=evaluator, resume=resume)
    return cfg, db, evaluator, result


def _rows(db: Path, where: str = "1") -> list[dict]:
    conn = sqlite3.connect(db)
    conn.row_factory = sqlite3.Row
    rows = [dict(r) for r in conn.execute(f"SELECT * FROM evaluations WHERE {where} "
                                          "ORDER BY eval_id")]
    conn.close()
    for r in rows:
        r["curve"], r["components"] = json.loads(r["curve_json"]), json.loads(r["components_json"])
    return rows


def test_every_candidate_of_a_generation_and_the_baseline_train_on_the_same_seeds(tmp_path):
    cfg, db, rec, _ = _study(tmp_path, *PAIRED)
    run_seed = cfg.seed_base
    for generation, batch in enumerate(rec.jobs):
        seeds_of = defaultdict(list)
        for expr, seed in batch:
            seeds_of[expr].append(seed)
        shared = common_seeds(run_seed, generation, 3)
        assert "0" in seeds_of  # the unshaped baseline, trained in the same batch
        assert all(seeds == shared for seeds in seeds_of.values()), seeds_of
    baselines = _rows(db, "operator = 'baseline'")
    assert [b["generation"] for b in baselines] == list(range(cfg.search.generations))
    assert all(b["idx"] == cfg.search.population and b["expr"] == "0" for b in baselines)


def test_the_stored_fitness_is_the_paired_gain_over_the_baseline(tmp_path):
    cfg, db, _, _ = _study(tmp_path, *PAIRED)
    f = cfg.fitness
    members = _rows(db, "operator NOT IN ('baseline', 'rescore') AND trained = 1")
    assert members
    for r in members:
        c, curve = r["components"], r["curve"]
        diffs = [a - b for a, b in zip(curve["seed_scores"], curve["baseline_scores"])]
        penalty = f.lambda_domain * c["domain"] + f.lambda_const * c["const"]
        assert curve["seeds"] == common_seeds(cfg.seed_base, r["generation"], 3)
        assert c["seeds"] == 3
        assert r["fitness"] == pytest.approx(sum(diffs) / 3 - penalty)
        assert c["relative"] == r["fitness"]
        assert c["absolute"] == pytest.approx(sum(curve["seed_scores"]) / 3 - penalty)
        assert c["relative_se"] >= 0 and c["absolute_se"] >= 0


def test_generation_stats_leave_the_baseline_out_and_count_the_trainings(tmp_path):
    cfg, db, rec, _ = _study(tmp_path, *PAIRED)
    conn = sqlite3.connect(db)
    for (gen, members, stats), batch in zip(conn.execute(
            "SELECT generation, members_json, stats_json FROM generations ORDER BY generation"),
            rec.jobs):
        stats, members = json.loads(stats), json.loads(members)
        assert len(members) == cfg.search.population  # the baseline row is not a member
        assert stats["trainings"] == len(batch)
        assert stats["env_steps"] == len(batch) * cfg.training.total_timesteps
        assert stats["trained"] + stats["reused"] == cfg.search.population


def test_the_defaults_train_one_seed_per_candidate_as_before(tmp_path):
    cfg, db, rec, _ = _study(tmp_path)
    assert all(len(batch) <= cfg.search.population for batch in rec.jobs)  # no baseline
    first = _rows(db, "generation = 0")
    assert [r["train_seed"] for r in first] == [train_seed(cfg.seed_base, 0, i)
                                                 for i in range(cfg.search.population)]
    assert not _rows(db, "operator IN ('baseline', 'rescore')")
    res = CliRunner().invoke(main, ["analyze", str(db), "--json", "--no-simplify",
                                    "--no-semantic"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["selection"] == {"picks": [], "by_group": [], "baselines": []}
    # and the evaluation fingerprint is the one stores made before the keys existed
    explicit = S.small_config("runs=1", "fitness.seeds=1", "fitness.relative=false")
    assert evaluation_fingerprint(cfg, env_variant="CartPole") == evaluation_fingerprint(
        explicit, env_variant="CartPole")
    assert evaluation_fingerprint(S.small_config("runs=1", *PAIRED), env_variant="CartPole") \
        != evaluation_fingerprint(cfg, env_variant="CartPole")


def test_picks_are_rescored_on_seeds_the_search_never_used(tmp_path):
    cfg, db, rec, result = _study(tmp_path, *PAIRED, *RESCORE)
    search_seeds = {seed for batch in rec.jobs[:-1] for _, seed in batch}
    rescored = _rows(db, "operator = 'rescore'")
    assert len(rescored) == 2 and {r["generation"] for r in rescored} == {cfg.search.generations}
    held_out = rescored[0]["curve"]["seeds"]
    assert len(held_out) == 4 and not set(held_out) & search_seeds
    assert {seed for _, seed in rec.jobs[-1]} == set(held_out)  # picks and baseline, fresh
    assert all(r["trained"] == 1 for r in rescored)
    # the picks are the run's two best distinct trees; the run's pick is the best re-scored
    members = _rows(db, "operator NOT IN ('baseline', 'rescore')")
    by_id = {r["eval_id"]: r for r in members}
    picks = [by_id[json.loads(r["parent_ids"])[0]] for r in rescored]
    assert picks[0]["fitness"] == max(r["fitness"] for r in members)
    assert picks[0]["canonical_key"] != picks[1]["canonical_key"]
    best = max(rescored, key=lambda r: r["fitness"])
    assert result.best["eval_id"] == best["eval_id"]
    assert result.best["selected"]["fitness"] == by_id[json.loads(best["parent_ids"])[0]]["fitness"]
    assert result.evaluations == cfg.search.population * cfg.search.generations


def test_a_run_killed_before_its_rescoring_resumes_to_the_same_store(tmp_path):
    _, ref_db, _, _ = _study(tmp_path, *PAIRED, *RESCORE, db=tmp_path / "ref.db")
    cfg = S.small_config("runs=1", *PAIRED, *RESCORE)
    db = tmp_path / "killed.db"
    with pytest.raises(RuntimeError, match="killed"):
        _study(tmp_path, *PAIRED, *RESCORE, db=db,
               evaluator=Recording(cfg, fail_after=cfg.search.generations))
    conn = sqlite3.connect(db)
    assert conn.execute("SELECT status FROM runs").fetchone()[0] == "failed"
    conn.close()
    _study(tmp_path, *PAIRED, *RESCORE, db=db, resume=True)
    assert S.dump(db) == S.dump(ref_db)


def test_analyze_puts_the_selected_score_beside_the_rescored_one(tmp_path):
    _, db, _, _ = _study(tmp_path, *PAIRED, *RESCORE)
    fast = ["--no-simplify", "--no-semantic", "--clusters", "2"]
    res = CliRunner().invoke(main, ["analyze", str(db), "--json", *fast])
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    sel = report["selection"]
    assert len(sel["picks"]) == 2 and sum(p["is_pick"] for p in sel["picks"]) == 1
    # every exported number can name the commit that wrote its run
    conn = sqlite3.connect(db)
    (sha,) = conn.execute("SELECT git_sha FROM runs").fetchone()
    conn.close()
    assert [r["git_sha"] for r in report["runs"]] == [sha]
    for p in sel["picks"]:
        assert p["gap"] == pytest.approx(p["selected"] - p["rescored"]) and p["seeds"] == 4
    (group,) = sel["by_group"]
    assert group["runs"] == 1
    assert [b["generations"] for b in sel["baselines"]] == [3]
    text = CliRunner().invoke(main, ["analyze", str(db), *fast])
    assert text.exit_code == 0 and "winners curse" in text.stdout
    # the baseline and re-score rows are not members of any population
    inspect = CliRunner().invoke(main, ["inspect", str(db), "--best", "20", "--json"])
    assert inspect.exit_code == 0, inspect.output
    assert all(row["operator"] not in ("baseline", "rescore")
               for row in json.loads(inspect.stdout)["best"])


# -- racing ---------------------------------------------------------------------------------------

def test_racing_promotes_the_best_quarter_and_counts_its_trainings():
    from symreward.search.racing import promote, race, race_trainings

    assert promote([3.0, 9.0, 1.0, 9.0, 5.0, 0.0, 2.0, 8.0], 0.25) == [1, 3]  # ties: lower index
    assert promote([1.0, 2.0, 3.0], 0.25) == [2]  # at least one
    calls = []

    def train(cands, lo, hi):
        calls.append((list(cands), lo, hi))
        return [[float(c)] * (hi - lo) for c in cands]  # candidate c scores c on every seed

    results, reached = race(32, (1, 4, 16), 0.25, train, lambda c, r: sum(r) / len(r))
    assert [(len(c), lo, hi) for c, lo, hi in calls] == [(32, 0, 1), (8, 1, 4), (2, 4, 16)]
    assert calls[1][0] == list(range(24, 32)) and calls[2][0] == [30, 31]
    assert reached[31] == reached[30] == 2 and reached[29] == 1 and reached[0] == 0
    assert [len(r) for r in results] == [1] * 24 + [4] * 6 + [16] * 2
    assert race_trainings(32, (1, 4, 16), 0.25) == 32 + 8 * 3 + 2 * 12 == 80


def test_racing_finds_the_true_best_more_often_than_plain_selection_at_equal_compute():
    """32 candidates with known means (one best, two close, the rest equal) and unit seed noise;
    racing over 1 -> 5 -> 21 seeds costs 96 trainings, as plain selection on 3 seeds each."""
    import numpy as np

    from symreward.search.racing import race, race_trainings, rank_key

    mu = np.zeros(32)
    mu[-3:] = (0.4, 0.6, 1.0)
    budget = race_trainings(32, (1, 5, 21), 0.25)
    assert budget == 96 == 32 * 3
    raced = plain = 0
    for trial in range(300):
        noise = np.random.default_rng(trial).normal(0.0, 1.0, (32, 32))
        res, rung = race(32, (1, 5, 21), 0.25,
                         lambda cs, lo, hi: [list(mu[c] + noise[c, lo:hi]) for c in cs],
                         lambda c, r: float(np.mean(r)))
        raced += max(range(32), key=lambda c: rank_key(rung[c], float(np.mean(res[c])))) == 31
        plain += int(np.argmax(mu + noise[:, :3].mean(axis=1))) == 31
    assert raced > plain * 1.3, (raced, plain)


RACING = ("fitness.seeds=5", "fitness.relative=true", "search.racing=[1, 2, 5]",
          "search.racing_keep=0.5")


def test_a_raced_generation_trains_rung_by_rung_and_records_each_candidates_rung(tmp_path):
    cfg, db, rec, _ = _study(tmp_path, *RACING, "search.reuse=off", "search.generations=1")
    first, second, third = rec.jobs
    seeds = common_seeds(cfg.seed_base, 0, 5)
    # rung 0: every candidate on the first seed, the baseline on all five
    assert [s for e, s in first if e == "0"] == seeds
    assert {s for e, s in first if e != "0"} == {seeds[0]} and len(first) == 10 + 5
    assert len(second) == 5 * (2 - 1) and len(third) == 3 * (5 - 2)  # keep half (ceil)
    assert {s for _, s in second} == {seeds[1]} and {s for _, s in third} == set(seeds[2:])
    rows = _rows(db, "operator NOT IN ('baseline', 'rescore')")
    rungs = sorted(r["components"]["rung"] for r in rows)
    assert rungs == [0.0] * 5 + [1.0] * 2 + [2.0] * 3
    for r in rows:
        n = (1, 2, 5)[int(r["components"]["rung"])]
        assert r["curve"]["seeds"] == seeds[:n] and len(r["curve"]["baseline_scores"]) == n


def test_a_raced_search_resumes_to_the_same_store(tmp_path):
    _, ref_db, _, _ = _study(tmp_path, *RACING, db=tmp_path / "ref.db")
    cfg = S.small_config("runs=1", *RACING)
    db = tmp_path / "killed.db"
    with pytest.raises(RuntimeError, match="killed"):  # in generation 1's second rung
        _study(tmp_path, *RACING, db=db, evaluator=Recording(cfg, fail_after=4))
    _study(tmp_path, *RACING, db=db, resume=True)
    assert S.dump(db) == S.dump(ref_db)
