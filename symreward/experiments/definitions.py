"""The thesis's experiments (chapter 6) as data: TOML files shipped inside this package.

Four kinds:

* ``grid`` (A1-A4): several GP configurations (one group each) under one fixed evaluation budget
  ``population x generations x runs``; the store's groups are the configurations.
* ``approaches`` (B): per algorithm, an evolution run and a random search with the same budget,
  then none / manual / random-best / evolved-best shaping retrained from scratch over many seeds,
  and constant controls (``random_const``, ``evolved_const``: the best function's recorded mean
  shaping term as a constant) that separate reward scale from shaping. With ``envs`` (D) the
  same per environment and algorithm, each env's manual baseline its spec's
  (:attr:`symreward.envs.spec.EnvSpec.manual_shaping`) unless ``manual`` is given, final budgets
  per algorithm and env (``[final_budget.<algo>]``), per-env search settings
  (``[search_env."<env>"]``) and the potential-based arms ``manual_potential`` and
  ``evolved_potential`` (the same functions used as potentials, ``training.shaping_mode =
  "potential"``).
* ``transfer`` (C): one evolved function and no shaping on the base env and every variant.
* ``validity`` (V): does the fitness predict the final training's result? Per algorithm, a
  pool of trees (a random search, or an existing group's trees), ``candidates`` of them chosen
  evenly over the pool's fitness, their fitness under every ``schedules`` x ``fitness_steps``
  setting, and each trained for ``final_steps`` on ``final_seeds`` seeds
  (:mod:`symreward.experiments.validity`, :mod:`analysis.validity`).

``scale`` keeps an experiment's design and shrinks its budget (see :func:`scaled`); every
search configuration of an experiment keeps the same evaluation budget at every scale.

Top-level keys beside the kind's own: ``preset`` (a :data:`symreward.presets.PRESETS` name
applied to every search and to the final trainings; ``experiment run --preset`` overrides it,
:func:`with_preset`; an experiment with ``envs`` (D) has none, since a preset would override
the environments' RL Baselines3 Zoo layers) and ``final_seed_base`` (the final trainings train
on seeds ``final_seed_base + i``; appendix A's ``42 + run_id`` in B, C and D). The search runs'
seeds are not a key: :mod:`symreward.experiments.plan` computes each experiment's block from
the runs of the experiments before it.
"""

from __future__ import annotations

import dataclasses
import math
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
    "with_preset",
    "evaluations",
    "final_seed_list",
    "config_default",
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
APPROACHES = ("none", "manual", "random", "evolved", "random_const", "evolved_const",
              "manual_potential", "evolved_potential")
#: Suffix of a potential-based arm: ``evolved_potential`` trains ``evolved``'s function as a
#: potential (reward + gamma * f(s') - f(s)) instead of an additive term.
POTENTIAL_SUFFIX = "_potential"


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
    #: V: settings beside schedules x fitness_steps, at the first schedule and budget:
    #: ``(seeds, relative)`` of symreward.config.FitnessConfig (paired multi-seed fitness).
    paired: tuple[tuple[int, bool], ...] = ()
    candidates_from: str = ""
    preset: str | None = None
    final_seed_base: int = 0
    envs: tuple[str, ...] = ()
    final_budget: Mapping[str, Mapping[str, int]] = dataclasses.field(default_factory=dict)
    search_env: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)
    #: the primary metric and comparisons (``[primary]``,
    #: :mod:`symreward.experiments.preregistration`); None: none stated
    primary: Any = None
    source: str = ""

    def final_steps_for(self, env: str | None, algo: str) -> int:
        """The final trainings' env steps of one (env, algo) cell: ``final_budget[algo][env]``
        where the definition states one, else ``final_steps``."""
        return int(self.final_budget.get(algo, {}).get(env or "", self.final_steps))

    def cell(self, env: str | None, algo: str) -> Experiment:
        """This experiment with ``final_steps`` set to the (env, algo) cell's budget (what the
        runner trains and the searches' ``fitness.schedule = final`` schedules over)."""
        steps = self.final_steps_for(env, algo)
        return self if steps == self.final_steps else dataclasses.replace(self, final_steps=steps)

    def config_settings(self) -> list[GridConfig]:
        """``grid``: each configuration's full settings (``base`` overlaid by its own keys)."""
        return [GridConfig(c.group, {**self.base, **c.settings}) for c in self.configs]


