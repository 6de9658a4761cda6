"""Issue 23, section 3: the statistics a reviewer asks for. Paired bootstrap CIs of speedups,
the reward-scale verdict from the paired test, 'at least X' only at the metric's limit with
capped CIs, equivalence (TOST) and the minimum detectable speedup; each checked on hand-made
values against numbers computed by hand (closed-form t CDFs, binomial sums)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from symreward.analysis import stats

LOG11 = math.log(1.1)


def _t3_cdf(t: float) -> float:
    """Student t CDF with 3 degrees of freedom, closed form."""
    x = t / math.sqrt(3.0)
    return 0.5 + (x / (1.0 + x * x) + math.atan(x)) / math.pi


def _t4_cdf(t: float) -> float:
    """Student t CDF with 4 degrees of freedom, closed form."""
    u = 1.0 + t * t / 4.0
    return 0.5 + 0.375 * (t / math.sqrt(u)) * (1.0 - t * t / (12.0 * u))


def _frame(times: list[float | None], *, seeds: list[int] | None = None,
           budget: int = 400_000) -> pd.DataFrame:
    """One metric's rows for one group: time (the budget where None), reached, seed, budget."""
    return pd.DataFrame({"time": [float(budget if t is None else t) for t in times],
                         "reached": [t is not None for t in times],
                         "seed": seeds if seeds is not None else list(range(len(times))),
                         "budget": budget})


# ------------------------------------------------------------------ 1. paired bootstrap CIs
SPREAD = np.array([1000.0, 3000.0, 9000.0, 2000.0, 7000.0, 5000.0])
ALL = np.ones(6, dtype=bool)


def test_a_paired_bootstrap_resamples_seeds_jointly() -> None:
    # new takes half the steps of base on every seed, with a wide spread over seeds: every
    # joint resample of seeds has median ratio exactly 2 (and ERT ratio 2), so the paired CI
    # is [2, 2]; resampling each arm on its own mixes seeds and gives a wide CI around 2
    seeds = [0, 1, 2, 3, 4, 5]
    paired = stats.speedup(SPREAD, ALL, SPREAD / 2, ALL, n_resamples=500, seed=0,
                           base_seeds=seeds, new_seeds=seeds)
    for est in paired.values():
        assert est.bootstrap == "paired"
        assert est.estimate == pytest.approx(2.0)
        assert (est.ci_low, est.ci_high) == (pytest.approx(2.0), pytest.approx(2.0))
    unpaired = stats.speedup(SPREAD, ALL, SPREAD / 2, ALL, n_resamples=500, seed=0)
    for est in unpaired.values():
        assert est.bootstrap == "unpaired"
        assert est.ci_low < 1.5 and est.ci_high > 2.5


def test_pairs_are_matched_by_seed_not_position() -> None:
    order = [3, 0, 5, 1, 4, 2]  # new's runs listed in another seed order
    new = SPREAD[order] / 2
    out = stats.speedup(SPREAD, ALL, new, ALL, n_resamples=300, seed=1,
                        base_seeds=range(6), new_seeds=order)
    assert out["median"].bootstrap == "paired"
    assert out["median"].ci_low == pytest.approx(2.0) == out["median"].ci_high


def test_groups_not_sharing_their_seeds_stay_unpaired() -> None:
    out = stats.speedup(SPREAD, ALL, SPREAD / 2, ALL, n_resamples=300, seed=1,
                        base_seeds=range(6), new_seeds=range(10, 16))
    assert out["median"].bootstrap == out["ert"].bootstrap == "unpaired"
    same = stats.speedup(SPREAD, ALL, SPREAD / 2, ALL, n_resamples=300, seed=1)
    assert out == same  # the unpaired bootstrap is the one it was
    declared_off = stats.speedup(SPREAD, ALL, SPREAD / 2, ALL, n_resamples=300, seed=1,
                                 base_seeds=range(6), new_seeds=range(6), declared=False)
    assert declared_off["median"].bootstrap == "unpaired"


