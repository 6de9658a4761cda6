"""What crosses process boundaries, how a generation is split, and the backend config keys."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.backends import BackendError, make_evaluator
from symreward.backends.payload import (
    assemble,
    batch_tasks,
    decode_results,
    decode_task,
    encode_results,
    encode_task,
    split_batches,
    synthetic_spec,
)
from symreward.backends.worker import train_batch
from symreward.config import EXECUTION_KEYS, ConfigError, diff_configs, load_config, to_dict
from symreward.expr import default_pset, parse_expr, to_prefix
from symreward.search import SyntheticEvaluator, TrainingEvaluator, TrainJob
from symreward.search.individual import Operators


def _jobs(n: int, seed: int = 0) -> list[TrainJob]:
    random.seed(seed)
    ops = Operators(default_pset(), init_depth=(1, 3), mut_depth=(0, 2), max_depth=17,
                    tournament=3)
    return [TrainJob(ops.generate(), 1000 + i) for i in range(n)]


@pytest.mark.parametrize("n", [1, 7, 32, 65, 129, 500])
@pytest.mark.parametrize("workers", [1, 2, 3])
@pytest.mark.parametrize("max_batch", [1, 5, 64])
def test_split_covers_every_job_once_in_even_batches(n, workers, max_batch) -> None:
    batches = split_batches(n, workers=workers, max_batch=max_batch)
    assert [i for b in batches for i in b] == list(range(n))
    sizes = [len(b) for b in batches]
    assert max(sizes) <= max_batch and max(sizes) - min(sizes) <= 1 and min(sizes) >= 1
    # as few batches as max_batch allows, rounded up to a multiple of workers (equal shares)
    rounds = -(-(-(-n // max_batch)) // workers)
    assert len(batches) == min(n, rounds * workers)


def test_split_examples() -> None:
    assert [len(b) for b in split_batches(32, workers=2, max_batch=64)] == [16, 16]
    assert [len(b) for b in split_batches(500, workers=2, max_batch=64)] == [63] * 4 + [62] * 4
    assert split_batches(0, workers=2, max_batch=64) == []


def test_task_round_trip_keeps_trees_and_constants_exact() -> None:
    tree = parse_expr("add(mul(0.1, x), sub(-0.7071067811865476, div(theta, 1e-300)))")
    spec = synthetic_spec(phase_steps=16, n_phases=3)
    text = encode_task(spec, [(to_prefix(tree), 2**31 - 1)])
    json.loads(text)  # plain JSON text
    got_spec, jobs = decode_task(text)
    assert got_spec == spec and jobs == [(to_prefix(tree), 2**31 - 1)]
    assert list(parse_expr(jobs[0][0])) == list(tree)
    assert str(parse_expr(jobs[0][0])) == str(tree)


@pytest.mark.parametrize("text", [
    "[]", '{"v": 2, "spec": {}, "jobs": []}', '{"v": 1, "spec": {}, "jobs": [["x", "1"]]}',
    '{"v": 1, "spec": {}, "jobs": [["x", true]]}', '{"v": 1, "jobs": []}',
])
def test_decode_task_rejects_malformed_payloads(text) -> None:
    with pytest.raises(ValueError):
        decode_task(text)


def test_worker_refuses_code_and_unknown_trainers() -> None:
    spec = synthetic_spec(phase_steps=16, n_phases=3)
    with pytest.raises(ValueError):
        train_batch(encode_task(spec, [("__import__('os').system('true')", 1)]))
    with pytest.raises(ValueError, match="unknown trainer"):
        train_batch(encode_task({"trainer": "pickle"}, [("x", 1)]))


def test_worker_batch_equals_in_process_synthetic_training() -> None:
    jobs = _jobs(9)
    ref = SyntheticEvaluator(phase_steps=64, n_phases=5).train(jobs)
    spec = synthetic_spec(phase_steps=64, n_phases=5)
    batches, payloads = batch_tasks(spec, jobs, workers=2, max_batch=3)
    done = {b: decode_results(train_batch(p)) for b, p in reversed(list(enumerate(payloads)))}
    got = assemble(jobs, batches, done)
    assert len(got) == len(ref) == 9
    for a, b in zip(ref, got):
        assert a.seed == b.seed and a.total_steps == b.total_steps
        np.testing.assert_array_equal(a.episode_end_steps, b.episode_end_steps)
        np.testing.assert_array_equal(a.episode_lengths, b.episode_lengths)


def test_assemble_refuses_missing_or_foreign_batches() -> None:
    jobs = _jobs(4)
    spec = synthetic_spec(phase_steps=8, n_phases=2)
    batches, payloads = batch_tasks(spec, jobs, workers=2, max_batch=4)
    done = {0: decode_results(train_batch(payloads[0]))}
    with pytest.raises(RuntimeError, match="batch 1 has no result"):
        assemble(jobs, batches, done)
    done[1] = done[0]  # batch 0's results handed in for batch 1
    with pytest.raises(RuntimeError, match="seed"):
        assemble(jobs, batches, done)


def test_results_round_trip_exactly() -> None:
    class R:
        seed, total_steps = 5, 100
        episode_end_steps = np.array([10, 60], dtype=np.int64)
        episode_lengths = np.array([10, 50], dtype=np.int64)
        episode_returns = np.array([10.0, 0.1 + 0.2])
        steps_to_threshold, final_mean_length = None, 30.0

    (got,) = decode_results(encode_results([R()]))
    assert got.episode_returns[1] == 0.1 + 0.2 and got.episode_lengths.dtype == np.int64
    assert got.steps_to_threshold is None and got.final_mean_length == 30.0


def test_backend_keys_are_execution_keys_and_validated() -> None:
    assert {"training.backend", "training.workers", "training.ray_address"} <= EXECUTION_KEYS
    a = load_config(overrides=["training.backend=ray", "training.workers=3"])
    b = load_config()
    assert b.training.backend == "inprocess" and b.training.workers == 0
    assert diff_configs(to_dict(a), to_dict(b)) == []
    with pytest.raises(ConfigError, match="training.backend"):
        load_config(overrides=["training.backend=gpu"])
    with pytest.raises(ConfigError, match="training.workers"):
        load_config(overrides=["training.workers=-1"])


def test_make_evaluator_inprocess_is_the_training_evaluator() -> None:
    ev = make_evaluator(load_config(overrides=["training.phases=2"]))
    assert isinstance(ev, TrainingEvaluator)


def test_missing_ray_gives_the_install_hint(monkeypatch) -> None:
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kw):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(BackendError, match=r"pip install 'symreward\[ray\]'"):
        make_evaluator(load_config(overrides=["training.backend=ray", "training.phases=2"]))


def test_cli_backend_options_reach_the_config(tmp_path, monkeypatch) -> None:
    seen = {}

    def make(cfg):
        seen["training"] = cfg.training
        return SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)
    db = tmp_path / "s.db"
    args = ["--set", "search.population=4", "--set", "search.generations=1",
            "--set", "training.phases=2"]
    # 3 workers may be more than this machine's CPUs: --force-workers allows it
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *args, "--backend", "processes",
                                    "--workers", "3", "--force-workers", "--ray-address", "auto"])
    assert res.exit_code == 0, res.output
    t = seen["training"]
    assert (t.backend, t.workers, t.ray_address) == ("processes", 3, "auto")
    # --resume with another backend and worker count is allowed: they are execution keys
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *args, "--resume",
                                    "--backend", "inprocess", "--workers", "1"])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *args, "--backend", "gpu"])
    assert res.exit_code == 2 and "Invalid value for '--backend'" in res.output


@pytest.mark.parametrize("overrides", [
    ["training.phases=2", "training.shaping_clip=[-0.5, 0.5]", "env=HighGravity"],
    ["training.algo=dqn", "training.phases=2", "training.dqn_phase_steps=100",
     "training.dqn.learning_starts=50", "training.dqn.batch_size=16"],
])
def test_worker_trains_real_jobs_like_the_in_process_evaluator(overrides) -> None:
    from symreward.backends.payload import rl_spec

    ev = TrainingEvaluator.from_config(load_config(overrides=overrides))
    jobs = _jobs(3, seed=5)
    ref = ev.train(jobs)
    got = decode_results(train_batch(encode_task(
        rl_spec(ev), [(to_prefix(j.tree), j.seed) for j in jobs])))
    for a, b in zip(ref, got):
        np.testing.assert_array_equal(a.episode_end_steps, b.episode_end_steps)
        np.testing.assert_array_equal(a.episode_lengths, b.episode_lengths)
        np.testing.assert_array_equal(a.episode_returns, b.episode_returns)
        assert (a.steps_to_threshold, a.final_mean_length) == (b.steps_to_threshold,
                                                                b.final_mean_length)
