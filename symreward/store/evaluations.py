"""Reading a store's evaluations: reuse of trained results, the best and top trees, counts."""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

from symreward.schema import BASELINE, RESCORE

from .connection import StoreBase
from .faults import reported, translated
from .records import StoredResult

#: SQL condition on ``evaluations`` (alias ``e``) for the rows of a search's populations.
SEARCH_ROWS = f"e.operator NOT IN ('{BASELINE}', '{RESCORE}')"


class Evaluations(StoreBase):
    """Queries over the ``evaluations`` table of a :class:`Store`."""

    @translated
    def evaluation_components(self, eval_ids: Sequence[int], name: str) -> dict[int, Any]:
        """Component ``name`` of each evaluation (None where its components_json has none or
        is not a JSON object), by eval_id."""
        out: dict[int, Any] = {}
        for start in range(0, len(eval_ids), 500):
            chunk = [int(i) for i in eval_ids[start:start + 500]]
            for eid, text in self._conn.execute(
                    "SELECT eval_id, components_json FROM evaluations WHERE eval_id IN "
                    f"({','.join('?' * len(chunk))})", chunk):
                try:
                    comps = json.loads(text)
                except (TypeError, ValueError, RecursionError):
                    comps = None
                out[int(eid)] = comps.get(name) if isinstance(comps, dict) else None
        return out

    @translated
    def rescore_count(self, run_id: int) -> int:
        """How many re-scored picks the run has stored (0: not re-scored yet)."""
        row = self._conn.execute(
            "SELECT COUNT(*) FROM evaluations WHERE run_id = ? AND operator = ?",
            (run_id, RESCORE)).fetchone()
        return int(row[0])

    @translated
    def top_distinct(self, run_id: int, k: int) -> list[dict[str, Any]]:
        """The run's ``k`` best population members with distinct canonical keys (by fitness,
        ties: the earliest) as ``{eval_id, expr, fitness}``: what its re-scoring takes."""
        out: list[dict[str, Any]] = []
        seen: set[str] = set()
        rows = self._conn.execute(
            "SELECT eval_id, expr, canonical_key, fitness FROM evaluations e"
            f" WHERE run_id = ? AND {SEARCH_ROWS} ORDER BY fitness DESC, eval_id", (run_id,))
        for eid, expr, key, fitness in rows:
            if key in seen:
                continue
            seen.add(key)
            out.append({"eval_id": int(eid), "expr": str(expr), "fitness": float(fitness)})
            if len(out) == k:
                break
        return out

    def reusable_rows(
        self, fingerprint: str, *, run_ids: Sequence[int] | None = None
    ) -> Iterator[tuple[Any, ...]]:
        """Every evaluation :meth:`find_reusable` may hand out for ``fingerprint`` (only of
        ``run_ids`` when given), undecoded, in eval_id order: ``(eval_id, run_id, train_seed,
        curve_json, components_json, fitness)``. Read in chunks, so a large store is checked
        without holding all of it.

        Raises:
            StoreError: a fault of the file.
        """
        sql = ("SELECT e.eval_id, e.run_id, e.train_seed, e.curve_json, e.components_json,"
               " e.fitness FROM evaluations e JOIN runs r ON r.run_id = e.run_id"
               " WHERE e.trained = 1 AND r.eval_fingerprint = ? AND e.eval_id > ?")
        if run_ids is not None:
            if not run_ids:
                return
            sql += f" AND e.run_id IN ({','.join('?' * len(run_ids))})"
        last = -(2**63)
        while True:
            with reported(self.path):
                rows = self._conn.execute(
                    sql + " ORDER BY e.eval_id LIMIT 2000",
                    [fingerprint, last, *(int(i) for i in run_ids or ())],
                ).fetchall()
            if not rows:
                return
            yield from rows
            last = rows[-1][0]

    @translated
    def find_reusable(
        self, fingerprint: str, keys: Iterable[str], *, run_id: int | None = None
    ) -> dict[str, StoredResult]:
        """For each canonical key, the earliest trained evaluation with it among runs with this
        fingerprint (only run ``run_id`` when given)."""
        wanted = sorted(set(keys))
        out: dict[str, StoredResult] = {}
        for start in range(0, len(wanted), 500):
            chunk = wanted[start : start + 500]
            marks = ",".join("?" * len(chunk))
            sql = (
                "SELECT e.canonical_key, e.eval_id, e.train_seed, e.curve_json, e.components_json,"
                " e.fitness FROM evaluations e JOIN runs r ON r.run_id = e.run_id"
                f" WHERE e.trained = 1 AND r.eval_fingerprint = ? AND e.canonical_key IN ({marks})"
            )
            args: list[Any] = [fingerprint, *chunk]
            if run_id is not None:
                sql += " AND e.run_id = ?"
                args.append(run_id)
            for key, eid, seed, curve, comps, fit in self._conn.execute(
                sql + " ORDER BY e.eval_id", args
            ):
                if key not in out:
                    out[key] = StoredResult(eid, seed, json.loads(curve), json.loads(comps), fit)
        return out

    @translated
    def best_evaluation(self, run_ids: Sequence[int]) -> dict[str, Any] | None:
        """The highest-fitness evaluation over the runs (ties: the earliest), as a dict: among
        the re-scored picks where the runs have any (the best re-scored tree is a run's pick;
        ``selected`` then gives the search's row of it, ``{eval_id, fitness}``), else among the
        population members; never a baseline row."""
        if not run_ids:
            return None
        marks = ",".join("?" * len(run_ids))
        row = self._conn.execute(
            "SELECT eval_id, run_id, generation, idx, expr, fitness, components_json, parent_ids,"
            f" operator FROM evaluations e WHERE run_id IN ({marks}) AND operator != '{BASELINE}'"
            f" ORDER BY operator = '{RESCORE}' DESC, fitness DESC, eval_id LIMIT 1",
            list(run_ids),
        ).fetchone()
        if row is None:
            return None
        keys = ("eval_id", "run_id", "generation", "idx", "expr", "fitness")
        out = dict(zip(keys, row[:6]))
        out["components"] = json.loads(row[6])
        if row[8] == RESCORE:  # what the search selected it at: the winner's curse's other end
            (pick,) = json.loads(row[7])
            out["selected"] = {"eval_id": int(pick), "fitness": self._fitness(int(pick))}
        return out

    def _fitness(self, eval_id: int) -> float:
        return float(self._conn.execute("SELECT fitness FROM evaluations WHERE eval_id = ?",
                                        (eval_id,)).fetchone()[0])

    @translated
    def evaluation_scores(self, run_ids: Sequence[int]) -> list[dict[str, Any]]:
        """Every population member of the runs as ``{eval_id, expr, canonical_key, fitness}``,
        in eval_id order (what experiment V chooses its candidates from)."""
        if not run_ids:
            return []
        marks = ",".join("?" * len(run_ids))
        rows = self._conn.execute(
            "SELECT eval_id, expr, canonical_key, fitness FROM evaluations e"
            f" WHERE run_id IN ({marks}) AND {SEARCH_ROWS} ORDER BY eval_id",
            [int(i) for i in run_ids],
        ).fetchall()
        keys = ("eval_id", "expr", "canonical_key", "fitness")
        return [dict(zip(keys, row)) for row in rows]

    @translated
    def count_evaluations(self, run_ids: Sequence[int]) -> tuple[int, int]:
        """``(evaluations, reused)`` of the runs' populations (baseline and re-score rows not
        counted)."""
        if not run_ids:
            return 0, 0
        marks = ",".join("?" * len(run_ids))
        n, reused = self._conn.execute(
            "SELECT COUNT(*), COALESCE(SUM(1 - trained), 0) FROM evaluations e"
            f" WHERE run_id IN ({marks}) AND {SEARCH_ROWS}",
            list(run_ids),
        ).fetchone()
        return int(n), int(reused)