def test_a_paired_bootstrap_with_censored_runs_keeps_them() -> None:
    base = np.array([1000.0, 3000.0, 5000.0, 5000.0, 2000.0])
    base_ok = np.array([True, True, False, False, True])  # two at the budget, 5000
    new = np.array([500.0, 1500.0, 2500.0, 5000.0, 1000.0])
    new_ok = np.array([True, True, True, False, True])
    out = stats.speedup(base, base_ok, new, new_ok, n_resamples=300, seed=0,
                        base_seeds=range(5), new_seeds=range(5))
    # KM medians: base S = 0.8, 0.6, 0.4 at 1000, 2000, 3000 -> 3000; new likewise -> 1500
    assert out["median"].estimate == pytest.approx(3000.0 / 1500.0)
    assert out["median"].bootstrap == "paired"
    with pytest.raises(ValueError, match="aligned by seed"):
        stats._bootstrap_ratio((base, base_ok), (new[:4], new_ok[:4]), stats._ert_rows,
                               stats._ert_floor, n_resamples=10, confidence=0.95, seed=0,
                               paired=True)


# ------------------------------------------------------------------------ 3. "at least X"
def test_at_least_only_where_the_estimate_itself_is_at_the_limit() -> None:
    limit = 4.8
    at = stats.Estimate(estimate=4.8, ci_low=3.0, ci_high=5.5, bounded=True, lower_bound=3.0)
    assert at.at_limit(limit) and at.text(limit=limit) == "at least 4.8"  # the estimate
    below = stats.Estimate(estimate=4.0, ci_low=3.0, ci_high=5.5, bounded=True, lower_bound=3.0)
    assert not below.at_limit(limit)
    capped = below.capped(limit)
    assert (capped.ci_low, capped.ci_high, capped.ci_capped) == (3.0, 4.8, True)
    assert below.text(limit=limit) == "4 [3, 4.8] (CI capped at max)"
    inside = stats.Estimate(estimate=4.0, ci_low=3.0, ci_high=4.5, bounded=True, lower_bound=3.0)
    assert inside.capped(limit) is inside and inside.text(limit=limit) == "4 [3, 4.5]"
    assert below.capped(None) is below and below.text() == "4 [3, 5.5]"


def test_a_slowdown_never_reads_at_least() -> None:
    # the base median is below new's floor: the limit itself is a slowdown (0.84), and new sits
    # on it; before issue 23 this read "at least 0.84" (or "at least <CI low>")
    slow = stats.Estimate(estimate=0.84, ci_low=0.7, ci_high=0.95, bounded=True, lower_bound=0.7)
    assert not slow.at_limit(0.84)
    assert slow.text(limit=0.84) == "0.84 [0.7, 0.84] (CI capped at max)"
    below = stats.Estimate(estimate=0.667, ci_low=0.5, ci_high=1.4, bounded=True,
                           lower_bound=0.5)
    assert below.text(limit=1.2) == "0.667 [0.5, 1.2] (CI capped at max)"


def test_an_unbounded_upper_end_capped_at_the_limit_is_bounded() -> None:
    est = stats.Estimate(estimate=2.0, ci_low=1.5, ci_high=math.inf, bounded=False,
                         lower_bound=1.5)
    assert est.text() == "> 1.5"
    capped = est.capped(3.0)
    assert capped.bounded and capped.ci_high == 3.0 and capped.ci_capped
    assert est.text(limit=3.0) == "2 [1.5, 3] (CI capped at max)"
    no_ci = stats.Estimate(estimate=2.0, ci_low=math.nan, ci_high=math.nan, bounded=True,
                           lower_bound=2.0)
    assert no_ci.capped(1.5) is no_ci and no_ci.text(limit=3.0) == "2"


