"""``symreward.Expression``: one shaping function as an object, from text or a store row.

>>> from symreward import Expression
>>> f = Expression("sub(1, abs(theta))")              # prefix or infix text, CartPole's variables
>>> f.variables
('x', 'v', 'theta', 'omega')
>>> float(f.to_numpy()(0.0, 0.0, 0.1, 0.0))           # one argument per variable (or keywords)
0.9
>>> f.to_sympy()                                     # doctest: +SKIP
1 - Abs(theta)

The text is data: it is read by the whitelist parser (:func:`symreward.expr.parse_expr`), never
evaluated as code. The callables compute the protected operators of
:mod:`symreward.expr.primitives` (finite for every input), exactly what training uses; the sympy
form is the plain mathematics (``div`` as ``/``, ``log(a)`` as ``log(|a|)``), equal to it away
from the protections.

It lives with the environments, above the expression language: it takes an environment's name
and reads with that environment's variables (:func:`symreward.envs.spec.env_spec`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from symreward.expr.errors import ExprError
from symreward.expr.names import ACTION_NAME

__all__ = ["Expression"]


def _env_of(env: Any) -> str | None:
    """A spec name other than CartPole's, or None (CartPole, or not given)."""
    if env is None:
        return None
    from symreward.envs.spec import env_name

    name = env_name(env)
    return None if name == "CartPole" else name


