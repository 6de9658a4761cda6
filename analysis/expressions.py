"""Stored expressions: parsing, simplified form, LaTeX, size and depth; the best distinct ones.

Stored trees are data: they are parsed by ``symreward.expr.parse_expr`` (a whitelist parser), never
evaluated as code. Simplification is ``symreward.expr.simplify_tree`` (sympy, time-boxed, kept only
when it agrees numerically with the tree).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any
from collections.abc import Iterable, Mapping

import numpy as np
import pandas as pd

from .envs import DEFAULT_ENV, spec_named
from .errors import AnalysisError

#: The fitness components every evaluation stores, in report order (others follow, sorted).
COMPONENT_ORDER = ("performance", "domain", "const", "forgetting", "volatility")


@dataclass(frozen=True)
class ExpressionInfo:
    """One expression's forms. ``simplified`` is None when sympy timed out, failed or disagreed
    with the tree; ``status`` says which ("ok", "timeout", "disagrees", "unsupported", "error",
    "invalid" for a stored text that does not parse)."""

    prefix: str
    infix: str | None
    simplified: str | None
    latex: str | None
    size: int | None
    depth: int | None
    agrees: bool
    status: str = "ok"
    error: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def display(self) -> str:
        """The shortest faithful form: simplified when known, else infix, else the raw prefix."""
        return self.simplified or self.infix or self.prefix


def parse_stored(prefix: str, env: str | None = None) -> Any:
    """Parse a stored prefix expression with the variables of environment ``env`` (a spec
    name, :mod:`analysis.envs`; None: CartPole's), with ``action`` if it needs it.

    Raises:
        AnalysisError: the text is not a valid expression of that environment.
    """
    from symreward.expr import ExprError, parse_expr, reading_pset

    which = None if env in (None, DEFAULT_ENV) else spec_named(env)  # the spec, not its name
    try:
        return parse_expr(prefix, reading_pset(env=which))
    except ExprError as first:
        try:
            return parse_expr(prefix, reading_pset(with_action=True, env=which))
        except ExprError:
            raise AnalysisError(f"stored expression {prefix!r} does not parse: {first}") from None


def describe(prefix: str, *, timeout_s: float = 2.0, env: str | None = None) -> ExpressionInfo:
    """Forms of one stored expression of ``env`` (None: CartPole); a malformed one is reported
    in ``error``, not raised."""
    from symreward.expr import simplify_tree, tree_depth, tree_size

    try:
        tree = parse_stored(prefix, env)
    except AnalysisError as exc:
        return ExpressionInfo(prefix=prefix, infix=None, simplified=None, latex=None, size=None,
                              depth=None, agrees=False, status="invalid", error=str(exc))
    try:
        s = simplify_tree(tree, timeout_s=timeout_s)
    except Exception as exc:  # sympy failures must not stop a report; the raw forms remain
        from symreward.expr import to_infix

        return ExpressionInfo(prefix=prefix, infix=to_infix(tree), simplified=None, latex=None,
                              size=tree_size(tree), depth=tree_depth(tree), agrees=False,
                              status="error", error=f"simplification failed: {exc}")
    return ExpressionInfo(
        prefix=prefix, infix=s.infix, simplified=s.simplified if s.agrees else None,
        latex=s.latex, size=int(s.size), depth=int(s.depth), agrees=bool(s.agrees),
        status=str(getattr(s, "status", "ok")),
    )


def describe_many(
    prefixes: Iterable[str], *, timeout_s: float = 2.0, simplify: bool = True,
    env_of: Mapping[str, str] | None = None,
) -> dict[str, ExpressionInfo]:
    """prefix -> its forms, for each distinct prefix (each simplified once, if ``simplify``),
    read with the variables of ``env_of[prefix]`` (default CartPole's). A text's forms do not
    depend on which environment it came from once it parses there."""
    out: dict[str, ExpressionInfo] = {}
    env_of = env_of or {}
    for p in prefixes:
        if p not in out:
            env = env_of.get(p)
            out[p] = (describe(p, timeout_s=timeout_s, env=env) if simplify
                      else unsimplified(p, env=env))
    return out


def component_names(components: Iterable[Mapping[str, Any]]) -> list[str]:
    """Component names present: the standard ones in COMPONENT_ORDER, then the rest sorted."""
    seen: set[str] = set()
    for c in components:
        seen.update(c)
    return [n for n in COMPONENT_ORDER if n in seen] + sorted(seen - set(COMPONENT_ORDER))


def select_evaluations(
    evaluations: pd.DataFrame, *, run: int | None = None, group: str | None = None
) -> pd.DataFrame:
    """The evaluations of one run and/or one group (all when both are None)."""
    sel = evaluations
    if run is not None:
        sel = sel[sel["run_id"] == run]
    if group is not None:
        sel = sel[sel["group_label"] == group]
    return sel


def best_distinct(evaluations: pd.DataFrame, *, n: int | None = 10) -> pd.DataFrame:
    """The ``n`` best distinct expressions (by canonical key), best first.

    For each canonical key the evaluation with the highest fitness represents it (ties: the
    earliest); ``n_evaluations`` counts the key's evaluations and ``first_generation`` is the
    earliest generation it appeared in (within its run of first appearance).

    Returns:
        One row per key: rank, eval_id, run_id, group_label, generation, idx, operator, parents,
        expr, canonical_key, size, depth, fitness, one column per fitness component,
        n_evaluations, first_generation.
    """
    if evaluations.empty:
        return pd.DataFrame(columns=["rank", "eval_id", "run_id", "group_label", "generation",
                                     "idx", "operator", "parents", "expr", "canonical_key",
                                     "size", "depth", "fitness", "n_evaluations",
                                     "first_generation"])
    ev = evaluations.sort_values(["fitness", "eval_id"], ascending=[False, True], kind="stable")
    counts = ev.groupby("canonical_key").size()
    first = evaluations.sort_values("eval_id").groupby("canonical_key")["generation"].first()
    best = ev.drop_duplicates("canonical_key", keep="first")
    if n is not None:
        best = best.head(n)
    names = component_names(best["components"])
    rows = []
    for rank, (_, r) in enumerate(best.iterrows(), start=1):
        row = {
            "rank": rank, "eval_id": int(r["eval_id"]), "run_id": int(r["run_id"]),
            "group_label": str(r["group_label"]), "generation": int(r["generation"]),
            "idx": int(r["idx"]), "operator": str(r["operator"]), "parents": list(r["parents"]),
            "expr": str(r["expr"]), "canonical_key": str(r["canonical_key"]),
            "size": int(r["size"]), "depth": int(r["depth"]), "fitness": float(r["fitness"]),
        }
        for name in names:
            value = r["components"].get(name)
            row[name] = float(value) if isinstance(value, (int, float)) else np.nan
        row["n_evaluations"] = int(counts[r["canonical_key"]])
        row["first_generation"] = int(first[r["canonical_key"]])
        rows.append(row)
    return pd.DataFrame(rows)


def unsimplified(prefix: str, *, env: str | None = None) -> ExpressionInfo:
    """Forms of one stored expression of ``env`` (None: CartPole) without calling sympy
    (status "skipped")."""
    from symreward.expr import to_infix, to_latex, tree_depth, tree_size

    try:
        tree = parse_stored(prefix, env)
    except AnalysisError as exc:
        return ExpressionInfo(prefix=prefix, infix=None, simplified=None, latex=None, size=None,
                              depth=None, agrees=False, status="invalid", error=str(exc))
    return ExpressionInfo(prefix=prefix, infix=to_infix(tree), simplified=None,
                          latex=to_latex(tree), size=tree_size(tree), depth=tree_depth(tree),
                          agrees=False, status="skipped")


def with_forms(
    best: pd.DataFrame, *, timeout_s: float = 2.0, simplify: bool = True,
    infos: Mapping[str, ExpressionInfo] | None = None,
) -> pd.DataFrame:
    """``best`` plus infix, simplified, latex, agrees, status and error columns.

    ``infos`` (prefix -> ExpressionInfo) are used where given; the rest are described here,
    simplified by sympy only when ``simplify``.
    """
    known = dict(infos or {})
    missing = [p for p in (best["expr"] if len(best) else ()) if p not in known]
    known.update(describe_many(missing, timeout_s=timeout_s, simplify=simplify))
    infos = known
    out = best.copy()
    for column in ("infix", "simplified", "latex", "agrees", "status", "error"):
        out[column] = [getattr(infos[e], column) for e in best["expr"]]
    return out
