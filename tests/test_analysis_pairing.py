"""Issue 15 (analysis side): paired tests where groups share seeds, Mann-Whitney where not, and
Holm families per experiment / family / all / none. Values checked against scipy and by hand."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as st

from symreward.analysis import comparisons, stats


# ------------------------------------------------------------------------------ which pairing
def test_equal_seed_sets_of_five_or_more_are_paired() -> None:
    pair = stats.pairing([42, 43, 44, 45, 46], [46, 45, 44, 43, 42])
    assert pair.paired and pair.seeds == (42, 43, 44, 45, 46)
    assert pair.reason == "paired by seed: 5 shared seeds"


@pytest.mark.parametrize(("a", "b", "why"), [
    ([0, 1, 2, 3], [0, 1, 2, 3], "only 4 shared seeds"),
    ([0, 1, 2, 3, 4, 5], [0, 1, 2, 3, 4, 6], "the seed sets differ (5 shared)"),
    ([0, 1, 2, 3, 4, 4], [0, 1, 2, 3, 4, 4], "a seed repeats within a group"),
    ([0, 1, 2, 3, 4], [10, 11, 12, 13, 14], "the seed sets differ (0 shared)"),
])
def test_groups_not_sharing_their_seeds_are_unpaired(a: list[int], b: list[int], why: str
                                                     ) -> None:
    pair = stats.pairing(a, b)
    assert not pair.paired and pair.seeds == () and why in pair.reason


def test_a_declared_pairing_overrides_the_detection() -> None:
    pair = stats.pairing([0, 1, 2], [2, 1, 0, 5], declared=True)  # 3 shared, one unmatched
    assert pair.paired and pair.seeds == (0, 1, 2)
    assert pair.reason == ("paired by seed (declared by the design): 3 shared seeds, "
                           "1 unmatched runs left out")
    pair = stats.pairing(range(6), range(6), declared=False)
    assert not pair.paired and "declares the groups independent" in pair.reason


# ------------------------------------------------------------------------- the tests chosen
A_SEEDS = [5, 1, 4, 2, 3, 6]
A_VALUES = [10.0, 3.0, 7.5, 4.0, 9.0, 12.0]
B_SEEDS = [1, 2, 3, 4, 5, 6]  # another order: pairs are matched by seed, not by position
B_VALUES = [2.0, 4.5, 6.0, 5.0, 7.0, 15.0]


def test_shared_seeds_use_the_wilcoxon_signed_rank_test_over_seed_matched_pairs() -> None:
    row = stats.compare_pair(A_VALUES, B_VALUES, seeds_x=A_SEEDS, seeds_y=B_SEEDS)
    a_by_seed = [3.0, 4.0, 9.0, 7.5, 10.0, 12.0]  # A's values for seeds 1..6
    expected = st.wilcoxon(a_by_seed, B_VALUES)
    assert row["test"] == "Wilcoxon signed-rank" and row["paired"] and row["n_pairs"] == 6
    assert row["statistic"] == pytest.approx(float(expected.statistic))
    assert row["p"] == pytest.approx(float(expected.pvalue))
    assert row["U"] is None
    # seed-matched differences 1, -0.5, 3, 2.5, 3, -3: median (1 + 2.5) / 2
    assert row["median_diff"] == pytest.approx(1.75)
    # by position, the pairs would differ, and so would the test
    assert row["p"] != pytest.approx(float(st.wilcoxon(A_VALUES, B_VALUES).pvalue))


def test_without_shared_seeds_it_is_mann_whitney() -> None:
    row = stats.compare_pair(A_VALUES, B_VALUES, seeds_x=A_SEEDS, seeds_y=[7, 8, 9, 10, 11, 12])
    expected = st.mannwhitneyu(A_VALUES, B_VALUES, alternative="two-sided")
    assert row["test"] == "Mann-Whitney U" and not row["paired"]
    assert row["U"] == row["statistic"] == pytest.approx(float(expected.statistic))
    assert row["p"] == pytest.approx(float(expected.pvalue))
    assert row["median_diff"] is None
    assert stats.compare_pair(A_VALUES, B_VALUES)["test"] == "Mann-Whitney U"  # no seeds


def test_paired_identical_values_are_uninformative() -> None:
    assert stats.wilcoxon_signed_rank([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]) == (0.0, 1.0)


def test_which_arm_reached_first_by_hand() -> None:
    # (t_a, reached_a, t_b, reached_b), budget 1000:
    pairs = [(100, True, 200, True),     # a first
             (300, True, 1000, False),   # a first: b never reached it
             (1000, False, 1000, False),  # both censored: nothing
             (500, True, 500, True),     # same step: nothing
             (400, False, 600, True),    # a stopped at 400, before b's 600: unknown
             (700, True, 300, True),     # b first
             (1000, False, 800, True),   # b first
             (1000, True, 1000, False)]  # a reached at the budget, b was still at risk
    ta, ra, tb, rb = (np.array(c) for c in zip(*pairs))
    assert stats.first_to_threshold(ta, ra, tb, rb) == (3, 2, 3)
    a, b, p = stats.paired_sign_test(ta, ra, tb, rb)
    assert (a, b) == (3, 2) and p == pytest.approx(float(st.binomtest(3, 5).pvalue)) == 1.0
    # six pairs all one way: exact two-sided p = 2 / 2**6
    assert stats.paired_sign_test([1] * 6, [True] * 6, [5] * 6, [False] * 6)[2] == \
        pytest.approx(2 / 64)
    assert stats.paired_sign_test([9, 9], [False, False], [9, 9], [False, False])[2] == 1.0


def test_censored_times_paired_use_the_sign_test() -> None:
    row = stats.compare_pair([100, 200, 1000, 300, 150], [900, 1000, 1000, 800, 700],
                             seeds_x=range(5), seeds_y=range(5),
                             reached_x=[True, True, False, True, True],
                             reached_y=[True, False, False, True, True])
    assert row["test"] == "paired sign test" and row["statistic"] == 4.0
    assert row["p"] == pytest.approx(float(st.binomtest(4, 4).pvalue))
    assert row["median_diff"] is None  # a censored time's difference is not known


# ----------------------------------------------------------------------------- Holm families
def test_holm_by_family_corrects_each_family_on_its_own() -> None:
    # x: 0.01*2 = 0.02, 0.04*1 -> 0.04; y: 0.02*2 = 0.04, 0.03*1 -> max(0.04, 0.03) = 0.04
    adjusted, reject, sizes = stats.holm_by_family([0.01, 0.04, 0.03, 0.02], ["x", "x", "y", "y"])
    np.testing.assert_allclose(adjusted, [0.02, 0.04, 0.04, 0.04])
    assert reject.tolist() == [True, True, True, True] and sizes.tolist() == [2, 2, 2, 2]


def _rows() -> list[dict]:
    return [{"family": "C/HighGravity", "measure": "final", "p": 0.01},
            {"family": "C/LowGravity", "measure": "final", "p": 0.04},
            {"family": "C/HighGravity", "measure": "auc", "p": 0.02},
            {"family": "A2", "measure": "final", "p": 0.03}]


@pytest.mark.parametrize(("scope", "expected", "names", "sizes"), [
    # C's environments together per measure; A2 apart
    ("experiment", [0.02, 0.04, 0.02, 0.03], ["C", "C", "C", "A2"], [2, 2, 1, 1]),
    ("family", [0.01, 0.04, 0.02, 0.03], ["C/HighGravity", "C/LowGravity", "C/HighGravity",
                                          "A2"], [1, 1, 1, 1]),
    # final: 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 -> 0.06; auc alone
    ("all", [0.03, 0.06, 0.02, 0.06], ["all"] * 4, [3, 3, 1, 3]),
    ("none", [0.01, 0.04, 0.02, 0.03], [None] * 4, [1, 1, 1, 1]),
])
def test_holm_families_by_hand(scope: str, expected: list[float], names: list, sizes: list
                               ) -> None:
    rows = _rows()
    comparisons.apply_holm(rows, scope=scope, alpha=0.05, measure="measure")
    np.testing.assert_allclose([r["p_holm"] for r in rows], expected)
    assert [r["holm_family"] for r in rows] == names
    assert [r["holm_family_size"] for r in rows] == sizes
    assert all(r["holm_scope"] == scope for r in rows)


def test_holm_text_names_the_family_and_its_size() -> None:
    rows = _rows()
    comparisons.apply_holm(rows, scope="experiment", alpha=0.05, measure="measure")
    assert comparisons.holm_text(rows[0]) == "experiment C (2 tests)"
    assert comparisons.holm_text(rows[3]) == "experiment A2 (1 test)"
    comparisons.apply_holm(rows, scope="none", alpha=0.05, measure="measure")
    assert comparisons.holm_text(rows[0]) == "none"


def test_experiment_of_a_label() -> None:
    assert [comparisons.experiment_of(x) for x in ("C/HighGravity", "A2-1", "A2", "B/ppo/none",
                                                   "V/ppo/fitness/final-25600")] == \
        ["C", "A2", "A2", "B", "V"]


def test_the_cli_offers_exactly_the_holm_families() -> None:
    from symreward.analysis.commands import analyze

    option = next(p for p in analyze.params if p.name == "holm_family")
    assert tuple(option.type.choices) == comparisons.HOLM_FAMILIES
    assert option.default == comparisons.DEFAULT_HOLM_FAMILY == "experiment"


# ----------------------------------------------------------------------- through the report
def _training_store(path: Path, *, blocks: dict[str, str] | None = None,
                    groups: dict[str, list[int | None]] | None = None) -> Path:
    import sqlite3

    import analysis_fixtures as F

    F.training_store(path, groups=groups or {
        "C/HighGravity/none": [None, 15000, None, 12000, None, 9000],
        "C/HighGravity/shaped": [5000, 6000, 7000, 8000, None, 4000],
        "C/LowGravity/none": [9000, None, 11000, None, 14000, 16000],
        "C/LowGravity/shaped": [3000, 4000, 2000, None, 5000, 6000]})
    if blocks:
        conn = sqlite3.connect(path)
        for group, block in blocks.items():
            conn.execute("UPDATE runs SET config_json = ? WHERE group_label = ?",
                         (json.dumps({"paired_by_seed": block}), group))
        conn.commit()
        conn.close()
    return path


def _report(db: Path, **options: object) -> dict:
    from symreward.analysis.load import open_store
    from symreward.analysis.report import build_report

    return build_report(open_store(db), with_stats=True, n_resamples=200, semantic=False,
                        simplify=False, **options)


def test_trainings_on_shared_seeds_compare_paired_and_say_so(tmp_path: Path) -> None:
    from symreward.analysis.load import open_store
    from symreward.analysis.measures import training_measures

    db = _training_store(tmp_path / "c.db")
    report = _report(db)
    m = training_measures(open_store(db).trainings)
    final = [r for r in report["training"]["comparisons"] if r["measure"] == "final"]
    assert len(final) == 2
    for r in final:
        a, b = (m[m["group"] == g].sort_values("seed")["final"].to_numpy() for g in
                (r["a"], r["b"]))
        assert r["test"] == "Wilcoxon signed-rank"
        assert r["test_reason"] == "paired by seed: 6 shared seeds"
        assert r["p"] == pytest.approx(float(st.wilcoxon(a, b).pvalue))
        # C's two environments are one Holm family (default: per experiment)
        assert (r["holm_family"], r["holm_family_size"]) == ("C", 2)
    conv = [r for r in report["training"]["convergence_comparisons"]
            if r["metric"] == "trailing-100"]
    assert {r["test"] for r in conv} == {"paired sign test"}
    high = next(r for r in conv if r["family"] == "C/HighGravity")
    # seeds 0..5: none reached at -,15000,-,12000,-,9000; shaped at 5000..8000,-,4000:
    # shaped first on seeds 0, 1, 2, 3, 5; seed 4 neither
    assert (high["base_first"], high["new_first"]) == (0, 5)
    assert high["p"] == pytest.approx(2 / 32)
    assert high["logrank_p"] != high["p"]  # the log-rank test is still there, beside it
    assert any("paired sign test" in w and "assumes independent" in w
               for w in report["warnings"])


def test_the_designs_pairing_block_overrides_the_detection(tmp_path: Path) -> None:
    few = {"C/X/none": [None, 900, None], "C/X/shaped": [500, 600, 700],
           "C/Y/none": [None, 900, 800, None, 700], "C/Y/shaped": [500, 600, 700, 100, 200]}
    db = _training_store(tmp_path / "d.db", groups=few, blocks={
        "C/X/none": "C", "C/X/shaped": "C",  # 3 seeds: paired only because declared
        "C/Y/none": "C", "C/Y/shaped": "other"})  # 5 equal seeds, but declared independent
    rows = {r["family"]: r for r in _report(db)["training"]["comparisons"]
            if r["measure"] == "final"}
    assert rows["C/X"]["paired"] and "declared by the design" in rows["C/X"]["test_reason"]
    assert rows["C/Y"]["test"] == "Mann-Whitney U"
    assert "declares the groups independent" in rows["C/Y"]["test_reason"]


def test_holm_family_option_changes_the_family_only(tmp_path: Path) -> None:
    db = _training_store(tmp_path / "c.db")
    by = {scope: _report(db, holm_family=scope)["training"]["convergence_comparisons"]
          for scope in ("experiment", "family", "none")}
    for exp, fam, none in zip(by["experiment"], by["family"], by["none"], strict=True):
        assert exp["p"] == fam["p"] == none["p"] == none["p_holm"]
        assert fam["p_holm"] == fam["p"]  # one comparison per family and metric
        assert exp["p_holm"] == pytest.approx(min(1.0, 2 * exp["p"]))  # both environments
    with pytest.raises(ValueError, match="holm_family"):
        _report(db, holm_family="metric")


def test_cli_json_keeps_numbers_numbers_and_tables_name_test_and_family(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from symreward.analysis.commands import analyze

    db = _training_store(tmp_path / "c.db")
    args = [str(db), "--stats", "--no-simplify", "--no-semantic", "--resamples", "200"]
    out = CliRunner().invoke(analyze, [*args, "--json", "--holm-family", "all"])
    assert out.exit_code == 0, out.output
    report = json.loads(out.stdout)
    assert report["settings"]["holm_family"] == "all"
    for r in report["training"]["comparisons"] + report["training"]["convergence_comparisons"]:
        for key in ("p", "p_holm", "statistic" if "statistic" in r else "logrank_z"):
            assert type(r[key]) is float, (key, r[key])
        assert type(r["holm_family_size"]) is int and type(r["n_pairs"]) is int
        assert r["holm_family"] == "all" and type(r["paired"]) is bool
    text = CliRunner().invoke(analyze, args)
    assert text.exit_code == 0
    assert "Wilcoxon signed-rank (paired by seed: 6 shared seeds)" in text.stdout
    assert "experiment C (2 tests)" in text.stdout
    bad = CliRunner().invoke(analyze, [*args, "--holm-family", "metric"])
    assert bad.exit_code == 2 and "--holm-family" in bad.output


# ----------------------------------------------------------------- labels by what differs
def _grid_store(path: Path) -> Path:
    """A2's three configurations, differing in search.mutation, on distinct run seeds."""
    import analysis_fixtures as F

    conn = F.create_store(path)
    for k, mutation in enumerate((0.1, 0.2, 0.3)):
        for r in range(3):
            seed = 100 * k + r
            run_id = F.add_run(conn, group=f"A2-{k}", seed=seed)
            conn.execute("UPDATE runs SET config_json = ? WHERE run_id = ?", (json.dumps(
                {"seed": seed, "search": {"mutation": mutation, "population": 4}}), run_id))
            for i in range(3):
                F.add_evaluation(conn, run_id, generation=0, idx=i, expr=F.POOL[i],
                                 fitness=100.0 + 10 * k + r + i)
    conn.commit()
    conn.close()
    return path


