"""Experiment V (fitness validity): candidate selection, the runner's stages, the Spearman
statistics, and the table and figure of ``symreward analyze``."""

from __future__ import annotations

import dataclasses
import json
import sqlite3

import numpy as np
import pytest
from click.testing import CliRunner

from cli import main
from symreward.canonical import canonical_key
from symreward.config import load_config, to_dict
from symreward.convergence import steps_to_threshold
from symreward.experiments import (ExperimentContext, ExperimentError, load_experiment,
                                   planned_groups, run_experiment, scaled, with_candidates_from)
from symreward.experiments.validity import select_candidates
from symreward.expr import parse_expr
from symreward.rl import TrainingResult
from symreward.rl.results import EvalCurve
from symreward.search import SyntheticEvaluator
from symreward.store import EvaluationRecord, Store

from symreward.analysis.load import open_store
from symreward.analysis.report import build_report, tables
from symreward.analysis.validity import spearman_ci

EXPRS = ("add(x, theta)", "mul(theta, theta)", "sub(1, abs(theta))", "neg(abs(omega))",
         "div(theta, 0.2095)", "abs(add(theta, mul(omega, 0.1)))", "sub(x, 0.5)",
         "mul(x, omega)")


# ------------------------------------------------------------------------ candidate selection
def _rows(fitness: list[float], keys: list[str] | None = None) -> list[dict]:
    keys = keys or [f"k{i}" for i in range(len(fitness))]
    return [{"eval_id": i + 1, "expr": f"e{i}", "canonical_key": k, "fitness": f}
            for i, (f, k) in enumerate(zip(fitness, keys))]


def test_candidates_are_evenly_spaced_over_the_fitness_ranks():
    rows = _rows([float(v) for v in (50, 10, 90, 30, 70, 20, 80, 40, 60, 0, 100)])
    chosen = select_candidates(list(reversed(rows)), 5)  # order of the rows does not matter
    # 11 distinct keys ranked 0..100 in steps of 10: ranks 0, 2.5->2, 5, 7.5->8, 10
    assert [c.pool_fitness for c in chosen] == [0.0, 20.0, 50.0, 80.0, 100.0]
    assert [c.index for c in chosen] == [0, 1, 2, 3, 4]
    assert select_candidates(rows, 5) == chosen
    assert [c.pool_fitness for c in select_candidates(rows[:3], 5)] == [10.0, 50.0, 90.0]


def test_a_key_counts_once_with_its_first_evaluation_and_ties_keep_eval_order():
    rows = _rows([5.0, 5.0, 1.0, 5.0], keys=["a", "b", "a", "c"])
    chosen = select_candidates(rows, 10)
    assert [(c.canonical_key, c.pool_eval_id) for c in chosen] == [("a", 1), ("b", 2), ("c", 4)]


# ------------------------------------------------------------------------------ statistics
def test_spearman_is_one_for_monotone_and_minus_one_for_reversed_data():
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    up = spearman_ci(x, x ** 3, n_resamples=500)
    down = spearman_ci(x, -np.exp(x), n_resamples=500)
    assert up["rho"] == pytest.approx(1.0)
    assert (up["ci_low"], up["ci_high"]) == pytest.approx((1.0, 1.0))
    assert down["rho"] == pytest.approx(-1.0) and down["ci_high"] == pytest.approx(-1.0)
    assert up["reason"] is None and up["n"] == 6


def test_spearman_matches_the_hand_computed_value_with_a_ci_around_it():
    # ranks of y: 1 3 2 5 4; sum d^2 = 4; rho = 1 - 6 * 4 / (5 * 24) = 0.8
    res = spearman_ci([1, 2, 3, 4, 5], [10, 30, 20, 50, 40], n_resamples=1000, seed=3)
    assert res["rho"] == pytest.approx(0.8)
    assert -1.0 <= res["ci_low"] <= 0.8 <= res["ci_high"] <= 1.0
    again = spearman_ci([1, 2, 3, 4, 5], [10, 30, 20, 50, 40], n_resamples=1000, seed=3)
    assert again == res  # a fixed seed: the same CI