#: The arms of every variant of a transfer experiment (C): the function, no shaping, and its
#: constant control.
TRANSFER_ARMS: tuple[str, ...] = ("shaped", "none", "shaped_const")


def experiment_names() -> list[str]:
    """Names of the shipped experiments, sorted (A1, A2, A3, A4, B, C, D, V): also the order of
    the design's search seed blocks (:func:`symreward.experiments.plan.seed_block_start`)."""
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
    if "search_seed_base" in data:
        raise ExperimentError(f"experiment {name!r}: search seeds are computed from the runs of "
                              "the experiments before it (symreward.experiments.plan), not a "
                              "search_seed_base key")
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
        paired=tuple(_paired_setting(name, v) for v in data.get("paired", ())),
        preset=_optional_str(name, data, "preset"),
        final_seed_base=_optional_seed(name, data, "final_seed_base") or 0,
        envs=tuple(str(e) for e in data.get("envs", ())),
        final_budget={str(a): {str(e): int(n) for e, n in dict(cell).items()}
                      for a, cell in dict(data.get("final_budget", {})).items()},
        search_env={str(e): dict(v) for e, v in dict(data.get("search_env", {})).items()},
        source=source,
    )
    if exp.final_budget and not exp.final_steps:  # the longest cell stands for the whole
        exp = dataclasses.replace(exp, final_steps=max(
            n for cell in exp.final_budget.values() for n in cell.values()))
    if "primary" in data:
        from symreward.experiments.preregistration import (PreregistrationError,
                                                           parse_preregistration)

        if exp.kind not in ("approaches", "transfer"):
            raise ExperimentError(f"experiment {name!r}: [primary] names comparisons of trained "
                                  "arms, which only approaches and transfer experiments have")
        arms = exp.approaches if exp.kind == "approaches" else TRANSFER_ARMS
        try:
            primary = parse_preregistration(name, data["primary"], arms=tuple(arms))
        except PreregistrationError as exc:
            raise ExperimentError(str(exc)) from None
        exp = dataclasses.replace(exp, primary=primary)
    _check(exp)
    return exp


def _optional_str(name: str, data: Mapping[str, Any], key: str) -> str | None:
    value = data.get(key)
    if value is not None and not (isinstance(value, str) and value):
        raise ExperimentError(f"experiment {name!r}: {key} must be a non-empty string")
    return value


def _optional_seed(name: str, data: Mapping[str, Any], key: str) -> int | None:
    value = data.get(key)
    if value is not None and not (isinstance(value, int) and not isinstance(value, bool)
                                  and value >= 0):
        raise ExperimentError(f"experiment {name!r}: {key} must be an integer >= 0")
    return value


def _grid_config(name: str, raw: dict[str, Any]) -> GridConfig:
    settings = dict(raw)
    group = settings.pop("group", None)
    if not isinstance(group, str) or not group:
        raise ExperimentError(f"experiment {name!r}: every [[configs]] entry needs a group")
    return GridConfig(group, settings)


def _check(exp: Experiment) -> None:
    for settings in [exp.base, exp.search, *(c.settings for c in exp.configs)]:
        if "seed_base" in settings and exp.kind != "validity":
            raise ExperimentError(f"experiment {exp.name!r}: run seeds come from the design's "
                                  "seed blocks (symreward.experiments.plan), not a seed_base key")
    if exp.kind == "grid":
        if not exp.configs:
            raise ExperimentError(f"experiment {exp.name!r}: a grid needs [[configs]]")
        if exp.budget_per_config is not None:
            for c in exp.config_settings():
                budget = evaluations(c.settings)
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
    if exp.kind == "approaches":
        _check_envs(exp)
    if exp.envs and exp.preset is not None:
        raise ExperimentError(_preset_with_envs(exp, exp.preset))
    if exp.kind == "transfer" and not exp.variants:
        raise ExperimentError(f"experiment {exp.name!r}: needs variants")
    if exp.kind == "validity":
        _check_validity(exp)


