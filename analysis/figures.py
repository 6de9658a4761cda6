"""PNG figures (matplotlib, Agg backend): fitness boxplots, learning curves with CI bands,
diversity and bloat over generations, and a drawn expression tree (networkx, no graphviz).

Every function writes one file and returns its path; none shows a window.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd


def slug(text: str) -> str:
    """A file-name-safe version of a label (a figure's file names its family or group)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "all"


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


def _box_legend(ax: Any, *, boxed: bool, single: bool) -> None:
    """A legend that says what the box plot's marks are (only the marks drawn)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [
        Patch(facecolor="white", edgecolor="black", label="box: quartiles; whiskers: 1.5 IQR"),
        Line2D([], [], color="tab:orange", label="median"),
        Line2D([], [], marker="^", color="tab:green", linestyle="none", label="mean"),
        Line2D([], [], marker="o", markerfacecolor="none", markeredgecolor="black",
               linestyle="none", label="outlier (beyond the whiskers)"),
        Line2D([], [], marker="o", color="tab:blue", alpha=0.6, markersize=4, linestyle="none",
               label="one value each"),
    ] if boxed else []
    if single:
        handles.append(Line2D([], [], marker="D", color="tab:red", linestyle="none",
                              label="group of one run: no box, no spread"))
    ax.legend(handles=handles, fontsize="x-small", loc="best", framealpha=0.85)


def _draw_boxes(ax: Any, data: Sequence[np.ndarray], positions: Sequence[float]
                ) -> tuple[bool, bool]:
    """Boxes (with means) for the groups with two values or more; a group of one is a red
    diamond alone. Returns whether any group had a box, and whether any had one value."""
    boxed = [(p, v) for p, v in zip(positions, data, strict=True) if v.size >= 2]
    if boxed:
        ax.boxplot([v for _, v in boxed], positions=[p for p, _ in boxed], showmeans=True,
                   widths=0.6, manage_ticks=False)
    single = False
    for p, values in zip(positions, data, strict=True):
        if values.size == 1:
            single = True
            ax.scatter([p], values, marker="D", s=30, color="tab:red", zorder=4)
        elif values.size:
            jitter = np.linspace(-0.08, 0.08, values.size)
            ax.scatter(p + jitter, values, s=12, alpha=0.6, color="tab:blue", zorder=3)
    return bool(boxed), single


def fitness_boxplot(
    samples: Mapping[str, Sequence[float]], path: str | Path, *, title: str = "",
    ylabel: str = "best-of-run fitness", xlabel: str = "group",
) -> Path:
    """One box per group (label -> values (n_g,)), the points drawn over it, each tick labelled
    with its run count; a group of one run gets no box (a red diamond, and the legend says so).
    """
    plt = _pyplot()
    labels = list(samples)
    data = [np.asarray(samples[k], dtype=float) for k in labels]
    fig, ax = plt.subplots(figsize=(min(16.0, max(6.0, 1.3 * len(labels) + 2)), 4.5))
    positions = list(range(1, len(labels) + 1))
    boxed, single = _draw_boxes(ax, data, positions)
    long = len(labels) > 5 or max((len(line) for k in labels for line in k.split("\n")),
                                  default=0) > 14
    ax.set_xticks(positions, [f"{k}\n(n = {v.size})" for k, v in zip(labels, data, strict=True)],
                  rotation=25 if long else 0, ha="right" if long else "center", fontsize="small")
    ax.set_xlim(0.4, len(labels) + 0.6)
    _symlog_if_outlying(ax, np.concatenate(data) if data else np.zeros(0))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    _box_legend(ax, boxed=boxed, single=single)
    return _save(fig, path)


def fitness_by_generation(
    clean: Mapping[int, Sequence[float]], penalised: Mapping[int, Sequence[float]],
    path: str | Path, *, title: str = "",
) -> Path:
    """Population fitness per generation, the trees without a domain penalty (top, linear
    axis) apart from the penalised ones (bottom, symmetric-log axis: penalties reach -1e8 and
    would squash the rest), each panel titled with its tree count.

    Args:
        clean, penalised: generation -> fitness values of that generation's trees.
    """
    from matplotlib.ticker import MaxNLocator

    plt = _pyplot()
    gens = sorted(set(clean) | set(penalised))
    panels = [(clean, "trees without a domain penalty"),
              (penalised, "domain-penalised trees")]
    panels = [(d, name) for d, name in panels if any(len(v) for v in d.values())]
    fig, axes = plt.subplots(len(panels), 1, figsize=(min(16.0, max(7.0, 0.45 * len(gens) + 3)),
                                                      3.6 * len(panels)), sharex=True,
                             squeeze=False)
    for ax, (part, name) in zip(axes[:, 0], panels, strict=True):
        data = [np.asarray(part.get(g, ()), dtype=float) for g in gens]
        n = sum(v.size for v in data)
        boxed, single = _draw_boxes(ax, data, gens)
        if _symlog_if_outlying(ax, np.concatenate(data)):
            name += " (symmetric-log axis)"
        ax.set_ylabel("fitness")
        ax.set_title(f"{title}: {name}, {n} in all" if title else f"{name}, {n} in all",
                     fontsize="medium")
        ax.grid(axis="y", alpha=0.3)
        _box_legend(ax, boxed=boxed, single=single)
    axes[-1, 0].xaxis.set_major_locator(MaxNLocator(integer=True, nbins=15))
    axes[-1, 0].set_xlim(min(gens) - 0.6, max(gens) + 0.6)
    axes[-1, 0].set_xlabel("generation")
    return _save(fig, path)


def _symlog_if_outlying(ax: Any, values: np.ndarray) -> bool:
    """Symmetric-log y axis when outliers (protected operators give fitness like -1e7 beside
    values near 100) span far more than the bulk of the data; linear near the bulk. Returns
    whether it did."""
    v = values[np.isfinite(values)]
    if v.size < 2:
        return False
    q1, q3 = np.percentile(v, [25, 75])
    bulk = max(q3 - q1, 1e-12)
    if np.ptp(v) > 50 * bulk:
        ax.set_yscale("symlog", linthresh=max(abs(q1), abs(q3), 1.0))
        _enough_ticks(ax)
        return True
    return False


def _enough_ticks(ax: Any, least: int = 3) -> None:
    """Where a symmetric-log y axis labels fewer than ``least`` ticks in view (its decades fall
    outside a range of about one decade: a single label), tick it at round values instead
    (1 to 9 times a power of ten, and 0), labelled in full."""
    from matplotlib.ticker import FixedLocator, FuncFormatter

    low, high = ax.get_ylim()
    if sum(1 for t in ax.get_yticks() if low <= t <= high) >= least:
        return
    ticks = _round_ticks(low, high)
    if len(ticks) < 2:
        return
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _pos: _tick_text(value)))
    ax.set_ylim(low, high)


def _round_ticks(low: float, high: float, most: int = 6) -> list[float]:
    """Values 1 .. 9 x 10**k (either sign) and 0 within [low, high], thinned evenly to at
    most ``most`` (the ends kept)."""
    out: set[float] = {0.0} if low <= 0.0 <= high else set()
    for sign in (-1.0, 1.0):
        a, b = ((max(0.0, -high), -low) if sign < 0 else (max(0.0, low), high))
        if b <= 0:
            continue
        start = max(a, b / 100.0)  # round values within two decades of the end
        for k in range(int(np.floor(np.log10(start))), int(np.ceil(np.log10(b))) + 1):
            for m in range(1, 10):
                if a <= m * 10.0 ** k <= b:
                    out.add(sign * m * 10.0 ** k)
    ticks = sorted(out)
    if len(ticks) > most:
        keep = np.unique(np.round(np.linspace(0, len(ticks) - 1, most)).astype(int))
        ticks = [ticks[i] for i in keep]
    return ticks


def _tick_text(value: float) -> str:
    """A tick label: ``0``, ``-9000``, ``-2x10^4`` (mathtext) beyond four digits."""
    if value == 0:
        return "0"
    if abs(value) < 1e4:
        return f"${value:g}$"  # mathtext: the same minus sign as the powers of ten
    exponent = int(np.floor(np.log10(abs(value)) + 1e-9))
    mantissa = value / 10.0 ** exponent
    head = {1.0: "", -1.0: "-"}.get(round(mantissa, 6), f"{mantissa:.2g}\\times")
    return f"${head}10^{{{exponent}}}$"


def learning_curves(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], path: str | Path,
    *, title: str = "", ylabel: str = "episode length (unshaped)", threshold: float | None = 475.0,
    band: str = "95% bootstrap CI over the runs", note: str = "",
    counts: Mapping[str, int] | None = None,
) -> Path:
    """Mean learning curve per group with its CI band; the legend names the groups (with their
    run counts), the band and the threshold line; ``note`` (how the curves were smoothed) is
    written under the axis.

    Args:
        curves: label -> (steps (m,), mean (m,), low (m,), high (m,)), already smoothed.
    """
    from matplotlib.patches import Patch

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for label, (steps, mean, low, high) in curves.items():
        n = (counts or {}).get(label)
        shown = label if n is None else f"{label} (n = {n}{': one run, no band' if n == 1 else ''})"
        line, = ax.plot(steps, mean, label=shown)
        ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    handles, _ = ax.get_legend_handles_labels()
    handles.append(Patch(facecolor="grey", alpha=0.3, label=f"band: {band}"))
    if threshold is not None:
        handles.append(ax.axhline(threshold, color="grey", linestyle="--", linewidth=0.8,
                                  label=f"threshold ({threshold:g})"))
    ax.set_xlabel("env steps" + (f"\n{note}" if note else ""), fontsize="small")
    ax.set_ylabel(ylabel, fontsize="small")
    ax.set_title(title, fontsize="medium")
    ax.grid(alpha=0.3)
    ax.legend(handles=handles, fontsize="x-small", loc="lower right")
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
    _speedup_legend(ax)
    ax.set_yticks(y, [f"{r['label']} ({r['metric']})" for r in rows], fontsize="small")
    ax.set_ylim(-0.6, len(rows) - 0.4)
    ax.set_xscale("log")
    ax.set_xlabel("speedup: ratio of KM medians of steps to threshold (red |: the largest the "
                  "metric can show)", fontsize="small")
    ax.set_title(title)
    ax.grid(axis="x", alpha=0.3)
    return _save(fig, path)


def _speedup_legend(ax: Any) -> None:
    """What the speedup chart's marks are."""
    from matplotlib.lines import Line2D

    ax.legend(handles=[
        Line2D([], [], marker="o", color="tab:blue", label="ratio of KM medians, 95% bootstrap CI"),
        Line2D([], [], marker="|", markersize=12, color="tab:red", linestyle="none",
               label="largest speedup the metric can show (its floor)"),
        Line2D([], [], color="grey", linestyle="--", linewidth=0.8, label="1: no speedup"),
    ], fontsize="x-small", loc="best", framealpha=0.85)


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
                ax.set_xticks(_symlog_ticks(*ax.get_xlim(), thresh))
        ax.set_title(str(panel.get("title", "")), fontsize="small")
        ax.set_xlabel(xlabel, fontsize="small")
        ax.set_ylabel(ylabel, fontsize="small")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="x-small")
    for ax in axes.ravel()[len(panels):]:
        ax.set_axis_off()
    fig.suptitle(title, fontsize="medium")
    return _save(fig, path)