def test_spearman_is_na_for_too_few_or_constant_values():
    assert spearman_ci([1.0, 2.0], [2.0, 1.0])["reason"] == "2 candidates, fewer than 3"
    const = spearman_ci([1.0, 2.0, 3.0], [4.0, 4.0, 4.0])
    assert const["rho"] is None and const["ci_low"] is None and "constant" in const["reason"]
    assert spearman_ci([3.0, 3.0, 3.0], [1.0, 2.0, 3.0])["reason"] == "constant fitness"
    few = spearman_ci([1.0, 2.0, 3.0], [1.0, 3.0, 2.0], n_resamples=500)
    # one in nine resamples of 3 pairs is one pair thrice: left out of the CI, and counted
    assert few["rho"] == pytest.approx(0.5) and few["degenerate_resamples"] > 0
    assert -1.0 <= few["ci_low"] <= few["ci_high"] <= 1.0


# ------------------------------------------------------------- the analysis on a made store
def _training(seed: int, reach: float, budget: int = 200_000) -> TrainingResult:
    """One env: episodes of 25 steps before ``reach``, of 500 after; greedy evaluations every
    5,000 steps of 500 steps from ``reach`` on (30 before)."""
    ends, lengths, t = [], [], 0
    while t < budget:
        n = 25 if t < reach else 500
        t += n
        ends.append(t)
        lengths.append(n)
    e, n = np.array(ends, dtype=np.int64), np.array(lengths, dtype=np.int64)
    steps = np.arange(5000, budget + 1, 5000, dtype=np.int64)
    ev = np.where(steps[:, None] >= reach, 500, 30).repeat(5, axis=1).astype(np.int64)
    return TrainingResult(seed=seed, total_steps=budget, episode_end_steps=e, episode_lengths=n,
                          episode_returns=n.astype(float), steps_to_threshold=steps_to_threshold(e, n),
                          final_mean_length=float(n[-100:].mean()),
                          eval_curve=EvalCurve(steps, ev, ev.astype(float)))


def _made_store(path, reaches, fitness_by_group):
    """V's layout by hand: fitness groups holding the candidates' fitness, one final-training
    run per candidate (3 seeds), and the unshaped reference."""
    cfg = to_dict(load_config(options={"training.phases": 2, "fitness.schedule": "final",
                                       "training.final_steps": 200_000}))
    keys = [canonical_key(parse_expr(e)) for e in EXPRS[: len(reaches)]]
    with Store.open(path, create=True) as store:
        for group, fitness in fitness_by_group.items():
            schedule = group.rsplit("/", 1)[-1].split("-")[0]
            run = store.create_run(kind="evolve", group_label=group, algo="ppo", env="CartPole",
                                   seed=42, config={**cfg, "fitness": {**cfg["fitness"],
                                                                      "schedule": schedule}})
            records = [EvaluationRecord(
                generation=0, idx=i, parent_ids=(), operator="seed", expr=EXPRS[i],
                canonical_key=keys[i], size=3, depth=2, train_seed=i,
                curve={"steps": [512, 1024], "mean_length": [20.0, 30.0]},
                components={"performance": -f}, fitness=f, wall_time_s=0.1, trained=True)
                for i, f in enumerate(fitness)]
            store.commit_generation(run, 0, records, stats={}, checkpoint=None, finish=True)
        for i, reach in enumerate(reaches):
            config = {"experiment": "V", "rl": {"num_envs": 1}, "validity": {
                "candidate": {"index": i, "expr": EXPRS[i], "canonical_key": keys[i]},
                "fitness_groups": list(fitness_by_group), "baseline_group": "V/ppo/none"}}
            store.record_trainings(group_label="V/ppo/final", algo="ppo", env="CartPole",
                                   config=config, shaping=EXPRS[i],
                                   results=[_training(s, reach + 1000 * s) for s in range(3)])
        store.record_trainings(group_label="V/ppo/none", algo="ppo", env="CartPole",
                               config={"experiment": "V", "rl": {"num_envs": 1},
                                       "validity": {"role": "baseline"}},
                               shaping="none", results=[_training(s, 90_000) for s in range(3)])


