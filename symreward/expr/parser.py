"""Whitelist parser: DEAP prefix form and infix form into one ``gp.PrimitiveTree``.

A hand-written tokenizer and recursive-descent parser; nothing is evaluated, folded or imported.
Grammar (Python precedence; ``**`` is right-associative and binds tighter than unary minus)::

    expr  := term (('+' | '-') term)*
    term  := unary (('*' | '/') unary)*
    unary := ('-' | '+') unary | power
    power := atom ('**' unary)?
    atom  := NUMBER | VARIABLE | FUNCTION '(' expr (',' expr)* ')' | '(' expr ')'

``-`` directly before a number is part of the number (``-0.5`` is one constant) unless the number
is the base of ``**`` (``-2 ** 2`` is ``neg(pow(2, 2))``, as in Python). Limits below bound the
work done on any input.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from deap import gp

from .errors import ExprError
from .primitives import MAX_ABS, PRIMITIVES
from .pset import constant_node, pset_primitives, reading_pset
from .variables import Vocabulary

MAX_TEXT_LENGTH: int = 100_000
MAX_NODES: int = 10_000
MAX_DEPTH: int = 64  # tree height
#: bracket/operator nesting: the infix form of a tree needs at most 2 levels per tree level
MAX_NESTING: int = 2 * MAX_DEPTH + 1
MAX_LITERAL_CHARS: int = 32

_INFIX = {"+": "add", "-": "sub", "*": "mul", "/": "div", "**": "pow"}
_NUMBER = re.compile(r"(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_SPACE = " \t\r\n"
_DIGITS = "0123456789"
_DIGITS_NONEMPTY = tuple(_DIGITS)
_ALLOWED_CHARS = "numbers, names, + - * / ** ( ) , and spaces"


@dataclass(frozen=True)
class _Tok:
    kind: str  # "num", "name", "op", "end"
    text: str
    pos: int


@dataclass
class _Node:
    node: object
    children: list[_Node] = field(default_factory=list)
    height: int = 0


class _Lexer:
    def __init__(self, text: str) -> None:
        self.text = text
        self.i = 0
        self.buf: list[_Tok] = []

    def _scan(self) -> _Tok:
        text, i = self.text, self.i
        while i < len(text) and text[i] in _SPACE:
            i += 1
        if i >= len(text):
            self.i = i
            return _Tok("end", "", i)
        c = text[i]
        if c in _DIGITS or (c == "." and text[i + 1 : i + 2] in _DIGITS_NONEMPTY):
            m = _NUMBER.match(text, i)
            assert m is not None
            tok = _Tok("num", m.group(), i)
        elif c.isascii() and (c.isalpha() or c == "_"):
            m = _NAME.match(text, i)
            assert m is not None
            tok = _Tok("name", m.group(), i)
        elif text.startswith("**", i):
            tok = _Tok("op", "**", i)
        elif c in "+-*/(),":
            tok = _Tok("op", c, i)
        elif c == "^":
            raise ExprError(f"'^' at position {i} is not allowed; write powers as a ** b or pow(a, b)",
                            position=i)
        else:
            raise ExprError(f"character {c!r} at position {i} is not allowed; allowed: {_ALLOWED_CHARS}",
                            position=i)
        self.i = i + len(tok.text)
        return tok

    def peek(self, k: int = 0) -> _Tok:
        while len(self.buf) <= k:
            self.buf.append(self._scan())
        return self.buf[k]

    def next(self) -> _Tok:
        tok = self.peek()
        self.buf.pop(0)
        return tok


def _describe(tok: _Tok) -> str:
    return "the end of the input" if tok.kind == "end" else repr(tok.text)


class _Parser:
    def __init__(self, text: str, pset: gp.PrimitiveSet) -> None:
        self.lex = _Lexer(text)
        self.pset = pset
        self.variables = list(pset.arguments)
        self.functions = pset_primitives(pset)
        self.nodes = 0
        self.nesting = 0

    # -- helpers -----------------------------------------------------------------------------
    def _allowed_names(self) -> str:
        funcs = ", ".join(f"{n}/{PRIMITIVES[n][0]}" for n in self.functions)
        _, _, env = getattr(self.pset, "symreward_name", "").partition(":")  # "symreward:<env>" outside CartPole
        whose = f" (of {env})" if env else ""
        return f"variables{whose}: {', '.join(self.variables) or '(none)'}; functions: {funcs}"

    def _make(self, node: object, children: list[_Node], pos: int) -> _Node:
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise ExprError(f"expression has more than {MAX_NODES} nodes (at position {pos})", position=pos)
        height = 1 + max(c.height for c in children) if children else 0
        if height > MAX_DEPTH:
            raise ExprError(f"expression is deeper than {MAX_DEPTH} levels at position {pos}", position=pos)
        return _Node(node, children, height)

    def _op(self, name: str, children: list[_Node], pos: int) -> _Node:
        if name not in self.functions:
            raise ExprError(f"function {name!r} at position {pos} is not in this primitive set; "
                            f"allowed {self._allowed_names()}", position=pos)
        return self._make(self.pset.mapping[name], children, pos)

    def _enter(self, pos: int) -> None:
        self.nesting += 1
        if self.nesting > MAX_NESTING:
            raise ExprError(f"expression is nested deeper than {MAX_NESTING} levels at position {pos}",
                            position=pos)

    def _expect(self, text: str, what: str) -> _Tok:
        tok = self.lex.next()
        if tok.kind != "op" or tok.text != text:
            raise ExprError(f"at position {tok.pos}: expected {what}, found {_describe(tok)}", position=tok.pos)
        return tok

    def _number(self, tok: _Tok, negative: bool) -> _Node:
        if len(tok.text) > MAX_LITERAL_CHARS:
            raise ExprError(f"number at position {tok.pos} has {len(tok.text)} characters; "
                            f"at most {MAX_LITERAL_CHARS} allowed", position=tok.pos)
        is_int = not any(ch in tok.text for ch in ".eE")
        value: float | int = int(tok.text) if is_int else float(tok.text)
        if not abs(value) <= MAX_ABS:  # also catches overflow to inf
            raise ExprError(f"number {tok.text} at position {tok.pos} is too large; "
                            f"constants must have magnitude at most {int(MAX_ABS)}", position=tok.pos)
        if negative:
            value = -value
        return self._make(constant_node(value, self.pset), [], tok.pos)

    # -- grammar -----------------------------------------------------------------------------
    def expr(self) -> _Node:
        self._enter(self.lex.peek().pos)
        left = self.term()
        while (tok := self.lex.peek()).kind == "op" and tok.text in ("+", "-"):
            self.lex.next()
            left = self._op(_INFIX[tok.text], [left, self.term()], tok.pos)
        self.nesting -= 1
        return left

    def term(self) -> _Node:
        left = self.unary()
        while (tok := self.lex.peek()).kind == "op" and tok.text in ("*", "/"):
            self.lex.next()
            left = self._op(_INFIX[tok.text], [left, self.unary()], tok.pos)
        return left

    def unary(self) -> _Node:
        tok = self.lex.peek()
        if tok.kind == "op" and tok.text in ("-", "+"):
            self.lex.next()
            nxt, after = self.lex.peek(), self.lex.peek(1)
            if tok.text == "-" and nxt.kind == "num" and not (after.kind == "op" and after.text == "**"):
                self.lex.next()
                return self._number(nxt, negative=True)
            self._enter(tok.pos)
            operand = self.unary()
            self.nesting -= 1
            return operand if tok.text == "+" else self._op("neg", [operand], tok.pos)
        return self.power()

    def power(self) -> _Node:
        base = self.atom()
        tok = self.lex.peek()
        if tok.kind == "op" and tok.text == "**":
            self.lex.next()
            self._enter(tok.pos)
            exponent = self.unary()
            self.nesting -= 1
            return self._op("pow", [base, exponent], tok.pos)
        return base

    def atom(self) -> _Node:
        tok = self.lex.next()
        if tok.kind == "num":
            return self._number(tok, negative=False)
        if tok.kind == "name":
            return self._name(tok)
        if tok.kind == "op" and tok.text == "(":
            inner = self.expr()
            self._expect(")", f"')' to close '(' at position {tok.pos}")
            return inner
        found = "end of input" if tok.kind == "end" else repr(tok.text)
        raise ExprError(f"unexpected {found} at position {tok.pos}; "
                        "expected a number, a name or '('", position=tok.pos)

    def _name(self, tok: _Tok) -> _Node:
        name = tok.text
        is_call = self.lex.peek().kind == "op" and self.lex.peek().text == "("
        if name in PRIMITIVES:
            arity = PRIMITIVES[name][0]
            if not is_call:
                args = ", ".join("abc"[:arity])
                raise ExprError(f"{name!r} at position {tok.pos} is a function; call it as "
                                f"{name}({args})", position=tok.pos)
            open_tok = self.lex.next()
            args_nodes = [self.expr()]
            while (sep := self.lex.peek()).kind == "op" and sep.text == ",":
                self.lex.next()
                if len(args_nodes) >= arity:
                    raise ExprError(f"{name!r} at position {tok.pos} takes {arity} argument"
                                    f"{'s' if arity > 1 else ''}; found more at position {sep.pos}",
                                    position=sep.pos)
                args_nodes.append(self.expr())
            close = self.lex.peek()
            if len(args_nodes) < arity:
                raise ExprError(f"{name!r} at position {tok.pos} takes {arity} arguments, got "
                                f"{len(args_nodes)} (at position {close.pos})", position=close.pos)
            self._expect(")", f"')' to close the call at position {open_tok.pos}")
            return self._op(name, args_nodes, tok.pos)
        if name in self.variables:
            if is_call:
                raise ExprError(f"{name!r} at position {tok.pos} is a variable, not a function",
                                position=tok.pos)
            return self._make(self.pset.mapping[name], [], tok.pos)
        raise ExprError(f"unknown name {name!r} at position {tok.pos}; allowed {self._allowed_names()}",
                        position=tok.pos)

    def parse(self) -> _Node:
        if self.lex.peek().kind == "end":
            raise ExprError("empty expression at position 0; expected a number, a name or '('", position=0)
        root = self.expr()
        tok = self.lex.peek()
        if tok.kind != "end":
            raise ExprError(f"unexpected {_describe(tok)} at position {tok.pos} after a complete "
                            "expression; expected an operator (+ - * / **) or the end", position=tok.pos)
        return root


def _flatten(root: _Node) -> list[object]:
    out: list[object] = []
    stack = [root]
    while stack:
        n = stack.pop()
        out.append(n.node)
        stack.extend(reversed(n.children))
    return out


def parse_expr(text: str, pset: gp.PrimitiveSet | None = None, *, env: Vocabulary | None = None
               ) -> gp.PrimitiveTree:
    """Parse prefix (``sub(1, div(x, 2))``) or infix (``1 - x/2``) text into a tree of ``pset``.

    ``pset`` defaults to :func:`~.pset.reading_pset` (every primitive, both divisions); pass the
    GP's set to refuse functions it does not offer (the error names the allowed ones). Numbers
    become constants of the pset's ephemeral class, so parsed trees compare equal to generated
    ones. Raises :class:`ExprError` (naming the position and what is allowed) for anything
    outside the grammar or the size limits. ``env`` (an environment's spec, not its name; only
    without ``pset``) reads with that environment's variables (:func:`~.pset.reading_pset`).
    """
    if not isinstance(text, str):
        raise ExprError(f"expression must be a string, got {type(text).__name__}")
    if len(text) > MAX_TEXT_LENGTH:
        raise ExprError(f"expression is {len(text)} characters long; at most {MAX_TEXT_LENGTH} allowed")
    if pset is None:
        pset = reading_pset(env=env)
    elif env is not None:
        raise ValueError("parse_expr: pass pset or env, not both")
    try:
        root = _Parser(text, pset).parse()
    except RecursionError:  # only reachable when called with little stack left
        raise ExprError("expression is nested too deeply for the remaining stack") from None
    return gp.PrimitiveTree(_flatten(root))
