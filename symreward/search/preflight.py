"""Checks before a study writes anything, and the transaction that opens its runs.

:func:`validate_config` checks what needs the expression language, the env registry or this
machine; :func:`check_study` what the store must (not) hold for a start or a resume;
:func:`open_runs` creates the study's missing runs and locks them in one transaction that
repeats those checks, so concurrent starts and resumes cannot duplicate or interleave runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal

from symreward.canonical import evaluation_fingerprint
from symreward.config import (ConfigError, RunConfig, comparable_configs, diff_configs,
                              set_items, to_dict, with_legacy_values)
from symreward.store import RunInfo, Store, StoreError

__all__ = ["Kind", "validate_config", "check_study", "open_runs"]

Kind = Literal["evolve", "random"]


def validate_config(cfg: RunConfig) -> None:
    """Checks that need the expression language, the env registry or this machine, all before
    anything is written: the env name, every seed expression, the tree depths against the
    parser's limits (:func:`_check_tree_limits`), and the device, the local workers and the
    estimated memory (:func:`symreward.backends.resources.check_resources`).

    Raises:
        ConfigError: naming the key (``env``, ``search.seed_exprs[i]``, ``search.*_depth``,
            ``training.device``, ``training.workers``) or the memory the run needs.
    """
    from symreward.backends.resources import check_resources
    from symreward.envs import resolve_env
    from symreward.expr import ExprError, parse_expr
    from symreward.expr.pset import gp_pset

    try:
        resolve_env(cfg.env)
    except ValueError as exc:
        raise ConfigError("env", str(exc)) from None
    from symreward.envs.spec import ENV_SPECS, env_spec

    spec = env_spec(cfg.env)
    if ENV_SPECS.get(spec.name) is not spec and cfg.training.backend != "inprocess":
        # the worker payloads name a built-in environment (symreward.backends.payload.task_env)
        raise ConfigError("training.backend", f"{spec.name} trains with the inprocess backend "
                          f"only (the worker backends carry the built-in environments "
                          f"{', '.join(ENV_SPECS)}), got {cfg.training.backend!r}")
    for i, text in enumerate(cfg.search.seed_exprs):
        try:
            parse_expr(text, gp_pset(cfg.search.division, env=spec,
                                     primitives=cfg.search.primitives))
        except ExprError as exc:
            raise ConfigError(f"search.seed_exprs[{i}]", f"{text!r}: {exc}") from None
    _check_tree_limits(cfg)
    check_resources(cfg)


def _check_tree_limits(cfg: RunConfig) -> None:
    """Every tree the search can make must parse back (``--resume``, ``inspect``, ``analyze``):
    ``max_depth`` (the operators' height limit) at most the parser's ``MAX_DEPTH``, and the
    init and mutation depths no deeper than the deepest full tree within its ``MAX_NODES``.
    Crossover and mutation results are held to ``MAX_NODES`` by the operators themselves."""
    from symreward.expr import MAX_DEPTH, MAX_NODES, default_pset
    from symreward.search.individual import deepest_full_tree, full_tree_size, max_arity

    s = cfg.search
    if s.max_depth > MAX_DEPTH:
        raise ConfigError("search.max_depth",
                          f"must be <= {MAX_DEPTH}, the deepest tree the parser reads; got {s.max_depth}")
    arity = max_arity(default_pset())
    deepest = deepest_full_tree(arity)
    for key, depth in (("search.init_max_depth", s.init_max_depth),
                       ("search.mut_max_depth", s.mut_max_depth)):
        if depth > deepest:
            raise ConfigError(key, (
                f"must be <= {deepest}: a full tree of depth {deepest + 1} has "
                f"{full_tree_size(deepest + 1, arity)} nodes, over the {MAX_NODES} nodes the "
                f"parser reads back; got {depth}"
            ))


def _env_variant(cfg: RunConfig) -> str:
    from symreward.envs import resolve_env

    return resolve_env(cfg.env)[0]


def check_study(path: str | Path, cfg: RunConfig, *, kind: Kind, resume: bool) -> None:
    """Refuse, before anything is written, what :func:`run_study` must not do.

    Without ``resume`` the store must not hold ``kind`` runs of ``cfg.group`` that have done any
    work (runs a killed or failed start left without a generation are replaced); with it, it
    must hold them, and their stored config must equal ``cfg`` (except :data:`symreward.config.
    EXECUTION_KEYS`). The store is opened as a writer opens it (:meth:`Store.open`), so a
    read-only, corrupt or foreign file is refused here as well. :func:`run_study` repeats the
    check in the transaction that creates the runs.

    Raises:
        StoreError: with a message for the user.
    """
    p = Path(path)
    if not p.exists():
        if resume:
            raise StoreError(f"--resume: there is no store at {str(p)!r} to resume")
        Store.check_can_create(p)
        return
    with Store.open(p) as store:
        _refuse(store, cfg, kind, store.runs(kind=kind, group_label=cfg.group), resume=resume)


def _refuse(store: Store, cfg: RunConfig, kind: Kind, mine: Sequence[RunInfo], *,
            resume: bool) -> None:
    """The rules of :func:`check_study` for ``mine``, the stored ``kind`` runs of the group."""
    p = store.path
    if not resume:
        if any(store.generation_count(r.run_id) for r in mine):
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
        # a config stored before a key existed is read with that key's meaning of the time
        diffs = diff_configs(*comparable_configs(with_legacy_values(run.config), wanted))
        if diffs:
            shown = "; ".join(f"{k}: stored {a!r}, given {b!r}" for k, a, b in diffs[:5])
            more = f" (and {len(diffs) - 5} more)" if len(diffs) > 5 else ""
            hint = set_items((k, a) for k, a, _ in diffs if a is not None)
            env = next((a for k, a, _ in diffs if k == "env"), None)
            raise StoreError(
                f"--resume: the config differs from the one stored with run {run.run_id}: "
                f"{shown}{more}" + (f"; to resume it, add {hint}" if hint else "")
                + _import_warning(env)
            )


def _import_warning(env: object) -> str:
    """What the user should know before taking a stored ``env`` from a hint: a ``module:id``
    name (gymnasium's form, optionally after ``gym:``) imports ``module``, which runs its code.
    The store names it, so the user decides whether to trust it; ``""`` for other names."""
    if not isinstance(env, str):
        return ""
    from symreward.envs.adapter import GYM_PREFIX

    module = env.removeprefix(GYM_PREFIX).rpartition(":")[0].strip()
    if not module:
        return ""
    return (f" (note: env {env!r} names the Python module {module!r}, which symreward will "
            f"then import, running its code; the store chose that module, so add the option "
            "only if you trust it)")


def open_runs(store: Store, cfg: RunConfig, kind: Kind, *, resume: bool) -> list[RunInfo]:
    """The study's runs, created where missing and locked for this process
    (:meth:`Store.lock_runs`), in one write transaction with the checks of :func:`check_study`:
    two starts of one group cannot both create its runs, two resumes cannot both run them.
    Without ``resume``, runs that a killed or failed start left without any generation are
    replaced.

    Raises:
        StoreError: as :func:`check_study`, or a run that another process holds.
    """
    env = _env_variant(cfg)
    fingerprint = evaluation_fingerprint(cfg, env_variant=env)
    config = to_dict(cfg)
    with store.transaction():
        mine = store.runs(kind=kind, group_label=cfg.group)
        if not resume and mine and not any(store.generation_count(r.run_id) for r in mine):
            _lock(store, mine, cfg, resume=False)
            store.discard_runs([r.run_id for r in mine])
            mine = []
        _refuse(store, cfg, kind, mine, resume=resume)
        existing = {r.seed: r for r in mine}
        out = []
        for i in range(cfg.runs):
            seed = cfg.seed_base + i
            run = existing.get(seed)
            if run is None:
                run_id = store.create_run(
                    kind=kind, group_label=cfg.group, algo=cfg.training.algo, env=env,
                    seed=seed, config=config, eval_fingerprint=fingerprint,
                )
                run = RunInfo(run_id, kind, cfg.group, cfg.training.algo, env, seed, config,
                              "running", fingerprint)
            out.append(run)
        _lock(store, out, cfg, resume=resume)
    return out


def _lock(store: Store, runs: Sequence[RunInfo], cfg: RunConfig, *, resume: bool) -> None:
    """Lock ``runs`` for this process, or refuse: another process is running one of them."""
    busy = store.lock_runs([r.run_id for r in runs])
    if busy is None:
        return
    where = repr(str(store.path))
    if resume:
        raise StoreError(f"{where}: run {busy} is being resumed by another process; wait until "
                         "it ends")
    raise StoreError(f"{where}: group {cfg.group!r} is being started by another process "
                     f"(run {busy}); wait until it ends, or choose another group")