def test_fitness_that_orders_the_final_trainings_gets_rho_one_and_reversed_minus_one(tmp_path):
    db = tmp_path / "v.db"
    reaches = [10_000, 30_000, 50_000, 70_000, float("inf")]  # the last never learns
    _made_store(db, reaches, {"V/ppo/fitness/final-1024": [900.0, 700.0, 500.0, 300.0, 100.0],
                              "V/ppo/fitness/compressed-1024": [1.0, 2.0, 3.0, 4.0, 5.0]})
    report = build_report(open_store(db), with_stats=True, n_resamples=300, semantic=False,
                          simplify=False)
    rows = {(r["group"], r["score"], r["measure"]): r for r in report["validity"]["rows"]}
    for measure in ("trailing-100", "trailing-10", "eval", "auc"):
        assert rows["V/ppo/fitness/final-1024", "fitness", measure]["rho"] == pytest.approx(1.0)
        assert rows["V/ppo/fitness/compressed-1024", "fitness", measure]["rho"] == pytest.approx(-1.0)
        assert rows["V/ppo/fitness/final-1024", "fitness", measure]["n"] == 5
    # performance: the curve component, here the reverse of the fitness in the final group
    assert rows["V/ppo/fitness/final-1024", "performance", "eval"]["rho"] == pytest.approx(-1.0)
    assert rows["V/ppo/fitness/final-1024", "fitness", "eval"]["n_censored"] == 1
    points = [p for p in report["validity"]["points"] if p["group"].endswith("final-1024")]
    assert [p["eval_km_median"] for p in points] == [15_000, 35_000, 55_000, 75_000, None]
    assert points[-1]["eval_censored"] is True
    base = report["validity"]["baselines"][0]
    assert base["group"] == "V/ppo/none" and base["eval"] == 90_000  # an evaluation step
    table = tables(report)["fitness_validity"]
    assert list(zip(table["setting"], table["score"])) == [
        ("final, 1,024 steps", "fitness"), ("final, 1,024 steps", "performance"),
        ("compressed, 1,024 steps", "fitness"), ("compressed, 1,024 steps", "performance")]
    assert table["rho vs eval"].iloc[0].startswith("1.00 [")
    # over the viable trees: the candidate that never learns is left out, the order stays
    viable = {(r["group"], r["score"], r["measure"]): r for r in report["validity"]["viable_rows"]}
    for measure in ("trailing-100", "trailing-10", "eval", "auc"):
        row = viable["V/ppo/fitness/final-1024", "fitness", measure]
        assert row["n"] == 4 and row["trees"] == "viable" and row["n_censored"] == 0
        assert row["rho"] == pytest.approx(1.0)
        assert viable["V/ppo/fitness/compressed-1024", "fitness", measure]["rho"] == \
            pytest.approx(-1.0)
    reached = tables(report)["fitness_validity_viable"]
    assert reached["rho vs eval (reached)"].iloc[0].startswith("1.00 [")
    assert reached["rho vs eval (reached)"].iloc[0].endswith("(n=4)")


def test_a_malformed_validity_entry_is_a_warning_naming_the_run(tmp_path):
    db = tmp_path / "v.db"
    _made_store(db, [10_000, 20_000, 30_000], {"V/ppo/fitness/final-1024": [3.0, 2.0, 1.0]})
    con = sqlite3.connect(db)
    con.execute("UPDATE runs SET config_json = ? WHERE group_label = 'V/ppo/final' AND run_id ="
                " (SELECT MIN(run_id) FROM runs WHERE group_label = 'V/ppo/final')",
                (json.dumps({"validity": {"candidate": {"index": "0"}}}),))
    con.commit()
    con.close()
    report = build_report(open_store(db), semantic=False, simplify=False)
    assert report["validity"]["rows"] == []
    assert any(w.startswith("validity: run ") and "canonical_key" in w for w in report["warnings"])


