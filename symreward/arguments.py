"""The rules of the arguments that the command line and the Python API share: one declaration,
two fronts.

``symreward train`` parses its options with click types built from the bounds here
(:data:`MAX_SEEDS`, :data:`symreward.hyperparams.MAX_STEPS`, ...) and :func:`parse_seeds`;
:mod:`symreward.api` checks its keyword arguments with the functions here, which raise
``TypeError`` for a value of the wrong type and ``ValueError`` for a bad value, each message
starting with the argument's name (``"seeds: ..."``). Nothing here imports torch or click.
"""

from __future__ import annotations

import math
import operator
import os
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from symreward.hyperparams import MAX_EVAL_EPISODES, MAX_STEPS, EvalConfig

__all__ = [
    "MAX_SEEDS",
    "MAX_TRAIN_SEED",
    "MAX_STEPS",
    "MAX_EVAL_EPISODES",
    "parse_seeds",
    "seed_list",
    "check_int",
    "check_number",
    "check_bool",
    "check_str",
    "check_choice",
    "check_path",
    "check_strings",
    "check_callable",
    "check_clip",
    "check_device",
    "eval_config",
]

MAX_SEEDS = 4096
"""Most seeds of one ``symreward train`` (one population batch): the most agents the trainers
take in one call (:data:`symreward.config.MAX_BATCH`)."""
MAX_TRAIN_SEED = 2**63 - 1
"""Largest ``--seeds`` value: SQLite's INTEGER (where ``--db`` stores the seeds) and torch's
int64 tensors hold at most ``2**63 - 1``; an agent's random streams use all 64 bits."""
_SEED_PART = re.compile(r"([0-9]{1,19})(?:-([0-9]{1,19}))?")


def parse_seeds(text: str) -> list[int]:
    """'0-19', '3', '0,2,5-7' -> sorted unique list of seeds in [0, MAX_TRAIN_SEED].

    Raises:
        ValueError: malformed text, a descending range, a seed over MAX_TRAIN_SEED, or more
            than MAX_SEEDS seeds.
    """
    seeds: set[int] = set()
    parts = [p.strip() for p in text.split(",")]
    if not text.strip() or any(not p for p in parts):
        raise ValueError(f"bad seed range {text!r}: use e.g. '0-19', '7' or '0,3,10-12'")
    for part in parts:
        match = _SEED_PART.fullmatch(part)
        if match is None:
            raise ValueError(f"bad seed range {text!r}: {part!r} is not N or N-M with integers "
                             f"in [0, {MAX_TRAIN_SEED}]")
        lo = int(match[1])
        hi = int(match[2]) if match[2] is not None else lo
        if hi > MAX_TRAIN_SEED:
            raise ValueError(f"bad seed range {text!r}: seeds must be at most {MAX_TRAIN_SEED} "
                             "(2**63 - 1)")
        if hi < lo:
            raise ValueError(f"bad seed range {text!r}: {part!r} must be N-M with 0 <= N <= M")
        if hi - lo + 1 + len(seeds) > MAX_SEEDS:
            raise ValueError(f"bad seed range {text!r}: more than {MAX_SEEDS} seeds")
        seeds.update(range(lo, hi + 1))
    return sorted(seeds)


def _is_int(value: Any) -> bool:
    """An integer (an ``int`` or anything with ``__index__``, e.g. numpy's), not a bool."""
    if isinstance(value, bool):
        return False
    try:
        operator.index(value)
    except TypeError:
        return False
    return True


def seed_list(seeds: Any, name: str = "seeds") -> list[int]:
    """The API's ``seeds``: a range text (:func:`parse_seeds`) or an iterable of integers,
    as the sorted unique list :func:`parse_seeds` gives, under the same rules (each in
    [0, MAX_TRAIN_SEED], at most MAX_SEEDS of them, at least one). A huge iterable is refused
    once it passes MAX_SEEDS distinct seeds, without reading the rest.

    Raises:
        TypeError: not a str or an iterable, or an item that is not an integer (``1.9``,
            ``"3"``, ``True``).
        ValueError: malformed text, a seed out of range, too many or no seeds.
    """
    if isinstance(seeds, str):
        try:
            out = parse_seeds(seeds)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
        return out
    if isinstance(seeds, (bytes, Mapping)) or not isinstance(seeds, Iterable):
        raise TypeError(f"{name}: expected integers or a range text such as '0-19', got "
                        f"{_describe(seeds)}")
    found: set[int] = set()
    for item in seeds:
        if not _is_int(item):
            raise TypeError(f"{name}: every seed must be an integer, got {_describe(item)}")
        seed = operator.index(item)
        if not 0 <= seed <= MAX_TRAIN_SEED:
            raise ValueError(f"{name}: every seed must be in [0, {MAX_TRAIN_SEED}] (2**63 - 1), "
                             f"got {seed}")
        found.add(seed)
        if len(found) > MAX_SEEDS:
            raise ValueError(f"{name}: more than {MAX_SEEDS} seeds")
    if not found:
        raise ValueError(f"{name}: give at least one seed")
    return sorted(found)


def _describe(value: Any) -> str:
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(value).__name__})"


def check_int(value: Any, name: str, *, least: int | None = None,
              most: int | None = None, optional: bool = False) -> int | None:
    """An integer argument in [least, most] (None: no bound); None passes where ``optional``.

    Raises:
        TypeError: not an integer (a bool, a float, a str).
        ValueError: outside the bounds; the message says them.
    """
    if value is None and optional:
        return None
    if not _is_int(value):
        raise TypeError(f"{name}: expected an integer, got {_describe(value)}")
    value = operator.index(value)
    if least is not None and value < least:
        raise ValueError(f"{name}: must be >= {least}, got {value}")
    if most is not None and value > most:
        raise ValueError(f"{name}: must be <= {most}, got {value}")
    return value


