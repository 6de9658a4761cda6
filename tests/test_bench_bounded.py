"""``symreward bench`` on any CPU: bf16 timed only on bf16 hardware, GEMM timings bounded in
time, and a Ctrl-C that still prints what was measured.

The training and GEMM measurements are replaced by recorders here, so these tests check what a
*default* bench run would do on a CPU with and without bf16 hardware, in a fraction of a second,
whatever CPU runs them."""

from __future__ import annotations

import contextlib
import json
from typing import Any

import pytest
import torch
from click.testing import CliRunner

from cli import main
from symreward.bench import training as bench


class _FakePool:
    def training_rate(self, algo: str, agents: int, steps: int, **_: Any
                      ) -> tuple[float, list[int]]:
        return 2.0e5, [agents - agents // 2, agents // 2]


@pytest.fixture
def recorded(monkeypatch) -> list[torch.dtype]:
    """Every dtype :func:`bench.gemm_rate` is asked to time; training and the evaluation
    overhead answer at once with fixed rates; the machine pool is a fake one."""
    dtypes: list[torch.dtype] = []

    def gemm(*, dtype: torch.dtype = torch.float32, **_: Any) -> float:
        dtypes.append(dtype)
        return 1.0e11

    def overhead(algo: str, agents: int, steps: int, **_: Any) -> dict[str, Any]:
        return {"agents": agents, "every": 5120, "episodes": 5, "env_steps_per_s_off": 1e5,
                "env_steps_per_s_on": 9e4, "measured_overhead": 0.1,
                "full_length_eval_s": 0.01, "full_length_overhead": 0.02}

    monkeypatch.setattr(bench, "gemm_rate", gemm)
    monkeypatch.setattr(bench, "training_rate", lambda *a, **k: 1.0e5)
    monkeypatch.setattr(bench, "eval_overhead", overhead)
    monkeypatch.setattr(bench, "machine_pool", lambda n: contextlib.nullcontext(_FakePool()))
    return dtypes


def _default_bench(*args: str):
    return CliRunner().invoke(main, ["bench", *args])


def test_a_default_bench_times_no_bf16_on_a_cpu_without_bf16_hardware(monkeypatch, recorded):
    monkeypatch.setattr(bench, "cpu_has_bf16_matmul", lambda: False)
    res = _default_bench()
    assert res.exit_code == 0, res.output
    assert recorded and set(recorded) == {torch.float32}
    assert "bf16 matmul not measured: the CPU has no bf16 matrix instructions" in res.stdout
    assert "fp32 is this machine's default path (no bf16 hardware)" in res.stdout
    assert "of bf16 ceiling" not in res.stdout and "default bf16 path" not in res.stdout


def test_a_default_bench_times_bf16_beside_fp32_on_bf16_hardware(monkeypatch, recorded):
    monkeypatch.setattr(bench, "cpu_has_bf16_matmul", lambda: True)
    res = _default_bench("--json")
    assert res.exit_code == 0, res.output
    assert recorded.count(torch.bfloat16) == recorded.count(torch.float32) > 0
    out = json.loads(res.stdout)
    assert out["bf16"]["measured"] is True
    c = out["ceiling"]
    assert c["bf16_gemm_flops_per_s"] == 1.0e11
    # 8 rows (2 algorithms x 4 population sizes) + one timing before and one after
    assert len(c["gemm_timings_flops_per_s"]) == len(c["bf16_gemm_timings_flops_per_s"]) == 10
    for algo in ("ppo", "dqn"):
        for row in out[algo]:
            assert row["fraction_of_bf16_ceiling"] == pytest.approx(
                1.0e5 * c[algo]["flops_per_env_step"] / 1.0e11)


def test_ctrl_c_prints_what_was_measured(monkeypatch, recorded):
    monkeypatch.setattr(bench, "cpu_has_bf16_matmul", lambda: False)
    calls = []

    def rate(*args: Any, **kwargs: Any) -> float:
        calls.append(args)
        if len(calls) == 3:  # the second row's only repeat
            raise KeyboardInterrupt
        return 1.0e5

    monkeypatch.setattr(bench, "training_rate", rate)
    res = _default_bench("--repeats", "2", "--algo", "ppo", "--cpus", "1")
    assert res.exit_code == 130, res.output
    lines = res.stdout.splitlines()
    assert "interrupted (Ctrl-C): what was measured before it follows" in lines
    rows = [line for line in lines if "env-steps/s" in line and line.startswith(" ppo  K=")]
    assert len(rows) == 1 and "K=   1" in rows[0] and "2 runs" in rows[0]
    assert any(line.startswith("ceiling (one core): fp32 GEMM 100.0 GFLOP/s") for line in lines)
    assert not any(" eval (K=" in line for line in lines)  # the overhead was never measured


def test_ctrl_c_before_any_timing_still_reports(monkeypatch, recorded):
    def interrupted(**_: Any) -> float:
        raise KeyboardInterrupt

    monkeypatch.setattr(bench, "gemm_rate", interrupted)
    res = _default_bench("--cpus", "1")
    assert res.exit_code == 130, res.output
    assert "ceiling: not measured (interrupted before the first GEMM timing)" in res.stdout
    assert " ppo  not measured" in res.stdout and " dqn  not measured" in res.stdout


def test_gemm_timing_is_a_fixed_number_of_windows_however_slow_the_product(monkeypatch):
    """A product slower than the window (bf16 emulated on AVX2 takes ~2 s) still runs once a
    window: one warm-up plus ``windows`` products in all, never a fixed count of them."""
    clock = [0.0]
    products = []

    def slow_mm(a, b, *, out):
        products.append(1)
        clock[0] += 2.0  # seconds

    monkeypatch.setattr(bench.torch, "mm", slow_mm)
    monkeypatch.setattr(bench.time, "perf_counter", lambda: clock[0])
    rate = bench.gemm_rate(n=8, windows=4, window_s=0.05)
    assert len(products) == 1 + 4
    assert rate == pytest.approx(2 * 8 ** 3 / 2.0)


def test_gemm_windows_repeat_fast_products_until_the_window_is_full(monkeypatch):
    clock = [0.0]
    products = []

    def fast_mm(a, b, *, out):
        products.append(1)
        clock[0] += 0.01

    monkeypatch.setattr(bench.torch, "mm", fast_mm)
    monkeypatch.setattr(bench.time, "perf_counter", lambda: clock[0])
    bench.gemm_rate(n=8, windows=3, window_s=0.05)
    # each window: products until 0.05 s have passed (5, give or take float rounding)
    assert 1 + 3 * 5 <= len(products) <= 1 + 3 * 6


@pytest.mark.parametrize("bad", [{"windows": 0}, {"window_s": 0.0}])
def test_gemm_rate_refuses_an_empty_measurement(bad):
    with pytest.raises(ValueError):
        bench.gemm_rate(n=8, **bad)


def test_real_gemm_rate_is_a_positive_rate():
    assert bench.gemm_rate(n=64, windows=2, window_s=0.001) > 0
