"""Canonical keys of trees and evaluation fingerprints (symreward.canonical)."""

from __future__ import annotations

import numpy as np

from symreward.canonical import canonical_key, evaluation_fingerprint, key_from_values, probe_states
from symreward.config import load_config
from symreward.expr import parse_expr


def _key(text: str) -> str:
    return canonical_key(parse_expr(text))


def test_equivalent_forms_share_a_key() -> None:
    assert _key("add(x, v)") == _key("add(v, x)")
    assert _key("mul(theta, 1)") == _key("theta")
    assert _key("sub(x, x)") == _key("0")
    assert _key("add(add(x, v), omega)") == _key("add(x, add(v, omega))")


def test_different_functions_differ() -> None:
    keys = {_key(t) for t in ["x", "v", "abs(x)", "add(x, 0.001)", "neg(x)", "mul(x, x)", "1"]}
    assert len(keys) == 7


def test_key_format_and_rounding() -> None:
    v = np.array([1.0, -0.0, 1e-12, 2.5])
    k = key_from_values(v)
    assert k.startswith("sem1:") and len(k) == 5 + 32
    assert key_from_values(v + 1e-14) == k          # float noise below 9 significant digits
    assert key_from_values(np.array([1.0, 0.0, 0.0, 2.5])) == k
    assert key_from_values(v * 1.001) != k


def test_probe_states_fixed_and_readonly() -> None:
    p = probe_states()
    assert p.shape == (256, 4) and not p.flags.writeable
    np.testing.assert_array_equal(p, probe_states())
    assert np.all(np.abs(p[:, 0]) <= 2.4) and np.all(np.abs(p[:, 2]) <= 0.2095)


def test_fingerprint_tracks_what_training_depends_on() -> None:
    base = load_config()
    fp = evaluation_fingerprint(base, env_variant="CartPole")
    same = [load_config(overrides=o) for o in (["training.max_batch=2"], ["search.population=9"],
                                                 ["runs=4"], ["group=x"], ["training.dqn.gamma=0.5"])]
    assert all(evaluation_fingerprint(c, env_variant="CartPole") == fp for c in same)
    differ = [load_config(overrides=o) for o in (["training.phases=10"], ["training.algo=dqn"],
                                                   ["training.ppo.learning_rate=1e-3"],
                                                   ["fitness.lambda_domain=1"])]
    assert all(evaluation_fingerprint(c, env_variant="CartPole") != fp for c in differ)
    assert evaluation_fingerprint(base, env_variant="HighGravity") != fp
