"""Issue 22, item 2: every function of the Python API (symreward.train, evolve, open_store,
analyze) checks its arguments with the command line's rules before it trains or writes
anything, and raises TypeError (wrong type) or ValueError (bad value) naming the argument.

Nothing here trains: the training call and the evaluator factory fail the test if reached.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

import analysis_fixtures as F
import symreward
import symreward.commands.train as train_cmd
from symreward.config import ConfigError

GIB = 2**30
MAX_SEEDS = 4096  # symreward.arguments.MAX_SEEDS, train --seeds' limit


@pytest.fixture()
def no_training(monkeypatch):
    def run_training(**kwargs):
        raise AssertionError("a refused training must not start")

    def make_evaluator(cfg, **kwargs):
        raise AssertionError("a refused study must not build its evaluator")

    monkeypatch.setattr(train_cmd, "run_training", run_training)
    monkeypatch.setattr("symreward.training.run_training", run_training)  # what the API calls
    monkeypatch.setattr("symreward.backends.make_evaluator", make_evaluator)


@pytest.mark.parametrize(("kwargs", "error", "needle"), [
    ({"seeds": [-1]}, ValueError, "seeds: every seed must be in [0, 9223372036854775807]"),
    ({"seeds": [1.9]}, TypeError, "seeds: every seed must be an integer, got 1.9"),
    ({"seeds": [True]}, TypeError, "seeds: every seed must be an integer"),
    ({"seeds": [2**70]}, ValueError, "seeds: every seed must be in [0, 9223372036854775807]"),
    ({"seeds": range(30000)}, ValueError, f"seeds: more than {MAX_SEEDS} seeds"),
    ({"seeds": "0-99999"}, ValueError, f"seeds: bad seed range '0-99999': more than {MAX_SEEDS}"),
    ({"seeds": 5}, TypeError, "seeds: expected integers or a range text"),
    ({"seeds": []}, ValueError, "seeds: give at least one seed"),
    ({"eval_every": -5}, ValueError, "eval_every: must be >= 0, got -5"),
    ({"eval_every": 2.5}, TypeError, "eval_every: expected an integer"),
    ({"eval_episodes": 10**9}, ValueError, "eval_episodes: must be <= 1000"),
    ({"eval_episodes": 0}, ValueError, "eval_episodes: must be >= 1"),
    ({"steps": 10**15}, ValueError, "steps: must be <= 10000000000"),
    ({"steps": 100}, ValueError, "steps: PPO needs at least 512 steps"),
    ({"steps": "1024"}, TypeError, "steps: expected an integer"),
    ({"shaping": 123}, TypeError, "shaping: expected a string, got 123"),
    ({"device": "junk"}, ValueError, "device: unknown device 'junk'; use cpu, cuda or cuda:N"),
    ({"device": "cuda:4096"}, ValueError, "device: "),
    ({"device": 0}, TypeError, "device: expected a string"),
    ({"algo": "a2c"}, ValueError, "algo: must be one of ppo, dqn"),
    ({"shaping_mode": "x"}, ValueError, "shaping_mode: must be one of additive, potential"),
    ({"shaping_clip": (1.0, 0.0)}, ValueError, "shaping_clip: low must be <= high"),
    ({"shaping_clip": "0,1"}, TypeError, "shaping_clip: expected None or (low, high)"),
    ({"env": 7}, TypeError, "env: expected a string"),
    ({"env": "HighGravty"}, ValueError, "env: "),
])
def test_train_checks_its_arguments_before_training(no_training, kwargs, error, needle) -> None:
    with pytest.raises(error) as info:
        symreward.train(**{"steps": 1024, "seeds": [0], **kwargs})
    assert needle in str(info.value), str(info.value)
    assert "\n" not in str(info.value)


def test_train_stops_reading_seeds_past_the_limit(no_training) -> None:
    """An endless iterable is refused at seed MAX_SEEDS + 1, never read to its end (memory
    stays bounded: the generator fails the test if it is read much further)."""
    def endless():
        for i in itertools.count():
            assert i <= 2 * MAX_SEEDS, "seeds were read past the limit"
            yield i

    with pytest.raises(ValueError, match=f"seeds: more than {MAX_SEEDS} seeds"):
        symreward.train(steps=1024, seeds=endless())


def test_train_refuses_a_training_that_does_not_fit_in_memory(no_training, monkeypatch) -> None:
    monkeypatch.setattr("symreward.backends.resources.available_memory", lambda: 1 * GIB)
    with pytest.raises(ValueError, match=r"the training needs ~.*1\.0 GiB available; lower "
                                         r"seeds, steps"):
        symreward.train(seeds=range(MAX_SEEDS))


def test_seed_list_follows_parse_seeds() -> None:
    from symreward.arguments import MAX_SEEDS as LIMIT, parse_seeds, seed_list

    assert LIMIT == MAX_SEEDS
    assert seed_list([3, 1, 3]) == parse_seeds("1,3") == [1, 3]
    assert seed_list("0-2") == [0, 1, 2]
    import numpy as np

    assert seed_list(np.arange(3)) == [0, 1, 2]
    assert train_cmd.parse_seeds is parse_seeds  # the command line's is the same function


@pytest.mark.parametrize(("kwargs", "error", "needle"), [
    ({"seed_exprs": "x"}, TypeError, "seed_exprs: expected a list of strings, got 'x'"),
    ({"seed_exprs": [1]}, TypeError, "seed_exprs[0]: expected a string"),
    ({"overrides": "runs=2"}, TypeError, "overrides: expected a list of strings"),
    ({"runs": "3"}, TypeError, "runs: expected an integer"),
    ({"runs": 10**8}, ConfigError, "runs: must be <= 10000, got 100000000"),
    ({"runs": 0}, ConfigError, "runs: must be >= 1"),
    ({"workers": 1.5}, TypeError, "workers: expected an integer"),
    ({"algo": 3}, TypeError, "algo: expected a string"),
    ({"algo": "a2c"}, ConfigError, "algo: must be one of ppo, dqn"),
    ({"quick": "yes"}, TypeError, "quick: expected True or False"),
    ({"resume": 1}, TypeError, "resume: expected True or False"),
    ({"on_generation": 5}, TypeError, "on_generation: expected a callable"),
    ({"config": 5}, TypeError, "config: expected a path"),
    ({"overrides": ["search.tournament=1000000000"]}, ConfigError,
     "config key 'search.tournament': must be <= 1000"),
])
def test_evolve_checks_its_arguments_before_writing(tmp_path, no_training, kwargs, error,
                                                    needle) -> None:
    db = tmp_path / "s.db"
    with pytest.raises(error) as info:
        symreward.evolve(db=db, backend="inprocess", **kwargs)
    assert needle in str(info.value), str(info.value)
    assert not db.exists()


def test_evolve_needs_a_path_for_db(no_training) -> None:
    with pytest.raises(TypeError, match="db: expected a path"):
        symreward.evolve(db=None)


def test_open_store_needs_a_path() -> None:
    with pytest.raises(TypeError, match="path: expected a path"):
        symreward.open_store(3)


@pytest.fixture()
def store(tmp_path) -> Path:
    return F.evolution_store(tmp_path / "e.db", generations=2, pop=3)


FAST = {"semantic": False, "simplify": False}


@pytest.mark.parametrize(("options", "error", "needle"), [
    ({"n_best": -5}, ValueError, "options['n_best']: must be >= 1, got -5"),
    ({"n_best": 2.5}, TypeError, "options['n_best']: expected an integer"),
    ({"n_resamples": 10}, ValueError, "options['n_resamples']: must be >= 100"),
    ({"timeout_s": 0.0}, ValueError, "options['timeout_s']: must be >= 0.1"),
    ({"simplify": "no"}, TypeError, "options['simplify']: expected True or False"),
    ({"holm_family": "x"}, ValueError, "options['holm_family']: must be one of"),
    ({"nbest": 3}, TypeError, "options: unknown report option 'nbest'"),
])
def test_analyze_checks_its_options_like_the_command_line(store, options, error,
                                                          needle) -> None:
    with pytest.raises(error) as info:
        symreward.analyze(store, stats=False, options={**FAST, **options})
    assert needle in str(info.value), str(info.value)


def test_analyze_refuses_a_file_as_its_latex_folder(store, tmp_path) -> None:
    target = tmp_path / "taken"
    target.write_text("not a folder")
    with pytest.raises(ValueError, match="latex .*taken: is a file, not a folder"):
        symreward.analyze(store, stats=False, latex=target, options=FAST)
    assert target.read_text() == "not a folder"
    with pytest.raises(TypeError, match="stats: expected True or False"):
        symreward.analyze(store, stats="yes", options=FAST)
    with pytest.raises(TypeError, match="options: expected a mapping"):
        symreward.analyze(store, options=[("n_best", 3)])


def test_analyze_with_good_options_still_reports(store, tmp_path) -> None:
    report = symreward.analyze(store, stats=False, latex=tmp_path / "tables",
                               options={**FAST, "n_best": 2})
    assert len(report["best_expressions"]) <= 2 and report["files"]


def test_the_command_line_uses_the_same_report_rules(store) -> None:
    from click.testing import CliRunner

    from cli import main

    res = CliRunner().invoke(main, ["analyze", str(store), "--best", "0"])
    assert res.exit_code == 2 and "--best" in res.output
    from symreward.analysis.options import REPORT_OPTIONS

    assert REPORT_OPTIONS["n_best"].least == 1 and REPORT_OPTIONS["n_resamples"].least == 100