def _check_envs(exp: Experiment) -> None:
    """D's own fields: known environments (their canonical names), budgets and search
    settings only for the experiment's algorithms and environments, no env key of its own."""
    from symreward.envs.spec import env_spec

    for env in exp.envs:
        try:
            canonical = env_spec(env).name
        except (KeyError, ValueError) as exc:
            raise ExperimentError(f"experiment {exp.name!r}: {exc}") from None
        if canonical != env:
            raise ExperimentError(f"experiment {exp.name!r}: write env {env!r} as {canonical!r}")
    if "env" in exp.search:
        raise ExperimentError(f"experiment {exp.name!r}: the environments come from envs, "
                              "not a search key env")
    for algo, cell in exp.final_budget.items():
        if algo not in exp.algos or any(e not in exp.envs for e in cell):
            raise ExperimentError(f"experiment {exp.name!r}: final_budget names {algo}/"
                                  f"{', '.join(cell)}, not among algos x envs")
        if any(n < 1 for n in cell.values()):
            raise ExperimentError(f"experiment {exp.name!r}: final_budget steps must be >= 1")
    for env, settings in exp.search_env.items():
        if env not in exp.envs:
            raise ExperimentError(f"experiment {exp.name!r}: search_env names {env!r}, "
                                  "not one of envs")
        if {"env", "runs", "search.population", "search.generations"} & set(settings):
            raise ExperimentError(f"experiment {exp.name!r}: search_env may not set env, runs, "
                                  "population or generations (the budgets stay equal)")


def _paired_setting(name: str, value: Any) -> tuple[int, bool]:
    """One ``paired`` entry of V: ``{seeds = S, relative = true|false}``."""
    if (not isinstance(value, dict) or set(value) != {"seeds", "relative"}
            or not isinstance(value["seeds"], int) or isinstance(value["seeds"], bool)
            or value["seeds"] < 1 or not isinstance(value["relative"], bool)):
        raise ExperimentError(f"experiment {name!r}: each paired setting must be "
                              f"{{seeds = S >= 1, relative = true|false}}, got {value!r}")
    return int(value["seeds"]), bool(value["relative"])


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


def evaluations(settings: Mapping[str, Any]) -> int:
    """population x generations x runs of one configuration (config defaults where absent)."""
    from symreward.config import RunConfig

    d = RunConfig()
    pop = settings.get("search.population", d.search.population)
    gens = settings.get("search.generations", d.search.generations)
    runs = settings.get("runs", d.runs)
    return int(pop) * int(gens) * int(runs)


def config_default(key: str) -> Any:
    """The :class:`symreward.config.RunConfig` default of a dotted key."""
    from symreward.config import RunConfig

    node: Any = RunConfig()
    for part in key.split("."):
        node = getattr(node, part)
    return node


def final_seed_list(exp: Experiment) -> list[int]:
    """The seeds of every final training: ``final_seed_base + i`` for i < ``final_seeds``."""
    return [exp.final_seed_base + i for i in range(exp.final_seeds)]


def scaled(exp: Experiment, scale: float) -> Experiment:
    """The same experiment with its budget multiplied by ``scale`` (0 < scale <= 1).

    What shrinks: GP population sizes; B, C and D's final training steps (rounded to whole
    512-step PPO phases; each of D's per-cell budgets likewise) and seed counts; V's
    candidates, pool and fitness budgets as well (:func:`_scaled_validity`). Generations, run
    counts, probabilities and tournament sizes stay as designed. A grid's configurations keep one common evaluation budget
    ``population x generations x runs`` (:func:`_scaled_grid`), so A1's designs stay
    comparable at every scale; B's evolution and random search share their settings, so their
    budgets stay equal too. Floors: :data:`MIN_POPULATION`, :data:`MIN_FINAL_STEPS`,
    :data:`MIN_FINAL_SEEDS`. The scaled definition passes the same checks as a shipped one
    (the grid's budget included).

    Raises:
        ExperimentError: scale outside (0, 1].
    """
    if not (0.0 < scale <= 1.0):
        raise ExperimentError(f"scale must be in (0, 1], got {scale}")
    if scale == 1.0:
        return exp

    steps = max(MIN_FINAL_STEPS, round(exp.final_steps * scale / 512) * 512) if exp.final_steps else 0
    seeds = max(MIN_FINAL_SEEDS, round(exp.final_seeds * scale)) if exp.final_seeds else 0
    if exp.kind == "validity":
        return _scaled_validity(exp, scale, min(steps, exp.final_steps), min(seeds, exp.final_seeds))
    configs, budget = _scaled_grid(exp, scale) if exp.kind == "grid" else ((), None)
    out = dataclasses.replace(
        exp,
        base={},
        configs=configs,
        budget_per_config=budget,
        search=_scaled_population(exp.search, scale) if exp.kind == "approaches" else exp.search,
        final_steps=min(steps, exp.final_steps),
        final_seeds=min(seeds, exp.final_seeds),
        final_budget={a: {e: _scaled_steps(n, scale) for e, n in cell.items()}
                      for a, cell in exp.final_budget.items()},
    )
    _check(out)
    return out


