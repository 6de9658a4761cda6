"""Run an :class:`~symreward.experiments.definitions.Experiment` into one study store.

Group labels (what ``symreward analyze`` compares):

* A (grid): one group per configuration, e.g. ``A1-0``; evolution runs.
* B: ``B/<algo>/search-evolve`` and ``B/<algo>/search-random`` (the searches), then one ``train``
  group per approach: ``B/<algo>/none``, ``B/<algo>/manual``, ``B/<algo>/random``,
  ``B/<algo>/evolved``, and the constant controls ``B/<algo>/random_const`` and
  ``B/<algo>/evolved_const``.
* D: B's groups per environment, ``D/<env>/<algo>/search-evolve`` ... ``D/<env>/<algo>/
  evolved_const``, and the potential-based arms ``D/<env>/<algo>/manual_potential`` and
  ``D/<env>/<algo>/evolved_potential``: the manual and the evolved function (the same prefix
  as the additive arms) trained as potentials, reward + gamma * f(s') - f(s) with the
  algorithm's discount and the search's range clip. The search itself stays additive (as B's):
  the potential arms ask whether the function the search found also helps as a potential,
  which leaves the optimal policy unchanged (Ng, Harada & Russell 1999), where an additive,
  always-positive term can pay the agent to keep the episode going (MountainCar).
* C: ``C/<variant>/shaped`` and ``C/<variant>/none``, then the constant control
  ``C/<variant>/shaped_const`` (``train`` groups).
* V: ``V/<algo>/pool``, ``V/<algo>/fitness/<schedule>-<steps>``, ``V/<algo>/final`` and
  ``V/<algo>/none`` (see :mod:`symreward.experiments.validity`).

A *constant control* (``<arm>_const``) trains with the shaping replaced by a constant equal to
the recorded mean of the function's shaping term: in B the mean over the fitness run of the
search's best evaluation (its ``shaping_mean`` component, read from the store), in C the mean
over the final trainings of the ``shaped`` arm on the same variant (read from the store). A
function that beats no shaping but not its own constant gains by reward scale, not by what it
says about the states. Constant arms are additive and unclipped; every other shaped arm trains
with the search's ``training.shaping_mode`` and range clip, and the final trainings use the
search's PPO/DQN hyperparameters, so a fitness run (``fitness.schedule = final``) is the start
of the final training.

Design (A1-A4, B and D; :mod:`symreward.experiments.plan`): each group's runs are independent
runs with their own seeds (no two search groups of the design share a run seed, so none shares
a first generation; a plan where they would is refused before anything runs), every configuration of an experiment has the same evaluation budget
``population x generations x runs`` (checked on the resolved configs, ``--set`` included), and a
search reuses stored results only within one run (``search.reuse = "run"``; ``--set
search.reuse=store`` opts into sharing). B's ``random`` and ``evolved`` arms train the best
function by fitness over all runs of their search; the search's stage summary names it
(``selected``) and the arm's stored config records where it came from (``source``). The final
trainings of B, C and D run on seeds ``final_seed_base + i`` (42 + i, appendix A). ``preset``
(the definition's, or ``experiment run --preset``) applies to every search config and, through
it, to the final trainings' hyperparameters; C without B's function loads it itself.

Pairing convention (what :mod:`analysis` reads to choose its test):

* Search groups (``evolve`` / ``random`` runs) are never paired: their runs have distinct
  seeds (``runs.seed``; the stored config's ``seed_base`` and ``runs``) and are independent
  samples, so two search groups compare by an unpaired test (Mann-Whitney U).
* A ``train`` group's stored config carries ``paired_by_seed``: a string naming its pairing
  block (``"B/<algo>"`` for B's arms of one algorithm, ``"D/<env>/<algo>"`` for D's arms of
  one environment and algorithm, ``"C"`` for C's arms). Every group of one
  block trained on the same seeds (the config's ``seeds`` list, ``trainings.seed``) by design,
  so two groups with the same ``paired_by_seed`` compare paired, seed by seed (Wilcoxon
  signed-rank over the seeds they share). Groups without the key (V's, or stores written before
  it existed) or with different values are independent.

Every stage commits as it finishes, so ``resume`` continues a killed experiment: finished
stages are skipped (their stored config must match), a half-finished search resumes from its
last generation checkpoint. A store written by other definitions (or other ``--set`` values) is
refused before anything runs, in one line naming the first group that differs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from symreward.experiments.definitions import (POTENTIAL_SUFFIX, Experiment, ExperimentError,
                                               final_seed_list)
from symreward.experiments.plan import (SearchStage, approach_cells, cell_prefix,
                                        check_seed_blocks, search_overrides, search_stages)
from symreward.experiments.setup import (Arm, ExperimentContext, Setup, arm_config, loader,
                                         rl_config, search, search_config, seed_range)
from symreward.experiments.validity import planned_validity_groups, run_validity

__all__ = ["run_experiment", "planned_groups", "ExperimentContext"]

_search_config = search_config  # the name this module had for it (tests import it from here)

#: Suffix of a constant-control arm: ``evolved_const`` controls ``evolved``.
CONST_SUFFIX = "_const"
_C_ARMS = ("shaped", "none")


def planned_groups(exp: Experiment) -> list[tuple[str, str]]:
    """(kind, group label) of every stage, in run order. kind: evolve | random | train."""
    if exp.kind == "grid":
        return [("evolve", c.group) for c in exp.configs]
    if exp.kind == "approaches":
        out: list[tuple[str, str]] = []
        for env, algo in approach_cells(exp):
            prefix = cell_prefix(exp, env, algo)
            out += [("evolve", f"{prefix}/search-evolve"), ("random", f"{prefix}/search-random")]
            out += [("train", f"{prefix}/{a}") for a in exp.approaches]
        return out
    if exp.kind == "validity":
        return planned_validity_groups(exp)
    out = [("train", f"C/{v}/{arm}") for v in exp.variants for arm in _C_ARMS]
    return out + [("train", f"C/{v}/shaped{CONST_SUFFIX}") for v in exp.variants]


def run_experiment(exp: Experiment, ctx: ExperimentContext) -> dict[str, Any]:
    """Run every stage of ``exp`` into ``ctx.db``; returns a JSON-able summary.

    Raises:
        ExperimentError: a stage already stored without ``resume``, a stored config that differs,
            C without an expression.
        symreward.config.ConfigError: bad ``overrides``.
        ExperimentError: also a fault of the store (read-only, disk full, corrupt), or a search
            whose fitness cannot see a difference (:mod:`symreward.search.signal`), in one line.
    """
    from symreward.search.signal import NoSignalError
    from symreward.store import StoreError

    try:
        return _run_stages(exp, ctx)
    except (StoreError, NoSignalError) as exc:
        raise ExperimentError(str(exc)) from None


def _run_stages(exp: Experiment, ctx: ExperimentContext) -> dict[str, Any]:
    """What :func:`run_experiment` does, with store faults still as StoreError."""
    from symreward.store import Store

    check_seed_blocks([exp], ctx.overrides)
    searches = _resolved_searches(exp, ctx)
    _refuse_existing(exp, ctx, searches)
    summary: dict[str, Any] = {"experiment": exp.name, "db": str(ctx.db), "stages": []}
    if exp.preset is not None:
        summary["preset"] = exp.preset
    if searches:
        ctx = dataclasses.replace(ctx, overrides=search_overrides(ctx.overrides))
    if exp.kind == "grid":
        for stage, _ in searches:
            summary["stages"].append(search(exp, ctx, stage))
    elif exp.kind == "approaches":
        for env, algo in approach_cells(exp):
            where = algo if env is None else f"{env} {algo}"
            if ctx.algos is not None and algo not in ctx.algos:
                ctx.echo(f"[{exp.name}] {where}: not run (--algo); run it later with --resume")
                continue
            if env is not None and ctx.envs is not None and env not in ctx.envs:
                ctx.echo(f"[{exp.name}] {where}: not run (--env); run it later with --resume")
                continue
            mine = [st for st, _ in searches if st.settings["training.algo"] == algo
                    and st.settings.get("env") == env]
            summary["stages"] += _approaches(exp.cell(env, algo), ctx, algo, mine, env)
    elif exp.kind == "validity":
        summary["stages"] += run_validity(exp, ctx)
    else:
        summary["stages"] += _transfer(exp, ctx)
    with Store.open(ctx.db) as store:
        summary["runs"] = len(store.runs())
    return summary


# -- stages ---------------------------------------------------------------------------------


def _resolved_searches(exp: Experiment, ctx: ExperimentContext) -> list[tuple[SearchStage, Any]]:
    """The search stages of A1-A4, B and D with their resolved RunConfigs, checked for one common
    evaluation budget (``--set`` may change sizes, but not unequally).

    Raises:
        ExperimentError: unequal budgets.
        symreward.config.ConfigError: a bad ``--set`` item or value.
    """
    stages = search_stages(exp, ctx.overrides)
    sctx = dataclasses.replace(ctx, overrides=search_overrides(ctx.overrides))
    out = [(st, search_config(_cell_of(exp, st), sctx, st.group, st.settings, echo=False))
           for st in stages]
    budgets = {st.group: c.runs * c.search.population * c.search.generations for st, c in out}
    if len(set(budgets.values())) > 1:
        shown = ", ".join(f"{g} {n}" for g, n in budgets.items())
        raise ExperimentError(
            f"experiment {exp.name}: its searches must have one evaluation budget (population x "
            f"generations x runs), got {shown}; a --set of search.population, "
            "search.generations or runs must keep them equal")
    return out


def _cell_of(exp: Experiment, stage: SearchStage) -> Experiment:
    """``exp`` with the final budget of the stage's (env, algo) cell (D's differ per cell)."""
    if exp.kind != "approaches":
        return exp
    return exp.cell(stage.settings.get("env"), str(stage.settings["training.algo"]))


def _refuse_existing(exp: Experiment, ctx: ExperimentContext,
                     searches: Sequence[tuple[SearchStage, Any]] = ()) -> None:
    """Without resume, nothing of this experiment may be in the store yet; with it, what is
    stored must be this design (:func:`_refuse_other_design`). Nothing is written."""
    from symreward.store import Store

    if not ctx.db.exists():
        if not ctx.db.parent.is_dir():
            raise ExperimentError(f"cannot create {str(ctx.db)!r}: its directory does not exist")
        return
    with Store.open(ctx.db) as store:  # refuses a read-only, corrupt or foreign store up front
        stored = {(r.kind, r.group_label) for r in store.runs()}
        if ctx.resume:
            _refuse_other_design(exp, ctx, store, searches)
    if ctx.resume:
        return
    clash = [g for k, g in planned_groups(exp) if (k, g) in stored]
    if clash:
        raise ExperimentError(
            f"{str(ctx.db)!r} already holds experiment {exp.name} groups ({', '.join(clash[:3])}"
            f"{', ...' if len(clash) > 3 else ''}); pass --resume to continue, or use another --db"
        )


def _refuse_other_design(exp: Experiment, ctx: ExperimentContext, store: Any,
                         searches: Sequence[tuple[SearchStage, Any]]) -> None:
    """``--resume`` on a store whose stored search configs or final-training seeds differ from
    this design (older definitions, other ``--set`` values): one line, before anything runs,
    so two designs never mix in one store."""
    from symreward.config import comparable_configs, diff_configs, to_dict, with_legacy_values

    where = f"--resume: {str(ctx.db)!r} holds experiment {exp.name}"
    for stage, cfg in searches:
        wanted = to_dict(cfg)
        for run in store.runs(kind=stage.kind, group_label=stage.group):
            diffs = diff_configs(*comparable_configs(with_legacy_values(run.config), wanted))
            if diffs:
                shown = "; ".join(f"{k}: stored {a!r}, now {b!r}" for k, a, b in diffs[:3])
                raise ExperimentError(
                    f"{where} group {stage.group!r} with another config ({shown}"
                    f"{'; ...' if len(diffs) > 3 else ''}): it was written by other experiment "
                    "definitions or --set values; use another --db")
    if exp.kind not in ("approaches", "transfer"):
        return
    seeds = final_seed_list(exp)
    for kind, group in planned_groups(exp):
        for run in store.runs(kind="train", group_label=group) if kind == "train" else ():
            if run.config.get("seeds") != seeds:
                raise ExperimentError(
                    f"{where} group {group!r} trained on other seeds "
                    f"({seed_range(run.config.get('seeds'))}, now {seed_range(seeds)}): it was "
                    "written by other experiment definitions; use another --db")


def constant_expr(mean: float) -> str:
    """The prefix expression of a constant shaping term (a float that round-trips exactly)."""
    from symreward.expr import parse_expr, to_prefix

    return to_prefix(parse_expr(repr(float(mean))))


def _recorded_mean(stage: Mapping[str, Any]) -> float:
    """The best evaluation's recorded mean shaping term, or an error saying why there is none."""
    mean = stage.get("best_shaping_mean")
    if mean is None:
        raise ExperimentError(
            f"the best evaluation of {stage['group']!r} (eval {stage.get('best_eval_id')}) has no "
            "recorded shaping mean (it was stored before shaping statistics were recorded); "
            "run the experiment into a new --db for its constant-control arm"
        )
    return float(mean)


