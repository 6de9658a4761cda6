"""The run configuration of ``symreward evolve`` / ``random-search``: frozen dataclasses.

Layers, later ones win: the defaults below (the thesis's final setup, section 5.2.3 and appendix A)
-> the chosen env's layer (:func:`env_layer`) -> a named preset (``--preset NAME``) -> the
``quick`` preset (``--quick``) -> a TOML file (``--config``) -> command-line shortcuts
(``--algo``, ``--env``, ``--runs``, ...) -> ``--set key=value`` overrides. Keys are dotted paths:
``runs``, ``search.population``, ``fitness.lambda_domain``, ``training.ppo.learning_rate``.
In a TOML file the same keys are tables::

    runs = 3
    [search]
    population = 64
    [training.ppo]
    learning_rate = 3e-4

The ``[training.ppo]`` / ``[training.dqn]`` tables are the trainers' own hyperparameter classes
(:class:`symreward.hyperparams.PPOHyperparams` / ``DQNHyperparams``), declared once there with
their rules. Every key and value is checked; a :class:`ConfigError` names the offending key.
The resolved config serialises to JSON (:func:`to_json`), which the store keeps with every run,
and loads back with :func:`from_dict`.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from symreward.hyperparams import (
    FINAL_STEPS,
    MAX_EVAL_EPISODES,
    MAX_STEPS,
    DQNHyperparams,
    EvalConfig,
    FieldError,
    PPOHyperparams,
    rule,
    rule_problem,
)

__all__ = [
    "ConfigError",
    "MAX_SEED",
    "MAX_POPULATION",
    "MAX_BATCH",
    "MAX_RUNS",
    "MAX_GENERATIONS",
    "MAX_TOURNAMENT",
    "MAX_DOMAIN_SAMPLES",
    "MAX_STEPS",
    "MAX_EVAL_EPISODES",
    "SearchConfig",
    "FitnessConfig",
    "PPOHyperparams",
    "DQNHyperparams",
    "TrainingConfig",
    "TrackingConfig",
    "RunConfig",
    "EnvRecord",
    "env_layer",
    "QUICK_PRESET",
    "EXECUTION_KEYS",
    "load_config",
    "parse_set",
    "from_dict",
    "to_dict",
    "to_json",
    "flatten",
    "diff_configs",
    "LEGACY_VALUES",
    "with_legacy_values",
    "comparable_configs",
    "set_items",
    "named_by_option",
]


class ConfigError(ValueError):
    """A bad config key or value. ``key`` is the dotted key it is about."""

    def __init__(self, key: str, message: str, *, name_key: bool = True,
                 source: str = "") -> None:
        super().__init__(f"config key {key!r}: {message}" if key and name_key else message)
        self.key = key
        self.source = source
        """``"file"`` where the value at fault is the TOML file's (a later layer may set the same
        key), else ``""``."""


MAX_SEED: int = 2**32 - 1
"""Largest run seed (``seed_base + runs - 1``). The search seeds numpy's global RNG with the run
seed, and ``np.random.seed`` takes 0 .. 2**32 - 1; numpy's ``SeedSequence``, the agents' random
streams and SQLite's INTEGER take more, so this is the binding limit."""

MAX_POPULATION: int = 100_000
"""Largest ``search.population``: 200 times the thesis's 500, far beyond what any study here
trains, and small enough that one generation's trees and records fit in memory."""

MAX_BATCH: int = 4096
"""Largest ``training.max_batch`` (agents trained in one call); ``symreward train`` takes at most
as many seeds at once."""

MAX_RUNS: int = 10_000
"""Largest ``runs``: each run is a whole search (the thesis's 500 x 15 takes hours), and the
study's start creates every run's row in one transaction before the first generation."""

MAX_GENERATIONS: int = 100_000
"""Largest ``search.generations``: 6,700 times the thesis's 15."""

MAX_TOURNAMENT: int = 1000
"""Largest ``search.tournament``: DEAP draws that many aspirants (with replacement) for every
individual it selects. At 1,000 a tournament over the thesis's population of 500 already picks
its best individual in 86 % of the draws (1 - e**-2); the thesis uses 5."""

MAX_DOMAIN_SAMPLES: int = 1_000_000
"""Largest ``fitness.domain_samples``: the states are held as float64 (32 MB for CartPole's 4
variables at the bound) and every candidate is evaluated on all of them; the default is 1,000."""

MAX_FITNESS_SEEDS: int = 256
"""Most agent seeds per candidate (``fitness.seeds``) and per re-scored pick
(``search.rescore_seeds``): each seed is one whole fitness training."""


