"""Groups and the families they are compared in, shared by the report's sections.

Groups come from ``runs.group_label``. A *family* is the set of groups whose labels agree up to
the last ``/`` or ``-`` (``A1-0``, ``A1-1`` -> ``A1``; ``C/HighGravity/none``,
``C/HighGravity/shaped`` -> ``C/HighGravity``); groups are compared within a family, never
across environments (a family whose groups train several environments becomes one family per
environment, ``<family> [<env>]``), and a group alone in its family is also compared with the
groups trained on exactly its seeds (:func:`analysis.comparisons.seed_families`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import pandas as pd

from . import comparisons, stats
from .envs import DEFAULT_ENV, spec_named

__all__ = ["BASELINE_NAMES", "family_of", "families", "is_baseline", "group_envs",
           "env_families", "comparison_families", "measure_text", "warn_mixed_envs",
           "warn_one_run", "summary", "compare_families", "groups_section"]

#: Last components of group labels that name an unshaped baseline (the speedup's denominator).
BASELINE_NAMES = ("none", "baseline", "unshaped", "noshaping")


def family_of(label: str) -> str:
    """The family of a group label: the label without its last ``/``- or ``-``-separated part."""
    cut = max(label.rfind("/"), label.rfind("-"))
    return label[:cut] if cut > 0 else label


def families(labels: list[str]) -> dict[str, list[str]]:
    """family -> its group labels, both in first-seen order."""
    out: dict[str, list[str]] = {}
    for label in labels:
        out.setdefault(family_of(label), []).append(label)
    return out


def is_baseline(label: str) -> bool:
    """Whether a group label names an unshaped baseline (last part in BASELINE_NAMES)."""
    last = re.split(r"[/-]", label)[-1].lower()
    return last in BASELINE_NAMES


def group_envs(frame: pd.DataFrame) -> dict[str, str]:
    """group label -> the spec name of its rows (``env_spec``; CartPole without the column),
    ``"+"``-joined where one group holds several environments."""
    if "env_spec" not in frame.columns or frame.empty:
        return {str(g): DEFAULT_ENV for g in dict.fromkeys(frame.get("group_label", []))}
    out: dict[str, list[str]] = {}
    for g, e in zip(frame["group_label"], frame["env_spec"]):
        names = out.setdefault(str(g), [])
        if str(e) not in names:
            names.append(str(e))
    return {g: "+".join(sorted(v)) for g, v in out.items()}


def env_families(labels: list[str], env_of: Mapping[str, str] | None) -> dict[str, list[str]]:
    """:func:`families` of ``labels``, each split by environment so that groups of different
    environments are never compared: a family whose groups train several environments becomes
    one family per environment, named ``<family> [<env>]``."""
    out: dict[str, list[str]] = {}
    for family, members in families(labels).items():
        envs = {(env_of or {}).get(m, DEFAULT_ENV) for m in members}
        if len(envs) <= 1:
            out[family] = members
            continue
        for m in members:
            out.setdefault(f"{family} [{(env_of or {}).get(m, DEFAULT_ENV)}]", []).append(m)
    return out


def comparison_families(
    labels: list[str], env_of: Mapping[str, str] | None, seeds: Mapping[str, Any],
) -> tuple[dict[str, list[str]], dict[str, set[frozenset[str]]], list[str]]:
    """The families groups are compared in: :func:`env_families` of the labels, plus the
    groups that share exactly their seeds where one of them is alone in its label family
    (:func:`analysis.comparisons.seed_families`: the families, the pairs to skip there, and
    the groups compared with nothing)."""
    return comparisons.seed_families(env_families(labels, env_of), seeds, env_of)


def measure_text(env: str) -> str:
    """``"return >= -110"``: the unshaped measure and success threshold of a spec name
    (``"mixed"`` for a group of several environments)."""
    if "+" in env:
        return "mixed"
    spec = spec_named(env)
    return f"{spec.measure} >= {spec.threshold:g}"


def warn_mixed_envs(env_of: Mapping[str, str], section: str,
                    warn: Callable[[str], None]) -> None:
    """One line where the store's groups train several environments (compared per env)."""
    envs = sorted(set(env_of.values()))
    if len(envs) > 1:
        warn(f"{section}: the store holds {len(envs)} environments ({', '.join(envs)}); groups "
             f"are compared only with groups of the same environment")
    for g, e in env_of.items():
        if "+" in e:
            warn(f"{section}: group {g!r} holds runs of several environments ({e}); it is "
                 f"compared with groups of exactly that mix only")