def _approaches(exp: Experiment, ctx: ExperimentContext, algo: str,
                searches: Sequence[SearchStage], env: str | None = None) -> list[dict[str, Any]]:
    """B (``env`` None, CartPole) or one environment of D for one algorithm: its evolution and
    random search (``searches``, in that order), then every arm's final trainings (``exp``'s
    ``final_steps`` is this cell's budget)."""
    from symreward.envs.spec import env_spec
    from symreward.expr import to_prefix

    stages = [search(exp, ctx, st) for st in searches]
    prefix = cell_prefix(exp, env, algo)
    settings = {**exp.search, "training.algo": algo}
    if env is not None:
        settings = {**settings, **exp.search_env.get(env, {}), "env": env}
    setup = Setup.of(search_config(exp, ctx, f"{prefix}/final", settings, echo=False))
    arm_env = "CartPole" if env is None else env
    manual = exp.manual or env_spec(arm_env).manual_shaping
    shaping = {
        "none": None,
        "manual": to_prefix(_parse(manual, arm_env)),
        "random": stages[1]["best_expr"],
        "evolved": stages[0]["best_expr"],
    }
    means = {"random": stages[1], "evolved": stages[0]}
    arms = []
    for a in exp.approaches:
        base = a[: -len(CONST_SUFFIX)] if a.endswith(CONST_SUFFIX) else None
        potential = a[: -len(POTENTIAL_SUFFIX)] if a.endswith(POTENTIAL_SUFFIX) else None
        if potential is not None:
            source = {"arm": f"{prefix}/{potential}", "rule": "its function as a potential"}
            if potential in means:
                source = {**source, "group": means[potential]["group"],
                          "eval_id": means[potential]["best_eval_id"]}
            arms.append(dataclasses.replace(
                setup.arm(f"{prefix}/{a}", arm_env, shaping[potential]), mode="potential",
                source=source))
        elif base is None:
            arm = setup.arm(f"{prefix}/{a}", arm_env, shaping[a])
            if a in means:
                stage = means[a]
                arm = dataclasses.replace(arm, source={
                    "group": stage["group"], "eval_id": stage["best_eval_id"],
                    "rule": "best fitness over all runs of the search"})
            arms.append(arm)
        elif base in means:
            arms.append(Arm(f"{prefix}/{a}", arm_env,
                            constant_expr(_recorded_mean(means[base])),
                            control_of=f"{prefix}/{base}"))
        else:
            raise ExperimentError(f"experiment {exp.name}: approach {a!r} has no recorded mean "
                                  f"(constant controls exist for {', '.join(means)})")
    stages += _train_arms(exp, ctx, algo, arms, setup)
    return stages