@dataclass(frozen=True)
class SearchConfig:
    """The GP search (thesis 5.2.3; defaults are the final setup A1/A2/A4: 500 x 15, k=5)."""

    population: int = field(default=500, metadata=rule(">=2", most=MAX_POPULATION))
    generations: int = field(default=15, metadata=rule(">=1", most=MAX_GENERATIONS))
    tournament: int = field(default=5, metadata=rule(
        ">=1", "aspirants per selection (drawn with replacement)", most=MAX_TOURNAMENT))
    mutation: float = field(default=0.3, metadata=rule("prob", "varAnd mutation probability"))
    crossover: float = field(default=0.5, metadata=rule("prob", "varAnd crossover probability"))
    elitism: int = field(default=0, metadata=rule(">=0", "best individuals copied unchanged"))
    init_min_depth: int = field(default=1, metadata=rule(">=0", "genHalfAndHalf min_"))
    init_max_depth: int = field(default=3, metadata=rule(">=0", "genHalfAndHalf max_"))
    mut_min_depth: int = field(default=0, metadata=rule(">=0", "mutUniform genFull min_"))
    mut_max_depth: int = field(default=2, metadata=rule(">=0", "mutUniform genFull max_"))
    max_depth: int = field(default=17, metadata=rule(">=1", "staticLimit on both operators"))
    seed_exprs: tuple[str, ...] = field(
        default=(), metadata=rule("", "manual individuals injected into the first population")
    )
    racing: tuple[int, ...] = field(default=(), metadata=rule(
        "", "successive halving over the common seeds: seed counts per rung, e.g. [1, 4, 16] "
        "(the last equals fitness.seeds); [] = off"))
    racing_keep: float = field(default=0.25, metadata=rule(
        "prob", "fraction of a rung's candidates promoted to the next"))
    rescore_top: int = field(default=0, metadata=rule(
        ">=0", "at the end of each run, re-score its best N distinct trees on held-out seeds; "
        "the run's pick is the best re-scored one (0 = off)", most=MAX_POPULATION))
    rescore_seeds: int = field(default=10, metadata=rule(
        ">=1", "held-out agent seeds per re-scored tree (none used by the search)",
        most=MAX_FITNESS_SEEDS))
    signal_check: bool = field(default=True, metadata=rule(
        "", "before a new search on a sparse task, train no shaping and the manual baseline at "
        "the fitness budget on 3 seeds; refuse if both score the floor (symreward.search.signal)"))
    reuse: str = field(
        default="store",
        metadata=rule("choice:store,run,off", "reuse results of equivalent trees across ..."),
    )
    division: str = field(
        default="signed",
        metadata=rule("choice:signed,thesis", "protected division: signed div (a / b, sign kept) "
                      "or the thesis's adiv (a / (|b| + 1e-6)); part of keys and fingerprints"),
    )
    primitives: tuple[str, ...] = field(
        default=("add", "sub", "mul", "div", "pow", "neg", "abs"),
        metadata=rule("", "the operators the GP builds trees from: the thesis's set (default; "
                      "div is the division search.division picks) and any of the protected "
                      "sin, cos, exp, log, tanh, min, max; another set is part of the "
                      "evaluation fingerprint"),
    )


@dataclass(frozen=True)
class FitnessConfig:
    """Weights and thresholds of the fitness (see :mod:`symreward.fitness`).

    ``domain_low`` / ``domain_high`` bound the box (one bound per variable of the env's spec;
    CartPole: x, v, theta, omega) that the domain and the constant penalties sample. Choosing
    another env sets them to its spec's observation box (:func:`env_layer`). x and theta use the observation space's bounds (+-4.8, +-0.418);
    v and omega are unbounded there, so the box uses +-3.0 and +-3.5, which covers what CartPole
    produces before an episode terminates.

    The thesis gives no values for the weights. The defaults are this toolkit's choice, on the
    scale of ``performance`` (a sum of 50 per-phase mean lengths, at most 50 x 500 = 25,000;
    an unshaped PPO agent scores about 6,000-9,500). ``lambda_domain = 25,000`` makes the
    thesis's [0, 1] range bind: a tree that violates it by 1 on every domain state loses at
    least everything a curve can earn, so it scores at most 0, below the unshaped baseline (the
    former default of 100 cost it 1-2% of a typical score and never bound). Smaller violations
    cost in proportion (a mean violation of 0.01 costs 250, half a phase at 500 steps). For
    ``training.phases = P`` the same guarantee needs ``lambda_domain >= 500 * P``. A constant
    function costs 1000 ("a strong penalty"); forgetting and volatility are recorded but weigh 0
    unless set.

    ``domain`` says how the range is enforced: ``penalty`` (default) subtracts
    ``lambda_domain * domain``; ``clip`` clips the shaping function to [0, 1] while training
    (the domain and constant penalties then see the clipped values, so ``domain`` is 0); ``off``
    neither (``domain`` is still recorded). Penalty is the default because it is the thesis's
    design and keeps the search's functions inside the range without changing what the agent
    is trained on; ``clip`` is the alternative for comparison.

    ``schedule``: ``final`` (default) trains each candidate as the first ``phases`` phases of
    the final training of ``training.final_steps`` steps (the learning rate anneals, and DQN's
    epsilon decays, over the final training's length; DQN's learning starts at the same absolute
    step), so the fitness measures the beginning of the run it is meant to predict.
    ``compressed`` runs the schedules over the fitness run alone (the behaviour before this
    option existed).
    """

    lambda_domain: float = field(default=25_000.0, metadata=rule(">=0.0"))
    lambda_const: float = field(default=1000.0, metadata=rule(">=0.0"))
    const_threshold: float = field(default=1e-6, metadata=rule(">=0.0", "variance threshold"))
    lambda_forgetting: float = field(default=0.0, metadata=rule(">=0.0"))
    lambda_volatility: float = field(default=0.0, metadata=rule(">=0.0"))
    domain_samples: int = field(default=1000, metadata=rule(">=2", most=MAX_DOMAIN_SAMPLES))
    domain_seed: int = field(default=0, metadata=rule(">=0"))
    domain_low: tuple[float, ...] = field(default=(-4.8, -3.0, -0.418, -3.5), metadata=rule(
        "", "one bound per variable of env's spec (checked against it)"))
    domain_high: tuple[float, ...] = field(default=(4.8, 3.0, 0.418, 3.5), metadata=rule(
        "", "one bound per variable of env's spec (checked against it)"))
    domain: str = field(default="penalty", metadata=rule(
        "choice:penalty,clip,off", "how the [0, 1] range is enforced"))
    schedule: str = field(default="final", metadata=rule(
        "choice:final,compressed", "final: the fitness run is the start of the final training"))
    seeds: int = field(default=1, metadata=rule(
        ">=1", "agent seeds per candidate; above 1 (or with relative) every candidate of a "
        "generation trains on the same seeds (common random numbers)", most=MAX_FITNESS_SEEDS))
    relative: bool = field(default=False, metadata=rule(
        "", "select on the paired improvement over the unshaped baseline trained on the same "
        "seeds (stored in every generation), instead of the absolute score"))


