"""A self-describing run directory of one training (``train --out``): JSON, CSV and npz, never
pickle.

Files: ``config.json`` (the resolved inputs, package versions, argv), ``summary.json`` (per-seed
figures), ``curves.npz`` (per seed: episode ends, lengths, returns, update metrics, evaluation
curves), ``episodes.csv``, ``eval.csv`` (with evaluation), ``updates.csv``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from symreward.training.run import TrainRun

__all__ = ["write_run_dir"]


def write_run_dir(run: TrainRun, out: Path) -> list[Path]:
    """Write a self-describing run directory (JSON, CSV, npz; never pickle). Returns the files."""
    import numpy as np

    out.mkdir(parents=True, exist_ok=True)
    files = []
    meta = {"command": "train", "algo": run.algo, "env": run.env, "env_params": run.env_params,
            "shaping": run.shaping, "shaping_clip": list(run.shaping_clip) if run.shaping_clip else None,
            "shaping_mode": run.shaping_mode, "seeds": run.seeds, "device": run.device, "config": run.config, "versions": run.versions,
            "implementation": run.implementation, "wall_time_s": run.wall_time_s,
            "argv": sys.argv[1:], **run.described()}
    p = out / "config.json"
    p.write_text(json.dumps(meta, indent=2) + "\n")
    files.append(p)
    p = out / "summary.json"
    p.write_text(json.dumps(run.summary(), indent=2) + "\n")
    files.append(p)
    arrays: dict[str, Any] = {}
    for r in run.results:
        arrays[f"seed{r.seed}_episode_end_steps"] = r.episode_end_steps
        arrays[f"seed{r.seed}_episode_lengths"] = r.episode_lengths
        arrays[f"seed{r.seed}_episode_returns"] = r.episode_returns
        for name, values in r.update_metrics.items():
            arrays[f"seed{r.seed}_metric_{name}"] = np.asarray(values)
        if getattr(r, "eval_curve", None) is not None:
            arrays[f"seed{r.seed}_eval_steps"] = r.eval_curve.steps
            arrays[f"seed{r.seed}_eval_lengths"] = r.eval_curve.lengths
            arrays[f"seed{r.seed}_eval_returns"] = r.eval_curve.returns
    p = out / "curves.npz"
    np.savez_compressed(p, **arrays)
    files.append(p)
    p = out / "episodes.csv"
    with p.open("w") as fh:
        fh.write("seed,episode,end_step,length,return\n")
        for r in run.results:
            for i, (s, n, g) in enumerate(zip(r.episode_end_steps, r.episode_lengths, r.episode_returns)):
                fh.write(f"{r.seed},{i},{int(s)},{int(n)},{float(g):.6g}\n")
    files.append(p)
    if any(getattr(r, "eval_curve", None) is not None for r in run.results):
        p = out / "eval.csv"
        with p.open("w") as fh:
            fh.write("seed,step,episode,length,return\n")
            for r in run.results:
                c = r.eval_curve
                for i, step in enumerate(c.steps):
                    for j in range(c.lengths.shape[1]):
                        fh.write(f"{r.seed},{int(step)},{j},{int(c.lengths[i, j])},"
                                 f"{float(c.returns[i, j]):.6g}\n")
        files.append(p)
    p = out / "updates.csv"
    with p.open("w") as fh:
        names = [k for k in (run.results[0].update_metrics if run.results else {}) if k != "step"]
        fh.write(",".join(["seed", "update", "step", *names]) + "\n")
        for r in run.results:
            m = r.update_metrics
            for i, step in enumerate(m.get("step", [])):
                fh.write(",".join([str(r.seed), str(i), str(int(step)),
                                   *(f"{float(m[n][i]):.6g}" for n in names)]) + "\n")
    files.append(p)
    return files
