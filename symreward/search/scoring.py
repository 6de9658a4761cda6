"""Scoring one generation: deduplication by canonical key, training, fitness.

Members whose canonical key was already trained (in this generation, earlier ones, or another
run in the store with the same evaluation fingerprint, see ``search.reuse``) take over that
result (``trained = 0``, ``reused_from``) instead of training; stored results are checked before
they are copied. Candidate ``idx`` of generation ``g`` trains with seed :func:`train_seed`
(run seed, g, idx), or, with ``fitness.seeds > 1`` or ``fitness.relative``, on the generation's
common seeds beside the unshaped baseline (:mod:`symreward.search.seeds`,
:mod:`symreward.search.paired`).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from symreward.backends.jobs import CurveSource, Evaluator, TrainJob
from symreward.canonical import canonical_key
from symreward.config import RunConfig
from symreward.fitness import FitnessResult, LearningCurve, domain_states, result_curve, score
from symreward.search.paired import SeedSummary, curve_score, function_penalty, summarize_seeds
from symreward.search.racing import race
from symreward.search.seeds import common_seeds, train_seed
from symreward.search.individual import Individual, rng_state, set_rng_state
from symreward.store import BASELINE, EvaluationRecord, Store, StoreError, StoredResult

__all__ = ["train_seed", "Scorer", "check_reusable", "generation_stats", "is_int", "is_finite"]


def is_int(value: Any) -> bool:
    """An int that is not a bool (JSON true is not a count)."""
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def is_finite(value: Any) -> bool:
    """A finite int or float that is not a bool."""
    return _is_number(value) and math.isfinite(value)


def _stored_problem(result: StoredResult) -> str:
    """What is wrong with a stored result's columns, or ``""``."""
    if not (is_int(result.train_seed) and result.train_seed >= 0):
        return f"a train_seed that is not a non-negative integer ({result.train_seed!r})"
    if not is_finite(result.fitness):
        return f"a fitness that is not a finite number ({result.fitness!r})"
    comps = result.components
    if not isinstance(comps, dict) or not all(
        isinstance(k, str) and _is_number(v) for k, v in comps.items()
    ):
        return "a components_json that is not an object of numbers"
    curve = result.curve
    if not isinstance(curve, dict) or not all(
        isinstance(k, str) and isinstance(v, list) and all(_is_number(x) for x in v)
        for k, v in curve.items()
    ):
        return "a curve_json that is not an object of number lists"
    return ""


def _decoded(text: Any, column: str) -> tuple[Any, str]:
    """``(value, "")`` for stored JSON text, or ``(None, what is wrong with it)``."""
    try:
        return json.loads(text), ""
    except RecursionError:
        return None, f"a {column} nested too deeply"
    except (TypeError, ValueError):
        return None, f"a {column} that is not JSON"


def check_reusable(store: Store, fingerprint: str, *, run_ids: Sequence[int] | None = None) -> None:
    """Check every stored evaluation a study with this evaluation fingerprint may reuse
    (:meth:`Store.reusable_rows`; only those of ``run_ids`` when given) as
    :meth:`Scorer._reusable` checks the ones it copies, so that a crafted row is refused before
    the study writes anything, not when some later generation meets it.

    Raises:
        StoreError: the first such row (in eval_id order) that cannot be read or has the
            wrong types, naming the store, the evaluation, its run and the column.
    """
    for eid, run_id, seed, curve_text, comps_text, fitness in store.reusable_rows(
            fingerprint, run_ids=run_ids):
        curve, problem = _decoded(curve_text, "curve_json")
        if not problem:
            comps, problem = _decoded(comps_text, "components_json")
        if not problem:
            problem = _stored_problem(StoredResult(eid, seed, curve, comps, fitness))
        if problem:
            raise StoreError(f"{str(store.path)!r}: stored evaluation {eid} (run {run_id}), "
                             f"which this study would reuse, has {problem}; nothing was written")