def _symlog_ticks(low: float, high: float, thresh: float, most: int = 7) -> list[float]:
    """Ticks for a symmetric-log axis over [low, high]: 0 and whole decades beyond 10 x the
    linear range (closer decades overprint 0), every k-th decade so at most ``most`` remain."""
    first = int(np.ceil(np.log10(10 * thresh)))
    sides = []
    for sign, end in ((-1.0, -low), (1.0, high)):
        last = int(np.floor(np.log10(end))) if end >= 10 ** first else first - 1
        sides.append([sign * 10.0 ** k for k in range(first, last + 1)])
    step = max(1, -(-(len(sides[0]) + len(sides[1])) // max(1, most - 1)))
    return sorted(sides[0][::-1][::step] + [0.0] + sides[1][::step])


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
        values = table[column].to_numpy(dtype=float)
        if not np.isfinite(values).any():  # e.g. semantic diversity under --no-semantic
            ax.text(0.5, 0.5, "not computed", transform=ax.transAxes, ha="center",
                    va="center", color="grey")
        _symlog_if_outlying(ax, values)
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
    widest = max((len(str(d)) for _, d in g.nodes(data="label")), default=1)
    fig, ax = plt.subplots(figsize=(min(24.0, max(4.0, (0.5 + 0.08 * widest) * leaves + 1)),
                                    min(16.0, 0.9 * layers + 1)))
    nx.draw_networkx_edges(g, pos, ax=ax, arrows=False)
    # each label in its own rounded box, sized to the text (a fixed circle lets long
    # constants spill out)
    nx.draw_networkx_labels(g, pos, labels=nx.get_node_attributes(g, "label"), ax=ax,
                            font_size=8, bbox={"boxstyle": "round,pad=0.3",
                                               "facecolor": "white", "edgecolor": "black"})
    ax.set_title(title, fontsize="small")
    ax.set_axis_off()
    ax.margins(0.08)
    return _save(fig, path)


def pareto_fronts(runs: Mapping[int, Sequence[tuple[int, float]]], path: str | Path, *,
                  title: str = "") -> Path:
    """Each run's size / fitness Pareto front as a step line (size on x, the best fitness of
    any tree at most that large on y; a symmetric-log y axis where penalised trees lie far
    below the rest).

    Args:
        runs: run id -> its front's (size, fitness) points, sizes increasing.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    values = []
    for run_id, points in runs.items():
        sizes = [p[0] for p in points]
        fits = [p[1] for p in points]
        values += fits
        ax.step(sizes, fits, where="post", marker="o", markersize=4, label=f"run {run_id}")
    _symlog_if_outlying(ax, np.asarray(values, dtype=float))
    ax.set_xlabel("tree size (nodes)")
    ax.set_ylabel("best fitness at most this size")
    ax.set_title(title, fontsize="medium")
    ax.grid(alpha=0.3)
    if 1 < len(runs) <= 12:
        ax.legend(fontsize="x-small")
    return _save(fig, path)
