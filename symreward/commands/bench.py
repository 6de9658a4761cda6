"""``symreward bench``: training throughput on one core and on the whole machine, vs this
machine's arithmetic ceilings (the fp32 GEMM rate, and the bf16 one where the CPU has bf16
hardware)."""

from __future__ import annotations

import json
import os
import platform
from collections.abc import Sequence
from typing import Any

import click

from symreward.hyperparams import PRECISIONS


def _parse_agents(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        raise click.BadParameter(f"{text!r}: use a comma list of agent counts, e.g. 1,16,64,256",
                                 param_hint="--agents") from None
    if not values or any(v < 1 for v in values):
        raise click.BadParameter(f"{text!r}: agent counts must be >= 1", param_hint="--agents")
    return values


@click.command("bench")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--agents", "agents_text", default="1,16,64,256", show_default=True,
              help="Population sizes K to measure.")
@click.option("--steps", type=click.IntRange(min=1), default=None,
              help="Env steps per agent per measurement (default: sized to a few seconds each).")
@click.option("--repeats", type=click.IntRange(min=1), default=3, show_default=True,
              help="Measurements per (algo, K); the median is reported.")
@click.option("--algo", "algos", type=click.Choice(["ppo", "dqn"]), multiple=True,
              help="Algorithm(s) to measure (default: both).")
@click.option("--device", default="cpu", show_default=True)
@click.option("--precision", type=click.Choice(PRECISIONS), default="auto",
              show_default=True, help="Hidden-matmul precision of the fused kernels.")
@click.option("--implementation", type=click.Choice(["auto", "torch"]), default="auto",
              show_default=True, help="auto: fused C kernels where they build; torch: the "
              "reference torch implementation (to compare).")
@click.option("--eval-agents", type=click.IntRange(min=0), default=20, show_default=True,
              help="Population size at which to measure the periodic greedy evaluation's "
                   "overhead (every 5,120 steps, 5 episodes); 0 skips it.")
@click.option("--cpus", type=click.IntRange(min=1), default=None,
              help="Worker processes for the whole-machine figure (default: the usable CPUs; "
                   "1 measures one core only).")
@click.option("--env", "env", default=None, metavar="ENV",
              help="Environment to train (CartPole, MountainCar-v0, Acrobot-v1, or a gymnasium "
                   "id, e.g. gym:Acrobot-v1 for the adapter path; default CartPole), with the "
                   "same default hyperparameters; other than CartPole, "
                   "CartPole is measured in the same run for the ratio (the evaluation overhead "
                   "is CartPole's only).")
def bench(as_json: bool, agents_text: str, steps: int | None, repeats: int, algos: tuple[str, ...],
          device: str, precision: str, implementation: str, eval_agents: int,
          cpus: int | None, env: str | None) -> None:
    """Measure PPO and DQN training throughput (env-steps/s summed over agents, updates included)
    on one core (this process, one torch thread) and on the whole machine (the same training,
    the K agents split over one worker process per usable CPU, aggregate env-steps/s); the fp32
    GEMM rate (and the bf16 one where the CPU multiplies bf16 in hardware: AMX-BF16 or
    AVX512-BF16; elsewhere bf16 is emulated and the default path is fp32), FLOPs per env-step,
    and each one-core rate as a fraction of the ceilings (GEMM rate / FLOPs per env-step). The
    GEMM rates are the best of short timing windows taken before every measurement and at the
    end (the machine's peak, whatever else it was doing). Ctrl-C prints what was measured so
    far (exit status 130).
    Then the periodic greedy evaluation's cost: training env-steps/s with it off and on, and the
    worst case (every evaluation episode lasting 500 steps) as a share of the training time.
    With ``--env`` another environment: the same report for it, and its one-core rates as a
    share of CartPole's, measured in the same run."""
    agents = _parse_agents(agents_text)
    if env is not None:
        from symreward.envs.spec import env_spec

        try:
            env = env_spec(env).name
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--env") from None
    import torch

    if device.startswith("cuda") and not torch.cuda.is_available():
        raise click.BadParameter("CUDA is not available on this machine", param_hint="--device")
    torch.set_num_threads(1)
    from symreward.rl.bench import run_bench

    algos = algos or ("ppo", "dqn")
    if steps is not None and "ppo" in algos and steps < 1024:
        raise click.BadParameter("PPO needs at least 1024 steps per agent (two rollouts)", param_hint="--steps")

    def show(algo: str, row: dict) -> None:
        if not as_json:
            whole = row["whole_machine"]
            click.echo(f"measured {algo} K={row['agents']}: {row['env_steps_per_s']:,.0f} env-steps/s "
                       "on one core" + (f", {whole['env_steps_per_s']:,.0f} on "
                                        f"{whole['processes']} processes" if whole else ""),
                       err=True)

    result = run_bench(agents=agents, steps=steps, repeats=repeats, algos=algos, device=device,
                       on_result=show, precision=precision, implementation=implementation,
                       eval_agents=eval_agents, cpus=cpus, env=env)
    result["machine"] = {"platform": platform.platform(), "processor": platform.processor(),
                         "torch": torch.__version__, "threads": torch.get_num_threads(),
                         "device": device, "load_average": _load_averages()}
    if as_json:
        click.echo(json.dumps(result))
    else:
        for line in text_report(result, algos):
            click.echo(line)
    if result["interrupted"]:
        raise SystemExit(130)  # what a shell reports for Ctrl-C, after printing the partial report


def _load_averages() -> list[float] | None:
    """The 1-, 5- and 15-minute load averages now (None where the system has none)."""
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def text_report(result: dict[str, Any], algos: Sequence[str]) -> list[str]:
    """The lines ``symreward bench`` prints for ``result`` (:func:`symreward.rl.bench.run_bench`
    with ``machine`` added), complete or cut short by Ctrl-C (``result["interrupted"]``)."""
    c = result["ceiling"]
    impl = result["implementation"]
    wm = result["whole_machine"]
    env = result.get("env", "CartPole")
    lines = [f"training: {impl['kernels']} kernels, {impl['precision']} hidden matmuls"
             + (", AMX" if impl.get("amx") == "yes" else "")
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
