"""Issue 11, item 3: every tree the search can make is one the parser reads back.

The parser refuses trees over ``MAX_NODES`` nodes or ``MAX_DEPTH`` levels, so a stored tree over
either limit could never be resumed, inspected or analysed. The generators and operators keep
to the same limits, and config validation refuses depths whose trees cannot fit.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.config import ConfigError, load_config
from symreward.expr import MAX_DEPTH, MAX_NODES, default_pset, parse_expr, to_prefix
from symreward.search import Operators, validate_config


@pytest.mark.parametrize(("key", "value"), [
    ("search.init_max_depth", 16),
    ("search.init_max_depth", 13),
    ("search.mut_max_depth", 13),
    ("search.max_depth", MAX_DEPTH + 1),
])
def test_depths_whose_trees_cannot_be_read_back_are_refused(key, value) -> None:
    overrides = [f"{key}={value}"]
    if key == "search.init_max_depth":
        overrides += [f"search.init_min_depth={value}", "search.max_depth=20"]
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        validate_config(load_config(overrides=overrides))


def test_evolve_with_init_depth_16_exits_2_before_writing(tmp_path, monkeypatch) -> None:
    def refuse(cfg):
        raise AssertionError("the evaluator must not be built for a config that is refused")

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", refuse)
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, [
        "evolve", "--db", str(db), "--set", "search.init_min_depth=16",
        "--set", "search.init_max_depth=16", "--set", "search.max_depth=17",
    ])
    assert res.exit_code == 2, res.output
    errors = [line for line in res.stderr.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "search.init_max_depth" in errors[0], res.stderr
    assert str(MAX_NODES) in errors[0]
    assert "Traceback" not in res.output and not db.exists()


def test_the_limits_are_the_parsers() -> None:
    """Depth 12 (8,191 nodes) is the deepest full binary tree within MAX_NODES; max_depth may be
    the parser's MAX_DEPTH, one more is refused."""
    cfg = load_config(overrides=["search.init_min_depth=12", "search.init_max_depth=12",
                                 "search.mut_max_depth=12", f"search.max_depth={MAX_DEPTH}"])
    validate_config(cfg)
    for key, deepest in (("search.init_max_depth", 12), ("search.mut_max_depth", 12),
                         ("search.max_depth", MAX_DEPTH)):
        with pytest.raises(ConfigError, match=f"must be <= {deepest}"):
            validate_config(load_config(overrides=[f"{key}={deepest + 1}", "search.max_depth=40"]
                                        if key != "search.max_depth" else [f"{key}={deepest + 1}"]))


def test_aggressive_legal_settings_never_exceed_the_parser_bound() -> None:
    """Full trees of the deepest legal init depth, crossed over and mutated with the deepest
    legal subtrees for several rounds: every tree stays within the parser's limits and parses
    back to itself."""
    random.seed(3)
    np.random.seed(3)
    pset = default_pset()
    ops = Operators(pset, init_depth=(12, 12), mut_depth=(12, 12), max_depth=MAX_DEPTH,
                    tournament=2)
    pop = [ops.generate() for _ in range(6)]
    biggest = 0
    for _ in range(6):
        nxt = []
        for a, b in zip(pop[0::2], pop[1::2]):
            a, b = ops.mate(type(a)(list(a)), type(b)(list(b)))
            nxt += [ops.mutate(a), ops.mutate(b)]
        pop = nxt
        for ind in pop:
            biggest = max(biggest, len(ind))
            assert len(ind) <= MAX_NODES and ind.height <= MAX_DEPTH
    assert biggest > 8191  # the operators did grow trees past the largest initial one
    for ind in pop:
        assert to_prefix(parse_expr(to_prefix(ind), pset)) == to_prefix(ind)


def test_operators_refuse_depths_over_the_limit() -> None:
    with pytest.raises(ValueError, match=str(MAX_NODES)):
        Operators(default_pset(), init_depth=(1, 13), mut_depth=(0, 2), max_depth=17,
                  tournament=2)
    with pytest.raises(ValueError, match=str(MAX_DEPTH)):
        Operators(default_pset(), init_depth=(1, 3), mut_depth=(0, 2), max_depth=MAX_DEPTH + 1,
                  tournament=2)
