"""The error a backend raises for the user."""

from __future__ import annotations

__all__ = ["BackendError"]


class BackendError(RuntimeError):
    """A backend cannot run (missing package, unreachable cluster) or lost its workers more
    often than it retries. The message says what to do; stored data is intact."""
