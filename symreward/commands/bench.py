"""``symreward bench``: training throughput on one core and on the whole machine, vs this
machine's arithmetic ceilings (the fp32 GEMM rate, and the bf16 one where the CPU has bf16
hardware). The measuring and the report are :mod:`symreward.bench.training` and
:mod:`symreward.bench.report`; this module is the command line's front."""

from __future__ import annotations

import json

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
@click.option("--implementation", type=click.Choice(["auto", "bmm", "torch"]), default="auto",
              show_default=True, help="auto: fused C kernels where they build, agent by agent "
              "where the sizes allow (AMX tiles, or fp32 FMA microkernels); bmm: the fused "
              "kernels with torch's bmm for the hidden matmuls (the path agent by agent "
              "replaces); torch: the reference torch implementation (to compare).")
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
    from symreward.bench.report import text_report
    from symreward.bench.training import describe_machine, run_bench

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
    result["machine"] = describe_machine(device)
    if as_json:
        click.echo(json.dumps(result))
    else:
        for line in text_report(result, algos):
            click.echo(line)
    if result["interrupted"]:
        raise SystemExit(130)  # what a shell reports for Ctrl-C, after printing the partial report
