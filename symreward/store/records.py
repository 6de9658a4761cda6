"""The rows a store hands out and takes, and how their stored text is decoded."""

from __future__ import annotations

import datetime as _dt
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .faults import StoreError

__all__ = ["RunInfo", "EvaluationRecord", "StoredResult"]


@dataclass(frozen=True)
class RunInfo:
    """One ``runs`` row; ``config`` is the decoded ``config_json``."""

    run_id: int
    kind: str
    group_label: str
    algo: str
    env: str
    seed: int
    config: dict[str, Any]
    status: str
    eval_fingerprint: str | None


@dataclass(frozen=True)
class EvaluationRecord:
    """One evaluation to write. ``reused_from`` is a stored eval_id; ``reused_from_batch`` the
    position of an earlier record of the same write (its eval_id is not known yet)."""

    generation: int
    idx: int
    parent_ids: tuple[int, ...]
    operator: str
    expr: str
    canonical_key: str
    size: int
    depth: int
    train_seed: int
    curve: Mapping[str, Sequence[float]]
    components: Mapping[str, float]
    fitness: float
    wall_time_s: float
    trained: bool
    reused_from: int | None = None
    reused_from_batch: int | None = None


@dataclass(frozen=True)
class StoredResult:
    """What a duplicate takes over from a stored, trained evaluation."""

    eval_id: int
    train_seed: int
    curve: dict[str, list]
    components: dict[str, float]
    fitness: float


def now() -> str:
    """The time stamp of a row (``runs.created_at``, ``meta.created_at`` ...): UTC, ISO 8601."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def run_config(path: Path, run_id: int, text: Any) -> dict[str, Any]:
    """A run's ``config_json`` decoded.

    Raises:
        StoreError: it is not a JSON object (of the store at ``path``).
    """
    try:
        config = json.loads(text)
    except (TypeError, ValueError, RecursionError) as exc:
        problem = "nested too deeply" if isinstance(exc, RecursionError) else f"not JSON ({exc})"
        raise StoreError(f"{str(path)!r}: run {run_id} has a config_json that is "
                         f"{problem}") from None
    if not isinstance(config, dict):
        raise StoreError(f"{str(path)!r}: run {run_id} has a config_json that is not a "
                         "JSON object")
    return config
