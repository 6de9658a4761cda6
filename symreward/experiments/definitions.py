"""The thesis's experiments (chapter 6) as data: TOML files shipped inside this package.

Three kinds:

* ``grid`` (A1-A4): several GP configurations (one group each) under one fixed evaluation budget
  ``population x generations x runs``; the store's groups are the configurations.
* ``approaches`` (B): per algorithm, an evolution run and a random search with the same budget,
  then none / manual / random-best / evolved-best shaping retrained from scratch over many seeds,
  and constant controls (``random_const``, ``evolved_const``: the best function's recorded mean
  shaping term as a constant) that separate reward scale from shaping.
* ``transfer`` (C): one evolved function and no shaping on the base env and every variant.
* ``validity`` (V): does the fitness predict the final training's result? Per algorithm, a
  pool of trees (a random search, or an existing group's trees), ``candidates`` of them chosen
  evenly over the pool's fitness, their fitness under every ``schedules`` x ``fitness_steps``
  setting, and each trained for ``final_steps`` on ``final_seeds`` seeds
  (:mod:`symreward.experiments.validity`, :mod:`analysis.validity`).

``scale`` keeps an experiment's design and shrinks its budget (see :func:`scaled`).
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from typing import Any, Literal

__all__ = [
    "ExperimentError",
    "GridConfig",
    "Experiment",
    "experiment_names",
    "load_experiment",
    "scaled",
    "with_final_training",
    "MIN_POPULATION",
    "MIN_FINAL_STEPS",
    "MIN_FINAL_SEEDS",
    "MIN_CANDIDATES",
    "with_candidates_from",
]

#: Lower bounds that ``scale`` never goes below (a GP population needs a tournament to choose
#: from, a learning curve needs some PPO phases, a comparison needs a few seeds).
MIN_POPULATION = 4
MIN_FINAL_STEPS = 10 * 512
MIN_FINAL_SEEDS = 5
#: V needs a few candidates for a rank correlation to mean anything.
MIN_CANDIDATES = 4
#: The shortest fitness run ``scale`` makes for V: one 512-step PPO phase.
_MIN_FITNESS_STEPS = 512

Kind = Literal["grid", "approaches", "transfer", "validity"]
_KINDS = ("grid", "approaches", "transfer", "validity")
_SCHEDULES = ("final", "compressed")
#: B's arms: the four approaches and the constant controls of the two searched functions.
APPROACHES = ("none", "manual", "random", "evolved", "random_const", "evolved_const")


class ExperimentError(ValueError):
    """An unknown experiment, a malformed definition or a bad scale."""


@dataclass(frozen=True)
class GridConfig:
    """One configuration of a ``grid`` experiment: its group label and its config keys."""

    group: str
    settings: Mapping[str, Any]


@dataclass(frozen=True)
class Experiment:
    """A parsed experiment definition.

    ``base`` / ``GridConfig.settings`` / ``search`` hold dotted :mod:`symreward.config` keys
    (``"search.population"``, ``"runs"``, ``"training.algo"``); they are validated when the
    experiment runs, by the same code that validates ``--set``.
    """

    name: str
    title: str
    thesis: str
    kind: Kind
    base: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    configs: tuple[GridConfig, ...] = ()
    budget_per_config: int | None = None
    algos: tuple[str, ...] = ()
    approaches: tuple[str, ...] = ()
    manual: str = ""
    search: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    algo: str = "ppo"
    variants: tuple[str, ...] = ()
    expr_from_group: str = ""
    thesis_expr: str = ""
    final_steps: int = 0
    final_seeds: int = 0
    candidates: int = 0
    pool_population: int = 0
    schedules: tuple[str, ...] = ()
    fitness_steps: tuple[int, ...] = ()
    candidates_from: str = ""
    source: str = ""

    def config_settings(self) -> list[GridConfig]:
        """``grid``: each configuration's full settings (``base`` overlaid by its own keys)."""
        return [GridConfig(c.group, {**self.base, **c.settings}) for c in self.configs]


def experiment_names() -> list[str]:
    """Names of the shipped experiments, sorted (A1, A2, A3, A4, B, C, V)."""
    files = resources.files(__package__)
    return sorted(p.name[: -len(".toml")] for p in files.iterdir() if p.name.endswith(".toml"))


