"""Printers: DEAP prefix form, infix form (both read back by ``parse_expr``), LaTeX, text tree."""

from __future__ import annotations

import math
from typing import Sequence

from .tree import fold

# Precedence levels of the infix grammar (see parser.py).
_ADD, _MUL, _UNARY, _POW, _ATOM = 1, 2, 3, 4, 5
_BINARY = {"add": ("+", _ADD), "sub": ("-", _ADD), "mul": ("*", _MUL), "div": ("/", _MUL)}
_GREEK = {
    "alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "iota", "kappa", "lambda",
    "mu", "nu", "xi", "pi", "rho", "sigma", "tau", "upsilon", "phi", "chi", "psi", "omega",
}


def format_number(value: float | int) -> str:
    """Text of a constant that reads back to the same value (ints stay ints)."""
    if isinstance(value, int):
        return str(int(value))
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"non-finite constant {v!r} in tree")
    return repr(v)


def to_prefix(tree: Sequence[object]) -> str:
    """DEAP form, e.g. ``sub(1, div(x, 2.4))``; ``parse_expr`` reads it back to the same tree."""
    def leaf(kind: str, value: object) -> str:
        return str(value) if kind == "var" else format_number(value)  # type: ignore[arg-type]

    return fold(tree, leaf, lambda name, ch: f"{name}({', '.join(ch)})")


def _infix_leaf(kind: str, value: object) -> tuple[str, int, bool]:
    if kind == "var":
        return str(value), _ATOM, False
    text = format_number(value)  # type: ignore[arg-type]
    return text, (_UNARY if text.startswith("-") else _ATOM), True


def _infix_op(name: str, ch: list[tuple[str, int, bool]]) -> tuple[str, int, bool]:
    def wrap(c: tuple[str, int, bool], need: int) -> str:
        return c[0] if c[1] >= need else f"({c[0]})"

    if name in _BINARY:
        sym, prec = _BINARY[name]
        return f"{wrap(ch[0], prec)} {sym} {wrap(ch[1], prec + 1)}", prec, False
    if name == "pow":
        return f"{wrap(ch[0], _ATOM)} ** {wrap(ch[1], _UNARY)}", _POW, False
    if name == "adiv":  # no infix symbol: '/' always means the signed div
        return f"adiv({ch[0][0]}, {ch[1][0]})", _ATOM, False
    if name == "neg":
        text, prec, is_const = ch[0]
        # parentheses keep neg(2) apart from the constant -2, and avoid "--"
        inner = f"({text})" if is_const or prec < _UNARY or text.startswith("-") else text
        return f"-{inner}", _UNARY, False
    # abs and the extended language's functions: a call, as the parser reads it
    return f"{name}({', '.join(c[0] for c in ch)})", _ATOM, False


def to_infix(tree: Sequence[object]) -> str:
    """Infix form with Python operators, e.g. ``1 - (abs(theta / 0.2095) + abs(x / 2.4)) / 2``.

    Only necessary parentheses are written; ``parse_expr`` reads it back to the same tree.
    """
    return fold(tree, _infix_leaf, _infix_op)[0]


def _latex_name(name: str) -> str:
    if name in _GREEK:
        return "\\" + name
    if len(name) == 1:
        return name
    return "\\mathrm{" + name.replace("_", "\\_") + "}"


def _latex_number(value: float | int) -> str:
    text = format_number(value)
    if "e" in text:
        mant, exp = text.split("e")
        return f"{mant} \\cdot 10^{{{int(exp)}}}"
    return text


def _latex_leaf(kind: str, value: object) -> tuple[str, int]:
    if kind == "var":
        return _latex_name(str(value)), _ATOM
    text = _latex_number(value)  # type: ignore[arg-type]
    return text, (_UNARY if text.startswith("-") else _ATOM)


def _latex_op(name: str, ch: list[tuple[str, int]]) -> tuple[str, int]:
    def wrap(c: tuple[str, int], need: int) -> str:
        return c[0] if c[1] >= need else f"\\left({c[0]}\\right)"

    if name == "add":
        return f"{wrap(ch[0], _ADD)} + {wrap(ch[1], _ADD + 1)}", _ADD
    if name == "sub":
        return f"{wrap(ch[0], _ADD)} - {wrap(ch[1], _ADD + 1)}", _ADD
    if name == "mul":
        return f"{wrap(ch[0], _MUL)} \\cdot {wrap(ch[1], _MUL + 1)}", _MUL
    if name == "div":
        return f"\\frac{{{ch[0][0]}}}{{{ch[1][0]}}}", _ATOM
    if name == "adiv":
        return f"\\frac{{{ch[0][0]}}}{{\\left|{ch[1][0]}\\right| + \\varepsilon}}", _ATOM
    if name == "pow":
        return f"{{{wrap(ch[0], _ATOM)}}}^{{{ch[1][0]}}}", _POW
    if name == "neg":
        return f"-{wrap(ch[0], _POW)}", _UNARY
    if name == "log":  # the protected log is the log of the magnitude
        return f"\\log\\left|{ch[0][0]}\\right|", _ATOM
    if name in ("sin", "cos", "tanh", "exp", "min", "max"):
        return f"\\{name}\\left({', '.join(c[0] for c in ch)}\\right)", _ATOM
    return f"\\left|{ch[0][0]}\\right|", _ATOM


def to_latex(tree: Sequence[object]) -> str:
    """LaTeX of the tree as written (``div`` as a fraction, ``abs`` as bars, ``adiv(a, b)`` as
    ``a / (|b| + \\varepsilon)``); no simplification."""
    return fold(tree, _latex_leaf, _latex_op)[0]


def tree_text(tree: Sequence[object]) -> str:
    """An indented drawing of the tree, one node per line (``├──``/``└──`` connectors)."""
    def leaf(kind: str, value: object) -> list[str]:
        return [str(value) if kind == "var" else format_number(value)]  # type: ignore[arg-type]

    def op(name: str, ch: list[list[str]]) -> list[str]:
        lines = [name]
        for i, sub in enumerate(ch):
            last = i == len(ch) - 1
            lines.append(("└── " if last else "├── ") + sub[0])
            lines.extend(("    " if last else "│   ") + s for s in sub[1:])
        return lines

    return "\n".join(fold(tree, leaf, op))


def tree_dict(tree: Sequence[object]) -> dict[str, object]:
    """Nested ``{"name": str, "kind": "op"|"var"|"const", "children": [...]}`` view (for JSON)."""
    def leaf(kind: str, value: object) -> dict[str, object]:
        if kind == "var":
            return {"name": str(value), "kind": "var", "children": []}
        return {"name": format_number(value), "kind": "const", "value": value, "children": []}  # type: ignore[arg-type]

    return fold(tree, leaf, lambda name, ch: {"name": name, "kind": "op", "children": ch})


__all__ = ["format_number", "to_infix", "to_latex", "to_prefix", "tree_dict", "tree_text"]
