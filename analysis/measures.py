"""What each training measured: convergence times per metric, final performance, the learning
curve's area, and their summaries per group (the ``training`` section's ``summary`` and
``convergence``; :mod:`analysis.training` adds the comparisons).

Each training compares its environment's measure with its threshold (:mod:`analysis.envs`):
the episode length against 475 for CartPole; the episode return against -110 / -100 for
MountainCar-v0 / Acrobot-v1, where ``final`` is the mean return of the last 100 episodes and
``auc`` the area from the worst return to 0.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from symreward import convergence as conv
from symreward.convergence import SHORT_WINDOW, WINDOW, window_floor, window_metric
from symreward.envs.spec import EnvSpec

from . import controls, curves, stats
from .envs import is_cartpole_only, spec_named
from .grouping import family_of, measure_text, summary, warn_one_run

if TYPE_CHECKING:
    from .load import Store

#: The convergence metrics' names (see symreward.convergence).
TRAILING, SHORT, EVAL = window_metric(WINDOW), window_metric(SHORT_WINDOW), "eval"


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
        spec = spec_of(t)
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


def spec_of(row: pd.Series) -> EnvSpec:
    """The environment spec of one trainings/evaluations row (its ``env_spec`` column, which
    :func:`analysis.load.open_store` adds; CartPole's where the frame has none)."""
    name = row.get("env_spec")
    return spec_named(None if name is None or pd.isna(name) else str(name))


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


def _hits(t: pd.Series, spec: EnvSpec, envs: int, has_eval: bool
          ) -> list[tuple[str, int | None, int]]:
    """(metric, step it reached the threshold or None, the metric's floor) of one training:
    trailing-100 (stored), trailing-10 (from the stored episodes) and, where the training has
    an evaluation curve, eval."""
    ends, stored = t["episode_end_steps"], t["steps_to_threshold"]
    if spec.measure == "length":
        values, floor_of = t["episode_lengths"], (lambda w: window_floor(w, num_envs=envs))
    else:  # a return threshold bounds no length from below: every episode lasts >= 1 step
        values = t["episode_measures"]
        floor_of = (lambda w: window_floor(w, num_envs=envs, threshold=1.0,
                                           max_length=spec.episode_limit))
    hits = [(TRAILING, None if pd.isna(stored) else int(stored), floor_of(WINDOW)),
            (SHORT, conv.steps_to_threshold(ends, values, threshold=spec.threshold,
                                            window=SHORT_WINDOW),
             floor_of(SHORT_WINDOW))]
    points = t["eval"] if has_eval else None
    means = None if points is None else points.means(spec.measure)
    if points is not None and points.steps.size and means is not None:
        hits.append((EVAL, conv.eval_steps_to_threshold(points.steps, means,
                                                        threshold=spec.threshold),
                     int(points.steps[0])))
    return hits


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
        budget = int(t["total_steps"])
        envs = _num_envs(configs.get(int(t["run_id"])), t["episode_end_steps"])
        for metric, hit, floor in _hits(t, spec_of(t), envs, "eval" in tr.columns):
            rows.append({"training_id": int(t["training_id"]), "group": str(t["group_label"]),
                         "seed": int(t["seed"]), "metric": metric, "budget": budget,
                         "reached": hit is not None, "time": float(budget if hit is None else hit),
                         "floor": floor})
    return pd.DataFrame(rows, columns=["training_id", "group", "seed", "metric", "budget",
                                       "reached", "time", "floor"])


def complete_metrics(times: pd.DataFrame, n_trainings: Mapping[str, int],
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


def metric_summary(times: pd.DataFrame, warn: Callable[[str], None]) -> list[dict[str, Any]]:
    """Per group and metric: convergence summary, floor and budget."""
    out = []
    for (group, metric), part in times.groupby(["group", "metric"], sort=False):
        converged = stats.convergence_summary(part["time"].to_numpy(), part["reached"].to_numpy())
        floors = [f for f in part["floor"] if f is not None and not pd.isna(f)]
        if not converged["successes"]:
            warn(f"training: group {group!r} never reached the threshold under metric "
                 f"{metric!r}: its convergence figures and speedups are n/a")
        out.append({"group": group, "family": family_of(group), "metric": metric,
                    "floor": int(min(floors)) if floors else None,
                    "budget": int(part["budget"].max()), **converged})
    return out


def shaping_modes(store: Store, run_ids: pd.Series) -> str:
    """The shaping modes (additive, potential) the given runs' stored configs name."""
    if "config" not in store.runs.columns:
        return "additive"
    configs = dict(zip(store.runs["run_id"].astype(int), store.runs["config"]))
    return ",".join(sorted({controls.shaping_mode_of(configs.get(int(r)) or {})
                            for r in set(run_ids)}))


def group_summaries(
    store: Store, m: pd.DataFrame, env_of: Mapping[str, str], *, with_stats: bool,
    n_resamples: int, seed: int, warn: Callable[[str], None],
) -> list[dict[str, Any]]:
    """The training summary: per group (``m``: :func:`training_measures`), its algorithms,
    environments (and, beyond CartPole, measure), shaping modes, budget, convergence under the
    trailing-100 metric, and the final performance and AUC (``final_*``, ``auc_*``: median,
    mean, max, IQM and, ``with_stats``, the IQM's bootstrap CI)."""
    tr = store.trainings
    with_measure = not is_cartpole_only(env_of.values())
    out = []
    for label in dict.fromkeys(m["group"]):
        part = m[m["group"] == label]
        rows = tr[tr["group_label"] == label]
        warn_one_run("training", label, len(part), warn)
        entry: dict[str, Any] = {
            "group": label, "family": family_of(label), "metric": TRAILING,
            "algo": ",".join(sorted(set(map(str, rows["algo"])))),
            "env": ",".join(sorted(set(map(str, rows["env"])))),
            **({"measure": measure_text(env_of[label])} if with_measure else {}),
            "shaping_mode": shaping_modes(store, rows["run_id"]),
            "budget": int(part["budget"].max()),
            **stats.convergence_summary(part["time"].to_numpy(), part["reached"].to_numpy()),
        }
        for measure in ("final", "auc"):
            s = summary(part[measure].to_numpy(dtype=float), with_ci=with_stats,
                        n_resamples=n_resamples, seed=seed)
            entry.update({f"{measure}_{k}": v for k, v in s.items() if k != "n"})
        out.append(entry)
    return out
