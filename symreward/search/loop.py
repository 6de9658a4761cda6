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
generations`` per run. A member whose canonical key was already trained (in this generation,
earlier ones, or another run in the store with the same evaluation fingerprint, see
``search.reuse``) takes over that result (``trained = 0``, ``reused_from``) instead of training.
Candidate ``idx`` of generation ``g`` trains with seed :func:`train_seed` (run seed, g, idx).

After each generation one transaction writes its evaluations, statistics and the checkpoint
(population as prefix strings with eval_ids and fitness, both RNG states; JSON). A resumed run
reloads the checkpoint and continues with the next generation, so it ends with the same store
content as an uninterrupted run.
"""

from __future__ import annotations

import copy
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from symreward.canonical import canonical_key, evaluation_fingerprint
from symreward.config import (ConfigError, RunConfig, comparable_configs, diff_configs,
                              set_items, to_dict, with_legacy_values)
from symreward.fitness import domain_states, learning_curve, score
from symreward.search.evaluation import Evaluator, TrainJob
from symreward.search.individual import (
    Individual, Operators, check_rng_state, rng_state, set_rng_state,
)
from symreward.store import EvaluationRecord, RunInfo, Store, StoreError, StoredResult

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

Kind = Literal["evolve", "random"]
_CHECKPOINT_FORMAT = 1


@dataclass(frozen=True)
class GenerationReport:
    """Sent to ``on_generation`` when a run starts or resumes (``stats`` None, ``generation`` =
    the first generation still to do) and after each committed generation. ``wall_s``: the
    generation's wall time."""

    run_index: int
    run_id: int
    generation: int
    generations: int
    stats: dict[str, Any] | None
    trained: int
    wall_s: float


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


def train_seed(run_seed: int, generation: int, idx: int) -> int:
    """Agent seed of candidate ``idx`` in ``generation`` (31-bit, from numpy's SeedSequence)."""
    ss = np.random.SeedSequence([int(run_seed), int(generation), int(idx)])
    return int(ss.generate_state(1, dtype=np.uint32)[0]) & 0x7FFFFFFF


def validate_config(cfg: RunConfig) -> None:
    """Checks that need the expression language, the env registry or this machine, all before
    anything is written: the env name, every seed expression, the tree depths against the
    parser's limits (:func:`_check_tree_limits`), and the device, the local workers and the
    estimated memory (:func:`symreward.backends.resources.check_resources`).

    Raises:
        ConfigError: naming the key (``env``, ``search.seed_exprs[i]``, ``search.*_depth``,
            ``training.device``, ``training.workers``) or the memory the run needs.
    """
    from symreward.backends.resources import check_resources
    from symreward.envs.params import resolve_env
    from symreward.expr import ExprError, default_pset, parse_expr

    try:
        resolve_env(cfg.env)
    except ValueError as exc:
        raise ConfigError("env", str(exc)) from None
    for i, text in enumerate(cfg.search.seed_exprs):
        try:
            parse_expr(text, default_pset())
        except ExprError as exc:
            raise ConfigError(f"search.seed_exprs[{i}]", f"{text!r}: {exc}") from None
    _check_tree_limits(cfg)
    check_resources(cfg)


def _check_tree_limits(cfg: RunConfig) -> None:
    """Every tree the search can make must parse back (``--resume``, ``inspect``, ``analyze``):
    ``max_depth`` (the operators' height limit) at most the parser's ``MAX_DEPTH``, and the
    init and mutation depths no deeper than the deepest full tree within its ``MAX_NODES``.
    Crossover and mutation results are held to ``MAX_NODES`` by the operators themselves."""
    from symreward.expr import MAX_DEPTH, MAX_NODES, default_pset
    from symreward.search.individual import deepest_full_tree, full_tree_size, max_arity

    s = cfg.search
    if s.max_depth > MAX_DEPTH:
        raise ConfigError("search.max_depth",
                          f"must be <= {MAX_DEPTH}, the deepest tree the parser reads; got {s.max_depth}")
    arity = max_arity(default_pset())
    deepest = deepest_full_tree(arity)
    for key, depth in (("search.init_max_depth", s.init_max_depth),
                       ("search.mut_max_depth", s.mut_max_depth)):
        if depth > deepest:
            raise ConfigError(key, (
                f"must be <= {deepest}: a full tree of depth {deepest + 1} has "
                f"{full_tree_size(deepest + 1, arity)} nodes, over the {MAX_NODES} nodes the "
                f"parser reads back; got {depth}"
            ))


