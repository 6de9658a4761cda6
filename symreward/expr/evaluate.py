"""Vectorised evaluation of trees over batches of states (numpy and torch).

Work is per node, never per element: a tree of n nodes costs n array operations on (N,) arrays.
Variable values are sanitised (NaN -> 0, +-inf -> +-MAX_ABS, clipped) before use, and every
operator is protected (definitions in :mod:`.primitives`), so outputs are always finite.
torch is imported inside the functions that need it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
from deap import gp

from . import primitives as P
from .pset import ACTION_NAME, default_pset, state_variables
from .tree import fold, node_kind, tree_depth

#: deeper trees are interpreted iteratively by compile_torch (closures recurse per level)
MAX_CLOSURE_DEPTH: int = 200

if TYPE_CHECKING:
    import torch


def _column_index(tree: Sequence[object], pset: gp.PrimitiveSet) -> dict[str, int]:
    """Map each variable used by ``tree`` to its state column (-1 for the action)."""
    cols = {name: i for i, name in enumerate(state_variables(pset))}
    out: dict[str, int] = {}
    for node in tree:
        kind, value = node_kind(node)
        if kind != "var":
            continue
        if value == ACTION_NAME:
            out[ACTION_NAME] = -1
        elif value in cols:
            out[str(value)] = cols[str(value)]
        else:
            raise ValueError(f"tree uses variable {value!r}, which is not one of the state variables "
                             f"{state_variables(pset)}; pass the matching pset")
    return out


def _check_states(shape: tuple[int, ...], pset: gp.PrimitiveSet) -> int:
    n_vars = len(state_variables(pset))
    if len(shape) != 2 or shape[1] != n_vars:
        raise ValueError(f"states must have shape (N, {n_vars}) for variables "
                         f"{state_variables(pset)}, got {tuple(shape)}")
    return int(shape[0])


def evaluate_numpy(
    tree: Sequence[object],
    states: np.ndarray,
    actions: np.ndarray | None = None,
    *,
    pset: gp.PrimitiveSet | None = None,
) -> np.ndarray:
    """Evaluate ``tree`` on every row of ``states``.

    states: (N, n_vars) float, columns in the pset's variable order (CartPole: x, v, theta, omega).
    actions: (N,) numbers, required when the tree uses ``action``.
    Returns (N,) float64, finite, within [-MAX_ABS, MAX_ABS].
    """
    pset = default_pset() if pset is None else pset
    states = np.asarray(states)
    n = _check_states(states.shape, pset)
    index = _column_index(tree, pset)
    columns: dict[str, np.ndarray] = {}
    for name, col in index.items():
        if col >= 0:
            columns[name] = P.sanitize(states[:, col])
        else:
            if actions is None:
                raise ValueError("the tree uses 'action' but no actions were given")
            acts = np.asarray(actions).reshape(-1)
            if acts.shape[0] != n:
                raise ValueError(f"actions must have shape ({n},), got {np.shape(actions)}")
            columns[name] = P.sanitize(acts)

    def leaf(kind: str, value: object) -> np.ndarray:
        if kind == "var":
            return columns[str(value)]
        return P.sanitize(float(value))  # type: ignore[arg-type]

    out = fold(tree, leaf, lambda name, ch: P.PRIMITIVES[name][2](*ch))
    return np.broadcast_to(out, (n,)).astype(np.float64, copy=True)


#: A compiled subtree: fn(cols, meta) -> tensor, with meta = (dtype, device) of the call.
_TorchFn = Callable[[dict, tuple], "torch.Tensor"]
#: A folded item of :func:`_closure_root`: the subtree's function and whether it is constant.
_Item = tuple[_TorchFn, bool]


def _cached(fn: _TorchFn) -> _TorchFn:
    """Variable-free subtree: compute once per (dtype, device)."""
    cache: dict[tuple, torch.Tensor] = {}

    def cached(cols: dict, meta: tuple) -> torch.Tensor:
        if meta not in cache:
            cache[meta] = fn(cols, meta)
        return cache[meta]

    return cached


def _leaf_closure(kind: str, value: object) -> _Item:
    """A leaf of :func:`_closure_root`: a variable's column, or a constant computed once."""
    import torch

    from . import _torch_ops as T

    if kind == "var":
        name = str(value)
        return (lambda cols, meta: cols[name]), False
    v = float(value)  # type: ignore[arg-type]
    return _cached(lambda cols, meta: T.sanitize(torch.tensor(v, dtype=meta[0], device=meta[1]))), True


