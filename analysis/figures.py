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


def speedups(
    rows: Sequence[Mapping[str, Any]], path: str | Path, *, title: str = "",
) -> Path:
    """Speedups of new over base per convergence metric, each with its 95% CI and the largest
    speedup the metric can show (its floor's limit, a red bar): where the two meet, the metric
    cannot tell a larger speedup apart.

    Args:
        rows: one per (pair, metric): ``label`` (e.g. "evolved / none"), ``metric``,
            ``estimate``, ``low``, ``high`` (None/NaN: unknown), ``limit`` (None: unknown) and
            ``text`` (the table's text, written at the right: "at least 2.1", "n/a", ...).
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(rows) + 1.4))
    y = np.arange(len(rows))[::-1]
    for yi, r in zip(y, rows, strict=True):
        est = _finite(r.get("estimate"))
        if est is not None:
            low, high = _finite(r.get("low")), _finite(r.get("high"))
            err = None if low is None or high is None else [[est - low], [high - est]]
            ax.errorbar(est, yi, xerr=err, fmt="o", color="tab:blue", capsize=3)
        limit = _finite(r.get("limit"))
        if limit is not None:
            ax.plot([limit], [yi], marker="|", markersize=16, color="tab:red")
        ax.annotate(str(r.get("text", "")), (1.01, yi), xycoords=("axes fraction", "data"),
                    va="center", fontsize="small")
    ax.axvline(1.0, color="grey", linestyle="--", linewidth=0.8)
    ax.set_yticks(y, [f"{r['label']} ({r['metric']})" for r in rows], fontsize="small")
    ax.set_ylim(-0.6, len(rows) - 0.4)
    ax.set_xscale("log")
    ax.set_xlabel("speedup: ratio of KM medians of steps to threshold (red |: the largest the "
                  "metric can show)", fontsize="small")
    ax.set_title(title)
    ax.grid(axis="x", alpha=0.3)
    return _save(fig, path)


def validity_scatter(
    panels: Sequence[Mapping[str, Any]], path: str | Path, *, title: str = "",
    xlabel: str = "fitness", ylabel: str = "final KM median steps to threshold",
    reference: float | None = None,
) -> Path:
    """A score (fitness) against a final result, one panel per fitness setting (experiment V).

    Args:
        panels: one per setting: ``title`` (e.g. "final, 25,600 steps: rho = 0.52"), ``x``
            (n,) scores, ``y`` (n,) final KM median steps (the budget where ``censored``),
            ``censored`` (n,) bool: median not reached, drawn hollow at the budget.
        reference: the unshaped reference's KM median (a dashed line), None: none.
    """
    plt = _pyplot()
    cols = min(2, max(1, len(panels)))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 4.0 * rows), squeeze=False)
    for ax, panel in zip(axes.ravel(), panels):
        x = np.asarray(panel["x"], dtype=float)
        y = np.asarray(panel["y"], dtype=float)
        cens = np.asarray(panel["censored"], dtype=bool)
        if (~cens).any():
            ax.scatter(x[~cens], y[~cens], s=18, color="tab:blue", label="median reached")
        if cens.any():
            ax.scatter(x[cens], y[cens], s=24, facecolors="none", edgecolors="tab:red",
                       marker="^", label="not reached (> budget)")
        if reference is not None:
            ax.axhline(reference, color="grey", linestyle="--", linewidth=0.8,
                       label="no shaping")
        if x.size > 1 and np.ptp(x) > 0:
            q1, q3 = np.percentile(x, [25, 75])
            if np.ptp(x) > 50 * max(q3 - q1, 1e-12):  # penalised trees far below the rest
                thresh = max(abs(q1), abs(q3), 1.0)
                ax.set_xscale("symlog", linthresh=thresh)
                # symlog's automatic limits run decades past the data
                ax.set_xlim(x.min() - 0.3 * abs(x.min()) - 0.2 * thresh,
                            x.max() + 0.3 * abs(x.max()) + 0.2 * thresh)
        ax.set_title(str(panel.get("title", "")), fontsize="small")
        ax.set_xlabel(xlabel, fontsize="small")
        ax.set_ylabel(ylabel, fontsize="small")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="x-small")
    for ax in axes.ravel()[len(panels):]:
        ax.set_axis_off()
    fig.suptitle(title, fontsize="medium")
    return _save(fig, path)


def _finite(value: Any) -> float | None:
    return float(value) if value is not None and np.isfinite(float(value)) else None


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
