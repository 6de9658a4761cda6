"""The extended search language (search.primitives: protected sin, cos, exp, log, tanh, min,
max), symreward.Expression, and the size / fitness Pareto front in analyze."""

from __future__ import annotations

import itertools
import json
import math
import sqlite3

import numpy as np
import pytest
import torch
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.expr import EPS, MAX_ABS, parse_expr, simplify_tree, to_infix, to_latex, to_prefix
from symreward.expr import primitives as P
from symreward.expr import _torch_ops as T
from symreward.search import SyntheticEvaluator

EDGE = np.array([0.0, -0.0, 1.0, -1.0, 0.5, -2.0, 1e-300, 1e-7, 1e300, -1e300, np.inf, -np.inf,
                 np.nan, 1e6, -1e6, 13.8, 14.0, -745.0, 5e-324])
PAIRS = np.array(list(itertools.product(EDGE, EDGE)))
EXTENDED = ("sin", "cos", "exp", "log", "tanh", "min", "max")


@pytest.mark.parametrize("name", EXTENDED)
def test_extended_operators_are_finite_bounded_and_agree_in_torch(name) -> None:
    arity = P.PRIMITIVES[name][0]
    args = [PAIRS[:, 0], PAIRS[:, 1]][:arity]
    out = P.PRIMITIVES[name][1](*args)
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= MAX_ABS)
    got = T.KERNELS[name](*[T.sanitize(torch.tensor(a, dtype=torch.float64)) for a in args])
    np.testing.assert_allclose(got.numpy(), out, rtol=1e-12, atol=0)


def test_extended_operator_values() -> None:
    assert float(P.log(0.0)) == float(P.log(-0.0)) == math.log(EPS)
    assert float(P.log(-math.e)) == pytest.approx(1.0)
    assert float(P.exp(1e6)) == pytest.approx(MAX_ABS) and float(P.exp(np.inf)) <= MAX_ABS
    assert float(P.exp(-1e300)) == 0.0
    assert float(P.min(np.nan, 2.0)) == 0.0 and float(P.max(-np.inf, 3.0)) == 3.0
    assert float(P.tanh(1e300)) == 1.0 and abs(float(P.sin(np.inf))) <= 1.0


@pytest.mark.parametrize("text", [
    "add(sin(x), cos(v))", "mul(exp(theta), log(omega))", "tanh(sub(x, 1))",
    "min(x, max(v, -0.5))", "pow(min(x, v), 2)", "neg(log(neg(x)))",
])
def test_parser_and_printers_know_the_extended_language(text) -> None:
    tree = parse_expr(text)
    assert to_prefix(tree) == text
    assert to_prefix(parse_expr(to_infix(tree))) == text  # infix reads back to the same tree
    latex = to_latex(tree)
    assert "\\left" in latex and all(f"\\{n}" in latex for n in EXTENDED if f"{n}(" in text)


def test_numpy_and_torch_evaluators_agree_on_extended_trees() -> None:
    from symreward.expr import evaluate_numpy, evaluate_torch

    tree = parse_expr("add(mul(sin(x), exp(v)), max(log(theta), tanh(div(omega, min(x, v)))))")
    states = np.random.default_rng(0).normal(0, 3, (200, 4))
    np.testing.assert_allclose(evaluate_torch(tree, torch.tensor(states)).numpy(),
                               evaluate_numpy(tree, states), rtol=1e-12)


def test_sympy_knows_the_extended_language() -> None:
    from symreward.expr import to_sympy

    assert simplify_tree(parse_expr("add(sin(x), sin(x))")).simplified == "2 * sin(x)"
    assert simplify_tree(parse_expr("log(abs(x))")).simplified == "log(x)"
    assert simplify_tree(parse_expr("max(x, max(v, x))")).simplified == "max(v, x)"
    one = simplify_tree(parse_expr("add(mul(sin(x), sin(x)), mul(cos(x), cos(x)))"))
    assert one.simplified == "1" and one.agrees
    assert str(to_sympy(parse_expr("log(x)"))) == "log(Abs(x))"


