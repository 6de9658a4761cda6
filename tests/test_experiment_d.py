"""Experiment D (issue 13, part 4): B's approaches on the sparse tasks MountainCar-v0 and
Acrobot-v1, with per-cell Zoo budgets, per-env fitness runs and potential-based arms."""

from __future__ import annotations

import dataclasses
import json
import sqlite3

import numpy as np
import pytest
from click.testing import CliRunner
from d_helpers import EnvSyntheticEvaluator

from cli import main
from symreward.config import load_config
from symreward.envs.spec import env_spec
from symreward.experiments import (ExperimentContext, ExperimentError, load_experiment,
                                   planned_groups, run_experiment, scaled, search_stages,
                                   with_final_training)
from symreward.expr import parse_expr, to_prefix
from symreward.rl import TrainingResult

ENVS = ("MountainCar-v0", "Acrobot-v1")
CELLS = [(e, a) for e in ENVS for a in ("ppo", "dqn")]
#: RL Baselines3 Zoo n_timesteps (hyperparams/ppo.yml, hyperparams/dqn.yml).
ZOO_STEPS = {("MountainCar-v0", "ppo"): 1_000_000, ("Acrobot-v1", "ppo"): 1_000_000,
             ("MountainCar-v0", "dqn"): 120_000, ("Acrobot-v1", "dqn"): 100_000}
ARMS = ("none", "manual", "random", "evolved", "random_const", "evolved_const",
        "manual_potential", "evolved_potential")


def _fake_train(agents_seen: list):
    """Stands in for train_population: records every AgentSpec; shaped agents 'solve'."""

    def train(algo, agents, *, config):
        agents_seen.extend((algo, config.total_timesteps, a) for a in agents)
        out = []
        for a in agents:
            shaped = a.shaping.tree is not None
            lengths = np.full(10, 100 if shaped else 200, dtype=np.int64)
            out.append(TrainingResult(
                seed=a.seed, total_steps=config.total_timesteps,
                episode_end_steps=np.arange(1, 11, dtype=np.int64) * 200,
                episode_lengths=lengths, episode_returns=-lengths.astype(float),
                update_metrics={}, steps_to_threshold=(1000 if shaped else None),
                final_mean_length=float(lengths.mean()),
                shaping_mean=0.5 if shaped else 0.0, shaping_std=0.0, measure="return",
                threshold=-110.0))
        return out

    return train


def _ctx(db, seen=None, **kw):
    # 4 phases are far too short to reach MountainCar's flag: the signal check would refuse
    # (tests/test_search_signal.py); these tests check the design's wiring at a tiny size
    kw.setdefault("overrides", ("training.phases=4", "search.signal_check=false"))
    return ExperimentContext(
        db=db, train=_fake_train([] if seen is None else seen),
        make_evaluator=lambda cfg: EnvSyntheticEvaluator(
            cfg.env, phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases), **kw)


def _tiny_d():
    exp = scaled(load_experiment("D"), 0.01)
    return dataclasses.replace(exp, final_seeds=2,
                               search={**exp.search, "runs": 2, "search.generations": 2})


def _q(db, sql, *args):
    con = sqlite3.connect(db)
    try:
        return con.execute(sql, args).fetchall()
    finally:
        con.close()


# -- the definition and its plan -----------------------------------------------------------------


def test_d_is_bs_design_on_the_sparse_tasks_with_the_zoos_budgets():
    d = load_experiment("D")
    assert (d.kind, d.envs, d.algos, d.approaches) == ("approaches", ENVS, ("ppo", "dqn"), ARMS)
    assert (d.final_seeds, d.final_seed_base, d.preset) == (20, 42, None)
    assert {(e, a): d.final_steps_for(e, a) for e, a in CELLS} == ZOO_STEPS
    assert d.cell("Acrobot-v1", "dqn").final_steps == 100_000
    assert d.manual == ""  # each env's manual baseline is its spec's