@dataclass(frozen=True)
class TrainingConfig:
    """The short training run that scores one candidate.

    A *phase* is one PPO iteration (``num_envs * num_steps`` = 512 env steps by default); for DQN it
    is ``dqn_phase_steps`` env steps. The thesis's default evaluation is 50 PPO phases = 25,600
    steps. ``shaping_clip`` is ``[]`` (no clipping) or ``[low, high]``. ``max_batch`` (agents per
    ``train_population`` call) only changes speed and memory, never results.

    ``backend`` (where candidates train: ``inprocess``, ``processes`` or ``ray``, see
    :mod:`symreward.backends`), ``workers`` (processes, or Ray batches per generation; 0 = one
    per usable CPU, or the Ray cluster's CPUs) and ``ray_address`` (``""`` = ``$RAY_ADDRESS`` or
    a local Ray) change speed only, like ``max_batch``. Local workers (``processes``, a local
    Ray) are at most the usable CPUs unless ``workers_force`` is set; the run's estimated memory
    must fit either way (:mod:`symreward.backends.resources`).

    ``shaping_mode``: ``additive`` (reward + f(s')) or ``potential`` (reward + gamma * f(s') -
    f(s), f(terminal) = 0; Ng, Harada & Russell 1999, which leaves the optimal policy
    unchanged). It lives here, beside ``shaping_clip``, because it changes what the agent is
    trained on, for the fitness runs and the final trainings alike, not how a run is scored.
    ``final_steps``: the length of the final training (500,000, the thesis's appendix A); with
    ``fitness.schedule = "final"`` each fitness run is its first ``phases`` phases.
    """

    algo: str = field(default="ppo", metadata=rule("choice:ppo,dqn"))
    phases: int = field(default=50, metadata=rule(">=1"))
    dqn_phase_steps: int = field(default=512, metadata=rule(">=1"))
    shaping_clip: tuple[float, ...] = field(default=(), metadata=rule("clip"))
    shaping_mode: str = field(default="additive", metadata=rule(
        "choice:additive,potential", "additive: r + f(s'); potential: r + gamma*f(s') - f(s)"))
    final_steps: int = field(default=FINAL_STEPS, metadata=rule(
        ">=1", "env steps of the final training (fitness.schedule = final)", most=MAX_STEPS))
    device: str = field(default="cpu", metadata=rule("nonempty", "cpu, cuda or cuda:N"))
    eval_every: int = field(default=EvalConfig.every, metadata=rule(
        ">=0", "final trainings (experiments B, C): greedy evaluation every N env steps, 0 = off;"
        " fitness runs never evaluate", most=MAX_STEPS))
    eval_episodes: int = field(default=EvalConfig.episodes, metadata=rule(
        ">=1", "episodes per greedy evaluation of the final trainings", most=MAX_EVAL_EPISODES))
    max_batch: int = field(default=64, metadata=rule(">=1", most=MAX_BATCH))
    backend: str = field(default="inprocess", metadata=rule("choice:inprocess,processes,ray"))
    workers: int = field(default=0, metadata=rule(
        ">=0", "0 = one per usable CPU; at most the usable CPUs unless workers_force"))
    workers_force: bool = field(default=False, metadata=rule(
        "", "allow training.workers above the usable CPUs (evolve --force-workers)"))
    ray_address: str = ""
    ppo: PPOHyperparams = field(default_factory=PPOHyperparams)
    dqn: DQNHyperparams = field(default_factory=DQNHyperparams)

    @property
    def hyperparams(self) -> PPOHyperparams | DQNHyperparams:
        """The chosen algorithm's hyperparameters (``ppo`` or ``dqn``)."""
        return getattr(self, self.algo)

    @property
    def phase_steps(self) -> int:
        """Env steps per phase (per agent)."""
        if self.algo == "ppo":
            return self.ppo.num_envs * self.ppo.num_steps
        return self.dqn_phase_steps

    @property
    def total_timesteps(self) -> int:
        """Env steps of one fitness evaluation: ``phases * phase_steps``."""
        return self.phases * self.phase_steps


@dataclass(frozen=True)
class TrackingConfig:
    """Experiment tracking (:mod:`symreward.tracking`); changes nothing the store keeps."""

    tensorboard: str = field(default="", metadata=rule(
        "", "folder for TensorBoard event files, one run per search run and one step per "
        "generation (needs the tensorboard extra); \"\" = off"))


