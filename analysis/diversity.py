"""Diversity and bloat of each run's population, generation by generation.

Measures (per run and generation, over the population recorded in ``generations.members_json``, or
where a run records no generations, over that generation's evaluations):

- unique_trees: distinct stored prefix strings; unique_keys: distinct canonical keys (semantics);
- semantic_diversity: mean pairwise RMS output distance on the probe states (over all pairs i < j;
  outputs compressed as in :mod:`analysis.semantics`; estimated from a seeded sample of 2000
  members in larger populations);
- fitness_entropy: Shannon entropy (nats) of the fitness histogram (Rosca 1995) over ``bins`` bins
  that are the same for all generations of a run (so they compare) and hold equally many of the
  run's evaluations (quantile edges: the protected operators make fitness outliers of -1e7 next
  to values near 100, which would leave equal-width bins all but one empty);
- size/depth mean and max; size_fitness_cov: population covariance of size and fitness;
  parsimony_coef: Cov(size, fitness) / Var(size) (Poli and McPhee's covariant parsimony);
- bloat: Vanneschi, Castelli and Silva (GECCO 2010), see :func:`vanneschi_bloat`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from .semantics import behaviour_matrix, probe_states, rms_distances


def fitness_entropy(fitness: Sequence[float] | np.ndarray, *, edges: np.ndarray) -> float:
    """Shannon entropy (nats) of the histogram of ``fitness`` (n,) over bin ``edges`` (b + 1,)."""
    from scipy.stats import entropy

    f = np.asarray(fitness, dtype=float)
    f = f[np.isfinite(f)]
    if f.size == 0:
        return math.nan
    counts, _ = np.histogram(np.clip(f, edges[0], edges[-1]), bins=edges)
    return float(entropy(counts)) if counts.sum() else math.nan


def fitness_edges(fitness: Sequence[float] | np.ndarray, *, bins: int = 10) -> np.ndarray:
    """Bin edges at the 0, 1/bins, ..., 1 quantiles of the finite ``fitness`` values, shape
    (<= bins + 1,); repeated quantiles merge (fewer bins). A constant sample gets one bin, so its
    entropy is 0.
    """
    f = np.asarray(fitness, dtype=float)
    f = f[np.isfinite(f)]
    if f.size == 0:
        return np.array([0.0, 1.0])
    edges = np.unique(np.quantile(f, np.linspace(0.0, 1.0, bins + 1)))
    if edges.size < 2:
        return np.array([edges[0] - 0.5, edges[0] + 0.5])
    return edges


def semantic_diversity(
    outputs: np.ndarray, counts: Sequence[int] | np.ndarray | None = None, *,
    max_members: int = 2000, seed: int = 0,
) -> float:
    """Mean pairwise RMS distance over all pairs i < j of a population; 0 when it has < 2 members.

    Args:
        outputs: (k, n) outputs of k expressions on n probe states.
        counts: (k,) how many members share each row (default: one each); pairs of members with
            the same row count with distance 0.
        max_members: larger populations are estimated from a seeded uniform sample of this many
            members (the distance matrix is quadratic in the distinct rows).
    """
    w = np.ones(outputs.shape[0]) if counts is None else np.asarray(counts, dtype=float)
    members = w.sum()
    if members < 2:
        return 0.0
    if members > max_members:
        rng = np.random.default_rng(seed)
        picked = rng.choice(np.repeat(np.arange(w.size), w.astype(np.int64)), max_members,
                            replace=False)
        rows, w = np.unique(picked, return_counts=True)
        outputs, w, members = outputs[rows], w.astype(float), float(max_members)
    d = rms_distances(outputs)
    return float(0.5 * (w @ d @ w) / (members * (members - 1) / 2))


def size_fitness_covariance(size: Sequence[float], fitness: Sequence[float]) -> tuple[float, float]:
    """(Cov(size, fitness), Cov / Var(size)), population moments (ddof=0); NaN slope if Var = 0."""
    s, f = np.asarray(size, dtype=float), np.asarray(fitness, dtype=float)
    cov = float(np.mean((s - s.mean()) * (f - f.mean())))
    var = float(np.var(s))
    return cov, (cov / var if var > 0 else math.nan)


def vanneschi_bloat(
    size_mean: Sequence[float] | np.ndarray, fitness_mean: Sequence[float] | np.ndarray, *,
    maximize: bool = True,
) -> np.ndarray:
    """Bloat per generation (Vanneschi, Castelli and Silva, GECCO 2010).

    bloat(g) = ((s(g) - s(0)) / s(0)) / ((f(g) - f(0)) / |f(0)|) for maximisation, with s the mean
    size and f the mean fitness of generation g; for minimisation the fitness term is
    (f(0) - f(g)) / |f(0)| (the paper's form). Positive: size grew while fitness improved
    (growth per unit of relative improvement); negative: size grew while fitness got worse, or
    shrank while it improved. The magnitude |f(0)| keeps the improvement's sign meaningful for
    negative fitness.

    Args:
        size_mean, fitness_mean: (G,) per-generation means, generation 0 first.
    Returns:
        (G,) float; NaN where undefined (generation 0, no fitness change, s(0) = 0 or f(0) = 0).
    """
    s = np.asarray(size_mean, dtype=float)
    f = np.asarray(fitness_mean, dtype=float)
    out = np.full(s.shape, np.nan)
    if s.size == 0 or s[0] == 0 or f[0] == 0:
        return out
    growth = (s - s[0]) / s[0]
    improvement = (f - f[0]) / abs(f[0])
    if not maximize:
        improvement = -improvement
    ok = improvement != 0
    out[ok] = growth[ok] / improvement[ok]
    out[0] = np.nan
    return out


def _populations(
    evaluations: pd.DataFrame, generations: pd.DataFrame
) -> list[tuple[int, int, pd.DataFrame]]:
    """(run_id, generation, member rows) for every recorded generation, in run/generation order."""
    by_id = evaluations.set_index("eval_id", drop=False)
    out = []
    recorded = set(generations["run_id"].astype(int)) if len(generations) else set()
    for _, g in generations.iterrows():
        members = [m for m in g["members"] if m in by_id.index]
        if members:
            out.append((int(g["run_id"]), int(g["generation"]), by_id.loc[members]))
    rest = evaluations[~evaluations["run_id"].isin(recorded)]
    for (run_id, gen), rows in rest.groupby(["run_id", "generation"], sort=True):
        out.append((int(run_id), int(gen), rows))
    out.sort(key=lambda t: (t[0], t[1]))
    return out


def generation_table(
    evaluations: pd.DataFrame, generations: pd.DataFrame, *, bins: int = 10,
    states: np.ndarray | None = None, semantic: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> pd.DataFrame:
    """One row per (run, generation) with every measure in the module docstring.

    Args:
        evaluations, generations: the store's frames (see :class:`analysis.load.Store`).
        bins: fitness histogram bins per run. states: probe states (default
            :func:`analysis.semantics.probe_states` of each run's environment, the
            evaluations' ``env_spec`` column; CartPole's without it). semantic: compute semantic diversity
            (evaluates every distinct expression of a run on the probe states once, about a
            millisecond each; NaN when off). progress: called with (done, total) populations.
    """
    columns = ["run_id", "group_label", "generation", "pop_size", "unique_trees", "unique_keys",
               "semantic_diversity", "fitness_entropy", "fitness_best", "fitness_mean",
               "size_mean", "size_max", "depth_mean", "depth_max", "size_fitness_cov",
               "parsimony_coef", "bloat"]
    if evaluations.empty:
        return pd.DataFrame(columns=columns)
    pops = _populations(evaluations, generations)
    probes_of: dict[str | None, np.ndarray] = {}  # per environment (the rows' ``env_spec``)
    outputs: dict[str, np.ndarray] = {}  # one run's expressions at a time, to bound memory
    outputs_run = None
    run_edges = {
        int(r): fitness_edges(rows["fitness"], bins=bins)
        for r, rows in evaluations.groupby("run_id")
    }
    records = []
    for done, (run_id, gen, rows) in enumerate(pops, start=1):
        fit = rows["fitness"].to_numpy(dtype=float)
        size = rows["size"].to_numpy(dtype=float)
        depth = rows["depth"].to_numpy(dtype=float)
        cov, slope = size_fitness_covariance(size, fit)
        sem = math.nan
        if semantic:
            distinct = rows["expr"].astype(str).value_counts()
            if outputs_run != run_id:
                outputs, outputs_run = {}, run_id
            new = [e for e in distinct.index if e not in outputs]
            env = str(rows["env_spec"].iloc[0]) if "env_spec" in rows else None
            if env not in probes_of:
                probes_of[env] = probe_states(env=env) if states is None else states
            outputs.update(zip(new, behaviour_matrix(new, states=probes_of[env], env=env),
                               strict=True))
            sem = semantic_diversity(np.stack([outputs[e] for e in distinct.index]),
                                     distinct.to_numpy())
        records.append({
            "run_id": run_id, "group_label": str(rows["group_label"].iloc[0]), "generation": gen,
            "pop_size": int(len(rows)), "unique_trees": int(rows["expr"].nunique()),
            "unique_keys": int(rows["canonical_key"].nunique()), "semantic_diversity": sem,
            "fitness_entropy": fitness_entropy(fit, edges=run_edges[run_id]),
            "fitness_best": float(np.max(fit)), "fitness_mean": float(np.mean(fit)),
            "size_mean": float(size.mean()), "size_max": int(size.max()),
            "depth_mean": float(depth.mean()), "depth_max": int(depth.max()),
            "size_fitness_cov": cov, "parsimony_coef": slope,
        })
        if progress is not None:
            progress(done, len(pops))
    table = pd.DataFrame(records, columns=columns[:-1])
    table["bloat"] = np.nan
    for _, idx in table.groupby("run_id").groups.items():
        part = table.loc[idx].sort_values("generation")
        table.loc[part.index, "bloat"] = vanneschi_bloat(part["size_mean"], part["fitness_mean"])
    return table[columns]