def check_number(value: Any, name: str, *, infinite: bool = False) -> float:
    """A real number (not a bool), finite unless ``infinite`` (NaN never).

    Raises:
        TypeError: not a number. ValueError: NaN, or infinite where not allowed.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            import numpy as np
        except ImportError:  # pragma: no cover - numpy is a dependency
            np = None
        if np is None or not isinstance(value, (np.integer, np.floating)):
            raise TypeError(f"{name}: expected a number, got {_describe(value)}")
    out = float(value)
    if math.isnan(out) or (not infinite and math.isinf(out)):
        raise ValueError(f"{name}: expected a finite number, got {out!r}")
    return out


def check_bool(value: Any, name: str) -> bool:
    """``True`` or ``False`` (not 0, 1 or a str).

    Raises:
        TypeError: anything else.
    """
    if not isinstance(value, bool):
        raise TypeError(f"{name}: expected True or False, got {_describe(value)}")
    return value


def check_str(value: Any, name: str, *, optional: bool = False,
              nonempty: bool = True) -> str | None:
    """A str (not blank, with ``nonempty``); None passes where ``optional``.

    Raises:
        TypeError: not a str. ValueError: blank.
    """
    if value is None and optional:
        return None
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected a string, got {_describe(value)}")
    if nonempty and not value.strip():
        raise ValueError(f"{name}: must not be empty")
    return value


def check_choice(value: Any, name: str, choices: Sequence[str], *,
                 optional: bool = False) -> str | None:
    """One of ``choices``; None passes where ``optional``.

    Raises:
        TypeError: not a str. ValueError: not one of them.
    """
    if value is None and optional:
        return None
    check_str(value, name, nonempty=False)
    if value not in choices:
        raise ValueError(f"{name}: must be one of {', '.join(choices)}; got {value!r}")
    return value


def check_path(value: Any, name: str, *, optional: bool = False) -> Path | None:
    """A path (str or ``os.PathLike``, not empty); None passes where ``optional``.

    Raises:
        TypeError: anything else (a bytes path, a number). ValueError: an empty str.
    """
    if value is None and optional:
        return None
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected a path (str or os.PathLike), got {_describe(value)}")
    if not value.strip():
        raise ValueError(f"{name}: must not be empty")
    return Path(value)


def check_strings(value: Any, name: str) -> list[str]:
    """A sequence of strings (a list or tuple), never one str (which would be iterated as
    characters).

    Raises:
        TypeError: a str, bytes, a mapping, a non-sequence, or an item that is not a str.
    """
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (Sequence, set,
                                                                           frozenset)):
        hint = f"; for one, write [{value!r}]" if isinstance(value, str) else ""
        raise TypeError(f"{name}: expected a list of strings, got {_describe(value)}{hint}")
    out = list(value)
    for i, item in enumerate(out):
        if not isinstance(item, str):
            raise TypeError(f"{name}[{i}]: expected a string, got {_describe(item)}")
    return out


def check_callable(value: Any, name: str, *, optional: bool = True) -> Callable[..., Any] | None:
    """A callable; None passes where ``optional``.

    Raises:
        TypeError: anything else.
    """
    if value is None and optional:
        return None
    if not callable(value):
        raise TypeError(f"{name}: expected a callable, got {_describe(value)}")
    return value


def check_clip(value: Any, name: str = "shaping_clip") -> tuple[float, float] | None:
    """None, or ``(low, high)``: two numbers (not NaN; an infinite bound clips one side only)
    with low <= high, the rule of ``train --shaping-clip LOW,HIGH``.

    Raises:
        TypeError: not a pair of numbers. ValueError: NaN, or low > high.
    """
    if value is None:
        return None
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
        raise TypeError(f"{name}: expected None or (low, high), got {_describe(value)}")
    if len(value) != 2:
        raise ValueError(f"{name}: expected (low, high), got {len(value)} values")
    lo, hi = (check_number(v, f"{name}[{i}]", infinite=True) for i, v in enumerate(value))
    if not lo <= hi:
        raise ValueError(f"{name}: low must be <= high, got ({lo}, {hi})")
    return lo, hi


def check_device(value: Any, name: str = "device") -> str:
    """A torch device this machine can train on (:func:`symreward.backends.resources.check_device`:
    ``cpu``, ``cuda`` or ``cuda:N`` that exists).

    Raises:
        TypeError: not a str. ValueError: unknown, or absent on this machine.
    """
    from symreward.backends.resources import check_device as _check_device

    check_str(value, name)
    try:
        _check_device(value)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None
    return value


def eval_config(every: Any, episodes: Any, *, names: tuple[str, str] = ("eval_every",
                                                                        "eval_episodes")
                ) -> EvalConfig | None:
    """The periodic greedy evaluation of a training: every ``every`` env steps (0: off, None
    returned), ``episodes`` episodes each; ``every`` in [0, MAX_STEPS], ``episodes`` in
    [1, MAX_EVAL_EPISODES] (``train --eval-every`` / ``--eval-episodes``).

    Raises:
        TypeError: not integers. ValueError: out of bounds.
    """
    every = check_int(every, names[0], least=0, most=MAX_STEPS)
    episodes = check_int(episodes, names[1], least=1, most=MAX_EVAL_EPISODES)
    return EvalConfig(every=every, episodes=episodes) if every > 0 else None

