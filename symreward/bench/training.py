"""Training-throughput measurements against this machine's arithmetic ceiling."""

from __future__ import annotations

import contextlib
import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import torch

from symreward.bench.flops import dqn_flops_per_step, ppo_flops_per_step
from symreward.bench.parallel import machine_pool, processes_for
from symreward.bench.workload import bench_agents, bench_config
from symreward.provenance import cpu_has_bf16_matmul
from symreward.rl.config import DQNConfig, EvalConfig, PPOConfig

__all__ = ["gemm_rate", "bf16_gemm_hardware", "training_rate", "default_steps", "bench_config", "eval_overhead",
           "full_length_eval_time", "bench_agents", "run_bench", "describe_machine"]


def gemm_rate(*, n: int = 1024, windows: int = 5, window_s: float = 0.05, device: str = "cpu",
              dtype: torch.dtype = torch.float32) -> float:
    """Peak GEMM rate (FLOP/s) of ``n x n @ n x n`` in ``dtype`` (fp32, or bf16: what the fused
    kernels' AMX matmuls run in): the best of ``windows`` timing windows, each running products
    until ``window_s`` seconds have passed (at least one).

    Bounded in time whatever the CPU: one warm-up product plus ``windows`` windows, each
    ``window_s`` or one product long, whichever is longer (fp32 1024^3 takes ~25 ms on one
    AVX2 core, so ~0.3 s in all). Call it in bf16 only where :func:`bf16_gemm_hardware` says
    so: emulated bf16 is ~100x slower than fp32 (~2 s a product on AVX2).

    The best, not the median: on a shared machine other work only ever slows a timing down, so
    the fastest one is the closest to what the hardware can do (and the ceiling stays high)."""
    if windows < 1 or window_s <= 0:
        raise ValueError("gemm_rate needs windows >= 1 and window_s > 0")
    a = torch.randn(n, n, device=device).to(dtype)
    b = torch.randn(n, n, device=device).to(dtype)
    out = torch.empty(n, n, device=device, dtype=dtype)
    torch.mm(a, b, out=out)
    rates = []
    for _ in range(windows):
        _sync(device)
        t = time.perf_counter()
        products, elapsed = 0, 0.0
        while products == 0 or elapsed < window_s:
            torch.mm(a, b, out=out)
            _sync(device)
            products += 1
            elapsed = time.perf_counter() - t
        rates.append(2.0 * n ** 3 * products / elapsed)
    return max(rates)


def bf16_gemm_hardware(device: str = "cpu") -> tuple[bool, str]:
    """Whether ``device`` multiplies bf16 matrices in hardware, and why (one phrase): on the
    CPU, AMX-BF16 or AVX512-BF16 (what precision "auto" resolves to bf16 for); on CUDA, what
    torch reports. Without it bf16 matmuls are emulated, slower than fp32, and the fused
    kernels' default path is fp32, so a bf16 ceiling would describe no path anyone runs."""
    if str(device).startswith("cuda"):
        ok = torch.cuda.is_bf16_supported()
        return ok, "the GPU supports bf16" if ok else "the GPU does not support bf16"
    if cpu_has_bf16_matmul():
        return True, "the CPU has bf16 matrix instructions (AMX-BF16 or AVX512-BF16)"
    return False, ("the CPU has no bf16 matrix instructions (AMX-BF16, AVX512-BF16): bf16 "
                   "matmuls are emulated there and slower than fp32, so the default path is fp32")


def _sync(device: str) -> None:
    if str(device).startswith("cuda"):
        torch.cuda.synchronize()


