"""The search loop: GP evolution (thesis 5.2.3, Algorithm 1) and random search, with checkpoints.

Per run ``i`` (seed ``seed_base + i``; Python's and numpy's global RNGs are seeded with it):

* evolve, generation 0: the ``seed_exprs`` (operator ``seed``), then ``genHalfAndHalf`` trees
  (``init``) up to ``population``.
* evolve, generation g > 0: the ``elitism`` best of g-1 (``elite``), then ``selTournament`` picks
  ``population - elitism`` parents that go through DEAP's ``varAnd``: pairs (1st+2nd, 3rd+4th, ...)
  are crossed over with probability ``crossover`` (``cxOnePoint``), then each child is mutated
  with probability ``mutation`` (``mutUniform``); both under ``staticLimit(height <= max_depth)``.
  A child that neither operator touched is a ``copy``.
* random search, every generation: ``population`` fresh ``genHalfAndHalf`` trees (``random``),
  the same generator as evolution's first population.

Every member of every generation is one evaluation, so the budget is exactly ``population x
generations`` per run; deduplication and scoring are :mod:`symreward.search.scoring`, the checks
before anything is written and the opening of the runs :mod:`symreward.search.preflight`.

After each generation one transaction writes its evaluations, statistics and the checkpoint
(population as prefix strings with eval_ids and fitness, both RNG states; JSON). A resumed run
reloads the checkpoint and continues with the next generation, so it ends with the same store
content as an uninterrupted run.
"""

from __future__ import annotations

import copy
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from symreward.config import RunConfig
from symreward.backends.jobs import Evaluator
from symreward.search.individual import (
    Individual, Operators, check_rng_state, rng_state, set_rng_state,
)
from symreward.search.preflight import Kind, check_study, open_runs, validate_config
from symreward.search.scoring import Scorer, generation_stats, is_finite, is_int
from symreward.search.seeds import common_seeds, held_out_seeds, train_seed
from symreward.store import RESCORE, EvaluationRecord, RunInfo, Store, StoreError

__all__ = [
    "Kind",
    "GenerationReport",
    "RunResult",
    "StudyResult",
    "train_seed",
    "check_study",
    "run_study",
    "validate_config",
]

_CHECKPOINT_FORMAT = 1


@dataclass(frozen=True)
class GenerationReport:
    """Sent to ``on_generation`` when a run starts or resumes (``stats`` None, ``generation`` =
    the first generation still to do) and after each committed generation. ``wall_s``: the
    generation's wall time; ``fitnesses``: each member's fitness, in population order (empty
    when ``stats`` is None)."""

    run_index: int
    run_id: int
    generation: int
    generations: int
    stats: dict[str, Any] | None
    trained: int
    wall_s: float
    fitnesses: tuple[float, ...] = ()


@dataclass(frozen=True)
class RunResult:
    """One run's outcome; ``best`` as :meth:`symreward.store.Store.best_evaluation`."""

    run_id: int
    seed: int
    best: dict[str, Any] | None
    evaluations: int
    reused: int


@dataclass(frozen=True)
class StudyResult:
    """All runs of one invocation; ``best`` over all of them."""

    kind: str
    runs: list[RunResult]
    best: dict[str, Any] | None
    evaluations: int
    reused: int


_CHECKPOINT_KEYS = frozenset({"format", "kind", "generation", "population", "rng"})
_MEMBER_KEYS = frozenset({"expr", "fitness", "eval_id"})


def _check_member(i: int, member: Any) -> None:
    if not isinstance(member, dict) or set(member) != _MEMBER_KEYS:
        raise ValueError(f"population[{i}] must be an object with the keys expr, fitness, eval_id")
    if not isinstance(member["expr"], str):
        raise ValueError(f"population[{i}].expr must be a string")
    if not is_finite(member["fitness"]):
        raise ValueError(f"population[{i}].fitness must be a finite number, got "
                         f"{member['fitness']!r}")
    if not (is_int(member["eval_id"]) and member["eval_id"] >= 1):
        raise ValueError(f"population[{i}].eval_id must be a positive integer, got "
                         f"{member['eval_id']!r}")


