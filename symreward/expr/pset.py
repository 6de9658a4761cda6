"""The DEAP primitive set: the thesis's operators, observation variables and random constants.

The variables are an environment's (a :class:`~.variables.Vocabulary`: its spec,
:class:`symreward.envs.EnvSpec`): CartPole's ``x, v, theta, omega`` (the default everywhere, so
every CartPole set is what it always was), MountainCar's ``position, velocity``, Acrobot's
``cos1, sin1, cos2, sin2, omega1, omega2``. The functions taking ``env`` take its spec (or
None: CartPole), never its name: the environments sit above the expression language, so the
callers resolve a name (:func:`symreward.envs.env_spec`). A non-CartPole set is named
``symreward:<env>`` so errors can say whose variables it has.
"""

from __future__ import annotations

import copy
import functools
import random
from types import MappingProxyType
from typing import Any, Mapping, Sequence

from deap import gp

from .names import ACTION_NAME, ERC_NAME
from .primitives import EXTENDED, PRIMITIVES
from .variables import Vocabulary, check_variable_names

CARTPOLE_VARIABLES: tuple[str, ...] = ("x", "v", "theta", "omega")
MANUAL_SHAPING: str = "sub(1, div(add(abs(div(theta, 0.2095)), abs(div(x, 2.4))), 2))"
ERC_DECIMALS: int = 3

#: ``search.division`` -> the primitive names the GP may use, in registration order (DEAP draws
#: primitives by position, so the thesis set puts ``adiv`` where ``div`` is and the draws stay
#: aligned). ``signed`` is the set every store before this option was made with.
PRIMITIVE_SETS: Mapping[str, tuple[str, ...]] = MappingProxyType({
    "signed": ("add", "sub", "mul", "div", "pow", "neg", "abs"),
    "thesis": ("add", "sub", "mul", "adiv", "pow", "neg", "abs"),
})
DIVISIONS: tuple[str, ...] = tuple(PRIMITIVE_SETS)
#: the reading set: every primitive of the language (both divisions), for parsing stored or user
#: text whose set is not known; never offered to the GP.
ANY_DIVISION: str = "any"

#: ``search.primitives``' default: the thesis's set, ``div`` standing for the division that
#: ``search.division`` picks (``div`` or the thesis's ``adiv``).
DEFAULT_PRIMITIVES: tuple[str, ...] = ("add", "sub", "mul", "div", "pow", "neg", "abs")
#: What ``search.primitives`` may name: the thesis's set and the extended language (protected
#: sin, cos, exp, log, tanh, min, max; :mod:`.primitives`).
SEARCH_PRIMITIVES: tuple[str, ...] = DEFAULT_PRIMITIVES + EXTENDED


def check_primitives(names: Sequence[Any]) -> tuple[str, ...]:
    """``search.primitives`` checked: a non-empty list of distinct names of
    :data:`SEARCH_PRIMITIVES`. Returns them as a tuple.

    Raises:
        ValueError: naming the first problem and the names allowed.
    """
    names = tuple(names)
    allowed = ", ".join(SEARCH_PRIMITIVES)
    if not names:
        raise ValueError(f"must name at least one primitive (allowed: {allowed})")
    for name in names:
        if name == "adiv":
            raise ValueError("'adiv' is chosen by search.division = \"thesis\"; list 'div' "
                             "(it stands for the division search.division picks)")
        if name not in SEARCH_PRIMITIVES:
            raise ValueError(f"unknown primitive {name!r} (allowed: {allowed})")
    if len(set(names)) != len(names):
        raise ValueError(f"names a primitive twice: {list(names)}")
    return names


def is_default_primitives(names: Sequence[str] | None) -> bool:
    """Whether ``names`` (``search.primitives``; None: not given) is the thesis's set, in any
    order."""
    return names is None or set(names) == set(DEFAULT_PRIMITIVES)


def search_primitive_names(division: str = "signed",
                           primitives: Sequence[str] | None = None) -> tuple[str, ...]:
    """The primitive names the GP evolves with: ``division``'s set (:func:`primitive_names`)
    reduced or extended to ``primitives`` (``search.primitives``; None: the thesis's set), in the
    language's order whatever the list's order, so one set always draws the same trees.

    Raises:
        ValueError: an unknown division or a bad list (:func:`check_primitives`).
    """
    base = primitive_names(division)
    if division == ANY_DIVISION or is_default_primitives(primitives):
        return base
    chosen = set(check_primitives(primitives))
    kept = [n for n in base if ("div" if n == "adiv" else n) in chosen]
    return tuple(kept + [n for n in EXTENDED if n in chosen])


def random_constant() -> float:
    """The ephemeral-constant generator: uniform(-1, 1) rounded to 3 decimals (uses ``random``)."""
    return round(random.uniform(-1.0, 1.0), ERC_DECIMALS)


def primitive_names(division: str = "signed") -> tuple[str, ...]:
    """Primitive names of the set ``division`` (a key of :data:`PRIMITIVE_SETS`, or
    :data:`ANY_DIVISION` for the whole language), in registration order."""
    if division == ANY_DIVISION:
        return tuple(PRIMITIVES)
    if division not in PRIMITIVE_SETS:
        raise ValueError(f"unknown division {division!r}; known: {', '.join(DIVISIONS)}, {ANY_DIVISION}")
    return PRIMITIVE_SETS[division]