def _transfer(exp: Experiment, ctx: ExperimentContext) -> list[dict[str, Any]]:
    from symreward.expr import parse_expr, to_prefix

    expr = ctx.expr or _best_of_group(ctx.db, exp.expr_from_group)
    if expr is None:
        raise ExperimentError(
            f"experiment {exp.name} needs a shaping function: run B first into the same --db "
            f"(its group {exp.expr_from_group!r}), or pass --expr, e.g. --expr '{exp.thesis_expr}'"
        )
    prefix = to_prefix(parse_expr(expr))
    setup = _transfer_setup(exp, ctx, from_store=ctx.expr is None)
    ctx.echo(f"[{exp.name}] shaping function: {prefix} ({setup.mode})")
    arms = [setup.arm(f"C/{v}/{arm}", v, prefix if arm == "shaped" else None)
            for v in exp.variants for arm in _C_ARMS]
    stages = _train_arms(exp, ctx, exp.algo, arms, setup)
    controls = [Arm(f"C/{v}/shaped{CONST_SUFFIX}", v,
                    constant_expr(_shaped_arm_mean(ctx.db, f"C/{v}/shaped")),
                    control_of=f"C/{v}/shaped") for v in exp.variants]
    return stages + _train_arms(exp, ctx, exp.algo, controls, setup)


