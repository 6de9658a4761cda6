"""Clusters of expressions, by behaviour (outputs on probe states) and by structure (tree edit
distance), each reported with its size, best member and a representative expression.

Both use average-linkage agglomerative clustering (scikit-learn) on a precomputed distance matrix.
"""

from __future__ import annotations

from typing import Any, Literal
from collections.abc import Sequence

import numpy as np
import pandas as pd

from .semantics import behaviour_matrix, probe_states, rms_distances


def cluster_labels(distances: np.ndarray, *, n_clusters: int) -> np.ndarray:
    """Average-linkage clusters of a (k, k) distance matrix. Returns (k,) int labels.

    ``n_clusters`` is capped at k; k <= 1 gives one cluster.
    """
    from sklearn.cluster import AgglomerativeClustering

    k = distances.shape[0]
    if k <= 1:
        return np.zeros(k, dtype=np.int64)
    model = AgglomerativeClustering(
        n_clusters=max(1, min(n_clusters, k)), metric="precomputed", linkage="average"
    )
    return model.fit_predict(distances).astype(np.int64)


def _zss_tree(tree: Any) -> Any:
    """A zss.Node tree from a DEAP PrimitiveTree (prefix list of nodes with arities)."""
    import zss

    def build(i: int) -> tuple[Any, int]:
        node = tree[i]
        label = node.name if node.arity > 0 else node.format()
        z, j = zss.Node(label), i + 1
        for _ in range(node.arity):
            child, j = build(j)
            z.addkid(child)
        return z, j

    return build(0)[0]


def tree_edit_distances(prefixes: Sequence[str], *, env: str | None = None) -> np.ndarray:
    """Pairwise Zhang-Shasha tree edit distance (unit costs; zss), shape (k, k), of stored
    expressions of environment ``env`` (a spec name; None: CartPole).

    O(k^2) tree comparisons in pure Python: keep k to a few hundred at most.
    """
    import zss

    from .expressions import parse_stored

    trees = [_zss_tree(parse_stored(p, env)) for p in prefixes]
    k = len(trees)
    out = np.zeros((k, k))
    for i in range(k):
        for j in range(i + 1, k):
            out[i, j] = out[j, i] = zss.simple_distance(trees[i], trees[j])
    return out


def summarize_clusters(
    labels: np.ndarray, distances: np.ndarray, fitness: np.ndarray
) -> list[dict[str, int]]:
    """Per cluster: size, best member (highest fitness) and medoid (least total distance).

    Args:
        labels: (k,) cluster labels; distances: (k, k); fitness: (k,).
    Returns:
        Clusters ordered by their best member's fitness, best first; each a dict with ``size``,
        ``best`` and ``medoid`` (row indices into the inputs) and ``members`` (list of indices).
    """
    out = []
    for label in np.unique(labels):
        idx = np.nonzero(labels == label)[0]
        best = int(idx[np.argmax(fitness[idx])])
        medoid = int(idx[np.argmin(distances[np.ix_(idx, idx)].sum(axis=1))])
        out.append({"size": int(idx.size), "best": best, "medoid": medoid,
                    "members": [int(i) for i in idx]})
    out.sort(key=lambda c: -float(fitness[c["best"]]))
    return out


def cluster_expressions(
    candidates: pd.DataFrame, *, by: Literal["behaviour", "structure"], n_clusters: int = 5,
    states: np.ndarray | None = None, env: str | None = None,
) -> list[dict[str, Any]]:
    """Cluster distinct expressions (rows of :func:`analysis.expressions.best_distinct`), all
    of environment ``env`` (a spec name; None: CartPole): read with its variables and probed
    in its box.

    Returns:
        One dict per cluster, best first: cluster (1-based), size, best_eval_id, best_expr,
        best_fitness, representative_expr (the medoid), mean_fitness, and
        mean_within_distance (mean pairwise distance inside the cluster; RMS output difference
        for behaviour, edit operations for structure).
    """
    if candidates.empty:
        return []
    prefixes = [str(e) for e in candidates["expr"]]
    if by == "behaviour":
        outputs = behaviour_matrix(
            prefixes, states=probe_states(env=env) if states is None else states, env=env)
        distances = rms_distances(outputs)
    elif by == "structure":
        distances = tree_edit_distances(prefixes, env=env)
    else:
        raise ValueError(f"by must be 'behaviour' or 'structure', not {by!r}")
    fitness = candidates["fitness"].to_numpy(dtype=float)
    labels = cluster_labels(distances, n_clusters=n_clusters)
    eval_ids = candidates["eval_id"].to_numpy()
    rows = []
    for number, c in enumerate(summarize_clusters(labels, distances, fitness), start=1):
        members = np.array(c["members"])
        inner = distances[np.ix_(members, members)]
        pairs = members.size * (members.size - 1)
        rows.append({
            "cluster": number, "size": c["size"], "best_eval_id": int(eval_ids[c["best"]]),
            "best_expr": prefixes[c["best"]], "best_fitness": float(fitness[c["best"]]),
            "representative_expr": prefixes[c["medoid"]],
            "mean_fitness": float(fitness[members].mean()),
            "mean_within_distance": float(inner.sum() / pairs) if pairs else 0.0,
        })
    return rows
