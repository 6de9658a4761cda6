"""CartPole's special cases named by their reason on the spec and the env class (issue 25,
"CartPole leftovers in general code"): no ``is_cartpole`` outside the environments, and each
reason (storage compatibility, the default vocabulary, the training layer, the gymnasium front
end, the native kernels) gives CartPole what the old special case gave it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from symreward.envs.spec import ACROBOT, CARTPOLE, ENV_SPECS, MOUNTAINCAR, unnamed_env_spec

ROOT = Path(__file__).resolve().parents[1]


def test_no_is_cartpole_outside_the_environments() -> None:
    hits = [f"{path.relative_to(ROOT)}:{n}"
            for path in sorted((ROOT / "symreward").rglob("*.py"))
            if "envs" not in path.relative_to(ROOT / "symreward").parts[:1]
            for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
            if re.search(r"\bis_cartpole\b", line)]
    assert hits == []


def test_only_cartpole_is_the_legacy_default() -> None:
    assert [s.name for s in ENV_SPECS.values() if s.legacy_default] == ["CartPole"]
    assert unnamed_env_spec() is CARTPOLE
    assert CARTPOLE.stored_record() is None and CARTPOLE.stored_name() is None
    for spec in (MOUNTAINCAR, ACROBOT):
        assert spec.stored_record() == spec.record() and spec.stored_name() == spec.name


def test_cartpole_spec_reads_with_the_default_sets() -> None:
    from symreward.canonical import canonical_key
    from symreward.expr import parse_expr
    from symreward.expr.pset import default_pset, gp_pset, reading_pset

    assert gp_pset("signed", CARTPOLE) is default_pset() is gp_pset("signed")
    assert reading_pset(env=CARTPOLE) is reading_pset()
    assert reading_pset(with_action=True, env=CARTPOLE) is reading_pset(with_action=True)
    tree = parse_expr("sub(1, div(x, 2.4))", env=CARTPOLE)
    assert canonical_key(tree, env=CARTPOLE) == canonical_key(tree)


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_cartpole_training_layer_is_the_defaults(algo: str) -> None:
    from symreward.config import load_config
    from symreward.hyperparams import DQNHyperparams, PPOHyperparams
    from symreward.training.settings import min_train_steps, train_hyperparams

    defaults = PPOHyperparams() if algo == "ppo" else DQNHyperparams()
    for env in (None, "CartPole", "LongPole"):
        assert train_hyperparams(algo, None, env) == defaults
        assert train_hyperparams(algo, "thesis", env) == getattr(
            load_config(preset="thesis").training, algo)
    # CartPole's layer changes nothing: a variant's config is the defaults' but for its name
    assert (load_config(options={"env": "HighGravity"}).fitness, load_config(
        options={"env": "HighGravity"}).training) == (load_config().fitness,
                                                      load_config().training)
    assert min_train_steps("ppo") == min_train_steps("ppo", env="CartPole") == 512


def test_gym_front_end_ids() -> None:
    from symreward.envs.registration import registered_env_ids

    assert CARTPOLE.gym_api_id == registered_env_ids()[0] == "symreward/CartPole-v1"
    assert MOUNTAINCAR.gym_api_id == ACROBOT.gym_api_id == ""


def test_native_kind_and_constants_come_from_the_env_class() -> None:
    from symreward.envs.cartpole import THETA_THRESHOLD, X_THRESHOLD
    from symreward.native import abi
    from symreward.rl.fused import native_env_kind

    kinds = {"CartPole": abi.ENV_CARTPOLE, "MountainCar-v0": abi.ENV_MOUNTAINCAR,
             "Acrobot-v1": abi.ENV_ACROBOT}
    for name, spec in ENV_SPECS.items():
        env = spec.make_env([spec.make_params()] * 2)
        assert native_env_kind(env) == kinds[name]
        consts = env.native_consts()
        assert (consts.reset_low, consts.reset_high, consts.max_steps) == (
            env.reset_low, env.reset_high, env.max_episode_steps)
        cartpole = name == "CartPole"
        assert (consts.x_threshold, consts.theta_threshold) == (
            (X_THRESHOLD, THETA_THRESHOLD) if cartpole else (0.0, 0.0))
        assert type(env).UNIT_REWARD is cartpole
    assert native_env_kind(object()) is None
