"""``symreward bench``: training throughput vs this machine's arithmetic ceiling."""

from __future__ import annotations

import json
import platform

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
def bench(as_json: bool, agents_text: str, steps: int | None, repeats: int, algos: tuple[str, ...],
          device: str, precision: str, implementation: str, eval_agents: int) -> None:
    """Measure PPO and DQN training throughput (env-steps/s summed over agents, updates included),
    the fp32 GEMM rate, FLOPs per env-step, and each rate as a fraction of the ceiling
    (GEMM rate / FLOPs per env-step). The GEMM rate is the best of timings taken before every
    measurement and at the end (the machine's peak, whatever else it was doing). Then the
    periodic greedy evaluation's cost: training env-steps/s with it off and on, and the worst
    case (every evaluation episode lasting 500 steps) as a share of the training time."""
    agents = _parse_agents(agents_text)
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
            click.echo(f"measured {algo} K={row['agents']}: {row['env_steps_per_s']:,.0f} env-steps/s",
                       err=True)

    result = run_bench(agents=agents, steps=steps, repeats=repeats, algos=algos, device=device,
                       on_result=show, precision=precision, implementation=implementation,
                       eval_agents=eval_agents)
    result["machine"] = {"platform": platform.platform(), "processor": platform.processor(),
                         "torch": torch.__version__, "threads": torch.get_num_threads(),
                         "device": device}
    if as_json:
        click.echo(json.dumps(result))
        return
    c = result["ceiling"]
    impl = result["implementation"]
    click.echo(f"training: {impl['kernels']} kernels, {impl['precision']} hidden matmuls"
               + (", AMX" if impl.get("amx") == "yes" else "")
               + (f" ({impl['why']})" if "why" in impl else ""))
    for algo in algos:
        for row in result[algo]:
            click.echo(f"{algo:>4}  K={row['agents']:>4}  {row['env_steps_per_s']:>11,.0f} env-steps/s  "
                       f"{row['fraction_of_ceiling']:6.1%} of ceiling  (min {row['min']:,.0f}, "
                       f"max {row['max']:,.0f}, {row['repeats']} runs)")
    click.echo(f"fp32 GEMM: {c['gemm_flops_per_s'] / 1e9:.1f} GFLOP/s ({c['gemm']})")
    for algo in algos:
        click.echo(f"{algo}: {c[algo]['flops_per_env_step'] / 1e3:.1f} kFLOP per env-step -> ceiling "
                   f"{c[algo]['env_steps_per_s']:,.0f} env-steps/s")
    for algo, e in result.get("eval_overhead", {}).items():
        click.echo(f"{algo} eval (K={e['agents']}, {e['episodes']} episodes every {e['every']:,} "
                   f"steps): {e['env_steps_per_s_off']:,.0f} env-steps/s off, "
                   f"{e['env_steps_per_s_on']:,.0f} on ({e['measured_overhead']:+.1%}); "
                   f"worst case, 500-step episodes: {e['full_length_eval_s'] * 1e3:.1f} ms per "
                   f"evaluation = {e['full_length_overhead']:.1%} of training time")
