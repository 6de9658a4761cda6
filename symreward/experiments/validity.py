"""Experiment V (fitness validity): does a tree's fitness predict what its final training achieves?

Per algorithm ``<algo>``, into one store (groups in run order):

1. ``V/<algo>/pool`` (random search): ``pool_population`` trees x 1 generation under the
   *standard* fitness, the definition's first schedule and fitness budget (at full size the
   default fitness: ``final`` schedule, 50 phases = 25,600 steps). With ``--candidates-from
   GROUP`` (:func:`symreward.experiments.definitions.with_candidates_from`) the trees of that
   stored search group are the pool instead, and this stage is skipped.
2. Candidates (:func:`select_candidates`): the pool's distinct canonical keys sorted by fitness,
   ``candidates`` of them at evenly spaced ranks (the lowest, the highest and between), so they
   span the pool's fitness range. Deterministic given the store.
3. ``V/<algo>/fitness/<schedule>-<steps>`` (one per schedule x fitness budget, and one per
   ``paired`` setting, ``...-s<seeds>[-rel]``, on that many common seeds, scored absolutely
   or relative to no shaping trained on them: :mod:`symreward.search.paired`): each
   candidate's fitness under that setting, stored as a one-generation evolution run whose
   population is exactly the candidates (``search.seed_exprs``, no reuse), so every
   candidate trains with the same seed, ``train_seed(seed_base, 0, i)``, in every setting. A
   budget is rounded to whole phases (100,000 steps -> 195 phases of 512 = 99,840); the
   penalty weights ``fitness.lambda_domain`` and ``fitness.lambda_const`` are multiplied by
   phases / standard phases, so a penalty weighs the same against a phase's performance at
   every budget (with 50 phases the standard fitness exactly).
4. ``V/<algo>/final`` (train): every candidate trained from scratch for ``final_steps`` on
   ``final_seeds`` seeds with the standard fitness's hyperparameters, shaping mode and range
   clip (so its fitness run under ``final`` is its beginning) and the periodic greedy
   evaluation; one ``train`` run per candidate, whose config's ``validity`` entry names the
   candidate (index, expression, canonical key, pool fitness), the fitness groups and the
   reference group.
5. ``V/<algo>/none`` (train): no shaping on the same seeds, the reference.

V.toml's ``[search]`` keys apply to every stage: ``training.backend = "processes"`` trains the
searches on ``training.workers`` local processes (0: one per usable CPU) and spreads the final
trainings' population batches over as many (``--set training.backend=inprocess`` keeps
everything in this process). Results do not depend on it: an agent's result depends only on
its own spec and seed.

:mod:`analysis.validity` then correlates each setting's fitness with the final results.
``--resume`` continues a killed run: stored stages and candidates are skipped (their stored
configs must match).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from symreward.experiments.definitions import Experiment, ExperimentError
from symreward.experiments.setup import Setup, arm_config, rl_config, search, search_config

__all__ = ["Candidate", "select_candidates", "planned_validity_groups", "run_validity",
           "fitness_group", "RESERVED_KEYS"]

#: Config keys V sets itself in its stages; ``--set`` may not change them.
RESERVED_KEYS = frozenset({
    "runs", "group", "training.algo", "training.phases", "training.final_steps",
    "fitness.schedule", "search.population", "search.generations", "search.seed_exprs",
    "search.reuse", "fitness.seeds", "fitness.relative",
})
#: Penalty weights that V scales with a setting's phases (a ``--set`` value is the standard).
_PER_PHASE_KEYS = ("fitness.lambda_domain", "fitness.lambda_const")


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One tree of V: its index (0 = lowest pool fitness), prefix expression, canonical key,
    and the pool evaluation it was chosen by."""

    index: int
    expr: str
    canonical_key: str
    pool_fitness: float
    pool_eval_id: int

    def as_config(self) -> dict[str, Any]:
        """JSON form, as stored in the final training's run config."""
        return dataclasses.asdict(self)


