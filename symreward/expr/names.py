"""The expression language's reserved terminal names, importable without DEAP or the
environments: the action terminal and the ephemeral constant's class name. The primitive names
are the keys of :data:`symreward.expr.primitives.PRIMITIVES`."""

from __future__ import annotations

__all__ = ["ACTION_NAME", "ERC_NAME"]

ACTION_NAME: str = "action"
#: DEAP registers the ephemeral class under this name; one name and one function everywhere.
ERC_NAME: str = "erc"
