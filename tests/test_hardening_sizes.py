"""Issue 22, item 1: every size that scales memory or time has an upper bound or enters the
memory estimate, checked before anything is written (no store file, no run row) and refused in
one ``Error:`` line (exit 2); a TOML value of the wrong type is an error even where a later
``--set`` overrides its key.

Nothing here trains or allocates at the refused sizes: the evaluator factory and the training
call fail the test if they are reached, and the machine's memory is set by monkeypatch where an
estimate decides.
"""

from __future__ import annotations

import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
import symreward.commands.train as train_cmd
from cli import main
from symreward.config import ConfigError, load_config

GIB = 2**30
#: The limits (symreward.config.MAX_*, symreward.hyperparams.MAX_*), spelled out so that this
#: file runs against code without them.
MAX_TOURNAMENT, MAX_DOMAIN_SAMPLES, MAX_RUNS, MAX_GENERATIONS = 1000, 10**6, 10_000, 100_000
MAX_STEPS, MAX_EVAL_EPISODES = 10**10, 1000
SMALL = ["--set", "search.population=4", "--set", "search.generations=1",
         "--set", "training.phases=2"]


@pytest.fixture()
def refused(monkeypatch):
    """The evaluator factory and the trainer fail the test if reached: refuse first."""
    def make(cfg):
        raise AssertionError("the evaluator must not be built for a config that is refused")

    def run_training(**kwargs):
        raise AssertionError("a refused training must not start")

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)
    monkeypatch.setattr(train_cmd, "run_training", run_training)


def _error_line(res) -> str:
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    errors = [line for line in res.stderr.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1, res.stderr
    return errors[0]


@pytest.mark.parametrize(("args", "needle"), [
    (["--set", "search.tournament=1000000000"],
     f"config key 'search.tournament': must be <= {MAX_TOURNAMENT}"),
    (["--set", "fitness.domain_samples=1000000000"],
     f"config key 'fitness.domain_samples': must be <= {MAX_DOMAIN_SAMPLES}"),
    (["--runs", "100000000"], f"--runs: must be <= {MAX_RUNS}, got 100000000"),
    (["--set", "runs=100000000"], f"config key 'runs': must be <= {MAX_RUNS}"),
    (["--set", "search.generations=1000000000"],
     f"config key 'search.generations': must be <= {MAX_GENERATIONS}"),
    (["--set", "training.final_steps=100000000000"],
     f"config key 'training.final_steps': must be <= {MAX_STEPS}"),
    (["--set", "fitness.schedule=compressed", "--set", "training.phases=100000000"],
     f"must be <= {MAX_STEPS}"),
    (["--set", "training.eval_episodes=1000000000"],
     f"config key 'training.eval_episodes': must be <= {MAX_EVAL_EPISODES}"),
    (["--set", "training.ppo.update_epochs=1000000000"],
     "config key 'training.ppo.update_epochs': must be <= 1000"),
])
def test_evolve_sizes_have_upper_bounds(tmp_path, refused, args, needle) -> None:
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *args])
    line = _error_line(res)
    assert needle in line, line
    assert not db.exists()


@pytest.mark.parametrize("sets", [
    ["training.dqn.batch_size=100000000"],
    ["training.dqn.train_frequency=1000000000"],
    ["training.dqn.num_envs=1000000000"],
])
def test_dqn_sizes_enter_the_memory_estimate(tmp_path, refused, monkeypatch, sets) -> None:
    monkeypatch.setattr("symreward.backends.resources.available_memory", lambda: 24 * GIB)
    db = tmp_path / "s.db"
    args = [a for s in sets for a in ("--set", s)]
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *SMALL, "--algo", "dqn",
                                    "--backend", "inprocess", *args])
    line = _error_line(res)
    assert line.startswith("Error: the run needs ~") and "24.0 GiB available" in line, line
    assert not db.exists()