def test_d_plans_one_evolution_and_one_random_search_per_env_and_algo_with_equal_budgets():
    d = load_experiment("D")
    stages = search_stages(d)
    assert [(s.kind, s.group) for s in stages] == [
        (k, f"D/{e}/{a}/search-{'evolve' if k == 'evolve' else 'random'}")
        for e, a in CELLS for k in ("evolve", "random")]
    assert {s.evaluations for s in stages} == {10 * 100 * 10}
    for s in stages:
        assert s.settings["env"] in ENVS and s.settings["search.reuse"] == "run"
    # seeds: distinct, one block after B's (162-241), in stage order
    seeds = [seed for s in stages for seed in s.seeds]
    assert seeds == list(range(242, 242 + 80))
    assert max(x for s in search_stages(load_experiment("B")) for x in s.seeds) == 241
    # the fitness run: each env's measured budget per algorithm (symreward.envs.builtin), with
    # the env's Zoo layer
    budget = {("MountainCar-v0", "ppo"): 25_600, ("MountainCar-v0", "dqn"): 32_768,
              ("Acrobot-v1", "ppo"): 65_536, ("Acrobot-v1", "dqn"): 24_576}
    for s in stages:
        c = load_config(options=s.settings)
        assert c.training.total_timesteps == budget[(c.env, c.training.algo)], s.group
        assert c.training.ppo.num_envs == 16  # the Zoo's n_envs
    groups = planned_groups(d)
    assert [g for k, g in groups if k == "train"] == [f"D/{e}/{a}/{arm}" for e, a in CELLS
                                                      for arm in ARMS]


@pytest.mark.parametrize("scale", (1.0, 0.1, 0.01, 1e-6))
def test_d_scaled_keeps_equal_budgets_and_scales_every_cells_final_budget(scale):
    d = scaled(load_experiment("D"), scale)
    assert len({s.evaluations for s in search_stages(d)}) == 1
    for (env, algo), full in ZOO_STEPS.items():
        steps = d.final_steps_for(env, algo)
        assert steps == full if scale == 1.0 else (steps % 512 == 0 and steps <= full)
    one = with_final_training(d, steps=7_000)
    assert {one.final_steps_for(e, a) for e, a in CELLS} == {7_000}


def test_d_definition_errors_are_one_line():
    d = load_experiment("D")
    from symreward.experiments.definitions import _check

    with pytest.raises(ExperimentError, match="write env 'mountaincar' as 'MountainCar-v0'"):
        _check(dataclasses.replace(d, envs=("mountaincar", "Acrobot-v1")))
    with pytest.raises(ExperimentError, match="final_budget names"):
        _check(dataclasses.replace(d, final_budget={"ppo": {"CartPole": 5}}))
    with pytest.raises(ExperimentError, match="search_env may not set"):
        _check(dataclasses.replace(d, search_env={"Acrobot-v1": {"search.population": 3}}))


# -- running it --------------------------------------------------------------------------------