def _env_variant(cfg: RunConfig) -> str:
    from symreward.envs.params import resolve_env

    return resolve_env(cfg.env)[0]


def check_study(path: str | Path, cfg: RunConfig, *, kind: Kind, resume: bool) -> None:
    """Refuse, before anything is written, what :func:`run_study` must not do.

    Without ``resume`` the store must not hold ``kind`` runs of ``cfg.group`` that have done any
    work (runs a killed or failed start left without a generation are replaced); with it, it
    must hold them, and their stored config must equal ``cfg`` (except :data:`symreward.config.
    EXECUTION_KEYS`). The store is opened as a writer opens it (:meth:`Store.open`), so a
    read-only, corrupt or foreign file is refused here as well. :func:`run_study` repeats the
    check in the transaction that creates the runs.

    Raises:
        StoreError: with a message for the user.
    """
    p = Path(path)
    if not p.exists():
        if resume:
            raise StoreError(f"--resume: there is no store at {str(p)!r} to resume")
        Store.check_can_create(p)
        return
    with Store.open(p) as store:
        _refuse(store, cfg, kind, store.runs(kind=kind, group_label=cfg.group), resume=resume)


def _refuse(store: Store, cfg: RunConfig, kind: Kind, mine: Sequence[RunInfo], *,
            resume: bool) -> None:
    """The rules of :func:`check_study` for ``mine``, the stored ``kind`` runs of the group."""
    p = store.path
    if not resume:
        if any(store.generation_count(r.run_id) for r in mine):
            raise StoreError(
                f"{str(p)!r} already holds {kind} runs of group {cfg.group!r}; pass --resume to "
                "continue them, or choose another --db or group"
            )
        return
    if not mine:
        raise StoreError(
            f"--resume: {str(p)!r} holds no {kind} runs of group {cfg.group!r} to resume"
        )
    wanted = to_dict(cfg)
    for run in mine:
        # a config stored before a key existed is read with that key's meaning of the time
        diffs = diff_configs(*comparable_configs(with_legacy_values(run.config), wanted))
        if diffs:
            shown = "; ".join(f"{k}: stored {a!r}, given {b!r}" for k, a, b in diffs[:5])
            more = f" (and {len(diffs) - 5} more)" if len(diffs) > 5 else ""
            hint = set_items((k, a) for k, a, _ in diffs if a is not None)
            raise StoreError(
                f"--resume: the config differs from the one stored with run {run.run_id}: "
                f"{shown}{more}" + (f"; to resume it, add {hint}" if hint else "")
            )


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_finite(value: Any) -> bool:
    return _is_number(value) and math.isfinite(value)


def _stored_problem(result: StoredResult) -> str:
    """What is wrong with a stored result's columns, or ``""``."""
    if not (_is_int(result.train_seed) and result.train_seed >= 0):
        return f"a train_seed that is not a non-negative integer ({result.train_seed!r})"
    if not _is_finite(result.fitness):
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