# ------------------------------------------------------------------------------- the runner
def _fake_train(calls: list[int]):
    """Stands in for train_population: the time to threshold depends on the expression only."""

    def train(algo, agents, *, config):
        calls.append(len(agents))
        out = []
        for a in agents:
            reach = 2000 + 500 * (len(str(a.shaping.tree)) % 7) if a.shaping.tree else 4000
            out.append(dataclasses.replace(_training(a.seed, reach + 100 * a.seed,
                                                     budget=config.total_timesteps),
                                           shaping_mean=0.1, shaping_std=0.0))
        return out

    return train


def _tiny_v(**changes):
    exp = scaled(load_experiment("V"), 0.01)
    return dataclasses.replace(exp, **{"algos": ("ppo",), "final_steps": 8192, "final_seeds": 3,
                                       **changes})


def _ctx(db, calls, **kw):
    return ExperimentContext(db=db, make_evaluator=lambda cfg: SyntheticEvaluator(
        phase_steps=512, n_phases=cfg.training.phases), train=_fake_train(calls), **kw)


def test_v_scales_to_a_tiny_design_and_plans_its_groups():
    v = load_experiment("V")
    assert (v.candidates, v.pool_population, v.fitness_steps, v.schedules) == (
        40, 200, (25_600, 100_000), ("final", "compressed"))
    tiny = scaled(v, 0.01)
    assert (tiny.candidates, tiny.pool_population, tiny.fitness_steps) == (4, 4, (512, 1024))
    assert tiny.final_seeds == 5 and tiny.final_steps == 5120
    assert planned_groups(dataclasses.replace(tiny, algos=("ppo",))) == [
        ("random", "V/ppo/pool"), ("evolve", "V/ppo/fitness/final-512"),
        ("evolve", "V/ppo/fitness/final-1024"), ("evolve", "V/ppo/fitness/compressed-512"),
        ("evolve", "V/ppo/fitness/compressed-1024"), ("evolve", "V/ppo/fitness/final-512-s4"),
        ("evolve", "V/ppo/fitness/final-512-s4-rel"), ("train", "V/ppo/final"),
        ("train", "V/ppo/none")]
    assert v.paired == ((4, False), (4, True))


def test_v_runs_every_setting_with_one_seed_per_candidate_and_resumes(tmp_path):
    db = tmp_path / "v.db"
    calls: list[int] = []
    exp = _tiny_v(pool_population=8)
    summary = run_experiment(exp, _ctx(db, calls))
    assert [s["group"] for s in summary["stages"]] == [g for _, g in planned_groups(exp)]
    assert calls == [15]  # 4 candidates + the reference, x 3 seeds, in one batch
    con = sqlite3.connect(db)
    seeds = con.execute(
        "SELECT r.group_label, e.canonical_key, e.train_seed FROM evaluations e JOIN runs r"
        " USING(run_id) WHERE r.group_label LIKE 'V/ppo/fitness/%' AND r.group_label NOT LIKE"
        " '%-s4%' ORDER BY e.idx").fetchall()
    by_key: dict[str, set[int]] = {}
    for _, key, seed in seeds:
        by_key.setdefault(key, set()).add(seed)
    assert len(by_key) == 4 and all(len(s) == 1 for s in by_key.values())  # same seed per tree
    assert len({next(iter(s)) for s in by_key.values()}) == 4
    # the paired settings: every candidate on the same 4 common seeds; the relative one beside
    # no shaping trained on them
    for group, relative in (("V/ppo/fitness/final-512-s4", False),
                            ("V/ppo/fitness/final-512-s4-rel", True)):
        rows = con.execute("SELECT e.operator, e.curve_json, e.fitness, e.components_json FROM "
                           "evaluations e JOIN runs r USING(run_id) WHERE r.group_label = ?",
                           (group,)).fetchall()
        members = [r for r in rows if r[0] != "baseline"]
        assert len(members) == 4 and len(rows) == 4 + relative
        assert len({tuple(json.loads(c)["seeds"]) for _, c, _, _ in members}) == 1
        for _, _, fitness, comps in members:
            assert fitness == json.loads(comps)["relative" if relative else "absolute"]
    configs = {g: json.loads(c) for g, c in con.execute(
        "SELECT group_label, config_json FROM runs WHERE kind = 'evolve'")}
    big = configs["V/ppo/fitness/compressed-1024"]
    assert big["training"]["phases"] == 2 and big["fitness"]["schedule"] == "compressed"
    assert big["fitness"]["lambda_domain"] == 25_000.0 * 2 / 50  # per phase as at 50 phases
    assert configs["V/ppo/fitness/final-512"]["training"]["final_steps"] == 8192
    finals = [json.loads(c) for (c,) in con.execute(
        "SELECT config_json FROM runs WHERE group_label = 'V/ppo/final' ORDER BY run_id")]
    pool = sorted(f for (f,) in con.execute(
        "SELECT e.fitness FROM evaluations e JOIN runs r USING(run_id)"
        " WHERE r.group_label = 'V/ppo/pool'"))
    picked = [c["validity"]["candidate"]["pool_fitness"] for c in finals]
    assert picked == sorted(picked) and picked[0] == pool[0] and picked[-1] == pool[-1]
    assert finals[0]["rl"]["eval"] == {"every": 5120, "episodes": 5}
    assert finals[0]["rl"]["total_timesteps"] == 8192
    con.close()

    with pytest.raises(ExperimentError, match="--resume"):
        run_experiment(exp, _ctx(db, calls))
    again = run_experiment(exp, _ctx(db, calls, resume=True))
    assert calls == [15]  # nothing retrained
    assert [s.get("skipped") for s in again["stages"] if s["kind"] == "train"] == [True, True]


