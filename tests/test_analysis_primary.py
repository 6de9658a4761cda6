"""Issue 23, section 3: ``analyze`` tests the comparisons an experiment registered as one family of
their own, before and apart from the secondary ones."""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis_fixtures import training_store
from symreward.analysis.load import open_store
from symreward.analysis.primary import registered_comparisons
from symreward.analysis.report import build_report

N = 12  # seeds per arm, shared


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> dict:
    db = tmp_path_factory.mktemp("primary") / "b.db"
    fast = [4_000 + 50 * s for s in range(N)]
    slow = [16_000 + 50 * s for s in range(N)]
    training_store(db, total_steps=40_000, groups={
        "B/ppo/none": slow, "B/ppo/evolved": fast, "B/ppo/manual": slow,
        "B/ppo/other": fast})  # not registered: secondary only
    return build_report(open_store(db), with_stats=True, n_resamples=200)


def test_registered_comparisons_are_those_of_b_whose_arms_are_stored() -> None:
    (name, prereg, pairs), = registered_comparisons(
        ["B/ppo/none", "B/ppo/evolved", "B/ppo/manual", "B/ppo/other"])
    assert name == "B" and prereg.metric == "trailing-100"
    # evolved_const and random are not stored: their comparisons are absent, not failed
    assert pairs == [("B/ppo/evolved", "B/ppo/none"), ("B/ppo/manual", "B/ppo/none")]
    assert registered_comparisons(["mine/none", "mine/abs_theta"]) == []


def test_the_primary_family_is_holm_corrected_on_its_own(report) -> None:
    rows = report["training"]["primary"]
    assert [(r["new"], r["base"]) for r in rows] == [("B/ppo/evolved", "B/ppo/none"),
                                                     ("B/ppo/manual", "B/ppo/none")]
    assert all(r["holm_family_size"] == 2 and r["holm_scope"] == "primary" for r in rows)
    evolved, manual = rows
    # 12 of 12 pairs first: the sign test's p is 2 * 0.5**12; Holm x 2 for the smallest
    assert evolved["p"] == pytest.approx(2 * 0.5 ** 12)
    assert evolved["p_holm"] == pytest.approx(2 * evolved["p"])
    assert evolved["verdict"] == "faster"
    # about 4x (16,000 vs 4,000 steps), at the trailing-100 metric's limit here ("at least")
    assert evolved["speedup_median_estimate"] == pytest.approx(4.0, rel=0.1)
    # the same times in both arms: no difference, and within +-10% by TOST
    assert manual["verdict"] == "equivalent within 10%"
    # the secondary comparisons keep their own, larger family (every pair of B's groups)
    secondary = [r for r in report["training"]["convergence_comparisons"]
                 if r["metric"] == "trailing-100"]
    assert len(secondary) == 6 and secondary[0]["holm_family_size"] == 6


def test_the_terminal_report_prints_the_primary_table_first(tmp_path) -> None:
    from click.testing import CliRunner

    from symreward.cli import main

    db = training_store(tmp_path / "b.db", total_steps=40_000, groups={
        "B/ppo/none": [16_000] * 8, "B/ppo/evolved": [4_000] * 8})
    res = CliRunner().invoke(main, ["analyze", str(db), "--stats", "--resamples", "100"])
    assert res.exit_code == 0, res.output
    out = res.output
    assert "== primary comparisons ==" in out
    assert out.index("== primary comparisons ==") < out.index("== convergence comparisons")
