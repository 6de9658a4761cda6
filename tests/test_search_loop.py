"""The GP loop and random search on the synthetic evaluator (symreward.search)."""

from __future__ import annotations

import json
import random
import sqlite3

import pytest

from symreward.config import load_config
from symreward.expr import MANUAL_SHAPING, parse_expr, to_prefix
from symreward.search import SyntheticEvaluator, check_study, run_study, train_seed
from symreward.store import StoreError

OPS = {"init", "seed", "crossover", "mutation", "crossover+mutation", "copy", "elite", "random"}


class CountingEvaluator(SyntheticEvaluator):
    """Synthetic evaluator that remembers every batch it was given."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self.batches: list[list] = []

    def train(self, jobs):
        self.batches.append(list(jobs))
        return super().train(jobs)


def _cfg(*extra: str):
    return load_config(overrides=["search.population=16", "search.generations=4",
                                  "training.phases=5", *extra])


def _evaluator(cfg, cls=CountingEvaluator):
    return cls(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)


def _rows(db, sql, *args):
    return sqlite3.connect(db).execute(sql, args).fetchall()


def test_budget_operators_and_parents(tmp_path) -> None:
    cfg = _cfg("runs=2", f'search.seed_exprs=["{MANUAL_SHAPING}", "abs(theta)"]', "search.elitism=2")
    db = tmp_path / "s.db"
    result = run_study(cfg, db, kind="evolve", evaluator=_evaluator(cfg))
    assert result.evaluations == 16 * 4 * 2
    assert [r.seed for r in result.runs] == [42, 43]
    assert _rows(db, "SELECT DISTINCT status FROM runs") == [("finished",)]
    for run in result.runs:
        ids_prev = None
        for gen in range(4):
            members = json.loads(_rows(db, "SELECT members_json FROM generations WHERE run_id=?"
                                       " AND generation=?", run.run_id, gen)[0][0])
            rows = _rows(db, "SELECT eval_id, idx, operator, parent_ids, expr FROM evaluations"
                             " WHERE run_id=? AND generation=? ORDER BY idx", run.run_id, gen)
            assert [r[0] for r in rows] == members and [r[1] for r in rows] == list(range(16))
            for eid, idx, op, parents, expr in rows:
                assert op in OPS
                parents = json.loads(parents)
                if gen == 0:
                    assert parents == [] and op == ("seed" if idx < 2 else "init")
                else:
                    assert parents and set(parents) <= set(ids_prev)
                    assert op != "seed" and op != "init"
                    if op in ("copy", "elite"):
                        assert _rows(db, "SELECT expr FROM evaluations WHERE eval_id=?",
                                     parents[0])[0][0] == expr
            if gen == 0:
                assert rows[0][4] == to_prefix(parse_expr(MANUAL_SHAPING))
            else:
                assert [r[2] for r in rows[:2]] == ["elite", "elite"]
                prev_best = _rows(db, "SELECT MAX(fitness) FROM evaluations WHERE eval_id IN "
                                  f"({','.join(map(str, ids_prev))})")[0][0]
                elite_fit = _rows(db, "SELECT fitness FROM evaluations WHERE eval_id=?",
                                  rows[0][0])[0][0]
                assert elite_fit == prev_best
            ids_prev = members


def test_variation_happens_and_depth_limit_holds(tmp_path) -> None:
    cfg = _cfg("search.max_depth=4", "search.init_max_depth=3", "search.mutation=0.9",
               "search.crossover=0.9", "search.generations=6")
    db = tmp_path / "s.db"
    run_study(cfg, db, kind="evolve", evaluator=_evaluator(cfg))
    ops = dict(_rows(db, "SELECT operator, COUNT(*) FROM evaluations GROUP BY operator"))
    assert ops.get("crossover+mutation", 0) > 0 and ops.get("mutation", 0) > 0
    assert _rows(db, "SELECT MAX(depth) FROM evaluations")[0][0] <= 4


def test_duplicates_train_once_and_point_to_their_result(tmp_path) -> None:
    cfg = _cfg("runs=2", 'search.seed_exprs=["add(x, v)", "add(v, x)", "add(x, v)"]')
    ev = _evaluator(cfg)
    db = tmp_path / "s.db"
    result = run_study(cfg, db, kind="evolve", evaluator=ev)
    trained_rows = _rows(db, "SELECT COUNT(*) FROM evaluations WHERE trained=1")[0][0]
    assert sum(len(b) for b in ev.batches) == trained_rows
    assert result.reused == 16 * 4 * 2 - trained_rows > 0
    # the three seed individuals are one function: only the first trains
    first = _rows(db, "SELECT eval_id, trained, reused_from, canonical_key, fitness FROM "
                      "evaluations WHERE run_id=1 AND generation=0 AND idx<3 ORDER BY idx")
    assert [r[1] for r in first] == [1, 0, 0]
    assert first[1][2] == first[2][2] == first[0][0]
    assert len({r[3] for r in first}) == 1 and len({r[4] for r in first}) == 1
    # run 2 finds run 1's result in the store
    second = _rows(db, "SELECT trained, reused_from FROM evaluations WHERE run_id=2 AND "
                       "generation=0 AND idx=0")
    assert second == [(0, first[0][0])]
    # every reused row points at a trained row with the same key
    bad = _rows(db, "SELECT COUNT(*) FROM evaluations e JOIN evaluations s ON "
                    "s.eval_id=e.reused_from WHERE e.trained=0 AND (s.trained=0 OR "
                    "s.canonical_key<>e.canonical_key OR s.fitness<>e.fitness)")[0][0]
    assert bad == 0
    # trained rows use the documented seeds
    for seed_col, gen, idx, run_seed in _rows(
            db, "SELECT e.train_seed, e.generation, e.idx, r.seed FROM evaluations e JOIN runs r"
                " USING(run_id) WHERE e.trained=1"):
        assert seed_col == train_seed(run_seed, gen, idx)


def test_reuse_scope_run_and_off(tmp_path) -> None:
    cfg = _cfg("runs=2", 'search.seed_exprs=["add(x, v)", "add(v, x)"]', "search.reuse=run")
    db = tmp_path / "run.db"
    run_study(cfg, db, kind="evolve", evaluator=_evaluator(cfg))
    assert _rows(db, "SELECT trained FROM evaluations WHERE run_id=2 AND generation=0 AND "
                     "idx=0") == [(1,)]
    off = _cfg("search.reuse=off", 'search.seed_exprs=["add(x, v)", "add(v, x)"]')
    db2 = tmp_path / "off.db"
    r = run_study(off, db2, kind="evolve", evaluator=_evaluator(off))
    assert r.reused == 0


def test_random_search_same_budget_and_generator(tmp_path) -> None:
    cfg = _cfg("search.init_max_depth=2")
    db = tmp_path / "r.db"
    r = run_study(cfg, db, kind="random", evaluator=_evaluator(cfg))
    assert r.evaluations == 16 * 4 and r.kind == "random"
    assert _rows(db, "SELECT DISTINCT operator, parent_ids FROM evaluations") == [("random", "[]")]
    assert _rows(db, "SELECT MAX(depth) FROM evaluations")[0][0] <= 2
    assert _rows(db, "SELECT kind FROM runs") == [("random",)]


def test_same_config_same_store_content_and_evaluator_rng_isolated(tmp_path) -> None:
    class Noisy(SyntheticEvaluator):
        def train(self, jobs):
            random.random()  # an evaluator that touches the global RNG changes nothing
            return super().train(jobs)

    cfg = _cfg()
    a, b = tmp_path / "a.db", tmp_path / "b.db"
    run_study(cfg, a, kind="evolve", evaluator=_evaluator(cfg))
    run_study(cfg, b, kind="evolve", evaluator=_evaluator(cfg, Noisy))
    q = "SELECT expr, fitness, operator, parent_ids, train_seed FROM evaluations ORDER BY eval_id"
    assert _rows(a, q) == _rows(b, q)
    other = _cfg("seed_base=7")
    c = tmp_path / "c.db"
    run_study(other, c, kind="evolve", evaluator=_evaluator(other))
    assert _rows(a, q) != _rows(c, q)


def test_check_study_rules(tmp_path) -> None:
    cfg = _cfg()
    db = tmp_path / "s.db"
    with pytest.raises(StoreError, match="no store"):
        check_study(db, cfg, kind="evolve", resume=True)
    run_study(cfg, db, kind="evolve", evaluator=_evaluator(cfg))
    with pytest.raises(StoreError, match="already holds evolve runs of group 'default'"):
        run_study(cfg, db, kind="evolve", evaluator=_evaluator(cfg))
    with pytest.raises(StoreError, match=r"search.population: stored 16, given 17"):
        check_study(db, _cfg("search.population=17"), kind="evolve", resume=True)
    with pytest.raises(StoreError, match="holds no random runs"):
        check_study(db, cfg, kind="random", resume=True)
    check_study(db, _cfg("training.max_batch=3"), kind="evolve", resume=True)  # speed-only key
    check_study(db, _cfg("group=other"), kind="evolve", resume=False)          # another group
    n = _rows(db, "SELECT COUNT(*) FROM evaluations")[0][0]
    assert n == 16 * 4


def test_progress_reports_start_and_each_generation(tmp_path) -> None:
    cfg = _cfg("runs=2")
    seen = []
    run_study(cfg, tmp_path / "s.db", kind="evolve", evaluator=_evaluator(cfg),
              on_generation=lambda r: seen.append((r.run_index, r.generation, r.stats is None)))
    expected = []
    for run in range(2):
        expected += [(run, 0, True)] + [(run, g, False) for g in range(4)]
    assert seen == expected


def test_training_evaluator_from_config() -> None:
    from symreward.search import TrainingEvaluator

    ppo = TrainingEvaluator.from_config(load_config(overrides=["env=HighGravity",
                                                               "training.shaping_clip=[-1, 1]"]))
    assert ppo.algo == "ppo" and ppo.rl_config.total_timesteps == 50 * 512
    assert ppo.env_params.gravity == 19.6 and ppo.clip == (-1.0, 1.0)
    dqn = TrainingEvaluator.from_config(load_config(overrides=["training.algo=dqn",
                                                               "training.phases=20"]))
    assert dqn.algo == "dqn" and dqn.rl_config.total_timesteps == 20 * 512 and dqn.clip is None