def test_d_arms_store_env_shaping_mode_pairing_and_the_cells_budget(tmp_path):
    db = tmp_path / "d.db"
    seen: list = []
    exp = _tiny_d()
    summary = run_experiment(exp, _ctx(db, seen))
    search = {s["group"]: s for s in summary["stages"] if s["kind"] != "train"}
    rows = _q(db, "SELECT r.group_label, r.env, r.config_json, t.shaping, t.seed FROM runs r"
                  " JOIN trainings t USING(run_id) WHERE r.kind = 'train' ORDER BY t.seed")
    stored = {}
    for group, env, config, shaping, seed in rows:
        stored.setdefault(group, (env, json.loads(config), shaping, []))[3].append(seed)
    assert set(stored) == {f"D/{e}/{a}/{arm}" for e, a in CELLS for arm in ARMS}
    for e, a in CELLS:
        prefix = f"D/{e}/{a}"
        spec = env_spec(e)
        for arm in ARMS:
            env, config, shaping, seeds = stored[f"{prefix}/{arm}"]
            assert (env, config["env"], seeds) == (e, e, [42, 43])
            assert config["env_spec"] == spec.record()  # what the analysis reads the measure from
            assert config["paired_by_seed"] == prefix and config["seeds"] == [42, 43]
            assert config["rl"]["total_timesteps"] == exp.final_steps_for(e, a)
            assert config.get("shaping_mode") == ("potential" if arm.endswith("_potential")
                                                  else None)
            assert "preset" not in config
        manual = to_prefix(parse_expr(spec.manual_shaping, env=spec))
        assert stored[f"{prefix}/manual"][2] == stored[f"{prefix}/manual_potential"][2] == manual
        evolved = search[f"{prefix}/search-evolve"]["best_expr"]
        assert stored[f"{prefix}/evolved"][2] == stored[f"{prefix}/evolved_potential"][2] == evolved
        assert stored[f"{prefix}/evolved_potential"][1]["source"]["eval_id"] == \
            search[f"{prefix}/search-evolve"]["best_eval_id"]
        # the constant control: the search's best evaluation's recorded mean shaping term
        for base in ("random", "evolved"):
            stage = search[f"{prefix}/search-{'evolve' if base == 'evolved' else 'random'}"]
            (components,), = _q(db, "SELECT components_json FROM evaluations WHERE eval_id = ?",
                                stage["best_eval_id"])
            mean = json.loads(components)["shaping_mean"]
            assert float(stored[f"{prefix}/{base}_const"][2]) == pytest.approx(mean, abs=1e-12)
            assert stored[f"{prefix}/{base}_const"][1]["control"] == {
                "kind": "constant", "of": f"{prefix}/{base}"}
    # what the trainer was given: the env's params, its budget, the arm's shaping mode
    for algo, steps, agent in seen:
        assert type(agent.env).__name__ in ("MountainCarParams", "AcrobotParams")
        env = "MountainCar-v0" if type(agent.env).__name__ == "MountainCarParams" else "Acrobot-v1"
        assert steps == exp.final_steps_for(env, algo)
    modes = {agent.shaping.mode for _, _, agent in seen}
    assert modes == {"additive", "potential"}
    labels = {s["group"]: s["label"] for s in summary["stages"]}
    assert labels["D/Acrobot-v1/dqn/evolved_potential"] == (
        "env = Acrobot-v1, algo = dqn, shaping = evolved_potential")
    assert labels["D/MountainCar-v0/ppo/search-random"] == (
        "env = MountainCar-v0, algo = ppo, search = random")


def test_d_runs_one_env_at_a_time_and_resumes_with_the_whole_designs_seeds(tmp_path):
    db = tmp_path / "d.db"
    exp = _tiny_d()
    lines: list[str] = []
    run_experiment(exp, _ctx(db, envs=("MountainCar-v0",), algos=("dqn",), echo=lines.append))
    groups = {g for (g,) in _q(db, "SELECT DISTINCT group_label FROM runs")}
    assert groups and all(g.startswith("D/MountainCar-v0/dqn/") for g in groups)
    assert any("Acrobot-v1 dqn: not run (--env)" in x for x in lines)
    assert any("MountainCar-v0 ppo: not run (--algo)" in x for x in lines)
    before = _q(db, "SELECT run_id, group_label, config_json FROM runs ORDER BY run_id")
    with pytest.raises(ExperimentError, match="pass --resume"):
        run_experiment(exp, _ctx(db))
    summary = run_experiment(exp, _ctx(db, resume=True))
    skipped = {s["group"] for s in summary["stages"] if s.get("skipped")}
    assert skipped == {f"D/MountainCar-v0/dqn/{arm}" for arm in ARMS}
    assert _q(db, "SELECT run_id, group_label, config_json FROM runs ORDER BY run_id")[
        :len(before)] == before
    stored = dict(_q(db, "SELECT group_label, group_concat(seed) FROM (SELECT group_label, seed"
                         " FROM runs WHERE kind != 'train' ORDER BY seed) GROUP BY group_label"))
    assert stored == {s.group: ",".join(map(str, s.seeds)) for s in search_stages(exp)}
    n = _q(db, "SELECT COUNT(*) FROM runs")[0][0]
    again = run_experiment(exp, _ctx(db, resume=True))  # everything stored: nothing new
    assert all(s.get("skipped") for s in again["stages"] if s["kind"] == "train")
    assert _q(db, "SELECT COUNT(*) FROM runs")[0][0] == n


