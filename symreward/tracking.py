"""Experiment tracking: TensorBoard event files of searches and trainings.

``--tensorboard DIR`` (``evolve``, ``random-search``, ``train``) or the config key
``tracking.tensorboard`` writes event files that ``tensorboard --logdir DIR`` reads:

* a search, one TensorBoard run per search run (``DIR/<group>/run<run_id>``, the group label's
  ``/``-parts as folders), one step per generation: ``fitness/best``, ``fitness/median``, ``fitness/mean`` and the histogram
  ``fitness/distribution`` of every member's fitness; ``diversity/unique_keys`` and
  ``diversity/unique_share`` (distinct canonical keys, so distinct functions, among the
  members); ``reuse/reused``, ``reuse/trained`` and ``reuse/share`` (members whose result was
  reused rather than trained); ``size/mean`` and ``size/max``; ``speed/evaluations_per_s``;
* a training, one TensorBoard run per seed (``DIR/seed<seed>``), with the agent's env step as
  the step: ``train/episode_length`` and ``train/episode_return`` (every finished training
  episode), ``train/mean_length_100`` and ``train/mean_return_100`` (the trailing-100 means
  the convergence metric reads), ``eval/mean_length`` and ``eval/mean_return`` (the periodic
  greedy evaluation) and ``update/<name>`` (the trainer's per-update metrics: losses, ...).

The writer is ``torch.utils.tensorboard.SummaryWriter``, which needs the ``tensorboard``
package: the optional extra ``pip install 'symreward[tensorboard]'``. The default install does
not pull it in; asking for tracking without it is refused before anything runs
(:func:`check_available`). Tracking changes nothing the store keeps.
"""

from __future__ import annotations

import importlib.util
import json
import re
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TrackingError", "EXTRA", "check_available", "check_folder", "group_folder",
           "SearchTracker", "search_tracking", "tracking_dir", "write_training"]

#: The optional dependency group (pyproject.toml) that installs the writer's package.
EXTRA = "tensorboard"


class TrackingError(ValueError):
    """Tracking was asked for but cannot be done (the package is missing, the folder cannot be
    written); the message is one line that says what to do."""


def check_available(option: str = "--tensorboard") -> None:
    """Refuse tracking where the ``tensorboard`` package is not installed.

    Raises:
        TrackingError: naming the extra to install.
    """
    if importlib.util.find_spec("tensorboard") is None:
        raise TrackingError(
            f"{option} needs the tensorboard package, an optional extra: pip install "
            f"'symreward[{EXTRA}]' (in a checkout: pip install -e '.[{EXTRA}]')")


def check_folder(directory: str | Path, option: str = "--tensorboard") -> Path:
    """``directory`` created (with its parents), or a :class:`TrackingError` naming why not:
    the tensorboard package missing (:func:`check_available`, checked first, so a refusal
    creates no folder) or a folder that cannot be made."""
    check_available(option)
    from symreward.folders import make_folder

    try:
        return make_folder(directory, option)
    except ValueError as exc:
        raise TrackingError(str(exc)) from None


def _writer(logdir: Path) -> Any:
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(logdir))


def _safe_name(text: str) -> str:
    """A folder name from free text (a label): letters, digits, ``._-`` kept, the rest ``_``."""
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._") or "_"
    return name[:80]


def group_folder(label: str) -> Path:
    """The folder of a group label below the tracking folder: each ``/``-part made a safe
    folder name (``B/ppo/search-gp`` -> ``B/ppo/search-gp``, ``../x`` -> ``_/x``)."""
    parts = [_safe_name(p) for p in str(label).split("/") if p.strip()]
    return Path(*parts) if parts else Path("_")


