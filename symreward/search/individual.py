"""GP individuals, DEAP's variation operators, and RNG states as JSON.

DEAP's generators and operators draw from Python's global :mod:`random`; the search seeds it per
run and checkpoints its state (:func:`rng_state` / :func:`set_rng_state`), together with numpy's
global state, which an ephemeral-constant generator may use.

Every tree the operators make stays within the parser's limits (:data:`symreward.expr.MAX_NODES`
nodes, :data:`symreward.expr.MAX_DEPTH` levels), so whatever the search stores can be read back
by ``--resume``, ``inspect`` and ``analyze``.
"""

from __future__ import annotations

import functools
import operator
import random
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from deap import gp, tools

from symreward.expr import MAX_DEPTH, MAX_NODES

__all__ = [
    "Individual",
    "Operators",
    "full_tree_size",
    "deepest_full_tree",
    "max_arity",
    "rng_state",
    "check_rng_state",
    "set_rng_state",
]


def max_arity(pset: gp.PrimitiveSet) -> int:
    """The largest arity among the primitives of ``pset``."""
    return max(p.arity for prims in pset.primitives.values() for p in prims)


def full_tree_size(depth: int, arity: int) -> int:
    """Nodes of a full tree of ``depth`` (a terminal has depth 0) whose primitives all have
    ``arity``: the largest tree ``genFull`` / ``genHalfAndHalf`` can make at that depth."""
    if arity == 1:
        return depth + 1
    return (arity ** (depth + 1) - 1) // (arity - 1)


def deepest_full_tree(arity: int, limit: int = MAX_NODES) -> int:
    """The largest depth whose full trees of ``arity`` have at most ``limit`` nodes."""
    depth = 0
    while full_tree_size(depth + 1, arity) <= limit:
        depth += 1
    return depth


class Individual(gp.PrimitiveTree):
    """A GP tree with its search bookkeeping.

    ``fitness``: total fitness (None until evaluated); ``rung``: the deepest racing rung its
    evaluation reached (0 without racing); ``eval_id``: the store row of its latest
    evaluation; ``operator`` / ``parents``: how it was made (parent eval_ids).
    """

    def __init__(self, content: Sequence[Any]) -> None:
        super().__init__(content)
        self.fitness: float | None = None
        self.rung: int = 0
        self.eval_id: int | None = None
        self.operator: str = "init"
        self.parents: tuple[int, ...] = ()

    @property
    def rank(self) -> tuple[int, float | None]:
        """What selection compares: the racing rung reached, then the fitness there (a
        survivor of a deeper rung outranks a candidate the race dropped earlier)."""
        return (self.rung, self.fitness)


class Operators:
    """The search's DEAP operators over one primitive set.

    * ``generate()``: ``genHalfAndHalf(min_=init_min, max_=init_max)``
    * ``mate(a, b)``: ``cxOnePoint`` under ``staticLimit(height <= max_depth)`` and
      ``staticLimit(len <= MAX_NODES)``
    * ``mutate(a)``: ``mutUniform`` with ``genFull(min_=mut_min, max_=mut_max)`` under the same
      limits
    * ``select(pop, k)``: ``selTournament(tournsize)`` on ``Individual.fitness``

    A child over a limit is replaced by a copy of one of its parents (DEAP's ``staticLimit``).

    Raises:
        ValueError: ``max_depth`` over the parser's ``MAX_DEPTH``, or an init or mutation depth
            whose full trees have more than ``MAX_NODES`` nodes.
    """

    def __init__(
        self,
        pset: gp.PrimitiveSet,
        *,
        init_depth: tuple[int, int],
        mut_depth: tuple[int, int],
        max_depth: int,
        tournament: int,
    ) -> None:
        _check_limits(pset, init_depth=init_depth, mut_depth=mut_depth, max_depth=max_depth)
        self.pset = pset
        self._init_depth = init_depth
        self._tournament = tournament
        height = gp.staticLimit(key=operator.attrgetter("height"), max_value=max_depth)
        size = gp.staticLimit(key=len, max_value=MAX_NODES)
        sub = functools.partial(gp.genFull, min_=mut_depth[0], max_=mut_depth[1])
        self._mate: Callable[..., tuple[Individual, Individual]] = height(size(gp.cxOnePoint))
        self._mutate: Callable[..., tuple[Individual]] = height(size(
            functools.partial(gp.mutUniform, expr=sub, pset=pset)
        ))

    def generate(self) -> Individual:
        lo, hi = self._init_depth
        return Individual(gp.genHalfAndHalf(self.pset, min_=lo, max_=hi))

    def mate(self, a: Individual, b: Individual) -> tuple[Individual, Individual]:
        return self._mate(a, b)

    def mutate(self, a: Individual) -> Individual:
        (out,) = self._mutate(a)
        return out

    def select(self, population: Sequence[Individual], k: int) -> list[Individual]:
        if any(ind.fitness is None for ind in population):
            raise ValueError("selection needs every individual evaluated")
        return tools.selTournament(population, k, tournsize=self._tournament, fit_attr="rank")


