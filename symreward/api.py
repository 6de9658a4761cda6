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
    from symreward.analysis.load import Store
    from symreward.rl.results import TrainingResult
    from symreward.search.loop import GenerationReport, StudyResult

__all__ = ["evolve", "train", "open_store", "analyze"]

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
    from symreward.backends import load_run_config, make_evaluator
    from symreward.config import ConfigError, named_by_option
    from symreward.search.loop import check_study, run_study, validate_config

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
    from symreward.commands.evolve import default_group, names_group

    kind = "random" if random_search else "evolve"
    fallback, note = default_group(kind, db=db, resume=resume, named=names_group(
        group=group, overrides=overrides, config_path=config))
    if note:
        import warnings

        warnings.warn(note.removeprefix("note: "), stacklevel=2)
    options = {
        "training.algo": algo, "env": env, "runs": runs, "group": group if group is not None else fallback,
        "search.seed_exprs": seed_exprs or None, "training.backend": backend,
        "training.workers": workers,
        "tracking.tensorboard": None if tensorboard is None else str(tensorboard),
    }
    try:
        cfg, _ = load_run_config(path=config, overrides=overrides, options=options, quick=quick)
        validate_config(cfg)
    except ConfigError as exc:
        raise ConfigError(exc.key, named_by_option(exc, options, overrides, _EVOLVE_KEYWORDS),
                          name_key=False, source=exc.source) from None
    check_study(db, cfg, kind=kind, resume=resume)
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


def train(
    *,
    algo: Literal["ppo", "dqn"] = "ppo",
    env: str = "CartPole",
    shaping: str = "none",
    steps: int = 500_000,
    seeds: Iterable[int] | str = range(20),
    shaping_mode: Literal["additive", "potential"] = "additive",
    shaping_clip: tuple[float, float] | None = None,
    eval_every: int = 5120,
    eval_episodes: int = 5,
    device: str = "cpu",
) -> list[TrainingResult]:
    """Train one agent per seed as one population batch (``symreward train``).

    ``shaping``: ``"none"``, ``"manual"`` or an expression (prefix or infix text, parsed by the
    whitelist parser). ``seeds``: integers or a range text such as ``"0-19"``. PPO trains whole
    rollouts of 512 steps, so ``steps`` is rounded down to a multiple of 512 (each result's
    ``total_steps`` says how many ran). ``eval_every`` = 0 turns the periodic greedy evaluation
    off.

    Returns:
        One :class:`symreward.rl.results.TrainingResult` per seed, in seed order: learning curve
        (``episode_lengths``, ``episode_end_steps``), ``steps_to_threshold`` and the other
        convergence metrics, ``final_mean_length``, ``eval_curve``.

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
        symreward.expr.ExprError: the shaping expression does not parse.
    """
    from symreward.arguments import (check_choice, check_clip, check_device, check_int,
                                     check_str, eval_config, seed_list)
    from symreward.commands.train import (check_train_memory, min_train_steps, resolve_shaping,
                                          run_training)
    from symreward.envs import resolve_env
    from symreward.hyperparams import MAX_STEPS

    algo = check_choice(algo, "algo", ("ppo", "dqn"))
    env = check_str(env, "env")
    shaping = check_str(shaping, "shaping")
    steps = check_int(steps, "steps", least=1, most=MAX_STEPS)
    seeds_ = seed_list(seeds, "seeds")
    shaping_mode = check_choice(shaping_mode, "shaping_mode", ("additive", "potential"))
    clip = check_clip(shaping_clip, "shaping_clip")
    evaluation = eval_config(eval_every, eval_episodes)
    device = check_device(device, "device")
    try:
        resolve_env(env)
    except ValueError as exc:
        raise ValueError(f"env: {exc}") from None
    label, tree = resolve_shaping(shaping, env)
    least = min_train_steps(algo, None, env)
    if steps < least:
        raise ValueError(f"steps: PPO needs at least {least} steps (one rollout), got {steps}")
    check_train_memory(algo=algo, env=env, seeds=len(seeds_), steps=steps,
                       eval_config=evaluation, knobs="seeds, steps"
                       + (", eval_episodes" if evaluation else ""))
    run = run_training(algo=algo, env=env, shaping_tree=tree, shaping_label=label,
                       seeds=seeds_, steps=steps, device=device, shaping_clip=clip,
                       shaping_mode=shaping_mode, eval_config=evaluation)
    return list(run.results)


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
    from symreward.analysis.options import check_report_options, make_output_folder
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
            make_output_folder(folder, name)
    report = build_report(store, with_stats=stats, **checked)
    files: list[str] = []
    if latex is not None:
        files += [str(p) for p in write_latex(report, latex)]
    if figures is not None:
        files += [str(p) for p in write_figures(store, report, figures)]
    report["files"] = files
    return report
