"""Stored configs are data (review 1.3, 1.4, 2.1): reading a store never imports a module or
builds an environment; a store holding a gymnasium-adapter run is analysed with a data-only
spec from its record; CartPole's spec record has one source."""

from __future__ import annotations

import dataclasses
import json
import shutil
import sqlite3
import sys
from pathlib import Path
from typing import Any

import pytest

from symreward.config import (LEGACY_VALUES, ConfigError, EnvRecord, _build, from_dict,
                              with_legacy_values)
from symreward.envs.spec import CARTPOLE, ENV_SPECS

# registers the custom gymnasium environment SymrewardToyTrack-v0 (reward: +1 on reaching
# x >= 1, -0.01 per other step; 40-step limit)
from tests.test_envs_adapter import TOY_ID, evolve_tiny, invoke

EVIL = "symreward_evil_marker_mod"


def test_cartpole_record_has_one_source() -> None:
    assert EnvRecord() == _build(EnvRecord, CARTPOLE.record(), "env_spec.")
    legacy = {k.removeprefix("env_spec."): v for k, v in LEGACY_VALUES.items()
              if k.startswith("env_spec.")}
    expected = {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(EnvRecord()).items()}
    assert legacy == expected


def test_unknown_env_is_an_error_not_cartpoles_record() -> None:
    with pytest.raises(ConfigError, match=r"^config key 'env': unknown environment 'NoSuchEnvironment-v9'"):
        from_dict({"env": "NoSuchEnvironment-v9"})


@pytest.fixture(scope="module")
def toy_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A store of one tiny evolve on the custom gymnasium environment (through the adapter)."""
    db = tmp_path_factory.mktemp("toy") / "toy.db"
    res = evolve_tiny(TOY_ID, db)
    assert res.exit_code == 0, res.output
    return db


def _json_line(output: str) -> Any:
    return json.loads(output[output.index("{"):] if "{" in output else output)


def test_adapter_store_is_analysed(toy_store: Path) -> None:
    (env,), = sqlite3.connect(toy_store).execute("SELECT env FROM runs").fetchall()
    assert env == f"gym:{TOY_ID}"
    res = invoke("analyze", str(toy_store), "--stats", "--json")
    assert res.exit_code == 0, res.output
    assert f"gym:{TOY_ID}" in res.output
    res = invoke("inspect", str(toy_store), "--best", "3")
    assert res.exit_code == 0, res.output
    assert any(v in res.output for v in ("o0", "o1"))


def test_analysis_builds_no_environment(toy_store: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import symreward.envs.adapter as adapter

    def refuse(*_: Any, **__: Any) -> Any:
        raise AssertionError("the analysis built an environment")

    monkeypatch.setattr(adapter, "gym_spec", refuse)
    monkeypatch.setattr(adapter, "_make_one", refuse)
    from symreward.analysis.load import open_store

    store = open_store(toy_store)
    assert set(store.runs["env_spec"]) == {f"gym:{TOY_ID}"}


@pytest.fixture()
def evil_store(toy_store: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, Path]:
    """A copy of the toy store whose run names ``<module>:Env-v0``, where importing the
    module (planted on sys.path) would write a marker file."""
    marker = tmp_path / "imported.marker"
    (tmp_path / f"{EVIL}.py").write_text(
        f"from pathlib import Path\nPath({str(marker)!r}).write_text('imported')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop(EVIL, None)
    db = tmp_path / "evil.db"
    shutil.copy(toy_store, db)
    conn = sqlite3.connect(db)
    name = f"{EVIL}:Env-v0"
    for run_id, text in conn.execute("SELECT run_id, config_json FROM runs").fetchall():
        config = json.loads(text)
        config["env"] = name
        config["env_spec"]["id"] = name
        conn.execute("UPDATE runs SET env = ?, config_json = ? WHERE run_id = ?",
                     (f"gym:{name}", json.dumps(config, sort_keys=True), run_id))
    conn.commit()
    conn.close()
    return db, marker


def test_reading_a_stored_config_imports_nothing(evil_store: tuple[Path, Path]) -> None:
    from symreward.experiments.definitions import ExperimentError
    from symreward.experiments.runner import _stored_run_config

    db, marker = evil_store
    (text,), = sqlite3.connect(db).execute("SELECT config_json FROM runs").fetchall()
    config = json.loads(text)
    cfg = from_dict(with_legacy_values(config), stored=True)
    assert cfg.env == f"{EVIL}:Env-v0" and cfg.env_spec.variables == ("o0", "o1")
    with pytest.raises(ExperimentError, match=r"^the stored search config names env "
                                              rf"'{EVIL}:Env-v0', not a built-in environment"):
        _stored_run_config(config)
    res = invoke("analyze", str(db), "--stats", "--json")
    assert res.exit_code == 0, res.output
    res = invoke("inspect", str(db), "--best", "2")
    assert res.exit_code == 0, res.output
    assert not marker.exists()
    assert EVIL not in sys.modules
    # the user's path resolves module:id, importing the module: the planted marker works
    with pytest.raises(ConfigError, match=r"^config key 'env': unknown environment"):
        from_dict(with_legacy_values(config))
    assert marker.exists()


def test_stored_record_of_a_built_in_env_must_match() -> None:
    data = with_legacy_values({"env": "MountainCar-v0"})  # fills CartPole's record
    with pytest.raises(ConfigError, match=r"^config key 'env_spec': records the spec of env"):
        from_dict(data, stored=True)
    spec = ENV_SPECS["MountainCar-v0"]
    box = {"domain_low": list(spec.obs_low), "domain_high": list(spec.obs_high)}
    cfg = from_dict({"env": "MountainCar-v0", "env_spec": spec.record(), "fitness": box},
                    stored=True)
    assert cfg.env_spec.id == "MountainCar-v0"
