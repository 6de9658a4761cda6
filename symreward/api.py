"""The Python API: what the command line does, for notebooks and scripts.

>>> import symreward
>>> study = symreward.evolve(db="study.db", quick=True)            # doctest: +SKIP
>>> store = symreward.open_store("study.db")                       # doctest: +SKIP
>>> store.evaluations.nlargest(5, "fitness")[["expr", "fitness"]]  # doctest: +SKIP

Every function takes keyword arguments only and raises Python exceptions
(:class:`symreward.config.ConfigError`, :class:`symreward.store.StoreError`, ``ValueError``)
where the command line prints one ``Error:`` line. Every argument is checked, before anything
is trained or written, with the command line's rules (:mod:`symreward.arguments`,
:mod:`symreward.config`, :mod:`analysis.options`): a value of the wrong type raises
``TypeError``, a bad value ``ValueError`` (``ConfigError`` is one), and the message starts with
the argument's name (``"seeds: ..."``). Heavy imports (torch, pandas, sympy) happen inside the
functions, so ``import symreward`` stays light.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:  # pragma: no cover
    from symreward.config import RunConfig
    from symreward.training import Agent
    from symreward.analysis.load import Store
    from symreward.rl.results import TrainingResult
    from symreward.search.loop import GenerationReport, StudyResult

__all__ = ["evolve", "train", "load_agent", "evaluate", "open_store", "analyze"]

#: The config key each keyword shortcut of :func:`evolve` sets, and the keyword: an error about
#: a value given as a keyword names the keyword (as the command line names its option).
_EVOLVE_KEYWORDS: dict[str, str] = {
    "training.algo": "algo", "env": "env", "runs": "runs", "group": "group",
    "search.seed_exprs": "seed_exprs", "training.backend": "backend",
    "training.workers": "workers", "tracking.tensorboard": "tensorboard",
}


def evolve(
    *,
    db: str | Path,
    algo: Literal["ppo", "dqn"] | None = None,
    env: str | None = None,
    runs: int | None = None,
    quick: bool = False,
    config: str | Path | None = None,
    overrides: Sequence[str] = (),
    group: str | None = None,
    seed_exprs: Sequence[str] = (),
    backend: Literal["inprocess", "processes", "ray"] | None = None,
    workers: int | None = None,
    resume: bool = False,
    random_search: bool = False,
    on_generation: Callable[[GenerationReport], None] | None = None,
    tensorboard: str | Path | None = None,
) -> StudyResult:
    """Run a GP study (``symreward evolve``) into the store ``db``; with ``random_search``, the
    random-search baseline (``symreward random-search``) instead.

    Config layers as on the command line, later wins: defaults, ``quick``, ``config`` (a TOML
    file), the keyword shortcuts (None: not given), ``overrides`` (``"search.population=64"``).
    A random search's runs go to group ``random`` unless a layer names the group (resuming a
    store whose random runs are in ``default``, and none in ``random``, resumes those).
    ``on_generation`` receives a :class:`symreward.search.loop.GenerationReport` when a run
    starts and after every generation. Where no layer names a backend, the whole machine is used
    (:func:`symreward.backends.auto_backend`); the store's content is the same either way.
    ``tensorboard``: a folder for TensorBoard event files (``tracking.tensorboard``,
    :mod:`symreward.tracking`; needs the ``tensorboard`` extra).

    Raises:
        TypeError: an argument of the wrong type (``seed_exprs="x"``: give a list).
        symreward.config.ConfigError: an unknown config key or a bad value (a ``ValueError``;
            a value given as a keyword is named by the keyword, ``"runs: must be <= ..."``).
        symreward.store.StoreError: the store refuses the study (e.g. runs exist, no ``resume``).
        symreward.backends.BackendError: the backend cannot start.
    """
    from symreward.arguments import (check_bool, check_callable, check_int, check_path,
                                     check_str, check_strings)
    from symreward.search.loop import check_study

    db = check_path(db, "db")
    config = check_path(config, "config", optional=True)
    tensorboard = check_path(tensorboard, "tensorboard", optional=True)
    overrides = check_strings(overrides, "overrides")
    seed_exprs = check_strings(seed_exprs, "seed_exprs")
    for name, value in (("algo", algo), ("env", env), ("group", group), ("backend", backend)):
        check_str(value, name, optional=True, nonempty=False)  # values: the config's rules
    for name, value in (("runs", runs), ("workers", workers)):
        check_int(value, name, optional=True)
    for name, value in (("quick", quick), ("resume", resume), ("random_search", random_search)):
        check_bool(value, name)
    check_callable(on_generation, "on_generation")
    kind = "random" if random_search else "evolve"
    group = _evolve_group(kind, db=db, resume=resume, group=group, overrides=overrides,
                          config=config)
    options = {
        "training.algo": algo, "env": env, "runs": runs, "group": group,
        "search.seed_exprs": seed_exprs or None, "training.backend": backend,
        "training.workers": workers,
        "tracking.tensorboard": None if tensorboard is None else str(tensorboard),
    }
    cfg = _evolve_config(config=config, overrides=overrides, options=options, quick=quick)
    check_study(db, cfg, kind=kind, resume=resume)
    return _run_evolve(cfg, db, kind=kind, resume=resume, on_generation=on_generation)


def _evolve_group(kind: str, *, db: Path, resume: bool, group: str | None,
                  overrides: Sequence[str], config: Path | None) -> str | None:
    """The group :func:`evolve` names: ``group``, else the kind's default group
    (:func:`symreward.commands.evolve.default_group`), whose note it warns of."""
    from symreward.commands.evolve import default_group, names_group

    fallback, note = default_group(kind, db=db, resume=resume, named=names_group(
        group=group, overrides=overrides, config_path=config))
    if note:
        import warnings

        warnings.warn(note.removeprefix("note: "), stacklevel=3)  # at evolve's caller
    return group if group is not None else fallback


def _evolve_config(*, config: Path | None, overrides: Sequence[str], options: dict[str, Any],
                   quick: bool) -> RunConfig:
    """The validated config of :func:`evolve` (an error about a keyword's value names it)."""
    from symreward.backends import load_run_config
    from symreward.config import ConfigError, named_by_option
    from symreward.search.loop import validate_config

    try:
        cfg, _ = load_run_config(path=config, overrides=overrides, options=options, quick=quick)
        validate_config(cfg)
    except ConfigError as exc:
        raise ConfigError(exc.key, named_by_option(exc, options, overrides, _EVOLVE_KEYWORDS),
                          name_key=False, source=exc.source) from None
    return cfg


def _run_evolve(cfg: RunConfig, db: Path, *, kind: str, resume: bool,
                on_generation: Callable[[GenerationReport], None] | None) -> StudyResult:
    """Run the checked study of :func:`evolve`: its tracking folder checked, through the
    config's evaluator (closed afterwards)."""
    from symreward.backends import make_evaluator
    from symreward.search.loop import run_study
    from symreward.tracking import check_folder, search_tracking, tracking_dir

    if tracking_dir(cfg):
        check_folder(tracking_dir(cfg), "tensorboard")
    evaluator = make_evaluator(cfg)
    try:
        with search_tracking(cfg, kind=kind, forward=on_generation) as callback:
            return run_study(cfg, db, kind=kind, evaluator=evaluator, resume=resume,
                             on_generation=callback)
    finally:
        close = getattr(evaluator, "close", None)
        if close is not None:
            close()


#: The config key each keyword of :func:`train` sets, and the keyword (errors name it).
_TRAIN_KEYWORDS: dict[str, str] = {
    "env": "env", "training.algo": "algo", "training.device": "device",
    "training.eval_every": "eval_every", "training.eval_episodes": "eval_episodes",
    "training.shaping_mode": "shaping_mode", "training.shaping_clip": "shaping_clip",
    "group": "group",
}


def train(
    *,
    algo: Literal["ppo", "dqn"] | None = None,
    env: str | None = None,
    shaping: str = "none",
    steps: int | None = None,
    seeds: Iterable[int] | str = range(20),
    shaping_mode: Literal["additive", "potential"] | None = None,
    shaping_clip: tuple[float, float] | None = None,
    eval_every: int | None = None,
    eval_episodes: int | None = None,
    device: str | None = None,
    preset: str | None = None,
    config: str | Path | None = None,
    overrides: Sequence[str] = (),
    db: str | Path | None = None,
    group: str | None = None,
    save: str | Path | None = None,
) -> list[TrainingResult]:
    """Train one agent per seed as one population batch (``symreward train``).

    Config layers as :func:`evolve`'s, later wins: defaults, the env's RL Zoo layer,
    ``preset``, ``config`` (a TOML file), the keywords (None: not given; then the config's
    ``training.algo`` = ppo, ``env`` = CartPole, ``training.shaping_mode`` = additive,
    ``training.eval_every`` = 5120, ``training.eval_episodes`` = 5, ``training.device`` = cpu,
    ``group`` = default), ``overrides`` (``"training.ppo.learning_rate=1e-3"``). ``steps``
    (None: ``training.final_steps``, 500,000).

    ``shaping``: ``"none"``, ``"manual"`` or an expression (prefix or infix text, parsed by the
    whitelist parser). ``seeds``: integers or a range text such as ``"0-19"``. PPO trains whole
    rollouts (512 steps for CartPole), so ``steps`` is rounded down to a multiple of one rollout
    (each result's ``total_steps`` says how many ran). ``eval_every`` = 0 turns the periodic
    greedy evaluation off. ``db``: also store the training in this study store as group
    ``group`` (``train --db``). ``save``: also save every seed's agent into ``save/seed<N>/``
    (:func:`load_agent` reads one).

    Returns:
        One :class:`symreward.rl.results.TrainingResult` per seed, in seed order: learning curve
        (``episode_lengths``, ``episode_end_steps``), ``steps_to_threshold`` and the other
        convergence metrics, ``final_mean_length``, ``eval_curve`` (and ``params``, the final
        weights, with ``save``).

    The arguments follow ``symreward train``'s rules (:mod:`symreward.arguments`): at most
    :data:`~symreward.arguments.MAX_SEEDS` seeds in [0, 2**63 - 1], ``steps`` in [one rollout,
    :data:`~symreward.hyperparams.MAX_STEPS`], ``eval_every`` in [0, MAX_STEPS],
    ``eval_episodes`` in [1, :data:`~symreward.hyperparams.MAX_EVAL_EPISODES`], a device this
    machine has, and a training whose estimated memory fits this machine
    (:func:`symreward.backends.resources.check_training_memory`), all checked before training.

    Raises:
        TypeError: an argument of the wrong type (a seed that is not an integer, ``shaping``
            that is not a str, ...); the message names it.
        ValueError: unknown env, malformed or out-of-range seeds, a bad training parameter, a
            device this machine lacks, or a training that does not fit in memory; the message
            names the argument.
        symreward.config.ConfigError: an unknown config key, a bad value or an unknown preset.
        symreward.expr.ExprError: the shaping expression does not parse.
        symreward.store.StoreError: ``db`` is not a store this training can be added to.
    """
    from symreward.arguments import check_int, check_path, check_str, check_strings, seed_list
    from symreward.hyperparams import MAX_STEPS

    options = _train_options(algo=algo, env=env, shaping_mode=shaping_mode,
                             eval_every=eval_every, eval_episodes=eval_episodes, device=device,
                             group=group, shaping_clip=shaping_clip)
    shaping = check_str(shaping, "shaping")
    steps = check_int(steps, "steps", least=1, most=MAX_STEPS, optional=True)
    seeds_ = seed_list(seeds, "seeds")
    db = check_path(db, "db", optional=True)
    save = check_path(save, "save", optional=True)
    request = _train_request(options=options, preset=check_str(preset, "preset", optional=True),
                             config=check_path(config, "config", optional=True),
                             overrides=check_strings(overrides, "overrides"), steps=steps)
    return _run_train_request(request, shaping=shaping, seeds=seeds_, db=db, save=save)


def _train_options(*, algo: Any, env: Any, shaping_mode: Any, eval_every: Any,
                   eval_episodes: Any, device: Any, group: Any,
                   shaping_clip: Any) -> dict[str, Any]:
    """The config keys :func:`train`'s keywords set, each checked (in this order) with
    ``symreward train``'s rules."""
    from symreward.arguments import check_choice, check_clip, check_int, check_str

    options = {
        "training.algo": check_choice(algo, "algo", ("ppo", "dqn"), optional=True),
        "env": check_str(env, "env", optional=True),
        "training.shaping_mode": check_choice(shaping_mode, "shaping_mode",
                                              ("additive", "potential"), optional=True),
        "training.eval_every": check_int(eval_every, "eval_every", optional=True),
        "training.eval_episodes": check_int(eval_episodes, "eval_episodes", optional=True),
        "training.device": check_str(device, "device", optional=True),
        "group": check_str(group, "group", optional=True),
    }
    clip = check_clip(shaping_clip, "shaping_clip")
    options["training.shaping_clip"] = None if clip is None else list(clip)
    return options


def _train_request(*, options: dict[str, Any], preset: str | None, config: Path | None,
                   overrides: Sequence[str], steps: int | None) -> dict[str, Any]:
    """The resolved config of :func:`train` and what it trains, checked as the command line
    checks it (errors name the keyword)."""
    from symreward.arguments import check_device, eval_config
    from symreward.config import ConfigError, named_by_option
    from symreward.envs import resolve_env
    from symreward.training import train_config

    if options["env"] is not None:
        try:
            resolve_env(options["env"])
        except ValueError as exc:
            raise ValueError(f"env: {exc}") from None
    try:
        cfg = train_config(path=config, overrides=overrides, options=options, preset=preset)
    except ConfigError as exc:
        raise ConfigError(exc.key, named_by_option(exc, options, overrides, _TRAIN_KEYWORDS),
                          name_key=False, source=exc.source) from None
    t = cfg.training
    return {"cfg": cfg, "algo": t.algo, "env": cfg.env, "hyper": t.hyperparams,
            "steps": t.final_steps if steps is None else steps,
            "evaluation": eval_config(t.eval_every, t.eval_episodes),
            "device": check_device(t.device, "device"),
            "clip": tuple(t.shaping_clip) if t.shaping_clip else None}


def _run_train_request(request: dict[str, Any], *, shaping: str, seeds: list[int],
                       db: Path | None, save: Path | None) -> list[TrainingResult]:
    from symreward.training import (check_train_memory, min_train_steps, resolve_shaping,
                                    run_training, save_agents, store_run)

    cfg, algo, env, hyper = request["cfg"], request["algo"], request["env"], request["hyper"]
    label, tree = resolve_shaping(shaping, env)
    least = min_train_steps(algo, hyperparams=hyper)
    if request["steps"] < least:
        raise ValueError(f"steps: PPO needs at least {least} steps (one rollout), "
                         f"got {request['steps']}")
    evaluation = request["evaluation"]
    check_train_memory(algo=algo, env=env, seeds=len(seeds), steps=request["steps"],
                       eval_config=evaluation, hyperparams=hyper,
                       knobs="seeds, steps" + (", eval_episodes" if evaluation else ""))
    if db is not None:  # refuse a store the training cannot be added to, before training
        from symreward.store import Store

        if db.exists():
            Store.open(db).close()
        else:
            Store.check_can_create(db)
    run = run_training(algo=algo, env=env, shaping_tree=tree, shaping_label=label,
                       seeds=seeds, steps=request["steps"], device=request["device"],
                       shaping_clip=request["clip"], shaping_mode=cfg.training.shaping_mode,
                       eval_config=evaluation, preset=cfg.preset or None, hyperparams=hyper,
                       keep_params=save is not None)
    if save is not None:
        save_agents(run, save)
    if db is not None:
        store_run(run, db, cfg.group)
    return list(run.results)


def load_agent(path: str | Path) -> Agent:
    """The agent saved in ``path`` (a ``DIR/seed<N>`` folder of ``train --save DIR`` or
    ``train(save=DIR)``): ``agent.predict(obs, deterministic=True)`` gives the action for a
    gymnasium observation (see :class:`symreward.training.Agent`).

    Raises:
        TypeError: ``path`` is not a str or ``os.PathLike``.
        symreward.training.AgentError: a missing or malformed saved agent (a ``ValueError``).
    """
    from symreward.arguments import check_path
    from symreward.training import load_agent as _load_agent

    return _load_agent(check_path(path, "path"))


def evaluate(path: str | Path, *, env: str | None = None, episodes: int = 10, seed: int = 0,
             deterministic: bool = True) -> dict[str, Any]:
    """Run the saved agent at ``path`` for ``episodes`` unshaped episodes of ``env`` (None: the
    one it was trained on) on gymnasium's environment (``symreward evaluate``); returns the
    summary (mean and std of return and length, each episode's, and whether the mean measure
    reaches the env's threshold).

    Raises:
        TypeError / ValueError: a bad argument (the message names it), an unknown env, or an
            env whose observations or actions do not fit the agent.
        symreward.training.AgentError: a missing or malformed saved agent.
    """
    from symreward.arguments import check_bool, check_int, check_str
    from symreward.training import evaluate_agent
    from symreward.training.evaluate import MAX_EVALUATION_EPISODES

    agent = load_agent(path)
    env = check_str(env, "env", optional=True)
    episodes = check_int(episodes, "episodes", least=1, most=MAX_EVALUATION_EPISODES)
    seed = check_int(seed, "seed", least=0, most=2**63 - 1)
    check_bool(deterministic, "deterministic")
    return evaluate_agent(agent, env=env, episodes=episodes, seed=seed,
                          deterministic=deterministic).summary()


def open_store(path: str | Path) -> Store:
    """Read the store at ``path`` (read-only, validated) as pandas DataFrames: ``.runs`` (one
    row per run, ``config`` as a dict), ``.evaluations`` (every evaluated tree: ``expr``,
    ``fitness``, ``components``, ``parents``, ...), ``.generations`` and ``.trainings``.

    Raises:
        TypeError: ``path`` is not a str or ``os.PathLike``.
        analysis.errors.AnalysisError: missing, unreadable or invalid store.
    """
    from symreward.analysis.load import open_store as _open_store
    from symreward.arguments import check_path

    return _open_store(check_path(path, "path"))


def analyze(
    path: str | Path,
    *,
    stats: bool = True,
    latex: str | Path | None = None,
    figures: str | Path | None = None,
    options: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The report of ``symreward analyze --json`` as a dict (best expressions, clusters,
    diversity, bloat and, with ``stats``, the comparisons between groups). With ``latex`` or
    ``figures``, also write the booktabs tables or PNG figures into that folder; the paths
    written are under ``"files"``. ``options``: further keyword arguments of
    :func:`analysis.report.build_report` (``n_best``, ``simplify``, ``n_resamples``, ...), with
    ``symreward analyze``'s rules (:data:`analysis.options.REPORT_OPTIONS`: ``n_best >= 1``,
    ...).

    Raises:
        TypeError: an argument of the wrong type, or an unknown option; the message names it.
        ValueError: an option its rule refuses, or a ``latex`` / ``figures`` folder that is a
            file or cannot be created (checked before the report is built).
        analysis.errors.AnalysisError: missing, unreadable or invalid store.
    """
    from symreward.analysis.exports import write_figures, write_latex
    from symreward.analysis.options import check_report_options
    from symreward.folders import make_folder
    from symreward.analysis.report import build_report
    from symreward.arguments import check_bool, check_path

    path = check_path(path, "path")
    check_bool(stats, "stats")
    latex = check_path(latex, "latex", optional=True)
    figures = check_path(figures, "figures", optional=True)
    checked = check_report_options(options, "options")
    store = open_store(path)
    for name, folder in (("latex", latex), ("figures", figures)):
        if folder is not None:
            make_folder(folder, name)
    report = build_report(store, with_stats=stats, **checked)
    files: list[str] = []
    if latex is not None:
        files += [str(p) for p in write_latex(report, latex)]
    if figures is not None:
        files += [str(p) for p in write_figures(store, report, figures)]
    report["files"] = files
    return report
