"""sympy conversion, time-boxed simplification, agreement check, printers."""

from __future__ import annotations

import random
import time

import numpy as np
import pytest
import sympy
from deap import gp
from hypothesis import given, settings
from hypothesis import strategies as st

from symreward.expr import (
    MANUAL_SHAPING,
    default_pset,
    SimplifiedExpr,
    make_pset,
    parse_expr,
    simplify_tree,
    to_latex,
    to_sympy,
    tree_text,
)
from symreward.expr.evaluate import evaluate_numpy
from symreward.expr.symbolic import trees_agree


def test_to_sympy_maps_nodes_without_evaluating():
    theta, x = sympy.Symbol("theta", real=True), sympy.Symbol("x", real=True)
    expr = to_sympy(parse_expr(MANUAL_SHAPING), evaluate=True)
    expected = 1 - (sympy.Abs(theta / sympy.Float(0.2095)) + sympy.Abs(x / sympy.Float(2.4))) / 2
    assert sympy.simplify(expr - expected) == 0
    start = time.perf_counter()
    huge = to_sympy(parse_expr("9**9**9 * 9 + 9**9**9"))  # structural: nothing is computed
    assert time.perf_counter() - start < 1.0
    assert isinstance(huge, sympy.Add)


def test_simplify_manual_function_keeps_an_agreeing_form():
    tree = parse_expr(MANUAL_SHAPING)
    info = simplify_tree(tree)
    assert isinstance(info, SimplifiedExpr)
    assert info.agrees and info.status == "ok"
    assert info.prefix == MANUAL_SHAPING and info.size == 13 and info.depth == 5
    assert info.simplified is not None and info.simplified.startswith("1 - ")
    assert trees_agree(parse_expr(info.simplified), tree, ["x", "theta"])
    assert "theta" in info.latex


def test_simplify_cancels_when_it_agrees():
    info = simplify_tree(parse_expr("sub(add(x, v), v)"))
    assert info.simplified == "x" and info.simplified_prefix == "x" and info.agrees


def test_simplified_form_is_dropped_when_protected_semantics_differ():
    # sympy merges x**0.5 * x**0.5 into x**1.0, but protected pow uses |x| for negative x
    info = simplify_tree(parse_expr("mul(pow(x, 0.5), pow(x, 0.5))"))
    assert info.simplified is None and not info.agrees and info.status == "disagrees"
    assert info.latex == to_latex(parse_expr("mul(pow(x, 0.5), pow(x, 0.5))"))


def test_simplified_form_outside_the_language_is_dropped():
    info = simplify_tree(parse_expr("div(x, sub(v, v))"))  # sympy: zoo
    assert info.simplified is None and info.status == "unsupported"


def test_simplify_timeout_really_stops():
    start = time.perf_counter()
    info = simplify_tree(parse_expr("9**9**9 * 9"), timeout_s=0.5)
    assert time.perf_counter() - start < 3.0
    assert info.status == "timeout" and info.simplified is None
    assert info.infix == "9 ** 9 ** 9 * 9"


def test_simplify_with_action_and_custom_variables():
    pset = make_pset(("a", "b"), with_action=True)
    info = simplify_tree(parse_expr("add(mul(a, action), mul(action, a))", pset))
    assert info.agrees and info.simplified == "2 * a * action"


def test_latex_and_tree_text():
    tree = parse_expr(MANUAL_SHAPING)
    assert to_latex(tree) == (
        r"1 - \frac{\left|\frac{\theta}{0.2095}\right| + \left|\frac{x}{2.4}\right|}{2}"
    )
    assert to_latex(parse_expr("(-x) ** 2 * 1e-05")) == r"{\left(-x\right)}^{2} \cdot 1 \cdot 10^{-5}"
    lines = tree_text(tree).splitlines()
    assert lines[0] == "sub" and lines[1] == "├── 1" and lines[2] == "└── div"
    assert len(lines) == 13


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_simplify_random_trees_gives_consistent_results(seed):
    state = random.getstate()
    random.seed(seed)
    try:
        tree = gp.PrimitiveTree(gp.genHalfAndHalf(default_pset(), 1, 3))
    finally:
        random.setstate(state)
    info = simplify_tree(tree, timeout_s=1.0)
    assert info.status in {"ok", "timeout", "disagrees", "unsupported", "error"}
    assert info.agrees == (info.simplified is not None) == (info.status == "ok")
    if info.simplified is not None:
        simple = parse_expr(info.simplified)
        assert simple == parse_expr(info.simplified_prefix)
        assert trees_agree(simple, tree, ["x", "v", "theta", "omega"])


# Regression (Hypothesis seed 433): sympy rewrites 1 / a**b as a**-b, which is false where the
# protected pow saturates (small |a|, large |b|); the probes used to depend on the variable list,
# so simplify_tree's check (variables of the tree) and trees_agree over all four disagreed.
_SATURATING_POW_TREES = [
    "div(omega, mul(abs(x), pow(v, omega)))",
    "div(1, pow(v, omega))",
    "div(pow(x, v), pow(x, omega))",
    "mul(pow(v, omega), pow(v, x))",
]
_CARTPOLE = ["x", "v", "theta", "omega"]


@pytest.mark.parametrize("prefix", _SATURATING_POW_TREES)
def test_simplified_text_agrees_with_tree_on_any_variable_list(prefix):
    tree = parse_expr(prefix)
    info = simplify_tree(tree, timeout_s=10.0)
    if info.status == "ok":
        simple = parse_expr(info.simplified)
        for names in (_CARTPOLE, _CARTPOLE[::-1], ["omega", "x", "v"]):
            assert trees_agree(simple, tree, names), (info.simplified, names)


def test_saturating_pow_rewrite_is_not_reported_as_agreeing():
    tree = parse_expr("div(omega, mul(abs(x), pow(v, omega)))")
    rewritten = parse_expr("omega * v ** -omega / abs(x)")
    # v ** omega saturates at MAX_ABS here, v ** -omega does not: the two really differ
    states = np.array([[0.4037, 0.0087, 0.0, -3.06]])
    assert not np.isclose(evaluate_numpy(tree, states), evaluate_numpy(rewritten, states), rtol=1e-3)
    assert not trees_agree(tree, rewritten, _CARTPOLE)
    info = simplify_tree(tree, timeout_s=10.0)
    assert info.status == "disagrees" and info.simplified is None


def test_probe_values_of_a_variable_do_not_depend_on_the_variable_list():
    from symreward.expr.symbolic import probe_states

    full, actions_full = probe_states(_CARTPOLE)
    some, actions_some = probe_states(["omega", "x", "v", "action"])
    for j, name in enumerate(["omega", "x", "v"]):
        np.testing.assert_array_equal(some[:, j], full[:, _CARTPOLE.index(name)])
    np.testing.assert_array_equal(actions_some, actions_full)
    assert len({full[:, j].tobytes() for j in range(4)}) == 4  # columns differ from one another
