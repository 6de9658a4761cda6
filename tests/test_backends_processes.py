"""Local worker processes give the same store as in-process training, also after a lost worker."""

from __future__ import annotations

import os
import random

import numpy as np
import pytest
from click.testing import CliRunner

import test_backends_support as S
from cli import main
from symreward.backends import BackendError
from symreward.backends.payload import synthetic_spec
from symreward.backends.processes import ProcessEvaluator
from symreward.expr import default_pset
from symreward.rl import AgentSpec, PPOConfig, Shaping, train_population
from symreward.search import SyntheticEvaluator, run_study
from symreward.search.individual import Operators


def _synthetic(cfg) -> SyntheticEvaluator:
    return SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)


def _spec(cfg) -> dict:
    return synthetic_spec(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The in-process store of the small synthetic study."""
    db = tmp_path_factory.mktemp("ref") / "ref.db"
    cfg = S.small_config()
    run_study(cfg, db, kind="evolve", evaluator=_synthetic(cfg))
    return S.dump(db)


def test_processes_store_equals_in_process(tmp_path, reference) -> None:
    cfg = S.small_config("training.backend=processes", "training.workers=2")
    db = tmp_path / "p.db"
    with ProcessEvaluator(spec=_spec(cfg), workers=2, max_batch=cfg.training.max_batch) as ev:
        run_study(cfg, db, kind="evolve", evaluator=ev)
    S.assert_same_store(db, reference)


def test_killed_worker_is_retried_and_every_evaluation_stored_once(tmp_path, monkeypatch,
                                                                   reference) -> None:
    marker = tmp_path / "killed"
    monkeypatch.setenv(S.KILL_MARKER_ENV, str(marker))
    cfg = S.small_config()
    db = tmp_path / "k.db"
    with ProcessEvaluator(spec=_spec(cfg), workers=2, max_batch=cfg.training.max_batch,
                          task=S.kill_once_task) as ev:
        run_study(cfg, db, kind="evolve", evaluator=ev)
    S.assert_killed_once(marker, os.getpid())
    keys = S.evaluation_keys(db)
    assert len(keys) == len(set(keys)) == 2 * 3 * 10, f"{len(keys)} evaluations"
    S.assert_same_store(db, reference)


def test_workers_that_keep_dying_fail_the_generation_and_resume_finishes(tmp_path,
                                                                         reference) -> None:
    cfg = S.small_config()
    db = tmp_path / "d.db"
    with ProcessEvaluator(spec=_spec(cfg), workers=2, max_batch=cfg.training.max_batch,
                          max_retries=1, task=S.always_die_task) as ev:
        with pytest.raises(BackendError, match="died 2 times"):
            run_study(cfg, db, kind="evolve", evaluator=ev)
    assert S.evaluation_keys(db) == []
    with ProcessEvaluator(spec=_spec(cfg), workers=2, max_batch=cfg.training.max_batch) as ev:
        run_study(cfg, db, kind="evolve", evaluator=ev, resume=True)
    S.assert_same_store(db, reference)


def test_an_error_in_the_task_is_raised_not_retried(tmp_path) -> None:
    cfg = S.small_config()
    with ProcessEvaluator(spec=_spec(cfg), workers=2, max_batch=2, task=S.bad_task) as ev:
        with pytest.raises(ValueError, match="training blew up"):
            run_study(cfg, tmp_path / "e.db", kind="evolve", evaluator=ev)


def test_real_trainer_result_does_not_depend_on_the_batch() -> None:
    """What every backend relies on: agents 0-2 of a batch of 8 train exactly as a batch of 3."""
    random.seed(3)
    ops = Operators(default_pset(), init_depth=(1, 3), mut_depth=(0, 2), max_depth=17,
                    tournament=3)
    agents = [AgentSpec(seed=500 + i, shaping=Shaping(tree=ops.generate())) for i in range(8)]
    cfg = PPOConfig(total_timesteps=512 * 6)
    big = train_population("ppo", agents, config=cfg)
    small = train_population("ppo", agents[:3], config=cfg) + train_population(
        "ppo", agents[6:], config=cfg)
    for a, b in zip(big[:3] + big[6:], small):
        np.testing.assert_array_equal(a.episode_end_steps, b.episode_end_steps)
        np.testing.assert_array_equal(a.episode_lengths, b.episode_lengths)
        np.testing.assert_array_equal(a.episode_returns, b.episode_returns)


def test_cli_real_training_processes_equals_in_process(tmp_path) -> None:
    args = ["--set", "search.population=6", "--set", "search.generations=2",
            "--set", "training.phases=2", "--set", "search.reuse=off", "--json"]
    ref, got = tmp_path / "ref.db", tmp_path / "proc.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(ref), *args])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(main, ["evolve", "--db", str(got), *args,
                                    "--backend", "processes", "--workers", "2"])
    assert res.exit_code == 0, res.output
    assert S.dump(got) == S.dump(ref)
