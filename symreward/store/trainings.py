"""The trainings of ``symreward train --db``: one ``train`` run and a row per training."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

from symreward.provenance import git_sha, package_versions

from .connection import StoreBase
from .faults import translated
from .records import now


def _eval_json(result: Any) -> str | None:
    """The ``trainings.eval_json`` of a result: its evaluation curve (EvalCurve.to_json), or
    None without one."""
    curve = getattr(result, "eval_curve", None)
    return None if curve is None else json.dumps(curve.to_json())


class Trainings(StoreBase):
    """The ``trainings`` table of a :class:`Store`."""

    @translated
    def training_shaping_means(self, group_label: str) -> list[float | None]:
        """The recorded mean shaping term of every training of the ``train`` runs of a group,
        in training_id order (None where it was not recorded)."""
        rows = self._conn.execute(
            "SELECT t.metrics_json FROM trainings t JOIN runs r ON r.run_id = t.run_id"
            " WHERE r.kind = 'train' AND r.group_label = ? ORDER BY t.training_id",
            (group_label,),
        ).fetchall()
        out: list[float | None] = []
        for (text,) in rows:
            value = json.loads(text).get("shaping_mean")
            out.append(None if value is None else float(value))
        return out

    @translated
    def record_trainings(
        self,
        *,
        group_label: str,
        algo: str,
        env: str,
        config: Mapping[str, Any],
        shaping: str,
        results: Sequence[Any],
        seed: int | None = None,
    ) -> int:
        """Store a ``train`` run and one ``trainings`` row per result, in one transaction.

        Args:
            shaping: prefix expression or ``"none"``.
            results: ``symreward.rl.TrainingResult``-like objects (seed, total_steps,
                episode_end_steps, episode_lengths, episode_returns, update_metrics,
                steps_to_threshold, final_mean_length).
            seed: the run's seed (default: the first result's seed).

        Returns the new run_id; its status is ``finished``.
        """
        run_seed = int(seed if seed is not None else (results[0].seed if results else 0))
        with self._tx() as c:
            cur = c.execute(
                "INSERT INTO runs(kind, group_label, algo, env, seed, config_json, versions_json,"
                " git_sha, status, created_at, finished_at) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                (
                    "train", group_label, algo, env, run_seed, json.dumps(config, sort_keys=True),
                    json.dumps(package_versions(), sort_keys=True), git_sha(), "finished",
                    now(), now(),
                ),
            )
            run_id = int(cur.lastrowid)
            for res in results:
                metrics = {k: [float(x) for x in v] for k, v in res.update_metrics.items()}
                for key in ("shaping_mean", "shaping_std"):  # scalars, where recorded
                    if getattr(res, key, None) is not None:
                        metrics[key] = float(getattr(res, key))
                c.execute(
                    "INSERT INTO trainings(run_id, algo, env, shaping, seed, total_steps,"
                    " episode_end_steps_json, episode_lengths_json, episode_returns_json,"
                    " metrics_json, steps_to_threshold, final_mean_length, eval_json)"
                    " VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
                    (
                        run_id, algo, env, shaping, int(res.seed), int(res.total_steps),
                        json.dumps([int(x) for x in res.episode_end_steps]),
                        json.dumps([int(x) for x in res.episode_lengths]),
                        json.dumps([float(x) for x in res.episode_returns]),
                        json.dumps(metrics, sort_keys=True),
                        None if res.steps_to_threshold is None else int(res.steps_to_threshold),
                        float(res.final_mean_length),
                        _eval_json(res),
                    ),
                )
        return run_id
