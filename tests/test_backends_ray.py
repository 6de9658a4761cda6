"""Ray backend on a local 2-CPU cluster on loopback: same store as in-process, lost workers
retried, each evaluation stored exactly once. One Ray start for the module (a few seconds)."""

from __future__ import annotations

import os

import pytest
from click.testing import CliRunner

import test_backends_support as S
from cli import main
from symreward.backends.payload import synthetic_spec
from symreward.backends.ray_cluster import RayEvaluator
from symreward.search import SyntheticEvaluator, run_study

ray = pytest.importorskip("ray", reason="the Ray backend tests need ray (pip install '.[test]')")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A local Ray with 2 CPUs; yields the kill-marker path its workers see."""
    marker = tmp_path_factory.mktemp("ray") / "killed"
    path = os.pathsep.join(p for p in (S.TESTS_DIR, os.environ.get("PYTHONPATH", "")) if p)
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning",
             runtime_env={"env_vars": {"PYTHONPATH": path, S.KILL_MARKER_ENV: str(marker)}})
    try:
        yield marker
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    db = tmp_path_factory.mktemp("ref") / "ref.db"
    cfg = S.small_config()
    run_study(cfg, db, kind="evolve", evaluator=SyntheticEvaluator(
        phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases))
    return S.dump(db)


def _evaluator(cfg, **kw) -> RayEvaluator:
    spec = synthetic_spec(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)
    kw.setdefault("max_batch", cfg.training.max_batch)
    return RayEvaluator(spec=spec, **kw)


def test_ray_store_equals_in_process(cluster, tmp_path, reference) -> None:
    cfg = S.small_config("training.backend=ray")
    db = tmp_path / "r.db"
    with _evaluator(cfg) as ev:  # workers=0: one batch per cluster CPU at least
        assert ev.batch_count() == 2
        run_study(cfg, db, kind="evolve", evaluator=ev)
    assert ray.is_initialized()  # joined, not owned: left running for the caller
    S.assert_same_store(db, reference)


def test_killed_worker_is_retried_and_every_evaluation_stored_once(cluster, tmp_path,
                                                                   reference) -> None:
    cfg = S.small_config()
    db = tmp_path / "k.db"
    with _evaluator(cfg, workers=2, max_retries=2, task=S.kill_once_task) as ev:
        run_study(cfg, db, kind="evolve", evaluator=ev)
    S.assert_killed_once(cluster, os.getpid())
    keys = S.evaluation_keys(db)
    assert len(keys) == len(set(keys)) == 2 * 3 * 10, f"{len(keys)} evaluations"
    S.assert_same_store(db, reference)


def test_an_error_in_the_task_is_raised_not_retried(cluster, tmp_path) -> None:
    cfg = S.small_config()
    with _evaluator(cfg, workers=2, task=S.bad_task) as ev:
        with pytest.raises(ValueError, match="training blew up"):
            run_study(cfg, tmp_path / "e.db", kind="evolve", evaluator=ev)


def test_cli_real_training_on_ray_equals_in_process(cluster, tmp_path) -> None:
    args = ["--set", "search.population=6", "--set", "search.generations=2",
            "--set", "training.phases=2", "--set", "search.reuse=off", "--json"]
    ref, got = tmp_path / "ref.db", tmp_path / "ray.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(ref), *args])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(main, ["evolve", "--db", str(got), *args, "--backend", "ray"])
    assert res.exit_code == 0, res.output
    assert S.dump(got) == S.dump(ref)


def test_workers_that_keep_dying_fail_the_generation_and_store_nothing(cluster, tmp_path) -> None:
    from symreward.backends import BackendError

    cfg = S.small_config()
    db = tmp_path / "d.db"
    with _evaluator(cfg, workers=1, max_batch=64, max_retries=1, task=S.always_die_task) as ev:
        with pytest.raises(BackendError, match="lost the worker of one batch 2 times"):
            run_study(cfg, db, kind="evolve", evaluator=ev)
    assert S.evaluation_keys(db) == []
