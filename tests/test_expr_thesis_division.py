"""The thesis's protected division ``adiv(a, b) = a / (|b| + EPS)`` in every evaluator, printer,
parser and primitive set (symreward.expr)."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest
import sympy
import torch

from symreward.expr import (EPS, MAX_ABS, ExprError, compile_torch, default_pset, evaluate_numpy,
                            evaluate_torch, gp_pset, make_pset, parse_expr, reading_pset,
                            simplify_tree, to_infix, to_latex, to_prefix, to_sympy)
from symreward.expr import _torch_ops as T
from symreward.expr import primitives as P
from symreward.expr.pset import PRIMITIVE_SETS, pset_primitives
from symreward.expr.symbolic import eps_symbol

EDGE = np.array([0.0, -0.0, 1.0, -1.0, 0.5, -0.5, 2.0, -2.0, 1e-300, -1e-300, 1e-7, -1e-7,
                 1e300, -1e300, np.inf, -np.inf, np.nan, 1e6, -1e6, 5e-324, -5e-324])
PAIRS = np.array(list(itertools.product(EDGE, EDGE)))
STATE_COLS = 4


def test_negative_denominator_gives_the_sign_of_the_numerator() -> None:
    assert float(P.adiv(1.0, -2.0)) == 1.0 / (2.0 + EPS)
    assert float(P.adiv(1.0, -2.0)) == pytest.approx(0.5, rel=1e-5)
    assert float(P.adiv(-1.0, -2.0)) == pytest.approx(-0.5, rel=1e-5)
    assert float(P.div(1.0, -2.0)) == -0.5  # the signed division is unchanged
    a = np.array([3.0, -3.0, 0.7])
    np.testing.assert_array_equal(P.adiv(a, -a), P.adiv(a, a))


@pytest.mark.parametrize("den", [0.0, -0.0, 1e-300, -1e-300, 5e-324, -5e-324, 1e-9, -1e-9])
def test_zero_and_tiny_denominators_saturate_with_the_numerator_sign(den: float) -> None:
    assert float(P.adiv(1.0, den)) == pytest.approx(MAX_ABS, rel=1e-3)
    assert float(P.adiv(-1.0, den)) == pytest.approx(-MAX_ABS, rel=1e-3)
    assert float(P.adiv(0.0, den)) == 0.0
    assert float(P.adiv(1.0, den)) > 0 > float(P.adiv(-1.0, den))


def test_nan_and_inf_inputs_are_sanitised_first() -> None:
    assert float(P.adiv(np.nan, 2.0)) == 0.0
    assert float(P.adiv(1.0, np.nan)) == 1.0 / EPS  # nan -> 0
    assert float(P.adiv(np.inf, -1.0)) == MAX_ABS / (1.0 + EPS)
    assert float(P.adiv(-np.inf, 0.0)) == -MAX_ABS
    assert float(P.adiv(1.0, -np.inf)) == 1.0 / (MAX_ABS + EPS)
    out = P.adiv(PAIRS[:, 0], PAIRS[:, 1])
    assert out.shape == (len(PAIRS),)
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= MAX_ABS)
    signs = np.sign(P.sanitize(PAIRS[:, 0]))
    assert np.all((np.sign(out) == signs) | (out == 0))


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_torch_kernel_matches_numpy_on_edge_values(dtype: torch.dtype) -> None:
    args = [T.sanitize(torch.tensor(PAIRS[:, i], dtype=dtype)) for i in range(2)]
    got = T.KERNELS["adiv"](*args)
    assert got.dtype == dtype
    expected = P.adiv(*(a.double().numpy() for a in args))
    rtol = 0 if dtype == torch.float64 else 1e-6
    np.testing.assert_allclose(got.double().numpy(), expected, rtol=rtol, atol=0)


def _random_states(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    states = rng.normal(size=(n, STATE_COLS)) * rng.choice([1e-8, 1e-3, 1.0, 10.0, 1e7], (n, STATE_COLS))
    states[rng.random((n, STATE_COLS)) < 0.05] = 0.0
    states[rng.random((n, STATE_COLS)) < 0.02] = np.nan
    states[rng.random((n, STATE_COLS)) < 0.02] = -np.inf
    return states


TREES = ["adiv(x, v)", "adiv(1, sub(theta, 0.1))", "add(adiv(x, neg(omega)), adiv(v, mul(x, theta)))",
         "adiv(adiv(x, v), adiv(theta, -0.5))", "pow(adiv(omega, x), 2)"]


@pytest.mark.parametrize("text", TREES)
def test_numpy_torch_and_compiled_torch_agree_on_random_inputs(text: str) -> None:
    tree = parse_expr(text)
    states = _random_states(2000, 7)
    ref = evaluate_numpy(tree, states)
    assert np.all(np.isfinite(ref)) and np.all(np.abs(ref) <= MAX_ABS)
    t = torch.tensor(states, dtype=torch.float64)
    # pow's libm differs from numpy's by an ulp; the division itself is the same IEEE operation
    np.testing.assert_allclose(evaluate_torch(tree, t).numpy(), ref, rtol=1e-12, atol=0)
    np.testing.assert_allclose(compile_torch(tree)(t).numpy(), ref, rtol=1e-12, atol=0)


@pytest.mark.parametrize("text", TREES[:4])
def test_sympy_form_evaluates_to_the_same_values(text: str) -> None:
    """sympy's own numeric substitution (no lambdify, no strings) on unclipped inputs."""
    tree = parse_expr(text)
    expr = to_sympy(tree, evaluate=True)
    syms = {s.name: s for s in expr.free_symbols}
    rng = np.random.default_rng(3)
    states = rng.uniform(-2.0, 2.0, size=(40, STATE_COLS))
    want = evaluate_numpy(tree, states)
    for row, expected in zip(states, want):
        if abs(expected) >= MAX_ABS:
            continue
        subs = {syms[n]: sympy.Float(float(v), 30) for n, v in zip(("x", "v", "theta", "omega"), row)
                if n in syms}
        subs[eps_symbol()] = sympy.Float(EPS, 30)
        assert float(expr.subs(subs)) == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_sympy_uses_the_absolute_value_of_the_denominator() -> None:
    expr = to_sympy(parse_expr("adiv(x, v)"), evaluate=True)
    x, v = sympy.Symbol("x", real=True), sympy.Symbol("v", real=True)
    assert sympy.simplify(expr - x / (sympy.Abs(v) + eps_symbol())) == 0
    value = expr.subs({x: 1, v: -2, eps_symbol(): 0})
    assert value == sympy.Rational(1, 2)


