"""Whitelist parser: both forms, precedence, clear errors, limits and injection attempts."""

from __future__ import annotations

import random
import time

import numpy as np
import pytest
from deap import gp

from symreward.expr import (
    MANUAL_SHAPING,
    MAX_ABS,
    MAX_DEPTH,
    MAX_TEXT_LENGTH,
    ExprError,
    default_pset,
    evaluate_numpy,
    make_pset,
    parse_expr,
    to_infix,
    to_prefix,
)


def test_prefix_and_infix_give_the_same_tree():
    prefix = parse_expr(MANUAL_SHAPING)
    infix = parse_expr("1 - (abs(theta/0.2095) + abs(x/2.4))/2")
    assert prefix == infix
    assert to_prefix(prefix) == MANUAL_SHAPING


def test_mixed_forms_are_accepted():
    assert to_prefix(parse_expr("add(x, 1) * 2")) == "mul(add(x, 1), 2)"


@pytest.mark.parametrize(
    ("text", "prefix"),
    [
        ("-2 ** 2", "neg(pow(2, 2))"),
        ("2 ** -1", "pow(2, -1)"),
        ("x ** v ** 2", "pow(x, pow(v, 2))"),
        ("-x ** 2", "neg(pow(x, 2))"),
        ("(-x) ** 2", "pow(neg(x), 2)"),
        ("x - -0.5", "sub(x, -0.5)"),
        ("-(0.5)", "neg(0.5)"),
        ("-0.5 * x", "mul(-0.5, x)"),
        ("-x * v", "mul(neg(x), v)"),
        ("x - v - omega", "sub(sub(x, v), omega)"),
        ("x / v / 2", "div(div(x, v), 2)"),
        ("x + v * theta", "add(x, mul(v, theta))"),
        ("+x", "x"),
        ("1e-3", "0.001"),
        (".5", "0.5"),
        ("neg(-0.25)", "neg(-0.25)"),
        ("  abs( x )\n", "abs(x)"),
    ],
)
def test_infix_precedence_matches_python(text, prefix):
    assert to_prefix(parse_expr(text)) == prefix


def test_python_semantics_of_precedence_on_values():
    states = np.array([[1.5, -0.5, 0.1, 2.0]])
    for text, value in [("-2 ** 2", -4.0), ("2 ** -1", 0.5), ("x - v - omega", 0.0), ("-x ** 2", -2.25)]:
        assert evaluate_numpy(parse_expr(text), states)[0] == pytest.approx(value)


def test_numbers_keep_int_and_float():
    tree = parse_expr("add(1, 1.0)")
    assert [type(n.value) for n in tree[1:]] == [int, float]
    assert to_infix(tree) == "1 + 1.0"


def test_parsed_constants_are_ephemeral_nodes_of_the_pset():
    pset = default_pset()
    tree = parse_expr("add(x, 0.25)")
    assert type(tree[2]) is pset.mapping["erc"]
    assert tree[1] is pset.mapping["x"]


@pytest.mark.parametrize(
    ("text", "position", "fragment"),
    [
        ("add(x, y)", 7, "unknown name 'y'"),
        ("add(x)", 5, "takes 2 arguments, got 1"),
        ("add(x, v, theta)", 8, "takes 2 arguments"),
        ("neg(x, v)", 5, "takes 1 argument"),
        ("x(1)", 0, "is a variable"),
        ("add", 0, "is a function"),
        ("add(x, v", 8, "')' to close the call"),
        ("(x + v", 6, "')' to close '('"),
        ("x +", 3, "expected a number, a name or '('"),
        ("x v", 2, "after a complete expression"),
        ("", 0, "empty expression"),
        ("x ^ 2", 2, "write powers as a ** b"),
        ("x % 2", 2, "character '%'"),
        ("1e999", 0, "too large"),
        ("10000000", 0, "too large"),
        ("9" * 40, 0, "at most 32"),
        ("\u0663", 0, "is not allowed"),  # non-ASCII digit
    ],
)
def test_errors_name_position_and_what_is_allowed(text, position, fragment):
    with pytest.raises(ExprError) as info:
        parse_expr(text)
    assert info.value.position == position
    assert fragment in str(info.value)
    assert f"position {position}" in str(info.value)


def test_unknown_name_lists_allowed_names():
    with pytest.raises(ExprError, match=r"variables: x, v, theta, omega; functions: add/2"):
        parse_expr("velocity")


def test_action_only_with_action_pset():
    with pytest.raises(ExprError):
        parse_expr("add(x, action)")
    tree = parse_expr("add(x, action)", make_pset(with_action=True))
    assert to_prefix(tree) == "add(x, action)"