def _cfg(*sets: str):
    from symreward.config import load_config

    return load_config(overrides=list(sets))


def test_search_primitives_defaults_to_the_thesis_set() -> None:
    from symreward.expr.pset import default_pset, gp_pset, pset_primitives

    cfg = _cfg()
    assert cfg.search.primitives == ("add", "sub", "mul", "div", "pow", "neg", "abs")
    assert gp_pset("signed", primitives=cfg.search.primitives) is default_pset()
    extended = gp_pset("signed", primitives=["sin", "add", "mul", "max"])  # any order
    assert pset_primitives(extended) == ("add", "mul", "sin", "max")
    assert pset_primitives(gp_pset("thesis", primitives=["div", "exp"])) == ("adiv", "exp")


@pytest.mark.parametrize("value, message", [
    ('["add", "sinh"]', "unknown primitive 'sinh'"), ('["adiv"]', "search.division"),
    ("[]", "at least one"), ('["sin", "sin"]', "twice"),
])
def test_bad_primitive_lists_are_refused_naming_the_key(value, message) -> None:
    from symreward.config import ConfigError

    with pytest.raises(ConfigError, match="search.primitives") as info:
        _cfg(f"search.primitives={value}")
    assert message in str(info.value)


def test_fingerprint_changes_only_when_the_set_differs_from_the_default() -> None:
    from symreward.canonical import canonical_key, evaluation_fingerprint

    def fp(*sets):
        return evaluation_fingerprint(_cfg(*sets), env_variant="CartPole")

    default = fp()
    assert default == "b81de22abc5cb2dd7270c3803c62dd46"  # as pinned before the key existed
    assert fp('search.primitives=["abs","neg","pow","div","mul","sub","add"]') == default
    wider = fp('search.primitives=["add","sub","mul","div","pow","neg","abs","sin"]')
    assert wider != default
    assert fp('search.primitives=["sin","add","sub","mul","div","pow","neg","abs"]') == wider
    assert fp('search.primitives=["add","cos"]') not in (default, wider)
    keys = {canonical_key(parse_expr(t)) for t in ("sin(x)", "cos(x)", "exp(x)", "x")}
    assert len(keys) == 4  # semantic keys of the extended trees, never refused


def test_evolve_builds_trees_from_the_configured_primitives(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(evolve_cmd, "_make_evaluator", lambda cfg: SyntheticEvaluator(
        phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases))
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, [
        "evolve", "--db", str(db), "--set", "search.population=24", "--set",
        "search.generations=2", "--set", "training.phases=4", "--set",
        'search.primitives=["add", "mul", "sin", "tanh", "max"]', "--seed-expr", "sin(theta)"])
    assert res.exit_code == 0, res.output
    conn = sqlite3.connect(db)
    exprs = [r[0] for r in conn.execute("SELECT expr FROM evaluations")]
    config = json.loads(conn.execute("SELECT config_json FROM runs").fetchone()[0])
    conn.close()
    used = {n for e in exprs for n in P.PRIMITIVES if f"{n}(" in e}
    assert used <= {"add", "mul", "sin", "tanh", "max"} and {"tanh", "max"} & used
    assert config["search"]["primitives"] == ["add", "mul", "sin", "tanh", "max"]
    refused = CliRunner().invoke(main, ["evolve", "--db", str(tmp_path / "t.db"),
                                        "--seed-expr", "sin(theta)"])
    assert refused.exit_code == 2 and "'sin'" in refused.stderr  # not in the default set


