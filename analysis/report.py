"""Assemble everything the analysis knows about a store into one JSON-able dict.

Every table the commands print or export is built from this dict (:func:`tables`), so ``--json``
holds every number a table shows. Sections:

- ``store``: path, schema version, counts, runs still being written;
- ``runs`` and ``groups``: one record per run / group label;
- ``best_expressions``: the best distinct expressions with forms, components and origin (and,
  scored against the unshaped baseline, ``baseline`` and ``gain``);
- ``baseline``: per search run scored against the unshaped baseline (``fitness.relative``),
  its best tree's score, the baseline's on the same seeds and the gain (``runs``); where the
  no-shaping tree (0 and its equivalents) was evaluated, its rank (``no_shaping``); and
  ``note``, where runs have no baseline on the same seeds, saying so and how to get one
  (:mod:`analysis.baselines`);
- ``pareto``: per run, the size / fitness Pareto front (for each size, the best fitness of any
  tree at most that large, where it improves on every smaller size; :mod:`analysis.pareto`);
- ``clusters``: ``behaviour`` and ``structure``, each a list of clusters;
- ``diversity``: one record per (run, generation); ``diversity_by_group``: the mean over the
  runs of each group per generation;
- ``evolution``: best-of-run fitness per group, a summary per group, comparisons per family;
- ``validity``: experiment V's Spearman correlations between fitness settings and final
  results, per candidate points and the unshaped reference (:mod:`analysis.validity`);
- ``training``: convergence, final performance and learning-curve area per group
  (``summary``: under the trailing-100 metric), ``convergence``: per group and convergence
  metric (trailing-100, trailing-10, eval; :mod:`symreward.convergence`) with the metric's
  floor, comparisons per family, and ``convergence_comparisons``: per family, metric and pair,
  the log-rank test and speedups with the largest speedup the metric can show (CIs from a
  bootstrap paired by seed where the test is paired, ``speedup_bootstrap``; ends capped at that
  largest value, ``*_ci_capped``), a TOST of equivalence within +-10% (``tost_*``), the
  verdict (faster / slower / equivalent within 10% / inconclusive) and the smallest speedup
  the comparison could detect (``mde_*``), with ``convergence_power`` listing the latter per
  table section;
- ``warnings``: sections that could not be computed, and why.

Groups come from ``runs.group_label``. A *family* is the set of groups whose labels agree up to
the last ``/`` or ``-`` (``A1-0``, ``A1-1`` -> ``A1``; ``C/HighGravity/none``,
``C/HighGravity/shaped`` -> ``C/HighGravity``); groups are compared within a family, and a
group alone in its family is also compared with the groups trained on exactly its seeds,
whatever their labels (a family ``same seeds: none, abs_theta, mine``; a group compared with
nothing gets a warning saying why, :func:`analysis.comparisons.seed_families`). Each
comparison says which test it used and why (``test``, ``test_reason``: paired by seed where
the groups share their seeds, :mod:`analysis.comparisons`), and Holm's correction runs over
the ``holm_family`` option's families of one measure (default: per experiment), each adjusted
p with its family (``holm_family``, ``holm_family_size``). Groups whose labels end in a bare
index are also named by the settings in which their configs differ (``setting``,
``a_setting``, ...; :mod:`analysis.settings`).

Environments (:mod:`analysis.envs`): each run's stored ``env_spec`` (absent: CartPole) decides
the variables its expressions are read with, the box they are probed in, and the measure and
threshold of its trainings (episode length against 475 for CartPole; the episode return
against -110 / -100 for MountainCar-v0 / Acrobot-v1, where ``final`` is the mean return of the
last 100 episodes and ``auc`` the area from the worst return to 0). A store holding several
environments is analysed per environment: the best expressions and clusters are listed per
environment (``env`` column), a family whose groups train different environments is split
into one family per environment (``<family> [<env>]``), so groups of different environments
are never compared, and a warning says so. Stores of CartPole alone keep their output as it
was (no ``env`` / ``measure`` columns).
"""

from __future__ import annotations

import math
import re
from typing import Any
from collections.abc import Callable, Mapping

import numpy as np
import pandas as pd

from symreward.analysis import baselines, clustering, comparisons, controls, curves, diversity
from symreward.analysis import expressions, pareto, selection, stats, validity
from symreward.analysis.envs import DEFAULT_ENV, is_cartpole_only, spec_named
from symreward.analysis.errors import AnalysisError
from symreward.analysis.load import Store
from symreward.analysis.settings import setting_names
from symreward import convergence as conv
from symreward.convergence import SHORT_WINDOW, WINDOW, window_floor, window_metric
from symreward.envs.spec import EnvSpec

#: The convergence metrics' names (see symreward.convergence).
TRAILING, SHORT, EVAL = window_metric(WINDOW), window_metric(SHORT_WINDOW), "eval"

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


def to_jsonable(value: Any) -> Any:
    """Plain JSON types: numpy scalars/arrays unwrapped, NaN and +-inf -> None (numbers stay
    numbers; where inf means "never reached", a ``*_censored`` field or ``bounded`` says so)."""
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray, pd.Series)):
        return [to_jsonable(v) for v in list(value)]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if value is None or isinstance(value, str):
        return value
    if value is pd.NA or value is pd.NaT:
        return None
    return str(value)


def _records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    return [{str(k): v for k, v in row.items()} for row in frame.to_dict(orient="records")]


# --------------------------------------------------------------------------------------- parts
def _runs_section(store: Store) -> list[dict[str, Any]]:
    ev, tr, gen = store.evaluations, store.trainings, store.generations
    out = []
    for _, r in store.runs.iterrows():
        run_id = int(r["run_id"])
        mine = ev[ev["run_id"] == run_id]
        out.append({
            "run_id": run_id, "kind": str(r["kind"]), "group": str(r["group_label"]),
            "algo": str(r["algo"]), "env": str(r["env"]), "seed": int(r["seed"]),
            "status": str(r["status"]), "n_evaluations": int(len(mine)),
            "n_generations": int((gen["run_id"] == run_id).sum()),
            "best_fitness": float(mine["fitness"].max()) if len(mine) else math.nan,
            "n_trainings": int((tr["run_id"] == run_id).sum()),
            # the commit that wrote the run: what every number exported from it comes from
            "git_sha": None if pd.isna(r.get("git_sha")) else str(r.get("git_sha")),
        })
    return out