#: The end of a LaTeX fraction whose denominator is ``eps + |b|`` (how a kept adiv prints).
ADIV_DENOMINATOR = re.compile(r"\}\{\\varepsilon \+ \\left\|\{[^{}]+\}\\right\|\}$")


# keeps_adiv: the simplified form keeps adiv exactly where the denominator's sign is unknown
# (v, x); where it is known (2, v**2, -2) |b| + eps is an ordinary positive denominator.
@pytest.mark.parametrize(("text", "keeps_adiv"), [
    ("adiv(x, neg(v))", True), ("mul(adiv(1, x), 2)", True), ("abs(adiv(x, v))", True),
    ("add(adiv(x, 2), adiv(x, 2))", False), ("adiv(x, mul(v, v))", False),
    ("sub(x, adiv(x, -2))", False)])
def test_simplification_is_kept_and_correct_for_negative_denominators(text: str,
                                                                       keeps_adiv: bool) -> None:
    tree = parse_expr(text)
    info = simplify_tree(tree, timeout_s=10.0)
    assert info.status == "ok" and info.agrees, info
    simple = parse_expr(info.simplified_prefix)
    # moderate values: sympy does not model the clip at MAX_ABS, only the division itself
    states = -np.random.default_rng(11).uniform(1e-3, 3.0, size=(500, STATE_COLS))
    np.testing.assert_allclose(evaluate_numpy(simple, states), evaluate_numpy(tree, states),
                               rtol=1e-9, atol=1e-12)
    assert ("adiv" in info.simplified_prefix) == keeps_adiv, info.simplified_prefix
    if keeps_adiv:  # the LaTeX denominator is |b| + eps, as adiv means
        assert ADIV_DENOMINATOR.search(info.latex), info.latex
    else:
        assert "\\left|" not in info.latex, info.latex