def load_experiment(name: str) -> Experiment:
    """Parse the shipped definition ``name`` (case-insensitive).

    Raises:
        ExperimentError: unknown name or malformed file.
    """
    names = experiment_names()
    match = {n.lower(): n for n in names}.get(name.strip().lower())
    if match is None:
        raise ExperimentError(f"unknown experiment {name!r}; known: {', '.join(names)}")
    text = resources.files(__package__).joinpath(f"{match}.toml").read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:  # a packaging bug, but say where
        raise ExperimentError(f"experiment {match}: {exc}") from None
    return _parse(data, source=text)


def _parse(data: dict[str, Any], *, source: str) -> Experiment:
    name = str(data.get("name", ""))
    kind = data.get("kind")
    if kind not in _KINDS:
        raise ExperimentError(f"experiment {name!r}: kind must be one of {', '.join(_KINDS)}")
    exp = Experiment(
        name=name,
        title=str(data.get("title", "")),
        thesis=str(data.get("thesis", "")),
        kind=kind,
        base=dict(data.get("base", {})),
        configs=tuple(_grid_config(name, c) for c in data.get("configs", [])),
        budget_per_config=data.get("budget_per_config"),
        algos=tuple(data.get("algos", ())),
        approaches=tuple(data.get("approaches", ())),
        manual=str(data.get("manual", "")),
        search=dict(data.get("search", {})),
        algo=str(data.get("algo", "ppo")),
        variants=tuple(data.get("variants", ())),
        expr_from_group=str(data.get("expr_from_group", "")),
        thesis_expr=str(data.get("thesis_expr", "")),
        final_steps=int(data.get("final_steps", 0)),
        final_seeds=int(data.get("final_seeds", 0)),
        candidates=int(data.get("candidates", 0)),
        pool_population=int(data.get("pool_population", 0)),
        schedules=tuple(data.get("schedules", ())),
        fitness_steps=tuple(int(v) for v in data.get("fitness_steps", ())),
        source=source,
    )
    _check(exp)
    return exp


def _grid_config(name: str, raw: dict[str, Any]) -> GridConfig:
    settings = dict(raw)
    group = settings.pop("group", None)
    if not isinstance(group, str) or not group:
        raise ExperimentError(f"experiment {name!r}: every [[configs]] entry needs a group")
    return GridConfig(group, settings)


def _check(exp: Experiment) -> None:
    if exp.kind == "grid":
        if not exp.configs:
            raise ExperimentError(f"experiment {exp.name!r}: a grid needs [[configs]]")
        if exp.budget_per_config is not None:
            for c in exp.config_settings():
                budget = _evaluations(c.settings)
                if budget != exp.budget_per_config:
                    raise ExperimentError(
                        f"experiment {exp.name!r}: {c.group} has {budget} evaluations,"
                        f" budget_per_config is {exp.budget_per_config}"
                    )
    else:
        if exp.final_steps < 1 or exp.final_seeds < 1:
            raise ExperimentError(f"experiment {exp.name!r}: final_steps and final_seeds must be >= 1")
    if exp.kind == "approaches" and not (exp.algos and exp.approaches):
        raise ExperimentError(f"experiment {exp.name!r}: needs algos and approaches")
    unknown = [a for a in exp.approaches if a not in APPROACHES]
    if unknown:
        raise ExperimentError(f"experiment {exp.name!r}: unknown approaches {unknown}; "
                              f"known: {', '.join(APPROACHES)}")
    if exp.kind == "transfer" and not exp.variants:
        raise ExperimentError(f"experiment {exp.name!r}: needs variants")
    if exp.kind == "validity":
        _check_validity(exp)


def _check_validity(exp: Experiment) -> None:
    """V's own fields: algorithms, enough candidates, known schedules, positive budgets."""
    if not exp.algos:
        raise ExperimentError(f"experiment {exp.name!r}: needs algos")
    if exp.candidates < MIN_CANDIDATES or exp.pool_population < exp.candidates:
        raise ExperimentError(f"experiment {exp.name!r}: needs candidates >= {MIN_CANDIDATES} "
                              "and pool_population >= candidates")
    if not exp.schedules or any(s not in _SCHEDULES for s in exp.schedules):
        raise ExperimentError(f"experiment {exp.name!r}: schedules must be some of "
                              f"{', '.join(_SCHEDULES)}")
    if not exp.fitness_steps or min(exp.fitness_steps) < 1:
        raise ExperimentError(f"experiment {exp.name!r}: fitness_steps must be >= 1")