def test_d_resume_refuses_other_final_seeds(tmp_path):
    db = tmp_path / "d.db"
    exp = dataclasses.replace(_tiny_d(), envs=("Acrobot-v1",), algos=("ppo",),
                              final_budget={"ppo": {"Acrobot-v1": 5120}}, search_env={})
    run_experiment(exp, _ctx(db))
    with pytest.raises(ExperimentError, match="trained on other seeds"):
        run_experiment(dataclasses.replace(exp, final_seeds=3), _ctx(db, resume=True))


# -- the command line ----------------------------------------------------------------------------


def test_cli_show_d_and_its_env_option():
    out = CliRunner().invoke(main, ["experiment", "show", "D"])
    assert out.exit_code == 0, out.output
    assert out.output.count(": 10 runs x 100 x 10 = 10000 evaluations") == 8
    assert "budget: 10000 evaluations per configuration (equal)" in out.output
    for (env, algo), steps in ZOO_STEPS.items():
        assert f"final training {env} {algo}: 20 seeds (42-61) x {steps} steps" in out.output
    assert "D/Acrobot-v1/dqn/search-random (env = Acrobot-v1, algo = dqn, search = random)" \
        ": 10 runs x 100 x 10 = 10000 evaluations, seeds 312-321" in out.output
    listed = CliRunner().invoke(main, ["experiment", "list"])
    assert "D    approaches" in listed.output


def test_cli_env_is_for_d_and_names_its_environments(tmp_path):
    db = str(tmp_path / "x.db")
    out = CliRunner().invoke(main, ["experiment", "run", "B", "--db", db, "--env", "Acrobot-v1"])
    assert out.exit_code == 2 and "--env is for experiment D" in out.output
    out = CliRunner().invoke(main, ["experiment", "run", "D", "--db", db, "--env", "CartPole"])
    assert out.exit_code == 2 and "not an environment of D" in out.output
    out = CliRunner().invoke(main, ["experiment", "run", "D", "--db", db, "--env", "Nope-v0"])
    assert out.exit_code == 2 and "unknown environment" in out.output
    assert not (tmp_path / "x.db").exists()


@pytest.mark.slow
def test_cli_runs_a_tiny_d_with_the_real_trainers(tmp_path):
    """Every cell through the real searches and trainers (about 80 s on 2 busy cores)."""
    db = tmp_path / "d.db"
    args = ["experiment", "run", "D", "--db", str(db), "--scale", "1e-6", "--final-steps", "5120",
            "--final-seeds", "2", "--set", "runs=1", "--set", "search.generations=1",
            "--set", "training.phases=1", "--set", "training.backend=inprocess", "--json"]
    out = CliRunner().invoke(main, args)
    assert out.exit_code == 0, out.output
    summary = json.loads(out.output[out.output.index("{"):])["experiments"][0]
    assert len(summary["stages"]) == 4 * (2 + len(ARMS))
    rows = _q(db, "SELECT r.group_label, r.env, t.total_steps, t.seed FROM runs r JOIN trainings t"
                  " USING(run_id) WHERE r.kind = 'train'")
    assert len(rows) == 4 * len(ARMS) * 2
    for group, env, steps, seed in rows:
        # PPO trains whole iterations: Acrobot's are 16 x 256 = 4,096 steps
        assert group.split("/")[1] == env and seed in (42, 43)
        assert steps == (4096 if group.startswith("D/Acrobot-v1/ppo/") else 5120)
    modes = dict(_q(db, "SELECT group_label, json_extract(config_json, '$.shaping_mode') FROM runs"
                        " WHERE kind = 'train'"))
    assert modes["D/MountainCar-v0/ppo/manual_potential"] == "potential"
    assert modes["D/MountainCar-v0/ppo/manual"] is None