def _transfer_setup(exp: Experiment, ctx: ExperimentContext, *, from_store: bool) -> Setup:
    """C trains like the search its function came from: B's stored config (shaping mode, range
    clip, hyperparameters) where the function is B's best, else the defaults with the
    ``--set`` overrides."""
    from symreward.store import Store

    cfg = loader(exp.preset)(options={"training.algo": exp.algo,
                                       "training.final_steps": exp.final_steps,
                                       "fitness.schedule": "compressed"}, overrides=ctx.overrides)
    if from_store and ctx.db.exists():
        with Store.open(ctx.db) as store:
            runs = store.runs(kind="evolve", group_label=exp.expr_from_group)
        if runs:
            stored = _stored_run_config(runs[0].config)
            if any(o.startswith("training.shaping_mode") for o in ctx.overrides) and (
                    stored.training.shaping_mode != cfg.training.shaping_mode):
                raise ExperimentError(
                    f"experiment {exp.name}: {exp.expr_from_group!r} was searched with "
                    f"training.shaping_mode = {stored.training.shaping_mode}, not "
                    f"{cfg.training.shaping_mode}; drop the --set or pass --expr")
            searched = runs[0].config.get("preset") or None  # "" or absent: none
            if searched != exp.preset:
                raise ExperimentError(
                    f"experiment {exp.name}: {exp.expr_from_group!r} was searched with preset "
                    f"{searched or 'none'}, not {exp.preset or 'none'}; pass --preset "
                    f"{searched or 'none'}, or --expr to train the function with this preset")
            return Setup.of(stored)
    return Setup.of(cfg)


