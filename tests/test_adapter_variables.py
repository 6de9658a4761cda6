"""Variable names of an adapted gymnasium environment from the run config (``env_variables``,
issue 13 section 3): the names reach the parser, the spec, the stored record and so the keys
and fingerprints; bad names are one-line ConfigErrors; the default naming is unchanged; a
stored config with names reads back as data and compares equal."""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import symreward.envs.adapter as adapter
from symreward.canonical import evaluation_fingerprint, key_from_values
from symreward.config import (ConfigError, EnvRecord, diff_configs, from_dict, load_config, to_dict,
                              with_legacy_values)
from symreward.envs import spec as spec_module
from symreward.envs.spec import env_spec
from symreward.expr import ExprError, parse_expr
from symreward.expr.pset import gp_pset
from test_envs_adapter import TOY_ID, ToyTrack, evolve_tiny

#: ToyTrack under an id of its own, so the names given here never meet the o0, o1 of TOY_ID
NAMED_ID = "SymrewardToyNamed-v0"
NAMES = ["pos", "vel"]
if NAMED_ID not in gymnasium.registry:
    gymnasium.register(id=NAMED_ID, entry_point=ToyTrack, max_episode_steps=40)


@pytest.fixture(autouse=True)
def _own_registry() -> Iterator[None]:
    """Each test starts with no registered specs (another test's analysis of a stored adapted
    run registers one process-wide) and ends with the process's registered specs as they were."""
    saved = dict(spec_module._STORED)
    spec_module._STORED.clear()
    yield
    spec_module._STORED.clear()
    spec_module._STORED.update(saved)


def named(**extra: object) -> dict:
    return {"env": NAMED_ID, "env_variables": NAMES, **extra}


def test_names_reach_the_spec_the_record_and_the_parser() -> None:
    cfg = load_config(overrides=[f"env={NAMED_ID}", 'env_variables=["pos", "vel"]'])
    assert cfg.env_variables == ("pos", "vel")
    assert cfg.env_spec.variables == ("pos", "vel")
    for name in (NAMED_ID, f"gym:{NAMED_ID}"):
        assert env_spec(name).variables == ("pos", "vel")
    base = adapter.gym_spec(NAMED_ID)
    assert base.variables == ("o0", "o1")  # the cached spec is left as it was
    assert env_spec(NAMED_ID).record() == {**base.record(), "variables": NAMES}
    assert cfg.env_spec.low == base.obs_low and cfg.fitness.domain_low == base.obs_low
    pset = gp_pset("signed", env=env_spec(cfg.env))
    assert str(parse_expr("pos * vel", pset)) == "mul(pos, vel)"
    with pytest.raises(ExprError, match=r"unknown name 'o0'.*variables .*: pos, vel"):
        parse_expr("o0 + 1", pset)
    spec_name = env_spec(cfg.env).name
    assert evaluation_fingerprint(cfg, env_variant=spec_name) != _fingerprint_with_o_names(cfg)
    values = np.arange(4.0)
    assert key_from_values(values, env=spec_name) != _key_with_o_names(values, spec_name)


def _fingerprint_with_o_names(cfg: object) -> str:
    spec_module._STORED.pop(f"gym:{NAMED_ID}")
    try:
        return evaluation_fingerprint(cfg, env_variant=f"gym:{NAMED_ID}")  # type: ignore[arg-type]
    finally:
        spec_module.register_stored_spec(adapter.with_variables(adapter.gym_spec(NAMED_ID), NAMES))


def _key_with_o_names(values: np.ndarray, name: str) -> str:
    spec_module._STORED.pop(name)
    try:
        return key_from_values(values, env=name)
    finally:
        spec_module.register_stored_spec(adapter.with_variables(adapter.gym_spec(NAMED_ID), NAMES))


@pytest.mark.parametrize("env", ["CartPole", "HighGravity", "MountainCar-v0", "Acrobot-v1"])
def test_built_in_environments_refuse_names(env: str) -> None:
    own = env_spec(env).variables
    with pytest.raises(ConfigError, match="env_variables.*built in.*" + ", ".join(own)):
        from_dict({"env": env, "env_variables": [f"n{i}" for i in range(len(own))]})


def test_gym_prefix_takes_names_for_a_built_in_id() -> None:
    cfg = load_config(options={"env": "gym:MountainCar-v0", "env_variables": ["pos", "vel"]})
    assert cfg.env_spec.variables == ("pos", "vel") and cfg.env_spec.id == "MountainCar-v0"


