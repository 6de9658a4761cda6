"""The search stages of experiments A1-A4, B and D: their groups, settings, run seeds, reuse
scope and labels (what :func:`symreward.experiments.runner.run_experiment` runs and
``experiment show`` prints).

Run seeds: every search run of the design has its own seed, appendix A's ``seed = 42 + run_id``
with ``run_id`` numbering the search runs of every shipped experiment together: experiments in
:func:`~symreward.experiments.definitions.experiment_names` order (A1, A2, A3, A4, B, C, D, V),
within one its search runs in stage order (A: its configurations in order; B: ``ppo``
evolution, ``ppo`` random search, ``dqn`` evolution, ``dqn`` random search; D: the same per
environment, environments in the definition's order). An experiment's block therefore starts
after the planned runs of the experiments before it (:func:`seed_block_start`), computed from
their definitions and the ``runs`` of ``--set``, so ``--set runs=N`` moves every later block
instead of making them overlap. ``--set seed_base=N`` shifts the whole design: the first
experiment's block starts at N instead of 42 (``config_default("seed_base")``). At the defaults
the blocks are A1 42-71, A2 72-101, A3 102-131, A4 132-161, B 162-241 and D 242-321; C has no
searches, and V's stages use their own ``seed_base`` (42, or the ``--set`` value), one seed for
every setting by design (:mod:`symreward.experiments.validity`). No two groups, of one
experiment or of two, share a run seed (:func:`check_seed_blocks` refuses a plan where they
would): sharing them would make groups of one population size identical in their first
generation, and A1's smaller populations prefixes of the larger ones.

Reuse: a search's evaluations reuse stored results of equivalent trees only within the same
run (``search.reuse = "run"``), so no two runs, and no two groups, share a result;
``--set search.reuse=store`` opts into reuse across every run of the store.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from typing import Any

from symreward.experiments.definitions import (Experiment, ExperimentError, config_default,
                                               evaluations, experiment_names, load_experiment)

__all__ = ["SearchStage", "DEFAULT_REUSE", "search_stages", "search_overrides", "differing",
           "describe", "approach_cells", "cell_prefix", "cell_prefixes", "primary_lines", "seed_block_start", "check_seed_blocks"]

#: The evaluation cache's scope for experiment searches unless ``--set search.reuse`` says
#: otherwise: results are reused only within one run.
DEFAULT_REUSE = "run"

#: Short names of config keys in labels (``search.mutation`` -> ``mutation``).
_SHORT = ("search.", "training.")


@dataclasses.dataclass(frozen=True)
class SearchStage:
    """One search group: its kind (``evolve`` | ``random``), label, dotted config settings
    (``runs``, ``seed_base`` and ``search.reuse`` included) and what sets it apart from the
    experiment's other configurations (``label``, e.g. ``"mutation = 0.2"``)."""

    kind: str
    group: str
    settings: Mapping[str, Any]
    label: str

    @property
    def runs(self) -> int:
        """Number of independent runs."""
        return int(self.settings["runs"])

    @property
    def seeds(self) -> range:
        """The runs' seeds, ``seed_base + i``."""
        base = int(self.settings["seed_base"])
        return range(base, base + self.runs)

    @property
    def evaluations(self) -> int:
        """The budget: population x generations x runs."""
        return evaluations(self.settings)


def approach_cells(exp: Experiment) -> list[tuple[str | None, str]]:
    """An ``approaches`` experiment's (env, algo) cells in run order: environments outermost
    (None for B, which has no ``envs`` and trains CartPole)."""
    return [(env, algo) for env in (exp.envs or (None,)) for algo in exp.algos]


def cell_prefix(exp: Experiment, env: str | None, algo: str) -> str:
    """The group-label prefix of one cell: ``B/<algo>`` (no envs) or ``<name>/<env>/<algo>``;
    also the cell's pairing block (``paired_by_seed``)."""
    return f"B/{algo}" if env is None else f"{exp.name}/{env}/{algo}"


def cell_prefixes(exp: Experiment) -> list[str]:
    """The group-label prefix of every cell that trains arms, in the design's order: per
    algorithm (B), per environment and algorithm (D), per variant (C); [] for the others."""
    if exp.kind == "transfer":
        return [f"{exp.name}/{v}" for v in exp.variants]
    if exp.kind != "approaches":
        return []
    if exp.envs:
        return [cell_prefix(exp, env, algo) for env in exp.envs for algo in exp.algos]
    return [cell_prefix(exp, None, algo) for algo in exp.algos]


def primary_lines(exp: Experiment) -> list[str]:
    """``exp``'s registered primary metric and comparisons as printed before it runs ([] where
    it registers none; :mod:`symreward.experiments.preregistration`)."""
    return [] if exp.primary is None else exp.primary.lines(cell_prefixes(exp))


def search_overrides(overrides: Sequence[str]) -> tuple[str, ...]:
    """``--set`` items for the searches: all but ``seed_base``, which moves the experiment's
    seed block (:func:`search_stages`) instead of giving every group the same seeds."""
    from symreward.config import parse_set

    return tuple(o for o in overrides if parse_set(o)[0] != "seed_base")