def _stored_run_config(config: Mapping[str, Any]) -> Any:
    """A stored search config as a RunConfig, read with the meaning of its time
    (:func:`symreward.config.with_legacy_values`) and without its execution keys, which only
    said how that machine ran it (and may not validate on this one). Read as data
    (``from_dict(stored=True)``: no import, no environment built); an env that is not built in
    is refused, since the experiments train built-in environments only."""
    from symreward.config import EXECUTION_KEYS, from_dict, with_legacy_values
    from symreward.envs.spec import builtin_spec

    data = with_legacy_values(config)
    for key in EXECUTION_KEYS:
        section, _, name = key.partition(".")
        data.get(section, {}).pop(name, None)
    cfg = from_dict(data, stored=True)
    if builtin_spec(cfg.env) is None:
        raise ExperimentError(f"the stored search config names env {cfg.env!r}, not a built-in "
                              "environment; experiments train built-in environments only")
    return cfg


def _shaped_arm_mean(db: Path, group: str) -> float:
    """Mean over a stored shaped arm's trainings of their recorded mean shaping term."""
    from symreward.store import Store

    with Store.open(db) as store:
        means = store.training_shaping_means(group)
    if not means or any(m is None for m in means):
        raise ExperimentError(
            f"group {group!r} has no recorded shaping mean (stored before shaping statistics "
            "were recorded); run the experiment into a new --db for its constant-control arms")
    return float(sum(means) / len(means))


