"""``symreward evaluate``: run saved agents on gymnasium's environment, unshaped."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from symreward.training.evaluate import MAX_EVALUATION_EPISODES

__all__ = ["evaluate", "agent_folders"]


def agent_folders(path: Path) -> list[Path]:
    """``path`` itself where it is a saved agent, else its ``seed<N>`` agents (``train --save
    DIR``'s folder) in seed order; [] where neither."""
    from symreward.training.agents import AGENT_FILE

    if (path / AGENT_FILE).is_file():
        return [path]
    found = [p for p in path.glob("seed*") if p.name[4:].isdigit() and (p / AGENT_FILE).is_file()]
    return sorted(found, key=lambda p: int(p.name[4:]))


@click.command("evaluate")
@click.argument("path", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--env", "env_name", default=None,
              help="Environment to run on (default: the one each agent was trained on); "
                   "e.g. HighGravity for a CartPole agent. Observations and actions must fit.")
@click.option("--episodes", type=click.IntRange(min=1, max=MAX_EVALUATION_EPISODES), default=10,
              show_default=True, help="Episodes per agent.")
@click.option("--seed", type=click.IntRange(min=0, max=2**63 - 1), default=0, show_default=True,
              help="Seed of the first episode's reset (later episodes continue its stream).")
@click.option("--stochastic", is_flag=True,
              help="Sample actions (PPO: from the policy; DQN: epsilon-greedy at the final "
                   "exploration rate) instead of the greedy ones.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def evaluate(path: Path, env_name: str | None, episodes: int, seed: int, stochastic: bool,
             as_json: bool) -> None:
    """Run the saved agent PATH (train --save DIR writes DIR/seed<N>), or every agent in the
    folder PATH, for --episodes unshaped episodes of gymnasium's environment."""
    from symreward.training import AgentError, evaluate_agent, load_agent

    folders = agent_folders(path)
    if not folders:
        raise click.BadParameter(f"{path} holds no saved agent (train --save DIR writes "
                                 "DIR/seed<N>/agent.json)", param_hint="PATH")
    if env_name is not None:
        from symreward.envs import resolve_env

        try:
            resolve_env(env_name)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--env") from None
    rows = []
    for folder in folders:
        try:
            result = evaluate_agent(load_agent(folder), env=env_name, episodes=episodes,
                                    seed=seed, deterministic=not stochastic)
        except AgentError as exc:
            raise click.UsageError(str(exc)) from None
        rows.append({"agent": str(folder), **result.summary()})
    if as_json:
        click.echo(json.dumps({"agents": rows}))
        return
    _echo_table(rows)


def _echo_table(rows: list[dict[str, Any]]) -> None:
    first = rows[0]
    how = "stochastic" if not first["deterministic"] else "greedy"
    click.echo(f"{first['env']}, {first['episodes']} {how} episodes per agent, unshaped, "
               f"first reset seed {first['seed']}")
    width = max(len("agent"), *(len(r["agent"]) for r in rows))
    click.echo(f"{'agent':<{width}}  {'mean return':>11}  {'std':>7}  {'mean length':>11}  "
               f"{'std':>7}  solved")
    for r in rows:
        click.echo(f"{r['agent']:<{width}}  {r['mean_return']:>11.2f}  {r['std_return']:>7.2f}  "
                   f"{r['mean_length']:>11.1f}  {r['std_length']:>7.1f}  "
                   f"{'yes' if r['solved'] else 'no'}")
    measure = "length" if first["measure"] == "length" else "return"
    click.echo(f"solved: mean episode {measure} >= {first['threshold']:g} "
               f"({sum(r['solved'] for r in rows)}/{len(rows)} agents)")