def _evaluations(settings: Mapping[str, Any]) -> int:
    """population x generations x runs of one configuration (config defaults where absent)."""
    from symreward.config import RunConfig

    d = RunConfig()
    pop = settings.get("search.population", d.search.population)
    gens = settings.get("search.generations", d.search.generations)
    runs = settings.get("runs", d.runs)
    return int(pop) * int(gens) * int(runs)


def _default_population() -> int:
    from symreward.config import SearchConfig

    return SearchConfig().population


def scaled(exp: Experiment, scale: float) -> Experiment:
    """The same experiment with its budget multiplied by ``scale`` (0 < scale <= 1).

    What shrinks: GP population sizes (so evaluations per configuration shrink by ``scale`` and
    the ratios between A1's population x generation designs are kept); B and C's final training
    steps (rounded to whole 512-step PPO phases) and seed counts; V's candidates, pool and
    fitness budgets as well (:func:`_scaled_validity`). Generations, run counts,
    probabilities and tournament sizes stay as designed. Floors: :data:`MIN_POPULATION`,
    :data:`MIN_FINAL_STEPS`, :data:`MIN_FINAL_SEEDS`.

    Raises:
        ExperimentError: scale outside (0, 1].
    """
    if not (0.0 < scale <= 1.0):
        raise ExperimentError(f"scale must be in (0, 1], got {scale}")
    if scale == 1.0:
        return exp

    def pop(settings: Mapping[str, Any]) -> dict[str, Any]:
        out = dict(settings)
        full = out.get("search.population", _default_population())
        out["search.population"] = max(MIN_POPULATION, round(full * scale))
        return out

    steps = max(MIN_FINAL_STEPS, round(exp.final_steps * scale / 512) * 512) if exp.final_steps else 0
    seeds = max(MIN_FINAL_SEEDS, round(exp.final_seeds * scale)) if exp.final_seeds else 0
    if exp.kind == "validity":
        return _scaled_validity(exp, scale, min(steps, exp.final_steps), min(seeds, exp.final_seeds))
    return dataclasses.replace(
        exp,
        base={},
        configs=tuple(GridConfig(c.group, pop(c.settings)) for c in exp.config_settings()),
        budget_per_config=None,
        search=pop(exp.search) if exp.kind == "approaches" else exp.search,
        final_steps=min(steps, exp.final_steps),
        final_seeds=min(seeds, exp.final_seeds),
    )


def _scaled_validity(exp: Experiment, scale: float, steps: int, seeds: int) -> Experiment:
    """V at ``scale``: candidates, pool, fitness budgets (whole 512-step phases, at least one)
    and final training shrink; the final training stays at least as long as the longest
    fitness run, which is its beginning."""
    candidates = min(exp.candidates, max(MIN_CANDIDATES, round(exp.candidates * scale)))
    pool = min(exp.pool_population, max(candidates, round(exp.pool_population * scale)))
    budgets = tuple(dict.fromkeys(
        max(_MIN_FITNESS_STEPS, round(s * scale / 512) * 512) for s in exp.fitness_steps))
    return dataclasses.replace(exp, candidates=candidates, pool_population=pool,
                               fitness_steps=budgets, final_steps=max(steps, *budgets),
                               final_seeds=seeds)


def with_candidates_from(exp: Experiment, group: str | None) -> Experiment:
    """V with its candidates taken from the trees of an existing search group of the store
    (``group``; ``{algo}`` in it is replaced by each algorithm) instead of its own pool.

    Raises:
        ExperimentError: ``group`` given for an experiment other than V.
    """
    if not group:
        return exp
    if exp.kind != "validity":
        raise ExperimentError(f"--candidates-from is for experiment V, not {exp.name}")
    return dataclasses.replace(exp, candidates_from=group)


def with_final_training(exp: Experiment, *, steps: int | None = None,
                        seeds: int | None = None) -> Experiment:
    """B, C and V with explicit final-training steps and/or seed counts (None keeps the value)."""
    if exp.kind == "grid":
        return exp
    return dataclasses.replace(
        exp,
        final_steps=exp.final_steps if steps is None else int(steps),
        final_seeds=exp.final_seeds if seeds is None else int(seeds),
    )
