"""steps_to_threshold, final_mean_length and the episode tracker on hand-made sequences."""

from __future__ import annotations

import numpy as np
import torch

from symreward.rl.results import EpisodeTracker, final_mean_length, steps_to_threshold


def test_threshold_needs_a_full_window_of_100_episodes() -> None:
    lengths = np.full(150, 500)
    ends = np.cumsum(lengths)
    # a single 500-step episode is not "solved": the first full window ends at episode 100
    assert steps_to_threshold(ends, lengths) == int(ends[99])


def test_threshold_first_step_where_running_mean_reaches_475() -> None:
    lengths = np.array([10] * 100 + [500] * 100)
    ends = np.cumsum(lengths)
    # window ending at episode i (0-based) holds (i-99) episodes of 500 and (199-i) of 10:
    # mean >= 475 first when 500*n + 10*(100-n) >= 47500, i.e. n >= 94.9 -> n = 95 -> i = 194
    assert steps_to_threshold(ends, lengths) == int(ends[194])
    assert steps_to_threshold(ends[:194], lengths[:194]) is None


def test_threshold_exactly_475_counts_and_never_is_none() -> None:
    lengths = np.full(100, 475)
    assert steps_to_threshold(np.arange(1, 101) * 475, lengths) == 100 * 475
    assert steps_to_threshold(np.arange(1, 101), np.full(100, 474)) is None
    assert steps_to_threshold(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)) is None


def test_final_mean_length_last_100_or_fewer() -> None:
    assert final_mean_length(np.array([10, 20, 30])) == 20.0
    assert final_mean_length(np.array([0] * 50 + [100] * 100)) == 100.0
    assert final_mean_length(np.zeros(0)) == 0.0


def test_tracker_lengths_returns_and_steps_across_chunks() -> None:
    # 1 agent x 2 envs; env 0 ends episodes at t=2 (len 3) and t=5 (len 3); env 1 ends at t=4
    # (len 5, the second chunk). Rewards 1 per step except 2.0 at (t=1, env 0).
    T = 3
    tr = EpisodeTracker(1, 2, device=torch.device("cpu"))
    rew = torch.ones(6, 1, 2)
    rew[1, 0, 0] = 2.0
    done = torch.zeros(6, 1, 2, dtype=torch.bool)
    lengths = torch.zeros(6, 1, 2, dtype=torch.int64)
    for t, e, n in [(2, 0, 3), (5, 0, 3), (4, 1, 5)]:
        done[t, 0, e] = True
        lengths[t, 0, e] = n
    tr.add(0, rew[:T], done[:T], lengths[:T])
    tr.add(T * 2, rew[T:], done[T:], lengths[T:])
    steps, lens, rets = tr.episodes(0)
    # agent env steps: step t ends at (t + 1) * E
    np.testing.assert_array_equal(steps, [6, 10, 12])
    np.testing.assert_array_equal(lens, [3, 5, 3])
    np.testing.assert_array_equal(rets, [4.0, 5.0, 3.0])