class _Scorer:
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

    def score(
        self, generation: int, pop: Sequence[Individual], run_seed: int
    ) -> tuple[list[EvaluationRecord], int, float]:
        """Records for ``pop`` (in order), the number trained, and the training wall time."""
        from symreward.expr import evaluate_numpy, to_prefix, tree_depth, tree_size

        reuse = self.cfg.search.reuse
        keys = [canonical_key(ind) for ind in pop]
        stored = {}
        if reuse != "off":
            stored = self._reusable(keys, run_only=reuse == "run")
        first: dict[str, int] = {}
        jobs: list[TrainJob] = []
        plan: list[tuple[str, Any]] = []
        for i, (ind, key) in enumerate(zip(pop, keys)):
            if key in stored:
                plan.append(("stored", stored[key]))
            elif reuse != "off" and key in first:
                plan.append(("batch", first[key]))
            else:
                first[key] = i
                plan.append(("train", len(jobs)))
                jobs.append(TrainJob(ind, train_seed(run_seed, generation, i)))

        outer = rng_state()  # keep the search's RNG stream independent of the evaluator
        start = time.perf_counter()
        results = list(self.evaluator.train(jobs)) if jobs else []
        wall = time.perf_counter() - start
        set_rng_state(outer)
        if len(results) != len(jobs):
            raise RuntimeError(f"evaluator returned {len(results)} results for {len(jobs)} jobs")
        per_job = wall / len(jobs) if jobs else 0.0

        t = self.cfg.training
        f = self.cfg.fitness
        records: list[EvaluationRecord] = []
        for i, (ind, key, (how, ref)) in enumerate(zip(pop, keys, plan)):
            common = dict(
                generation=generation, idx=i, parent_ids=tuple(ind.parents),
                operator=ind.operator, expr=to_prefix(ind), canonical_key=key,
                size=tree_size(ind), depth=tree_depth(ind),
            )
            if how == "train":
                res = results[ref]
                curve = learning_curve(
                    res.episode_end_steps, res.episode_lengths,
                    phase_steps=t.phase_steps, n_phases=t.phases,
                )
                fit = score(
                    curve.mean_length, evaluate_numpy(ind, self.states), f,
                    shaping_mean=getattr(res, "shaping_mean", None),
                    shaping_std=getattr(res, "shaping_std", None),
                )
                records.append(EvaluationRecord(
                    **common, train_seed=jobs[ref].seed, curve=curve.to_json_dict(),
                    components=fit.components, fitness=fit.total, wall_time_s=per_job,
                    trained=True,
                ))
            elif how == "batch":
                src = records[ref]
                records.append(EvaluationRecord(
                    **common, train_seed=src.train_seed, curve=src.curve,
                    components=src.components, fitness=src.fitness, wall_time_s=0.0,
                    trained=False, reused_from_batch=ref,
                ))
            else:
                records.append(EvaluationRecord(
                    **common, train_seed=ref.train_seed, curve=ref.curve,
                    components=ref.components, fitness=ref.fitness, wall_time_s=0.0,
                    trained=False, reused_from=ref.eval_id,
                ))
        return records, len(jobs), wall


def _stats(records: Sequence[EvaluationRecord]) -> dict[str, Any]:
    fits = np.array([r.fitness for r in records], dtype=np.float64)
    sizes = np.array([r.size for r in records], dtype=np.float64)
    depths = np.array([r.depth for r in records], dtype=np.float64)
    return {
        "best": float(fits.max()),
        "mean": float(fits.mean()),
        "unique": len({r.canonical_key for r in records}),
        "reused": sum(1 for r in records if not r.trained),
        "trained": sum(1 for r in records if r.trained),
        "size_mean": float(sizes.mean()),
        "size_max": int(sizes.max()),
        "depth_mean": float(depths.mean()),
        "depth_max": int(depths.max()),
    }


_CHECKPOINT_KEYS = frozenset({"format", "kind", "generation", "population", "rng"})
_MEMBER_KEYS = frozenset({"expr", "fitness", "eval_id"})


