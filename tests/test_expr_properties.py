"""Property tests over random trees from DEAP's own generators."""

from __future__ import annotations

import random

import numpy as np
import torch
from deap import gp
from hypothesis import given, settings
from hypothesis import strategies as st

from symreward.expr import (
    MAX_ABS,
    compile_torch,
    default_pset,
    evaluate_numpy,
    evaluate_torch,
    make_pset,
    parse_expr,
    to_infix,
    to_prefix,
    tree_depth,
    tree_size,
)

SETTINGS = settings(max_examples=60, deadline=None)
GENERATORS = {"half": gp.genHalfAndHalf, "full": gp.genFull, "grow": gp.genGrow}
PSET_ACTION = make_pset(with_action=True)


@st.composite
def trees(draw, pset=None):
    pset = default_pset() if pset is None else pset
    gen = GENERATORS[draw(st.sampled_from(sorted(GENERATORS)))]
    min_depth = draw(st.integers(0, 3))
    max_depth = draw(st.integers(min_depth, 6))
    rng_state = random.getstate()
    random.seed(draw(st.integers(0, 2**32 - 1)))
    try:
        return gp.PrimitiveTree(gen(pset, min_depth, max_depth))
    finally:
        random.setstate(rng_state)


EXTREME = [0.0, -0.0, 1e300, -1e300, np.inf, -np.inf, np.nan, 1e-300, 1.0, -1.0, 4.8, -0.418]
extreme_states = st.integers(1, 40).flatmap(
    lambda n: st.lists(
        st.lists(st.one_of(st.sampled_from(EXTREME), st.floats(allow_nan=True, allow_infinity=True)),
                 min_size=4, max_size=4),
        min_size=n, max_size=n,
    )
)


@SETTINGS
@given(trees())
def test_prefix_round_trip_gives_the_same_tree(tree):
    back = parse_expr(to_prefix(tree))
    assert back == tree
    assert to_prefix(back) == to_prefix(tree)


@SETTINGS
@given(trees())
def test_infix_round_trip_gives_the_same_tree(tree):
    assert parse_expr(to_infix(tree)) == tree


@SETTINGS
@given(trees(PSET_ACTION))
def test_round_trip_with_action_terminal(tree):
    assert parse_expr(to_prefix(tree), PSET_ACTION) == tree
    assert parse_expr(to_infix(tree), PSET_ACTION) == tree


@SETTINGS
@given(trees())
def test_size_and_depth_match_deap(tree):
    assert tree_size(tree) == len(tree)
    assert tree_depth(tree) == tree.height


@SETTINGS
@given(trees(), extreme_states)
def test_evaluation_is_finite_everywhere(tree, rows):
    states = np.array(rows, dtype=np.float64)
    out = evaluate_numpy(tree, states)
    assert out.shape == (len(rows),) and out.dtype == np.float64
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= MAX_ABS)
    for dtype in (torch.float64, torch.float32):
        t_out = evaluate_torch(tree, torch.tensor(states, dtype=dtype))
        assert t_out.shape == (len(rows),) and t_out.dtype == dtype
        assert bool(torch.isfinite(t_out).all()) and float(t_out.abs().max()) <= MAX_ABS


def _cartpole_states(seed: int, n: int = 64) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, size=(n, 4)) * np.array([2.4, 3.0, 0.2095, 3.5])


@SETTINGS
@given(trees(), st.integers(0, 1000))
def test_numpy_and_torch_agree_on_states(tree, seed):
    states = _cartpole_states(seed)
    expected = evaluate_numpy(tree, states)
    got = evaluate_torch(tree, torch.tensor(states)).numpy()
    # same formulas in float64; only libm-level rounding of log/exp/pow may differ
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)


@SETTINGS
@given(trees(PSET_ACTION), st.integers(0, 1000))
def test_compiled_torch_equals_evaluate_torch(tree, seed):
    states = torch.tensor(_cartpole_states(seed))
    actions = torch.tensor(np.random.default_rng(seed).integers(0, 2, len(states)))
    fn = compile_torch(tree, PSET_ACTION)
    expected = evaluate_torch(tree, states, actions, pset=PSET_ACTION)
    for _ in range(2):  # second call exercises the constant-subtree cache
        assert torch.equal(fn(states, actions), expected)
    np.testing.assert_allclose(
        expected.numpy(), evaluate_numpy(tree, states.numpy(), actions.numpy(), pset=PSET_ACTION),
        rtol=1e-9, atol=1e-9,
    )


def test_very_deep_generated_tree_evaluates_without_recursion():
    pset = default_pset()
    x, neg = pset.mapping["x"], pset.mapping["neg"]
    tree = gp.PrimitiveTree([neg] * 5001 + [x])  # deeper than the parser allows
    states = _cartpole_states(0, n=8)
    expected = -states[:, 0]
    np.testing.assert_array_equal(evaluate_numpy(tree, states), expected)
    np.testing.assert_array_equal(compile_torch(tree)(torch.tensor(states)).numpy(), expected)
    assert tree_depth(tree) == 5001 and to_prefix(tree).count("neg(") == 5001
