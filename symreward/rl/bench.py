"""Training-throughput measurements against this machine's arithmetic ceiling."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import torch

from symreward.rl.config import AgentSpec, DQNConfig, PPOConfig
from symreward.rl.flops import dqn_flops_per_step, ppo_flops_per_step

__all__ = ["gemm_rate", "training_rate", "default_steps", "bench_config"]


def gemm_rate(*, n: int = 1024, repeats: int = 7, iters: int = 10, device: str = "cpu") -> float:
    """Peak fp32 GEMM rate (FLOP/s) of ``n x n @ n x n``: the best of ``repeats`` timings of
    ``iters`` products each.

    The best, not the median: on a shared machine other work only ever slows a timing down, so
    the fastest one is the closest to what the hardware can do (and the ceiling stays high)."""
    a = torch.randn(n, n, device=device)
    b = torch.randn(n, n, device=device)
    out = torch.empty(n, n, device=device)
    torch.mm(a, b, out=out)
    rates = []
    for _ in range(repeats):
        _sync(device)
        t = time.perf_counter()
        for _ in range(iters):
            torch.mm(a, b, out=out)
        _sync(device)
        rates.append(2.0 * n ** 3 * iters / (time.perf_counter() - t))
    return max(rates)


def _sync(device: str) -> None:
    if str(device).startswith("cuda"):
        torch.cuda.synchronize()


def bench_config(algo: str, steps: int, precision: str = "auto") -> PPOConfig | DQNConfig:
    """Default hyperparameters with ``steps`` per agent; DQN learns from the first chunk on, so
    the whole measurement is in its steady state (rollout + a train every 10 steps)."""
    if algo == "ppo":
        return PPOConfig(total_timesteps=steps, precision=precision)
    return DQNConfig(total_timesteps=steps, learning_starts=0, precision=precision)


def default_steps(algo: str, agents: int) -> int:
    """Per-agent steps so one measurement takes a few seconds here: 1M/K env-steps in total,
    at least 5 PPO updates (2,560) and at most 20,480 per agent."""
    per = max(2560, min(20480, (1 << 20) // (4 * agents)))
    if algo == "ppo":
        per = (per // 512) * 512
    return per


def training_rate(algo: str, agents: int, steps: int, *, device: str = "cpu",
                  train: Callable[..., Any] | None = None, precision: str = "auto",
                  implementation: str = "auto") -> float:
    """Env-steps per second summed over ``agents`` (updates included), measured between the
    first and the last progress report, so setup (env, init) is left out."""
    from symreward.rl.population import train_population

    train = train_population if train is None else train
    stamps: list[tuple[float, int]] = []

    def progress(done: int, total: int) -> None:
        _sync(device)
        stamps.append((time.perf_counter(), done))

    specs = [AgentSpec(seed=s) for s in range(agents)]
    kwargs = {} if implementation == "auto" else {"implementation": implementation}
    train(algo, specs, config=bench_config(algo, steps, precision), device=device,
          progress=progress, **kwargs)
    (t0, d0), (t1, d1) = stamps[0], stamps[-1]
    if t1 <= t0 or d1 <= d0:
        raise ValueError("measurement too short: raise --steps")
    return agents * (d1 - d0) / (t1 - t0)


def flops_per_step(algo: str) -> dict[str, float]:
    """Matmul FLOPs per agent env-step of the default networks (see symreward.rl.flops)."""
    return ppo_flops_per_step(PPOConfig()) if algo == "ppo" else dqn_flops_per_step(DQNConfig())


def run_bench(*, agents: Sequence[int], steps: int | None, repeats: int, algos: Sequence[str],
              device: str = "cpu", on_result: Callable[[str, dict[str, Any]], None] | None = None,
              precision: str = "auto", implementation: str = "auto") -> dict[str, Any]:
    """Full benchmark: each (algo, K) ``repeats`` times (medians reported), with the GEMM rate
    measured before every row and once more at the end. The ceiling uses the best GEMM rate seen
    over the whole run, so a slow phase of a shared machine cannot lower it (and raise the
    fractions); ``on_result`` gets each row as it is measured, without its fraction."""
    gemms = [gemm_rate(device=device)]
    out: dict[str, Any] = {}
    for algo in algos:
        rows = []
        for k in agents:
            gemms.append(gemm_rate(device=device, repeats=3))
            n = steps if steps is not None else default_steps(algo, k)
            rates = [training_rate(algo, k, n, device=device, precision=precision,
                                   implementation=implementation) for _ in range(repeats)]
            row = {"agents": k, "env_steps_per_s": statistics.median(rates), "min": min(rates),
                   "max": max(rates), "repeats": repeats, "steps_per_agent": n}
            rows.append(row)
            if on_result is not None:
                on_result(algo, row)
        out[algo] = rows
    gemms.append(gemm_rate(device=device))
    rate = max(gemms)
    what = "fp32 1024x1024 torch.mm, 1 thread" if device == "cpu" else f"fp32 1024x1024 torch.mm on {device}"
    ceiling: dict[str, Any] = {"gemm_flops_per_s": rate, "gemm": f"{what}, best of {len(gemms)} timings over the run",
                               "gemm_timings_flops_per_s": gemms}
    for algo in algos:
        fl = flops_per_step(algo)
        ceiling[algo] = {"flops_per_env_step": fl["total"], "flops_breakdown": fl,
                         "env_steps_per_s": rate / fl["total"]}
        for row in out[algo]:
            row["fraction_of_ceiling"] = row["env_steps_per_s"] / ceiling[algo]["env_steps_per_s"]
    out["ceiling"] = ceiling
    from symreward.rl.fused import describe_implementation

    out["implementation"] = describe_implementation(device, precision, implementation)
    return out