def _check_member(i: int, member: Any) -> None:
    if not isinstance(member, dict) or set(member) != _MEMBER_KEYS:
        raise ValueError(f"population[{i}] must be an object with the keys expr, fitness, eval_id")
    if not isinstance(member["expr"], str):
        raise ValueError(f"population[{i}].expr must be a string")
    if not _is_finite(member["fitness"]):
        raise ValueError(f"population[{i}].fitness must be a finite number, got "
                         f"{member['fitness']!r}")
    if not (_is_int(member["eval_id"]) and member["eval_id"] >= 1):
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
    if state["format"] != _CHECKPOINT_FORMAT or not _is_int(state["format"]):
        raise ValueError(f"unknown checkpoint format {state['format']!r}")
    if state["kind"] != kind:
        raise ValueError(f"it belongs to a {state['kind']!r} run, not {kind!r}")
    if state["generation"] != generation or not _is_int(state["generation"]):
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
        from symreward.expr import default_pset

        s = cfg.search
        self.cfg = cfg
        self.kind = kind
        self.store = store
        self.run = run
        self.run_index = run_index
        self.pset = default_pset()
        self.ops = Operators(
            self.pset, init_depth=(s.init_min_depth, s.init_max_depth),
            mut_depth=(s.mut_min_depth, s.mut_max_depth), max_depth=s.max_depth,
            tournament=s.tournament,
        )
        self.scorer = _Scorer(cfg, store, run.run_id, run.eval_fingerprint or "", evaluator)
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
        ranked = sorted(range(len(pop)), key=lambda i: (-pop[i].fitness, i))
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
        return ckpt

    def _restore(self, generation: int, state: dict[str, Any]) -> list[Individual]:
        """The checkpointed population, parsed by the whitelist parser; then the RNG states.
        ``state`` has passed :func:`_check_checkpoint`."""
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
        set_rng_state(state["rng"])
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
            stats = _stats(records)
            members = [
                {"expr": rec.expr, "fitness": rec.fitness} for rec in records
            ]
            ids = self._commit(gen, records, stats, members, finish=gen == G - 1)
            for ind, rec, eid in zip(pop, records, ids):
                ind.fitness, ind.eval_id = rec.fitness, eid
            if self.on_generation is not None:
                self.on_generation(GenerationReport(
                    self.run_index, run_id, gen, G, stats, trained, time.perf_counter() - start
                ))
            gen += 1
        if ckpt is not None and ckpt[0] + 1 >= G and self.run.status != "finished":
            store.set_status(run_id, "finished")  # normally done by the last commit
        best = store.best_evaluation([run_id])
        n, reused = store.count_evaluations([run_id])
        return RunResult(run_id, self.run.seed, best, n, reused)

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


def _open_runs(store: Store, cfg: RunConfig, kind: Kind, *, resume: bool) -> list[RunInfo]:
    """The study's runs, created where missing and locked for this process
    (:meth:`Store.lock_runs`), in one write transaction with the checks of :func:`check_study`:
    two starts of one group cannot both create its runs, two resumes cannot both run them.
    Without ``resume``, runs that a killed or failed start left without any generation are
    replaced.

    Raises:
        StoreError: as :func:`check_study`, or a run that another process holds.
    """
    env = _env_variant(cfg)
    fingerprint = evaluation_fingerprint(cfg, env_variant=env)
    config = to_dict(cfg)
    with store.transaction():
        mine = store.runs(kind=kind, group_label=cfg.group)
        if not resume and mine and not any(store.generation_count(r.run_id) for r in mine):
            _lock(store, mine, cfg, resume=False)
            store.discard_runs([r.run_id for r in mine])
            mine = []
        _refuse(store, cfg, kind, mine, resume=resume)
        existing = {r.seed: r for r in mine}
        out = []
        for i in range(cfg.runs):
            seed = cfg.seed_base + i
            run = existing.get(seed)
            if run is None:
                run_id = store.create_run(
                    kind=kind, group_label=cfg.group, algo=cfg.training.algo, env=env,
                    seed=seed, config=config, eval_fingerprint=fingerprint,
                )
                run = RunInfo(run_id, kind, cfg.group, cfg.training.algo, env, seed, config,
                              "running", fingerprint)
            out.append(run)
        _lock(store, out, cfg, resume=resume)
    return out


def _lock(store: Store, runs: Sequence[RunInfo], cfg: RunConfig, *, resume: bool) -> None:
    """Lock ``runs`` for this process, or refuse: another process is running one of them."""
    busy = store.lock_runs([r.run_id for r in runs])
    if busy is None:
        return
    where = repr(str(store.path))
    if resume:
        raise StoreError(f"{where}: run {busy} is being resumed by another process; wait until "
                         "it ends")
    raise StoreError(f"{where}: group {cfg.group!r} is being started by another process "
                     f"(run {busy}); wait until it ends, or choose another group")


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
    On any error, the study's unfinished runs are marked ``failed``.

    Raises:
        StoreError: see :func:`check_study` and :func:`_open_runs`; a fault of the store file
            (read-only, disk full, corrupt), in one line.
    """
    validate_config(cfg)
    check_study(db, cfg, kind=kind, resume=resume)
    outer = rng_state()
    results: list[RunResult] = []
    with Store.open(db, create=True) as store:
        runs = _open_runs(store, cfg, kind, resume=resume)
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
