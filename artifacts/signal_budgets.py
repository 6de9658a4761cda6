"""Issue 24, section 3: the smallest fitness budget at which the fitness tells the manual
baseline from no shaping, per environment and algorithm, by measurement.

For each cell of experiment D (MountainCar-v0 and Acrobot-v1; PPO and DQN with the RL Zoo's
settings, D's phase lengths and final budgets) it trains no shaping and the manual baseline once
for the cell's whole final budget on ``--seeds`` seeds, the same seeds for both arms. With
``fitness.schedule = "final"`` (D's) a fitness run of P phases is the first P phases of that
training, so every budget's fitness is read off the one training: for P = 1, 2, 4, ... phases
up to the final budget, per arm the seeds whose curve sits at the floor, and per seed the
paired difference of curve scores (manual - none, :func:`symreward.search.paired.curve_score`).
A budget *tells them apart* where not every curve sits at the floor and the mean paired
difference is more than two standard errors from 0.

    python artifacts/signal_budgets.py --out artifacts/signal_budgets [--seeds 5]

writes ``budgets.json`` (every budget's figures, the resolved configs, seeds and package
versions) and ``budgets.md`` (one table).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

CELLS = [("MountainCar-v0", "ppo"), ("MountainCar-v0", "dqn"), ("Acrobot-v1", "ppo"),
         ("Acrobot-v1", "dqn")]


def cell_config(env: str, algo: str) -> Any:
    """D's search config of one cell, with one phase so the training is the final budget's."""
    from symreward.config import load_config
    from symreward.experiments.definitions import load_experiment

    exp = load_experiment("D")
    options: dict[str, Any] = {"env": env, "training.algo": algo,
                               "training.final_steps": exp.final_budget[algo][env]}
    options.update(exp.search_env.get(env, {}))
    return load_config(options=options)


def measure_cell(env: str, algo: str, seeds: list[int]) -> dict[str, Any]:
    """Train both arms for the final budget and read every doubling budget off them."""
    from symreward.backends.inprocess import TrainingEvaluator
    from symreward.backends.jobs import TrainJob
    from symreward.config import to_dict
    from symreward.envs.spec import env_spec
    from symreward.fitness import compute_fitness
    from symreward.search.paired import curve_score
    from symreward.search.signal import at_floor, phase_curves, signal_trees

    cfg = cell_config(env, algo)
    t, spec = cfg.training, env_spec(env)
    final_phases = t.final_steps // t.phase_steps
    long = dataclasses.replace(cfg, training=dataclasses.replace(t, phases=final_phases))
    arms = signal_trees(cfg)
    start = time.perf_counter()
    results = TrainingEvaluator.from_config(long).train(
        [TrainJob(tree, s) for _, tree in arms for s in seeds])
    wall = time.perf_counter() - start
    budgets, p = {cfg.training.phases, final_phases}, 1  # D's own budget among the doublings
    while p < final_phases:
        budgets.add(p)
        p *= 2
    rows = []
    for p in sorted(budgets):
        curves = phase_curves(results, spec=spec, phase_steps=t.phase_steps, phases=p)
        scores = np.array([curve_score(compute_fitness(c, np.zeros(1), lambda_domain=0,
                                                       lambda_const=0, const_threshold=0,
                                                       ).components, cfg.fitness)
                           for c in curves]).reshape(2, len(seeds))
        floored = at_floor(curves, spec.worst_return).reshape(2, len(seeds))
        diff = scores[1] - scores[0]
        se = float(diff.std(ddof=1) / math.sqrt(diff.size)) if diff.size > 1 else float("nan")
        apart = bool(not floored.all() and abs(diff.mean()) > 2 * se)
        rows.append({"phases": p, "steps": p * t.phase_steps,
                     "none_at_floor": int(floored[0].sum()),
                     "manual_at_floor": int(floored[1].sum()),
                     "none_score": float(scores[0].mean()), "manual_score": float(scores[1].mean()),
                     "diff": float(diff.mean()), "diff_se": se, "apart": apart})
    first = next((r for r in rows if r["apart"]), None)
    return {"env": env, "algo": algo, "seeds": seeds, "phase_steps": t.phase_steps,
            "final_steps": t.final_steps, "d_phases": cfg.training.phases,
            "first_apart": None if first is None else first["phases"], "rows": rows,
            "wall_time_s": round(wall, 1), "config": to_dict(long)}


def markdown(cells: list[dict[str, Any]]) -> str:
    lines = ["| env | algo | phase steps | fitness budget in use (phases) | at floor (none/manual) there | smallest budget that tells them apart | manual - none there (SE) |",
             "|---|---|---|---|---|---|---|"]
    for c in cells:
        (at_d,) = [r for r in c["rows"] if r["phases"] == c["d_phases"]]
        n = len(c["seeds"])
        first = next((r for r in c["rows"] if r["apart"]), None)
        told = ("none within the final budget" if first is None
                else f"{first['phases']} phases ({first['steps']:,} steps)")
        diff = "-" if first is None else f"{first['diff']:.0f} ({first['diff_se']:.0f})"
        lines.append(f"| {c['env']} | {c['algo']} | {c['phase_steps']} | {c['d_phases']} | "
                     f"{at_d['none_at_floor']}/{n}, {at_d['manual_at_floor']}/{n} | {told} | "
                     f"{diff} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--cells", default=",".join(f"{e}/{a}" for e, a in CELLS))
    args = parser.parse_args()
    import torch

    from symreward.provenance import package_versions

    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    done = args.out / "budgets.json"
    cells = json.loads(done.read_text())["cells"] if done.exists() else []
    have = {(c["env"], c["algo"]) for c in cells}
    for item in args.cells.split(","):
        env, algo = item.split("/")
        if (env, algo) in have:
            continue
        cells.append(measure_cell(env, algo, list(range(args.seeds))))
        done.write_text(json.dumps({"versions": package_versions(), "cells": cells}, indent=1))
        print(f"{env} {algo}: first apart at {cells[-1]['first_apart']} phases "
              f"({cells[-1]['wall_time_s']} s)", flush=True)
    (args.out / "budgets.md").write_text(markdown(cells))


if __name__ == "__main__":
    main()