def select_candidates(evaluations: Sequence[Mapping[str, Any]], n: int) -> list[Candidate]:
    """``n`` distinct trees spread evenly over the fitness ranks of a pool.

    Args:
        evaluations: rows with ``eval_id``, ``expr``, ``canonical_key`` and ``fitness`` (any
            order); a key's first evaluation (lowest eval_id) stands for it.
        n: how many (all distinct keys where the pool has fewer).
    Returns:
        Candidates in ascending fitness order (ties: lower eval_id first); with ``m > n``
        distinct keys, those at ranks ``round(i * (m - 1) / (n - 1))`` for i = 0 .. n-1.
    """
    first: dict[str, Mapping[str, Any]] = {}
    for row in sorted(evaluations, key=lambda r: int(r["eval_id"])):
        first.setdefault(str(row["canonical_key"]), row)
    ranked = sorted(first.values(), key=lambda r: (float(r["fitness"]), int(r["eval_id"])))
    if len(ranked) > n:
        # spacing (m - 1) / (n - 1) >= 1, so the rounded positions are distinct
        positions = np.linspace(0, len(ranked) - 1, n).round().astype(int) if n > 1 else [0]
        ranked = [ranked[int(i)] for i in positions]
    return [Candidate(i, str(r["expr"]), str(r["canonical_key"]), float(r["fitness"]),
                      int(r["eval_id"])) for i, r in enumerate(ranked)]


def fitness_group(algo: str, schedule: str, steps: int, seeds: int = 1,
                  relative: bool = False) -> str:
    """Group label of V's fitness setting (``steps``: the definition's nominal budget;
    ``-s<seeds>`` and ``-rel`` mark the paired multi-seed settings)."""
    return (f"V/{algo}/fitness/{schedule}-{steps}" + (f"-s{seeds}" if seeds > 1 else "")
            + ("-rel" if relative else ""))


Setting = tuple[str, int, int, bool]  # schedule, nominal steps, seeds, relative


def _settings(exp: Experiment) -> list[Setting]:
    """Every fitness setting, the standard one first: schedules x budgets on one seed each,
    then the ``paired`` settings (seeds, relative) at the first schedule and budget."""
    plain = [(s, n, 1, False) for s in exp.schedules for n in exp.fitness_steps]
    return plain + [(exp.schedules[0], exp.fitness_steps[0], k, rel) for k, rel in exp.paired]


def planned_validity_groups(exp: Experiment) -> list[tuple[str, str]]:
    """(kind, group) of V's stages in run order (see the module docstring)."""
    out: list[tuple[str, str]] = []
    for algo in exp.algos:
        if not exp.candidates_from:
            out.append(("random", f"V/{algo}/pool"))
        out += [("evolve", fitness_group(algo, *setting)) for setting in _settings(exp)]
        out += [("train", f"V/{algo}/final"), ("train", f"V/{algo}/none")]
    return out


def run_validity(exp: Experiment, ctx: Any) -> list[dict[str, Any]]:
    """Every stage of V for every algorithm (``ctx``: an
    :class:`symreward.experiments.runner.ExperimentContext`); returns the stage summaries.

    Raises:
        ExperimentError: an override of a key V sets, a final training shorter than a fitness
            run, a missing ``--candidates-from`` group, a stored stage that differs.
    """
    _check_plan(exp, ctx)
    stages: list[dict[str, Any]] = []
    for algo in exp.algos:
        stages += _run_algo(exp, ctx, algo)
    return stages


def _check_plan(exp: Experiment, ctx: Any) -> None:
    from symreward.config import parse_set

    taken = sorted({parse_set(o)[0] for o in ctx.overrides} & RESERVED_KEYS)
    if taken:
        raise ExperimentError(
            f"experiment {exp.name} sets {', '.join(taken)} itself (its design is in V.toml); "
            f"drop --set {taken[0]}")
    if exp.candidates_from and not ctx.db.exists():
        raise ExperimentError(f"--candidates-from {exp.candidates_from!r}: there is no store at "
                              f"{str(ctx.db)!r} to take the candidates from")
    if exp.final_steps < max(exp.fitness_steps):
        raise ExperimentError(
            f"experiment {exp.name}: the final training ({exp.final_steps} steps) must be at "
            f"least as long as the longest fitness run ({max(exp.fitness_steps)}), which is its "
            "beginning; raise --final-steps")


