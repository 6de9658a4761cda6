"""The unshaped baseline beside a result: what no shaping scored on the same seeds, and a tree's
gain over it.

A search with ``fitness.relative = true`` trains the unshaped baseline (operator ``baseline``,
the constant 0) on every generation's common seeds, and stores with every candidate its
``absolute`` score (mean curve score over its seeds less its penalties) and its ``relative``
one (mean over the same seeds of its curve score less the baseline's, less the penalties;
:mod:`symreward.search.paired`). So ``absolute - relative`` is exactly the baseline's mean curve
score on the seeds that candidate trained on, and ``relative`` is the tree's gain over it. A
default search (one seed per candidate, each its own) trains no baseline on the same seeds:
there is no gain to show, and :data:`NO_BASELINE` says how to get one rather than inventing a
number.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ["paired_baseline", "verdict", "describe", "NO_BASELINE", "HOW_TO_GET_ONE", "ZERO_TREE"]

#: The tree that is no shaping at all: its shaped reward is the environment's own.
ZERO_TREE = "0"

#: How to get a baseline on the same seeds (printed where a store has none).
HOW_TO_GET_ONE = ("--set fitness.relative=true trains it beside every generation (each tree's "
                  "fitness is then its gain over it); or train it with symreward train "
                  "--shaping none on the search's seeds")

#: The line printed where no baseline was trained on the same seeds as the result.
NO_BASELINE = ("no unshaped baseline was trained on the same seeds (fitness.relative is off; "
               "by default each candidate trains on a seed of its own): no gain over it to "
               "show; " + HOW_TO_GET_ONE)


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def paired_baseline(components: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """The baseline beside one evaluation, from its stored components: ``baseline`` (the
    unshaped agent's mean curve score on the seeds the tree trained on), ``absolute`` (the
    tree's own score there), ``gain`` (its paired gain over the baseline, less its penalties),
    ``gain_se`` (None for one seed), ``seeds`` and ``beats`` (gain > 0); None where the
    evaluation was not scored against a baseline."""
    if not isinstance(components, Mapping):
        return None
    relative, absolute = _number(components.get("relative")), _number(components.get("absolute"))
    if relative is None or absolute is None:
        return None
    seeds = _number(components.get("seeds"))
    return {"baseline": absolute - relative, "absolute": absolute, "gain": relative,
            "gain_se": _number(components.get("relative_se")),
            "seeds": int(seeds) if seeds is not None else 1, "beats": relative > 0}


def verdict(info: Mapping[str, Any]) -> str:
    """``"beats it"``, ``"beats it, within 2 standard errors"`` or ``"does not beat it"``."""
    gain, se = info["gain"], info.get("gain_se")
    if gain <= 0:
        return "does not beat it"
    if se is not None and gain <= 2 * se:
        return "beats it, within 2 standard errors (not clearly)"
    return "beats it"


def describe(info: Mapping[str, Any]) -> str:
    """One line: the baseline's score on the same seeds and the tree's gain over it."""
    se = f" (SE {info['gain_se']:.3g})" if info.get("gain_se") is not None else ""
    seeds = info["seeds"]
    return (f"no shaping scored {info['baseline']:.2f} on the same {seeds} "
            f"seed{'s' if seeds != 1 else ''}; gain over it {info['gain']:+.2f}{se}: "
            f"{verdict(info)}")