def test_the_speedup_row_caps_its_ci_and_never_says_at_least_for_a_slowdown() -> None:
    from symreward.analysis.table_cells import speedup_cell as _speedup
    from symreward.analysis.latex import Column, _publication_cell
    from symreward.analysis.training_comparisons import speedup_row as _speedup_row

    # base KM median 52,000 and new's floor 47,500: the metric shows at most 52/47.5 = 1.095;
    # new's median is 80,000: a slowdown of 0.65. A joint resample of seed 3 alone gives
    # 90,000 / 80,000 = 1.125 > 1.095, so the raw CI's top passes the limit
    base = _frame([48000, 50000, 52000, 90000, 95000])
    new = _frame([47500, 47500, 80000, 80000, 80000])
    raw = stats.speedup(base["time"], base["reached"], new["time"], new["reached"],
                        n_resamples=2000, seed=0, base_seeds=base["seed"],
                        new_seeds=new["seed"])["median"]
    limit = 52000 / 47500
    assert raw.ci_high > limit
    row = _speedup_row(base, new, 47500, n_resamples=2000, seed=0)
    assert row["max_speedup_median"] == pytest.approx(limit)
    assert row["speedup_median_estimate"] == pytest.approx(0.65)
    assert row["speedup_median_ci_high"] == pytest.approx(limit)  # capped
    assert row["speedup_median_ci_capped"] is True
    assert row["speedup_median_floor_limited"] is False
    assert row["speedup_median"] == "0.65 [0.65, 1.09] (CI capped at max)"
    assert row["speedup_bootstrap"] == "paired" and row["test"] == stats.SIGN
    cell = _publication_cell(_speedup("median")(row), Column("s", _speedup("median"), "num"))
    assert cell == "0.650 [0.650, 1.09] (capped)"
    assert "at least" not in cell


def test_the_speedup_row_at_the_floor_says_at_least_the_estimate() -> None:
    from symreward.analysis.table_cells import speedup_cell as _speedup
    from symreward.analysis.latex import Bound
    from symreward.analysis.training_comparisons import speedup_row as _speedup_row

    base = _frame([95000, 100000, 100000, 105000, 110000])
    new = _frame([47500] * 5)
    row = _speedup_row(base, new, 47500, n_resamples=500, seed=0)
    assert row["speedup_median_floor_limited"] is True
    assert row["speedup_median"] == f"at least {100_000 / 47_500:.3g}"
    assert row["speedup_median_ci_high"] <= row["max_speedup_median"]
    assert _speedup("median")(row) == Bound("at least ", pytest.approx(100_000 / 47_500))


# ------------------------------------------------------------------------------- 4. TOST
D = np.array([0.0, 0.02, 0.04, 0.06])  # per-seed log speedups
BASE4 = np.full(4, 1000.0)
NEW4 = BASE4 * np.exp(-D)
OK4 = np.ones(4, dtype=bool)


def test_paired_tost_by_hand_with_the_t_distribution() -> None:
    # mean 0.03; SD sqrt((0.03^2 + 0.01^2 + 0.01^2 + 0.03^2) / 3) = sqrt(0.002 / 3); SE SD / 2
    se = math.sqrt(0.002 / 3) / 2
    p_lower = 1.0 - _t3_cdf((0.03 + LOG11) / se)  # H0: log speedup <= -log 1.1
    p_upper = _t3_cdf((0.03 - LOG11) / se)  # H0: log speedup >= log 1.1
    out = stats.tost_ratio(BASE4, OK4, NEW4, OK4, paired=True)
    assert out["test"] == stats.PAIRED_TOST and out["n"] == 4 and out["note"] is None
    assert out["p_lower"] == pytest.approx(p_lower, rel=1e-9)
    assert out["p_upper"] == pytest.approx(p_upper, rel=1e-9)
    assert out["p"] == pytest.approx(max(p_lower, p_upper), rel=1e-9)
    assert out["p"] == pytest.approx(0.00745, abs=5e-5)
    assert out["ratio"] == pytest.approx(math.exp(0.03))
    assert (out["ratio_low"], out["ratio_high"]) == (pytest.approx(1 / 1.1), 1.1)
    # a 5% margin: t = (0.03 - log 1.05) / se = -1.455, p_upper = 0.12: not within 5%
    narrow = stats.tost_ratio(BASE4, OK4, NEW4, OK4, paired=True, margin=0.05)
    assert narrow["p"] == pytest.approx(_t3_cdf((0.03 - math.log(1.05)) / se), rel=1e-9)
    assert narrow["p"] == pytest.approx(0.121, abs=1e-3)