def _check_limits(
    pset: gp.PrimitiveSet, *, init_depth: tuple[int, int], mut_depth: tuple[int, int],
    max_depth: int,
) -> None:
    if max_depth > MAX_DEPTH:
        raise ValueError(f"max_depth {max_depth} is over the parser's limit of {MAX_DEPTH} levels")
    deepest = deepest_full_tree(max_arity(pset))
    for name, (_lo, hi) in (("init_depth", init_depth), ("mut_depth", mut_depth)):
        if hi > deepest:
            raise ValueError(
                f"{name} {hi} is over {deepest}: a full tree deeper than {deepest} has more than "
                f"the parser's limit of {MAX_NODES} nodes"
            )


def rng_state() -> dict[str, Any]:
    """Python's and numpy's global RNG states as JSON-ready data."""
    version, internal, gauss = random.getstate()
    np_state = np.random.get_state(legacy=False)
    np_json = {
        "bit_generator": np_state["bit_generator"],
        "state": {
            "key": [int(x) for x in np_state["state"]["key"]],
            "pos": int(np_state["state"]["pos"]),
        },
        "has_gauss": int(np_state["has_gauss"]),
        "gauss": float(np_state["gauss"]),
    }
    return {"python": [version, list(internal), gauss], "numpy": np_json}


_MT_WORDS = 624  # words of a Mersenne Twister state (Python's random and numpy's MT19937)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_words(words: Any, where: str) -> None:
    if not isinstance(words, list) or len(words) != _MT_WORDS:
        raise ValueError(f"{where} must be a list of {_MT_WORDS} integers")
    if not all(_is_int(w) and 0 <= w < 2**32 for w in words):
        raise ValueError(f"{where} must hold integers in [0, 2**32)")


def _check_python_state(python: Any) -> None:
    if not isinstance(python, list) or len(python) != 3:
        raise ValueError("rng.python must be [version, internal state, gauss]")
    version, internal, gauss = python
    if version != 3 or not _is_int(version):
        raise ValueError(f"rng.python version must be 3, got {version!r}")
    if not isinstance(internal, list) or len(internal) != _MT_WORDS + 1:
        raise ValueError(f"rng.python internal state must be a list of {_MT_WORDS + 1} integers")
    _check_words(internal[:-1], "rng.python internal state")
    if not (_is_int(internal[-1]) and 0 <= internal[-1] <= _MT_WORDS):
        raise ValueError(f"rng.python position must be an integer in [0, {_MT_WORDS}]")
    if gauss is not None and not _is_number(gauss):
        raise ValueError("rng.python gauss must be null or a number")


def _check_numpy_state(np_json: Any) -> None:
    if not isinstance(np_json, dict) or set(np_json) != {"bit_generator", "state", "has_gauss",
                                                          "gauss"}:
        raise ValueError("rng.numpy must have the keys bit_generator, state, has_gauss, gauss")
    if np_json["bit_generator"] != "MT19937":
        raise ValueError(f"rng.numpy bit_generator must be 'MT19937', got "
                         f"{np_json['bit_generator']!r}")
    inner = np_json["state"]
    if not isinstance(inner, dict) or set(inner) != {"key", "pos"}:
        raise ValueError("rng.numpy state must have the keys key and pos")
    _check_words(inner["key"], "rng.numpy state key")
    if not (_is_int(inner["pos"]) and 0 <= inner["pos"] <= _MT_WORDS):
        raise ValueError(f"rng.numpy state pos must be an integer in [0, {_MT_WORDS}]")
    if np_json["has_gauss"] not in (0, 1) or not _is_int(np_json["has_gauss"]):
        raise ValueError("rng.numpy has_gauss must be 0 or 1")
    if not _is_number(np_json["gauss"]):
        raise ValueError("rng.numpy gauss must be a number")


def check_rng_state(state: Any) -> None:
    """Check that ``state`` has exactly the shape :func:`rng_state` returns.

    Raises:
        ValueError: naming the first part that is missing or malformed.
    """
    if not isinstance(state, dict) or set(state) != {"python", "numpy"}:
        raise ValueError("rng must be an object with the keys python and numpy")
    _check_python_state(state["python"])
    _check_numpy_state(state["numpy"])


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` returned; nothing changes if ``state`` is malformed.

    Raises:
        ValueError: see :func:`check_rng_state`.
    """
    check_rng_state(state)
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    np_json = state["numpy"]
    np.random.set_state(
        {
            "bit_generator": np_json["bit_generator"],
            "state": {
                "key": np.asarray(np_json["state"]["key"], dtype=np.uint32),
                "pos": np_json["state"]["pos"],
            },
            "has_gauss": np_json["has_gauss"],
            "gauss": np_json["gauss"],
        }
    )
