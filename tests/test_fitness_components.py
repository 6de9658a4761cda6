"""Fitness components against hand-computed values (symreward.fitness)."""

from __future__ import annotations

import numpy as np
import pytest

from symreward.fitness import (
    compute_fitness,
    const_penalty,
    domain_penalty,
    domain_states,
    forgetting_penalty,
    learning_curve,
    volatility_penalty,
)


def test_learning_curve_bins_by_end_step_and_carries_forward() -> None:
    # phases of 10 steps: (0,10], (10,20], (20,30], (30,40]
    ends = np.array([4, 10, 11, 25, 41])
    lengths = np.array([4, 6, 20, 30, 99])  # the episode ending at 41 is past the 4 phases
    c = learning_curve(ends, lengths, phase_steps=10, n_phases=4)
    np.testing.assert_array_equal(c.steps, [10, 20, 30, 40])
    # phase 0: mean(4, 6) = 5; phase 1: 20; phase 2: 30; phase 3: none ended -> repeat 30
    np.testing.assert_allclose(c.mean_length, [5.0, 20.0, 30.0, 30.0])
    assert c.to_json_dict() == {"steps": [10, 20, 30, 40], "mean_length": [5.0, 20.0, 30.0, 30.0]}


def test_learning_curve_zero_before_first_episode() -> None:
    c = learning_curve(np.array([25]), np.array([25]), phase_steps=10, n_phases=3)
    np.testing.assert_allclose(c.mean_length, [0.0, 0.0, 25.0])


def test_learning_curve_rejects_mismatched_arrays() -> None:
    with pytest.raises(ValueError):
        learning_curve(np.array([1, 2]), np.array([1]), phase_steps=10, n_phases=3)


def test_domain_penalty_is_mean_violation_of_unit_interval() -> None:
    # violations: -0.5 -> 0.5, 0.3 -> 0, 1.0 -> 0, 3.0 -> 2.0 ; mean = 2.5 / 4
    assert domain_penalty(np.array([-0.5, 0.3, 1.0, 3.0])) == pytest.approx(0.625)
    assert domain_penalty(np.array([np.nan])) > 1e9


def test_const_penalty_threshold() -> None:
    assert const_penalty(np.array([2.0, 2.0, 2.0]), threshold=1e-6) == 1.0
    # variance of [0, 1] is 0.25
    assert const_penalty(np.array([0.0, 1.0]), threshold=0.25) == 0.0
    assert const_penalty(np.array([0.0, 1.0]), threshold=0.2501) == 1.0


def test_forgetting_and_volatility() -> None:
    curve = np.array([10.0, 50.0, 30.0, 40.0])
    assert forgetting_penalty(curve) == 10.0            # peak 50, last 40
    assert forgetting_penalty(np.array([1.0, 2.0, 3.0])) == 0.0
    # mean 32.5; deviations -22.5, 17.5, -2.5, 7.5; var = (506.25+306.25+6.25+56.25)/4 = 218.75
    assert volatility_penalty(curve) == pytest.approx(np.sqrt(218.75))


def test_total_is_weighted_sum() -> None:
    curve = np.array([10.0, 50.0, 30.0, 40.0])
    values = np.array([-1.0, 0.5, 2.0, 0.5])           # domain = (1 + 0 + 1 + 0) / 4 = 0.5
    r = compute_fitness(curve, values, lambda_domain=100.0, lambda_const=1000.0,
                        const_threshold=1e-6, lambda_forgetting=2.0, lambda_volatility=0.5)
    assert r.components["performance"] == 130.0
    assert r.components["domain"] == 0.5
    assert r.components["const"] == 0.0
    assert r.components["forgetting"] == 10.0
    expected = 130.0 - 100.0 * 0.5 - 0.0 - 2.0 * 10.0 - 0.5 * np.sqrt(218.75)
    assert r.total == pytest.approx(expected)
    constant = compute_fitness(curve, np.ones(4), lambda_domain=1.0, lambda_const=1000.0,
                               const_threshold=1e-6)
    assert constant.components["const"] == 1.0 and constant.total == pytest.approx(130.0 - 1000.0)


def test_domain_states_are_deterministic_and_in_the_box() -> None:
    lo, hi = (-4.8, -3.0, -0.418, -3.5), (4.8, 3.0, 0.418, 3.5)
    a = domain_states(low=lo, high=hi, n=500, seed=0)
    b = domain_states(low=lo, high=hi, n=500, seed=0)
    assert a.shape == (500, 4)
    np.testing.assert_array_equal(a, b)
    assert np.all(a >= lo) and np.all(a <= hi)
    assert not np.array_equal(a, domain_states(low=lo, high=hi, n=500, seed=1))
