"""The one error type the analysis layer raises for bad input (a store it cannot read)."""

from __future__ import annotations


class AnalysisError(Exception):
    """A store that is missing, not ours, corrupt or unreadable; the message says which and why.

    Commands turn it into a one-line usage error (exit code 2), never a traceback.
    """
