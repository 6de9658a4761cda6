"""Which names can be an expression's variables: identifiers that are no keyword, no operator
and not the ephemeral constant's name. Below the environments and the primitive set, so an
environment's spec can check its variables without importing either.

:class:`Vocabulary` is what the primitive set needs of an environment: its name and its
variables. An environment's spec (:class:`symreward.envs.EnvSpec`) is one; the expression
language never turns an environment's name into its variables (the environments sit above it:
callers resolve a name with :func:`symreward.envs.env_spec`).
"""

from __future__ import annotations

import keyword
from collections.abc import Sequence
from typing import Any, Protocol

from .names import ERC_NAME
from .primitives import PRIMITIVES

__all__ = ["Vocabulary", "check_variable_names"]


class Vocabulary(Protocol):
    """The variables of one environment: ``name`` (``"CartPole"``, ``"MountainCar-v0"``, an
    adapted ``"gym:<id>"``; what errors name) and ``variables``, the observation columns'
    names in order. :class:`symreward.envs.EnvSpec` is one."""

    @property
    def name(self) -> str: ...

    @property
    def variables(self) -> tuple[str, ...]: ...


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