def _check_checkpoint(state: Any, *, generation: int, kind: str, population: int) -> None:
    """Check a checkpoint's structure (what :meth:`_Run._commit` writes) before any of it is used:
    the keys, the format, kind and generation, ``population`` members of the right types and the
    RNG states. The members' expressions are parsed later, by :meth:`_Run._restore`.

    Raises:
        ValueError: naming the first part that is wrong.
    """
    if not isinstance(state, dict) or set(state) != _CHECKPOINT_KEYS:
        raise ValueError("it must be an object with the keys " + ", ".join(sorted(_CHECKPOINT_KEYS)))
    if state["format"] != _CHECKPOINT_FORMAT or not is_int(state["format"]):
        raise ValueError(f"unknown checkpoint format {state['format']!r}")
    if state["kind"] != kind:
        raise ValueError(f"it belongs to a {state['kind']!r} run, not {kind!r}")
    if state["generation"] != generation or not is_int(state["generation"]):
        raise ValueError(f"it says generation {state['generation']!r}, its row {generation}")
    members = state["population"]
    if not isinstance(members, list) or len(members) != population:
        raise ValueError(f"population must be a list of {population} members")
    for i, member in enumerate(members):
        _check_member(i, member)
    check_rng_state(state["rng"])


class _Run:
    """One run of either kind."""

    def __init__(
        self, cfg: RunConfig, kind: Kind, store: Store, run: RunInfo, run_index: int,
        evaluator: Evaluator, on_generation: Callable[[GenerationReport], None] | None,
    ) -> None:
        from symreward.envs.spec import env_spec
        from symreward.expr.pset import gp_pset

        s = cfg.search
        self.cfg = cfg
        self.kind = kind
        self.store = store
        self.run = run
        self.run_index = run_index
        self.pset = gp_pset(s.division, env=env_spec(cfg.env), primitives=s.primitives)
        self.ops = Operators(
            self.pset, init_depth=(s.init_min_depth, s.init_max_depth),
            mut_depth=(s.mut_min_depth, s.mut_max_depth), max_depth=s.max_depth,
            tournament=s.tournament,
        )
        self.scorer = Scorer(cfg, store, run.run_id, run.eval_fingerprint or "", evaluator)
        self.on_generation = on_generation

    # -- populations ---------------------------------------------------------------------------

    def _initial(self) -> list[Individual]:
        from symreward.expr import parse_expr

        pop = []
        for text in self.cfg.search.seed_exprs:
            ind = Individual(list(parse_expr(text, self.pset)))
            ind.operator = "seed"
            pop.append(ind)
        while len(pop) < self.cfg.search.population:
            pop.append(self.ops.generate())  # operator "init"
        return pop

    def _random_batch(self) -> list[Individual]:
        pop = []
        for _ in range(self.cfg.search.population):
            ind = self.ops.generate()
            ind.operator = "random"
            pop.append(ind)
        return pop

    def _next(self, pop: Sequence[Individual]) -> list[Individual]:
        s = self.cfg.search
        ranked = sorted(range(len(pop)), key=lambda i: (-pop[i].rung, -pop[i].fitness, i))
        elites = []
        for i in ranked[: s.elitism]:
            e = Individual(list(pop[i]))
            e.operator, e.parents = "elite", (pop[i].eval_id,)
            elites.append(e)
        off = []
        for parent in self.ops.select(pop, len(pop) - s.elitism):
            child = Individual(list(parent))
            child.operator, child.parents = "copy", (parent.eval_id,)
            off.append(child)
        for i in range(1, len(off), 2):  # DEAP varAnd: crossover of neighbours ...
            if random.random() < s.crossover:
                parents = off[i - 1].parents + off[i].parents
                a, b = self.ops.mate(off[i - 1], off[i])
                if a is b:  # staticLimit may hand back the same kept parent twice
                    b = copy.deepcopy(a)
                a.operator = b.operator = "crossover"
                a.parents, b.parents = parents, parents
                off[i - 1], off[i] = a, b
        for i in range(len(off)):  # ... then mutation of each child
            if random.random() < s.mutation:
                m = self.ops.mutate(off[i])
                m.operator = "crossover+mutation" if off[i].operator == "crossover" else "mutation"
                m.parents = off[i].parents
                off[i] = m
        return elites + off

    # -- the loop ------------------------------------------------------------------------------

    def _bad_checkpoint(self, generation: int | None, problem: str) -> StoreError:
        at = "" if generation is None else f" (after generation {generation})"
        return StoreError(
            f"{str(self.store.path)!r}: the checkpoint of run {self.run.run_id}{at} is unusable: "
            f"{problem}; the run cannot be resumed from it"
        )

    def _load_checkpoint(self) -> tuple[int, dict[str, Any]] | None:
        """The run's checkpoint, its structure checked (:func:`_check_checkpoint`).

        Raises:
            StoreError: unreadable JSON or a malformed state, naming the store and the run.
        """
        try:
            ckpt = self.store.load_checkpoint(self.run.run_id)
        except RecursionError:
            raise self._bad_checkpoint(None, "its JSON is nested too deeply") from None
        except ValueError as exc:  # json.JSONDecodeError, or a generation that is not a number
            raise self._bad_checkpoint(None, f"it cannot be read ({exc})") from None
        if ckpt is None:
            return None
        gen, state = ckpt
        expected = 0 if self.kind == "random" else self.cfg.search.population
        try:
            _check_checkpoint(state, generation=gen, kind=self.kind, population=expected)
        except ValueError as exc:
            raise self._bad_checkpoint(gen, str(exc)) from None
        self._check_against_store(gen, state)
        return ckpt

    def _check_against_store(self, gen: int, state: dict[str, Any]) -> None:
        """The checkpoint agrees with the rows it was committed with: it is the one of the run's
        last committed generation, and its members are that generation's evaluations, in order.

        Raises:
            StoreError: naming what disagrees.
        """
        committed = self.store.generation_count(self.run.run_id)
        if gen + 1 != committed:
            raise self._bad_checkpoint(gen, f"the run has committed {committed} generations, so "
                                            f"its checkpoint must be of generation {committed - 1}")
        if not state["population"]:
            return
        ids = self.store.generation_eval_ids(self.run.run_id, gen)
        for i, member in enumerate(state["population"]):
            if i >= len(ids) or member["eval_id"] != ids[i]:
                stored = f"evaluation {ids[i]}" if i < len(ids) else "no evaluation"
                raise self._bad_checkpoint(gen, f"population[{i}].eval_id is "
                                                f"{member['eval_id']}, but index {i} of "
                                                f"generation {gen} is {stored}")

    def check_resumable(self) -> None:
        """Everything :meth:`execute` reads from the checkpoint, checked without using it (the
        RNG states stay as they are): a run with committed generations has a checkpoint, its
        structure is sound and agrees with the store, and its members parse.

        Raises:
            StoreError: naming the store, the run and what is wrong.
        """
        ckpt = self._load_checkpoint()
        if ckpt is None:
            committed = self.store.generation_count(self.run.run_id)
            if committed:
                raise self._bad_checkpoint(None, f"it is missing, though the run has committed "
                                                 f"{committed} generations")
            return
        self._population(*ckpt)

    def _restore(self, generation: int, state: dict[str, Any]) -> list[Individual]:
        """The checkpointed population (:meth:`_population`); then the RNG states."""
        pop = self._population(generation, state)
        set_rng_state(state["rng"])
        return pop

    def _population(self, generation: int, state: dict[str, Any]) -> list[Individual]:
        """The checkpointed population, parsed by the whitelist parser. ``state`` has passed
        :func:`_check_checkpoint`."""
        from symreward.expr import ExprError, parse_expr

        pop = []
        for i, member in enumerate(state["population"]):
            try:
                tree = parse_expr(member["expr"], self.pset)
            except ExprError as exc:
                raise self._bad_checkpoint(
                    generation, f"population[{i}].expr {member['expr'][:80]!r}: {exc}"
                ) from None
            ind = Individual(list(tree))
            ind.eval_id, ind.fitness = member["eval_id"], float(member["fitness"])
            pop.append(ind)
        if self.cfg.search.racing:  # each member's rung, as its evaluation row records it
            rungs = self.store.evaluation_components([ind.eval_id for ind in pop], "rung")
            for i, ind in enumerate(pop):
                rung = rungs.get(ind.eval_id)
                if not (is_finite(rung) and rung == int(rung)
                        and 0 <= rung < len(self.cfg.search.racing)):
                    raise self._bad_checkpoint(generation, f"population[{i}]'s evaluation "
                                                           f"{ind.eval_id} records no racing "
                                                           f"rung ({rung!r})")
                ind.rung = int(rung)
        return pop

    def execute(self) -> RunResult:
        cfg, store, run_id = self.cfg, self.store, self.run.run_id
        G = cfg.search.generations
        ckpt = self._load_checkpoint()
        # restore before the first write, so a bad checkpoint leaves the store as it was
        pop = [] if ckpt is None else self._restore(*ckpt)
        if self.run.status == "failed":
            store.set_status(run_id, "running")
        if ckpt is None:
            random.seed(self.run.seed)
            np.random.seed(self.run.seed)
            gen = 0
        else:
            gen = ckpt[0] + 1
        if self.on_generation is not None:
            self.on_generation(GenerationReport(self.run_index, run_id, gen, G, None, 0, 0.0))
        while gen < G:
            start = time.perf_counter()
            if self.kind == "random":
                pop = self._random_batch()
            elif gen == 0:
                pop = self._initial()
            else:
                pop = self._next(pop)
            records, trained, _ = self.scorer.score(gen, pop, self.run.seed)
            stats = generation_stats(records[:len(pop)])  # the baseline row is not a member
            if self.scorer.paired:
                stats.update(trainings=trained, env_steps=trained * cfg.training.total_timesteps)
            members = [
                {"expr": rec.expr, "fitness": rec.fitness} for rec in records[:len(pop)]
            ]
            ids = self._commit(gen, records, stats, members,
                               finish=gen == G - 1 and not cfg.search.rescore_top)
            for ind, rec, eid in zip(pop, records, ids):
                ind.fitness, ind.eval_id = rec.fitness, eid
                ind.rung = int(rec.components.get("rung", 0))
            if self.on_generation is not None:
                self.on_generation(GenerationReport(
                    self.run_index, run_id, gen, G, stats, trained, time.perf_counter() - start,
                    tuple(float(m["fitness"]) for m in members),
                ))
            gen += 1
        if cfg.search.rescore_top and not store.rescore_count(run_id):
            self._rescore()
        elif ckpt is not None and ckpt[0] + 1 >= G and self.run.status != "finished":
            store.set_status(run_id, "finished")  # normally done by the last commit
        best = store.best_evaluation([run_id])
        n, reused = store.count_evaluations([run_id])
        return RunResult(run_id, self.run.seed, best, n, reused)

    def _search_seeds(self) -> set[int]:
        """Every agent seed the run's generations trained with (a function of the config and
        the run seed: :mod:`symreward.search.seeds`)."""
        cfg, seed = self.cfg, self.run.seed
        if self.scorer.paired:
            return {s for g in range(cfg.search.generations)
                    for s in common_seeds(seed, g, cfg.fitness.seeds)}
        return {train_seed(seed, g, i) for g in range(cfg.search.generations)
                for i in range(cfg.search.population)}

    def _rescore(self) -> None:
        """Re-score the run's ``search.rescore_top`` best distinct trees on
        ``search.rescore_seeds`` held-out seeds (none the search trained with; the baseline on
        them too with ``fitness.relative``), trained afresh, and store them as operator
        ``rescore`` rows of generation ``search.generations`` (parents: the pick), finishing the
        run in the same transaction. The run's pick is then the best re-scored tree."""
        from symreward.expr import parse_expr

        s, run_id = self.cfg.search, self.run.run_id
        picks = self.store.top_distinct(run_id, s.rescore_top)
        pop = []
        for pick in picks:
            ind = Individual(list(parse_expr(pick["expr"], self.pset)))
            ind.operator, ind.parents = RESCORE, (pick["eval_id"],)
            pop.append(ind)
        seeds = held_out_seeds(self.run.seed, s.rescore_seeds, self._search_seeds())
        records, _, _ = self.scorer.score(s.generations, pop, self.run.seed, seeds=seeds,
                                          fresh=True)
        self.store.commit_rescores(run_id, s.generations, records)

    def _commit(
        self, gen: int, records: list[EvaluationRecord], stats: dict[str, Any],
        members: list[dict[str, Any]], *, finish: bool,
    ) -> list[int]:
        return self.store.commit_generation(
            self.run.run_id, gen, records, stats=stats, finish=finish,
            checkpoint=lambda ids: {
                "format": _CHECKPOINT_FORMAT,
                "kind": self.kind,
                "generation": gen,
                "population": (
                    [] if self.kind == "random"
                    else [dict(m, eval_id=i) for m, i in zip(members, ids)]
                ),
                "rng": rng_state(),
            },
        )


