"""The thesis's experiments (chapter 6) as data: TOML files shipped inside this package.

Three kinds:

* ``grid`` (A1-A4): several GP configurations (one group each) under one fixed evaluation budget
  ``population x generations x runs``; the store's groups are the configurations.
* ``approaches`` (B): per algorithm, an evolution run and a random search with the same budget,
  then none / manual / random-best / evolved-best shaping retrained from scratch over many seeds.
* ``transfer`` (C): one evolved function and no shaping on the base env and every variant.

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
]

#: Lower bounds that ``scale`` never goes below (a GP population needs a tournament to choose
#: from, a learning curve needs some PPO phases, a comparison needs a few seeds).
MIN_POPULATION = 4
MIN_FINAL_STEPS = 10 * 512
MIN_FINAL_SEEDS = 5

Kind = Literal["grid", "approaches", "transfer"]
_KINDS = ("grid", "approaches", "transfer")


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
    source: str = ""

    def config_settings(self) -> list[GridConfig]:
        """``grid``: each configuration's full settings (``base`` overlaid by its own keys)."""
        return [GridConfig(c.group, {**self.base, **c.settings}) for c in self.configs]


def experiment_names() -> list[str]:
    """Names of the shipped experiments, sorted (A1, A2, A3, A4, B, C)."""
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
    if exp.kind == "transfer" and not exp.variants:
        raise ExperimentError(f"experiment {exp.name!r}: needs variants")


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
    steps (rounded to whole 512-step PPO phases) and seed counts. Generations, run counts,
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
    return dataclasses.replace(
        exp,
        base={},
        configs=tuple(GridConfig(c.group, pop(c.settings)) for c in exp.config_settings()),
        budget_per_config=None,
        search=pop(exp.search) if exp.kind == "approaches" else exp.search,
        final_steps=min(steps, exp.final_steps),
        final_seeds=min(seeds, exp.final_seeds),
    )


def with_final_training(exp: Experiment, *, steps: int | None = None,
                        seeds: int | None = None) -> Experiment:
    """B and C with explicit final-training steps and/or seed counts (None keeps the value)."""
    if exp.kind == "grid":
        return exp
    return dataclasses.replace(
        exp,
        final_steps=exp.final_steps if steps is None else int(steps),
        final_seeds=exp.final_seeds if seeds is None else int(seeds),
    )