def _best_of_group(db: Path, group: str) -> str | None:
    from symreward.store import Store

    if not db.exists():
        return None
    with Store.open(db) as store:
        ids = [r.run_id for r in store.runs(kind="evolve", group_label=group)]
        best = store.best_evaluation(ids)
    return None if best is None else str(best["expr"])


def _train_arms(exp: Experiment, ctx: ExperimentContext, algo: str, arms: Sequence[Arm],
                setup: Setup) -> list[dict[str, Any]]:
    """Train every arm over the final seeds; arms run as one population batch per
    ``ctx.max_batch`` agents and each arm commits as one ``train`` run."""
    from symreward.store import Store

    todo = []
    stages = []
    rl = rl_config(algo, exp.final_steps, setup.cfg)
    with Store.open(ctx.db, create=True) as store:
        for arm in arms:
            wanted = arm_config(exp, algo, arm, rl)
            stored = store.runs(kind="train", group_label=arm.group)
            if stored:
                if stored[0].config != wanted:
                    raise ExperimentError(
                        f"--resume: group {arm.group!r} is stored with another config; use another --db"
                    )
                ctx.echo(f"[{exp.name}] {arm.group}: already stored, skipped")
                stages.append({"kind": "train", "group": arm.group, "label": _arm_label(arm),
                               "skipped": True})
            else:
                todo.append((arm, wanted))
    # Arms in one batch train together; every agent's result is independent of its batch.
    per_batch = max(1, ctx.max_batch // exp.final_seeds)
    for start in range(0, len(todo), per_batch):
        chunk = todo[start : start + per_batch]
        ctx.echo(f"[{exp.name}] training {', '.join(a.group for a, _ in chunk)}: {exp.final_seeds} "
                 f"seeds x {exp.final_steps} steps")
        results = _train_chunk(ctx, algo, exp, [a for a, _ in chunk], rl)
        with Store.open(ctx.db, create=True) as store:
            for (arm, wanted), res in zip(chunk, results):
                store.record_trainings(group_label=arm.group, algo=algo, env=arm.env, config=wanted,
                                       shaping=arm.prefix or "none", results=res)
                solved = sum(r.steps_to_threshold is not None for r in res)
                stages.append({"kind": "train", "group": arm.group, "label": _arm_label(arm),
                               "shaping": arm.prefix or "none", "seeds": len(res),
                               "solved": solved})
    return stages


def _arm_label(arm: Arm) -> str:
    """What sets an arm apart: ``B/ppo/evolved`` -> ``algo = ppo, shaping = evolved``,
    ``C/HighGravity/shaped`` -> ``env = HighGravity, shaping = shaped``,
    ``D/Acrobot-v1/dqn/none`` -> ``env = Acrobot-v1, algo = dqn, shaping = none``."""
    parts = arm.group.split("/")
    if len(parts) == 4:
        return f"env = {parts[1]}, algo = {parts[2]}, shaping = {parts[3]}"
    if parts[0] == "C" and len(parts) == 3:
        return f"env = {parts[1]}, shaping = {parts[2]}"
    if len(parts) == 3:
        return f"algo = {parts[1]}, shaping = {parts[2]}"
    return f"shaping = {parts[-1]}"


def _train_chunk(ctx: ExperimentContext, algo: str, exp: Experiment, chunk: Sequence[Arm],
                 rl: Any) -> list[list[Any]]:
    """The arms of ``chunk`` over the final seeds, as one population batch."""
    from symreward.training.batch import shaping_job, train_shapings

    jobs = [shaping_job(arm.prefix, arm.env, mode=arm.mode, clip=arm.clip) for arm in chunk]
    return train_shapings(algo, jobs, final_seed_list(exp), config=rl, train=ctx.train)


def _parse(text: str, env: str) -> Any:
    """``text`` as a tree over ``env``'s variables (CartPole's, its variants', by default)."""
    from symreward.envs.spec import env_spec
    from symreward.expr import parse_expr

    return parse_expr(text, env=env_spec(env))  # (CartPole's spec reads as None does)
