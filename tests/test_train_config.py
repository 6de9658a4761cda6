"""Issue 26, part 2: ``train`` takes ``--config`` and ``--set`` as ``evolve`` does, and the API's
``train()`` takes ``preset`` and ``overrides``; options beat the file, ``--set`` beats both."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

import symreward
from symreward.cli import main


def _train(tmp_path: Path, *args: str) -> dict:
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["train", "--seeds", "0", "--eval-every", "0", "--json",
                                    "--out", str(out), *args])
    assert res.exit_code == 0, res.output
    return json.loads((out / "config.json").read_text())


def test_set_overrides_a_training_hyperparameter(tmp_path) -> None:
    config = _train(tmp_path, "--steps", "512", "--set", "training.ppo.learning_rate=0.001",
                    "--set", "training.ppo.hidden=[32, 16]")
    assert config["config"]["learning_rate"] == 0.001 and config["config"]["hidden"] == [32, 16]


def test_a_config_file_chooses_algo_env_and_settings_and_options_beat_it(tmp_path) -> None:
    file = tmp_path / "my.toml"
    file.write_text('env = "HighGravity"\n[training]\nalgo = "dqn"\nshaping_mode = "potential"\n'
                    '[training.dqn]\nlearning_rate = 0.0005\n')
    config = _train(tmp_path, "--config", str(file), "--steps", "300")
    assert (config["algo"], config["env"], config["shaping_mode"]) == ("dqn", "HighGravity",
                                                                       "potential")
    assert config["config"]["learning_rate"] == 0.0005
    config = _train(tmp_path, "--config", str(file), "--steps", "512", "--algo", "ppo",
                    "--shaping-mode", "additive")
    assert (config["algo"], config["shaping_mode"]) == ("ppo", "additive")
    # --set comes last: it beats the file and the options
    config = _train(tmp_path, "--config", str(file), "--steps", "300",
                    "--set", "training.dqn.learning_rate=0.002")
    assert config["config"]["learning_rate"] == 0.002


def test_a_train_without_config_layers_stores_what_it_stored_before(tmp_path) -> None:
    """The defaults resolved through the config layers give the trainer's own defaults."""
    from symreward.hyperparams import build_rl_config
    from symreward.rl import config_to_dict

    config = _train(tmp_path, "--steps", "1024")
    assert config["config"] == config_to_dict(build_rl_config("ppo", total_timesteps=1024))
    assert "preset" not in config


@pytest.mark.parametrize(("args", "needle"), [
    (["--set", "training.ppo.learning_rat=1"], "unknown config key 'training.ppo.learning_rat'"),
    (["--set", "training.ppo.learning_rate=-1"], "training.ppo.learning_rate"),
    (["--config", "{missing}"], "cannot read config file"),
    (["--device", "tpu"], "--device"),
])
def test_config_errors_are_one_line(tmp_path, args, needle) -> None:
    args = [a.format(missing=tmp_path / "none.toml") for a in args]
    res = CliRunner().invoke(main, ["train", "--seeds", "0", "--steps", "512", *args])
    assert res.exit_code == 2, res.output
    errors = [line for line in res.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and needle in errors[0], res.output


def test_api_train_takes_a_preset_and_names_its_keyword_in_errors() -> None:
    results = symreward.train(seeds=[0], steps=512, eval_every=0, preset="thesis")
    assert results[0].total_steps == 512
    with pytest.raises(ValueError, match="^eval_episodes: must be >= 1"):
        symreward.train(seeds=[0], steps=512, eval_episodes=0)
    with pytest.raises(ValueError, match="unknown preset"):
        symreward.train(seeds=[0], steps=512, preset="nope")
