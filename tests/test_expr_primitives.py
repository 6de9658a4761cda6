"""Protected operators on edge values, and the thesis's manual shaping function."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from symreward.expr import EPS, MANUAL_SHAPING, MAX_ABS, evaluate_numpy, evaluate_torch, parse_expr
from symreward.expr import primitives as P
from symreward.expr import _torch_ops as T

EDGE = np.array([0.0, -0.0, 1.0, -1.0, 0.5, -0.5, 2.0, -2.0, 3.0, -3.0, 1e-300, -1e-300, 1e-7,
                 1e300, -1e300, np.inf, -np.inf, np.nan, 1e6, -1e6, 2.5, -2.5, 5e-324])
PAIRS = np.array(list(itertools.product(EDGE, EDGE)))
BINARY = ["add", "sub", "mul", "div", "pow"]
UNARY = ["neg", "abs"]


@pytest.mark.parametrize("name", BINARY)
def test_binary_ops_finite_and_bounded_on_edge_values(name):
    out = P.PRIMITIVES[name][1](PAIRS[:, 0], PAIRS[:, 1])
    assert out.shape == (len(PAIRS),)
    assert np.all(np.isfinite(out))
    assert np.all(np.abs(out) <= MAX_ABS)


@pytest.mark.parametrize("name", UNARY)
def test_unary_ops_finite_and_bounded_on_edge_values(name):
    out = P.PRIMITIVES[name][1](EDGE)
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= MAX_ABS)


@pytest.mark.parametrize("name", BINARY + UNARY)
def test_torch_kernels_match_numpy_on_edge_values(name):
    arity = P.PRIMITIVES[name][0]
    args_np = [PAIRS[:, 0], PAIRS[:, 1]][:arity]
    expected = P.PRIMITIVES[name][1](*args_np)
    args_t = [T.sanitize(torch.tensor(a, dtype=torch.float64)) for a in args_np]
    got = T.KERNELS[name](*args_t).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=0)


def test_scalar_inputs_work():
    assert float(P.div(1.0, 0.0)) == MAX_ABS
    assert float(P.add(np.nan, 2.0)) == 2.0
    assert float(P.mul(np.inf, -1.0)) == -MAX_ABS


def test_div_is_exact_for_ordinary_denominators():
    rng = np.random.default_rng(1)
    a = rng.normal(size=1000) * 10
    b = rng.normal(size=1000) * 10
    b = b[np.abs(b) >= EPS]
    a = a[: len(b)]
    assert np.array_equal(P.div(a, b), a / b)
    assert P.div(0.2, 0.2095) == 0.2 / 0.2095


def test_div_near_zero_uses_signed_floor():
    assert P.div(1.0, 0.0) == MAX_ABS
    assert P.div(1.0, -0.0) == MAX_ABS  # signed zeros behave like +0
    assert P.div(1.0, -1e-9) == -MAX_ABS
    assert P.div(0.5, 1e-9) == 0.5 / EPS
    assert P.div(0.0, 0.0) == 0.0


def test_pow_definitions():
    assert P.pow(-2.0, 3.0) == -8.0
    assert P.pow(-2.0, 2.0) == 4.0
    assert P.pow(2.0, -1.0) == 0.5
    assert P.pow(0.0, 0.0) == 1.0
    assert P.pow(0.0, 2.0) == 0.0
    assert P.pow(0.0, -1.0) == MAX_ABS
    assert P.pow(-4.0, 0.5) == 2.0  # negative base, fractional exponent: |a| ** b
    assert P.pow(10.0, 1e300) == MAX_ABS
    assert P.pow(-10.0, 7.0) == -MAX_ABS  # odd exponent keeps the sign when saturating
    assert P.pow(9.0, 9.0 ** 9) == MAX_ABS
    assert P.pow(1e300, -1e300) == 0.0
    rng = np.random.default_rng(2)
    base, exp = rng.uniform(0.1, 5, 500), rng.uniform(-3, 3, 500)
    np.testing.assert_allclose(P.pow(base, exp), base ** exp, rtol=1e-14)


def test_nan_and_inf_inputs_are_sanitised_first():
    assert P.neg(np.nan) == 0.0
    assert P.abs(-np.inf) == MAX_ABS
    assert P.sub(np.inf, np.inf) == 0.0  # both clip to MAX_ABS


def _manual_formula(states: np.ndarray) -> np.ndarray:
    x, theta = states[:, 0], states[:, 2]
    return 1 - (np.abs(theta / 0.2095) + np.abs(x / 2.4)) / 2


def test_manual_function_equals_thesis_formula():
    rng = np.random.default_rng(3)
    states = rng.uniform(-1, 1, size=(2000, 4)) * np.array([4.8, 5.0, 0.418, 5.0])
    tree = parse_expr(MANUAL_SHAPING)
    np.testing.assert_allclose(evaluate_numpy(tree, states), _manual_formula(states), rtol=0, atol=1e-15)
    got = evaluate_torch(tree, torch.tensor(states)).numpy()
    np.testing.assert_allclose(got, _manual_formula(states), rtol=0, atol=1e-15)
    upright = np.zeros((1, 4))
    assert evaluate_numpy(tree, upright)[0] == 1.0
    edge = np.array([[2.4, 0.0, 0.2095, 0.0]])
    assert evaluate_numpy(tree, edge)[0] == pytest.approx(0.0, abs=1e-15)