# -- configs ----------------------------------------------------------------------------------


def _standard(ctx: Any, algo: str) -> Any:
    """The standard RunConfig of ``algo`` (defaults and ``--set`` overrides): its phase length,
    phases and penalty weights are what a setting scales from."""
    from symreward.config import load_config

    return load_config(options={"training.algo": algo}, overrides=ctx.overrides)


def _setting_options(exp: Experiment, algo: str, schedule: str, steps: int, seeds: int,
                     relative: bool, standard: Any) -> dict[str, Any]:
    """Config keys of one fitness setting: the definition's ``[search]`` keys (how V runs,
    e.g. its backend), whole phases nearest ``steps`` (at least one), the penalty weights
    per phase of the standard fitness, and the paired fitness's seeds and relative score where
    they differ from the standard's (so the plain settings' configs stay as they were)."""
    phases = max(1, round(steps / standard.training.phase_steps))
    ratio = phases / standard.training.phases
    f = standard.fitness
    paired = ({"fitness.seeds": seeds, "fitness.relative": relative}
              if (seeds, relative) != (1, False) else {})
    return {**exp.search, "runs": 1, "training.algo": algo, "search.generations": 1,
            "fitness.schedule": schedule, "training.phases": phases,
            "fitness.lambda_domain": f.lambda_domain * ratio,
            "fitness.lambda_const": f.lambda_const * ratio, **paired}


def _stage_context(ctx: Any) -> Any:
    """``ctx`` without the overrides of the per-phase penalty weights, which V has folded into
    each setting's own values."""
    from symreward.config import parse_set

    kept = tuple(o for o in ctx.overrides if parse_set(o)[0] not in _PER_PHASE_KEYS)
    return dataclasses.replace(ctx, overrides=kept)


# -- stages -----------------------------------------------------------------------------------


def _run_algo(exp: Experiment, ctx: Any, algo: str) -> list[dict[str, Any]]:
    standard = _standard(ctx, algo)
    sctx = _stage_context(ctx)
    settings = _settings(exp)
    first = _setting_options(exp, algo, *settings[0], standard)
    stages: list[dict[str, Any]] = []
    if exp.candidates_from:
        pool_group = exp.candidates_from.replace("{algo}", algo)
    else:
        pool_group = f"V/{algo}/pool"
        stages.append(search(exp, sctx, "random", pool_group,
                             {**first, "search.population": exp.pool_population}))
    candidates = _candidates(exp, ctx, pool_group)
    ctx.echo(f"[{exp.name}] {algo}: {len(candidates)} candidates from {pool_group!r}, fitness "
             f"{candidates[0].pool_fitness:.1f} .. {candidates[-1].pool_fitness:.1f}")
    groups = []
    for setting in settings:
        options = _setting_options(exp, algo, *setting, standard)
        group = fitness_group(algo, *setting)
        groups.append(group)
        stages.append(search(exp, sctx, "evolve", group, {
            **options, "search.population": len(candidates),
            "search.seed_exprs": [c.expr for c in candidates], "search.reuse": "off"}))
    final_cfg = search_config(exp, sctx, f"V/{algo}/final", first, echo=False)
    stages += _final_trainings(exp, ctx, algo, candidates, final_cfg, groups)
    return stages


def _candidates(exp: Experiment, ctx: Any, group: str) -> list[Candidate]:
    """The candidates chosen from the stored search runs of ``group``."""
    from symreward.store import Store

    with Store.open(ctx.db) as store:
        runs = [r for r in store.runs(group_label=group) if r.kind in ("evolve", "random")]
        rows = store.evaluation_scores([r.run_id for r in runs])
        if not rows:
            known = sorted({r.group_label for r in store.runs() if r.kind in ("evolve", "random")})
            raise ExperimentError(
                f"{str(ctx.db)!r} holds no evaluated trees in search group {group!r} to take "
                f"V's candidates from (search groups: {', '.join(known) or 'none'})")
    chosen = select_candidates(rows, exp.candidates)
    if len(chosen) < exp.candidates:
        ctx.echo(f"[{exp.name}] note: {group!r} has only {len(chosen)} distinct trees, "
                 f"fewer than the {exp.candidates} candidates asked for")
    return chosen