# --------------------------------------------------------------------------- symreward.Expression
def test_expression_from_text_with_callables_over_the_variables() -> None:
    import symreward

    f = symreward.Expression("sub(1, abs(theta))")
    assert f.variables == ("x", "v", "theta", "omega") and f.size == 4 and f.depth == 2
    assert float(f.to_numpy()(0.0, 0.0, 0.1, 0.0)) == pytest.approx(0.9)
    out = f.to_numpy()(theta=np.array([[0.1], [-0.2]]))  # shapes broadcast; unused ones omitted
    assert out.shape == (2, 1) and out[1, 0] == pytest.approx(0.8)
    t = f.to_torch()(theta=torch.tensor([0.1, -0.2], dtype=torch.float64))
    assert t.dtype == torch.float64 and torch.allclose(t, torch.tensor([0.9, 0.8], dtype=t.dtype))
    import sympy

    theta = sympy.Symbol("theta", real=True)
    assert sympy.simplify(f.to_sympy() - (1 - sympy.Abs(theta))) == 0
    with pytest.raises(TypeError, match="missing the value of 'theta'"):
        f.to_numpy()(x=1.0)
    with pytest.raises(TypeError, match="unknown variable 'y'"):
        f.to_numpy()(y=1.0, theta=0.0)


def test_expression_protects_like_training_and_reads_other_envs() -> None:
    from symreward import Expression

    g = Expression("div(1, x)")
    assert float(g.to_numpy()(0.0, 0, 0, 0)) == MAX_ABS  # protected, finite
    assert float(g.to_torch()(0.0, 0.0, 0.0, 0.0)) == pytest.approx(MAX_ABS)
    m = Expression("add(sin(position), mul(velocity, 10))", env="MountainCar-v0")
    assert m.variables == ("position", "velocity")
    assert float(m.to_numpy()(0.5, 0.01)) == pytest.approx(math.sin(0.5) + 0.1)
    with pytest.raises(Exception, match="unknown name 'theta'"):
        Expression("theta", env="MountainCar-v0")
    a = Expression("mul(action, x)")
    assert a.variables[-1] == "action"
    assert list(a.to_numpy()(x=np.array([1.0, 2.0]), action=np.array([0, 1]))) == [0.0, 2.0]


def test_expression_from_a_store_row(tmp_path) -> None:
    import symreward
    from analysis_fixtures import evolution_store

    store = symreward.open_store(evolution_store(tmp_path / "e.db"))
    row = store.evaluations.iloc[0]
    e = symreward.Expression.from_row(row)
    assert e.prefix == row["expr"]
    assert symreward.Expression.from_row({"expr": "x"}) == symreward.Expression("x")


# ------------------------------------------------------------------------------ the Pareto front
def test_analyze_shows_each_runs_size_fitness_pareto_front(tmp_path) -> None:
    from analysis_fixtures import add_evaluation, add_generation, add_run, create_store

    db = tmp_path / "p.db"
    conn = create_store(db)
    run = add_run(conn)
    rows = [("x", 10.0), ("theta", 30.0), ("neg(x)", 20.0), ("abs(theta)", 50.0),
            ("add(x, v)", 40.0), ("sub(1, abs(theta))", 70.0), ("mul(theta, add(x, v))", 60.0)]
    ids = [add_evaluation(conn, run, generation=0, idx=i, expr=e, fitness=f)
           for i, (e, f) in enumerate(rows)]
    add_generation(conn, run, 0, ids)
    conn.commit()
    conn.close()
    report = json.loads(CliRunner().invoke(main, ["analyze", str(db), "--json", "--no-semantic",
                                                  "--no-simplify"]).stdout)
    front = [(r["size"], r["fitness"], r["expression"]) for r in report["pareto"]]
    assert front == [(1, 30.0, "theta"), (2, 50.0, "abs(theta)"), (4, 70.0, "1 - abs(theta)")]
    out = CliRunner().invoke(main, ["analyze", str(db), "--no-semantic", "--no-simplify",
                                    "--figures", str(tmp_path / "f")]).stdout
    assert "== pareto front ==" in out
    assert (tmp_path / "f" / "pareto_default.png").exists()