def test_welch_tost_by_hand_with_the_t_distribution() -> None:
    # log base = c + (0, 0.1, 0.2), log new = c + (0.05, 0.15, 0.25): equal variances 0.01 and
    # n = 3, so Welch's df is exactly 4; mean difference -0.05, SE sqrt(2 * 0.01 / 3)
    c = math.log(50_000)
    base = np.exp(c + np.array([0.0, 0.1, 0.2]))
    new = np.exp(c + np.array([0.05, 0.15, 0.25]))
    ok = np.ones(3, dtype=bool)
    se = math.sqrt(2 * 0.01 / 3)
    p_lower = 1.0 - _t4_cdf((-0.05 + LOG11) / se)
    p_upper = _t4_cdf((-0.05 - LOG11) / se)
    out = stats.tost_ratio(base, ok, new, ok, paired=False)
    assert out["test"] == stats.WELCH_TOST
    assert out["p_lower"] == pytest.approx(p_lower, rel=1e-9)
    assert out["p_upper"] == pytest.approx(p_upper, rel=1e-9)
    assert out["p"] == pytest.approx(p_lower)  # 0.30: not shown equivalent with 3 runs
    assert out["ratio"] == pytest.approx(math.exp(-0.05))


def test_tost_drops_pairs_where_both_never_reached_and_withholds_otherwise() -> None:
    budget = 5000.0
    base = np.append(BASE4, budget)
    new = np.append(NEW4, budget)
    both = np.append(OK4, False)
    dropped = stats.tost_ratio(base, both, new, both, paired=True)
    assert dropped["n"] == 4
    assert dropped["p"] == pytest.approx(stats.tost_ratio(BASE4, OK4, NEW4, OK4,
                                                          paired=True)["p"])
    one = stats.tost_ratio(base, np.append(OK4, True), new, both, paired=True)
    assert one["p"] == 1.0 and one["note"].startswith("equivalence withheld: 1 pairs")
    unpaired = stats.tost_ratio(BASE4, OK4, new, both, paired=False)
    assert unpaired["p"] == 1.0 and "1 runs never reached" in unpaired["note"]
    few = stats.tost_ratio(BASE4[:1], OK4[:1], NEW4[:1], OK4[:1], paired=True)
    assert few["p"] == 1.0 and "fewer than 2 pairs" in few["note"]
    exact = stats.tost_ratio(BASE4, OK4, BASE4 / 1.05, OK4, paired=True)  # no spread
    assert exact["p"] == 0.0 and exact["ratio"] == pytest.approx(1.05)
    assert stats.tost_ratio(BASE4, OK4, BASE4 / 1.2, OK4, paired=True)["p"] == 1.0


def test_the_equivalence_verdict() -> None:
    v = stats.equivalence_verdict
    assert v(different=True, faster=True, equivalence_p=0.001) == "faster"
    assert v(different=True, faster=False, equivalence_p=0.001) == "slower"
    assert v(different=False, faster=True, equivalence_p=0.01) == "equivalent within 10%"
    assert v(different=False, faster=True, equivalence_p=0.01, margin=0.05) == \
        "equivalent within 5%"
    assert v(different=False, faster=True, equivalence_p=0.2) == "inconclusive"
    assert v(different=False, faster=True, equivalence_p=None) == "inconclusive"
    assert stats.tost_bounds(0.1) == (pytest.approx(1 / 1.1), 1.1)


