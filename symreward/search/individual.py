"""GP individuals, DEAP's variation operators, and RNG states as JSON.

DEAP's generators and operators draw from Python's global :mod:`random`; the search seeds it per
run and checkpoints its state (:func:`rng_state` / :func:`set_rng_state`), together with numpy's
global state, which an ephemeral-constant generator may use.
"""

from __future__ import annotations

import functools
import operator
import random
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from deap import gp, tools

__all__ = [
    "Individual",
    "Operators",
    "rng_state",
    "set_rng_state",
]


class Individual(gp.PrimitiveTree):
    """A GP tree with its search bookkeeping.

    ``fitness``: total fitness (None until evaluated); ``eval_id``: the store row of its latest
    evaluation; ``operator`` / ``parents``: how it was made (parent eval_ids).
    """

    def __init__(self, content: Sequence[Any]) -> None:
        super().__init__(content)
        self.fitness: float | None = None
        self.eval_id: int | None = None
        self.operator: str = "init"
        self.parents: tuple[int, ...] = ()


class Operators:
    """The search's DEAP operators over one primitive set.

    * ``generate()``: ``genHalfAndHalf(min_=init_min, max_=init_max)``
    * ``mate(a, b)``: ``cxOnePoint`` under ``staticLimit(height <= max_depth)``
    * ``mutate(a)``: ``mutUniform`` with ``genFull(min_=mut_min, max_=mut_max)`` under the same limit
    * ``select(pop, k)``: ``selTournament(tournsize)`` on ``Individual.fitness``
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
        self.pset = pset
        self._init_depth = init_depth
        self._tournament = tournament
        limit = gp.staticLimit(key=operator.attrgetter("height"), max_value=max_depth)
        sub = functools.partial(gp.genFull, min_=mut_depth[0], max_=mut_depth[1])
        self._mate: Callable[..., tuple[Individual, Individual]] = limit(gp.cxOnePoint)
        self._mutate: Callable[..., tuple[Individual]] = limit(
            functools.partial(gp.mutUniform, expr=sub, pset=pset)
        )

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
        return tools.selTournament(population, k, tournsize=self._tournament, fit_attr="fitness")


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


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` returned."""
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