def test_simplified_form_keeps_adiv_where_the_denominator_allows() -> None:
    info = simplify_tree(parse_expr("adiv(x, neg(v))"), timeout_s=10.0)
    assert info.simplified_prefix == "adiv(x, v)"
    assert info.latex == "\\frac{x}{\\varepsilon + \\left|{v}\\right|}"


def test_latex_and_infix_printing() -> None:
    tree = parse_expr("sub(1, adiv(x, neg(v)))")
    assert to_latex(tree) == "1 - \\frac{x}{\\left|-v\\right| + \\varepsilon}"
    assert to_infix(tree) == "1 - adiv(x, -v)"
    assert to_prefix(parse_expr(to_infix(tree))) == to_prefix(tree)
    assert to_infix(parse_expr("x / v")) == "x / v"  # '/' is always the signed div


def test_primitive_sets() -> None:
    assert pset_primitives(default_pset()) == ("add", "sub", "mul", "div", "pow", "neg", "abs")
    assert pset_primitives(gp_pset("signed")) == PRIMITIVE_SETS["signed"]
    assert gp_pset("signed") is default_pset()
    thesis = gp_pset("thesis")
    assert pset_primitives(thesis) == ("add", "sub", "mul", "adiv", "pow", "neg", "abs")
    # the reading set holds the whole language: both divisions and the extended functions
    from symreward.expr.primitives import EXTENDED

    assert pset_primitives(reading_pset()) == PRIMITIVE_SETS["signed"] + ("adiv",) + EXTENDED
    assert pset_primitives(default_pset()) == PRIMITIVE_SETS["signed"]  # not changed by the copy
    assert pset_primitives(make_pset(with_action=True, division="thesis"))[3] == "adiv"
    with pytest.raises(ValueError, match="unknown division"):
        make_pset(division="floor")
    with pytest.raises(ValueError):
        gp_pset("any")


def test_parse_errors_name_the_allowed_primitives_of_the_set() -> None:
    thesis, signed = gp_pset("thesis"), default_pset()
    with pytest.raises(ExprError, match=r"'div'.*not in this primitive set.*adiv/2") as info:
        parse_expr("div(x, 2)", thesis)
    assert "div/2," not in str(info.value).replace("adiv/2", "")
    with pytest.raises(ExprError, match=r"'div' at position 2 .*functions: add/2, sub/2, mul/2, adiv/2"):
        parse_expr("x / 2", thesis)
    with pytest.raises(ExprError, match=r"'adiv'.*not in this primitive set.*functions: add/2, sub/2, "
                                        r"mul/2, div/2, pow/2, neg/1, abs/1$"):
        parse_expr("adiv(x, 2)", signed)
    assert to_prefix(parse_expr("adiv(x, 2)", thesis)) == "adiv(x, 2)"
    assert to_prefix(parse_expr("add(div(x, 2), adiv(x, 2))")) == "add(div(x, 2), adiv(x, 2))"


def test_reading_set_shares_the_signed_sets_nodes() -> None:
    tree = parse_expr("add(x, 0.25)")
    assert type(tree[2]) is default_pset().mapping["erc"]
    assert tree[1] is default_pset().mapping["x"]
    assert parse_expr("add(x, 0.25)") == parse_expr("add(x, 0.25)", default_pset())


def test_training_shaping_evaluates_adiv_apart_from_div() -> None:
    from symreward.rl.config import Shaping
    from symreward.rl.shaping import PopulationShaping

    shapings = [Shaping(tree=parse_expr("adiv(1, x)")), Shaping(tree=parse_expr("div(1, x)"))]
    assert shapings[0].key != shapings[1].key
    shaping = PopulationShaping(shapings, device=torch.device("cpu"))
    obs = torch.tensor([[-2.0, 0.0, 0.0, 0.0], [-2.0, 0.0, 0.0, 0.0]], dtype=torch.float32)
    out = shaping(obs, agent_dim=0)
    assert out[0].item() == pytest.approx(0.5, rel=1e-5) and out[1].item() == -0.5