INJECTIONS = [
    "__import__('os').system('touch /tmp/pwned')",
    "__import__(\"os\").system(\"touch /tmp/pwned\")",
    "().__class__.__base__.__subclasses__()",
    "x.__class__",
    "x.real",
    "lambda: 1",
    "(lambda: __import__('os'))()",
    "[c for c in ()]",
    "{c for c in x}",
    "x if v else theta",
    "x; import os",
    "open('/etc/passwd')",
    "eval('1')",
    "exec",
    "getattr(x, 'real')",
    "x[0]",
    "x == 1",
    "x @ v",
    "{}",
    "'abc'",
    "f'{x}'",
    "x\\\ny",
]


@pytest.mark.parametrize("text", INJECTIONS)
def test_injection_attempts_are_rejected(text, monkeypatch):
    import builtins

    def forbidden(*args, **kwargs):
        raise AssertionError("parser must not evaluate anything")

    monkeypatch.setattr(builtins, "eval", forbidden)
    monkeypatch.setattr(builtins, "exec", forbidden)
    monkeypatch.setattr(builtins, "compile", forbidden)
    with pytest.raises(ExprError):
        parse_expr(text)


def test_huge_power_parses_and_evaluates_quickly():
    start = time.perf_counter()
    tree = parse_expr("9**9**9")
    value = evaluate_numpy(tree, np.zeros((3, 4)))
    assert time.perf_counter() - start < 1.0
    assert to_prefix(tree) == "pow(9, pow(9, 9))"
    assert np.all(value == MAX_ABS)


@pytest.mark.parametrize(
    "text",
    [
        "neg(" * 10_000 + "x" + ")" * 10_000,
        "add(" * 10_000 + "x" + ", 1)" * 10_000,
        "(" * 10_000 + "x" + ")" * 10_000,
        "-" * 10_000 + "x",
        "x" + " ** x" * 10_000,
        " + ".join(["x"] * 10_000),
    ],
)
def test_deep_nesting_is_rejected_fast(text):
    start = time.perf_counter()
    with pytest.raises(ExprError, match="deeper than|more than"):
        parse_expr(text)
    assert time.perf_counter() - start < 1.0


def test_depth_limit_is_inclusive():
    ok = "neg(" * MAX_DEPTH + "x" + ")" * MAX_DEPTH
    assert len(parse_expr(ok)) == MAX_DEPTH + 1
    with pytest.raises(ExprError, match="deeper than"):
        parse_expr("neg(" + ok + ")")


@pytest.mark.parametrize("unit", ["neg(mul(x, {}))", "neg(neg({}))", "pow(x, neg(add(x, {})))", "abs(sub(x, {}))"])
def test_trees_at_the_depth_limit_round_trip_through_infix(unit):
    text = "x"
    while parse_expr(text).height + unit.count("(") <= MAX_DEPTH:
        text = unit.format(text)
    tree = parse_expr(text)
    assert tree.height > MAX_DEPTH - 4
    assert parse_expr(to_infix(tree)) == tree


def test_too_long_input_is_rejected_before_parsing():
    with pytest.raises(ExprError, match="at most") as info:
        parse_expr("x" * (MAX_TEXT_LENGTH + 1))
    assert info.value.position is None


def test_non_string_is_rejected():
    with pytest.raises(ExprError):
        parse_expr(12)  # type: ignore[arg-type]


def test_make_pset_can_be_called_many_times_with_different_variables():
    random.seed(0)
    for variables in [("x", "v", "theta", "omega"), ("a", "b"), ("s0",), (), ("x", "v", "theta", "omega")]:
        for with_action in (False, True):
            pset = make_pset(variables, with_action=with_action)
            tree = gp.PrimitiveTree(gp.genFull(pset, 1, 3))
            assert parse_expr(to_prefix(tree), pset) == tree
    assert make_pset().arguments == ["x", "v", "theta", "omega"]
    assert make_pset(with_action=True).arguments == ["x", "v", "theta", "omega", "action"]


@pytest.mark.parametrize("bad", [("x", "x"), ("add",), ("1x",), ("lambda",), ("a", "action")])
def test_make_pset_rejects_bad_variable_names(bad):
    with pytest.raises(ValueError):
        make_pset(bad, with_action="action" in bad)


def test_generated_constants_are_rounded_uniform():
    random.seed(5)
    pset = default_pset()
    values = [pset.mapping["erc"]().value for _ in range(200)]
    assert all(-1 <= v <= 1 and round(v, 3) == v for v in values)
    assert len(set(values)) > 100
