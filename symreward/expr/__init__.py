"""The expression language: primitive set, whitelist parser, evaluation, printing, sympy.

Expressions from users, files or the database are data: read them with :func:`parse_expr`, never
with eval/exec/sympify/``gp.compile``/``PrimitiveTree.from_string``. torch and sympy are imported
only inside the functions that need them.
"""

from __future__ import annotations

from .errors import ExprError
from .evaluate import compile_torch, evaluate_numpy, evaluate_torch
from .parser import MAX_DEPTH, MAX_LITERAL_CHARS, MAX_NODES, MAX_TEXT_LENGTH, parse_expr
from .primitives import EPS, MAX_ABS
from .printing import to_infix, to_latex, to_prefix, tree_dict, tree_text
from .pset import (CARTPOLE_VARIABLES, DIVISIONS, MANUAL_SHAPING, default_pset, gp_pset, make_pset,
                   reading_pset)
from .symbolic import SimplifiedExpr, simplify_tree, to_sympy
from .tree import tree_depth, tree_size, variables_used

__all__ = [
    "CARTPOLE_VARIABLES",
    "DIVISIONS",
    "EPS",
    "MANUAL_SHAPING",
    "MAX_ABS",
    "MAX_DEPTH",
    "MAX_LITERAL_CHARS",
    "MAX_NODES",
    "MAX_TEXT_LENGTH",
    "ExprError",
    "SimplifiedExpr",
    "compile_torch",
    "default_pset",
    "evaluate_numpy",
    "evaluate_torch",
    "gp_pset",
    "make_pset",
    "parse_expr",
    "reading_pset",
    "simplify_tree",
    "to_infix",
    "to_latex",
    "to_prefix",
    "to_sympy",
    "tree_depth",
    "tree_dict",
    "tree_size",
    "tree_text",
    "variables_used",
]