# ----------------------------------------------------------------- 5. minimum detectable
def test_normal_approximation_by_hand() -> None:
    # sd 0.5, n = 8 per arm: SE = 0.5 * sqrt(2 / 8) = 0.25; z_0.975 + z_0.8 = 1.959964 + 0.841621
    assert stats.min_detectable_speedup_normal(0.5, 8) == pytest.approx(
        math.exp((1.959964 + 0.841621) * 0.25), rel=1e-6)
    # Holm family of 2: Bonferroni alpha / 2 = 0.025, z_0.9875 = 2.241403
    assert stats.min_detectable_speedup_normal(0.5, 8, 2) == pytest.approx(
        math.exp((2.241403 + 0.841621) * 0.25), rel=1e-6)
    # unequal arms: SE = 0.5 * sqrt(1/8 + 1/2)
    assert stats.min_detectable_speedup_normal(0.5, 8, n_other=2) == pytest.approx(
        math.exp((1.959964 + 0.841621) * 0.5 * math.sqrt(1 / 8 + 1 / 2)), rel=1e-6)
    with pytest.raises(ValueError):
        stats.min_detectable_speedup_normal(0.5, 0)


def test_sign_test_power_on_a_two_valued_baseline_by_hand() -> None:
    # baseline runs take 100 or 400 steps, equally often. With a speedup 1 < s < 4 the new run
    # comes first unless base drew 100 and new drew 400 (400 / s > 100): P(new first) = 3/4;
    # beyond s = 4 always. Over 20 pairs at alpha 0.05 the sign test needs 15 new-first pairs
    # (2 P(X >= 15) = 0.041; 14: 0.115), and P(Bin(20, 3/4) >= 15) = 0.617 < 0.8: so the
    # smallest speedup detected with 80% power is just above 4
    power = sum(math.comb(20, k) * 0.75 ** k * 0.25 ** (20 - k) for k in range(15, 21))
    assert power == pytest.approx(0.617, abs=1e-3)
    assert 2 * sum(math.comb(20, k) for k in range(15, 21)) / 2 ** 20 < 0.05
    assert 2 * sum(math.comb(20, k) for k in range(14, 21)) / 2 ** 20 > 0.05
    times, ok = np.array([100.0, 400.0] * 10), np.ones(20, dtype=bool)
    mde = stats.min_detectable_speedup_sign(times, ok, 20, 1, seed=3)
    assert 4.0 < mde < 4.0 * math.exp(2e-3)
    assert stats.min_detectable_speedup_sign(times, ok, 20, 1, seed=3) == mde  # seeded


def test_sign_test_power_without_spread_and_with_too_few_pairs() -> None:
    same, ok = np.full(20, 100.0), np.ones(20, dtype=bool)
    # no spread: any speedup puts new first in every pair: 2^(1-20) < 0.05 / 15
    assert 1.0 < stats.min_detectable_speedup_sign(same, ok, 20, 15) < 1.0 + 2e-3
    # the smallest p of n pairs is 2^(1-n): 9 pairs give 0.0039 > 0.05 / 15 = 0.0033, 10 do not
    assert stats.min_detectable_speedup_sign(same, ok, 9, 15) is None
    assert stats.min_detectable_speedup_sign(same, ok, 10, 15) is not None
    # half the baseline never reaches: a new run drawn from those stays censored, so new comes
    # first in only about half the pairs, whatever the speedup
    half = np.array([True, False] * 10)
    assert stats.min_detectable_speedup_sign(np.where(half, 100.0, 1000.0), half, 20) is None


# ------------------------------------------------------------- 2. reward-scale verdict
def _scale_measures(arm_shift: float, const_shift: float, *, seeds: bool) -> pd.DataFrame:
    # baseline times spread widely over 12 seeds; the arm is 10 steps faster on every seed and
    # the constant control ``const_shift`` steps off the baseline on every seed
    base = [6000.0 + 997.0 * i for i in range(12)]
    rows = []
    for group, shift in (("B/ppo/none", 0.0), ("B/ppo/evolved", arm_shift),
                         ("B/ppo/evolved_const", const_shift)):
        for i, t in enumerate(base):
            rows.append({"group": group, "time": t + shift, "reached": True,
                         **({"seed": 42 + i} if seeds else {})})
    return pd.DataFrame(rows)


