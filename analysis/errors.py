"""The one error type the analysis layer raises for bad input (a store it cannot read), and
the report's way of turning it into a warning (:func:`guarded`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

_T = TypeVar("_T")


class AnalysisError(Exception):
    """A store that is missing, not ours, corrupt or unreadable; the message says which and why.

    Commands turn it into a one-line usage error (exit code 2), never a traceback.
    """


def guarded(warnings: list[str], name: str, fn: Callable[[], _T], default: _T) -> _T:
    """``fn()``, or ``default`` where it raises :class:`AnalysisError`: a report section that
    cannot be computed becomes the warning ``"<name>: <why>"`` (appended to ``warnings``)
    instead of stopping the report."""
    try:
        return fn()
    except AnalysisError as exc:
        warnings.append(f"{name}: {exc}")
        return default
