"""What ``symreward inspect`` shows: a selection's best distinct expressions with their forms,
fitness components and weights, origin and, scored against the unshaped baseline, the baseline
beside each; and where the no-shaping tree ranks. As JSON-able records
(:func:`inspect_selection`) and as the command's text lines (:func:`record_lines`,
:func:`no_shaping_lines`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import pandas as pd

from symreward.baselines import NO_BASELINE, describe, paired_baseline

from .baselines import no_shaping_ranks, zero_keys
from .best import best_per_env, env_of_exprs
from .envs import spec_named
from .expressions import COMPONENT_ORDER, describe_many, select_evaluations, with_forms
from .report import to_jsonable

if TYPE_CHECKING:
    from .load import Store

__all__ = ["inspect_selection", "fitness_weights", "baseline_trained", "record_lines",
           "no_shaping_lines", "plural"]


def inspect_selection(
    store: Store, *, run: int | None, group: str | None, n_best: int, timeout_s: float,
    simplify: bool,
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """The store's evaluations of run ``run`` and group ``group`` (None: all;
    :func:`analysis.expressions.select_evaluations`), and what inspect shows of them: ``best``,
    the ``n_best`` best distinct expressions of each environment (never compared across
    environments) with their forms, their run's fitness ``weights`` and their ``baseline``
    (None where not scored against one); ``no_shaping``, where the no-shaping tree ranks
    (:func:`analysis.baselines.no_shaping_ranks`); ``baseline_note``, where no listed tree has a
    baseline, what that means and how to get one."""
    selected = select_evaluations(store.evaluations, run=run, group=group)
    best = best_per_env(selected, n_best)  # each environment's own best: never compared
    infos = describe_many(list(best["expr"]) if len(best) else [], timeout_s=timeout_s,
                          simplify=simplify, env_of=env_of_exprs(selected))
    best = with_forms(best, timeout_s=timeout_s, simplify=simplify, infos=infos)
    records = to_jsonable(best.to_dict(orient="records"))
    for r in records:
        r["weights"] = fitness_weights(store, r.get("run_id"))
        r["baseline"] = paired_baseline({k: r.get(k) for k in ("absolute", "relative",
                                                               "relative_se", "seeds")})
    no_shaping = to_jsonable(no_shaping_ranks(selected, zero_keys(store)))
    note = (None if not records or any(r["baseline"] for r in records) else NO_BASELINE)
    return selected, {"best": records, "no_shaping": no_shaping, "baseline_note": note}


#: The fitness weights (run config ``fitness.lambda_<component>``) of the penalty components.
_WEIGHTED = ("domain", "const", "forgetting", "volatility")


def fitness_weights(store: Any, run_id: Any) -> dict[str, float]:
    """component -> its weight in the fitness of run ``run_id``, from the run's stored config
    (``fitness.lambda_<component>``; performance weighs 1); empty where the config does not
    say."""
    if run_id is None or "config" not in store.runs.columns:
        return {}
    rows = store.runs.loc[store.runs["run_id"] == int(run_id), "config"]
    config = rows.iloc[0] if len(rows) else None
    fitness = config.get("fitness") if isinstance(config, dict) else None
    if not isinstance(fitness, dict):
        return {}
    weights = {"performance": 1.0}
    for name in _WEIGHTED:
        value = fitness.get(f"lambda_{name}")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            weights[name] = float(value)
    return weights


def baseline_trained(store: Store, selected: pd.DataFrame) -> bool:
    """Whether the unshaped baseline was trained beside the selection's generations (operator
    ``baseline`` rows of its runs), not as a member."""
    controls = store.controls
    return bool(len(controls)) and bool(
        ((controls["operator"] == "baseline")
         & controls["run_id"].isin(selected["run_id"].unique())).any())


def record_lines(r: Mapping[str, Any]) -> list[str]:
    """The text of one listed expression (a record of :func:`inspect_selection`): rank,
    fitness and components (weight 0: not in the fitness), environment beyond CartPole, its
    forms, origin and the baseline beside it."""
    parts = [f"{k} {r[k]:.4g}" + (" (weight 0: not in the fitness)"
                                  if r["weights"].get(k) == 0 else "")
             for k in COMPONENT_ORDER if isinstance(r.get(k), float)]
    lines = [f"\n#{r['rank']}  fitness {r['fitness']:.4g}"
             + (f"  ({', '.join(parts)})" if parts else "")]
    if r.get("env"):
        spec = spec_named(r["env"])
        lines.append(f"    env:        {spec.name} (variables {', '.join(spec.variables)}; "
                     f"measure: episode {spec.measure}, threshold {spec.threshold:g})")
    lines.append(f"    raw:        {r['expr']}")
    if r.get("infix"):
        lines.append(f"    infix:      {r['infix']}")
    simplified = r.get("simplified") or f"(not simplified: {r.get('status')})"
    lines.append(f"    simplified: {simplified}")
    if r.get("latex"):
        lines.append(f"    latex:      {r['latex']}")
    lines.append(f"    size {r['size']}, depth {r['depth']}; run {r['run_id']} "
                 f"(group {r['group_label']}), generation {r['generation']}, index {r['idx']}, "
                 f"operator {r['operator']}, parents {r['parents']}; "
                 f"{plural(r['n_evaluations'], 'evaluation')} of this key, first in generation "
                 f"{r['first_generation']}")
    if r["baseline"]:
        lines.append(f"    baseline:   {describe(r['baseline'])}")
    if r.get("error"):
        lines.append(f"    note: {r['error']}")
    return lines


def no_shaping_lines(ranks: list[dict[str, Any]], records: list[dict[str, Any]], *,
                     trained: bool) -> list[str]:
    """Where the no-shaping tree (0 and its equivalents by canonical key) ranks among the
    distinct trees, or that the selection never evaluated it (``trained``: the unshaped
    baseline was trained beside the generations, not as a member)."""
    if not ranks:
        return ["\nno shaping (the tree 0 or an equivalent): not evaluated as a member of "
                "this selection" + ("; the unshaped baseline was trained beside every "
                                    "generation (the baseline lines above)" if trained else "")]
    lines = []
    for z in ranks:
        where = f" ({z['env']})" if len(ranks) > 1 else ""
        shown = any(r.get("eval_id") == z["eval_id"] for r in records)
        gain = f", gain {z['gain']:+.4g}" if z.get("gain") is not None else ""
        if z.get("performance") is not None:
            gain += f", performance {z['performance']:.4g}"
        lines.append(f"\nno shaping{where} (the tree 0 or an equivalent, here {z['expr']}): rank "
                     f"{z['rank']} of {z['of']} distinct trees, fitness {z['fitness']:.4g}{gain} "
                     f"(run {z['run_id']}, group {z['group_label']}, generation "
                     f"{z['generation']}); {plural(z['above'], 'distinct tree')} scored higher"
                     + ("" if shown else ", so it is not among those listed"))
    return lines


def plural(n: int, noun: str) -> str:
    """``"1 distinct tree"``, ``"3 distinct trees"``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"
