"""Issue 24, section 2: our unshaped PPO and DQN at the RL Zoo's settings and budgets against the
scores the Zoo publishes for its own agents.

Input: the run directories ``symreward train --env E --algo A --seeds 0-9 --steps N
--eval-every N --eval-episodes 100 --out DIR/E_A`` wrote (one greedy evaluation of 100
episodes per seed at the end of training; see ``artifacts/reproduce.sh``'s zoo stage).

    python artifacts/zoo_table.py DIR [--out artifacts/zoo]

prints the table and, with ``--out``, writes ``table.md`` and ``summary.json`` (per seed the
mean return of its 100 episodes, the configs' provenance). ``--sb3 FILE ...``: outputs of
``artifacts/zoo_sb3.py`` (Stable-Baselines3's own DQN at the same settings on this machine),
tabled beside ours in ``sb3.md``.

The Zoo's figures: ``benchmark.md`` of DLR-RM/rl-baselines3-zoo (snapshot of 2026-04-23,
version 2.9.0a2), one trained agent per entry evaluated deterministically over about 150,000
steps (``mean_reward`` +- ``std_reward`` over its episodes).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

#: (env, algo) -> (mean_reward, std_reward, n_timesteps, eval_episodes) from the Zoo's
#: benchmark.md rows "dqn Acrobot-v1", "dqn MountainCar-v0", "ppo Acrobot-v1", "ppo MountainCar-v0".
ZOO = {
    ("Acrobot-v1", "dqn"): (-76.639, 11.752, 100_000, 1932),
    ("MountainCar-v0", "dqn"): (-100.849, 9.925, 120_000, 1487),
    ("Acrobot-v1", "ppo"): (-73.506, 18.201, 1_000_000, 2013),
    ("MountainCar-v0", "ppo"): (-110.423, 19.473, 1_000_000, 1358),
}
#: gymnasium's reward_threshold of each environment.
THRESHOLD = {"Acrobot-v1": -100.0, "MountainCar-v0": -110.0}


def cell(folder: Path) -> dict[str, Any]:
    """One run directory: per seed the mean and std of its final evaluation's returns."""
    config = json.loads((folder / "config.json").read_text())
    curves = np.load(folder / "curves.npz")
    seeds = []
    for seed in config["seeds"]:
        returns = curves[f"seed{seed}_eval_returns"][-1]  # (episodes,) the last evaluation
        step = int(curves[f"seed{seed}_eval_steps"][-1])
        seeds.append({"seed": seed, "step": step, "mean_return": float(returns.mean()),
                      "std_return": float(returns.std()), "episodes": int(returns.size)})
    return {"env": config["env"], "algo": config["algo"], "steps": config["config"]["total_timesteps"],
            "seeds": seeds, "wall_time_s": config["wall_time_s"], "versions": config["versions"],
            "implementation": config["implementation"], "config": config["config"]}