def test_the_thesis_defaults_stay_within_the_bounds() -> None:
    from symreward import config, hyperparams

    assert (config.MAX_TOURNAMENT, config.MAX_DOMAIN_SAMPLES, config.MAX_RUNS,
            config.MAX_GENERATIONS) == (MAX_TOURNAMENT, MAX_DOMAIN_SAMPLES, MAX_RUNS,
                                        MAX_GENERATIONS)
    assert (hyperparams.MAX_STEPS, hyperparams.MAX_EVAL_EPISODES) == (MAX_STEPS,
                                                                      MAX_EVAL_EPISODES)
    cfg = load_config()
    assert cfg.search.tournament <= MAX_TOURNAMENT and cfg.runs <= MAX_RUNS
    load_config(overrides=[f"search.tournament={MAX_TOURNAMENT}", f"runs={MAX_RUNS}",
                           f"fitness.domain_samples={MAX_DOMAIN_SAMPLES}",
                           f"training.final_steps={MAX_STEPS}"])


@pytest.mark.parametrize(("args", "needle"), [
    (["--steps", str(10**15)], "'--steps': 1000000000000000 is not in the range 1<=x<=10000000000"),
    (["--eval-episodes", str(10**9)], "'--eval-episodes': 1000000000 is not in the range 1<=x<=1000"),
    (["--eval-every", str(10**15)], "'--eval-every'"),
])
def test_train_sizes_have_upper_bounds(tmp_path, refused, args, needle) -> None:
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["train", "--seeds", "0", "--db", str(db), *args])
    line = _error_line(res)
    assert needle in line, line
    assert not db.exists()


def test_train_that_does_not_fit_in_memory_is_refused_before_training(tmp_path, refused,
                                                                      monkeypatch) -> None:
    monkeypatch.setattr("symreward.backends.resources.available_memory", lambda: 1 * GIB)
    db, out = tmp_path / "s.db", tmp_path / "out"
    res = CliRunner().invoke(main, ["train", "--seeds", "0-4095", "--db", str(db),
                                    "--out", str(out)])
    line = _error_line(res)
    assert line.startswith("Error: the training needs ~") and "1.0 GiB available" in line, line
    assert "4096 agents training at once" in line and "--seeds, --steps" in line
    assert not db.exists() and not out.exists()


def test_train_at_its_defaults_fits_the_estimate() -> None:
    from symreward.backends import resources
    from symreward.hyperparams import DQNHyperparams, EvalConfig, PPOHyperparams

    for algo, hyper in (("ppo", PPOHyperparams()), ("dqn", DQNHyperparams())):
        need = resources.estimate_training_memory(algo, hyper, agents=20, steps=500_000,
                                                  evaluation=EvalConfig())
        assert need.total_bytes < 1 * GIB
        resources.check_training_memory(algo, hyper, agents=20, steps=500_000,
                                        evaluation=EvalConfig(), available=1 * GIB)


def test_a_toml_type_error_is_an_error_even_when_set_overrides_it(tmp_path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('runs = "many"\n[search]\npopulation = "abc"\n')
    with pytest.raises(ConfigError) as info:
        load_config(path=path, overrides=["search.population=10", "runs=2"])
    text = str(info.value)
    assert "config key 'runs': expected an integer" in text or \
        "config key 'search.population': expected an integer" in text, text
    assert str(path) in text and "\n" not in text
    path.write_text("[training.ppo]\nlearning_rate = -1.0\n")
    with pytest.raises(ConfigError, match="'training.ppo.learning_rate': must be > 0"):
        load_config(path=path, overrides=["training.ppo.learning_rate=0.001"])


def test_the_cli_names_the_file_not_the_option_for_a_bad_file_value(tmp_path, refused) -> None:
    path = tmp_path / "c.toml"
    path.write_text('runs = "many"\n')
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), "--config", str(path),
                                    "--runs", "2"])
    line = _error_line(res)
    assert "config key 'runs': expected an integer" in line and str(path) in line, line
    assert not line.startswith("Error: --runs") and not db.exists()