def test_the_reward_scale_verdict_uses_the_paired_test_where_seeds_are_shared() -> None:
    from symreward.analysis.controls import reward_scale_controls
    from symreward.analysis.report import family_of, is_baseline

    def row(frame: pd.DataFrame) -> dict:
        (r,) = reward_scale_controls(frame, family_of=family_of, is_baseline=is_baseline)
        return r

    paired = row(_scale_measures(-10.0, +5.0, seeds=True))
    # 12 of 12 pairs: the arm first; sign test p = 2 / 2^12, Holm over the arm's 2 tests: x2
    assert paired["test_baseline"] == paired["test_control"] == stats.SIGN
    assert (paired["arm_first_baseline"], paired["other_first_baseline"]) == (12, 0)
    assert paired["p_baseline"] == pytest.approx(2 / 2 ** 12)
    assert paired["p_holm_baseline"] == pytest.approx(4 / 2 ** 12)
    assert paired["verdict"] == "shaping"
    # the log-rank test sees two nearly equal distributions: no gain, and it is still shown
    assert paired["logrank_p_holm_baseline"] > 0.5
    unpaired = row(_scale_measures(-10.0, +5.0, seeds=False))
    assert unpaired["test_baseline"] == stats.LOGRANK and unpaired["verdict"] == "no gain"
    assert unpaired["p_holm_baseline"] == unpaired["logrank_p_holm_baseline"]
    # the constant is faster still on every seed: the gain is reward scale
    assert row(_scale_measures(-10.0, -20.0, seeds=True))["verdict"] == "reward scale"
    # a design that declares the groups independent: log-rank
    off = reward_scale_controls(_scale_measures(-10.0, 5.0, seeds=True), family_of=family_of,
                                is_baseline=is_baseline, declared=lambda a, b: False)[0]
    assert off["test_baseline"] == stats.LOGRANK and off["verdict"] == "no gain"