def _op_closure(name: str, ch: list[_Item]) -> _Item:
    """An operator node of :func:`_closure_root`: its kernel over its children (cached when all
    of them are constant)."""
    from . import _torch_ops as T

    kernel = T.KERNELS[name]
    if len(ch) == 1:
        a = ch[0][0]
        fn = lambda cols, meta: kernel(a(cols, meta))  # noqa: E731
    else:
        a, b = ch[0][0], ch[1][0]
        fn = lambda cols, meta: kernel(a(cols, meta), b(cols, meta))  # noqa: E731
    if not all(c[1] for c in ch):
        return fn, False
    return _cached(fn), True


def _closure_root(tree: Sequence[object]) -> _TorchFn:
    """``tree`` resolved once into nested closures (one per node)."""
    root, _ = fold(tree, _leaf_closure, _op_closure)
    return root


def _iterative_root(tree: Sequence[object]) -> _TorchFn:
    """``tree`` interpreted at every call (for trees too deep for nested closures, which would
    recurse once per level)."""
    import torch

    from . import _torch_ops as T

    def root(cols: dict, meta: tuple) -> torch.Tensor:
        def leaf_value(kind: str, value: object) -> torch.Tensor:
            if kind == "var":
                return cols[str(value)]
            return T.sanitize(torch.tensor(float(value), dtype=meta[0], device=meta[1]))  # type: ignore[arg-type]

        return fold(tree, leaf_value, lambda name, ch: T.KERNELS[name](*ch))

    return root


def _torch_columns(index: dict[str, int], states: "torch.Tensor",
                   actions: "torch.Tensor | None") -> dict[str, "torch.Tensor"]:
    """The sanitised columns of the variables in ``index`` (:func:`_column_index`): states'
    columns, the action from ``actions`` (N,) in the dtype and device of ``states``."""
    from . import _torch_ops as T

    n = states.shape[0]
    cols: dict[str, torch.Tensor] = {}
    for name, col in index.items():
        if col >= 0:
            cols[name] = T.sanitize(states[:, col])
        else:
            if actions is None:
                raise ValueError("the tree uses 'action' but no actions were given")
            acts = actions.reshape(-1)
            if acts.shape[0] != n:
                raise ValueError(f"actions must have shape ({n},), got {tuple(actions.shape)}")
            cols[name] = T.sanitize(acts.to(device=states.device, dtype=states.dtype))
    return cols


def compile_torch(
    tree: Sequence[object], pset: gp.PrimitiveSet | None = None
) -> Callable[["torch.Tensor", "torch.Tensor | None"], "torch.Tensor"]:
    """Build a torch function ``f(states, actions=None) -> (N,)`` from a validated tree.

    The tree is resolved once into nested closures (variable columns, kernels); subtrees without
    variables are computed once per dtype/device and cached. Same semantics as
    :func:`evaluate_torch`: states (N, n_vars) floating tensor; actions (N,) when the tree uses
    ``action``; output (N,) with the dtype and device of ``states``.
    """
    import torch

    pset = default_pset() if pset is None else pset
    index = _column_index(tree, pset)
    n_vars = len(state_variables(pset))
    root = _closure_root(tree) if tree_depth(tree) <= MAX_CLOSURE_DEPTH else _iterative_root(tree)

    def run(states: torch.Tensor, actions: torch.Tensor | None = None) -> torch.Tensor:
        if not isinstance(states, torch.Tensor) or not states.is_floating_point():
            raise TypeError("states must be a floating-point torch.Tensor")
        if states.ndim != 2 or states.shape[1] != n_vars:
            raise ValueError(f"states must have shape (N, {n_vars}) for variables "
                             f"{state_variables(pset)}, got {tuple(states.shape)}")
        n = states.shape[0]
        out = root(_torch_columns(index, states, actions), (states.dtype, states.device))
        return out.expand(n).clone() if out.shape != (n,) else out

    return run


def evaluate_torch(
    tree: Sequence[object],
    states: "torch.Tensor",
    actions: "torch.Tensor | None" = None,
    *,
    pset: gp.PrimitiveSet | None = None,
) -> "torch.Tensor":
    """Evaluate ``tree`` on every row of ``states`` (torch; same definitions as numpy).

    states: (N, n_vars) floating tensor; actions: (N,) when the tree uses ``action``.
    Returns (N,) with the dtype and device of ``states``, finite, within [-MAX_ABS, MAX_ABS].
    """
    return compile_torch(tree, pset)(states, actions)