def _scaled_steps(steps: int, scale: float) -> int:
    """``steps`` x ``scale`` in whole 512-step phases, at least :data:`MIN_FINAL_STEPS`, at most
    ``steps``."""
    return min(steps, max(MIN_FINAL_STEPS, round(steps * scale / 512) * 512))


def _scaled_population(settings: Mapping[str, Any], scale: float) -> dict[str, Any]:
    out = dict(settings)
    full = out.get("search.population", config_default("search.population"))
    out["search.population"] = min(full, max(MIN_POPULATION, round(full * scale)))
    return out


def _scaled_grid(exp: Experiment, scale: float) -> tuple[tuple[GridConfig, ...], int | None]:
    """A grid's configurations at ``scale``, and their common budget.

    Each configuration keeps its generations and runs; its population becomes
    ``budget / (generations x runs)``, where the budget is the multiple of every
    configuration's ``generations x runs`` nearest ``scale`` x the full budget (at least the
    smallest one that gives every population :data:`MIN_POPULATION`, at most the full budget).
    Rounding each population on its own would not keep the budgets equal (A1 at 0.01 would run
    4 x 30, 4 x 25 and 5 x 15 evaluations per run). A grid whose configurations have unequal
    budgets at full scale has none to keep: each population is scaled on its own.
    """
    full = exp.config_settings()
    per_member = [int(c.settings.get("search.generations", config_default("search.generations")))
                  * int(c.settings.get("runs", config_default("runs"))) for c in full]
    budgets = {evaluations(c.settings) for c in full}
    if len(budgets) != 1:
        return tuple(GridConfig(c.group, _scaled_population(c.settings, scale)) for c in full), None
    whole = budgets.pop()
    unit = math.lcm(*per_member)
    least = math.ceil(max(MIN_POPULATION * n for n in per_member) / unit)
    units = max(least, round(whole * scale / unit))
    budget = min(units * unit, whole) if whole % unit == 0 else units * unit
    configs = tuple(GridConfig(c.group, {**c.settings, "search.population": budget // n})
                    for c, n in zip(full, per_member))
    return configs, budget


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


def with_preset(exp: Experiment, name: str | None, *, only_with_preset: bool = False) -> Experiment:
    """``exp`` with the preset ``name`` (``experiment run --preset``) instead of its own;
    ``"none"`` runs it without a preset, None keeps the definition's. ``only_with_preset``
    (``experiment run all``): leave an experiment whose definition has no preset (D, V) as it
    is.

    Raises:
        ExperimentError: a preset other than ``none`` for an experiment with ``envs`` (D): its
            cells train with each environment's Zoo layer, which load_config applies before a
            preset, so the preset would override it.
    """
    if name is None or (only_with_preset and exp.preset is None):
        return exp
    chosen = None if name.strip().lower() == "none" else name
    if chosen is not None and exp.envs:
        raise ExperimentError(_preset_with_envs(exp, chosen))
    return dataclasses.replace(exp, preset=chosen)


def _preset_with_envs(exp: Experiment, preset: str) -> str:
    return (f"experiment {exp.name} takes no preset ({preset!r}): its cells train with each "
            "environment's RL Baselines3 Zoo layer, which a preset would override")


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
    """B, C, D and V with explicit final-training steps and/or seed counts (None keeps the
    value); explicit steps replace D's per-cell budgets too."""
    if exp.kind == "grid":
        return exp
    return dataclasses.replace(
        exp,
        final_steps=exp.final_steps if steps is None else int(steps),
        final_budget=exp.final_budget if steps is None else {},
        final_seeds=exp.final_seeds if seeds is None else int(seeds),
    )