def make_pset(
    variables: Sequence[str] = CARTPOLE_VARIABLES, *, with_action: bool = False,
    division: str = "signed", set_name: str = "symreward",
    primitives: Sequence[str] | None = None,
) -> gp.PrimitiveSet:
    """Build a primitive set with the protected operators and one terminal per variable.

    Terminals are ``variables`` in order (the column order of evaluated states), then ``action``
    when ``with_action``, then the ephemeral constant generator. ``division`` picks the operators
    (see :func:`primitive_names`): ``signed`` (``div``, the default), ``thesis`` (``adiv``) or
    ``any`` (the whole language; for reading text only). ``primitives``: ``search.primitives``
    (:func:`search_primitive_names`; None: the thesis's set). ``set_name``: the set's name. Safe
    to call any number of times.
    """
    ops = search_primitive_names(division, primitives)
    names = list(variables)
    if with_action:
        names.append(ACTION_NAME)
    check_variable_names(names)
    pset = gp.PrimitiveSet(set_name, len(names))
    for name in ops:
        arity, func, _kernel = PRIMITIVES[name]
        pset.addPrimitive(func, arity, name=name)
    pset.renameArguments(**{f"ARG{i}": name for i, name in enumerate(names)})
    pset.addEphemeralConstant(ERC_NAME, random_constant)
    pset.symreward_name = set_name  # DEAP's own ``name`` attribute does not survive renameArguments
    return pset


@functools.lru_cache(maxsize=1)
def default_pset() -> gp.PrimitiveSet:
    """The cached CartPole primitive set (x, v, theta, omega; no action). Do not modify it."""
    return make_pset(CARTPOLE_VARIABLES)


def vocabulary(env: Vocabulary | None = None) -> tuple[str, tuple[str, ...]]:
    """``(name, variables)`` of ``env`` (an environment's spec; None: CartPole's).

    Raises:
        TypeError: ``env`` is a name: resolve it first (:func:`symreward.envs.env_spec`).
    """
    if env is None:
        return "CartPole", CARTPOLE_VARIABLES
    if isinstance(env, str):
        raise TypeError(f"env must be an environment's spec, e.g. symreward.envs.env_spec("
                        f"{env!r}), or None (CartPole), not a name")
    return env.name, tuple(env.variables)


def _set_name(env: str) -> str:
    return "symreward" if env == "CartPole" else f"symreward:{env}"


def gp_pset(division: str = "signed", env: Vocabulary | None = None,
            primitives: Sequence[str] | None = None) -> gp.PrimitiveSet:
    """The cached set the GP evolves with under ``search.division = division`` and
    ``search.primitives = primitives`` (None: the thesis's set) over the variables of ``env``
    (its spec; None / CartPole, ``signed``, the thesis's set: :func:`default_pset`). Do not
    modify it."""
    name, variables = vocabulary(env)
    ops = None if is_default_primitives(primitives) else tuple(  # one key per set
        "div" if n == "adiv" else n for n in search_primitive_names(division, primitives))
    return _gp_pset(division, name, variables, ops)


# Keyed by the variables too: an adapted env's names can come from the config
# (``env_variables``), so one spec name does not always mean one set of variables.
@functools.lru_cache(maxsize=None)
def _gp_pset(division: str, env: str, variables: tuple[str, ...],
             ops: tuple[str, ...] | None = None) -> gp.PrimitiveSet:
    if division == ANY_DIVISION:
        raise ValueError("the reading set (both divisions) is not a GP set")
    if env == "CartPole":
        if ops is None:
            return (default_pset() if division == "signed"
                    else make_pset(CARTPOLE_VARIABLES, division=division))
        return make_pset(CARTPOLE_VARIABLES, division=division, primitives=ops)
    return make_pset(variables, division=division, set_name=_set_name(env), primitives=ops)


def reading_pset(with_action: bool = False, env: Vocabulary | None = None) -> gp.PrimitiveSet:
    """The cached set of ``env`` (its spec; None: CartPole) with every primitive (both
    divisions), for reading text whose primitive set is not known (stored trees, user input).
    Do not modify it or evolve with it.

    It is a copy of the signed set with ``adiv`` added that shares that set's nodes (and so its
    constants' ephemeral class, which DEAP makes per set): parsed trees are made of the same
    nodes as generated ones.
    """
    name, variables = vocabulary(env)
    return _reading_pset(bool(with_action), name, variables)


@functools.lru_cache(maxsize=None)
def _reading_pset(with_action: bool, env: str, variables: tuple[str, ...]) -> gp.PrimitiveSet:
    if env == "CartPole":
        base = make_pset(CARTPOLE_VARIABLES, with_action=True) if with_action else default_pset()
    else:
        base = (make_pset(variables, with_action=True, set_name=_set_name(env))
                if with_action else _gp_pset("signed", env, variables, None))
    pset = copy.deepcopy(base, {id(node): node for node in base.mapping.values()})
    for name in primitive_names(ANY_DIVISION):
        if name not in pset.mapping:
            arity, func, _kernel = PRIMITIVES[name]
            pset.addPrimitive(func, arity, name=name)
    return pset


def pset_primitives(pset: gp.PrimitiveSet) -> tuple[str, ...]:
    """Names of the primitives ``pset`` offers, in registration order."""
    return tuple(p.name for prims in pset.primitives.values() for p in prims)


def state_variables(pset: gp.PrimitiveSet) -> tuple[str, ...]:
    """Names of the state columns of ``pset`` (its arguments without ``action``), in order."""
    return tuple(name for name in pset.arguments if name != ACTION_NAME)


def constant_node(value: float, pset: gp.PrimitiveSet) -> gp.Terminal:
    """A constant node of ``pset``'s ephemeral class holding ``value`` (no random draw)."""
    cls = pset.mapping[ERC_NAME]
    node = cls.__new__(cls)
    node.value = value
    return node
