"""Read-only helpers over DEAP prefix trees: node kinds, size, depth, bottom-up folds.

Everything here is iterative (no recursion), so arbitrarily deep trees from DEAP's operators
cannot overflow the Python stack.
"""

from __future__ import annotations

import numbers
from typing import Callable, Sequence, TypeVar

from deap import gp

from .primitives import PRIMITIVES

T = TypeVar("T")


def node_kind(node: object) -> tuple[str, object]:
    """Classify a tree node: ``("op", name)``, ``("var", name)`` or ``("const", number)``."""
    if isinstance(node, gp.Primitive):
        if node.name not in PRIMITIVES or PRIMITIVES[node.name][0] != node.arity:
            raise ValueError(f"unknown primitive {node.name!r} with arity {node.arity}")
        return "op", node.name
    if isinstance(node, gp.Terminal):
        value = node.value
        if isinstance(value, str):
            return "var", value
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            return "const", value
    raise ValueError(f"unsupported tree node {node!r}")


def fold(
    tree: Sequence[object],
    leaf: Callable[[str, object], T],
    op: Callable[[str, list[T]], T],
) -> T:
    """Combine a prefix tree bottom-up without recursion.

    ``leaf(kind, value)`` maps a terminal ("var"/"const"); ``op(name, children)`` combines the
    already-folded children of a primitive, in argument order.
    """
    if len(tree) == 0:
        raise ValueError("empty tree")
    stack: list[T] = []
    for node in reversed(tree):
        kind, value = node_kind(node)
        if kind == "op":
            arity = PRIMITIVES[value][0]
            if len(stack) < arity:
                raise ValueError("malformed prefix tree")
            args = [stack.pop() for _ in range(arity)]
            stack.append(op(value, args))
        else:
            stack.append(leaf(kind, value))
    if len(stack) != 1:
        raise ValueError("malformed prefix tree")
    return stack[0]


def tree_size(tree: Sequence[object]) -> int:
    """Number of nodes."""
    return len(tree)


def tree_depth(tree: Sequence[object]) -> int:
    """Height as in DEAP (``PrimitiveTree.height``): a single terminal has depth 0."""
    return fold(tree, lambda kind, value: 0, lambda name, children: 1 + max(children))


def variables_used(tree: Sequence[object]) -> tuple[str, ...]:
    """Variable names that occur in the tree, in first-occurrence (prefix) order."""
    seen: dict[str, None] = {}
    for node in tree:
        kind, value = node_kind(node)
        if kind == "var":
            seen.setdefault(str(value), None)
    return tuple(seen)