# ------------------------------------------------------------------------ 6. the report
def _store(path: Path) -> Path:
    import analysis_fixtures as F

    base = [100_000, 120_000, 140_000, 160_000, 180_000, 200_000, 220_000]
    return F.training_store(path, groups={
        "C/X/none": base,
        "C/X/same": [round(t * f) for t, f in zip(base, (1.01, 0.99, 1.0, 1.02, 0.98, 1.0,
                                                          1.01))],
        "C/X/fast": [t // 2 for t in base]}, total_steps=400_000)


def _report(db: Path) -> dict:
    from symreward.analysis.load import open_store
    from symreward.analysis.report import build_report

    return build_report(open_store(db), with_stats=True, n_resamples=300, semantic=False,
                        simplify=False)


def test_the_report_gives_verdicts_equivalence_and_the_detectable_speedup(tmp_path) -> None:
    from symreward.analysis.exports import publication_tables
    from symreward.analysis.report import tables

    report = _report(_store(tmp_path / "c.db"))
    rows = {(r["base"], r["new"]): r for r in report["training"]["convergence_comparisons"]
            if r["metric"] == "trailing-100"}
    same, fast = rows[("C/X/none", "C/X/same")], rows[("C/X/none", "C/X/fast")]
    assert same["test"] == fast["test"] == stats.SIGN and same["speedup_bootstrap"] == "paired"
    # 7 of 7 pairs: p = 2 / 128, Holm over the family's 3 tests: 3 x 0.0156 = 0.047 < 0.05
    assert fast["p_holm"] == pytest.approx(3 * 2 / 2 ** 7) and fast["verdict"] == "faster"
    assert same["verdict"] == "equivalent within 10%"
    assert same["tost_p_holm"] < 0.05 and same["tost_test"] == stats.PAIRED_TOST
    assert (same["tost_ratio_low"], same["tost_ratio_high"]) == (pytest.approx(1 / 1.1), 1.1)
    # the same and the fast arm compared: fast again (their sign test rejects too)
    assert rows[("C/X/same", "C/X/fast")]["verdict"] == "faster"
    # the smallest speedup detected: 7 pairs, alpha / 3 (2^-6 = 0.0156 < 0.0167)
    assert fast["mde_level"] == pytest.approx(0.05 / 3) and fast["mde_n"] == 7
    assert fast["mde_speedup"] is not None and fast["mde_speedup"] > 1
    power = [p for p in report["training"]["convergence_power"] if p["metric"] == "trailing-100"]
    assert {(p["base"], p["mde_n"], p["holm_family_size"]) for p in power} == {
        ("C/X/none", 7, 3), ("C/X/same", 7, 3)}
    shown = tables(report)
    assert {"CI bootstrap", "TOST p (Holm, +-10%)", "verdict"} <= set(
        shown["convergence_comparisons"].columns)
    assert "min. detectable speedup" in shown["convergence_power"].columns
    tex = publication_tables(report)
    assert "equivalent within 10\\%" in tex["convergence_comparisons"]
    assert "CI bootstrap paired" in tex["convergence_comparisons"]  # shared: in the caption
    assert "convergence_power" in tex and "min. detectable" in tex["convergence_power"]
    json.dumps(report, allow_nan=False)  # numbers stay JSON numbers


def test_the_cli_prints_the_new_columns(tmp_path) -> None:
    from click.testing import CliRunner

    from symreward.analysis.commands import analyze

    db = _store(tmp_path / "c.db")
    args = [str(db), "--stats", "--no-simplify", "--no-semantic", "--resamples", "200"]
    out = CliRunner().invoke(analyze, args)
    assert out.exit_code == 0, out.output
    assert "== convergence power ==" in out.stdout
    assert "equivalent within 10%" in out.stdout and "min. detectable speedup" in out.stdout
    data = CliRunner().invoke(analyze, [*args, "--json"])
    report = json.loads(data.stdout)
    for r in report["training"]["convergence_comparisons"]:
        assert type(r["tost_p"]) is float and r["verdict"] in (
            "faster", "slower", "equivalent within 10%", "inconclusive")


def test_unpaired_groups_get_welch_tost_and_the_normal_approximation(tmp_path) -> None:
    import analysis_fixtures as F

    # four seeds each: too few to pair by detection, so log-rank, unpaired bootstrap and Welch
    base = [100_000, 130_000, 160_000, 190_000]
    db = F.training_store(tmp_path / "u.db", groups={
        "C/Y/none": base, "C/Y/shaped": [t // 2 for t in base]}, total_steps=400_000)
    report = _report(db)
    (row,) = [r for r in report["training"]["convergence_comparisons"]
              if r["metric"] == "trailing-100"]
    assert row["test"] == stats.LOGRANK and row["speedup_bootstrap"] == "unpaired"
    assert row["tost_test"] == stats.WELCH_TOST
    m = row["holm_family_size"]
    sd = float(np.std(np.log(base), ddof=1))
    assert row["mde_speedup"] == pytest.approx(
        stats.min_detectable_speedup_normal(sd, 4, m, n_other=4))
    assert row["mde_method"] == "normal approximation, log steps (4 vs 4 runs)"


def test_the_report_decides_reward_scale_from_the_paired_test(tmp_path) -> None:
    import analysis_fixtures as F

    base = [100_000 + 20_000 * i for i in range(8)]
    db = F.training_store(tmp_path / "r.db", groups={
        "C/Z/none": base, "C/Z/shaped": [t - 2_000 for t in base],
        "C/Z/shaped_const": [t + 2_000 for t in base]}, total_steps=400_000)
    report = _report(db)
    (row,) = [r for r in report["training"]["reward_scale"] if r["metric"] == "trailing-100"]
    assert row["test"] == stats.SIGN and row["paired"] is True
    assert row["test_reason"] == "paired by seed: 8 shared seeds"
    # the arm is first on 8 of 8 seeds against both: p = 2 / 2^8, Holm over its 2 tests x2;
    # the log-rank test sees two overlapping spreads and would have said "no gain"
    assert row["p_holm_baseline"] == pytest.approx(2 * 2 / 2 ** 8)
    assert row["p_holm_control"] == pytest.approx(2 * 2 / 2 ** 8)
    assert row["logrank_p_holm_baseline"] > 0.5
    assert row["verdict"] == "shaping"
    warning = next(w for w in report["warnings"] if w.startswith("reward-scale controls"))
    assert "paired sign test where the groups share their seeds" in warning
    assert "treats the arms as independent" not in warning