class SearchTracker:
    """An ``on_generation`` callback (:class:`symreward.search.loop.GenerationReport`) that
    writes each committed generation into ``DIR/<group>/run<run_id>``, then calls ``forward``
    (the progress display) with the same report. Call :meth:`close` at the end."""

    def __init__(self, directory: str | Path, *, kind: str, config: Any = None,
                 forward: Callable[[Any], None] | None = None) -> None:
        self.directory = Path(directory)
        self.kind = kind
        self.config = config
        self.forward = forward
        self.writers: dict[int, Any] = {}

    def _writer_of(self, run_id: int) -> Any:
        writer = self.writers.get(run_id)
        if writer is None:
            group = getattr(self.config, "group", None) or "default"
            writer = self.writers[run_id] = _writer(self.directory / group_folder(group)
                                                    / f"run{int(run_id)}")
            if self.config is not None:
                from symreward.config import to_json

                text = json.dumps(json.loads(to_json(self.config)), indent=1, sort_keys=True)
                # markdown: an indented block shows the config as written
                writer.add_text("config", f"{self.kind} run {run_id}\n\n    "
                                + "\n    ".join(text.splitlines()))
        return writer

    def __call__(self, rep: Any) -> None:
        if rep.stats is not None:
            self.write(rep)
        if self.forward is not None:
            self.forward(rep)

    def write(self, rep: Any) -> None:
        """One generation's scalars and fitness histogram (step = the generation, from 0)."""
        s, step = rep.stats, int(rep.generation)
        w = self._writer_of(rep.run_id)
        members = int(s["trained"]) + int(s["reused"])
        for tag, value in (("fitness/best", s["best"]), ("fitness/median", s["median"]),
                           ("fitness/mean", s["mean"]), ("diversity/unique_keys", s["unique"]),
                           ("diversity/unique_share", s["unique"] / max(members, 1)),
                           ("reuse/reused", s["reused"]), ("reuse/trained", s["trained"]),
                           ("reuse/share", s["reused"] / max(members, 1)),
                           ("size/mean", s.get("size_mean")), ("size/max", s.get("size_max")),
                           ("speed/evaluations_per_s", members / max(rep.wall_s, 1e-9))):
            if value is not None:
                w.add_scalar(tag, float(value), step)
        fitness = np.asarray(getattr(rep, "fitnesses", ()) or (), dtype=np.float64)
        fitness = fitness[np.isfinite(fitness)]
        if fitness.size:
            w.add_histogram("fitness/distribution", fitness, step)
        w.flush()

    def close(self) -> None:
        for writer in self.writers.values():
            writer.close()
        self.writers.clear()


@contextmanager
def search_tracking(cfg: Any, *, kind: str, forward: Callable[[Any], None] | None = None
                    ) -> Iterator[Callable[[Any], None] | None]:
    """The ``on_generation`` callback a study of ``cfg`` runs with: ``forward`` itself where
    ``cfg.tracking.tensorboard`` is empty, else a :class:`SearchTracker` writing there that
    forwards to it; the writers are closed on leaving.

    Raises:
        TrackingError: tracking is asked for without the tensorboard package, or its folder
            cannot be created (before anything is written).
    """
    directory = tracking_dir(cfg)
    if not directory:
        yield forward
        return
    tracker = SearchTracker(check_folder(directory, option="tracking.tensorboard"), kind=kind,
                            config=cfg, forward=forward)
    try:
        yield tracker
    finally:
        tracker.close()


def tracking_dir(cfg: Any) -> str:
    """``cfg.tracking.tensorboard`` ("" where tracking is off or the config predates it)."""
    tracking = getattr(cfg, "tracking", None)
    return str(getattr(tracking, "tensorboard", "") or "")


def _trailing_mean(values: np.ndarray, window: int = 100) -> np.ndarray:
    """Mean of the last ``window`` values at each position (fewer at the start)."""
    v = np.asarray(values, dtype=np.float64)
    if not v.size:
        return v
    c = np.concatenate([[0.0], np.cumsum(v)])
    idx = np.arange(1, v.size + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def write_training(directory: str | Path, results: Sequence[Any], *,
                   description: str = "") -> list[Path]:
    """Write each seed's learning curve, evaluation curve and update metrics (see the module
    docstring) into ``DIR/seed<seed>``; returns the folders written.

    ``results``: :class:`symreward.rl.results.TrainingResult` (``episode_end_steps``,
    ``episode_lengths``, ``episode_returns``, ``eval_curve``, ``update_metrics``)."""
    base = Path(directory)
    folders = []
    for r in results:
        folder = base / f"seed{int(r.seed)}"
        w = _writer(folder)
        try:
            if description:
                w.add_text("training", description)
            ends = np.asarray(r.episode_end_steps, dtype=np.int64)
            lengths = np.asarray(r.episode_lengths, dtype=np.float64)
            returns = np.asarray(getattr(r, "episode_returns", lengths), dtype=np.float64)
            for tag, values in (("train/episode_length", lengths),
                                ("train/episode_return", returns),
                                ("train/mean_length_100", _trailing_mean(lengths)),
                                ("train/mean_return_100", _trailing_mean(returns))):
                for step, value in zip(ends.tolist(), values.tolist()):
                    w.add_scalar(tag, value, step)
            curve = getattr(r, "eval_curve", None)
            if curve is not None and curve.steps.size:
                for step, ml, mr in zip(curve.steps.tolist(), curve.mean_lengths.tolist(),
                                        curve.mean_returns.tolist()):
                    w.add_scalar("eval/mean_length", ml, step)
                    w.add_scalar("eval/mean_return", mr, step)
            metrics = dict(getattr(r, "update_metrics", {}) or {})
            steps = np.asarray(metrics.pop("step", []), dtype=np.int64).tolist()
            for name, values in metrics.items():
                vals = np.asarray(values, dtype=np.float64).tolist()
                for step, value in zip(steps, vals):
                    if np.isfinite(value):
                        w.add_scalar(f"update/{_safe_name(str(name))}", value, step)
            w.flush()
        finally:
            w.close()
        folders.append(folder)
    return folders