class Scorer:
    """Deduplicates, trains and scores one generation's individuals."""

    def __init__(
        self, cfg: RunConfig, store: Store, run_id: int, fingerprint: str, evaluator: Evaluator
    ) -> None:
        f = cfg.fitness
        self.cfg = cfg
        self.store = store
        self.run_id = run_id
        self.fingerprint = fingerprint
        self.evaluator = evaluator
        self.states = domain_states(
            low=f.domain_low, high=f.domain_high, n=f.domain_samples, seed=f.domain_seed
        )
        from symreward.envs.spec import env_spec
        from symreward.expr.pset import gp_pset

        self.spec = env_spec(cfg.env)
        # (CartPole's is the default set, expr.pset.default_pset, as before specs existed)
        self.pset = gp_pset("signed", self.spec)

    def _reusable(self, keys: Sequence[str], *, run_only: bool) -> dict[str, StoredResult]:
        """Stored results for ``keys`` (:meth:`Store.find_reusable`), each checked before it is
        copied into this run.

        Raises:
            StoreError: a stored row that cannot be read or has the wrong types, naming the
                store, the evaluation and the run that would reuse it.
        """
        where = f"{str(self.store.path)!r}: run {self.run_id} cannot reuse a stored evaluation"
        try:
            stored = self.store.find_reusable(
                self.fingerprint, keys, run_id=self.run_id if run_only else None
            )
        except RecursionError:
            raise StoreError(f"{where}: its JSON is nested too deeply") from None
        except ValueError as exc:  # json.JSONDecodeError of curve_json or components_json
            raise StoreError(f"{where}: its curve_json or components_json is not JSON ({exc})") from None
        for result in stored.values():
            problem = _stored_problem(result)
            if problem:
                raise StoreError(f"{where}: evaluation {result.eval_id} has {problem}")
        return stored

    @property
    def paired(self) -> bool:
        """Whether candidates train on a generation's common seeds (``fitness.seeds`` > 1 or
        ``fitness.relative``), with the unshaped baseline beside them where relative."""
        return self.cfg.fitness.seeds > 1 or self.cfg.fitness.relative

    def _baseline(self) -> Individual:
        """The unshaped baseline as a candidate: the constant 0, whose shaped reward is the
        environment's own to the bit."""
        from symreward.expr import parse_expr
        from symreward.expr.pset import gp_pset

        ind = Individual(list(parse_expr("0", gp_pset(self.cfg.search.division, env=self.spec))))
        ind.operator = BASELINE
        return ind

    def score(
        self, generation: int, pop: Sequence[Individual], run_seed: int,
        *, seeds: Sequence[int] | None = None, fresh: bool = False,
    ) -> tuple[list[EvaluationRecord], int, float]:
        """Records for ``pop`` (in order), the number of trainings run, and their wall time.

        One seed per candidate, scored absolutely (the defaults): candidate ``idx`` trains with
        :func:`train_seed` (run seed, generation, idx). Otherwise (:attr:`paired`) every
        candidate trains on the generation's ``fitness.seeds`` :func:`common_seeds` (or on
        ``seeds``, given), all of them or, with ``search.racing``, as many as the race takes it
        (:mod:`symreward.search.racing`; component ``rung``), and with ``fitness.relative`` the
        unshaped baseline trains on all of them; its record (operator ``baseline``, ``idx =
        len(pop)``) follows the population's. ``fresh``: train every member, reusing nothing
        (re-scoring; never raced)."""
        from symreward.expr import to_prefix, tree_depth, tree_size

        f = self.cfg.fitness
        racing = self.cfg.search.racing if seeds is None else ()
        if seeds is None and self.paired:
            seeds = common_seeds(run_seed, generation, f.seeds)
        members = list(pop)
        if seeds is not None and f.relative:
            members.append(self._baseline())
        reuse = "off" if fresh else self.cfg.search.reuse
        keys = [canonical_key(ind, division=self.cfg.search.division, env=self.spec)
                for ind in members]
        plan = self._plan(keys, len(pop), reuse)
        results, reached = self._train_plan(members, plan, len(pop), generation, run_seed,
                                            seeds, racing)
        baseline_scores = None
        if len(members) > len(pop):  # the baseline's curve scores: the others' reference
            baseline_scores = self._curve_scores(members[-1], results[len(pop)])
        per_job = self._wall / self._trainings if self._trainings else 0.0

        records: list[EvaluationRecord] = []
        for i, (ind, key, (how, ref)) in enumerate(zip(members, keys, plan)):
            common = dict(
                generation=generation, idx=i, parent_ids=tuple(ind.parents),
                operator=ind.operator, expr=to_prefix(ind), canonical_key=key,
                size=tree_size(ind), depth=tree_depth(ind),
            )
            if how == "train":
                mine = results[i]
                used = None if seeds is None else seeds[:len(mine)]
                base = None if baseline_scores is None else baseline_scores[:len(mine)]
                curve, components, fitness = self._trained(ind, mine, used, base)
                if i in reached:  # raced (the baseline is not: it trains on every seed)
                    components["rung"] = float(reached[i])
                records.append(EvaluationRecord(
                    **common, train_seed=used[0] if used else train_seed(run_seed, generation, i),
                    curve=curve, components=components, fitness=fitness,
                    wall_time_s=per_job * len(mine), trained=True,
                ))
            else:
                records.append(_reused_record(common, how, ref, records))
        return records, self._trainings, self._wall

    def _plan(self, keys: Sequence[str], n_pop: int, reuse: str) -> list[tuple[str, Any]]:
        """How each member (canonical ``keys``; the first ``n_pop`` the population's) gets its
        result: ``("stored", StoredResult)``, ``("batch", index of the earlier member with its
        key)`` or ``("train", its own index)``.

        Raises:
            StoreError: a stored result to reuse that cannot be read (:meth:`_reusable`).
        """
        stored = {}
        if reuse != "off":
            stored = self._reusable(keys[:n_pop], run_only=reuse == "run")
        first: dict[str, int] = {}
        plan: list[tuple[str, Any]] = []
        for i, key in enumerate(keys):
            if i < n_pop and key in stored:
                plan.append(("stored", stored[key]))
            elif i < n_pop and reuse != "off" and key in first:
                plan.append(("batch", first[key]))
            else:  # (the baseline is always trained, on this generation's seeds)
                first.setdefault(key, i)
                plan.append(("train", i))
        return plan

    def _train_plan(self, members: Sequence[Individual], plan: Sequence[tuple[str, Any]],
                    n_pop: int, generation: int, run_seed: int, seeds: Sequence[int] | None,
                    racing: Sequence[int]) -> tuple[dict[int, list[CurveSource]], dict[int, int]]:
        """Train the members ``plan`` trains (resetting :attr:`_trainings` and :attr:`_wall`):
        each on its :func:`train_seed` without ``seeds``, else on ``seeds`` (:meth:`_train_on`,
        the baseline beside the population where ``members`` has more than ``n_pop``). Returns
        the results of each trained member and, raced, the rung each reached."""
        train = [i for i, (how, _) in enumerate(plan) if how == "train"]
        self._trainings, self._wall = 0, 0.0
        if seeds is None:
            got = self._train([TrainJob(members[i], train_seed(run_seed, generation, i))
                               for i in train])
            return {i: [r] for i, r in zip(train, got)}, {}
        return self._train_on(members, train, seeds, racing, baseline=len(members) > n_pop)

    def _train(self, jobs: Sequence[TrainJob]) -> list[CurveSource]:
        """One batch through the evaluator, counted in :attr:`_trainings` and :attr:`_wall`,
        without touching the search's RNG stream."""
        if not jobs:
            return []
        outer = rng_state()
        start = time.perf_counter()
        results = list(self.evaluator.train(jobs))
        self._wall += time.perf_counter() - start
        set_rng_state(outer)
        if len(results) != len(jobs):
            raise RuntimeError(f"evaluator returned {len(results)} results for {len(jobs)} jobs")
        self._trainings += len(jobs)
        return results

    def _train_on(self, members: Sequence[Individual], train: Sequence[int],
                  seeds: Sequence[int], racing: Sequence[int], *, baseline: bool
                  ) -> tuple[dict[int, list[CurveSource]], dict[int, int]]:
        """The members ``train`` (indices into ``members``) trained on ``seeds``: all of them
        on every seed, or raced over the rungs ``racing``; with ``baseline`` the last member
        (the baseline) trains on every seed in the first batch and is not raced. Returns the
        per-seed results of each member and, raced, the rung each reached."""
        racers = [i for i in train if not (baseline and i == len(members) - 1)]
        results: dict[int, list[CurveSource]] = {}
        base_scores: list[float] = []

        def batch(cands: list[int], lo: int, hi: int) -> list[list[CurveSource]]:
            jobs = [TrainJob(members[racers[c]], s) for c in cands for s in seeds[lo:hi]]
            if baseline and lo == 0:
                jobs += [TrainJob(members[-1], s) for s in seeds]
            got = self._train(jobs)
            width = hi - lo
            if baseline and lo == 0:
                results[len(members) - 1] = got[len(cands) * width:]
                base_scores.extend(self._curve_scores(members[-1], results[len(members) - 1]))
            return [got[k * width:(k + 1) * width] for k in range(len(cands))]

        if not racing or not racers:
            for c, got in enumerate(batch(list(range(len(racers))), 0, len(seeds))):
                results[racers[c]] = got
            return results, {}

        def rank(c: int, so_far: list[CurveSource]) -> float:
            base = base_scores[:len(so_far)] if baseline else None
            return self._selection_score(self._over_seeds(members[racers[c]], so_far, base)[3])

        got, rungs = race(len(racers), racing, self.cfg.search.racing_keep, batch, rank)
        for c, i in enumerate(racers):
            results[i] = got[c]
        return results, {i: rungs[c] for c, i in enumerate(racers)}

    def _curve(self, res: CurveSource) -> LearningCurve:
        """The learning curve of one training result (unshaped returns on the sparse tasks)."""
        t = self.cfg.training
        return result_curve(res, self.spec, phase_steps=t.phase_steps, n_phases=t.phases)

    def _fit(self, ind: Individual, res: CurveSource, curve: LearningCurve | None = None
             ) -> FitnessResult:
        from symreward.expr import evaluate_numpy

        curve = self._curve(res) if curve is None else curve
        return score(curve.mean_length, evaluate_numpy(ind, self.states, pset=self.pset),
                     self.cfg.fitness, shaping_mean=getattr(res, "shaping_mean", None),
                     shaping_std=getattr(res, "shaping_std", None))

    def _curve_scores(self, ind: Individual, results: Sequence[CurveSource]) -> list[float]:
        """The seed-dependent part of ``ind``'s fitness on each result (:func:`curve_score`)."""
        return [curve_score(self._fit(ind, r).components, self.cfg.fitness) for r in results]

    def _over_seeds(self, ind: Individual, results: Sequence[CurveSource],
                    baseline: Sequence[float] | None
                    ) -> tuple[list[LearningCurve], list[FitnessResult], list[float], SeedSummary]:
        """Per seed the curve, fitness and curve score of ``ind``, and their summary (against
        ``baseline``'s curve scores on the same seeds, where given)."""
        f = self.cfg.fitness
        curves = [self._curve(res) for res in results]
        fits = [self._fit(ind, res, c) for res, c in zip(results, curves)]
        scores = [curve_score(fit.components, f) for fit in fits]
        return curves, fits, scores, summarize_seeds(
            scores, function_penalty(fits[0].components, f), baseline)

    def _selection_score(self, summary: SeedSummary) -> float:
        """What selection compares: the relative score (``fitness.relative``) or the absolute."""
        return float(summary.relative if self.cfg.fitness.relative else summary.absolute)

    def _trained(self, ind: Individual, results: Sequence[CurveSource],
                 seeds: Sequence[int] | None, baseline: Sequence[float] | None
                 ) -> tuple[dict[str, list], dict[str, float], float]:
        """``(curve_json, components, fitness)`` of a candidate from its training results.

        One result without seeds: the thesis's fitness of that curve. Several seeds: the
        curve averaged over them, with the seeds and each seed's curve score
        (``seed_scores``, and the baseline's as ``baseline_scores``); the components averaged
        over seeds plus :meth:`SeedSummary.components`; the fitness the relative score
        (``fitness.relative``) or the absolute one."""
        if seeds is None:
            fit = self._fit(ind, results[0])
            return self._curve(results[0]).to_json_dict(), fit.components, fit.total
        curves, fits, scores, summary = self._over_seeds(ind, results, baseline)
        mean_curve = LearningCurve(curves[0].steps,
                                   np.mean([c.mean_length for c in curves], axis=0),
                                   curves[0].measure)
        curve_json = {**mean_curve.to_json_dict(), "seeds": [int(s) for s in seeds],
                      "seed_scores": scores}
        if baseline is not None:
            curve_json["baseline_scores"] = [float(b) for b in baseline]
        components = {k: float(np.mean([fit.components[k] for fit in fits]))
                      for k in fits[0].components}
        components.update(summary.components())
        return curve_json, components, self._selection_score(summary)