@dataclasses.dataclass(frozen=True)
class _Job:
    """One final-training run to store: its arm, its stored config, and its candidate's key
    (None for the reference)."""

    arm: Any
    config: dict[str, Any]
    key: str | None


def _final_trainings(exp: Experiment, ctx: Any, algo: str, candidates: Sequence[Candidate],
                     cfg: Any, fitness_groups: Sequence[str]) -> list[dict[str, Any]]:
    """Train every candidate and the reference over the final seeds (population batches of
    ``ctx.max_batch`` agents), one ``train`` run per candidate, committed batch by batch."""
    setup = Setup.of(cfg)
    rl = rl_config(algo, exp.final_steps, setup.cfg)
    final, none = f"V/{algo}/final", f"V/{algo}/none"
    jobs = []
    for c in candidates:
        arm = setup.arm(final, cfg.env, c.expr)
        jobs.append(_Job(arm, {**arm_config(exp, algo, arm, rl), "validity": {
            "candidate": c.as_config(), "fitness_groups": list(fitness_groups),
            "baseline_group": none}}, c.canonical_key))
    ref = setup.arm(none, cfg.env, None)
    jobs.append(_Job(ref, {**arm_config(exp, algo, ref, rl), "validity": {"role": "baseline"}},
                     None))
    todo = _unstored(exp, ctx, jobs)
    solved = _train_jobs(exp, ctx, algo, todo, rl, cfg)
    return [_stage_summary(exp, g, [j for j in todo if j.arm.group == g], solved.get(g, 0))
            for g in (final, none)]


def _unstored(exp: Experiment, ctx: Any, jobs: Sequence[_Job]) -> list[_Job]:
    """The jobs not stored yet; a stored run of the same candidate with another config is an
    error (a resume must not mix two designs in one group)."""
    from symreward.store import Store

    with Store.open(ctx.db, create=True) as store:
        stored = {g: [r.config for r in store.runs(kind="train", group_label=g)]
                  for g in dict.fromkeys(j.arm.group for j in jobs)}
    todo = []
    for job in jobs:
        configs = stored[job.arm.group]
        if job.config in configs:
            continue
        if any(_job_key(c) == job.key for c in configs):
            raise ExperimentError(
                f"--resume: group {job.arm.group!r} holds candidate {job.key or 'none'} with "
                "another config; use another --db")
        todo.append(job)
    if len(todo) < len(jobs):
        ctx.echo(f"[{exp.name}] {len(jobs) - len(todo)} of {len(jobs)} final-training runs "
                 "already stored, skipped")
    return todo


def _job_key(config: Mapping[str, Any]) -> str | None:
    """The candidate key a stored V run config names (None: the reference)."""
    candidate = (config.get("validity") or {}).get("candidate") or {}
    return candidate.get("canonical_key")


def train_arms(algo: str, arms: Sequence[Any], seeds: int, rl: Any,
               train: Any = None) -> list[list[Any]]:
    """Train ``seeds`` seeds (0 .. seeds-1) of every arm as one population batch; one result
    list per arm. Module-level, so a worker process can run it (``train``: a stand-in for
    :func:`symreward.rl.train_population`, in-process only)."""
    from symreward.training.batch import shaping_job, train_shapings

    jobs = [shaping_job(arm.prefix, arm.env, mode=arm.mode, clip=arm.clip) for arm in arms]
    return train_shapings(algo, jobs, range(seeds), config=rl, train=train)