@dataclass(frozen=True)
class EnvRecord:
    """The record of the environment's spec (:meth:`symreward.envs.spec.EnvSpec.record`) that
    every stored config keeps: derived from ``env`` by :func:`from_dict`, never a setting (a
    stored value must equal the spec's). Defaults: CartPole's, what a store made before specs
    existed meant."""

    id: str = "CartPole-v1"
    variables: tuple[str, ...] = ("x", "v", "theta", "omega")
    low: tuple[float, ...] = (-4.8, -3.0, -0.418, -3.5)
    high: tuple[float, ...] = (4.8, 3.0, 0.418, 3.5)
    actions: int = 2
    measure: str = "length"
    threshold: float = 475.0
    episode_limit: int = 500
    gymnasium: str = ""  # the gymnasium version of an adapted env (symreward.envs.adapter)


@dataclass(frozen=True)
class RunConfig:
    """Everything one ``evolve`` / ``random-search`` invocation needs. Run seed = seed_base + i.

    ``env`` names the environment (:func:`symreward.envs.env_spec`); choosing one applies its
    spec's training layer (:attr:`symreward.envs.spec.EnvSpec.training_layer`, the RL Baselines3
    Zoo's settings for MountainCar and Acrobot, empty for CartPole) and its domain box right
    after the defaults, and ``env_spec`` records its spec. Every later layer beats it: a preset
    (``--preset``), ``--quick``, the file, the shortcuts and ``--set``, in that order
    (:func:`load_config`), so a preset that names a key the env's layer sets overrides it.

    ``env_variables`` names the observation columns of an adapted gymnasium environment (not a
    built-in one) in the expression language, in order; ``()`` keeps ``o0 .. o{N-1}``. The
    renamed spec is what :func:`symreward.envs.env_spec` returns for that env in this process
    (:func:`symreward.envs.spec.register_stored_spec`), so one process uses one naming of an
    environment."""

    env: str = field(default="CartPole", metadata=rule("nonempty"))
    env_variables: tuple[str, ...] = field(default=(), metadata=rule(
        "", "an adapted gymnasium env's variable names, one per observation column; "
        "[] = o0 .. oN"))
    runs: int = field(default=1, metadata=rule(">=1", most=MAX_RUNS))
    seed_base: int = field(default=42, metadata=rule(
        ">=0", f"run i uses seed seed_base + i; seed_base + runs - 1 <= {MAX_SEED} (2**32 - 1)",
        most=MAX_SEED))
    group: str = field(default="default", metadata=rule("nonempty"))
    preset: str = field(default="", metadata=rule(
        "", "the preset load_config applied (--preset NAME, symreward.presets); \"\" = none"))
    search: SearchConfig = field(default_factory=SearchConfig)
    fitness: FitnessConfig = field(default_factory=FitnessConfig)
    training: TrainingConfig = field(default_factory=TrainingConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    env_spec: EnvRecord = field(default_factory=EnvRecord)


QUICK_PRESET: Mapping[str, Any] = {
    "search": {"population": 48, "generations": 6},
    "training": {"phases": 25},
}
"""``--quick``: 288 evaluations of 25 PPO phases (12,800 steps each), about half of them reused
duplicates; tens of seconds on a 2-core machine (12-36 s here, depending on the load)."""

EXECUTION_KEYS: frozenset[str] = frozenset(
    {"training.max_batch", "training.backend", "training.workers", "training.workers_force",
     "training.ray_address", "tracking.tensorboard", "search.signal_check"}
)
"""Keys that change speed (or what is logged beside the store) only; ``--resume`` accepts a
different value for them."""


# ---------------------------------------------------------------------------------------------
# building and validation


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_section(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _known_keys(cls: type, prefix: str) -> list[str]:
    return [prefix + f.name for f in dataclasses.fields(cls)]


def _unknown(key: str, cls: type, prefix: str) -> ConfigError:
    known = _known_keys(cls, prefix)
    close = difflib.get_close_matches(key, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    where = f"[{prefix[:-1]}]" if prefix else "the top level"
    names = ", ".join(k[len(prefix):] for k in known)
    return ConfigError(
        key, f"unknown config key {key!r}{hint} (keys in {where}: {names})", name_key=False
    )


def _describe(value: Any) -> str:
    return f"{value!r} ({type(value).__name__})"


def _coerce(key: str, tp: Any, value: Any) -> Any:
    optional = _optional_of(tp)
    if optional is not None:
        return None if value is None else _coerce(key, optional, value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"expected true or false, got {_describe(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"expected an integer, got {_describe(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(key, f"expected a number, got {_describe(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(key, f"expected a finite number, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"expected a string, got {_describe(value)}")
        return value
    origin = typing.get_origin(tp)
    if origin is tuple:
        (item_tp, _ellipsis) = typing.get_args(tp)
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            raise ConfigError(key, f"expected a list, got {_describe(value)}")
        return tuple(_coerce(f"{key}[{i}]", item_tp, v) for i, v in enumerate(value))
    raise TypeError(f"unsupported config field type {tp!r}")  # pragma: no cover


def _optional_of(tp: Any) -> Any:
    """``X`` of an ``X | None`` field type (stored JSON writes None as null), else None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0]
    return None


def _check(key: str, check: str, value: Any) -> None:
    problem = rule_problem(check, value)
    if problem is not None:
        raise ConfigError(key, problem)


def _check_most(key: str, most: int | None, value: Any) -> None:
    if most is not None and value > most:
        raise ConfigError(key, f"must be <= {most}, got {value!r}")


def _build(cls: type, data: Mapping[str, Any], prefix: str) -> Any:
    if not isinstance(data, Mapping):
        raise ConfigError(prefix[:-1], f"expected a table, got {_describe(data)}")
    hints = _hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise _unknown(prefix + str(key), cls, prefix)
    kwargs: dict[str, Any] = {}
    for name, fld in names.items():
        key = prefix + name
        tp = hints[name]
        if _is_section(tp):
            kwargs[name] = _build(tp, data.get(name, {}), key + ".")
            continue
        if name not in data:
            continue
        value = _coerce(key, tp, data[name])
        _check(key, fld.metadata.get("check", ""), value)
        _check_most(key, fld.metadata.get("most"), value)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except FieldError as exc:  # a rule across fields of a hyperparameter section
        raise ConfigError(prefix + exc.field, exc.problem) from None


def check_racing(rungs: Sequence[int], keep: float) -> None:
    """Raise ValueError unless ``rungs`` are strictly increasing seed counts >= 1 and
    0 < ``keep`` < 1 (``search.racing``, ``search.racing_keep``)."""
    if not rungs or any(not isinstance(r, int) or isinstance(r, bool) or r < 1 for r in rungs):
        raise ValueError(f"racing rungs must be seed counts >= 1, got {list(rungs)}")
    if any(b <= a for a, b in zip(rungs, rungs[1:])):
        raise ValueError(f"racing rungs must increase, got {list(rungs)}")
    if not 0.0 < keep < 1.0:
        raise ValueError(f"racing keep must lie in (0, 1), got {keep}")


def _cross_checks(cfg: RunConfig) -> None:
    s = cfg.search
    if s.elitism >= s.population:
        raise ConfigError("search.elitism", f"must be < search.population ({s.population})")
    if s.init_max_depth < s.init_min_depth:
        raise ConfigError("search.init_max_depth", "must be >= search.init_min_depth")
    if s.mut_max_depth < s.mut_min_depth:
        raise ConfigError("search.mut_max_depth", "must be >= search.mut_min_depth")
    if s.init_max_depth > s.max_depth:
        raise ConfigError("search.init_max_depth", "must be <= search.max_depth")
    from symreward.expr.pset import check_primitives

    try:
        check_primitives(s.primitives)
    except ValueError as exc:
        raise ConfigError("search.primitives", str(exc)) from None
    if len(s.seed_exprs) > s.population:
        raise ConfigError("search.seed_exprs", f"at most search.population ({s.population}) expressions")
    if cfg.seed_base + cfg.runs - 1 > MAX_SEED:
        raise ConfigError(
            "seed_base",
            f"seed_base + runs - 1 must be <= {MAX_SEED} (run seeds seed numpy's 32-bit RNG), "
            f"got {cfg.seed_base} + {cfg.runs} - 1",
        )
    for algo in ("ppo", "dqn"):
        hidden = getattr(cfg.training, algo).hidden
        if len(hidden) != 2:  # the thesis's networks, the shape the fused CPU kernels train
            raise ConfigError(f"training.{algo}.hidden", "must be two positive integers "
                              f"(hidden layer widths), got {list(hidden)}")
    f = cfg.fitness
    if s.racing:
        try:
            check_racing(s.racing, s.racing_keep)
        except ValueError as exc:
            raise ConfigError("search.racing", str(exc)) from None
        if s.racing[-1] != f.seeds:
            raise ConfigError("search.racing", f"the last rung ({s.racing[-1]} seeds) must equal "
                              f"fitness.seeds ({f.seeds})")
    for i, (lo, hi) in enumerate(zip(f.domain_low, f.domain_high)):
        if not lo < hi:
            raise ConfigError("fitness.domain_high", f"entry {i} must exceed fitness.domain_low's ({lo} >= {hi})")
    t = cfg.training
    if t.total_timesteps > MAX_STEPS:
        raise ConfigError("training.phases", f"the fitness run's training.phases x {t.phase_steps}"
                          f" env steps = {t.total_timesteps} must be <= {MAX_STEPS}")
    if f.domain == "clip" and t.shaping_clip:
        raise ConfigError(
            "training.shaping_clip",
            "must be [] with fitness.domain = clip (which clips the shaping to [0, 1]); "
            "set one of them",
        )
    if f.schedule == "final" and t.final_steps < t.total_timesteps:
        raise ConfigError(
            "training.final_steps",
            f"must be >= the fitness run's {t.total_timesteps} steps (training.phases x "
            f"{t.phase_steps}) with fitness.schedule = final, got {t.final_steps}; "
            "or set fitness.schedule = compressed",
        )


def _spec_of(env: str, *, stored: bool) -> Any:
    """The spec of ``env``; for a stored config only a built-in one (None otherwise: a store's
    contents never import a module or build an environment)."""
    from symreward.envs.spec import builtin_spec, env_spec

    if stored:
        return builtin_spec(env)
    try:
        return env_spec(env)
    except ValueError as exc:
        raise ConfigError("env", str(exc)) from None


def _check_box(cfg: RunConfig, variables: tuple[str, ...], name: str) -> None:
    f = cfg.fitness
    for key, box in (("fitness.domain_low", f.domain_low), ("fitness.domain_high", f.domain_high)):
        if len(box) != len(variables):
            raise ConfigError(key, f"must list {len(variables)} bounds ({', '.join(variables)})"
                              f" for {name}, got {list(box)}")


def _named_spec(cfg: RunConfig, spec: Any) -> Any:
    """``spec`` with ``cfg.env_variables`` as its variables (a renamed copy); ``spec`` itself
    where none are given.

    Raises:
        ConfigError: names for a built-in env, a bad count or name, or another naming of the
            env in use in this process.
    """
    from symreward.envs.adapter import default_variables, with_variables
    from symreward.envs.spec import ENV_SPECS

    names = cfg.env_variables
    builtin = ENV_SPECS.get(spec.name) is spec
    if builtin:
        if names:
            raise ConfigError("env_variables", f"names the variables of an adapted gymnasium "
                              f"environment only; {spec.name} is built in, with the variables "
                              f"{', '.join(spec.variables)}: set [] (or use env = "
                              f"\"gym:{spec.gym_id}\")")
        return spec
    if not names:
        if spec.variables != default_variables(spec.obs_dim):
            raise ConfigError("env_variables", f"env {spec.name} is in use in this process "
                              f"with the variables {list(spec.variables)}; set them here too")
        return spec
    try:
        return with_variables(spec, names)
    except ValueError as exc:
        raise ConfigError("env_variables", str(exc)) from None


def _register_named(spec: Any) -> None:
    """Make the renamed ``spec`` what every reader of its env's spec gets in this process
    (:func:`symreward.envs.spec.register_stored_spec`): the parser's variables, the probe
    box, the canonical keys and the fingerprints all resolve the spec by its name."""
    from symreward.envs.spec import register_stored_spec

    try:
        register_stored_spec(spec)
    except ValueError as exc:
        raise ConfigError("env_variables", str(exc)) from None


def _check_stored_names(cfg: RunConfig) -> None:
    """A stored config's ``env_variables`` (where given) are its record's variables."""
    if cfg.env_variables and cfg.env_variables != cfg.env_spec.variables:
        raise ConfigError("env_variables", f"{list(cfg.env_variables)} differ from the "
                          f"variables its env_spec records ({list(cfg.env_spec.variables)})")


def _with_env_record(cfg: RunConfig, given: bool, *, stored: bool = False) -> RunConfig:
    """``cfg`` with ``env_spec`` derived from ``env`` and ``env_variables`` (checked where the
    data gave one). A stored config of an environment that is not built in keeps its own
    record, checked only against itself (it must have one)."""
    spec = _spec_of(cfg.env, stored=stored)
    if spec is None:
        if not given:
            raise ConfigError("env_spec", f"a stored config of env {cfg.env!r} (not a built-in "
                              "environment) must record its spec")
        _check_stored_names(cfg)
        _check_box(cfg, cfg.env_spec.variables, cfg.env)
        return cfg
    base, spec = spec, _named_spec(cfg, spec)
    record = _build(EnvRecord, spec.record(), "env_spec.")
    if given and cfg.env_spec != record:
        raise ConfigError("env_spec", f"records the spec of env {cfg.env!r} and must equal it "
                          f"({spec.record()}); it is not a setting")
    _check_box(cfg, spec.variables, spec.name)
    if spec is not base:
        _register_named(spec)
    return dataclasses.replace(cfg, env_spec=record)


def from_dict(data: Mapping[str, Any], *, stored: bool = False) -> RunConfig:
    """A validated :class:`RunConfig` from a nested mapping (a TOML document or stored JSON).
    ``env_spec`` is derived from ``env`` (a given one must equal it).

    Args:
        data: the nested mapping.
        stored: the mapping was read from a store (data): ``env`` is resolved among the built-in
            environments only, never through gymnasium or a ``module:id`` import; any other env
            keeps the ``env_spec`` record the data gives. Every reader of a stored config
            passes True; only a user's config (file, command line) resolves other envs.

    Raises:
        ConfigError: an unknown key or a bad value; the message names the key (an unknown env,
            where not stored: ``env``).
    """
    cfg = _build(RunConfig, data, "")
    _cross_checks(cfg)
    return _with_env_record(cfg, isinstance(data, Mapping) and "env_spec" in data, stored=stored)


def to_dict(cfg: RunConfig) -> dict[str, Any]:
    """The config as nested plain dicts and lists (JSON- and TOML-ready)."""

    def conv(v: Any) -> Any:
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        return v

    return conv(dataclasses.asdict(cfg))


def to_json(cfg: RunConfig) -> str:
    """Canonical JSON of the resolved config (sorted keys): what the store keeps per run."""
    return json.dumps(to_dict(cfg), sort_keys=True)


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"search": {"population": 5}}`` -> ``{"search.population": 5}``."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, Mapping):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def diff_configs(
    a: Mapping[str, Any], b: Mapping[str, Any], *, ignore: Iterable[str] = EXECUTION_KEYS
) -> list[tuple[str, Any, Any]]:
    """Dotted keys whose values differ between two config dicts, as ``(key, a_value, b_value)``."""
    fa, fb = flatten(a), flatten(b)
    skip = set(ignore)
    return [
        (k, fa.get(k), fb.get(k))
        for k in sorted(set(fa) | set(fb))
        if k not in skip and fa.get(k) != fb.get(k)
    ]


LEGACY_VALUES: Mapping[str, Any] = {
    "fitness.schedule": "compressed",
    "fitness.domain": "penalty",
    "training.shaping_mode": "additive",
    "training.final_steps": FINAL_STEPS,
    # evaluation settings do not change a search; older configs read as today's defaults
    "training.eval_every": EvalConfig.every,
    "training.eval_episodes": EvalConfig.episodes,
    "training.dqn.max_grad_norm": None,  # no clipping, the only behaviour before it was a key
    "search.division": "signed",  # div, the only division before it was a key
    "search.primitives": ["add", "sub", "mul", "div", "pow", "neg", "abs"],  # the thesis's set
    "preset": "",
    "training.ppo.value_loss": "cleanrl",
    "training.ppo.weight_decay": 0.0,
    "training.ppo.lr_schedule": "cleanrl",
    "training.dqn.weight_decay": 0.0,
    # no VecNormalize and one TD update per train: the only behaviour before the keys
    "training.ppo.normalize_obs": False,
    "training.ppo.normalize_reward": False,
    "training.dqn.gradient_steps": 1,
    "training.dqn.td_loss": "mse",  # the squared TD error, the only loss before it was a key
    "env_variables": [],  # o0 .. oN, the only naming before it was a key
    # every store before environments were data is CartPole's
    **{f"env_spec.{k}": list(v) if isinstance(v, tuple) else v
       for k, v in dataclasses.asdict(EnvRecord()).items()},
}
"""What a config stored before a key existed meant by its absence: the behaviour of that time
(e.g. fitness runs on their own, compressed schedule)."""


def with_legacy_values(stored: Mapping[str, Any]) -> dict[str, Any]:
    """A stored config dict with every key of :data:`LEGACY_VALUES` it lacks filled in, so it
    compares with a config of today by what it meant."""
    out = json.loads(json.dumps(stored))
    for key, value in LEGACY_VALUES.items():
        node = out
        *parents, last = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node.setdefault(last, value)
    return out


def comparable_configs(
    a: Mapping[str, Any], b: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Two config dicts without the keys that change nothing under their settings
    (``training.final_steps`` where either has ``fitness.schedule = compressed``: then it is
    inert, or the schedules differ anyway), for comparing them by what they do."""
    out = json.loads(json.dumps(a)), json.loads(json.dumps(b))
    if any(c.get("fitness", {}).get("schedule") == "compressed" for c in out):
        for c in out:
            c.get("training", {}).pop("final_steps", None)
    return out


def set_items(pairs: Iterable[tuple[str, Any]]) -> str:
    """``--set key=value`` options that reproduce the given values (TOML values; bare strings)."""

    def text(value: Any) -> str:
        if isinstance(value, str):
            return value
        return json.dumps(list(value) if isinstance(value, tuple) else value, separators=(",", ":"))

    return " ".join(f"--set {k}={text(v)}" for k, v in pairs)


def named_by_option(exc: ConfigError, options: Mapping[str, Any], overrides: Sequence[str],
                    names: Mapping[str, str]) -> str:
    """``str(exc)``, with ``config key 'env'`` replaced by the option's name (``names[key]``:
    ``--env`` on the command line, ``env`` in the Python API) when the value at fault is the one
    given as that option: ``options[key]`` is not None, no ``--set`` of the same key comes after
    it, and the fault is not the config file's (:attr:`ConfigError.source`)."""
    text = str(exc)
    prefix = f"config key {exc.key!r}: "
    if (exc.key not in names or options.get(exc.key) is None or not text.startswith(prefix)
            or getattr(exc, "source", "") == "file"):
        return text
    if any(item.split("=", 1)[0].strip() == exc.key for item in overrides):
        return text
    return f"{names[exc.key]}: {text[len(prefix):]}"


def parse_set(item: str) -> tuple[str, Any]:
    """``"search.population=64"`` -> ``("search.population", 64)``.

    The value is read as a TOML value (``64``, ``0.3``, ``true``, ``["add(x, 1)"]``, ``"text"``);
    anything that is not valid TOML is taken as a bare string (``env=HighGravity``).
    """
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError("", f"--set expects KEY=VALUE, got {item!r}")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def _set_dotted(tree: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    if any(not p for p in parts):
        raise ConfigError("", f"malformed config key {key!r}")
    node = tree
    for depth, part in enumerate(parts[:-1]):
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise ConfigError(".".join(parts[: depth + 1]), "is a value, not a table")
        node = nxt
    node[parts[-1]] = value


def _check_keys(data: Mapping[str, Any], cls: type = RunConfig, prefix: str = "") -> None:
    """Unknown keys, tables where values belong and values where tables belong."""
    hints = _hints(cls)
    for key, value in data.items():
        if key not in hints:
            raise _unknown(prefix + str(key), cls, prefix)
        if _is_section(hints[key]):
            if not isinstance(value, Mapping):
                raise ConfigError(prefix + key, f"is a table of keys, got {_describe(value)}")
            _check_keys(value, hints[key], f"{prefix}{key}.")
        elif isinstance(value, Mapping):
            raise ConfigError(prefix + key, "is a value, not a table")


def _check_values(data: Mapping[str, Any], cls: type = RunConfig, prefix: str = "", *,
                  source: str = "") -> None:
    """Every value of one layer against its field's type, rule and bound, whether or not a
    later layer sets the same key: a wrong value is an error wherever it appears. Keys are
    checked first (:func:`_check_keys`). ``source``: where the layer comes from (``"file"``),
    recorded on the error."""
    hints = _hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    for key, value in data.items():
        tp, fld = hints[key], names[key]
        if _is_section(tp):
            _check_values(value, tp, f"{prefix}{key}.", source=source)
            continue
        try:
            value = _coerce(prefix + key, tp, value)
            _check(prefix + key, fld.metadata.get("check", ""), value)
            _check_most(prefix + key, fld.metadata.get("most"), value)
        except ConfigError as exc:
            if not source:
                raise
            raise ConfigError(exc.key, f"{exc} (in the config {source})", name_key=False,
                              source="file") from None


def _merge(base: dict[str, Any], extra: Mapping[str, Any]) -> None:
    for k, v in extra.items():
        if isinstance(v, Mapping) and isinstance(base.get(k), dict):
            _merge(base[k], v)
        elif isinstance(v, Mapping):
            base[k] = {}
            _merge(base[k], v)
        else:
            base[k] = v


def load_config(
    *,
    path: str | Path | None = None,
    overrides: Sequence[str] = (),
    options: Mapping[str, Any] | None = None,
    quick: bool = False,
    preset: str | None = None,
) -> RunConfig:
    """Resolve the layered config (see the module docstring).

    Args:
        path: a TOML file, or None.
        overrides: ``--set`` items, ``"dotted.key=value"``.
        options: command-line shortcuts as ``{dotted key: value}`` (None values are skipped).
        quick: apply :data:`QUICK_PRESET` on top of the defaults.
        preset: a name of :data:`symreward.presets.PRESETS`, applied after the defaults and
            the chosen env's layer (so it overrides any key of that layer it names) and before
            ``quick``, the file and the command line; the config records it as ``preset``.

    Raises:
        ConfigError: unreadable file, unknown key or bad value (the message names it), an
            unknown preset, or a layer that sets ``preset`` itself.
    """
    layers: list[Mapping[str, Any]] = []
    if preset is not None:
        layers.append(_preset_layer(preset))
    if quick:
        layers.append(QUICK_PRESET)
    if path is not None:
        try:
            doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError("", f"cannot read config file {str(path)!r}: {exc}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError("", f"config file {str(path)!r} is not valid TOML: {exc}") from None
        _check_keys(doc)
        _refuse_preset_key(doc)
        _check_values(doc, source=f"file {str(path)!r}")
        layers.append(doc)
    layer: dict[str, Any] = {}
    for key, value in (options or {}).items():
        if value is not None:
            _set_dotted(layer, key, value)
    for item in overrides:
        key, value = parse_set(item)
        _set_dotted(layer, key, value)
    _check_keys(layer)
    _refuse_preset_key(layer)
    _check_values(layer)
    layers.append(layer)
    chosen: dict[str, Any] = {}
    for one in layers:
        _merge(chosen, one)
    merged: dict[str, Any] = {}
    algo = chosen.get("training", {}).get("algo", TrainingConfig.algo)
    _merge(merged, env_layer(str(chosen.get("env", RunConfig.env)), algo=str(algo)))
    for one in layers:
        _merge(merged, one)
    return from_dict(merged)


def env_layer(env: str, *, algo: str | None = None) -> dict[str, Any]:
    """The nested config layer that choosing ``env`` applies right after the defaults: its
    spec's training settings, its fitness budget for ``algo`` (the algorithm the other layers
    choose; None: none; :attr:`symreward.envs.spec.EnvSpec.fitness_budgets`) and its
    observation box as the fitness's domain box (``{}`` for names no spec knows). CartPole's
    spec has no training settings or budgets and its box is the defaults' domain box, so its
    layer changes nothing."""
    try:
        spec = _spec_of(env, stored=False)
    except ConfigError:  # from_dict names the unknown env
        return {}
    layer: dict[str, Any] = {}
    budget = spec.fitness_budgets.get(algo, {}) if algo is not None else {}
    for key, value in {**spec.training_layer, **budget}.items():
        _set_dotted(layer, key, list(value) if isinstance(value, tuple) else value)
    _set_dotted(layer, "fitness.domain_low", list(spec.obs_low))
    _set_dotted(layer, "fitness.domain_high", list(spec.obs_high))
    return layer


def _preset_layer(name: str) -> dict[str, Any]:
    """The nested layer of preset ``name``, with ``preset = name``."""
    from symreward.presets import preset_overrides

    try:
        items = preset_overrides(name)
    except ValueError as exc:
        raise ConfigError("", str(exc)) from None
    layer: dict[str, Any] = {}
    for key, value in items.items():
        _set_dotted(layer, key, value)
    _check_keys(layer)
    layer["preset"] = name
    return layer


def _refuse_preset_key(layer: Mapping[str, Any]) -> None:
    """``preset`` records what load_config applied and ``env_spec`` the chosen env's spec; a
    file or ``--set`` sets neither."""
    if "env_spec" in layer:
        raise ConfigError("env_spec", "is not set by a file or --set: it records the spec of "
                          "env (set env, e.g. --env MountainCar-v0)")
    if "preset" in layer:
        raise ConfigError("preset", "is not set by a file or --set: use --preset NAME "
                          "(load_config(preset=...)), which applies the preset's values")