def search_stages(exp: Experiment, overrides: Sequence[str] = ()) -> list[SearchStage]:
    """The search stages of ``exp`` in run order, each with its run seeds and reuse scope (see
    the module docstring). ``overrides``: the ``--set`` items, which decide the run counts
    (``runs``) and may shift the design's seeds (``seed_base``). Experiments without searches
    of their own (C) have none; V builds its own stages (:mod:`symreward.experiments.validity`).

    Raises:
        symreward.config.ConfigError: a malformed ``--set`` item.
    """
    given = _given(overrides)
    seed = seed_block_start(exp.name, overrides)
    out = []
    for kind, group, settings, label in _raw_stages(exp):
        runs = _runs(settings, given)
        settings = {**settings, "runs": runs, "seed_base": seed}
        settings.setdefault("search.reuse", DEFAULT_REUSE)
        out.append(SearchStage(kind, group, settings, label))
        seed += runs
    return out


def seed_block_start(name: str, overrides: Sequence[str] = ()) -> int:
    """The run seed of experiment ``name``'s first search run: ``seed_base`` (42, or the
    ``--set`` value) plus the planned search runs of the shipped experiments before it in
    :func:`experiment_names` order, with the ``--set`` run count (a name that is not shipped
    starts after all of them).

    Raises:
        symreward.config.ConfigError: a malformed ``--set`` item.
    """
    given = _given(overrides)
    names = experiment_names()
    before = names[: names.index(name)] if name in names else names
    first = int(given.get("seed_base", config_default("seed_base")))
    runs = given.get("runs")
    return first + sum(_planned_runs(n, None if runs is None else int(runs)) for n in before)


def check_seed_blocks(plans: Sequence[Experiment], overrides: Sequence[str] = ()) -> None:
    """Refuse, in one line, a design in which two search groups share a run seed: the search
    stages of ``plans`` and of every shipped experiment not among them (by name), each with
    its seeds under ``overrides``. Nothing is run or written.

    Raises:
        ExperimentError: the first seed two groups share.
        symreward.config.ConfigError: a malformed ``--set`` item.
    """
    mine = {p.name for p in plans}
    design = [*plans, *(load_experiment(n) for n in experiment_names() if n not in mine)]
    owner: dict[int, str] = {}
    for exp in design:
        for stage in search_stages(exp, overrides):
            seeds = stage.seeds
            clash = next((s for s in seeds if s in owner), None)
            if clash is not None:
                raise ExperimentError(
                    f"run seed {clash} would be used by both {owner[clash]} and {stage.group}: "
                    "search seed blocks must not overlap (a definition's run counts differ from "
                    "the shipped design's); change runs for every experiment with --set runs=N")
            owner.update(dict.fromkeys(seeds, stage.group))


def _given(overrides: Sequence[str]) -> dict[str, Any]:
    from symreward.config import parse_set

    return dict(parse_set(o) for o in overrides)


def _runs(settings: Mapping[str, Any], given: Mapping[str, Any]) -> int:
    return int(given.get("runs", settings.get("runs", config_default("runs"))))


@functools.lru_cache(maxsize=64)
def _planned_runs(name: str, runs: int | None) -> int:
    """The search runs shipped experiment ``name`` plans (every group ``runs`` runs when given)."""
    given = {} if runs is None else {"runs": runs}
    return sum(_runs(settings, given) for _, _, settings, _ in _raw_stages(load_experiment(name)))


def _raw_stages(exp: Experiment) -> list[tuple[str, str, dict[str, Any], str]]:
    """(kind, group, settings without seeds, label) of every search stage, in run order."""
    raw: list[tuple[str, str, dict[str, Any], str]] = []
    if exp.kind == "grid":
        differs = differing(exp)
        for c in exp.config_settings():
            raw.append(("evolve", c.group, dict(c.settings), describe(differs[c.group])))
    elif exp.kind == "approaches":
        for env, algo in approach_cells(exp):
            settings = {**exp.search, "training.algo": algo}
            where = f"algo = {algo}"
            if env is not None:
                settings = {**settings, **exp.search_env.get(env, {}), "env": env}
                where = f"env = {env}, {where}"
            prefix = cell_prefix(exp, env, algo)
            raw.append(("evolve", f"{prefix}/search-evolve", dict(settings),
                        f"{where}, search = evolution"))
            raw.append(("random", f"{prefix}/search-random", dict(settings),
                        f"{where}, search = random"))
    return raw


def differing(exp: Experiment) -> dict[str, dict[str, Any]]:
    """A grid's configurations: group -> the keys whose values differ between them (in the
    definition's key order, config defaults where a configuration does not set a key).

    Raises:
        ExperimentError: two configurations that do not differ at all.
    """
    configs = exp.config_settings()
    keys = list(dict.fromkeys(k for c in configs for k in c.settings))

    def value(c: Any, key: str) -> Any:
        if key in c.settings:
            return c.settings[key]
        try:
            return config_default(key)
        except AttributeError:
            return None

    varying = [k for k in keys if len({repr(value(c, k)) for c in configs}) > 1]
    out = {c.group: {k: value(c, k) for k in varying} for c in configs}
    seen: dict[str, str] = {}
    for group, diff in out.items():
        shown = repr(sorted(diff.items()))
        if shown in seen and len(configs) > 1:
            raise ExperimentError(f"experiment {exp.name!r}: {seen[shown]} and {group} have the "
                                  "same settings")
        seen[shown] = group
    return out


def describe(diff: Mapping[str, Any]) -> str:
    """``{"search.mutation": 0.2}`` -> ``"mutation = 0.2"`` (keys shortened, comma-joined)."""
    def short(key: str) -> str:
        for prefix in _SHORT:
            if key.startswith(prefix):
                return key[len(prefix):]
        return key

    return ", ".join(f"{short(k)} = {v}" for k, v in diff.items())
