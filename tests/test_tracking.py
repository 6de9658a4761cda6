"""Experiment tracking (symreward.tracking): TensorBoard event files of a search and of a
training, read back with tensorboard's EventAccumulator; without the package, one Error line."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
import symreward.tracking as tracking
from cli import main
from symreward.search import SyntheticEvaluator

SMALL = ["--set", "search.population=8", "--set", "search.generations=3",
         "--set", "training.phases=4"]


@pytest.fixture()
def synthetic(monkeypatch):
    def make(cfg):
        return SyntheticEvaluator(phase_steps=cfg.training.phase_steps,
                                  n_phases=cfg.training.phases)

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)


def _accumulator(folder: Path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0, "histograms": 0})
    acc.Reload()
    return acc


def _generation_stats(db: Path) -> list[dict]:
    conn = sqlite3.connect(db)
    try:
        rows = conn.execute("SELECT stats_json FROM generations ORDER BY generation").fetchall()
    finally:
        conn.close()
    return [json.loads(r[0]) for r in rows]


@pytest.mark.parametrize("how", ["option", "config key"])
def test_evolve_writes_generation_events(tmp_path, synthetic, how) -> None:
    pytest.importorskip("tensorboard")
    tb, db = tmp_path / "tb", tmp_path / "s.db"
    extra = (["--tensorboard", str(tb)] if how == "option"
             else ["--set", f"tracking.tensorboard={tb}"])
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *SMALL, *extra])
    assert res.exit_code == 0, res.output
    assert sorted(str(p.relative_to(tb)) for p in tb.glob("*/*")) == ["default/run1"]
    acc = _accumulator(tb / "default" / "run1")
    tags = acc.Tags()
    for tag in ("fitness/best", "fitness/median", "fitness/mean", "diversity/unique_keys",
                "reuse/reused", "reuse/share"):
        assert tag in tags["scalars"], tags
    assert "fitness/distribution" in tags["histograms"]
    stats = _generation_stats(db)
    best = acc.Scalars("fitness/best")
    assert [e.step for e in best] == [0, 1, 2]
    assert [e.value for e in best] == pytest.approx([s["best"] for s in stats], rel=1e-6)
    assert [e.value for e in acc.Scalars("diversity/unique_keys")] == [s["unique"] for s in stats]
    assert [e.value for e in acc.Scalars("reuse/reused")] == [s["reused"] for s in stats]
    hist = acc.Histograms("fitness/distribution")
    assert [h.step for h in hist] == [0, 1, 2]
    assert hist[0].histogram_value.num == 8  # one value per member
    assert hist[0].histogram_value.max == pytest.approx(stats[0]["best"], rel=1e-6)


def test_random_search_writes_events_and_resume_may_change_the_folder(tmp_path, synthetic) -> None:
    pytest.importorskip("tensorboard")
    db = tmp_path / "s.db"
    args = ["random-search", "--db", str(db), "--set", "search.population=6",
            "--set", "training.phases=4"]
    first = CliRunner().invoke(main, [*args, "--set", "search.generations=2",
                                      "--tensorboard", str(tmp_path / "a")])
    assert first.exit_code == 0, first.output
    again = CliRunner().invoke(main, [*args, "--set", "search.generations=2", "--resume",
                                      "--tensorboard", str(tmp_path / "b")])
    assert again.exit_code == 0, again.output  # tracking is an execution key
    assert [e.step for e in _accumulator(tmp_path / "a" / "random" / "run1").Scalars(
        "fitness/best")] == [0, 1]


def test_api_evolve_takes_a_tensorboard_folder(tmp_path, monkeypatch) -> None:
    pytest.importorskip("tensorboard")
    import symreward
    import symreward.backends as backends

    monkeypatch.setattr(backends, "make_evaluator", lambda cfg: SyntheticEvaluator(
        phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases))
    seen = []
    symreward.evolve(db=tmp_path / "s.db", tensorboard=tmp_path / "tb", on_generation=seen.append,
                     overrides=["search.population=6", "search.generations=2",
                                "training.phases=4", "training.backend=inprocess"])
    assert [r.generation for r in seen if r.stats is not None] == [0, 1]
    assert all(len(r.fitnesses) == 6 for r in seen if r.stats is not None)
    assert len(_accumulator(tmp_path / "tb" / "default" / "run1").Scalars("fitness/median")) == 2


def test_without_tensorboard_one_error_line_names_the_extra(tmp_path, monkeypatch,
                                                             synthetic) -> None:
    real = tracking.importlib.util.find_spec
    monkeypatch.setattr(tracking.importlib.util, "find_spec",
                        lambda name, *a: None if name == "tensorboard" else real(name, *a))
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *SMALL,
                                    "--tensorboard", str(tmp_path / "tb")])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: --tensorboard needs the tensorboard")
    assert "symreward[tensorboard]" in lines[0]
    assert not db.exists()  # refused before anything was written
    res = CliRunner().invoke(main, ["train", "--steps", "512", "--seeds", "0",
                                    "--tensorboard", str(tmp_path / "tb")])
    assert res.exit_code == 2 and "symreward[tensorboard]" in res.stderr
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *SMALL,
                                    "--set", f"tracking.tensorboard={tmp_path / 'tb'}"])
    assert res.exit_code == 2 and "Error: tracking.tensorboard needs" in res.stderr


def test_default_install_does_not_need_tensorboard() -> None:
    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    deps = text.split("dependencies = [", 1)[1].split("]", 1)[0]
    assert "tensorboard" not in deps
    assert 'tensorboard = ["tensorboard' in text


def test_training_events_hold_the_learning_and_evaluation_curves(tmp_path) -> None:
    pytest.importorskip("tensorboard")
    import numpy as np
    from types import SimpleNamespace

    from symreward.rl.results import EvalCurve

    result = SimpleNamespace(
        seed=7, episode_end_steps=np.array([10, 30, 60]), episode_lengths=np.array([10, 20, 30]),
        episode_returns=np.array([10.0, 20.0, 30.0]),
        eval_curve=EvalCurve(steps=np.array([32, 64]), lengths=np.array([[40, 60], [80, 100]]),
                             returns=np.array([[40.0, 60.0], [80.0, 100.0]])),
        update_metrics={"step": [32, 64], "loss": [1.5, 0.5]})
    folders = tracking.write_training(tmp_path, [result], description="ppo on CartPole")
    assert folders == [tmp_path / "seed7"]
    acc = _accumulator(tmp_path / "seed7")
    length = acc.Scalars("train/episode_length")
    assert [(e.step, e.value) for e in length] == [(10, 10.0), (30, 20.0), (60, 30.0)]
    assert [e.value for e in acc.Scalars("train/mean_length_100")] == [10.0, 15.0, 20.0]
    assert [(e.step, e.value) for e in acc.Scalars("eval/mean_length")] == [(32, 50.0), (64, 90.0)]
    assert [e.value for e in acc.Scalars("update/loss")] == [1.5, 0.5]


def test_train_command_writes_one_run_per_seed(tmp_path) -> None:
    pytest.importorskip("tensorboard")
    tb = tmp_path / "tb"
    res = CliRunner().invoke(main, ["train", "--steps", "1024", "--seeds", "0,1",
                                    "--eval-every", "512", "--tensorboard", str(tb)])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in tb.iterdir()) == ["seed0", "seed1"]
    acc = _accumulator(tb / "seed1")
    assert acc.Scalars("train/episode_length")
    assert [e.step for e in acc.Scalars("eval/mean_length")] == [512, 1024]


def test_experiment_searches_write_events_per_group(tmp_path) -> None:
    pytest.importorskip("tensorboard")
    from test_experiments import _fake_train, _tiny_b

    from symreward.experiments import ExperimentContext, run_experiment

    tb = tmp_path / "tb"
    ctx = ExperimentContext(
        db=tmp_path / "b.db", train=_fake_train([]),
        overrides=("training.phases=4", f"tracking.tensorboard={json.dumps(str(tb))}"),
        make_evaluator=lambda cfg: SyntheticEvaluator(phase_steps=512, n_phases=4))
    run_experiment(_tiny_b(), ctx)
    groups = {str(p.parent.relative_to(tb)) for p in tb.glob("**/run*")}
    assert groups == {"B/ppo/search-evolve", "B/ppo/search-random"}
    assert len(_accumulator(tb / "B/ppo/search-evolve/run1").Scalars("fitness/best")) == 2
