"""Paired multi-seed scores (symreward.search.paired) and the search's seeds
(symreward.search.seeds), against hand-computed values."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from symreward.search.paired import curve_score, function_penalty, summarize_seeds
from symreward.search.seeds import common_seeds, held_out_seeds, train_seed

FITNESS = SimpleNamespace(lambda_domain=100.0, lambda_const=1000.0, lambda_forgetting=2.0,
                          lambda_volatility=0.5, domain="penalty")


def test_curve_score_and_penalty_split_the_fitness_by_what_depends_on_the_seed():
    comps = {"performance": 5000.0, "domain": 0.25, "const": 1.0, "forgetting": 10.0,
             "volatility": 4.0}
    assert curve_score(comps, FITNESS) == 5000.0 - 2.0 * 10.0 - 0.5 * 4.0 == 4978.0
    assert function_penalty(comps, FITNESS) == 100.0 * 0.25 + 1000.0 == 1025.0
    off = SimpleNamespace(**{**vars(FITNESS), "domain": "off"})
    assert function_penalty(comps, off) == 1000.0  # the domain weighs nothing then


def test_relative_score_of_a_hand_made_pair_of_curves():
    # candidate curve scores on 3 seeds, the baseline's on the same 3 seeds
    cand, base = [110.0, 90.0, 130.0], [100.0, 95.0, 120.0]
    s = summarize_seeds(cand, 5.0, base)
    # differences 10, -5, 10: mean 5, sample SD sqrt(75) (deviations 5, -10, 5), SE = 5
    assert s.seeds == 3
    assert s.relative == pytest.approx(5.0 - 5.0)
    assert s.relative_se == pytest.approx(math.sqrt(75.0) / math.sqrt(3.0)) == pytest.approx(5.0)
    # absolute: mean 110, deviations 0, -20, 20: SD 20, SE 20 / sqrt(3)
    assert s.absolute == pytest.approx(110.0 - 5.0)
    assert s.absolute_se == pytest.approx(20.0 / math.sqrt(3.0))
    # the pairing is what makes the relative SE small: the seeds' luck cancels
    assert s.relative_se < s.absolute_se


def test_one_seed_has_no_standard_error_and_equals_the_thesis_fitness():
    s = summarize_seeds([4978.0], 1025.0)
    assert s.absolute == 4978.0 - 1025.0 and s.absolute_se is None and s.relative is None
    assert s.components() == {"seeds": 1.0, "absolute": 3953.0}


def test_summaries_refuse_mismatched_seeds():
    with pytest.raises(ValueError, match="baseline has 2 scores for 3 seeds"):
        summarize_seeds([1.0, 2.0, 3.0], 0.0, [1.0, 2.0])
    with pytest.raises(ValueError):
        summarize_seeds([], 0.0)


def test_common_seeds_are_shared_distinct_and_grow_by_prefix():
    a = common_seeds(42, 3, 16)
    assert len(set(a)) == 16 and all(0 <= s < 2 ** 31 for s in a)
    assert common_seeds(42, 3, 4) == a[:4]  # racing adds seeds without changing the first
    assert common_seeds(42, 4, 16) != a and common_seeds(43, 3, 16) != a
    assert a[0] != train_seed(42, 3, 0)  # a stream apart from the per-candidate seeds


def test_held_out_seeds_avoid_every_seed_the_search_used():
    used = set(common_seeds(7, 0, 8)) | {train_seed(7, g, i) for g in range(3) for i in range(5)}
    first = held_out_seeds(7, 20, [])
    planted = set(first[:5])  # pretend the search happened to use five of them
    held = held_out_seeds(7, 20, used | planted)
    assert len(held) == len(set(held)) == 20
    assert not set(held) & (used | planted)
    assert held[:15] == [s for s in first if s not in planted][:15]
