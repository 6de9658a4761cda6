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
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from symreward.canonical import canonical_key, evaluation_fingerprint
from symreward.config import ConfigError, RunConfig, diff_configs, to_dict
from symreward.fitness import compute_fitness, domain_states, learning_curve
from symreward.search.evaluation import Evaluator, TrainJob
from symreward.search.individual import Individual, Operators, rng_state, set_rng_state
from symreward.store import EvaluationRecord, RunInfo, Store, StoreError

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
    """Checks that need the expression language and the env registry: the env name and every
    seed expression.

    Raises:
        ConfigError: naming ``env`` or ``search.seed_exprs[i]``.
    """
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


def _env_variant(cfg: RunConfig) -> str:
    from symreward.envs.params import resolve_env

    return resolve_env(cfg.env)[0]


def check_study(path: str | Path, cfg: RunConfig, *, kind: Kind, resume: bool) -> None:
    """Refuse, before anything is written, what :func:`run_study` must not do.

    Without ``resume`` the store must not hold ``kind`` runs of ``cfg.group`` yet; with it, it
    must, and their stored config must equal ``cfg`` (except :data:`symreward.config.
    EXECUTION_KEYS`).

    Raises:
        StoreError: with a message for the user.
    """
    p = Path(path)
    if not p.exists():
        if resume:
            raise StoreError(f"--resume: there is no store at {str(p)!r} to resume")
        if not p.parent.is_dir():
            raise StoreError(f"cannot create {str(p)!r}: directory {str(p.parent)!r} does not exist")
        return
    mine = [r for r in Store.inspect(p) if r.kind == kind and r.group_label == cfg.group]
    if not resume:
        if mine:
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
        diffs = diff_configs(run.config, wanted)
        if diffs:
            shown = "; ".join(f"{k}: stored {a!r}, given {b!r}" for k, a, b in diffs[:5])
            more = f" (and {len(diffs) - 5} more)" if len(diffs) > 5 else ""
            raise StoreError(
                f"--resume: the config differs from the one stored with run {run.run_id}: "
                f"{shown}{more}"
            )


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

    def score(
        self, generation: int, pop: Sequence[Individual], run_seed: int
    ) -> tuple[list[EvaluationRecord], int, float]:
        """Records for ``pop`` (in order), the number trained, and the training wall time."""
        from symreward.expr import evaluate_numpy, to_prefix, tree_depth, tree_size

        reuse = self.cfg.search.reuse
        keys = [canonical_key(ind) for ind in pop]
        stored = {}
        if reuse != "off":
            scope = self.run_id if reuse == "run" else None
            stored = self.store.find_reusable(self.fingerprint, keys, run_id=scope)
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
                fit = compute_fitness(
                    curve.mean_length, evaluate_numpy(ind, self.states),
                    lambda_domain=f.lambda_domain, lambda_const=f.lambda_const,
                    const_threshold=f.const_threshold, lambda_forgetting=f.lambda_forgetting,
                    lambda_volatility=f.lambda_volatility,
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

    def _restore(self, state: dict[str, Any]) -> list[Individual]:
        from symreward.expr import parse_expr

        if state.get("format") != _CHECKPOINT_FORMAT:
            raise StoreError(f"run {self.run.run_id}: unknown checkpoint format {state.get('format')!r}")
        set_rng_state(state["rng"])
        pop = []
        for member in state["population"]:
            ind = Individual(list(parse_expr(member["expr"], self.pset)))
            ind.eval_id, ind.fitness = member["eval_id"], member["fitness"]
            pop.append(ind)
        return pop

    def execute(self) -> RunResult:
        cfg, store, run_id = self.cfg, self.store, self.run.run_id
        G = cfg.search.generations
        ckpt = store.load_checkpoint(run_id)
        if self.run.status == "failed":
            store.set_status(run_id, "running")
        if ckpt is None:
            random.seed(self.run.seed)
            np.random.seed(self.run.seed)
            gen, pop = 0, []
        else:
            gen, pop = ckpt[0] + 1, self._restore(ckpt[1])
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


def _open_runs(store: Store, cfg: RunConfig, kind: Kind) -> list[RunInfo]:
    """The study's runs, created where missing (one transaction each)."""
    fingerprint = evaluation_fingerprint(cfg, env_variant=_env_variant(cfg))
    existing = {r.seed: r for r in store.runs(kind=kind, group_label=cfg.group)}
    config = to_dict(cfg)
    out = []
    for i in range(cfg.runs):
        seed = cfg.seed_base + i
        run = existing.get(seed)
        if run is None:
            run_id = store.create_run(
                kind=kind, group_label=cfg.group, algo=cfg.training.algo,
                env=_env_variant(cfg), seed=seed, config=config, eval_fingerprint=fingerprint,
            )
            run = RunInfo(run_id, kind, cfg.group, cfg.training.algo, _env_variant(cfg), seed,
                          config, "running", fingerprint)
        out.append(run)
    return out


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

    Raises:
        StoreError: see :func:`check_study`.
    """
    validate_config(cfg)
    check_study(db, cfg, kind=kind, resume=resume)
    outer = rng_state()
    results: list[RunResult] = []
    with Store.open(db, create=True) as store:
        try:
            for i, run in enumerate(_open_runs(store, cfg, kind)):
                current = run
                try:
                    results.append(_Run(cfg, kind, store, run, i, evaluator, on_generation).execute())
                except BaseException:
                    store.set_status(current.run_id, "failed")
                    raise
        finally:
            set_rng_state(outer)
        ids = [r.run_id for r in results]
        best = store.best_evaluation(ids)
        n, reused = store.count_evaluations(ids)
    return StudyResult(kind, results, best, n, reused)
