"""Counter-based per-agent random streams: uniform, reproducible, independent of K."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import stats

from symreward.rl.rng import AgentStreams


def test_uniform_passes_ks_and_chi_square() -> None:
    u = AgentStreams([123]).uniform("rollout", 7, (200_000,))[0].numpy()
    assert 0.0 <= u.min() and u.max() < 1.0
    assert stats.kstest(u, "uniform").pvalue > 1e-3
    counts, _ = np.histogram(u, bins=100, range=(0.0, 1.0))
    assert stats.chisquare(counts).pvalue > 1e-3


def test_float64_uniform_in_unit_interval() -> None:
    u = AgentStreams([0, 1]).uniform("replay", 0, (50_000,), dtype=torch.float64)
    assert u.dtype == torch.float64
    assert float(u.min()) >= 0.0 and float(u.max()) < 1.0
    assert abs(float(u.mean()) - 0.5) < 0.01


def test_agent_numbers_do_not_depend_on_population() -> None:
    alone = AgentStreams([42]).bits("rollout", 3, (128, 4, 5))[0]
    for seeds in ([42, 1, 2], [9, 8, 7, 6, 42], list(range(40, 60))):
        k = seeds.index(42)
        assert torch.equal(AgentStreams(seeds).bits("rollout", 3, (128, 4, 5))[k], alone)


def test_reproducible_and_distinct_across_seeds_streams_counters() -> None:
    a = AgentStreams([5, 6])
    b = AgentStreams([5, 6])
    assert torch.equal(a.bits("rollout", 1, (1000,)), b.bits("rollout", 1, (1000,)))
    x = a.bits("rollout", 1, (1000,))
    assert (x[0] != x[1]).float().mean() > 0.99                       # seeds differ
    assert (a.bits("minibatch", 1, (1000,))[0] != x[0]).float().mean() > 0.99  # streams differ
    assert (a.bits("rollout", 2, (1000,))[0] != x[0]).float().mean() > 0.99    # counters differ


def test_no_overflow_and_full_32_bit_range() -> None:
    s = AgentStreams([0, 2**63 - 1, 2**64 - 1, -1])
    b = s.bits("rollout", 2**40 + 3, (100_000,))
    assert b.dtype == torch.int64
    assert int(b.min()) >= 0 and int(b.max()) < 2**32
    assert int(b.max()) > 2**32 - 2**20  # the top bits are used
    # every bit is set about half the time
    bits = ((b[0].unsqueeze(-1) >> torch.arange(32)) & 1).float().mean(0)
    assert torch.all((bits - 0.5).abs() < 0.01)


def test_neighbouring_lanes_and_counters_uncorrelated() -> None:
    s = AgentStreams([77])
    u = s.uniform("rollout", 0, (100_000,), dtype=torch.float64)[0].numpy()
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 0.01
    v = s.uniform("rollout", 1, (100_000,), dtype=torch.float64)[0].numpy()
    assert abs(np.corrcoef(u, v)[0, 1]) < 0.01
    w = AgentStreams([78]).uniform("rollout", 0, (100_000,), dtype=torch.float64)[0].numpy()
    assert abs(np.corrcoef(u, w)[0, 1]) < 0.01


def test_negative_counter_rejected() -> None:
    with pytest.raises(ValueError):
        AgentStreams([1]).bits("rollout", -1, (4,))
