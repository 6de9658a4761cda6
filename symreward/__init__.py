"""symreward: reward shaping discovered by genetic programming.

Importing the package registers the batched CartPole and its variants with gymnasium
(``symreward/CartPole-v1``, ``symreward/CartPole-<Variant>-v1``). The Python API
(:mod:`symreward.api`: ``evolve``, ``train``, ``load_agent``, ``evaluate``, ``open_store``,
``analyze``) and
:class:`symreward.Expression` load on first use, so this import stays light.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

from symreward.envs.registration import register_gymnasium_envs as _register_gymnasium_envs

_register_gymnasium_envs()

__all__ = ["__version__", "Expression", "analyze", "evaluate", "evolve", "load_agent",
           "open_store", "train"]

_API = {"analyze", "evaluate", "evolve", "load_agent", "open_store", "train"}


def __getattr__(name: str) -> Any:
    if name in _API:
        from symreward import api

        return getattr(api, name)
    if name == "Expression":  # symreward.envs.expression: one shaping function as an object
        from symreward.envs.expression import Expression

        return Expression
    raise AttributeError(f"module 'symreward' has no attribute {name!r}")
