"""Store one training in a study database as a ``train`` run (``train --db``)."""

from __future__ import annotations

from pathlib import Path

from symreward.training.run import TrainRun

__all__ = ["store_run"]


def store_run(run: TrainRun, path: Path, group_label: str) -> int:
    """Add ``run`` to the study store at ``path`` as a ``train`` run; returns its run_id."""
    from symreward.store import Store

    config = {"command": "train", "algo": run.algo, "env": run.env, "env_params": run.env_params,
              "shaping": run.shaping,
              "shaping_clip": list(run.shaping_clip) if run.shaping_clip else None,
              "shaping_mode": run.shaping_mode,
              "seeds": run.seeds, "device": run.device, "rl": run.config, **run.described()}
    with Store.open(path, create=True) as store:
        return store.record_trainings(group_label=group_label, algo=run.algo, env=run.env,
                                      config=config, shaping=run.shaping, results=run.results,
                                      seed=run.seeds[0] if run.seeds else 0)
