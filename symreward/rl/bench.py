"""Training-throughput measurements against this machine's arithmetic ceiling."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import torch

from symreward.hyperparams import build_rl_config
from symreward.rl.config import AgentSpec, DQNConfig, EvalConfig, PPOConfig
from symreward.rl.flops import dqn_flops_per_step, ppo_flops_per_step

__all__ = ["gemm_rate", "training_rate", "default_steps", "bench_config", "eval_overhead",
           "full_length_eval_time"]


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


def bench_config(algo: str, steps: int, precision: str = "auto",
                 eval_config: EvalConfig | None = None) -> PPOConfig | DQNConfig:
    """Default hyperparameters with ``steps`` per agent; DQN learns from the first chunk on, so
    the whole measurement is in its steady state (rollout + a train every 10 steps)."""
    overrides: dict[str, Any] = {"precision": precision}
    if algo == "dqn":
        overrides["learning_starts"] = 0
    return build_rl_config(algo, total_timesteps=steps, eval=eval_config, **overrides)


def default_steps(algo: str, agents: int) -> int:
    """Per-agent steps so one measurement takes a few seconds here: 1M/K env-steps in total,
    at least 5 PPO updates (2,560) and at most 20,480 per agent."""
    per = max(2560, min(20480, (1 << 20) // (4 * agents)))
    if algo == "ppo":
        per = (per // 512) * 512
    return per


def training_rate(algo: str, agents: int, steps: int, *, device: str = "cpu",
                  train: Callable[..., Any] | None = None, precision: str = "auto",
                  implementation: str = "auto", eval_config: EvalConfig | None = None) -> float:
    """Env-steps per second summed over ``agents`` (updates and, with ``eval_config``, the
    periodic evaluations included), measured between the first and the last progress report,
    so setup (env, init) is left out."""
    from symreward.rl.population import train_population

    train = train_population if train is None else train
    stamps: list[tuple[float, int]] = []

    def progress(done: int, total: int) -> None:
        _sync(device)
        stamps.append((time.perf_counter(), done))

    specs = [AgentSpec(seed=s) for s in range(agents)]
    kwargs = {} if implementation == "auto" else {"implementation": implementation}
    train(algo, specs, config=bench_config(algo, steps, precision, eval_config), device=device,
          progress=progress, **kwargs)
    (t0, d0), (t1, d1) = stamps[0], stamps[-1]
    if t1 <= t0 or d1 <= d0:
        raise ValueError("measurement too short: raise --steps")
    return agents * (d1 - d0) / (t1 - t0)


def _balancing_net(algo: str, agents: int, device: str) -> Any:
    """A population whose every policy balances the pole for 500 steps from CartPole's start
    states: action 1 iff theta + 0.5 omega + 0.01 v > 0, carried through the hidden layers by
    two units (one per sign), so tanh and ReLU networks alike act on it."""
    from symreward.rl.network import StackedMLP

    ppo = algo == "ppo"
    net = StackedMLP(2 * agents if ppo else agents, (4, 64, 64, 2),
                     activation="tanh" if ppo else "relu", device=device)
    s = torch.tensor([0.01, 1.0, 0.5], device=device)  # v, theta, omega
    with torch.no_grad():
        net.flat.zero_()
        w1, w2, w3 = net.weights
        w1[:, 1:, 0], w1[:, 1:, 1] = 5 * s, -5 * s
        w2[:, 0, 0] = w2[:, 1, 1] = 5.0
        w3[:, 0, 1] = w3[:, 1, 0] = 1.0
    return net


def full_length_eval_time(algo: str, agents: int, *, episodes: int = 5, device: str = "cpu",
                          precision: str = "auto", implementation: str = "auto",
                          repeats: int = 3) -> float:
    """Seconds one periodic evaluation of ``agents`` agents takes when every episode lasts the
    full 500 steps (the worst case, reached once policies are good): the fastest of
    ``repeats``, with the trainers' own evaluation code (fused rollout kernel where they use
    it)."""
    from symreward.envs.params import CartPoleParams
    from symreward.rl.evaluation import PeriodicEvaluator, greedy_rollout_of
    from symreward.rl.fused import check_implementation, make_fused_trainer

    net = _balancing_net(algo, agents, device)
    npa = 2 if algo == "ppo" else 1
    fused = (make_fused_trainer(net, nets_per_agent=npa, precision=precision, eps=1e-8)
             if check_implementation(implementation) else None)
    evaluator = PeriodicEvaluator(range(agents), [CartPoleParams()] * agents,
                                  EvalConfig(episodes=episodes),
                                  greedy_rollout_of(net, fused, first=0, step=npa), device=device)
    times = []
    with torch.inference_mode():
        for i in range(repeats + 1):  # the first call warms up
            t = time.perf_counter()
            evaluator.evaluate(i)
            times.append(time.perf_counter() - t)
    if not (evaluator.curves()[0].lengths == 500).all():  # pragma: no cover - a broken controller
        raise RuntimeError("the balancing policy did not last 500 steps")
    return min(times[1:])


def eval_overhead(algo: str, agents: int, steps: int, *, device: str = "cpu",
                  precision: str = "auto", implementation: str = "auto", repeats: int = 3,
                  eval_config: EvalConfig | None = None) -> dict[str, Any]:
    """What periodic evaluation (default: every 5,120 steps, 5 episodes) costs ``agents``
    agents: training env-steps/s without and with it over ``steps`` per agent (medians of
    ``repeats``; young policies end their episodes early, so this is the cheap case), and the
    worst case, every evaluation episode lasting 500 steps: one such evaluation's time against
    the training time of ``every`` env steps. Overheads are fractions of the training time."""
    cfg = eval_config or EvalConfig()
    opts = dict(device=device, precision=precision, implementation=implementation)
    offs, ons = [], []
    for _ in range(repeats):  # off and on in pairs, so a shared machine's drift hits both
        offs.append(training_rate(algo, agents, steps, **opts))
        ons.append(training_rate(algo, agents, steps, eval_config=cfg, **opts))
    off, on = statistics.median(offs), statistics.median(ons)
    worst_s = full_length_eval_time(algo, agents, episodes=cfg.episodes, repeats=repeats, **opts)
    train_s = cfg.every * agents / off
    return {"agents": agents, "every": cfg.every, "episodes": cfg.episodes,
            "steps_per_agent": steps, "repeats": repeats, "env_steps_per_s_off": off,
            "env_steps_per_s_on": on,
            "measured_overhead": statistics.median(a / b - 1.0 for a, b in zip(offs, ons)),
            "full_length_eval_s": worst_s, "train_s_per_interval": train_s,
            "full_length_overhead": worst_s / train_s}


def flops_per_step(algo: str) -> dict[str, float]:
    """Matmul FLOPs per agent env-step of the default networks (see symreward.rl.flops)."""
    return ppo_flops_per_step(PPOConfig()) if algo == "ppo" else dqn_flops_per_step(DQNConfig())


def run_bench(*, agents: Sequence[int], steps: int | None, repeats: int, algos: Sequence[str],
              device: str = "cpu", on_result: Callable[[str, dict[str, Any]], None] | None = None,
              precision: str = "auto", implementation: str = "auto",
              eval_agents: int = 20) -> dict[str, Any]:
    """Full benchmark: each (algo, K) ``repeats`` times (medians reported), with the GEMM rate
    measured before every row and once more at the end. The ceiling uses the best GEMM rate seen
    over the whole run, so a slow phase of a shared machine cannot lower it (and raise the
    fractions); ``on_result`` gets each row as it is measured, without its fraction. With
    ``eval_agents`` > 0, also the periodic evaluation's overhead at that population size (see
    :func:`eval_overhead`), under ``out["eval_overhead"][algo]``."""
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
    if eval_agents > 0:
        out["eval_overhead"] = {
            algo: eval_overhead(algo, eval_agents,
                                steps if steps is not None else default_steps(algo, eval_agents),
                                device=device, precision=precision,
                                implementation=implementation, repeats=repeats)
            for algo in algos}
    from symreward.rl.fused import describe_implementation

    out["implementation"] = describe_implementation(device, precision, implementation)
    return out
