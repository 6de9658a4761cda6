"""Convergence metrics without a hidden floor: the short-window and evaluation metrics, each
metric's floor and the largest speedup it can show, on hand-made episode lists; and how the
analysis reports them ("at least", "n/a", numbers-only JSON)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

import analysis_fixtures as F
from symreward.analysis import stats
from symreward.analysis.commands import analyze
from symreward.analysis.report import tables
from symreward.convergence import eval_steps_to_threshold, steps_to_threshold, window_floor

FAST = ["--no-simplify", "--no-semantic", "--resamples", "200"]


# ---------------------------------------------------------------------------- the metrics
def test_short_window_fires_at_the_tenth_episode_of_a_solved_run() -> None:
    lengths = np.array([10] * 5 + [500] * 12)
    ends = np.cumsum(lengths)  # 10, 20, ..., 50, 550, 1050, ...
    # the last 10 hold n episodes of 500 and 10 - n of 10: mean >= 475 iff 490 n >= 4650,
    # i.e. n = 10: the window of episodes 5..14, ending at 50 + 10 * 500 = 5050
    assert steps_to_threshold(ends, lengths, window=10) == 5050
    assert steps_to_threshold(ends[:14], lengths[:14], window=10) is None
    # the trailing-100 metric cannot fire at all on 17 episodes
    assert steps_to_threshold(ends, lengths) is None


def test_short_window_needs_a_full_window() -> None:
    assert steps_to_threshold([500, 1000], [500, 500], window=10) is None
    assert steps_to_threshold(np.arange(1, 11) * 475, np.full(10, 475), window=10) == 4750


def test_eval_metric_is_the_first_evaluation_at_the_threshold() -> None:
    steps = [5120, 10240, 15360, 20480]
    assert eval_steps_to_threshold(steps, [20.0, 474.8, 475.0, 500.0]) == 15360
    assert eval_steps_to_threshold(steps, [20.0, 100.0, 300.0, 474.0]) is None
    assert eval_steps_to_threshold([], []) is None


# ------------------------------------------------------------------------------ the floors
@pytest.mark.parametrize(("window", "envs", "floor"), [
    (100, 1, 47_500),  # 100 episodes summing to 100 * 475 steps, one env
    (10, 1, 4_750),
    (100, 4, 47_500),  # 25 episodes per env, each env 11,875 steps: 4 * 11,875
    # 10 episodes over 4 envs: 3, 3, 2, 2. Two envs hold at most 1,000 steps of them, so
    # 2 t + 2 * 1000 >= 4750 -> t = 1375 per env, 5,500 agent steps
    (10, 4, 5_500),
    # 4, 3, 3 over 3 envs: t <= 1500 gives 3 t < 4750, so t + 2 * 1500 >= 4750 -> t = 1750
    (10, 3, 5_250),
])
def test_window_floor_by_hand(window: int, envs: int, floor: int) -> None:
    assert window_floor(window, num_envs=envs) == floor


def test_window_floor_is_reached_by_a_real_episode_list() -> None:
    """The 4-env short-window floor (5,500) is attained: envs 0, 1 run 3 episodes ending at
    per-env step 1375, envs 2, 3 one of 375 and then two of 500 (agent step = 4 * env step)."""
    per_env = [[458, 458, 459], [458, 458, 459], [375, 500, 500], [375, 500, 500]]
    episodes = []  # (agent end step, env, length)
    for env, lengths in enumerate(per_env):
        for end, length in zip(np.cumsum(lengths), lengths):
            episodes.append((4 * int(end), env, length))
    episodes.sort()
    ends = np.array([e[0] for e in episodes])
    lengths = np.array([e[2] for e in episodes])
    assert steps_to_threshold(ends, lengths, window=10) == window_floor(10, num_envs=4) == 5500


def test_window_floor_none_when_the_threshold_exceeds_the_episode_limit() -> None:
    assert window_floor(10, threshold=501.0, max_length=500) is None
    with pytest.raises(ValueError):
        window_floor(0)


def test_speedup_limit_is_base_over_floor() -> None:
    assert stats.speedup_limit(236_000.0, 47_500) == pytest.approx(236_000 / 47_500)
    assert stats.speedup_limit(math.inf, 47_500) is None  # the baseline never got there
    assert stats.speedup_limit(1000.0, None) is None


def test_at_least_only_where_the_estimate_reaches_the_limit() -> None:
    at_floor = stats.Estimate(estimate=4.8, ci_low=3.0, ci_high=4.8, bounded=True, lower_bound=3.0)
    assert at_floor.text(limit=4.8) == "at least 4.8"
    touching = stats.Estimate(estimate=4.0, ci_low=3.0, ci_high=4.9, bounded=True, lower_bound=3.0)
    # issue 23: only the CI reaches the limit: no "at least <CI low>", the CI is capped instead
    assert touching.text(limit=4.8) == "4 [3, 4.8] (CI capped at max)"
    assert touching.text(limit=10.0) == "4 [3, 4.9]"
    assert touching.text() == "4 [3, 4.9]" and not touching.reaches(None)


# ---------------------------------------------------------------------------- the analysis
def _report(db: Path) -> dict[str, Any]:
    result = CliRunner().invoke(analyze, [str(db), "--stats", "--json", *FAST])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def _strings(value: Any) -> list[str]:
    if isinstance(value, dict):
        return [s for v in value.values() for s in _strings(v)]
    if isinstance(value, list):
        return [s for v in value for s in _strings(v)]
    return [value] if isinstance(value, str) else []


def test_a_group_that_never_converges_is_na_with_a_warning_and_json_numbers(tmp_path) -> None:
    db = F.training_store(tmp_path / "t.db", groups={
        "ppo/none": [60000, 80000, None, 70000, 90000],
        "ppo/broken": [None, None, None, None, None],
    }, total_steps=100_000)
    report = _report(db)
    assert "inf" not in _strings(report) and "-inf" not in _strings(report)
    broken = {r["metric"]: r for r in report["training"]["convergence"]
              if r["group"] == "ppo/broken"}
    assert broken["trailing-100"]["km_median"] is None
    assert broken["trailing-100"]["km_median_censored"] is True
    assert broken["trailing-100"]["ert"] is None and broken["trailing-100"]["ert_censored"]
    (row,) = [r for r in report["training"]["convergence_comparisons"]
              if r["metric"] == "trailing-100"]
    assert (row["base"], row["new"]) == ("ppo/none", "ppo/broken")
    assert row["speedup_median"] == "n/a" and row["speedup_ert"] == "n/a"  # not "1 [1, 1]"
    assert row["speedup_median_estimate"] is None
    assert any("'ppo/broken' never reached the threshold under metric 'trailing-100'" in w
               for w in report["warnings"])
    frame = tables(report)["convergence"]
    assert list(frame.loc[frame["group"] == "ppo/broken", "KM median"]) == ["n/a", "n/a"]


def test_every_speedup_names_its_metric_floor_and_limit_and_says_at_least(tmp_path) -> None:
    # the new group reaches the trailing-100 threshold at its floor, 47,500, in every run
    db = F.training_store(tmp_path / "t.db", groups={
        "ppo/none": [95000, 100000, 100000, 105000, 110000],
        "ppo/evolved": [47500] * 5,
    }, total_steps=200_000)
    report = _report(db)
    rows = {r["metric"]: r for r in report["training"]["convergence_comparisons"]}
    assert set(rows) == {"trailing-100", "trailing-10"}  # no evaluation curves stored here
    long = rows["trailing-100"]
    assert long["floor"] == 47_500
    assert long["max_speedup_median"] == pytest.approx(100_000 / 47_500)
    assert long["speedup_median_estimate"] == pytest.approx(100_000 / 47_500)
    assert long["speedup_median_floor_limited"] is True
    assert long["speedup_median"] == f"at least {100_000 / 47_500:.3g}"
    floors = {(r["group"], r["metric"]): r["floor"] for r in report["training"]["convergence"]}
    assert floors[("ppo/evolved", "trailing-10")] == 4_750
    shown = tables(report)["convergence_comparisons"]
    assert {"metric", "floor (steps)", "max shown (median)"} <= set(shown.columns)
