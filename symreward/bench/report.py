"""What the benchmark commands print: ``symreward bench``'s report of
:func:`symreward.bench.training.run_bench` (:func:`text_report`) and ``symreward
bench-backends``' table and JSON object of :func:`symreward.bench.backends.measure_backends`
(:func:`backends_lines`, :func:`backends_record`)."""

from __future__ import annotations

import os
import statistics
from collections.abc import Sequence
from typing import Any

__all__ = ["text_report", "backends_lines", "backends_record"]


def text_report(result: dict[str, Any], algos: Sequence[str]) -> list[str]:
    """The lines ``symreward bench`` prints for ``result`` (:func:`symreward.bench.training.
    run_bench` with ``machine`` added: :func:`symreward.bench.training.describe_machine`),
    complete or cut short by Ctrl-C (``result["interrupted"]``)."""
    c = result["ceiling"]
    impl = result["implementation"]
    wm = result["whole_machine"]
    env = result.get("env", "CartPole")
    lines = [f"training: {impl['kernels']} kernels, {impl['precision']} hidden matmuls"
             + (", AMX" if impl.get("amx") == "yes" else "")
             + (f", agent by agent: {impl['agent_steps']}" if "agent_steps" in impl else "")
             + (f" ({impl['why']})" if "why" in impl else "")
             + ("" if env == "CartPole" else f"; environment {env}")]
    if result.get("interrupted"):
        lines.append("interrupted (Ctrl-C): what was measured before it follows")
    lines.append("one core (this process, 1 torch thread):")
    for algo in algos:
        for row in result[algo]:
            share = (f"{row['fraction_of_ceiling']:6.1%} of fp32 ceiling  " if c is not None
                     else "")
            lines.append(f"{algo:>4}  K={row['agents']:>4}  {row['env_steps_per_s']:>11,.0f} env-steps/s  "
                         f"{share}(min {row['min']:,.0f}, max {row['max']:,.0f}, "
                         f"{row['repeats']} runs)")
        if not result[algo]:
            lines.append(f"{algo:>4}  not measured")
    lines += _cartpole_ratio_lines(result, algos, env)
    lines += _whole_machine_lines(result, algos, wm)
    lines += _ceiling_lines(result, algos)
    for algo, e in result.get("eval_overhead", {}).items():
        lines.append(f"{algo} eval (K={e['agents']}, {e['episodes']} episodes every {e['every']:,} "
                     f"steps): {e['env_steps_per_s_off']:,.0f} env-steps/s off, "
                     f"{e['env_steps_per_s_on']:,.0f} on ({e['measured_overhead']:+.1%}); "
                     f"worst case, 500-step episodes: {e['full_length_eval_s'] * 1e3:.1f} ms per "
                     f"evaluation = {e['full_length_overhead']:.1%} of training time")
    if env != "CartPole":
        lines.append("evaluation overhead: not measured for this environment (its worst case "
                     "uses a CartPole balancing policy; run bench without --env)")
    load = result.get("machine", {}).get("load_average")
    start = wm.get("load_average_start")
    if load is not None and start is not None:
        lines.append(f"load average (1 min): {start:.2f} at the start, {load[0]:.2f} at the end "
                     f"({wm['usable_cpus']} usable CPUs; other jobs slow every figure)")
    return lines


def _ceiling_lines(result: dict[str, Any], algos: Sequence[str]) -> list[str]:
    """The GEMM rates, which precision's rate limits the path that trained, and each
    algorithm's ceiling with its best one-core row's share of it. The bf16 figures appear only
    where the bf16 rate was measured (hardware bf16); elsewhere one line says why not."""
    c = result["ceiling"]
    if c is None:
        return ["ceiling: not measured (interrupted before the first GEMM timing)"]
    bf16 = c["bf16_gemm_flops_per_s"] is not None
    impl = result["implementation"]
    lines = [f"ceiling (one core): fp32 GEMM {c['gemm_flops_per_s'] / 1e9:.1f} GFLOP/s ({c['gemm']}); "
             + (f"bf16 matmul {c['bf16_gemm_flops_per_s'] / 1e9:.1f} GFLOP/s ({c['bf16_gemm']})"
                if bf16 else f"bf16 matmul {c['bf16_gemm']}")]
    if impl["precision"] == "bf16" and bf16:
        lines.append("note: the training ran its hidden matmuls in bf16"
                     + (" on AMX tiles" if impl.get("amx") == "yes" else "")
                     + ", but 'of fp32 ceiling' compares it with the fp32 GEMM rate; the bf16 "
                       "matmul rate at the same shapes is the real limit for this path (the "
                       "default): see 'of bf16 ceiling' below")
    elif impl["precision"] == "bf16":
        lines.append("note: the training ran its hidden matmuls in bf16 without bf16 hardware "
                     "(emulated, slower than fp32); 'of fp32 ceiling' is the only ceiling given")
    elif bf16:
        lines.append("note: the training ran fp32 matmuls, so the fp32 GEMM rate is its limit; "
                     "the bf16 rate is the limit of the bf16 path (this CPU's default)")
    else:
        lines.append("note: the training ran fp32 matmuls, so the fp32 GEMM rate is its limit; "
                     "fp32 is this machine's default path (no bf16 hardware)")
    for algo in algos:
        if not result[algo]:
            continue
        a = c[algo]
        best = max(result[algo], key=lambda r: r["env_steps_per_s"])
        text = (f"{algo}: {a['flops_per_env_step'] / 1e3:.1f} kFLOP per env-step -> ceiling "
                f"{a['env_steps_per_s']:,.0f} env-steps/s at the fp32 GEMM rate")
        if bf16:
            text += (f", {a['env_steps_per_s_bf16']:,.0f} at the bf16 matmul rate (best one-core "
                     f"row, K={best['agents']}: {best['fraction_of_ceiling']:.1%} of fp32 ceiling, "
                     f"{best['fraction_of_bf16_ceiling']:.1%} of bf16 ceiling)")
        else:
            text += (f" (best one-core row, K={best['agents']}: "
                     f"{best['fraction_of_ceiling']:.1%} of fp32 ceiling)")
        lines.append(text)
    return lines