def test_tables_name_groups_by_the_setting_that_differs(tmp_path: Path) -> None:
    from symreward.analysis.exports import publication_tables
    from symreward.analysis.report import tables

    report = _report(_grid_store(tmp_path / "a.db"))
    rows = report["evolution"]["comparisons"]
    assert [(r["a_setting"], r["b_setting"]) for r in rows] == [
        ("mutation = 0.1", "mutation = 0.2"), ("mutation = 0.1", "mutation = 0.3"),
        ("mutation = 0.2", "mutation = 0.3")]
    assert all(r["test"] == "Mann-Whitney U" for r in rows)  # distinct run seeds: unpaired
    assert {r["holm_family"] for r in rows} == {"A2"}
    assert {r["holm_family_size"] for r in rows} == {3}  # A2's three comparisons together
    shown = tables(report)["evolution_comparisons"]
    assert list(shown["a"]) == ["mutation = 0.1", "mutation = 0.1", "mutation = 0.2"]
    assert set(shown["Holm family"]) == {"experiment A2 (3 tests)"}
    summary = tables(report)["evolution_summary"]
    assert list(summary["setting"]) == ["mutation = 0.1", "mutation = 0.2", "mutation = 0.3"]
    tex = publication_tables(report)
    assert "mutation = 0.2 &" in tex["evolution_comparisons"]
    assert "A2-1" not in tex["evolution_comparisons"]
    assert "experiment A2 (3 tests)" in tex["evolution_comparisons"]  # shared: in the caption
    assert "A2: mutation = 0.3" in tex["evolution_summary"]