@pytest.mark.parametrize("names, message", [
    (["pos"], r"has 2 observation columns, got 1 variable names"),
    (["pos", "vel", "acc"], r"has 2 observation columns, got 3 variable names"),
    (["pos", "add"], r"'add' is the name of a function"),
    (["erc", "vel"], r"'erc' is the name of a function or terminal"),
    (["pos", "action"], r"'action' is the name of a function or terminal"),
    (["pi", "vel"], r"'pi' reads as a constant"),
    (["pos", "pos"], r"'pos' is given twice"),
    (["pos", "1v"], r"'1v' is not a name"),
    (["pos", "v-1"], r"'v-1' is not a name"),
    (["pos", "vélo"], r"'vélo' is not a name"),
    (["class", "vel"], r"'class' is not a name"),
    (["ARG1", "o1"], r"'ARG1' is reserved"),  # would collide with DEAP's placeholder of column 1
])
def test_bad_names_are_one_line_errors(names: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match="'env_variables': .*" + message) as info:
        load_config(options={"env": NAMED_ID, "env_variables": names})
    assert "\n" not in str(info.value)
    assert f"gym:{NAMED_ID}" not in spec_module._STORED  # nothing registered


def test_names_that_are_not_strings() -> None:
    with pytest.raises(ConfigError, match=r"env_variables\[1\]'.*expected a string"):
        load_config(options={"env": NAMED_ID, "env_variables": ["pos", 3]})


def test_one_naming_per_process() -> None:
    load_config(options=named())
    again = load_config(options=named())  # the same naming again
    assert again.env_spec.variables == ("pos", "vel")
    with pytest.raises(ConfigError, match="env_variables.*different specs"):
        load_config(options={"env": NAMED_ID, "env_variables": ["p", "q"]})
    with pytest.raises(ConfigError, match=r"in use in this process with the variables \['pos'"):
        load_config(options={"env": NAMED_ID})


def test_the_default_naming_is_unchanged() -> None:
    cfg = load_config(options={"env": TOY_ID})
    assert cfg.env_variables == () and cfg.env_spec.variables == ("o0", "o1")
    assert to_dict(cfg)["env_spec"] == adapter.gym_spec(TOY_ID).record()
    assert env_spec(TOY_ID) is adapter.gym_spec(TOY_ID)
    default = from_dict({})
    assert default.env_spec == EnvRecord() and default.env_variables == ()
    old = to_dict(default)
    del old["env_variables"]  # a config stored before the key existed
    assert diff_configs(with_legacy_values(old), to_dict(default)) == []
    assert from_dict(with_legacy_values(old), stored=True) == default


def test_a_stored_config_with_names_reads_back_as_data(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = load_config(options=named())
    stored = json.loads(json.dumps(to_dict(cfg)))
    spec_module._STORED.clear()  # a fresh process: nothing registered, no environment built

    def no_env(gym_id: str) -> None:
        raise AssertionError(f"a stored config built environment {gym_id!r}")

    monkeypatch.setattr(adapter, "_make_one", no_env)
    monkeypatch.setattr(adapter, "registered_id", no_env)
    back = from_dict(stored, stored=True)
    assert back == cfg and back.env_spec.variables == ("pos", "vel")
    monkeypatch.undo()
    assert load_config(options=named()) == back  # a user's config with the same names: resumes
    bad = json.loads(json.dumps(stored))
    bad["env_variables"] = ["p", "q"]
    with pytest.raises(ConfigError, match="env_variables.*differ from the variables its env_spec"):
        from_dict(bad, stored=True)


def test_evolve_with_named_variables(tmp_path: Path) -> None:
    db = tmp_path / "named.db"
    res = evolve_tiny(NAMED_ID, db, "--set", 'env_variables=["pos","vel"]',
                      "--set", 'search.seed_exprs=["pos * vel"]', generations=1)
    assert res.exit_code == 0, res.output
    conn = sqlite3.connect(db)
    (config_json,), = conn.execute("SELECT config_json FROM runs").fetchall()
    config = json.loads(config_json)
    assert config["env_variables"] == NAMES and config["env_spec"]["variables"] == NAMES
    exprs = [e for (e,) in conn.execute("SELECT expr FROM evaluations").fetchall()]
    assert "mul(pos, vel)" in exprs
    assert not any("o0" in e or "o1" in e for e in exprs)


def test_a_refused_config_registers_no_names() -> None:
    with pytest.raises(ConfigError, match="fitness.domain_low"):
        from_dict(named())  # CartPole's domain box: no env layer applied
    assert f"gym:{NAMED_ID}" not in spec_module._STORED
    assert env_spec(NAMED_ID).variables == ("o0", "o1")