def _check_stored_data(
    store: Store, cfg: RunConfig, kind: Kind, evaluator: Evaluator, *, resume: bool
) -> None:
    """Refuse, before the study writes anything (its runs, their status, a generation), what
    it would read from the store and refuse later: with ``resume``, the checkpoints of the runs
    it resumes (:meth:`_Run.check_resumable`, all of them before the first one continues), and
    the stored evaluations it may reuse (:func:`~symreward.search.scoring.check_reusable`).
    The same checks run again when the data is used.

    Raises:
        StoreError: naming the store, the run or evaluation and what is wrong.
    """
    from symreward.canonical import evaluation_fingerprint
    from symreward.envs import resolve_env
    from symreward.search.scoring import check_reusable

    seeds = range(cfg.seed_base, cfg.seed_base + cfg.runs)
    resumed = ([r for r in store.runs(kind=kind, group_label=cfg.group) if r.seed in seeds]
               if resume else [])
    for i, run in enumerate(resumed):
        _Run(cfg, kind, store, run, i, evaluator, None).check_resumable()
    reuse = cfg.search.reuse
    if reuse == "run":
        for run in resumed:
            check_reusable(store, run.eval_fingerprint or "", run_ids=[run.run_id])
    elif reuse != "off":
        new = evaluation_fingerprint(cfg, env_variant=resolve_env(cfg.env)[0])
        for fingerprint in sorted({new, *(r.eval_fingerprint or "" for r in resumed)}):
            check_reusable(store, fingerprint)