def test_v_takes_its_candidates_from_a_stored_group(tmp_path):
    db = tmp_path / "v.db"
    fitness = [float(v) for v in range(8)]
    keys = [canonical_key(parse_expr(e)) for e in EXPRS]
    with Store.open(db, create=True) as store:
        run = store.create_run(kind="random", group_label="mine", algo="ppo", env="CartPole",
                               seed=1, config={})
        store.commit_generation(run, 0, [EvaluationRecord(
            generation=0, idx=i, parent_ids=(), operator="random", expr=EXPRS[i],
            canonical_key=keys[i], size=3, depth=2, train_seed=i, curve={}, components={},
            fitness=fitness[i], wall_time_s=0.0, trained=True) for i in range(8)],
            stats={}, checkpoint=None, finish=True)
    calls: list[int] = []
    exp = with_candidates_from(_tiny_v(), "mine")
    assert ("random", "V/ppo/pool") not in planned_groups(exp)
    run_experiment(exp, _ctx(db, calls))
    con = sqlite3.connect(db)
    shaping = [s for (s,) in con.execute(
        "SELECT t.shaping FROM trainings t JOIN runs r USING(run_id)"
        " WHERE r.group_label = 'V/ppo/final' AND t.seed = 0 ORDER BY t.training_id")]
    # 8 ranks, 4 candidates: ranks round(i * 7 / 3) = 0, 2, 5, 7
    assert shaping == [EXPRS[0], EXPRS[2], EXPRS[5], EXPRS[7]]
    with pytest.raises(ExperimentError, match="no evaluated trees in search group 'other'"):
        run_experiment(with_candidates_from(_tiny_v(), "other"), _ctx(db, calls, resume=True))
    with pytest.raises(ExperimentError, match="no store at .* to take the candidates from"):
        run_experiment(with_candidates_from(_tiny_v(), "mine"), _ctx(tmp_path / "w.db", calls))


def test_v_refuses_overrides_of_the_keys_it_sets(tmp_path):
    calls: list[int] = []
    with pytest.raises(ExperimentError, match="sets fitness.schedule itself"):
        run_experiment(_tiny_v(), _ctx(tmp_path / "v.db", calls,
                                       overrides=("fitness.schedule=compressed",)))
    with pytest.raises(ExperimentError, match="at least as long as the longest fitness run"):
        run_experiment(_tiny_v(final_steps=600), _ctx(tmp_path / "v.db", calls))
    assert not (tmp_path / "v.db").exists()
    res = CliRunner().invoke(main, ["experiment", "run", "B", "--db", str(tmp_path / "b.db"),
                                    "--candidates-from", "x"])
    assert res.exit_code == 2 and "--candidates-from is for experiment V" in res.output


