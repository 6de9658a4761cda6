"""Can the fitness see a difference? The signal check before a search starts.

On a sparse task a fitness run can be too short for any agent to reach the goal: every
candidate's learning curve then sits at the environment's worst measure in every phase (the
*floor*: ``phases x worst_return``, -200 per phase on MountainCar-v0), all candidates score the
same, and selection has nothing to act on. Before a search on such an environment (one whose
measure is the return, with a worst return an episode that never succeeds gets) the check
trains no shaping and the environment's manual baseline at the fitness budget on a few seeds.
If both sit at the floor on every seed it looks further: it trains both for the final
training's length once and finds the smallest budget, doubling the phases, at which either
leaves the floor on some seed (with ``fitness.schedule = "final"`` a fitness run of ``P``
phases is the first ``P`` phases of that training, so the answer is exact; with
``"compressed"`` it is an estimate). The search is then refused with one line that says so.

Nothing here is stored; the check changes whether a search starts, never what it stores.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["SignalReport", "at_floor", "fitness_floor", "first_budget_off_floor", "check_signal",
           "signal_trees", "NoSignalError", "needs_signal_check", "refuse_without_signal"]

#: Seeds the check trains each arm on.
SIGNAL_SEEDS = 3


class NoSignalError(ValueError):
    """The fitness cannot tell no shaping from the manual baseline at this budget."""


def fitness_floor(spec: Any, phases: int) -> float | None:
    """The curve score of a fitness run that never succeeds, ``phases x worst_return``, or None
    where the environment has no such floor (a length measure: CartPole's episodes always
    last a few steps, so its curves never sit at one value by construction)."""
    if spec.measure != "return":
        return None
    return float(phases) * float(spec.worst_return)


def at_floor(curves: np.ndarray, worst: float) -> np.ndarray:
    """(S, P) learning curves -> (S,) bool: the curve equals ``worst`` in every phase."""
    c = np.asarray(curves, dtype=np.float64)
    return np.all(c == float(worst), axis=-1)


def phase_curves(results: Sequence[Any], *, spec: Any, phase_steps: int, phases: int
                 ) -> np.ndarray:
    """(S, phases) the fitness learning curves of S training results (the measure is the
    environment's: unshaped returns here, lengths for CartPole), as the search computes them."""
    from symreward.fitness import result_curve

    rows = [result_curve(r, spec, phase_steps=phase_steps, n_phases=phases).mean_length
            for r in results]
    return np.asarray(rows, dtype=np.float64).reshape(len(rows), phases)


def first_budget_off_floor(results: Sequence[Any], *, spec: Any, phase_steps: int,
                           phases: int, most_phases: int) -> tuple[int, int] | None:
    """The smallest ``phases x 2**k`` (k >= 1, at most ``most_phases``; then ``most_phases``
    itself) at which some result's fitness curve leaves the floor, and on how many results it
    does; None where none leaves it within ``most_phases``. ``results``: trainings at least
    ``most_phases x phase_steps`` long."""
    budgets = []
    p = phases * 2
    while p < most_phases:
        budgets.append(p)
        p *= 2
    budgets.append(most_phases)
    for p in budgets:
        off = ~at_floor(phase_curves(results, spec=spec, phase_steps=phase_steps, phases=p),
                        spec.worst_return)
        if off.any():
            return p, int(off.sum())
    return None


@dataclass(frozen=True)
class SignalReport:
    """What the check found. ``floored``: (arm, seeds at the floor, seeds) per arm, arms
    ``none`` and ``manual``; ``budget``: the (phases, seeds off the floor) that would see
    them, or None (not looked for, or none within the final training)."""

    env: str
    phases: int
    phase_steps: int
    floor: float | None
    floored: tuple[tuple[str, int, int], ...] = ()
    budget: tuple[int, int] | None = None
    final_phases: int | None = None

    @property
    def flat(self) -> bool:
        """Every arm sits at the floor on every seed."""
        return self.floor is not None and all(n == s for _, n, s in self.floored)

    def message(self) -> str:
        """The one line a refused search prints."""
        seeds = self.floored[0][2] if self.floored else 0
        head = (f"the fitness cannot see a difference on {self.env} at {self.phases} phases "
                f"({self.phases * self.phase_steps:,} steps): no shaping and the manual baseline "
                f"both score the floor ({self.floor:g}) on all {seeds} seeds")
        if self.budget is not None:
            p, n = self.budget
            where = (f"; at {p} phases ({p * self.phase_steps:,} steps) {n} of "
                     f"{2 * seeds} trainings leave it: --set training.phases={p}")
        else:
            where = (f"; nor does either leave it within the final training's {self.final_phases}"
                     " phases: raise training.final_steps, or use a trainer that learns the task")
        return head + where + " (or --set search.signal_check=false to search anyway)"


def signal_trees(cfg: Any) -> list[tuple[str, Any]]:
    """The two arms, as GP trees of the search's primitive set: ``none`` (the constant 0, whose
    shaped reward is the environment's own) and ``manual`` (the env's baseline)."""
    from symreward.envs.spec import env_spec
    from symreward.expr import parse_expr
    from symreward.expr.pset import gp_pset
    from symreward.search.individual import Individual

    spec = env_spec(cfg.env)
    pset = gp_pset(cfg.search.division, env=spec)
    return [("none", Individual(list(parse_expr("0", pset)))),
            ("manual", Individual(list(parse_expr(spec.manual_shaping, pset))))]


def check_signal(cfg: Any, train: Callable[[Any, Sequence[Any]], Sequence[Any]], *,
                 seeds: Sequence[int] | None = None) -> SignalReport:
    """Run the check (module docstring) for the search config ``cfg``.

    Args:
        train: ``train(cfg, jobs)`` -> one training result per :class:`TrainJob`, trained
            under ``cfg`` (its ``training.phases`` long), e.g. an in-process evaluator's.
        seeds: the agents' seeds (None: :data:`SIGNAL_SEEDS` seeds from the search's seed).
    """
    from symreward.backends.jobs import TrainJob
    from symreward.envs.spec import env_spec

    spec = env_spec(cfg.env)
    t = cfg.training
    floor = fitness_floor(spec, t.phases)
    report = SignalReport(env=spec.name, phases=t.phases, phase_steps=t.phase_steps, floor=floor)
    if floor is None or not spec.manual_shaping:
        return dataclasses.replace(report, floor=None)
    seeds = list(seeds) if seeds is not None else [cfg.seed_base + i for i in range(SIGNAL_SEEDS)]
    arms = signal_trees(cfg)
    jobs = [TrainJob(tree, s) for _, tree in arms for s in seeds]
    results = list(train(cfg, jobs))
    curves = phase_curves(results, spec=spec, phase_steps=t.phase_steps, phases=t.phases)
    floored = at_floor(curves, spec.worst_return).reshape(len(arms), len(seeds))
    report = dataclasses.replace(report, floored=tuple(
        (name, int(row.sum()), len(seeds)) for (name, _), row in zip(arms, floored)))
    if not report.flat:
        return report
    final_phases = max(t.phases, t.final_steps // t.phase_steps)
    if final_phases <= t.phases:
        return dataclasses.replace(report, final_phases=final_phases)
    longer = dataclasses.replace(cfg, training=dataclasses.replace(t, phases=final_phases))
    long_results = list(train(longer, jobs))
    budget = first_budget_off_floor(long_results, spec=spec, phase_steps=t.phase_steps,
                                    phases=t.phases, most_phases=final_phases)
    return dataclasses.replace(report, budget=budget, final_phases=final_phases)


def needs_signal_check(cfg: Any, *, resume: bool) -> bool:
    """Whether a study of ``cfg`` runs the check: ``search.signal_check`` on, a new study (a
    resumed one already chose its budget), on an environment with a floor and a manual
    baseline (an adapted gymnasium environment has none: the check has nothing to compare
    no shaping with, and no shaping at the floor alone is what shaping is for)."""
    from symreward.envs.spec import env_spec

    if resume or not cfg.search.signal_check:
        return False
    spec = env_spec(cfg.env)
    return bool(spec.manual_shaping) and fitness_floor(spec, cfg.training.phases) is not None


def refuse_without_signal(cfg: Any, *, resume: bool = False) -> SignalReport | None:
    """Run the check where :func:`needs_signal_check` says so, training in this process.

    Raises:
        NoSignalError: both arms sit at the floor (the message is :meth:`SignalReport.message`).
    """
    if not needs_signal_check(cfg, resume=resume):
        return None
    from symreward.backends.inprocess import TrainingEvaluator

    report = check_signal(cfg, lambda c, jobs: TrainingEvaluator.from_config(c).train(jobs))
    if report.flat:
        raise NoSignalError(report.message())
    return report
