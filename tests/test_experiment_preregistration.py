"""Issue 23, section 3: each experiment states its primary metric and comparisons in its TOML,
and the command line prints them before anything runs."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from symreward.cli import main
from symreward.experiments import ExperimentError, load_experiment
from symreward.experiments.definitions import _parse
from symreward.experiments.plan import cell_prefixes
from symreward.experiments.preregistration import PreregistrationError, parse_preregistration

ARMS = ("none", "manual", "evolved", "evolved_const")


def test_b_registers_its_comparisons_in_every_cell() -> None:
    b = load_experiment("B")
    assert b.primary.metric == "trailing-100" and b.primary.margin == 0.10
    pairs = b.primary.groups(cell_prefixes(b))
    assert len(pairs) == 2 * 4  # two algorithms x four comparisons
    assert pairs[0] == ("B/ppo/evolved", "B/ppo/none")
    assert ("B/dqn/manual", "B/dqn/none") in pairs
    # every group named is one the design trains
    from symreward.experiments import planned_groups

    trained = {g for kind, g in planned_groups(b) if kind == "train"}
    assert {g for pair in pairs for g in pair} <= trained


@pytest.mark.parametrize("name", ["C", "D"])
def test_every_registered_group_is_trained_by_the_design(name) -> None:
    from symreward.experiments import planned_groups

    exp = load_experiment(name)
    trained = {g for kind, g in planned_groups(exp) if kind == "train"}
    pairs = exp.primary.groups(cell_prefixes(exp))
    assert pairs and {g for pair in pairs for g in pair} <= trained


@pytest.mark.parametrize(("raw", "needle"), [
    ({"metric": "auc", "comparisons": [["evolved", "none"]]}, "metric must be one of"),
    ({"metric": "eval", "comparisons": []}, "non-empty list"),
    ({"metric": "eval", "comparisons": [["evolved"]]}, "each comparison is [arm, reference]"),
    ({"metric": "eval", "comparisons": [["none", "none"]]}, "two different arms"),
    ({"metric": "eval", "comparisons": [["random", "none"]]}, "names arm 'random'"),
    ({"metric": "eval", "comparisons": [["manual", "none"]], "margin": 1.5}, "margin must be"),
    ({"metric": "eval", "comparisons": [["manual", "none"]], "alpha": True}, "alpha must be"),
    ({"metric": "eval", "comparisons": [["manual", "none"]], "primary": 1}, "unknown keys"),
])
def test_a_bad_registration_is_one_clear_error(raw, needle) -> None:
    with pytest.raises(PreregistrationError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        parse_preregistration("X", raw, arms=ARMS)


def test_a_bad_registration_in_a_definition_is_an_experiment_error() -> None:
    with pytest.raises(ExperimentError, match=r"experiment 'X': \[primary\] names arm 'evolved'"):
        _parse({"name": "X", "kind": "approaches", "algos": ["ppo"], "approaches": ["none", "manual"],
                "primary": {"metric": "eval", "comparisons": [["evolved", "none"]]}}, source="")


def test_only_designs_with_trained_arms_register_comparisons() -> None:
    with pytest.raises(ExperimentError, match="only approaches and transfer experiments"):
        _parse({"name": "G", "kind": "grid", "configs": [{"group": "G-1"}],
                "primary": {"metric": "eval", "comparisons": [["a", "b"]]}}, source="")


def test_show_prints_the_registration() -> None:
    res = CliRunner().invoke(main, ["experiment", "show", "C"])
    assert res.exit_code == 0, res.output
    assert "#   primary comparisons (16, one Holm family at alpha 0.05" in res.output
    assert "#     C/HighGravity/shaped vs C/HighGravity/none" in res.output
    assert "#   every other comparison is secondary" in res.output
