"""The DEAP primitive set: the thesis's operators, observation variables and random constants."""

from __future__ import annotations

import functools
import keyword
import random
from typing import Sequence

from deap import gp

from .primitives import PRIMITIVES

CARTPOLE_VARIABLES: tuple[str, ...] = ("x", "v", "theta", "omega")
MANUAL_SHAPING: str = "sub(1, div(add(abs(div(theta, 0.2095)), abs(div(x, 2.4))), 2))"
ACTION_NAME: str = "action"
#: DEAP registers the ephemeral class under this name; one name and one function everywhere.
ERC_NAME: str = "erc"
ERC_DECIMALS: int = 3


def random_constant() -> float:
    """The ephemeral-constant generator: uniform(-1, 1) rounded to 3 decimals (uses ``random``)."""
    return round(random.uniform(-1.0, 1.0), ERC_DECIMALS)


def make_pset(
    variables: Sequence[str] = CARTPOLE_VARIABLES, *, with_action: bool = False
) -> gp.PrimitiveSet:
    """Build a primitive set with the protected operators and one terminal per variable.

    Terminals are ``variables`` in order (the column order of evaluated states), then ``action``
    when ``with_action``, then the ephemeral constant generator. Safe to call any number of times.
    """
    names = list(variables)
    if with_action:
        names.append(ACTION_NAME)
    if len(set(names)) != len(names):
        raise ValueError(f"variable names must be unique, got {names}")
    for name in names:
        if not name.isidentifier() or keyword.iskeyword(name):
            raise ValueError(f"variable name {name!r} is not an identifier")
        if name in PRIMITIVES or name == ERC_NAME:
            raise ValueError(f"variable name {name!r} clashes with an operator name")
    pset = gp.PrimitiveSet("symreward", len(names))
    for name, (arity, func, _kernel) in PRIMITIVES.items():
        pset.addPrimitive(func, arity, name=name)
    pset.renameArguments(**{f"ARG{i}": name for i, name in enumerate(names)})
    pset.addEphemeralConstant(ERC_NAME, random_constant)
    return pset


@functools.lru_cache(maxsize=1)
def default_pset() -> gp.PrimitiveSet:
    """The cached CartPole primitive set (x, v, theta, omega; no action). Do not modify it."""
    return make_pset(CARTPOLE_VARIABLES)


def state_variables(pset: gp.PrimitiveSet) -> tuple[str, ...]:
    """Names of the state columns of ``pset`` (its arguments without ``action``), in order."""
    return tuple(name for name in pset.arguments if name != ACTION_NAME)


def constant_node(value: float, pset: gp.PrimitiveSet) -> gp.Terminal:
    """A constant node of ``pset``'s ephemeral class holding ``value`` (no random draw)."""
    cls = pset.mapping[ERC_NAME]
    node = cls.__new__(cls)
    node.value = value
    return node