def _groups_section(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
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


def _clusters_section(
    store: Store, *, n_clusters: int, cluster_max: int
) -> dict[str, list[dict[str, Any]]]:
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


def _describe_all(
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


def _diversity_section(
    store: Store, *, semantic: bool, progress: Callable[[int, int], None] | None
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    table = diversity.generation_table(store.evaluations, store.generations, semantic=semantic,
                                       progress=progress)
    if table.empty:
        return [], []
    measures = [c for c in table.columns if c not in ("run_id", "group_label", "generation")]
    by_group = table.groupby(["group_label", "generation"], sort=True)[measures].mean()
    by_group.insert(0, "n_runs", table.groupby(["group_label", "generation"]).size())
    return _records(table), _records(by_group.reset_index())


def _summary(values: np.ndarray, *, with_ci: bool, n_resamples: int, seed: int) -> dict[str, Any]:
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


def _warn_one_run(section: str, label: str, n: int, warn: Callable[[str], None]) -> None:
    """Warn that a group's summary rests on one run (no CI, no box in the figures)."""
    if n == 1:
        warn(f"{section}: group {label!r} has one run only: no confidence interval and no "
             f"spread (n/a); add seeds to compare it")


def _compare_families(
    samples: Mapping[str, np.ndarray], measure: str, *, alpha: float,
    seeds: Mapping[str, np.ndarray], declared: Callable[[str, str], bool | None],
    reached: Mapping[str, np.ndarray] | None = None, env_of: Mapping[str, str] | None = None,
) -> list[dict[str, Any]]:
    """Every pair of groups within each family (:func:`analysis.stats.compare_all_pairs`,
    paired by seed where they share their seeds), never across environments (``env_of``: group
    -> spec name, :func:`env_families`); the Holm correction is applied later, over the chosen
    families (:func:`analysis.comparisons.apply_holm`)."""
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


def comparison_families(
    labels: list[str], env_of: Mapping[str, str] | None, seeds: Mapping[str, Any],
) -> tuple[dict[str, list[str]], dict[str, set[frozenset[str]]], list[str]]:
    """The families groups are compared in: :func:`env_families` of the labels, plus the
    groups that share exactly their seeds where one of them is alone in its label family
    (:func:`analysis.comparisons.seed_families`: the families, the pairs to skip there, and
    the groups compared with nothing)."""
    return comparisons.seed_families(env_families(labels, env_of), seeds, env_of)


def _evolution_section(
    store: Store, *, with_stats: bool, n_resamples: int, seed: int, alpha: float,
    holm_family: str = comparisons.DEFAULT_HOLM_FAMILY,
    warn: Callable[[str], None] = lambda _msg: None,
) -> dict[str, Any]:
    ev = store.evaluations
    if ev.empty:
        return {"best_of_run": {}, "best_of_run_seeds": {}, "summary": [], "comparisons": []}
    best_of_run: dict[str, np.ndarray] = {}
    seeds: dict[str, np.ndarray] = {}
    seed_of = comparisons.run_seeds(store)
    for label, part in ev.groupby("group_label", sort=False):
        best = part.groupby("run_id")["fitness"].max()
        best_of_run[str(label)] = best.to_numpy(dtype=float)
        seeds[str(label)] = np.array([seed_of[int(r)] for r in best.index], dtype=np.int64)
        _warn_one_run("evolution", str(label), best_of_run[str(label)].size, warn)
    summary = [
        {"group": label, "family": family_of(label),
         **_summary(v, with_ci=with_stats, n_resamples=n_resamples, seed=seed)}
        for label, v in best_of_run.items()
    ]
    env_of = group_envs(ev)
    _warn_mixed_envs(env_of, "evolution", warn)
    rows = (_compare_families(best_of_run, "best_of_run_fitness", alpha=alpha, seeds=seeds,
                              declared=comparisons.declared_pairing(store), env_of=env_of)
            if with_stats else [])
    if with_stats and len(best_of_run) > 1:
        note = comparisons.unmatched_note(
            "evolution", comparison_families(list(best_of_run), env_of, seeds)[2], seeds)
        if note:
            warn(note)
    comparisons.apply_holm(rows, scope=holm_family, alpha=alpha, measure="measure")
    note = comparisons.paired_note(rows, "evolution")
    if note:
        warn(note)
    return {"best_of_run": {k: list(v) for k, v in best_of_run.items()},
            "best_of_run_seeds": {k: list(v) for k, v in seeds.items()}, "summary": summary,
            "comparisons": rows}


def training_measures(
    trainings: pd.DataFrame, *, window: int = 100, points: int = 200
) -> pd.DataFrame:
    """Per training: group, times/reached for convergence, final performance, normalised AUC.

    ``time`` is steps_to_threshold, or total_steps (the budget) where it was never reached.
    ``auc`` is the mean over an even grid of the trailing ``window``-episode mean length, as a
    fraction of 500 (:func:`analysis.curves.normalized_auc`). Where the training's environment
    measures the return (``env_spec`` column, :mod:`analysis.envs`), ``final`` is the mean
    return of the last ``window`` episodes and ``auc`` the trailing mean return's area as a
    fraction of the range from the worst return (-episode limit) to 0.
    """
    rows = []
    for _, t in trainings.iterrows():
        spec = _spec_of(t)
        reached = t["steps_to_threshold"] is not None and not pd.isna(t["steps_to_threshold"])
        grid = curves.step_grid(int(t["total_steps"]), points=points)
        if spec.measure == "length":
            curve = curves.trailing_mean_curve(t["episode_end_steps"], t["episode_lengths"],
                                               grid=grid, window=window)
            final, auc = float(t["final_mean_length"]), curves.normalized_auc(curve)
        else:  # returns: the last ``window`` episodes' mean, the area from the worst return to 0
            values = np.asarray(t["episode_measures"], dtype=float)
            curve = curves.trailing_mean_curve(t["episode_end_steps"], values, grid=grid,
                                               window=window)
            final = float(values[-window:].mean()) if values.size else float(spec.worst_return)
            auc = curves.normalized_auc(curve, max_value=0.0, min_value=spec.worst_return)
        rows.append({
            "training_id": int(t["training_id"]), "group": str(t["group_label"]),
            "seed": int(t["seed"]), "budget": int(t["total_steps"]), "reached": bool(reached),
            "time": float(t["steps_to_threshold"]) if reached else float(t["total_steps"]),
            "final": final, "auc": auc,
        })
    return pd.DataFrame(rows, columns=["training_id", "group", "seed", "budget", "reached",
                                       "time", "final", "auc"])


def _spec_of(row: pd.Series) -> EnvSpec:
    """The environment spec of one trainings/evaluations row (its ``env_spec`` column, which
    :func:`analysis.load.open_store` adds; CartPole's where the frame has none)."""
    name = row.get("env_spec")
    return spec_named(None if name is None or pd.isna(name) else str(name))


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


def _measure_text(env: str) -> str:
    """``"return >= -110"``: the unshaped measure and success threshold of a spec name
    (``"mixed"`` for a group of several environments)."""
    if "+" in env:
        return "mixed"
    spec = spec_named(env)
    return f"{spec.measure} >= {spec.threshold:g}"


def _warn_mixed_envs(env_of: Mapping[str, str], section: str,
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


def _num_envs(config: Any, end_steps: np.ndarray) -> int:
    """Envs per agent of a training, which its metrics' floors depend on: from its run's stored
    config (``symreward train``: ``config.num_envs``; experiments: ``rl.num_envs``), else the
    gcd of its episode end steps (each is a multiple of it)."""
    if isinstance(config, Mapping):
        for key in ("config", "rl"):
            sub = config.get(key)
            envs = sub.get("num_envs") if isinstance(sub, Mapping) else None
            if type(envs) is int and envs >= 1:
                return envs
    steps = np.asarray(end_steps, dtype=np.int64)
    return max(1, int(np.gcd.reduce(steps))) if steps.size else 1


def convergence_times(store: Store) -> pd.DataFrame:
    """Per training and convergence metric (:data:`symreward.convergence.METRICS`): ``time``
    (steps to threshold, or the budget where never reached), ``reached`` and ``floor`` (the
    smallest step the metric can register for this training). ``trailing-100`` is the stored
    ``steps_to_threshold``, ``trailing-10`` is computed from the stored episodes, ``eval`` from
    the stored evaluation curve (trainings without one have no ``eval`` row). Each training
    compares its environment's measure with its threshold (:mod:`analysis.envs`)."""
    tr = store.trainings
    configs = (dict(zip(store.runs["run_id"].astype(int), store.runs["config"]))
               if "config" in store.runs.columns else {})
    rows = []
    for _, t in tr.iterrows():
        spec = _spec_of(t)
        ends, lengths = t["episode_end_steps"], t["episode_lengths"]
        budget = int(t["total_steps"])
        envs = _num_envs(configs.get(int(t["run_id"])), ends)
        stored = t["steps_to_threshold"]
        if spec.measure == "length":
            values, floor_of = lengths, (lambda w: window_floor(w, num_envs=envs))
        else:  # a return threshold bounds no length from below: every episode lasts >= 1 step
            values = t["episode_measures"]
            floor_of = (lambda w: window_floor(w, num_envs=envs, threshold=1.0,
                                               max_length=spec.episode_limit))
        hits = [(TRAILING, None if pd.isna(stored) else int(stored), floor_of(WINDOW)),
                (SHORT, conv.steps_to_threshold(ends, values, threshold=spec.threshold,
                                                window=SHORT_WINDOW),
                 floor_of(SHORT_WINDOW))]
        points = t["eval"] if "eval" in tr.columns else None
        means = None if points is None else points.means(spec.measure)
        if points is not None and points.steps.size and means is not None:
            hits.append((EVAL, conv.eval_steps_to_threshold(points.steps, means,
                                                            threshold=spec.threshold),
                         int(points.steps[0])))
        for metric, hit, floor in hits:
            rows.append({"training_id": int(t["training_id"]), "group": str(t["group_label"]),
                         "seed": int(t["seed"]), "metric": metric, "budget": budget,
                         "reached": hit is not None, "time": float(budget if hit is None else hit),
                         "floor": floor})
    return pd.DataFrame(rows, columns=["training_id", "group", "seed", "metric", "budget",
                                       "reached", "time", "floor"])


def _complete_metrics(times: pd.DataFrame, n_trainings: Mapping[str, int],
                      warn: Callable[[str], None]) -> pd.DataFrame:
    """Only the (group, metric) pairs that every training of the group has: a group whose older
    trainings have no evaluation curve gets no ``eval`` figures (never a mix), with a warning."""
    keep = []
    for (group, metric), part in times.groupby(["group", "metric"], sort=False):
        if len(part) == n_trainings[group]:
            keep.append(part)
        else:
            warn(f"training: group {group!r}: {n_trainings[group] - len(part)} of "
                 f"{n_trainings[group]} trainings have no {metric!r} data (stored before it was "
                 f"recorded); its {metric!r} metric is left out")
    return pd.concat(keep) if keep else times.iloc[:0]


def _metric_summary(times: pd.DataFrame, warn: Callable[[str], None]) -> list[dict[str, Any]]:
    """Per group and metric: convergence summary, floor and budget."""
    out = []
    for (group, metric), part in times.groupby(["group", "metric"], sort=False):
        summary = stats.convergence_summary(part["time"].to_numpy(), part["reached"].to_numpy())
        floors = [f for f in part["floor"] if f is not None and not pd.isna(f)]
        if not summary["successes"]:
            warn(f"training: group {group!r} never reached the threshold under metric "
                 f"{metric!r}: its convergence figures and speedups are n/a")
        out.append({"group": group, "family": family_of(group), "metric": metric,
                    "floor": int(min(floors)) if floors else None,
                    "budget": int(part["budget"].max()), **summary})
    return out


def _training_section(
    store: Store, *, with_stats: bool, n_resamples: int, seed: int, alpha: float,
    holm_family: str = comparisons.DEFAULT_HOLM_FAMILY,
    warn: Callable[[str], None] = lambda _msg: None,
) -> dict[str, Any]:
    tr = store.trainings
    empty = {"summary": [], "convergence": [], "comparisons": [], "convergence_comparisons": [],
             "metrics": dict(conv.METRICS), "reward_scale": [], "convergence_power": []}
    if tr.empty:
        return empty
    m = training_measures(tr)
    summary = []
    groups = list(dict.fromkeys(m["group"]))
    env_of = group_envs(tr)
    _warn_mixed_envs(env_of, "training", warn)
    with_measure = not is_cartpole_only(env_of.values())
    for label in groups:
        part = m[m["group"] == label]
        rows = tr[tr["group_label"] == label]
        _warn_one_run("training", label, len(part), warn)
        entry: dict[str, Any] = {
            "group": label, "family": family_of(label), "metric": TRAILING,
            "algo": ",".join(sorted(set(map(str, rows["algo"])))),
            "env": ",".join(sorted(set(map(str, rows["env"])))),
            **({"measure": _measure_text(env_of[label])} if with_measure else {}),
            "shaping_mode": _shaping_modes(store, rows["run_id"]),
            "budget": int(part["budget"].max()),
            **stats.convergence_summary(part["time"].to_numpy(), part["reached"].to_numpy()),
        }
        for measure in ("final", "auc"):
            s = _summary(part[measure].to_numpy(dtype=float), with_ci=with_stats,
                         n_resamples=n_resamples, seed=seed)
            entry.update({f"{measure}_{k}": v for k, v in s.items() if k != "n"})
        summary.append(entry)
    times = _complete_metrics(convergence_times(store), m["group"].value_counts().to_dict(), warn)
    per_metric = _metric_summary(times, warn)
    out = {**empty, "summary": summary, "convergence": per_metric,
           "reward_scale": controls.reward_scale_by_metric(
               times, family_of=family_of, is_baseline=is_baseline, alpha=alpha,
               declared=comparisons.declared_pairing(store))}
    if not with_stats:
        return out
    rows = []
    seeds = {g: m.loc[m["group"] == g, "seed"].to_numpy(dtype=np.int64) for g in groups}
    declared = comparisons.declared_pairing(store)
    # "time": steps to threshold with never-reached runs at the budget (a conservative MWU that
    # complements the log-rank test below; paired: the sign test, which needs ``reached``)
    reached = {g: m.loc[m["group"] == g, "reached"].to_numpy(dtype=bool) for g in groups}
    for measure in ("final", "auc", "time"):
        samples = {g: m.loc[m["group"] == g, measure].to_numpy(dtype=float) for g in groups}
        rows += _compare_families(samples, measure, alpha=alpha, seeds=seeds, declared=declared,
                                  reached=reached if measure == "time" else None, env_of=env_of)
    if len(groups) > 1:
        note = comparisons.unmatched_note(
            "training", comparison_families(groups, env_of, seeds)[2], seeds)
        if note:
            warn(note)
    comparisons.apply_holm(rows, scope=holm_family, alpha=alpha, measure="measure")
    floors = {(r["group"], r["metric"]): r["floor"] for r in per_metric}
    out["comparisons"] = rows
    out["convergence_comparisons"] = _convergence_comparisons(
        times, groups, floors, n_resamples=n_resamples, seed=seed, alpha=alpha,
        holm_family=holm_family, declared=declared, warn=warn, env_of=env_of)
    out["convergence_power"] = _power_table(out["convergence_comparisons"])
    for name, section in (("training", rows),
                          ("convergence", out["convergence_comparisons"])):
        note = comparisons.paired_note(section, name, logrank_beside=name == "convergence")
        if note:
            warn(note)
    return out


def _validity_section(store: Store, *, n_resamples: int, seed: int,
                      warn: Callable[[str], None]) -> dict[str, Any]:
    """Experiment V's fitness-validity correlations (:mod:`analysis.validity`); empty where
    the store holds no V final trainings."""
    if not validity.has_validity(store):
        return validity.empty_section()
    return validity.validity_section(store, times=convergence_times(store),
                                     auc=training_measures(store.trainings),
                                     n_resamples=n_resamples, seed=seed, warn=warn)


def _shaping_modes(store: Store, run_ids: pd.Series) -> str:
    """The shaping modes (additive, potential) the given runs' stored configs name."""
    if "config" not in store.runs.columns:
        return "additive"
    configs = dict(zip(store.runs["run_id"].astype(int), store.runs["config"]))
    return ",".join(sorted({controls.shaping_mode_of(configs.get(int(r)) or {})
                            for r in set(run_ids)}))


def _pairs(labels: list[str]) -> list[tuple[str, str]]:
    """(base, new) of every pair of a family's groups: base is the one whose label names an
    unshaped baseline (last part in BASELINE_NAMES), else the first in store order."""
    out = []
    for i, a in enumerate(labels):
        for b in labels[i + 1:]:
            out.append((b, a) if is_baseline(b) and not is_baseline(a) else (a, b))
    return out


def _time_test(tb: pd.DataFrame, tn: pd.DataFrame, declared: bool | None,
               logrank_p: float) -> dict[str, Any]:
    """The test of base (tb) against new (tn) steps to threshold: the log-rank test, or where
    the two share their seeds the paired sign test over the shared seeds (the log-rank test
    stratified by seed pair; :func:`analysis.stats.paired_sign_test` says why). Keys: test,
    test_reason, paired, n_pairs, p and, paired, ``base_first`` / ``new_first``: the pairs in
    which each arm reached the threshold first."""
    pair = stats.pairing(tb["seed"], tn["seed"], declared=declared)
    row: dict[str, Any] = {"test": stats.LOGRANK, "test_reason": pair.reason,
                           "paired": pair.paired, "n_pairs": len(pair.seeds), "p": logrank_p,
                           "base_first": None, "new_first": None}
    if pair.paired:
        def arm(t: pd.DataFrame, column: str) -> np.ndarray:
            return stats.matched(t[column].to_numpy(), t["seed"].to_numpy(), pair.seeds)

        base_first, new_first, p = stats.paired_sign_test(
            arm(tb, "time"), arm(tb, "reached"), arm(tn, "time"), arm(tn, "reached"))
        row.update(test=stats.SIGN, p=p, base_first=base_first, new_first=new_first)
    return row


def _speedup_row(tb: pd.DataFrame, tn: pd.DataFrame, floor: int | None, *, n_resamples: int,
                 seed: int, declared: bool | None = None) -> dict[str, Any]:
    """The test (:func:`_time_test`), log-rank test and speedups of new (tn) over base (tb)
    under one metric, each speedup with the largest value the metric can show (base / new's
    floor) and its text: 'at least X' where it reaches that limit, 'n/a' where the new group
    never reached the threshold."""
    z, p = stats.logrank(tb["time"], tb["reached"], tn["time"], tn["reached"])
    row: dict[str, Any] = {"floor": floor, "logrank_z": z, "logrank_p": p,
                           **_time_test(tb, tn, declared, p)}
    never = not tn["reached"].any()
    base_of = {"median": stats.km_median(tb["time"], tb["reached"]),
               "ert": stats.ert(tb["time"], tb["reached"])}
    sp = stats.speedup(tb["time"], tb["reached"], tn["time"], tn["reached"],
                       n_resamples=n_resamples, seed=seed, base_seeds=tb["seed"].to_numpy(),
                       new_seeds=tn["seed"].to_numpy(), declared=declared)
    row["speedup_bootstrap"] = sp["median"].bootstrap
    budget = float(tb["budget"].max())
    for name, raw in sp.items():
        limit = stats.speedup_limit(base_of[name], floor)
        est = raw.capped(limit)  # no CI end beyond what the metric can show
        row[f"max_speedup_{name}"] = limit
        # a baseline beyond its budget: the metric could show more than budget / floor
        bound = stats.speedup_limit(budget, floor)
        row[f"max_speedup_{name}_text"] = (_num(limit) if limit is not None else
                                           f"> {_num(bound)}" if bound is not None else "--")
        if never:
            row.update({f"speedup_{name}_{k}": None for k in est.as_dict()})
            row[f"speedup_{name}_floor_limited"] = False
            row[f"speedup_{name}"] = "n/a"
            continue
        row.update({f"speedup_{name}_{k}": v for k, v in est.as_dict().items()})
        row[f"speedup_{name}_floor_limited"] = est.at_limit(limit)
        row[f"speedup_{name}"] = est.text(limit=limit)
    row.update(_tost_row(tb, tn, declared))
    return row


def _tost_row(tb: pd.DataFrame, tn: pd.DataFrame, declared: bool | None) -> dict[str, Any]:
    """The TOST of base (tb) and new (tn) steps to threshold within the default margin
    (:func:`analysis.stats.tost_ratio`): paired over the shared seeds where the groups are
    paired as for the test (:func:`_time_test`), else Welch; keys ``tost_*``."""
    pair = stats.pairing(tb["seed"], tn["seed"], declared=declared)
    if pair.paired:
        arms = [stats.matched(t[c].to_numpy(), t["seed"].to_numpy(), pair.seeds)
                for t in (tb, tn) for c in ("time", "reached")]
    else:
        arms = [t[c].to_numpy() for t in (tb, tn) for c in ("time", "reached")]
    res = stats.tost_ratio(*arms, paired=pair.paired)
    return {f"tost_{k}": v for k, v in res.items()}


def _convergence_comparisons(
    times: pd.DataFrame, groups: list[str], floors: Mapping[tuple[str, str], int | None], *,
    n_resamples: int, seed: int, alpha: float, warn: Callable[[str], None],
    holm_family: str = comparisons.DEFAULT_HOLM_FAMILY,
    declared: Callable[[str, str], bool | None] = lambda _a, _b: None,
    env_of: Mapping[str, str] | None = None,
) -> list[dict[str, Any]]:
    """Per family, metric and pair: the test (log-rank, or paired sign test where the groups
    share their seeds), Holm-corrected over the ``holm_family`` families of each metric
    (``p_holm``; the log-rank p on its own, over the same families: ``logrank_p_holm``), and
    speedups of new over base (see :func:`_pairs`, :func:`_speedup_row`)."""
    rows, bases = [], []
    group_seeds = {g: times.loc[times["group"] == g, "seed"].to_numpy(dtype=np.int64)
                   for g in groups} if "seed" in times.columns else {}
    found, skip, _ = comparison_families(groups, env_of, group_seeds)
    for family, labels in found.items():
        for metric in conv.METRICS:
            mine = times[times["metric"] == metric]
            for base, new in _pairs(labels):
                tb, tn = mine[mine["group"] == base], mine[mine["group"] == new]
                if tb.empty or tn.empty or frozenset((base, new)) in skip.get(family, ()):
                    continue
                rows.append({"family": family, "metric": metric, "base": base, "new": new,
                             **_speedup_row(tb, tn, floors.get((new, metric)),
                                            n_resamples=n_resamples, seed=seed,
                                            declared=declared(base, new))})
                bases.append((tb, len(tn)))
    comparisons.apply_holm(rows, scope=holm_family, alpha=alpha, measure="metric")
    comparisons.apply_holm(rows, scope=holm_family, alpha=alpha, measure="metric",
                           p_key="logrank_p", prefix="logrank_")
    comparisons.apply_holm(rows, scope=holm_family, alpha=alpha, measure="metric",
                           p_key="tost_p", prefix="tost_")
    cache: dict[tuple[Any, ...], dict[str, Any]] = {}
    for r, (tb, n_new) in zip(rows, bases, strict=True):
        faster = (r["new_first"] > r["base_first"]) if r["paired"] else r["logrank_z"] < 0
        r["verdict"] = stats.equivalence_verdict(
            different=r["reject"], faster=faster, equivalence_p=r["tost_p_holm"], alpha=alpha,
            margin=r["tost_margin"])
        r.update(_detectable(tb, r, n_new, alpha=alpha, seed=seed, cache=cache))
    return rows


#: The power at which the minimum detectable speedup is stated.
MDE_POWER = 0.8


def _detectable(tb: pd.DataFrame, row: Mapping[str, Any], n_new: int, *, alpha: float,
                seed: int, cache: dict[tuple[Any, ...], dict[str, Any]]) -> dict[str, Any]:
    """The smallest speedup over base (tb) that the row's test detects with 80% power at
    alpha / (its Holm family's size): Bonferroni, Holm's first step, so conservative for the
    later ones. Paired: the paired sign test simulated from the baseline's own runs over the
    row's pairs (:func:`analysis.stats.min_detectable_speedup_sign`); unpaired: the normal
    approximation for log steps with the baseline's SD (censored runs at their budget, which
    understates the spread; :func:`analysis.stats.min_detectable_speedup_normal`). Keys
    ``mde_*``; ``mde_speedup`` None where no speedup up to 1000x is detected."""
    m = int(row.get("holm_family_size") or 1)
    paired = bool(row["paired"])
    n = int(row["n_pairs"]) if paired else len(tb)
    key = (row["base"], row["metric"], paired, n, n_new, m)
    if key not in cache:
        times, reached = tb["time"].to_numpy(dtype=float), tb["reached"].to_numpy(dtype=bool)
        if paired:
            value = stats.min_detectable_speedup_sign(times, reached, n, m, alpha=alpha,
                                                      power=MDE_POWER, seed=seed)
            method = f"simulated {stats.SIGN} ({n} pairs)"
        elif n >= 2 and n_new >= 1:
            value = stats.min_detectable_speedup_normal(
                float(np.std(np.log(times), ddof=1)), n, m, n_other=n_new, alpha=alpha,
                power=MDE_POWER)
            method = f"normal approximation, log steps ({n} vs {n_new} runs)"
        else:
            value, method = None, "n/a: fewer than 2 baseline runs"
        cache[key] = {"mde_speedup": value, "mde_method": method, "mde_power": MDE_POWER,
                      "mde_level": alpha / m, "mde_n": n}
    return dict(cache[key])


def _power_table(rows: list[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One record per (family, metric, baseline, seeds, Holm family) of the convergence
    comparisons: the minimum detectable speedup there (:func:`_detectable`)."""
    out: dict[tuple[Any, ...], dict[str, Any]] = {}
    for r in rows:
        key = (r["family"], r["metric"], r["base"], r["mde_n"], r.get("holm_family"),
               r.get("holm_family_size"), r["mde_method"])
        if key not in out:
            out[key] = {k: r.get(k) for k in (
                "family", "metric", "base", "holm_scope", "holm_family", "holm_family_size",
                "paired", "mde_n", "mde_level", "mde_power", "mde_speedup", "mde_method")}
    return list(out.values())


# ------------------------------------------------------------------------------------- public
def build_report(
    store: Store, *, with_stats: bool = False, n_best: int = 10, n_clusters: int = 5,
    cluster_max: int = 60, simplify: bool = True, timeout_s: float = 2.0,
    semantic: bool = True, n_resamples: int = 2000, seed: int = 0, alpha: float = 0.05,
    holm_family: str = comparisons.DEFAULT_HOLM_FAMILY,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Everything about ``store`` as one JSON-able dict (see the module docstring).

    Args:
        with_stats: bootstrap CIs, tests across groups and speedups (otherwise point summaries).
        n_best: best distinct expressions listed. n_clusters, cluster_max: clusters per method,
            and how many of the best distinct expressions are clustered (tree edit distance is
            quadratic in it). simplify: simplify shown expressions with sympy (else raw forms,
            status "skipped"). timeout_s: sympy time limit per expression. semantic: compute
            semantic diversity (evaluates every distinct tree; NaN when off). n_resamples, seed:
            bootstrap settings. alpha: family-wise error rate for Holm's correction.
            holm_family: which comparisons Holm corrects together, within one measure:
            ``experiment``, ``family``, ``all`` or ``none`` (:mod:`analysis.comparisons`).
            progress: called with (done, total) while the per-generation measures are computed.
    """
    if holm_family not in comparisons.HOLM_FAMILIES:
        raise ValueError(f"holm_family {holm_family!r} is not one of {comparisons.HOLM_FAMILIES}")
    warnings: list[str] = []

    def guarded(name: str, fn: Callable[[], Any], default: Any) -> Any:
        try:
            return fn()
        except AnalysisError as exc:
            warnings.append(f"{name}: {exc}")
            return default

    runs = _runs_section(store)
    best = best_per_env(store.evaluations, n_best)
    clusters = guarded(
        "clusters",
        lambda: _clusters_section(store, n_clusters=n_clusters, cluster_max=cluster_max),
        {"behaviour": [], "structure": []},
    )
    infos = _describe_all(best, clusters, simplify=simplify, timeout_s=timeout_s,
                          env_of=env_of_exprs(store.evaluations))
    for rows in clusters.values():
        for c in rows:
            c["best"] = infos[c["best_expr"]].display
            c["representative"] = infos[c["representative_expr"]].display
            c["best_latex"] = infos[c["best_expr"]].latex
            c["representative_latex"] = infos[c["representative_expr"]].latex
    diversity_rows, diversity_groups = guarded(
        "diversity", lambda: _diversity_section(store, semantic=semantic, progress=progress),
        ([], []))
    report: dict[str, Any] = {
        "store": {
            "path": str(store.path), "app": store.meta.get("app"),
            "schema_version": store.meta.get("schema_version"), "n_runs": len(runs),
            "n_evaluations": int(len(store.evaluations)),
            "n_trainings": int(len(store.trainings)), "running_runs": store.running_runs,
        },
        "runs": runs,
        "groups": _groups_section(runs),
        "best_expressions": (_with_gains(_records(expressions.with_forms(best, infos=infos)))
                             if len(best) else []),
        "baseline": guarded("baseline", lambda: baselines.baseline_section(store),
                            {"runs": [], "no_shaping": [], "trained": False, "note": None}),
        "pareto": guarded("pareto", lambda: pareto.pareto_section(store.evaluations), []),
        "clusters": clusters,
        "diversity": diversity_rows,
        "diversity_by_group": diversity_groups,
        "evolution": _evolution_section(store, with_stats=with_stats, n_resamples=n_resamples,
                                        seed=seed, alpha=alpha, holm_family=holm_family,
                                        warn=warnings.append),
        "training": _training_section(store, with_stats=with_stats, n_resamples=n_resamples,
                                      seed=seed, alpha=alpha, holm_family=holm_family,
                                      warn=warnings.append),
        "validity": guarded("validity", lambda: _validity_section(
            store, n_resamples=n_resamples if with_stats else 0, seed=seed,
            warn=warnings.append), validity.empty_section()),
        "selection": guarded("selection", lambda: selection.selection_section(store),
                             {"picks": [], "by_group": [], "baselines": []}),
        "settings": {"with_stats": with_stats, "n_best": n_best, "n_clusters": n_clusters,
                     "cluster_max": cluster_max, "simplify": simplify, "timeout_s": timeout_s,
                     "semantic": semantic,
                     "n_resamples": n_resamples, "seed": seed, "alpha": alpha,
                     "holm_family": holm_family},
    }
    _name_groups(report, setting_names(store, families([g["group"] for g in report["groups"]])))
    _reward_scale_families(report["training"].get("reward_scale", []), holm_family,
                           warnings.append)
    if store.running_runs:
        warnings.append(f"runs {store.running_runs} were still running: this is a snapshot")
    report["warnings"] = warnings
    return to_jsonable(report)


def _with_gains(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Best-expression records with ``baseline`` (no shaping's score on the tree's own seeds)
    and ``gain`` (the tree's paired gain over it) where it was scored against the baseline
    (:func:`symreward.baselines.paired_baseline`); the records are otherwise unchanged."""
    from symreward.baselines import paired_baseline

    for r in records:
        info = paired_baseline({k: r.get(k) for k in ("absolute", "relative", "relative_se",
                                                      "seeds")})
        if info is not None:
            r["baseline"], r["gain"] = info["baseline"], info["gain"]
    return records


def _name_groups(report: dict[str, Any], names: Mapping[str, str | None]) -> None:
    """Add to every record that names a group the setting that tells it apart (``setting``,
    ``a_setting`` / ``b_setting``, ``base_setting`` / ``new_setting``; None where the label is
    its name), see :func:`analysis.settings.setting_names`."""
    tr, evo = report["training"], report["evolution"]
    for records, keys in (
            (report["groups"], ("group",)), (evo["summary"], ("group",)),
            (tr["summary"], ("group",)), (tr.get("convergence", []), ("group",)),
            (tr.get("reward_scale", []), ("group",)), (evo["comparisons"], ("a", "b")),
            (tr["comparisons"], ("a", "b")), (tr["convergence_comparisons"], ("base", "new")),
            (tr.get("convergence_power", []), ("base",)),
            (report["diversity_by_group"], ("group_label",))):
        for r in records:
            for key in keys:
                named = "setting" if key in ("group", "group_label") else f"{key}_setting"
                r[named] = names.get(r[key])


def _reward_scale_families(rows: list[dict[str, Any]], holm_family: str,
                           warn: Callable[[str], None]) -> None:
    """State the Holm family of the reward-scale controls' p-values and their tests
    (:mod:`analysis.controls` corrects its two tests per arm over each family of groups and
    metric: the paired sign test where the groups share their seeds, else log-rank)."""
    sizes: dict[tuple[str, str], int] = {}
    for r in rows:
        sizes[(r["family"], r["metric"])] = sizes.get((r["family"], r["metric"]), 0) + 2
    for r in rows:
        used = list(dict.fromkeys((r["test_baseline"], r["test_control"])))
        reasons = list(dict.fromkeys((r["test_reason_baseline"], r["test_reason_control"])))
        r.update(holm_scope="family", holm_family=r["family"],
                 holm_family_size=sizes[(r["family"], r["metric"])], test=" / ".join(used),
                 test_reason=(reasons[0] if len(reasons) == 1 else
                              f"vs none: {reasons[0]}; vs constant: {reasons[1]}"),
                 paired=bool(r["paired_baseline"] and r["paired_control"]))
    if rows:
        other = "" if holm_family == "family" else f" (not per --holm-family {holm_family})"
        unpaired = sum(1 for r in rows if not (r["paired_baseline"] and r["paired_control"]))
        note = (f"; {unpaired} of {len(rows)} use the log-rank test, which treats the arms as "
                f"independent" if unpaired else "")
        warn(f"reward-scale controls: their p-values (the paired sign test where the groups "
             f"share their seeds, else log-rank) are Holm-corrected per family of groups and "
             f"metric{other}{note}")


# ------------------------------------------------------------------------------------- tables
def _ci_text(low: Any, high: Any) -> str:
    if low is None or high is None:
        return ""
    return f"[{_num(low)}, {_num(high)}]"


def _ci_cell(row: Mapping[str, Any], prefix: str) -> str:
    """``[low, high]`` of ``<prefix>_ci_low/high``; "n/a" where the CI was asked for but is
    undefined (a group of one run), "" where it was not computed (no --stats)."""
    low, high = row.get(f"{prefix}_ci_low"), row.get(f"{prefix}_ci_high")
    if f"{prefix}_ci_low" in row and (low is None or high is None):
        return "n/a"
    return _ci_text(low, high)


def _num(value: Any) -> str:
    if value is None:
        return "--"
    if isinstance(value, str):
        return value
    return f"{value:.4g}"


def tables(report: Mapping[str, Any]) -> dict[str, pd.DataFrame]:
    """The report's tables, name -> DataFrame (only non-empty ones), every value from ``report``."""
    out: dict[str, pd.DataFrame] = {}

    def add(name: str, records: list[Mapping[str, Any]], columns: list[str],
            rename: Mapping[str, str] | None = None) -> None:
        if records:
            frame = pd.DataFrame([{c: r.get(c) for c in columns} for r in records], columns=columns)
            out[name] = frame.rename(columns=dict(rename or {}))

    add("runs", report["runs"], ["run_id", "kind", "group", "algo", "env", "seed", "status",
                                 "n_evaluations", "n_generations", "best_fitness", "n_trainings"])
    best = report["best_expressions"]
    comp = [c for c in expressions.COMPONENT_ORDER if best and c in best[0]]
    add("best_expressions",
        [{**r, "expression": r.get("simplified") or r.get("infix") or r["expr"],
          "parents": ",".join(map(str, r["parents"]))} for r in best],
        ["rank", *_present(best, "env"), "fitness", *_present(best, "baseline"),
         *_present(best, "gain"), *comp, "size", "depth", "expression",
         "group_label", "run_id", "generation", "operator", "parents"],
        {"group_label": "group", "run_id": "run", "baseline": "no shaping (same seeds)"})
    base = report.get("baseline", {})
    # the unshaped baseline beside each run's best (searches with fitness.relative)
    add("baseline", base.get("runs", []),
        ["run_id", "group", "fitness", "baseline", "gain", "gain_se", "seeds", "verdict",
         "expr"],
        {"run_id": "run", "fitness": "best fitness", "baseline": "no shaping (same seeds)",
         "gain_se": "gain SE", "verdict": "best vs no shaping"})
    # per run, the size / fitness Pareto front: what one more node buys (analysis.pareto)
    front = report.get("pareto", [])
    add("pareto_front", front,
        ["run_id", "group_label", *(["env"] if any(r.get("env") != DEFAULT_ENV for r in front)
                                    else []), "size", "fitness", "expression", "generation"],
        {"run_id": "run", "group_label": "group"})
    # where the no-shaping tree (0 and its equivalents) ranks, where the search evaluated it
    add("no_shaping_rank", base.get("no_shaping", []),
        [*(["env"] if any(r.get("env") != DEFAULT_ENV for r in base.get("no_shaping", []))
           else []), "rank", "of", "fitness", "expr",
         "group_label", "run_id", "generation", "n_evaluations"],
        {"of": "distinct trees", "group_label": "group", "run_id": "run",
         "n_evaluations": "evaluations"})
    for by in ("behaviour", "structure"):
        add(f"clusters_{by}", report["clusters"][by],
            [*_present(report["clusters"][by], "env"), "cluster", "size", "best_fitness", "mean_fitness", "mean_within_distance", "best",
             "representative"])
    add("diversity", report["diversity_by_group"],
        ["group_label", "generation", "n_runs", "pop_size", "unique_trees", "unique_keys",
         "semantic_diversity", "fitness_entropy", "fitness_best", "fitness_mean"],
        {"group_label": "group"})
    add("bloat", report["diversity_by_group"],
        ["group_label", "generation", "size_mean", "size_max", "depth_mean", "depth_max",
         "bloat", "size_fitness_cov", "parsimony_coef"], {"group_label": "group"})
    evo = report["evolution"]
    add("evolution_summary",
        [{**r, "iqm_ci": _ci_cell(r, "iqm")}
         for r in evo["summary"]],
        ["group", *_setting_column(evo["summary"]), "n", "median", "iqm", "iqm_ci", "mean",
         "max"],
        {"iqm_ci": "IQM 95% CI", "n": "runs"})
    add("evolution_comparisons", [_comparison_cells(r) for r in evo["comparisons"]],
        ["family", "a", "b", "test", "n_a", "n_b", "median_a", "median_b", "statistic", "p",
         "p_holm", "holm", "a12", "magnitude"], _COMPARISON_HEADERS)
    tr = report["training"]
    add("training_summary",
        [{**r, "success_ci": _ci_text(r["success_ci_low"], r["success_ci_high"]),
          "final_ci": _ci_cell(r, "final_iqm"), "auc_ci": _ci_cell(r, "auc_iqm"),
          **_censored_texts(r)}
         for r in tr["summary"]],
        ["group", *_setting_column(tr["summary"]), "algo", "env",
         *_present(tr["summary"], "measure"), "n", "successes",
         "success_rate", "success_ci", "km_median", "ert", "final_iqm", "final_ci", "auc_iqm",
         "auc_ci"],
        {"success_ci": f"success 95% CI ({TRAILING})", "final_iqm": "final IQM",
         "final_ci": "final 95% CI", "auc_iqm": "AUC IQM", "auc_ci": "AUC 95% CI",
         "km_median": f"KM median ({TRAILING})", "ert": f"ERT ({TRAILING})",
         "successes": f"successes ({TRAILING})", "success_rate": "success rate"})
    add("convergence",
        [{**r, "success_ci": _ci_text(r["success_ci_low"], r["success_ci_high"]),
          **_censored_texts(r)} for r in tr.get("convergence", [])],
        ["group", "metric", "floor", "budget", "n", "successes", "success_rate", "success_ci",
         "km_median", "ert"],
        {"success_ci": "success 95% CI", "km_median": "KM median", "ert": "ERT",
         "floor": "floor (steps)"})
    add("training_comparisons", [_comparison_cells(r) for r in tr["comparisons"]],
        ["family", "measure", "a", "b", "test", "n_a", "n_b", "median_a", "median_b",
         "statistic", "p", "p_holm", "holm", "a12", "magnitude"], _COMPARISON_HEADERS)
    add("convergence_comparisons",
        [_comparison_cells(r, ("base", "new")) for r in tr["convergence_comparisons"]],
        ["family", "metric", "base", "new", "floor", "test", "p", "p_holm", "holm", "logrank_z",
         "logrank_p", "logrank_p_holm", "speedup_median", "max_speedup_median_text",
         "speedup_ert", "max_speedup_ert_text", "speedup_bootstrap", "tost_p_holm",
         "verdict"],
        {"speedup_median": "speedup (median) [95% CI]", "speedup_ert": "speedup (ERT) [95% CI]",
         "max_speedup_median_text": "max shown (median)", "max_speedup_ert_text": "max shown (ERT)",
         "floor": "floor (steps)", "speedup_bootstrap": "CI bootstrap",
         "tost_p_holm": f"TOST p (Holm, +-{100 * stats.TOST_MARGIN:g}%)", "verdict": "verdict",
         **_COMPARISON_HEADERS})
    # beside the comparisons: the smallest speedup their seeds and Holm family could detect
    add("convergence_power",
        [{**r, "holm": comparisons.holm_text(r),
          "mde_speedup": (r["mde_speedup"] if r.get("mde_speedup") is not None else
                          "none up to 1000x")}
         for r in tr.get("convergence_power", [])],
        ["family", "metric", "base", "holm", "mde_n", "mde_level", "mde_power", "mde_speedup",
         "mde_method"],
        {"holm": "Holm family", "mde_n": "seeds", "mde_level": "alpha / m (Bonferroni)",
         "mde_power": "power", "mde_speedup": "min. detectable speedup",
         "mde_method": "method"})
    # does the fitness rank trees as their final trainings do? see analysis.validity
    add("fitness_validity", report.get("validity", {}).get("table", []),
        ["algo", "setting", "score", "n", *validity.MEASURES],
        {m: f"rho vs {m}" for m in validity.MEASURES} | {"n": "candidates"})
    # the same over the candidates whose final training reached the threshold (per measure)
    add("fitness_validity_viable", report.get("validity", {}).get("viable_table", []),
        ["algo", "setting", "score", *validity.MEASURES],
        {m: f"rho vs {m} (reached)" for m in validity.MEASURES})
    # what the search selected its picks at, against their re-scores on held-out seeds
    add("winners_curse", report.get("selection", {}).get("picks", []),
        ["group", "run_id", "expr", "seeds", "selected", "rescored", "gap", "is_pick"],
        {"run_id": "run", "seeds": "held-out seeds", "selected": "selected at",
         "rescored": "re-scored", "gap": "gap (selected - re-scored)", "is_pick": "run's pick"})
    # does a function beat its own constant (same mean shaping term)? see analysis.controls
    add("reward_scale_controls",
        [{**r, "holm": comparisons.holm_text(r)} for r in tr.get("reward_scale", [])],
        ["family", "metric", "group", "control", "baseline", "km_median_group",
         "km_median_control", "km_median_baseline", "test", "p_holm_baseline",
         "p_holm_control", "logrank_p_holm_baseline", "logrank_p_holm_control", "holm",
         "verdict"],
        {"km_median_group": "KM median", "km_median_control": "KM median (constant)",
         "km_median_baseline": "KM median (none)", "p_holm_baseline": "p vs none (Holm)",
         "p_holm_control": "p vs constant (Holm)",
         "logrank_p_holm_baseline": "log-rank p vs none (Holm)",
         "logrank_p_holm_control": "log-rank p vs constant (Holm)", "verdict": "gain is",
         "holm": "Holm family"})
    return out


#: Headers of the comparison tables' added columns.
_COMPARISON_HEADERS = {"test": "test (why)", "holm": "Holm family"}


def _present(records: list[Mapping[str, Any]], key: str) -> list[str]:
    """``[key]`` where the records carry it (the env columns of stores beyond CartPole)."""
    return [key] if any(key in r for r in records) else []


def _setting_column(records: list[Mapping[str, Any]]) -> list[str]:
    """``["setting"]`` where some group is named by its settings, else nothing."""
    return ["setting"] if any(r.get("setting") for r in records) else []


def _comparison_cells(row: Mapping[str, Any], keys: tuple[str, str] = ("a", "b")
                      ) -> dict[str, Any]:
    """A comparison's table cells: its groups by the setting that tells them apart where one
    does (else their labels), which test and why, and the Holm family with its size."""
    named = {k: row.get(f"{k}_setting") or row[k] for k in keys}
    return {**row, **named, "test": comparisons.describe_test(row),
            "holm": comparisons.holm_text(row)}


def _censored_texts(row: Mapping[str, Any]) -> dict[str, Any]:
    """KM median and ERT for a table: the number, '> budget' where the median lies beyond the
    budget, 'n/a' where no run reached the threshold."""
    out: dict[str, Any] = {}
    for key in ("km_median", "ert"):
        if row.get(key) is not None:
            out[key] = row[key]
        elif not row.get("successes"):
            out[key] = "n/a"
        else:
            out[key] = f"> {_num(row.get('budget'))}"
    return out
