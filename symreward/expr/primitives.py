"""Protected operators: the one place where their definitions live.

Every operator accepts any float input (including 0, +-inf, NaN, 1e300) and returns a finite
value in ``[-MAX_ABS, MAX_ABS]``. Inputs are first *sanitised*: NaN -> 0, +-inf -> +-MAX_ABS, then
clipped to ``[-MAX_ABS, MAX_ABS]``. On sanitised inputs ``a``, ``b``:

- ``add(a, b) = clip(a + b)``, ``sub(a, b) = clip(a - b)``, ``mul(a, b) = clip(a * b)``
- ``neg(a) = -a``, ``abs(a) = |a|``
- ``div(a, b) = clip(a / b)`` when ``|b| >= EPS`` (exact IEEE division); otherwise the denominator
  is replaced by ``+EPS`` (``b >= 0``, signed zeros included) or ``-EPS`` (``b < 0``). With
  ``EPS = 1 / MAX_ABS`` this gives ``div(1, 0) = MAX_ABS``.
- ``adiv(a, b) = clip(a / (|b| + EPS))``: the thesis's protected division (section 5.2.3: "adds a
  small constant to the absolute value of the denominator"), so ``adiv(1, -2) = +0.5`` (up to the
  constant) and ``adiv(1, 0) = MAX_ABS``. It is its own name, so a stored text never leaves open
  which division it means; :mod:`.pset` offers the GP one of ``div`` / ``adiv``, never both.
- ``pow(a, b)``: equals ``a ** b`` wherever that is a real number, clipped; a negative base with a
  non-integer exponent gives ``|a| ** b`` (the magnitude of the principal value); ``0 ** 0 = 1``;
  ``0 ** b`` with ``b < 0`` gives ``MAX_ABS``. Overflow is detected in log space
  (``b * log|a| > log MAX_ABS``) and saturates at ``+-MAX_ABS``, so no intermediate overflows.

The extended language (``search.primitives`` offers them to the GP; the default set is the
thesis's, above), all finite for every input too:

- ``sin(a)``, ``cos(a)``, ``tanh(a)``: the usual functions (bounded by 1).
- ``exp(a) = exp(min(a, LOG_MAX_ABS))``: saturates at ``MAX_ABS`` instead of overflowing.
- ``log(a) = log(max(|a|, EPS))``: the log of the magnitude (the usual protected log of GP),
  floored at ``log(EPS)`` near 0, so ``log(0) = log(-0) = log(EPS)`` and ``log(-e) = 1``.
- ``min(a, b)``, ``max(a, b)``.

``clip`` is ``clip(., -MAX_ABS, MAX_ABS)``. The same definitions are implemented for numpy here and
for torch in :mod:`symreward.expr._torch_ops`; the two are tested against each other.
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

MAX_ABS: float = 1e6
EPS: float = 1.0 / MAX_ABS
LOG_MAX_ABS: float = math.log(MAX_ABS)


def sanitize(a: np.ndarray | float) -> np.ndarray:
    """Map any float array to a finite float64 array in [-MAX_ABS, MAX_ABS] (NaN -> 0)."""
    arr = np.asarray(a, dtype=np.float64)
    arr = np.nan_to_num(arr, nan=0.0, posinf=MAX_ABS, neginf=-MAX_ABS)
    return np.clip(arr, -MAX_ABS, MAX_ABS)


# Kernels: inputs already sanitised (finite, |.| <= MAX_ABS); outputs sanitised too.
def k_add(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.clip(a + b, -MAX_ABS, MAX_ABS)


def k_sub(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.clip(a - b, -MAX_ABS, MAX_ABS)


def k_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.clip(a * b, -MAX_ABS, MAX_ABS)


def k_div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    safe_b = np.where(np.abs(b) < EPS, np.where(b >= 0, EPS, -EPS), b)
    return np.clip(a / safe_b, -MAX_ABS, MAX_ABS)


def k_adiv(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.clip(a / (np.abs(b) + EPS), -MAX_ABS, MAX_ABS)


def k_pow(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    m = np.abs(a)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = b * np.log(m)  # m == 0: -inf (b > 0), +inf (b < 0), nan (b == 0)
    over = t > LOG_MAX_ABS  # nan compares False
    mag = np.where(over, MAX_ABS, np.power(m, np.where(over, 0.0, b)))
    odd_int = (b == np.round(b)) & (np.fmod(b, 2.0) != 0)
    out = np.where((a < 0) & odd_int, -mag, mag)
    return np.clip(out, -MAX_ABS, MAX_ABS)


def k_neg(a: np.ndarray) -> np.ndarray:
    return -a


def k_abs(a: np.ndarray) -> np.ndarray:
    return np.abs(a)


def k_sin(a: np.ndarray) -> np.ndarray:
    return np.sin(a)


def k_cos(a: np.ndarray) -> np.ndarray:
    return np.cos(a)


def k_tanh(a: np.ndarray) -> np.ndarray:
    return np.tanh(a)


def k_exp(a: np.ndarray) -> np.ndarray:
    return np.clip(np.exp(np.minimum(a, LOG_MAX_ABS)), -MAX_ABS, MAX_ABS)


def k_log(a: np.ndarray) -> np.ndarray:
    return np.log(np.maximum(np.abs(a), EPS))


def k_min(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.minimum(a, b)


def k_max(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.maximum(a, b)


# Public protected operators (any input). These are the callables registered in the pset.
def add(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Protected addition (see module docstring). Elementwise, broadcasting; float64 out."""
    return k_add(sanitize(a), sanitize(b))


