"""Which names can be an expression's variables: identifiers that are no keyword, no operator
and not the ephemeral constant's name. Below the environments and the primitive set, so an
environment's spec can check its variables without importing either."""

from __future__ import annotations

import keyword
from collections.abc import Sequence
from typing import Any

from .names import ERC_NAME
from .primitives import PRIMITIVES

__all__ = ["check_variable_names"]


def check_variable_names(names: Sequence[Any]) -> None:
    """Check that ``names`` can be the variables of a primitive set: unique strings that are
    identifiers (not keywords) and no operator's or the constant's name.

    Raises:
        ValueError: naming the first name that cannot be one.
    """
    names = list(names)
    for name in names:
        if not isinstance(name, str):
            raise ValueError(f"variable name {name!r} is not an identifier")
    if len(set(names)) != len(names):
        raise ValueError(f"variable names must be unique, got {names}")
    for name in names:
        if not name.isidentifier() or keyword.iskeyword(name):
            raise ValueError(f"variable name {name!r} is not an identifier")
        if name in PRIMITIVES or name == ERC_NAME:
            raise ValueError(f"variable name {name!r} clashes with an operator name")