def warn_one_run(section: str, label: str, n: int, warn: Callable[[str], None]) -> None:
    """Warn that a group's summary rests on one run (no CI, no box in the figures)."""
    if n == 1:
        warn(f"{section}: group {label!r} has one run only: no confidence interval and no "
             f"spread (n/a); add seeds to compare it")


def summary(values: np.ndarray, *, with_ci: bool, n_resamples: int, seed: int
            ) -> dict[str, Any]:
    """A group's sample (one value per run, shape ``(n,)``): ``n``, median, mean, max, IQM
    and, ``with_ci``, the IQM's bootstrap CI (None for one value: no interval)."""
    out: dict[str, Any] = {
        "n": int(values.size), "median": float(np.median(values)), "mean": float(np.mean(values)),
        "max": float(np.max(values)), "iqm": stats.iqm(values),
    }
    if with_ci and values.size < 2:  # a bootstrap of one value is that value: no interval
        out["iqm_ci_low"] = out["iqm_ci_high"] = None
    elif with_ci:
        est = stats.iqm_ci(values, n_resamples=n_resamples, seed=seed)
        out["iqm_ci_low"], out["iqm_ci_high"] = est.ci_low, est.ci_high
    return out


def compare_families(
    samples: Mapping[str, np.ndarray], measure: str, *, alpha: float,
    seeds: Mapping[str, np.ndarray], declared: Callable[[str, str], bool | None],
    reached: Mapping[str, np.ndarray] | None = None, env_of: Mapping[str, str] | None = None,
) -> list[dict[str, Any]]:
    """Every pair of groups within each family (:func:`analysis.stats.compare_all_pairs`,
    paired by seed where they share their seeds), never across environments (``env_of``: group
    -> spec name, :func:`env_families`); the Holm correction is applied later, over the chosen
    families (:func:`analysis.comparisons.apply_holm`). ``samples``: group -> one value per
    run, shape ``(n,)``, with its ``seeds`` (same shape)."""
    rows = []
    found, skip, _ = comparison_families(list(samples), env_of, seeds)
    for family, labels in found.items():
        usable = [k for k in labels if len(samples[k])]
        if len(usable) < 2:
            continue
        for row in stats.compare_all_pairs(
                {k: samples[k] for k in usable}, alpha=alpha, seeds=seeds, declared=declared,
                reached=reached):
            if frozenset((row["a"], row["b"])) not in skip.get(family, ()):
                rows.append({"family": family, "measure": measure, **row})
    return rows


def groups_section(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One record per group label of the report's ``runs`` records (first-seen order): its
    family, kinds, runs, evaluations, trainings and best fitness."""
    out: dict[str, dict[str, Any]] = {}
    for r in runs:
        g = out.setdefault(r["group"], {
            "group": r["group"], "family": family_of(r["group"]), "kinds": [], "n_runs": 0,
            "n_evaluations": 0, "n_trainings": 0, "best_fitness": math.nan,
        })
        if r["kind"] not in g["kinds"]:
            g["kinds"].append(r["kind"])
        g["n_runs"] += 1
        g["n_evaluations"] += r["n_evaluations"]
        g["n_trainings"] += r["n_trainings"]
        if not math.isnan(r["best_fitness"]):
            g["best_fitness"] = r["best_fitness"] if math.isnan(g["best_fitness"]) else max(
                g["best_fitness"], r["best_fitness"])
    for g in out.values():
        g["kinds"] = ",".join(g["kinds"])
    return list(out.values())