def sub(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Protected subtraction (see module docstring)."""
    return k_sub(sanitize(a), sanitize(b))


def mul(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Protected multiplication (see module docstring)."""
    return k_mul(sanitize(a), sanitize(b))


def div(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Protected division (see module docstring)."""
    return k_div(sanitize(a), sanitize(b))


def adiv(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """The thesis's protected division ``a / (|b| + EPS)`` (see module docstring)."""
    return k_adiv(sanitize(a), sanitize(b))


def pow(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:  # noqa: A001 - DEAP name
    """Protected power (see module docstring)."""
    return k_pow(sanitize(a), sanitize(b))


def neg(a: np.ndarray | float) -> np.ndarray:
    """Protected negation (see module docstring)."""
    return k_neg(sanitize(a))


def abs(a: np.ndarray | float) -> np.ndarray:  # noqa: A001 - DEAP name
    """Protected absolute value (see module docstring)."""
    return k_abs(sanitize(a))


def sin(a: np.ndarray | float) -> np.ndarray:
    """Sine of the sanitised input (see module docstring)."""
    return k_sin(sanitize(a))


def cos(a: np.ndarray | float) -> np.ndarray:
    """Cosine of the sanitised input (see module docstring)."""
    return k_cos(sanitize(a))


def tanh(a: np.ndarray | float) -> np.ndarray:
    """Hyperbolic tangent of the sanitised input (see module docstring)."""
    return k_tanh(sanitize(a))


def exp(a: np.ndarray | float) -> np.ndarray:
    """Protected exponential ``exp(min(a, log MAX_ABS))`` (see module docstring)."""
    return k_exp(sanitize(a))


def log(a: np.ndarray | float) -> np.ndarray:
    """Protected logarithm ``log(max(|a|, EPS))`` (see module docstring)."""
    return k_log(sanitize(a))


def min(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:  # noqa: A001 - DEAP name
    """Elementwise minimum of the sanitised inputs (see module docstring)."""
    return k_min(sanitize(a), sanitize(b))


def max(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:  # noqa: A001 - DEAP name
    """Elementwise maximum of the sanitised inputs (see module docstring)."""
    return k_max(sanitize(a), sanitize(b))


#: name -> (arity, public protected function, kernel on sanitised inputs): the whole expression
#: language, which every evaluator and printer knows; a primitive set (:mod:`.pset`) offers a
#: subset.
PRIMITIVES: Mapping[str, tuple[int, Callable[..., np.ndarray], Callable[..., np.ndarray]]] = MappingProxyType({
    "add": (2, add, k_add),
    "sub": (2, sub, k_sub),
    "mul": (2, mul, k_mul),
    "div": (2, div, k_div),
    "pow": (2, pow, k_pow),
    "neg": (1, neg, k_neg),
    "abs": (1, abs, k_abs),
    "adiv": (2, adiv, k_adiv),
    # the extended language (search.primitives); the GP's default set is the thesis's above
    "sin": (1, sin, k_sin),
    "cos": (1, cos, k_cos),
    "exp": (1, exp, k_exp),
    "log": (1, log, k_log),
    "tanh": (1, tanh, k_tanh),
    "min": (2, min, k_min),
    "max": (2, max, k_max),
})

#: The primitives beyond the thesis's set, in registration order.
EXTENDED: tuple[str, ...] = ("sin", "cos", "exp", "log", "tanh", "min", "max")