def run_study(
    cfg: RunConfig,
    db: str | Path,
    *,
    kind: Kind,
    evaluator: Evaluator,
    resume: bool = False,
    on_generation: Callable[[GenerationReport], None] | None = None,
) -> StudyResult:
    """Run (or, with ``resume``, continue) ``cfg.runs`` independent runs into the store ``db``.
    What the store holds that the study would refuse (a checkpoint, an evaluation to reuse:
    :func:`_check_stored_data`) is refused before anything is written, so such a refusal leaves
    the store as it was; on any later error, the study's unfinished runs are marked ``failed``.

    A new study on a sparse task first checks that its fitness can see a difference
    (``search.signal_check``, :mod:`symreward.search.signal`).

    Raises:
        StoreError: see :func:`check_study` and :func:`~symreward.search.preflight.open_runs`; a fault of the store file
            (read-only, disk full, corrupt), in one line.
        symreward.search.signal.NoSignalError: no shaping and the manual baseline both score
            the fitness floor at this budget (nothing is written).
    """
    from symreward.search.signal import refuse_without_signal

    validate_config(cfg)
    check_study(db, cfg, kind=kind, resume=resume)
    refuse_without_signal(cfg, resume=resume)
    outer = rng_state()
    results: list[RunResult] = []
    with Store.open(db, create=True) as store:
        _check_stored_data(store, cfg, kind, evaluator, resume=resume)
        runs = open_runs(store, cfg, kind, resume=resume)
        try:
            for i, run in enumerate(runs):
                results.append(_Run(cfg, kind, store, run, i, evaluator, on_generation).execute())
        except BaseException:
            # no run is left "running" without a process; one without a generation is replaced
            # by the next start (or resumed from its beginning with --resume)
            try:
                store.mark_failed([r.run_id for r in runs])
            except StoreError:
                pass  # the error being raised says more than the failed clean-up (a full disk)
            raise
        finally:
            set_rng_state(outer)
        ids = [r.run_id for r in results]
        best = store.best_evaluation(ids)
        n, reused = store.count_evaluations(ids)
    return StudyResult(kind, results, best, n, reused)