def seed_figures(env: str, algo: str, seeds: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures of one cell's per-seed mean returns (``seeds``: dicts with
    ``mean_return``) against the Zoo's agent and gymnasium's threshold."""
    means = np.array([s["mean_return"] for s in seeds])
    zoo_mean, zoo_std, _, _ = ZOO[(env, algo)]
    return {"median": float(np.median(means)), "mean": float(means.mean()),
            "min": float(means.min()), "max": float(means.max()), "seeds": int(means.size),
            "within_zoo": int(np.sum(means >= zoo_mean - zoo_std)),
            "solved": int(np.sum(means >= THRESHOLD[env])), "threshold": THRESHOLD[env]}


def row(c: dict[str, Any]) -> dict[str, Any]:
    zoo_mean, zoo_std, zoo_steps, _ = ZOO[(c["env"], c["algo"])]
    return {"env": c["env"], "algo": c["algo"], "steps": c["steps"], "zoo_steps": zoo_steps,
            "zoo": f"{zoo_mean:.1f} +- {zoo_std:.1f}",
            **seed_figures(c["env"], c["algo"], c["seeds"]), "wall_time_s": c["wall_time_s"]}


def markdown(rows: list[dict[str, Any]]) -> str:
    out = ["| env | algo | steps | Zoo's agent (mean +- std) | ours: median seed (min, max) | "
           "seeds within the Zoo's mean - 1 std | seeds at gymnasium's threshold | wall time |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['env']} | {r['algo']} | {r['steps']:,} | {r['zoo']} | "
                   f"{r['median']:.1f} ({r['min']:.1f}, {r['max']:.1f}) | "
                   f"{r['within_zoo']}/{r['seeds']} | {r['solved']}/{r['seeds']} "
                   f"(>= {r['threshold']:g}) | {r['wall_time_s']:.0f} s |")
    return "\n".join(out) + "\n"


def sb3_row(path: Path) -> dict[str, Any]:
    """A row of :func:`row`'s figures from an ``artifacts/zoo_sb3.py`` output: Stable-Baselines3's
    own DQN at the same settings, per seed the mean of 100 deterministic episodes."""
    data = json.loads(path.read_text())
    return {"env": data["env"], "algo": data["algo"], "library": "stable-baselines3 "
            + data["versions"]["stable-baselines3"], "steps": data["seeds"][0]["steps"],
            **seed_figures(data["env"], data["algo"], data["seeds"]),
            "per_seed": [s["mean_return"] for s in data["seeds"]]}


#: what sets each kind of row of sb3.md apart
OURS = "symreward (its MSE TD loss, no clipping: the env layer)"
OURS_SB3_LIKE = "symreward with SB3's smooth L1 TD loss and clipping at norm 10"


def sb3_markdown(ours: list[dict[str, Any]], sb3: list[dict[str, Any]],
                 sb3_like: list[dict[str, Any]] = ()) -> str:
    """Ours (and ours with SB3's loss and clipping) beside Stable-Baselines3's at the same
    settings, for the cells SB3 was run on."""
    out = ["| env | algo | trainer | seeds | median seed (min, max) | "
           "seeds within the Zoo's mean - 1 std | seeds at gymnasium's threshold |",
           "|---|---|---|---|---|---|---|"]
    for s in sb3:
        cell = (s["env"], s["algo"])
        named = ([(o, OURS) for o in ours if (o["env"], o["algo"]) == cell]
                 + [(o, OURS_SB3_LIKE) for o in sb3_like if (o["env"], o["algo"]) == cell]
                 + [(s, s["library"])])
        for r, name in named:
            out.append(f"| {r['env']} | {r['algo']} | {name} | {r['seeds']} | "
                       f"{r['median']:.1f} ({r['min']:.1f}, {r['max']:.1f}) | "
                       f"{r['within_zoo']}/{r['seeds']} | {r['solved']}/{r['seeds']} |")
    return "\n".join(out) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--commit", default=None,
                        help="the commit the runs were made with (recorded in summary.json)")
    parser.add_argument("--sb3", type=Path, nargs="*", default=[],
                        help="artifacts/zoo_sb3.py outputs: SB3's own runs, tabled beside ours "
                             "(sb3.md)")
    parser.add_argument("--sb3-like", type=Path, nargs="*", default=[],
                        help="run directories of ours trained with SB3's DQN loss and clipping "
                             "(--set training.dqn.td_loss=smooth_l1 --set "
                             "training.dqn.max_grad_norm=10), tabled in sb3.md")
    parser.add_argument("--sb3-like-commit", default=None,
                        help="the commit the --sb3-like runs were made with")
    args = parser.parse_args()
    cells = [cell(args.runs / f"{env}_{algo}") for env, algo in ZOO
             if (args.runs / f"{env}_{algo}" / "config.json").exists()]
    rows = [row(c) for c in cells]
    text = markdown(rows)
    print(text, end="")
    sb3 = [sb3_row(p) for p in args.sb3]
    sb3_like = [row(cell(d)) for d in args.sb3_like]
    if sb3:
        print(sb3_markdown(rows, sb3, sb3_like), end="")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "table.md").write_text(text)
        if sb3:
            (args.out / "sb3.md").write_text(sb3_markdown(rows, sb3, sb3_like))
        (args.out / "summary.json").write_text(json.dumps(
            {"source": "rl-baselines3-zoo benchmark.md (2026-04-23, 2.9.0a2)",
             "commit": args.commit, "rows": rows, "sb3_rows": sb3, "sb3_like_rows": sb3_like,
             "sb3_like_commit": args.sb3_like_commit,
             "cells": cells}, indent=1) + "\n")


if __name__ == "__main__":
    main()
