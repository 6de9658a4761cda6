"""Issue 24, section 3: the signal check refuses a search whose fitness cannot see a difference."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from symreward.config import load_config
from symreward.envs.spec import env_spec
from symreward.search.signal import (at_floor, check_signal, first_budget_off_floor,
                                     fitness_floor, phase_curves)

MC = env_spec("MountainCar-v0")  # worst return -200, phases of 256 steps under the Zoo layer


def _result(episodes: list[tuple[int, float]]) -> SimpleNamespace:
    """A training result of (end step, return) episodes."""
    ends = np.array([e for e, _ in episodes], dtype=np.int64)
    returns = np.array([r for _, r in episodes], dtype=np.float64)
    return SimpleNamespace(episode_end_steps=ends, episode_returns=returns,
                           episode_lengths=-returns.astype(np.int64))


def test_the_floor_is_phases_times_the_worst_return_and_none_for_lengths() -> None:
    assert fitness_floor(MC, 50) == -10_000.0
    assert fitness_floor(env_spec("Acrobot-v1"), 10) == -5_000.0
    assert fitness_floor(env_spec("CartPole"), 50) is None


def test_at_floor_by_hand() -> None:
    curves = np.array([[-200, -200, -200], [-200, -150, -200], [-200, -200, -199.5]])
    assert at_floor(curves, -200).tolist() == [True, False, False]


def test_phase_curves_bin_returns_as_the_search_does() -> None:
    # phase 0 = steps 1..100: no episode ends -> the worst return; phase 1: one at -200;
    # phase 2: two, -200 and -120 -> -160; phase 3: none -> repeats -160
    r = _result([(150, -200.0), (210, -200.0), (290, -120.0)])
    np.testing.assert_array_equal(phase_curves([r], spec=MC, phase_steps=100, phases=4),
                                  [[-200, -200, -160, -160]])


def test_first_budget_doubles_the_phases_until_one_curve_leaves_the_floor() -> None:
    flat = _result([(200 * k, -200.0) for k in range(1, 60)])
    late = _result([(200 * k, -200.0) for k in range(1, 30)] + [(6_500, -150.0)])
    # 10 phases of 100 steps: 20 (2,000 steps) and 40 (4,000) see nothing, 80 (8,000) sees
    # the episode that ended at step 6,500
    assert first_budget_off_floor([flat, late], spec=MC, phase_steps=100, phases=10,
                                  most_phases=100) == (80, 1)
    # capped at the final training's length: 70 phases, after 20 and 40; 60 would miss it
    assert first_budget_off_floor([flat, late], spec=MC, phase_steps=100, phases=10,
                                  most_phases=70) == (70, 1)
    assert first_budget_off_floor([flat, late], spec=MC, phase_steps=100, phases=10,
                                  most_phases=60) is None
    assert first_budget_off_floor([flat], spec=MC, phase_steps=100, phases=10,
                                  most_phases=100) is None


def _cfg(phases: int = 4, final_steps: int = 100_000):
    cfg = load_config(options={"env": "MountainCar-v0", "training.phases": phases,
                               "training.final_steps": final_steps})
    return cfg


class _FakeTrainer:
    """Episodes by arm: ``manual`` first succeeds at step ``manual_at`` (None: never)."""

    def __init__(self, manual_at: int | None) -> None:
        self.manual_at = manual_at
        self.calls: list[tuple[int, int]] = []  # (phases, jobs)

    def __call__(self, cfg, jobs):
        self.calls.append((cfg.training.phases, len(jobs)))
        horizon = cfg.training.phases * cfg.training.phase_steps
        out = []
        for job in jobs:
            manual = len(job.tree) > 1  # the constant 0 is one node
            episodes = [(s, -200.0) for s in range(200, horizon + 1, 200)]
            if manual and self.manual_at is not None and self.manual_at <= horizon:
                episodes.append((self.manual_at, -130.0))
            out.append(_result(sorted(episodes)))
        return out


def test_a_flat_fitness_is_reported_with_the_budget_that_would_see_it() -> None:
    cfg = _cfg(phases=4)  # 4 x 256 = 1,024 steps
    trainer = _FakeTrainer(manual_at=5_000)
    report = check_signal(cfg, trainer)
    assert report.flat and report.floor == -800.0
    assert report.floored == (("none", 3, 3), ("manual", 3, 3))
    # one long training of both arms (100,000 // 256 = 390 phases), then doubling from 4:
    # 8 (2,048 steps), 16 (4,096) miss step 5,000; 32 (8,192) sees it on the 3 manual seeds
    assert trainer.calls == [(4, 6), (390, 6)]
    assert report.budget == (32, 3)
    text = report.message()
    assert "no shaping and the manual baseline both score the floor (-800) on all 3 seeds" in text
    assert "at 32 phases (8,192 steps) 3 of 6 trainings leave it: --set training.phases=32" in text
    assert "search.signal_check=false" in text


def test_a_fitness_with_signal_passes_after_one_short_training() -> None:
    trainer = _FakeTrainer(manual_at=500)
    report = check_signal(_cfg(phases=4), trainer)
    assert not report.flat and report.floored == (("none", 3, 3), ("manual", 0, 3))
    assert trainer.calls == [(4, 6)]


def test_no_signal_even_in_the_final_training_says_so() -> None:
    report = check_signal(_cfg(phases=4, final_steps=20_000), _FakeTrainer(manual_at=None))
    assert report.flat and report.budget is None and report.final_phases == 78
    assert "nor does either leave it within the final training's 78 phases" in report.message()


def test_cartpole_has_no_floor_and_trains_nothing() -> None:
    trainer = _FakeTrainer(manual_at=None)
    report = check_signal(load_config(), trainer)
    assert not report.flat and trainer.calls == []


def test_the_real_trainer_flat_at_a_tiny_mountaincar_budget() -> None:
    """Unshaped DQN on MountainCar never reaches the flag in 2 phases of 256 steps (the spec's
    DQN phase), nor in the 4 phases of a 1,024-step final training."""
    from symreward.backends.inprocess import TrainingEvaluator

    cfg = load_config(options={"env": "MountainCar-v0", "training.algo": "dqn",
                               "training.phases": 2, "training.final_steps": 1024})
    report = check_signal(cfg, lambda c, jobs: TrainingEvaluator.from_config(c).train(jobs),
                          seeds=[0])
    assert report.flat and report.floored == (("none", 1, 1), ("manual", 1, 1))
    assert report.budget is None and report.final_phases == 4


def test_evolve_refuses_a_flat_search_in_one_line_and_writes_nothing(tmp_path) -> None:
    """MountainCar at 2 phases of 256 steps, final training 4 phases: nothing leaves the floor."""
    from click.testing import CliRunner

    from symreward.cli import main

    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, [
        "evolve", "--env", "MountainCar-v0", "--algo", "dqn", "--db", str(db), "--backend",
        "inprocess", "--set", "search.population=4", "--set", "search.generations=1",
        "--set", "training.phases=2", "--set", "training.dqn_phase_steps=256",
        "--set", "training.final_steps=1024"])
    assert res.exit_code == 2, res.output
    errors = [line for line in res.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "cannot see a difference on MountainCar-v0 at 2 phases" in errors[0]
    assert "within the final training's 4 phases" in errors[0]
    assert not db.exists()
