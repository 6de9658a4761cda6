"""Trainings in a study database as ``train`` runs, in one config shape.

:func:`training_record` is the config every ``train`` run stores, whoever trained it
(``symreward train --db``, :func:`symreward.train`, the experiments' arms, experiment V's
candidates): the analysis reads its keys, and ``experiment run --resume`` compares it whole.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from symreward.training.run import TrainRun

__all__ = ["store_run", "training_record"]


def training_record(*, algo: str, env: str, shaping: str, seeds: Sequence[int],
                    rl: Mapping[str, Any], shaping_mode: str = "additive",
                    shaping_clip: Sequence[float] | None = None, preset: str | None = None,
                    env_spec: Mapping[str, Any] | None = None,
                    **extra: Any) -> dict[str, Any]:
    """The stored config of one training of ``seeds`` for one shaping.

    Always ``algo``, ``env``, ``shaping`` (prefix form, or ``"none"``), ``seeds`` and ``rl``
    (:func:`symreward.hyperparams.config_to_dict`); ``env_spec`` outside CartPole
    (:meth:`symreward.envs.spec.EnvSpec.stored_record`: the analysis reads the measure from
    it) and ``preset`` where they are given; for a shaped training ``shaping_mode`` unless
    additive and ``shaping_clip`` where set (so a config stored before either existed reads
    the same). ``extra``: what the caller adds (``symreward train``: ``command``,
    ``env_params``, ``device``; an experiment: ``experiment``, ``paired_by_seed``, ``source``,
    ``control``)."""
    out: dict[str, Any] = {"algo": algo, "env": env, "shaping": shaping, "seeds": list(seeds),
                           "rl": dict(rl)}
    if env_spec is not None:
        out["env_spec"] = dict(env_spec)
    if preset is not None:
        out["preset"] = preset
    shaped = shaping != "none"
    if shaped and shaping_mode != "additive":
        out["shaping_mode"] = shaping_mode
    if shaped and shaping_clip is not None:
        out["shaping_clip"] = list(shaping_clip)
    return {**out, **extra}


def store_run(run: TrainRun, path: Path, group_label: str) -> int:
    """Add ``run`` to the study store at ``path`` as a ``train`` run; returns its run_id."""
    from symreward.store import Store

    config = training_record(algo=run.algo, env=run.env, shaping=run.shaping, seeds=run.seeds,
                             rl=run.config, shaping_mode=run.shaping_mode,
                             shaping_clip=run.shaping_clip, preset=run.preset,
                             env_spec=run.env_spec, command="train", env_params=run.env_params,
                             device=run.device)
    with Store.open(path, create=True) as store:
        return store.record_trainings(group_label=group_label, algo=run.algo, env=run.env,
                                      config=config, shaping=run.shaping, results=run.results,
                                      seed=run.seeds[0] if run.seeds else 0)