def test_v_end_to_end_gives_the_table_and_the_figure(tmp_path):
    db = tmp_path / "v.db"
    run_experiment(_tiny_v(pool_population=8), _ctx(db, []))
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["analyze", str(db), "--stats", "--json", "--no-semantic",
                                    "--resamples", "200", "--latex", str(out / "tables"),
                                    "--figures", str(out / "figures")])
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    rows = report["validity"]["rows"]
    assert {r["setting"] for r in rows} == {"final, 512 steps", "final, 1,024 steps",
                                            "compressed, 512 steps", "compressed, 1,024 steps",
                                            "final, 512 steps, 4 seeds",
                                            "final, 512 steps, 4 seeds, relative"}
    for r in rows:
        assert r["n"] == 4
        assert r["rho"] is None or (-1.0 <= r["rho"] <= 1.0 and isinstance(r["ci_low"], float))
    assert (out / "tables" / "fitness_validity.tex").exists()
    assert (out / "figures" / "fitness_validity_ppo.png").stat().st_size > 1000
    assert (out / "figures" / "fitness_validity_ppo_performance.png").exists()
    text = (out / "tables" / "fitness_validity.tex").read_text()
    assert "rho vs eval" in text and "compressed, 1,024 steps" in text


@pytest.mark.slow
def test_v_cli_at_a_tiny_scale_trains_for_real(tmp_path):
    db = tmp_path / "v.db"
    runner = CliRunner()
    res = runner.invoke(main, ["experiment", "run", "V", "--db", str(db), "--scale", "0.01",
                               "--final-seeds", "2", "--json"])
    assert res.exit_code == 0, res.output
    groups = [s["group"] for s in json.loads(res.stdout)["experiments"][0]["stages"]]
    assert groups[0] == "V/ppo/pool" and groups[-1] == "V/dqn/none"
    res = runner.invoke(main, ["analyze", str(db), "--stats", "--json", "--no-semantic",
                               "--resamples", "200", "--figures", str(tmp_path / "f")])
    assert res.exit_code == 0, res.output
    table = json.loads(res.stdout)["validity"]["table"]
    # 2 algos x 4 settings (schedule x budget) x 2 scores (the fitness, its performance term)
    assert sorted({(r["algo"], r["setting"], r["score"]) for r in table}) == sorted(
        (algo, f"{schedule}, {steps:,} steps", score) for algo in ("ppo", "dqn")
        for schedule in ("final", "compressed") for steps in (512, 1024)
        for score in ("fitness", "performance")) and len(table) == 16
    assert (tmp_path / "f" / "fitness_validity_dqn.png").exists()


def _trainings(db) -> dict:
    con = sqlite3.connect(db)
    rows = con.execute(
        "SELECT r.group_label, t.shaping, t.seed, t.episode_end_steps_json,"
        " t.episode_lengths_json, t.eval_json FROM trainings t JOIN runs r USING(run_id)").fetchall()
    con.close()
    return {(g, s, seed): rest for g, s, seed, *rest in rows}


@pytest.mark.slow
def test_final_trainings_on_worker_processes_equal_those_in_process(tmp_path):
    exp = _tiny_v(final_steps=1024, final_seeds=3)
    stores, log = {}, []
    for backend in ("inprocess", "processes"):
        db = tmp_path / f"{backend}.db"
        run_experiment(exp, ExperimentContext(
            db=db, max_batch=6, echo=log.append,
            overrides=(f"training.backend={backend}", "training.workers=2",
                       "training.workers_force=true"),
            make_evaluator=lambda cfg: SyntheticEvaluator(phase_steps=512,
                                                          n_phases=cfg.training.phases)))
        stores[backend] = _trainings(db)
    assert len(stores["inprocess"]) == 15  # (4 candidates + the reference) x 3 seeds
    assert any("in 3 batches" in line and "worker" not in line for line in log)
    assert any("in 4 batches on 2 worker processes" in line for line in log)
    assert stores["processes"] == stores["inprocess"]  # other batches, other processes