def _reused_record(common: dict[str, Any], how: str, ref: Any,
                   records: Sequence[EvaluationRecord]) -> EvaluationRecord:
    """The record of a member that takes over a result: of the earlier member ``records[ref]``
    of this generation (``how == "batch"``) or of the stored result ``ref``."""
    if how == "batch":
        src = records[ref]
        return EvaluationRecord(
            **common, train_seed=src.train_seed, curve=src.curve,
            components=src.components, fitness=src.fitness, wall_time_s=0.0,
            trained=False, reused_from_batch=ref,
        )
    return EvaluationRecord(
        **common, train_seed=ref.train_seed, curve=ref.curve,
        components=ref.components, fitness=ref.fitness, wall_time_s=0.0,
        trained=False, reused_from=ref.eval_id,
    )


def generation_stats(records: Sequence[EvaluationRecord]) -> dict[str, Any]:
    """One generation's statistics row: fitness best, mean and median, unique keys, reused and trained
    members, tree sizes and depths."""
    fits = np.array([r.fitness for r in records], dtype=np.float64)
    sizes = np.array([r.size for r in records], dtype=np.float64)
    depths = np.array([r.depth for r in records], dtype=np.float64)
    return {
        "best": float(fits.max()),
        "mean": float(fits.mean()),
        # the mean is dominated by domain-penalised trees (-1e8); the progress shows the median
        "median": float(np.median(fits)),
        "unique": len({r.canonical_key for r in records}),
        "reused": sum(1 for r in records if not r.trained),
        "trained": sum(1 for r in records if r.trained),
        "size_mean": float(sizes.mean()),
        "size_max": int(sizes.max()),
        "depth_mean": float(depths.mean()),
        "depth_max": int(depths.max()),
    }