def test_labels_that_name_their_arm_stay(tmp_path: Path) -> None:
    report = _report(_training_store(tmp_path / "c.db"))
    assert all(g["setting"] is None for g in report["groups"])
    assert all(r["a_setting"] is None for r in report["training"]["comparisons"])


def test_search_groups_sharing_their_run_seeds_are_paired_by_detection(tmp_path: Path) -> None:
    import analysis_fixtures as F

    # an older store: both configurations ran on seeds 0..4 (no pairing key in the configs)
    db = F.evolution_store(tmp_path / "a.db", groups={"A1-0": 5, "A1-1": 5},
                           offsets={"A1-1": 3.0}, generations=2, pop=3)
    report = _report(db)
    (row,) = report["evolution"]["comparisons"]
    evo = report["evolution"]
    a, b = (dict(zip(evo["best_of_run_seeds"][g], evo["best_of_run"][g])) for g in
            ("A1-0", "A1-1"))
    expected = st.wilcoxon([a[s] for s in range(5)], [b[s] for s in range(5)])
    assert row["test"] == "Wilcoxon signed-rank" and row["n_pairs"] == 5
    assert row["p"] == pytest.approx(float(expected.pvalue))
    assert any(w.startswith("evolution: 1 of 1 comparisons are paired by seed")
               for w in report["warnings"])


def test_reward_scale_controls_state_their_holm_family(tmp_path: Path) -> None:
    db = _training_store(tmp_path / "r.db", groups={
        "C/X/none": [None, 900, None], "C/X/shaped": [500, 600, 700],
        "C/X/shaped_const": [800, None, 900]})
    report = _report(db)
    rows = [r for r in report["training"]["reward_scale"] if r["metric"] == "trailing-100"]
    assert [(r["holm_family"], r["holm_family_size"], r["test"]) for r in rows] == \
        [("C/X", 2, "log-rank")]
    assert any("reward-scale controls" in w and "not per --holm-family experiment" in w
               for w in report["warnings"])