def _batches(todo: Sequence[_Job], per_batch: int, workers: int) -> list[list[_Job]]:
    """The jobs in population batches of at most ``per_batch`` arms, as many batches as that
    needs rounded up to a multiple of ``workers`` and of near-equal size, so the workers
    finish together."""
    if not todo:
        return []
    n = -(-len(todo) // per_batch)
    n = min(len(todo), -(-n // workers) * workers)
    size, extra = divmod(len(todo), n)
    out, start = [], 0
    for i in range(n):
        stop = start + size + (i < extra)
        out.append(list(todo[start:stop]))
        start = stop
    return out


def _workers(ctx: Any, cfg: Any) -> int:
    """Worker processes for the final trainings: ``training.workers`` (0: one per usable CPU)
    with ``training.backend = processes``, else 1 (this process); 1 with a stand-in trainer."""
    if ctx.train is not None or cfg.training.backend != "processes":
        return 1
    from symreward.backends import usable_cpus

    return cfg.training.workers or usable_cpus()


def _train_jobs(exp: Experiment, ctx: Any, algo: str, todo: Sequence[_Job], rl: Any,
                cfg: Any) -> dict[str, int]:
    """Train and store the jobs, batch by batch in order (each batch one transaction); with
    several workers the batches train in worker processes meanwhile. Returns per group how
    many trainings reached the threshold (trailing-100)."""
    per_batch = max(1, ctx.max_batch // exp.final_seeds)
    workers = _workers(ctx, cfg)
    batches = _batches(todo, per_batch, workers)
    workers = min(workers, len(batches))
    if batches:
        ctx.echo(f"[{exp.name}] {algo} final training: {len(todo)} runs x {exp.final_seeds} "
                 f"seeds x {exp.final_steps} steps in {len(batches)} batches"
                 + (f" on {workers} worker processes" if workers > 1 else ""))
    solved: dict[str, int] = {}
    with _worker_pool(workers) as pool:
        pending = [pool.submit(train_arms, algo, [j.arm for j in b], exp.final_seeds, rl)
                   for b in batches] if pool else [None] * len(batches)
        done = 0
        for batch, future in zip(batches, pending, strict=True):
            if future is None:
                results = train_arms(algo, [j.arm for j in batch], exp.final_seeds, rl,
                                     train=ctx.train)
            else:
                results = _result_of(future)
            _store_batch(ctx, algo, batch, results, solved)
            done += len(batch)
            ctx.echo(f"[{exp.name}] {algo} final training: {done} of {len(todo)} runs stored")
    return solved


@contextlib.contextmanager
def _worker_pool(workers: int) -> Iterator[Any]:
    """A spawn-context process pool of ``workers`` (None for 1) whose workers die with this
    process (:func:`symreward.backends.worker.init_worker`). Left by an error or Ctrl-C, its
    workers are terminated instead of finishing batches nobody will store."""
    if workers < 2:
        yield None
        return
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    from symreward.backends.processes import shutdown_pool
    from symreward.backends.worker import init_worker

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=init_worker, initargs=(True, os.getpid()))
    try:
        yield pool
    except BaseException:
        shutdown_pool(pool, terminate=True)
        raise
    shutdown_pool(pool, terminate=False)


def _result_of(future: Any) -> list[list[Any]]:
    """A worker's batch results, or an error saying what --resume keeps."""
    from concurrent.futures.process import BrokenProcessPool

    try:
        return future.result()
    except BrokenProcessPool:
        raise ExperimentError("a final-training worker process died (killed, or out of "
                              "memory); the batches stored so far are kept: run again with "
                              "--resume") from None


def _store_batch(ctx: Any, algo: str, batch: Sequence[_Job], results: Sequence[Sequence[Any]],
                 solved: dict[str, int]) -> None:
    """One ``train`` run per job of a batch, in one transaction; counts the solved trainings."""
    from symreward.store import Store

    with Store.open(ctx.db, create=True) as store, store.transaction():
        for job, res in zip(batch, results, strict=True):
            store.record_trainings(group_label=job.arm.group, algo=algo, env=job.arm.env,
                                   config=job.config, shaping=job.arm.prefix or "none",
                                   results=res)
            solved[job.arm.group] = solved.get(job.arm.group, 0) + sum(
                r.steps_to_threshold is not None for r in res)


def _stage_summary(exp: Experiment, group: str, trained: Sequence[_Job],
                   solved: int) -> dict[str, Any]:
    """A final-training group's stage: the runs trained now (``seeds``: their trainings)."""
    if not trained:
        return {"kind": "train", "group": group, "skipped": True}
    return {"kind": "train", "group": group, "runs": len(trained),
            "seeds": len(trained) * exp.final_seeds, "solved": solved}
