"""Writing a search's generations: their evaluations, statistics and the run's checkpoint, each
generation in one transaction (a killed process leaves the last committed one intact)."""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from symreward.schema import BASELINE, OPERATORS, RESCORE

from .connection import StoreBase
from .faults import translated
from .records import EvaluationRecord, now


class Generations(StoreBase):
    """The ``evaluations`` a search writes, and its ``generations`` and ``checkpoints`` rows."""

    @translated
    def commit_generation(
        self,
        run_id: int,
        generation: int,
        records: Sequence[EvaluationRecord],
        *,
        stats: Mapping[str, Any],
        checkpoint: Mapping[str, Any] | Callable[[list[int]], Mapping[str, Any]] | None,
        finish: bool = False,
    ) -> list[int]:
        """Write a generation in one transaction: its evaluations (in order; ``members_json`` is
        the eval_ids of its population, the baseline row left out), its statistics, the run's
        checkpoint and, with ``finish``, the run's ``finished`` status. Returns the new
        eval_ids (of every record).

        ``checkpoint`` may be a function of the new eval_ids (called inside the transaction)."""
        with self._tx() as c:
            ids = self._insert_evaluations(c, run_id, generation, records)
            members = [i for i, rec in zip(ids, records) if rec.operator not in (BASELINE, RESCORE)]
            c.execute(
                "INSERT INTO generations(run_id, generation, members_json, stats_json)"
                " VALUES (?,?,?,?)",
                (run_id, generation, json.dumps(members), json.dumps(dict(stats), sort_keys=True)),
            )
            if callable(checkpoint):
                checkpoint = checkpoint(ids)
            if checkpoint is not None:
                c.execute(
                    "INSERT OR REPLACE INTO checkpoints(run_id, generation, state_json)"
                    " VALUES (?,?,?)",
                    (run_id, generation, json.dumps(dict(checkpoint), sort_keys=True)),
                )
            if finish:
                self._finish(c, run_id)
        return ids

    @translated
    def commit_rescores(self, run_id: int, generation: int,
                        records: Sequence[EvaluationRecord]) -> list[int]:
        """Write a run's re-scored picks (and their baseline) as evaluations of ``generation``
        (one past its last), and mark the run finished, in one transaction."""
        with self._tx() as c:
            ids = self._insert_evaluations(c, run_id, generation, records)
            self._finish(c, run_id)
        return ids

    @staticmethod
    def _finish(c: sqlite3.Connection, run_id: int) -> None:
        c.execute("UPDATE runs SET status = 'finished', finished_at = ? WHERE run_id = ?",
                  (now(), run_id))

    @staticmethod
    def _insert_evaluations(c: sqlite3.Connection, run_id: int, generation: int,
                            records: Sequence[EvaluationRecord]) -> list[int]:
        ids: list[int] = []
        for rec in records:
            if rec.operator not in OPERATORS:
                raise ValueError(f"unknown operator {rec.operator!r}")
            reused = rec.reused_from
            if rec.reused_from_batch is not None:
                reused = ids[rec.reused_from_batch]
            cur = c.execute(
                "INSERT INTO evaluations(run_id, generation, idx, parent_ids, operator, expr,"
                " canonical_key, size, depth, train_seed, curve_json, components_json,"
                " fitness, wall_time_s, trained, reused_from)"
                " VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (
                    run_id, generation, rec.idx, json.dumps([int(i) for i in rec.parent_ids]),
                    rec.operator, rec.expr, rec.canonical_key, int(rec.size), int(rec.depth),
                    int(rec.train_seed), json.dumps(dict(rec.curve)),
                    json.dumps(dict(rec.components), sort_keys=True), float(rec.fitness),
                    float(rec.wall_time_s), int(bool(rec.trained)), reused,
                ),
            )
            ids.append(int(cur.lastrowid))
        return ids

    @translated
    def generation_eval_ids(self, run_id: int, generation: int) -> list[int]:
        """The eval_ids of one generation of a run, in ``idx`` order (what its checkpoint's
        population refers to)."""
        rows = self._conn.execute(
            "SELECT eval_id FROM evaluations WHERE run_id = ? AND generation = ? ORDER BY idx",
            (run_id, generation),
        ).fetchall()
        return [int(r[0]) for r in rows]

    @translated
    def generation_stats(self, run_id: int) -> list[dict[str, Any]]:
        """Decoded ``stats_json`` of the run's generations, in order."""
        rows = self._conn.execute(
            "SELECT stats_json FROM generations WHERE run_id = ? ORDER BY generation", (run_id,)
        ).fetchall()
        return [json.loads(r[0]) for r in rows]
