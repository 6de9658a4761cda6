"""The best expressions of a store and their clusters: the report's ``best_expressions`` and
``clusters`` sections, and what ``symreward inspect`` lists.

Fitness is never compared across environments: a store of several environments lists each
environment's own best (``env`` column) and clusters each environment's candidates on their
own; every expression is read with its environment's variables (:mod:`analysis.envs`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import pandas as pd

from . import clustering, expressions
from .envs import DEFAULT_ENV, is_cartpole_only

if TYPE_CHECKING:
    from .load import Store

__all__ = ["records", "best_per_env", "env_of_exprs", "clusters_section", "describe_all",
           "name_clusters", "best_records"]


def records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    """A frame's rows as dicts with string keys."""
    return [{str(k): v for k, v in row.items()} for row in frame.to_dict(orient="records")]


def _env_names(evaluations: pd.DataFrame) -> list[str]:
    """The spec names of the evaluations' runs, in store order (CartPole without the column)."""
    if "env_spec" not in evaluations.columns or evaluations.empty:
        return [DEFAULT_ENV]
    return [str(e) for e in dict.fromkeys(evaluations["env_spec"])]


def best_per_env(evaluations: pd.DataFrame, n: int) -> pd.DataFrame:
    """The ``n`` best distinct expressions of each environment (fitness is never compared
    across environments), with an ``env`` column where the store holds any but CartPole."""
    names = _env_names(evaluations)
    if is_cartpole_only(names):
        return expressions.best_distinct(evaluations, n=n)
    parts = []
    for env in names:
        best = expressions.best_distinct(evaluations[evaluations["env_spec"] == env], n=n)
        best.insert(1, "env", env)
        parts.append(best)
    return pd.concat(parts, ignore_index=True)


def env_of_exprs(evaluations: pd.DataFrame) -> dict[str, str]:
    """stored prefix -> the spec name of the (first) run that stored it."""
    if "env_spec" not in evaluations.columns:
        return {}
    return dict(zip(evaluations["expr"].iloc[::-1], evaluations["env_spec"].iloc[::-1]))


def clusters_section(
    store: Store, *, n_clusters: int, cluster_max: int
) -> dict[str, list[dict[str, Any]]]:
    """``behaviour`` and ``structure``: the clusters of each environment's ``cluster_max`` best
    distinct expressions (:func:`analysis.clustering.cluster_expressions`), with ``env``
    beyond CartPole."""
    out: dict[str, list[dict[str, Any]]] = {"behaviour": [], "structure": []}
    ev = store.evaluations
    names = _env_names(ev)
    for env in names:
        part = ev if len(names) == 1 else ev[ev["env_spec"] == env]
        candidates = expressions.best_distinct(part, n=cluster_max)
        if candidates.empty:
            continue
        for by in ("behaviour", "structure"):
            rows = clustering.cluster_expressions(candidates, by=by, n_clusters=n_clusters,
                                                  env=env)
            if not is_cartpole_only(names):
                rows = [{"env": env, **r} for r in rows]
            out[by] += rows
    return out


def describe_all(
    best: pd.DataFrame, clusters: Mapping[str, list[dict[str, Any]]], *, simplify: bool,
    timeout_s: float, env_of: Mapping[str, str] | None = None,
) -> dict[str, expressions.ExpressionInfo]:
    """Forms of every expression the report shows, each simplified once, read with the
    variables of its environment (``env_of``: prefix -> spec name; default CartPole)."""
    prefixes = list(best["expr"]) if len(best) else []
    for rows in clusters.values():
        for c in rows:
            prefixes += [c["best_expr"], c["representative_expr"]]
    return expressions.describe_many(prefixes, timeout_s=timeout_s, simplify=simplify,
                                     env_of=env_of)


def name_clusters(clusters: Mapping[str, list[dict[str, Any]]],
                  infos: Mapping[str, expressions.ExpressionInfo]) -> None:
    """Give every cluster its best and representative expression's shown form and LaTeX
    (``best``, ``representative``, ``best_latex``, ``representative_latex``), in place."""
    for rows in clusters.values():
        for c in rows:
            c["best"] = infos[c["best_expr"]].display
            c["representative"] = infos[c["representative_expr"]].display
            c["best_latex"] = infos[c["best_expr"]].latex
            c["representative_latex"] = infos[c["representative_expr"]].latex


def best_records(best: pd.DataFrame, infos: Mapping[str, expressions.ExpressionInfo]
                 ) -> list[dict[str, Any]]:
    """The ``best_expressions`` section: the best distinct expressions (``best``:
    :func:`best_per_env`) with their forms, components and origin and, scored against the
    unshaped baseline, ``baseline`` (no shaping's score on the tree's own seeds) and ``gain``
    (the tree's paired gain over it; :func:`symreward.baselines.paired_baseline`)."""
    from symreward.baselines import paired_baseline

    if not len(best):
        return []
    out = records(expressions.with_forms(best, infos=infos))
    for r in out:
        info = paired_baseline({k: r.get(k) for k in ("absolute", "relative", "relative_se",
                                                      "seeds")})
        if info is not None:
            r["baseline"], r["gain"] = info["baseline"], info["gain"]
    return out
