"""analysis.stats against textbook and hand-computed values (including censored data)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from symreward.analysis import stats

Z975 = 1.959963984540054


def test_a12_counts_wins_and_half_ties() -> None:
    # x=1 ties three times (1.5), x=2 and x=3 win three times each: 7.5 / 9
    assert stats.a12([1, 2, 3], [1, 1, 1]) == pytest.approx(7.5 / 9)
    assert stats.a12([1, 1, 1], [1, 2, 3]) == pytest.approx(1.5 / 9)
    assert stats.a12([5, 6], [1, 2]) == 1.0


@pytest.mark.parametrize(
    ("value", "label"),
    [(0.5, "negligible"), (0.55, "negligible"), (0.56, "small"), (0.64, "medium"),
     (0.71, "large"), (0.29, "large"), (0.40, "small")],
)
def test_a12_magnitude_thresholds(value: float, label: str) -> None:
    assert stats.a12_magnitude(value) == label


def test_mann_whitney_exact_p_for_complete_separation() -> None:
    # 3 vs 3 with no overlap: exact two-sided p = 2 / C(6, 3) = 0.1
    u, p = stats.mann_whitney([1, 2, 3], [4, 5, 6])
    assert u == 0.0
    assert p == pytest.approx(0.1)


def test_mann_whitney_identical_constant_samples_is_uninformative() -> None:
    assert stats.mann_whitney([2, 2, 2], [2, 2])[1] == 1.0


def test_holm_is_holm_not_holm_sidak() -> None:
    # sorted p: 0.01*3 = 0.03; 0.03*2 = 0.06; 0.04*1 -> max(0.06, 0.04) = 0.06
    adjusted, reject = stats.holm([0.01, 0.04, 0.03], alpha=0.05)
    np.testing.assert_allclose(adjusted, [0.03, 0.06, 0.06])
    assert reject.tolist() == [True, False, False]


def test_compare_all_pairs_corrects_over_the_family() -> None:
    rows = stats.compare_all_pairs({"a": [1, 2, 3], "b": [4, 5, 6], "c": [7, 8, 9]})
    assert [(r["a"], r["b"]) for r in rows] == [("a", "b"), ("a", "c"), ("b", "c")]
    for r in rows:
        assert r["p"] == pytest.approx(0.1)
        assert r["p_holm"] == pytest.approx(0.3)  # three equal p-values: all times 3
        assert r["a12"] == 0.0 and r["magnitude"] == "large"


def test_wilson_interval_textbook_formula() -> None:
    k, n, z = 8, 10, Z975
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo, hi = stats.wilson_interval(k, n)
    assert lo == pytest.approx(centre - half)
    assert hi == pytest.approx(centre + half)
    # no success: [0, z^2 / (n + z^2)]
    lo, hi = stats.wilson_interval(0, 10)
    assert lo == pytest.approx(0.0, abs=1e-12)
    assert hi == pytest.approx(z * z / (10 + z * z))


def test_km_median_uncensored_is_the_sample_median_for_odd_n() -> None:
    assert stats.km_median([3, 1, 2], [True, True, True]) == 2.0


def test_km_median_with_censoring_by_hand() -> None:
    # events at 1, 3, 4; censored at 2 and 5.
    # S(1) = 4/5 = 0.8; at 3: 3 at risk -> 0.8 * 2/3 = 0.533; at 4: 2 at risk -> 0.267 <= 0.5
    assert stats.km_median([1, 2, 3, 4, 5], [True, False, True, True, False]) == 4.0
    # dropping the censored runs instead would give median(1, 3, 4) = 3


def test_km_median_undefined_when_half_never_reach() -> None:
    # S(1) = 0.75 and stays there: the median exceeds every observed time
    assert stats.km_median([1, 5, 5, 5], [True, False, False, False]) == math.inf
    assert stats.km_median([5, 5], [False, False]) == math.inf


def test_logrank_by_hand() -> None:
    # a: events 1, 2, 3. b: events 4, 6, censored 5.
    # t=1: 6 at risk (3 a), E_a = 0.5, V = 0.25; t=2: 5 (2 a), E_a = 0.4, V = 0.24;
    # t=3: 4 (1 a), E_a = 0.25, V = 0.1875; later a has no one at risk.
    # O_a - E_a = 3 - 1.15 = 1.85, V = 0.6775
    z, p = stats.logrank([1, 2, 3], [True] * 3, [4, 5, 6], [True, False, True])
    expected_z = 1.85 / math.sqrt(0.6775)
    assert z == pytest.approx(expected_z)
    assert p == pytest.approx(math.erfc(expected_z / math.sqrt(2)))


def test_logrank_without_any_event_is_uninformative() -> None:
    assert stats.logrank([5, 5], [False, False], [5], [False]) == (0.0, 1.0)


def test_ert_counts_failed_runs_steps() -> None:
    # (100 + 200 + 1000 + 1000) / 2 successes
    assert stats.ert([100, 200, 1000, 1000], [True, True, False, False]) == 1150.0
    assert stats.ert([1000, 1000], [False, False]) == math.inf


def test_speedup_without_censoring_contains_the_true_ratio() -> None:
    new = np.array([100.0, 150, 200, 250, 300, 350, 400, 450])
    base = 2 * new
    ok = np.ones(8, dtype=bool)
    out = stats.speedup(base, ok, new, ok, n_resamples=500, seed=1)
    for est in out.values():
        assert est.estimate == pytest.approx(2.0)
        assert est.bounded
        assert est.ci_low <= 2.0 <= est.ci_high
        assert est.text().startswith("2 [")


def test_speedup_censored_baseline_is_a_lower_bound() -> None:
    budget = 1000.0
    base_t = np.array([300, budget, budget, budget, budget])
    base_ok = np.array([True, False, False, False, False])
    new_t = np.array([100.0, 200, 300, 400, 500])
    new_ok = np.ones(5, dtype=bool)
    out = stats.speedup(base_t, base_ok, new_t, new_ok, n_resamples=500, seed=0)
    # ERT: base 4300 / 1 success, new 1500 / 5 = 300 -> 14.33; a resample without the one
    # success (p = 0.8^5 = 0.33) has an infinite ERT, so the CI is unbounded above
    ert = out["ert"]
    assert ert.estimate == pytest.approx(4300 / 300)
    assert not ert.bounded and ert.ci_high == math.inf
    assert ert.text() == f"> {ert.lower_bound:.3g}"
    assert 0 < ert.lower_bound <= ert.estimate
    # KM median of base is undefined (4/5 censored): reported as "> CI low"
    med = out["median"]
    assert med.estimate == math.inf and not med.bounded
    assert med.lower_bound == med.ci_low and 0 < med.lower_bound <= budget / 300
    assert med.text() == f"> {med.lower_bound:.3g}"


def test_speedup_over_a_baseline_that_never_reaches() -> None:
    budget = 1000.0
    never = np.full(5, budget)
    new_t = np.array([100.0, 200, 300, 400, 500])
    out = stats.speedup(never, np.zeros(5, bool), new_t, np.ones(5, bool), n_resamples=200)
    # every resample is unbounded: the bound is the point with the baseline's median (ERT) at
    # its smallest possible value, the budget (all steps spent so far)
    assert out["median"].lower_bound == pytest.approx(budget / 300)
    assert out["ert"].lower_bound == pytest.approx(5 * budget / 300)
    assert not out["median"].bounded and not out["ert"].bounded


def test_speedup_is_seeded() -> None:
    t = np.array([100.0, 300, 200, 800, 1000])
    ok = np.array([True, True, True, True, False])
    a = stats.speedup(t, ok, t / 2, ok, n_resamples=300, seed=5)
    b = stats.speedup(t, ok, t / 2, ok, n_resamples=300, seed=5)
    assert a == b


def test_iqm_trims_a_quarter_each_side() -> None:
    assert stats.iqm([1, 2, 3, 4, 5, 6, 7, 8]) == 4.5  # mean of 3..6
    assert stats.iqm([1, 2, 3, 4, 5, 6, 7, 1000]) == 4.5  # robust to the outlier
    est = stats.iqm_ci(np.arange(1.0, 21.0), n_resamples=500, seed=0)
    assert est.estimate == 10.5
    assert est.ci_low < 10.5 < est.ci_high
    assert stats.iqm_ci([3.0, 3.0, 3.0]).ci_low == 3.0


def test_convergence_summary_keeps_censored_runs() -> None:
    s = stats.convergence_summary([100, 200, 1000, 1000], [True, True, False, False])
    assert s["n"] == 4 and s["successes"] == 2 and s["success_rate"] == 0.5
    assert s["ert"] == 1150.0
    assert s["km_median"] == 200.0  # S(100) = 0.75, S(200) = 0.5
    assert s["success_ci_low"] < 0.5 < s["success_ci_high"]


def test_speedup_with_single_runs_has_no_ci() -> None:
    out = stats.speedup([100], [True], [50], [True])
    assert out["median"].estimate == 2.0 and math.isnan(out["median"].ci_low)
    assert out["median"].text() == "2"
    never = stats.speedup([100, 100], [False, False], [50], [True])
    assert not never["ert"].bounded and never["ert"].text() == "> 4"  # ERT >= 200 vs 50


def test_km_median_rows_equal_scipys_row_by_row_with_ties_and_censoring():
    """The bootstraps' vectorised Kaplan-Meier median (analysis.stats._km_median_rows) is
    km_median (scipy.stats.ecdf) of each row, exactly, ties and censoring included."""
    from symreward.analysis.stats import _km_median_rows

    # by hand: at risk 4, 3, 2, 1; S = 0.75 after t=1, 0.75 * 2/3 = 0.5 after the event at 2
    # (the run censored at 2 is still at risk there), so the median is 2
    t = np.array([[1.0, 2.0, 2.0, 3.0], [1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]])
    ok = np.array([[True, True, False, True], [True, True, True, True],
                   [True, False, False, False]])
    assert list(_km_median_rows(t, ok)) == [2.0, 2.0, math.inf]
    rng = np.random.default_rng(0)
    for _ in range(500):
        n = int(rng.integers(1, 12))
        times = rng.integers(1, 6, size=(4, n)).astype(float) * 1000.0  # many ties
        reached = rng.random((4, n)) < rng.random()
        expected = [stats.km_median(ti, oi) for ti, oi in zip(times, reached)]
        assert list(_km_median_rows(times, reached)) == expected
