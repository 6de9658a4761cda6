"""Config layers, validation messages and JSON round trips (symreward.config)."""

from __future__ import annotations

import json

import pytest

from symreward.config import (
    QUICK_PRESET,
    ConfigError,
    RunConfig,
    diff_configs,
    from_dict,
    load_config,
    parse_set,
    to_dict,
    to_json,
)


def test_defaults_are_the_thesis_setup() -> None:
    cfg = load_config()
    assert (cfg.search.population, cfg.search.generations, cfg.search.tournament) == (500, 15, 5)
    assert (cfg.search.mutation, cfg.search.crossover, cfg.search.max_depth) == (0.3, 0.5, 17)
    assert cfg.training.algo == "ppo" and cfg.training.phases == 50
    assert cfg.training.phase_steps == 512 and cfg.training.total_timesteps == 25_600
    assert cfg.seed_base == 42 and cfg.env == "CartPole"


def test_layers_later_wins(tmp_path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('runs = 3\n[search]\npopulation = 64\nmutation = 0.4\n'
                    '[training.ppo]\nlearning_rate = 3e-4\n')
    cfg = load_config(path=path, quick=True, options={"runs": 5, "env": None},
                      overrides=["search.mutation=0.2"])
    assert cfg.search.population == 64          # file over quick
    assert cfg.search.generations == QUICK_PRESET["search"]["generations"]
    assert cfg.runs == 5                        # option over file
    assert cfg.search.mutation == 0.2           # --set over file
    assert cfg.training.ppo.learning_rate == 3e-4
    assert cfg.env == "CartPole"                # None options are skipped


@pytest.mark.parametrize(
    ("item", "key", "value"),
    [
        ("search.population=64", "search.population", 64),
        ("fitness.lambda_domain=2.5", "fitness.lambda_domain", 2.5),
        ("training.ppo.anneal_lr=false", "training.ppo.anneal_lr", False),
        ("env=HighGravity", "env", "HighGravity"),
        ('search.seed_exprs=["add(x, 1)", "v"]', "search.seed_exprs", ["add(x, 1)", "v"]),
        ("group = A1-2", "group", "A1-2"),
    ],
)
def test_parse_set_reads_toml_values(item, key, value) -> None:
    assert parse_set(item) == (key, value)


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        (["search.popsize=3"], "unknown config key 'search.popsize'; did you mean 'search.population'"),
        (["nope=1"], "unknown config key 'nope'"),
        (["training.ppo.lr=1"], "unknown config key 'training.ppo.lr'"),
        (["search.mutation=1.5"], "config key 'search.mutation': must be in [0, 1], got 1.5"),
        (["search.population=abc"], "config key 'search.population': expected an integer"),
        (["search.population=2.5"], "config key 'search.population': expected an integer"),
        (["runs=0"], "config key 'runs': must be >= 1"),
        (["training.algo=a2c"], "config key 'training.algo': must be one of ppo, dqn"),
        (["search.elitism=true"], "config key 'search.elitism': expected an integer"),
        (["search=3"], "config key 'search': is a table of keys"),
        (["search.population.x=3"], "config key 'search.population': is a value, not a table"),
        (["training.shaping_clip=[1, 0]"], "config key 'training.shaping_clip'"),
        (["training.ppo.hidden=[64]"], "config key 'training.ppo.hidden'"),
        (["search.tournament=0"], "config key 'search.tournament': must be >= 1"),
        (["search.elitism=500"], "config key 'search.elitism'"),
        (["training.ppo.num_minibatches=3"], "config key 'training.ppo.num_minibatches'"),
        (["fitness.domain_low=[0, 0, 0]"], "config key 'fitness.domain_low'"),
        (["novalue"], "--set expects KEY=VALUE"),
    ],
)
def test_bad_keys_and_values_name_the_key(overrides, needle) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(overrides=overrides)
    assert needle in str(info.value)
    assert "\n" not in str(info.value)


def test_bad_file_key_and_bad_toml(tmp_path) -> None:
    bad_key = tmp_path / "a.toml"
    bad_key.write_text("[search]\npopsize = 3\n")
    with pytest.raises(ConfigError, match="unknown config key 'search.popsize'"):
        load_config(path=bad_key)
    bad_toml = tmp_path / "b.toml"
    bad_toml.write_text("[search\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(path=bad_toml)
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_config(path=tmp_path / "missing.toml")


def test_json_round_trip_and_frozen() -> None:
    cfg = load_config(overrides=['search.seed_exprs=["add(x, 1)"]', "training.shaping_clip=[-1, 1]"])
    text = to_json(cfg)
    again = from_dict(json.loads(text))
    assert again == cfg and isinstance(again, RunConfig)
    assert again.search.seed_exprs == ("add(x, 1)",)
    with pytest.raises(AttributeError):
        cfg.runs = 3  # type: ignore[misc]


def test_diff_configs_ignores_execution_keys() -> None:
    a = to_dict(load_config())
    b = to_dict(load_config(overrides=["training.max_batch=8", "search.population=64"]))
    assert diff_configs(a, b) == [("search.population", 500, 64)]
