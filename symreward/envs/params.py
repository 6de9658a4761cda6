"""CartPole physical parameters and the thesis's transfer variants (Table 5.1).

Attribute names and defaults are gymnasium's ``CartPoleEnv`` ones; ``length`` is half the pole's
length, as in gymnasium. Importing this module is cheap (no torch, no gymnasium).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import re
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

__all__ = [
    "CartPoleParams",
    "VARIANTS",
    "BASE_VARIANT",
    "resolve_env_cartpole",
    "variant_env_id",
]

BASE_VARIANT = "CartPole"
NAMESPACE = "symreward"


@dataclass(frozen=True)
class CartPoleParams:
    """Physical parameters of one CartPole.

    All fields are stored as ``float`` and must be finite and strictly positive.
    """

    gravity: float = 9.8
    masscart: float = 1.0
    masspole: float = 0.1
    length: float = 0.5  # half the pole's length, as in gymnasium
    force_mag: float = 10.0
    tau: float = 0.02  # seconds between state updates

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise TypeError(
                    f"CartPoleParams.{field.name} must be a real number, got {value!r}"
                )
            value = float(value)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(
                    f"CartPoleParams.{field.name} must be finite and > 0, got {value!r}"
                )
            object.__setattr__(self, field.name, value)

    def as_dict(self) -> dict[str, float]:
        """The six parameters as a plain ``{name: float}`` dict (JSON-ready)."""
        return dataclasses.asdict(self)


VARIANTS: Mapping[str, CartPoleParams] = MappingProxyType(
    {
        BASE_VARIANT: CartPoleParams(),
        "ShortPole": CartPoleParams(length=0.25),
        "LongPole": CartPoleParams(length=1.0),
        "HeavyPole": CartPoleParams(masspole=0.2),
        "LightPole": CartPoleParams(masspole=0.02),
        "HeavyCart": CartPoleParams(masscart=2.0),
        "LowGravity": CartPoleParams(gravity=4.9),
        "HighGravity": CartPoleParams(gravity=19.6),
    }
)


def variant_env_id(variant: str) -> str:
    """gymnasium id of a variant: ``symreward/CartPole-v1`` or ``symreward/CartPole-<Variant>-v1``."""
    if variant not in VARIANTS:
        raise ValueError(_unknown_message(variant))
    if variant == BASE_VARIANT:
        return f"{NAMESPACE}/CartPole-v1"
    return f"{NAMESPACE}/CartPole-{variant}-v1"


_ID_PATTERN = re.compile(
    r"^(?:symreward/)?(?:cartpole(?:-(?P<variant>[a-z]+))?|(?P<bare>[a-z]+))(?:-v1)?$"
)


def resolve_env_cartpole(name: str) -> tuple[str, CartPoleParams]:
    """Resolve a CartPole name to ``(canonical variant name, params)``.

    Accepted (case-insensitive): ``"CartPole"``, ``"CartPole-v1"``, ``"symreward/CartPole-v1"``,
    ``"HighGravity"``, ``"CartPole-HighGravity"``, ``"CartPole-HighGravity-v1"``,
    ``"symreward/CartPole-HighGravity-v1"`` (and the same for every variant).

    Raises:
        ValueError: unknown name; the message lists the known names.
    """
    if not isinstance(name, str):
        raise ValueError(_unknown_message(repr(name)))
    lowered = {key.lower(): key for key in VARIANTS}
    match = _ID_PATTERN.match(name.strip().lower())
    if match is not None:
        candidate = match.group("variant") or match.group("bare") or BASE_VARIANT.lower()
        canonical = lowered.get(candidate)
        # "CartPole-CartPole-v1" is not a spelling anyone means
        if canonical is not None and not (
            match.group("variant") is not None and canonical == BASE_VARIANT
        ):
            return canonical, VARIANTS[canonical]
    raise ValueError(_unknown_message(name))


def _unknown_message(name: str) -> str:
    """One short line: the unknown name, the closest known names, and the known variants."""
    known = ", ".join(VARIANTS)
    return (
        f"unknown environment {name!r}{_did_you_mean(name)}; known: MountainCar-v0, Acrobot-v1, "
        f"the known variants {known} (e.g. {variant_env_id('HighGravity')})"
    )


def _did_you_mean(name: str) -> str:
    """``" (did you mean 'X'?)"`` for the variant closest to ``name``, or ``""``."""
    bare = re.sub(r"^(?:symreward/)?(?:cartpole-)?|-v\d+$", "", name.strip().lower())
    lowered = {key.lower(): key for key in (*VARIANTS, *_OTHER_ENVS)}
    matches = difflib.get_close_matches(bare, list(lowered), n=1, cutoff=0.6)
    if not matches:  # a misspelt gymnasium id keeps its version suffix
        matches = difflib.get_close_matches(name.strip().lower(), list(lowered), n=1, cutoff=0.6)
    return f" (did you mean {lowered[matches[0]]!r}?)" if matches else ""


_OTHER_ENVS = ("MountainCar-v0", "Acrobot-v1")