def default_steps(algo: str, agents: int) -> int:
    """Per-agent steps so one measurement takes a few seconds here: 1M/K env-steps in total,
    at least 5 PPO updates (2,560) and at most 20,480 per agent."""
    per = max(2560, min(20480, (1 << 20) // (4 * agents)))
    if algo == "ppo":
        per = (per // 512) * 512
    return per


def training_rate(algo: str, agents: int, steps: int, *, device: str = "cpu",
                  train: Callable[..., Any] | None = None, precision: str = "auto",
                  implementation: str = "auto", eval_config: EvalConfig | None = None,
                  env: str | None = None) -> float:
    """Env-steps per second summed over ``agents`` (updates and, with ``eval_config``, the
    periodic evaluations included), measured between the first and the last progress report,
    so setup (env, init) is left out. ``env``: the environment (None: CartPole), trained with
    the same default hyperparameters, so only the env and the network's input and output
    widths differ."""
    from symreward.rl.population import train_population

    train = train_population if train is None else train
    stamps: list[tuple[float, int]] = []

    def progress(done: int, total: int) -> None:
        _sync(device)
        stamps.append((time.perf_counter(), done))

    specs = bench_agents(0, agents, env)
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


def flops_per_step(algo: str, env: str | None = None) -> dict[str, float]:
    """Matmul FLOPs per agent env-step of the default networks (see symreward.bench.flops) with
    ``env``'s observation and action widths (None: CartPole's)."""
    sizes: dict[str, int] = {}
    if env is not None:
        from symreward.envs.spec import env_spec

        spec = env_spec(env)
        sizes = {"obs_dim": spec.obs_dim, "n_actions": spec.num_actions}
    if algo == "ppo":
        return ppo_flops_per_step(PPOConfig(), **sizes)
    return dqn_flops_per_step(DQNConfig(), **sizes)


def _gemm_rates(device: str, bf16: bool) -> tuple[float, float | None]:
    """One fp32 :func:`gemm_rate` timing and, where ``bf16`` (the hardware has it), one bf16
    timing right after it (None otherwise)."""
    return (gemm_rate(device=device),
            gemm_rate(device=device, dtype=torch.bfloat16) if bf16 else None)


def _median_row(rates: Sequence[float]) -> dict[str, Any]:
    return {"env_steps_per_s": statistics.median(rates), "min": min(rates), "max": max(rates),
            "repeats": len(rates)}


def _load_average() -> float | None:
    try:
        return os.getloadavg()[0]
    except OSError:  # not available on this system
        return None


def run_bench(*, agents: Sequence[int], steps: int | None, repeats: int, algos: Sequence[str],
              device: str = "cpu", on_result: Callable[[str, dict[str, Any]], None] | None = None,
              precision: str = "auto", implementation: str = "auto",
              eval_agents: int = 20, cpus: int | None = None,
              env: str | None = None) -> dict[str, Any]:
    """Full benchmark: each (algo, K) ``repeats`` times (medians reported), with the fp32 GEMM
    rate (and the bf16 one, where the hardware multiplies bf16: :func:`bf16_gemm_hardware`)
    measured before every row and once more at the end. The ceilings use the best rates seen
    over the whole run, so a slow phase of a shared machine cannot lower them (and raise the
    fractions); ``on_result`` gets each row as it is measured, without its fractions.
    ``out["bf16"]`` says whether the bf16 rate was measured and why (``measured``, ``why``).

    Each row is the one-core figure (this process, one torch thread) and, on the CPU with
    ``cpus`` > 1 (default: the usable CPUs), the whole-machine figure under
    ``row["whole_machine"]``: the same training with the K agents split over ``min(cpus, K)``
    worker processes, aggregate env-steps/s (:mod:`symreward.bench.parallel`), or None
    where K = 1; ``out["whole_machine"]`` holds the usable CPUs, ``cpus``, the processes
    started and the 1-minute load average at the start and the end (None where the system has
    none). One-core and whole-machine measurements alternate, so a shared machine's drift hits
    both. With ``eval_agents`` > 0, also the periodic evaluation's overhead at that
    population size (see :func:`eval_overhead`), under ``out["eval_overhead"][algo]``.

    ``env`` (None: CartPole): the environment every row trains (its default physics, the same
    default hyperparameters); other than CartPole, each row also carries CartPole's one-core
    figure measured in the same run, each repeat right after the env's, with the same settings
    (``row["cartpole"]``, and ``row["ratio_to_cartpole"]`` of the medians), and the
    evaluation overhead, whose worst case uses a CartPole balancing policy, is skipped
    (``out["eval_overhead"]`` absent). ``out["env"]`` names the environment.

    Ctrl-C (KeyboardInterrupt) stops the measuring and returns what was measured so far, with
    ``out["interrupted"] = True``: the rows finished, the ceiling from the GEMM timings taken
    (None if there were none) and no evaluation overhead."""
    from symreward.backends import usable_cpus
    from symreward.envs.spec import env_spec

    # None: the default environment, CartPole, the one the other environments' rows are
    # measured against (a name of it, a variant's too, measures it as None does)
    env = None if env is None else env_spec(env).stored_name()

    usable = usable_cpus()
    cpus = usable if cpus is None else cpus
    spread = cpus > 1 and str(device) == "cpu" and max(agents) > 1
    processes = processes_for(agents, cpus) if spread else 1
    bf16, why = bf16_gemm_hardware(device)
    out: dict[str, Any] = {"env": "CartPole" if env is None else env,
                           "bf16": {"measured": bf16, "why": why}, "interrupted": False,
                           "whole_machine": {"usable_cpus": usable, "cpus": cpus,
                                             "processes": processes,
                                             "load_average_start": _load_average()}}
    out.update({algo: [] for algo in algos})
    gemms: list[tuple[float, float | None]] = []
    try:
        _measure(out, gemms, agents=agents, steps=steps, repeats=repeats, algos=algos,
                 device=device, on_result=on_result, precision=precision,
                 implementation=implementation, eval_agents=eval_agents, env=env, bf16=bf16,
                 processes=processes if spread else None)
    except KeyboardInterrupt:
        out["interrupted"] = True
        out.pop("eval_overhead", None)
    out["ceiling"] = _ceiling(gemms, device, algos, out, env) if gemms else None
    from symreward.rl.fused import describe_implementation

    out["implementation"] = describe_implementation(device, precision, implementation, env=env)
    out["whole_machine"]["load_average_end"] = _load_average()
    return out


def _measure(out: dict[str, Any], gemms: list[tuple[float, float | None]], *,
             agents: Sequence[int], steps: int | None, repeats: int, algos: Sequence[str],
             device: str, on_result: Callable[[str, dict[str, Any]], None] | None,
             precision: str, implementation: str, eval_agents: int, env: str | None,
             bf16: bool, processes: int | None) -> None:
    """The measurements of :func:`run_bench`, each put into ``out`` (the rows, the evaluation
    overhead) and ``gemms`` (the GEMM timings) as soon as it is taken, so that an interruption
    keeps what was measured. ``processes``: the whole machine's worker processes (None: no
    whole-machine figures)."""
    gemms.append(_gemm_rates(device, bf16))
    with contextlib.ExitStack() as stack:
        pool = stack.enter_context(machine_pool(processes)) if processes is not None else None
        for algo in algos:
            for k in agents:
                gemms.append(_gemm_rates(device, bf16))
                n = steps if steps is not None else default_steps(algo, k)
                row = _measure_row(algo, k, n, repeats, device=device, env=env, pool=pool,
                                   precision=precision, implementation=implementation)
                out[algo].append(row)
                if on_result is not None:
                    on_result(algo, row)
    gemms.append(_gemm_rates(device, bf16))
    if eval_agents > 0 and env is None:
        out["eval_overhead"] = {
            algo: eval_overhead(algo, eval_agents,
                                steps if steps is not None else default_steps(algo, eval_agents),
                                device=device, precision=precision,
                                implementation=implementation, repeats=repeats)
            for algo in algos}


def _measure_row(algo: str, k: int, n: int, repeats: int, *, device: str, env: str | None,
                 pool: Any, precision: str, implementation: str) -> dict[str, Any]:
    """One (algo, K) row of :func:`run_bench`: ``repeats`` one-core measurements, each followed
    by CartPole's (``env`` other than CartPole) and the whole machine's (``pool``, K > 1)."""
    opts = dict(precision=precision, implementation=implementation)
    ones, wholes, shares, cartpole = [], [], [1], []
    for _ in range(repeats):
        ones.append(training_rate(algo, k, n, device=device, env=env, **opts))
        if env is not None:
            cartpole.append(training_rate(algo, k, n, device=device, **opts))
        if pool is not None and k > 1:
            rate, shares = pool.training_rate(algo, k, n, env=env, **opts)
            wholes.append(rate)
    row = {"agents": k, **_median_row(ones), "steps_per_agent": n}
    if cartpole:
        row["cartpole"] = _median_row(cartpole)
        row["ratio_to_cartpole"] = row["env_steps_per_s"] / row["cartpole"]["env_steps_per_s"]
    row["whole_machine"] = None
    if wholes:
        whole = _median_row(wholes)
        whole.update(processes=len(shares), agents_per_process=shares,
                     speedup=whole["env_steps_per_s"] / row["env_steps_per_s"])
        row["whole_machine"] = whole
    return row


def _ceiling(gemms: Sequence[tuple[float, float | None]], device: str, algos: Sequence[str],
             out: dict[str, Any], env: str | None = None) -> dict[str, Any]:
    """The ceilings from the best fp32 (and, where measured, bf16) GEMM timings, and each row's
    fractions of them (written into the rows of ``out``). Without bf16 timings the bf16 keys
    are None and the rows carry no ``fraction_of_bf16_ceiling``."""
    fp32 = [g[0] for g in gemms]
    bf16 = [g[1] for g in gemms if g[1] is not None]
    where = "1 thread" if device == "cpu" else f"on {device}"
    best = f"best of {len(gemms)} timings over the run"
    ceiling: dict[str, Any] = {
        "gemm_flops_per_s": max(fp32), "gemm": f"fp32 1024x1024 torch.mm, {where}, {best}",
        "gemm_timings_flops_per_s": fp32,
        "bf16_gemm_flops_per_s": max(bf16) if bf16 else None,
        "bf16_gemm": (f"bf16 1024x1024 torch.mm, {where}, {best}" if bf16
                      else f"not measured: {out['bf16']['why']}"),
        "bf16_gemm_timings_flops_per_s": bf16}
    for algo in algos:
        fl = flops_per_step(algo, env)
        ceiling[algo] = {"flops_per_env_step": fl["total"], "flops_breakdown": fl,
                         "env_steps_per_s": max(fp32) / fl["total"],
                         "env_steps_per_s_bf16": max(bf16) / fl["total"] if bf16 else None}
        for row in out[algo]:
            row["fraction_of_ceiling"] = row["env_steps_per_s"] / ceiling[algo]["env_steps_per_s"]
            if bf16:
                row["fraction_of_bf16_ceiling"] = (row["env_steps_per_s"]
                                                   / ceiling[algo]["env_steps_per_s_bf16"])
    return ceiling


def describe_machine(device: str) -> dict[str, Any]:
    """What ``symreward bench`` adds to a :func:`run_bench` result as ``machine``: the platform,
    the processor, torch's version and intra-op threads, ``device`` and the 1-, 5- and
    15-minute load averages now (None where the system has none)."""
    return {"platform": platform.platform(), "processor": platform.processor(),
            "torch": torch.__version__, "threads": torch.get_num_threads(),
            "device": device, "load_average": _load_averages()}


def _load_averages() -> list[float] | None:
    """The 1-, 5- and 15-minute load averages now (None where the system has none)."""
    try:
        return list(os.getloadavg())
    except OSError:
        return None
