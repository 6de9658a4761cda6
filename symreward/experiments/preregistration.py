"""The primary metric and primary comparisons an experiment names before it runs.

An experiment's TOML may state, in a ``[primary]`` table, what its verdict rests on:

.. code-block:: toml

    [primary]
    metric = "trailing-100"      # the convergence metric whose steps to threshold are compared
    comparisons = [["evolved", "none"], ["manual", "none"]]   # (arm, reference) in every cell
    margin = 0.10                # TOST equivalence margin on the speedup (+-10%)
    alpha = 0.05

The comparisons are named by arm and expand to every cell of the design (``B/ppo/evolved`` vs
``B/ppo/none``, ... for B's algorithms; per environment and algorithm for D; per variant for C).
The primary comparisons form one Holm family of their own; every other comparison the analysis
prints is secondary. ``experiment show`` and ``experiment run`` print the registration before
anything runs, so it is fixed before the results exist.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["Preregistration", "PreregistrationError", "parse_preregistration", "PRIMARY_METRICS"]

#: The convergence metrics a primary comparison can name (:mod:`symreward.convergence`).
PRIMARY_METRICS: tuple[str, ...] = ("trailing-100", "trailing-10", "eval")


class PreregistrationError(ValueError):
    """A ``[primary]`` table that cannot be read (the definitions raise it as their own
    :class:`~symreward.experiments.definitions.ExperimentError`)."""


@dataclass(frozen=True)
class Preregistration:
    """One experiment's primary metric and comparisons (module docstring)."""

    metric: str
    comparisons: tuple[tuple[str, str], ...]
    margin: float = 0.10
    alpha: float = 0.05

    def groups(self, cells: Sequence[str]) -> list[tuple[str, str]]:
        """(group, reference group) of every primary comparison in the cells with group-label
        prefixes ``cells`` (:func:`symreward.experiments.plan.cell_prefixes`), in their order."""
        return [(f"{p}/{arm}", f"{p}/{ref}") for p in cells for arm, ref in self.comparisons]

    def lines(self, cells: Sequence[str]) -> list[str]:
        """The registration as printed before an experiment runs."""
        pairs = self.groups(cells)
        out = [f"primary metric: steps to threshold by {self.metric} (Kaplan-Meier median "
               "ratio, paired by seed)",
               f"primary comparisons ({len(pairs)}, one Holm family at alpha {self.alpha:g}; "
               f"TOST equivalence margin +-{self.margin:.0%} on the speedup):"]
        out += [f"  {a} vs {b}" for a, b in pairs]
        out.append("every other comparison is secondary")
        return out

    def record(self) -> dict[str, Any]:
        """JSON-ready, as the TOML states it."""
        return {"metric": self.metric, "comparisons": [list(c) for c in self.comparisons],
                "margin": self.margin, "alpha": self.alpha}


def parse_preregistration(name: str, raw: Any, *, arms: tuple[str, ...]) -> Preregistration | None:
    """The ``[primary]`` table of experiment ``name`` (None: none), its arms checked against
    ``arms`` (the design's approaches).

    Raises:
        PreregistrationError: an unknown key, metric or arm, a comparison that is not a pair,
            or a margin or alpha outside (0, 1).
    """
    if raw is None:
        return None
    where = f"experiment {name!r}: [primary]"
    if not isinstance(raw, Mapping):
        raise PreregistrationError(f"{where} must be a table")
    unknown = set(raw) - {"metric", "comparisons", "margin", "alpha"}
    if unknown:
        raise PreregistrationError(f"{where} has unknown keys {sorted(unknown)} (known: metric, "
                              "comparisons, margin, alpha)")
    metric = raw.get("metric")
    if metric not in PRIMARY_METRICS:
        raise PreregistrationError(f"{where} metric must be one of {', '.join(PRIMARY_METRICS)}, "
                              f"got {metric!r}")
    pairs = raw.get("comparisons")
    if not isinstance(pairs, list) or not pairs:
        raise PreregistrationError(f"{where} comparisons must be a non-empty list of [arm, reference]")
    comparisons = []
    for pair in pairs:
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(a, str) for a in pair)
                and pair[0] != pair[1]):
            raise PreregistrationError(f"{where} each comparison is [arm, reference], two different "
                                  f"arms; got {pair!r}")
        for arm in pair:
            if arm not in arms:
                raise PreregistrationError(f"{where} names arm {arm!r}, which the design does not "
                                      f"train (its arms: {', '.join(arms)})")
        comparisons.append((pair[0], pair[1]))
    values = {}
    for key, default in (("margin", 0.10), ("alpha", 0.05)):
        value = raw.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < 1:
            raise PreregistrationError(f"{where} {key} must be a number in (0, 1), got {value!r}")
        values[key] = float(value)
    return Preregistration(metric=str(metric), comparisons=tuple(comparisons), **values)
