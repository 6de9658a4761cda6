"""The rules of the report's options, declared once: ``symreward analyze`` builds its click types
from them, and :func:`symreward.analyze` checks its ``options`` with :func:`check_report_options`.

Light on purpose (no pandas, scipy or sympy), so that the command line's ``--help`` stays fast.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .comparisons import HOLM_FAMILIES

__all__ = ["OptionRule", "REPORT_OPTIONS", "check_report_options"]


@dataclass(frozen=True)
class OptionRule:
    """One option of :func:`symreward.analysis.report.build_report`: ``kind`` is ``int``,
    ``float``, ``bool``, ``choice`` or ``callable``; ``least`` the smallest value (numbers;
    None: none), ``below`` an exclusive upper bound, ``choices`` those of a choice."""

    kind: str
    least: float | None = None
    below: float | None = None
    choices: tuple[str, ...] = ()


REPORT_OPTIONS: Mapping[str, OptionRule] = {
    "n_best": OptionRule("int", least=1),            # analyze --best
    "n_clusters": OptionRule("int", least=1),        # --clusters
    "cluster_max": OptionRule("int", least=1),       # --cluster-max
    "simplify": OptionRule("bool"),                  # --simplify/--no-simplify
    "timeout_s": OptionRule("float", least=0.1),     # --timeout
    "semantic": OptionRule("bool"),                  # --semantic/--no-semantic
    "n_resamples": OptionRule("int", least=100),     # --resamples
    "seed": OptionRule("int"),                       # --seed
    "alpha": OptionRule("float", least=0.0, below=1.0),  # Holm's family-wise error rate
    "holm_family": OptionRule("choice", choices=tuple(HOLM_FAMILIES)),  # --holm-family
    "progress": OptionRule("callable"),
}
"""The options of ``build_report`` besides the store and ``with_stats`` (``analyze(stats=)``),
with the command line's rules."""


def check_report_options(options: Any, name: str = "options") -> dict[str, Any]:
    """``options`` (a mapping of :data:`REPORT_OPTIONS` names) as a checked dict.

    Raises:
        TypeError: not a mapping, an unknown name, or a value of the wrong type; the message
            names ``options['key']``.
        ValueError: a value its rule refuses.
    """
    from symreward.arguments import (check_bool, check_callable, check_choice, check_int,
                                     check_number)

    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise TypeError(f"{name}: expected a mapping of report options, got "
                        f"{type(options).__name__}")
    out: dict[str, Any] = {}
    for key, value in options.items():
        rule = REPORT_OPTIONS.get(key) if isinstance(key, str) else None
        if rule is None:
            raise TypeError(f"{name}: unknown report option {key!r} (known: "
                            f"{', '.join(REPORT_OPTIONS)})")
        label = f"{name}[{key!r}]"
        if rule.kind == "int":
            value = check_int(value, label, least=None if rule.least is None else int(rule.least))
        elif rule.kind == "float":
            value = check_number(value, label)
            if rule.least is not None and value < rule.least:
                raise ValueError(f"{label}: must be >= {rule.least}, got {value}")
            if rule.below is not None and value >= rule.below:
                raise ValueError(f"{label}: must be < {rule.below}, got {value}")
        elif rule.kind == "bool":
            value = check_bool(value, label)
        elif rule.kind == "choice":
            value = check_choice(value, label, rule.choices)
        else:
            value = check_callable(value, label, optional=False)
        out[key] = value
    return out