class Expression:
    """A shaping function of one environment's variables.

    Args:
        text: prefix (``sub(1, abs(theta))``) or infix (``1 - abs(theta)``) text.
        env: the environment whose variables it reads (a spec or a name :func:`symreward.envs.
            env_spec` knows; None: CartPole's ``x, v, theta, omega``). ``action`` is accepted
            too (the actions' column comes last).

    Raises:
        symreward.expr.ExprError: the text is not an expression of that environment.
    """

    def __init__(self, text: str, *, env: Any = None) -> None:
        from symreward.envs.spec import env_spec
        from symreward.expr.parser import parse_expr
        from symreward.expr.pset import reading_pset, state_variables

        self.env = _env_of(env)
        spec = None if self.env is None else env_spec(self.env)
        try:
            tree = parse_expr(text, reading_pset(env=spec))
            self._pset = reading_pset(env=spec)
        except ExprError as first:
            try:  # a tree over the action as well
                tree = parse_expr(text, reading_pset(with_action=True, env=spec))
                self._pset = reading_pset(with_action=True, env=spec)
            except ExprError:
                raise first from None
        self.tree = tree
        self.state_variables: tuple[str, ...] = state_variables(self._pset)
        from symreward.expr.tree import variables_used

        uses_action = ACTION_NAME in variables_used(tree)
        self.variables: tuple[str, ...] = self.state_variables + (
            (ACTION_NAME,) if uses_action else ())

    @classmethod
    def from_row(cls, row: Mapping[str, Any] | Any) -> Expression:
        """The expression of a stored evaluation: a row of :attr:`symreward.open_store(...)
        .evaluations` (a pandas Series or a dict with ``expr``; its ``env_spec`` or ``env``,
        where present, names the environment)."""
        get = row.get if hasattr(row, "get") else (lambda k, d=None: getattr(row, k, d))
        expr = get("expr")
        if not isinstance(expr, str):
            raise ExprError(f"the row has no expression text ('expr'), got {expr!r}")
        env = get("env_spec", None) or get("env", None)
        return cls(expr, env=env if isinstance(env, str) else None)

    # -- forms ---------------------------------------------------------------------------------
    @property
    def prefix(self) -> str:
        from symreward.expr.printing import to_prefix

        return to_prefix(self.tree)

    @property
    def infix(self) -> str:
        from symreward.expr.printing import to_infix

        return to_infix(self.tree)

    @property
    def latex(self) -> str:
        from symreward.expr.printing import to_latex

        return to_latex(self.tree)

    @property
    def size(self) -> int:
        return len(self.tree)

    @property
    def depth(self) -> int:
        from symreward.expr.tree import tree_depth

        return tree_depth(self.tree)

    def simplified(self, timeout_s: float = 2.0) -> str | None:
        """The time-boxed sympy simplification (:func:`symreward.expr.simplify_tree`), or None
        where it timed out, failed or disagreed with the tree."""
        from symreward.expr.symbolic import simplify_tree

        return simplify_tree(self.tree, timeout_s=timeout_s).simplified

    def __str__(self) -> str:
        return self.infix

    def __repr__(self) -> str:
        where = "" if self.env is None else f", env={self.env!r}"
        return f"Expression({self.prefix!r}{where})"

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, Expression) and other.prefix == self.prefix
                and other.env == self.env)

    def __hash__(self) -> int:
        return hash((self.prefix, self.env))

    # -- conversions ---------------------------------------------------------------------------
    def to_sympy(self, *, evaluate: bool = True) -> Any:
        """The sympy expression, in real symbols named like the variables (``div`` -> ``/``,
        ``adiv(a, b)`` -> ``a / (|b| + varepsilon)``, ``log(a)`` -> ``log(|a|)``). With
        ``evaluate`` sympy canonicalises while building; ``evaluate=False`` mirrors the tree
        node for node (instant on any tree; sympy's evaluation can take long on adversarial
        ones such as ``9 ** 9 ** 9``)."""
        from symreward.expr.symbolic import to_sympy

        return to_sympy(self.tree, evaluate=evaluate)

    def _bind(self, args: tuple[Any, ...], kwargs: Mapping[str, Any]) -> dict[str, Any]:
        """Positional and keyword arguments as variable -> value; variables the tree does not
        use may be left out (they count as 0)."""
        from symreward.expr.tree import variables_used

        if len(args) > len(self.variables):
            raise TypeError(f"takes at most {len(self.variables)} arguments "
                            f"({', '.join(self.variables)}), got {len(args)}")
        values = dict(zip(self.variables, args))
        for name, value in kwargs.items():
            if name not in self.variables:
                raise TypeError(f"unknown variable {name!r}; the variables are "
                                f"{', '.join(self.variables)}")
            if name in values:
                raise TypeError(f"variable {name!r} given twice")
            values[name] = value
        missing = [v for v in variables_used(self.tree) if v not in values]
        if missing:
            raise TypeError(f"missing the value of {', '.join(map(repr, missing))}")
        return values

    def to_numpy(self) -> Callable[..., np.ndarray]:
        """``f(x, v, theta, omega)`` (one argument per variable, positional or by name; arrays
        broadcast together, variables the tree does not use may be left out) -> float64 array
        of the broadcast shape: the protected operators, as training computes them."""
        from symreward.expr.evaluate import evaluate_numpy

        tree, pset, states_names = self.tree, self._pset, self.state_variables

        def f(*args: Any, **kwargs: Any) -> np.ndarray:
            values = self._bind(args, kwargs)
            arrays = np.broadcast_arrays(*[np.asarray(values.get(v, 0.0), dtype=np.float64)
                                           for v in self.variables])
            shape = arrays[0].shape if arrays else ()
            columns = [a.reshape(-1) for a in arrays]
            n = columns[0].size if columns else 1
            states = (np.stack(columns[:len(states_names)], axis=1) if states_names
                      else np.zeros((n, 0)))
            actions = columns[-1] if ACTION_NAME in self.variables else None
            return evaluate_numpy(tree, states, actions, pset=pset).reshape(shape)

        f.__name__ = "shaping"
        f.__doc__ = f"{self.infix} over ({', '.join(self.variables)})"
        return f

    def to_torch(self) -> Callable[..., Any]:
        """``f(x, v, theta, omega)`` over torch tensors (or numbers; positional or by name,
        broadcast together) -> a tensor of the broadcast shape, with the inputs' floating dtype
        and device (float32 for numbers): the compiled tree training runs
        (:func:`symreward.expr.compile_torch`)."""
        import torch

        from symreward.expr.evaluate import compile_torch

        run = compile_torch(self.tree, self._pset)
        states_names = self.state_variables

        def f(*args: Any, **kwargs: Any) -> Any:
            values = self._bind(args, kwargs)
            given = [values.get(v, 0.0) for v in self.variables]
            like = next((t for t in given if isinstance(t, torch.Tensor)), None)
            dtype = like.dtype if like is not None and like.is_floating_point() else (
                torch.get_default_dtype())
            device = like.device if like is not None else None
            tensors = torch.broadcast_tensors(*[torch.as_tensor(t, dtype=dtype, device=device)
                                                for t in given])
            shape = tensors[0].shape if tensors else torch.Size([])
            columns = [t.reshape(-1) for t in tensors]
            n = columns[0].numel() if columns else 1
            states = (torch.stack(columns[:len(states_names)], dim=1) if states_names
                      else torch.zeros((n, 0), dtype=dtype, device=device))
            actions = columns[-1] if ACTION_NAME in self.variables else None
            return run(states, actions).reshape(shape)

        f.__name__ = "shaping"
        f.__doc__ = f"{self.infix} over ({', '.join(self.variables)}), torch"
        return f
