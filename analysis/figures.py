"""PNG figures (matplotlib, Agg backend): fitness boxplots, learning curves with CI bands,
diversity and bloat over generations, and a drawn expression tree (networkx, no graphviz).

Every function writes one file and returns its path; none shows a window.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    _pyplot().close(fig)
    return path


def fitness_boxplot(
    samples: Mapping[str, Sequence[float]], path: str | Path, *, title: str = "",
    ylabel: str = "best-of-run fitness",
) -> Path:
    """One box per group (label -> values (n_g,)), the points drawn over it."""
    plt = _pyplot()
    labels = list(samples)
    fig, ax = plt.subplots(figsize=(min(16.0, max(4.0, 0.8 * len(labels) + 2)), 4))
    data = [np.asarray(samples[k], dtype=float) for k in labels]
    ax.boxplot(data, tick_labels=labels, showmeans=True)
    for i, values in enumerate(data, start=1):
        jitter = np.linspace(-0.08, 0.08, values.size) if values.size > 1 else np.zeros(1)
        ax.scatter(i + jitter, values, s=12, alpha=0.6, color="tab:blue", zorder=3)
    _symlog_if_outlying(ax, np.concatenate(data) if data else np.zeros(0))
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def _symlog_if_outlying(ax: Any, values: np.ndarray) -> None:
    """Symmetric-log y axis when outliers (protected operators give fitness like -1e7 beside
    values near 100) span far more than the bulk of the data; linear near the bulk."""
    v = values[np.isfinite(values)]
    if v.size < 2:
        return
    q1, q3 = np.percentile(v, [25, 75])
    bulk = max(q3 - q1, 1e-12)
    if np.ptp(v) > 50 * bulk:
        ax.set_yscale("symlog", linthresh=max(abs(q1), abs(q3), 1.0))


def learning_curves(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], path: str | Path,
    *, title: str = "", ylabel: str = "episode length (unshaped)", threshold: float | None = 475.0,
) -> Path:
    """Mean learning curve per group with its CI band.

    Args:
        curves: label -> (steps (m,), mean (m,), low (m,), high (m,)), already smoothed.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, (steps, mean, low, high) in curves.items():
        line, = ax.plot(steps, mean, label=label)
        ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    if threshold is not None:
        ax.axhline(threshold, color="grey", linestyle="--", linewidth=0.8)
    ax.set_xlabel("env steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    return _save(fig, path)


def over_generations(
    table: pd.DataFrame, columns: Sequence[str], path: str | Path, *, title: str = ""
) -> Path:
    """One panel per column of a :func:`analysis.diversity.generation_table`: the mean over the
    runs of each group against the generation, with the runs' min-max range shaded."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(columns), 1, figsize=(7, 2.2 * len(columns)), sharex=True,
                             squeeze=False)
    for ax, column in zip(axes[:, 0], columns, strict=True):
        for label, part in table.groupby("group_label", sort=True):
            agg = part.groupby("generation")[column].agg(["mean", "min", "max"])
            line, = ax.plot(agg.index, agg["mean"], marker="o", markersize=3, label=str(label))
            if part["run_id"].nunique() > 1:
                ax.fill_between(agg.index, agg["min"], agg["max"], color=line.get_color(),
                                alpha=0.15, linewidth=0)
        _symlog_if_outlying(ax, table[column].to_numpy(dtype=float))
        ax.set_ylabel(column.replace("_", " "), fontsize="small")
        ax.grid(alpha=0.3)
    from matplotlib.ticker import MaxNLocator

    axes[-1, 0].xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("generation")
    if table["group_label"].nunique() > 1:
        axes[0, 0].legend(fontsize="small")
    return _save(fig, path)


def tree_graph(tree: Any) -> Any:
    """A networkx DiGraph of a DEAP PrimitiveTree: node i = the i-th node in prefix order, with a
    ``label`` attribute; edges point from parent to child."""
    import networkx as nx

    g = nx.DiGraph()
    stack: list[list[int]] = []  # [node, children still expected]
    for i, node in enumerate(tree):
        label = node.name if node.arity > 0 else node.format()
        g.add_node(i, label=label)
        if stack:
            g.add_edge(stack[-1][0], i)
            stack[-1][1] -= 1
        stack.append([i, node.arity])
        while stack and stack[-1][1] == 0:
            stack.pop()
    return g


def tree_positions(g: Any) -> dict[int, tuple[float, float]]:
    """Top-down positions for a :func:`tree_graph`: the layers (y) come from
    ``networkx.bfs_layout``; within a layer, x is set so every subtree sits under its parent
    (leaves one unit apart in prefix order, a parent centred over its children)."""
    import networkx as nx

    layered = nx.bfs_layout(g, 0, align="horizontal")
    x: dict[int, float] = {}
    next_leaf = 0.0
    for node in nx.dfs_postorder_nodes(g, 0):
        children = sorted(g.successors(node))
        if children:
            x[node] = sum(x[c] for c in children) / len(children)
        else:
            x[node], next_leaf = next_leaf, next_leaf + 1.0
    return {n: (x[n], -float(layered[n][1])) for n in g.nodes}


def draw_tree(tree: Any, path: str | Path, *, title: str = "") -> Path:
    """Draw a PrimitiveTree top-down (layers from ``networkx.bfs_layout``, root at the top)."""
    import networkx as nx

    plt = _pyplot()
    g = tree_graph(tree)
    pos = tree_positions(g)
    leaves = sum(1 for n in g.nodes if g.out_degree(n) == 0)
    layers = len({y for _, y in pos.values()})
    fig, ax = plt.subplots(figsize=(min(24.0, max(4.0, 0.8 * leaves + 1)),
                                    min(16.0, 0.9 * layers + 1)))
    nx.draw_networkx_edges(g, pos, ax=ax, arrows=False)
    nx.draw_networkx_nodes(g, pos, ax=ax, node_color="white", edgecolors="black", node_size=650)
    nx.draw_networkx_labels(g, pos, labels=nx.get_node_attributes(g, "label"), ax=ax,
                            font_size=7)
    ax.set_title(title, fontsize="small")
    ax.set_axis_off()
    ax.margins(0.08)
    return _save(fig, path)
