"""The error raised for expressions that cannot be read."""

from __future__ import annotations


class ExprError(ValueError):
    """An expression text was rejected.

    ``position`` is the 0-based character offset in the input where the problem was found
    (``None`` when the problem is the input as a whole). The message names the position and
    what is allowed there.
    """

    def __init__(self, message: str, *, position: int | None = None) -> None:
        super().__init__(message)
        self.position = position