def _cartpole_ratio_lines(result: dict[str, Any], algos: Sequence[str], env: str) -> list[str]:
    """One line per one-core row of another env than CartPole: its rate as a share of
    CartPole's, measured in the same run with the same settings (none for CartPole)."""
    lines = []
    for algo in algos:
        for row in result[algo]:
            if "cartpole" not in row:
                continue
            lines.append(f"{algo:>4}  K={row['agents']:>4}  {env}: {row['ratio_to_cartpole']:.0%} "
                         f"of CartPole's {row['cartpole']['env_steps_per_s']:,.0f} env-steps/s "
                         f"(one core, same run and settings, {row['cartpole']['repeats']} runs)")
    return lines


def _whole_machine_lines(result: dict[str, Any], algos: Sequence[str],
                         wm: dict[str, Any]) -> list[str]:
    """The whole-machine block: one line per row, or one line saying why there is none."""
    if wm["processes"] < 2:
        return [f"whole machine: not measured ({wm['usable_cpus']} usable CPU"
                f"{'s' if wm['usable_cpus'] != 1 else ''}; --cpus 1, a CUDA device or K = 1 "
                "measures one core only)"]
    lines = [f"whole machine ({wm['processes']} processes on {wm['usable_cpus']} usable CPUs, 1 torch "
             "thread each, the K agents split among them; aggregate env-steps/s):"]
    for algo in algos:
        for row in result[algo]:
            w = row["whole_machine"]
            if w is None:
                lines.append(f"{algo:>4}  K={row['agents']:>4}  one agent: nothing to spread (the "
                             "one-core figure)")
                continue
            split = "+".join(map(str, w["agents_per_process"]))
            lines.append(f"{algo:>4}  K={row['agents']:>4}  {w['env_steps_per_s']:>11,.0f} env-steps/s  "
                         f"{w['speedup']:5.2f}x one core  ({w['processes']} processes: "
                         f"{split} agents; min {w['min']:,.0f}, max {w['max']:,.0f}, "
                         f"{w['repeats']} runs)")
    return lines


def backends_record(timings: Sequence[Any], *, candidates: int, phases: int, steps: int,
                    rounds: int, skipped: dict[str, str]) -> dict[str, Any]:
    """``bench-backends --json``'s object: the run's settings, the machine (usable CPUs, load)
    and every :class:`~symreward.bench.backends.BackendTiming` with its speedup over the first
    (in-process) one; ``skipped``: backend -> why it was not measured."""
    from symreward.backends import usable_cpus

    base = timings[0].evals_per_hour
    return {
        "candidates": candidates, "phases": phases, "env_steps_per_evaluation": steps,
        "rounds": rounds, "usable_cpus": usable_cpus(), "load_avg_1m": _load(),
        "backends": [dict(t.to_dict(), speedup=t.evals_per_hour / base) for t in timings],
        "skipped": skipped,
    }


def backends_lines(timings: Sequence[Any], *, candidates: int, phases: int, steps: int,
                   rounds: int, skipped: dict[str, str]) -> list[str]:
    """The lines ``bench-backends`` prints: a header, one row per backend (speedup over the
    first, in-process, one; ``same``: trained every agent as in-process did) and one line per
    skipped backend."""
    from symreward.backends import usable_cpus

    base = timings[0].evals_per_hour
    lines = [f"one generation: {candidates} candidates x {phases} PPO phases "
             f"({steps} env steps each); {usable_cpus()} usable CPUs, "
             f"load {_load():.2f}; median of {rounds} warm round(s)",
             f"{'backend':<10} {'workers':>7} {'batches':<14} {'startup s':>9} "
             f"{'cold s':>7} {'warm s':>7} {'evals/h':>9} {'steps/s':>9} {'x':>5}  same"]
    for t in timings:
        warm = statistics.median(t.generation_s) if t.generation_s else t.cold_generation_s
        same = "ref" if t.identical_to_inprocess is None else ("yes" if t.identical_to_inprocess else "NO")
        sizes = "+".join(str(s) for s in t.batch_sizes)
        lines.append(f"{t.backend:<10} {t.workers:>7} {sizes:<14} {t.startup_s:>9.2f} "
                     f"{t.cold_generation_s:>7.2f} {warm:>7.2f} {t.evals_per_hour:>9.0f} "
                     f"{t.env_steps_per_s:>9.0f} {t.evals_per_hour / base:>5.2f}  {same}")
    for name, why in skipped.items():
        lines.append(f"{name}: skipped, {why}")
    return lines


def _load() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:  # pragma: no cover
        return float("nan")
