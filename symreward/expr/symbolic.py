"""sympy conversion and time-boxed simplification.

Trees map node by node onto sympy objects (``sympify`` is never used). ``sympy.simplify`` can run
for a very long time, so :func:`simplify_tree` runs it in a forked child process that is killed
at the deadline. sympy treats ``div``/``pow`` as plain division/power, which differ from the
protected operators near 0 and on overflow, so a simplified form is kept only when, read back as
a tree, it gives the same outputs as the original on fixed probe states.
The thesis's ``adiv(a, b)`` maps exactly onto ``a / (|b| + eps)``, with ``eps`` a positive
symbol (LaTeX ``\\varepsilon``) that stands for :data:`~.primitives.EPS` and is written back as
that constant, or as ``adiv`` again where a denominator keeps the form ``|b| + eps``.
sympy is imported inside functions so ``import symreward.expr`` stays light.
"""

from __future__ import annotations

import hashlib
import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from .errors import ExprError
from .evaluate import evaluate_numpy
from .parser import parse_expr
from .primitives import EPS, MAX_ABS
from .printing import format_number, to_infix, to_latex, to_prefix
from .pset import ACTION_NAME, ANY_DIVISION, make_pset
from .tree import fold, tree_depth, tree_size, variables_used

if TYPE_CHECKING:
    import sympy

N_PROBES: int = 256
PROBE_SEED: int = 20_260_101
#: Half-widths of the uniform probe ranges (CartPole termination bounds, typical velocities).
PROBE_SCALE: Mapping[str, float] = MappingProxyType({"x": 2.4, "v": 3.0, "theta": 0.2095, "omega": 3.5})
DEFAULT_SCALE: float = 2.0
#: log10 of the smallest probe magnitude, relative to the variable's scale
SMALL_DECADES: float = -6.0
RTOL: float = 1e-6
ATOL: float = 1e-9
#: Significant digits of the constants of a simplified form (sympy's arithmetic leaves float
#: noise such as 0.52 - 0.5 = 0.020000000000000018); the stored trees keep their constants.
SHOWN_DIGITS: int = 12
#: name of the sympy symbol standing for adiv's EPS (sympy prints it as \\varepsilon)
EPS_SYMBOL: str = "varepsilon"


def eps_symbol() -> "sympy.Symbol":
    """The positive sympy symbol that stands for :data:`~.primitives.EPS` in ``adiv``."""
    import sympy

    return sympy.Symbol(EPS_SYMBOL, positive=True)


@dataclass(frozen=True)
class SimplifiedExpr:
    """Display forms of a tree and its simplification.

    ``simplified`` is the infix text of the simplified form (readable by ``parse_expr``), or None
    when simplification timed out, failed, produced something outside the expression language, or
    disagreed with the tree on the probe states. ``latex`` is the simplified form's LaTeX when
    kept, otherwise the tree's own LaTeX. ``status``: "ok", "timeout", "disagrees",
    "unsupported" or "error".
    """

    prefix: str
    infix: str
    size: int
    depth: int
    simplified: str | None
    latex: str
    agrees: bool
    simplified_prefix: str | None = None
    status: str = "ok"


def to_sympy(tree: Sequence[object], *, evaluate: bool = False) -> "sympy.Expr":
    """The tree as a sympy expression (variables are real symbols; div -> a/b, pow -> a**b,
    adiv -> a/(|b| + eps), eps being :func:`eps_symbol`; sin, cos, tanh, exp, min and max as
    sympy's; log(a) -> log(|a|)).

    With ``evaluate=False`` (default) the expression mirrors the tree node for node and nothing
    is computed, so any tree converts instantly. ``evaluate=True`` lets sympy canonicalise while
    building, which can be slow on adversarial trees (``9**9**9``); use :func:`simplify_tree`.
    """
    import sympy

    ev = evaluate

    def leaf(kind: str, value: Any) -> sympy.Expr:
        if kind == "var":
            return sympy.Symbol(str(value), real=True)
        return sympy.Integer(value) if isinstance(value, int) else sympy.Float(float(value))

    def op(name: str, ch: list[sympy.Expr]) -> sympy.Expr:
        if name == "add":
            return sympy.Add(ch[0], ch[1], evaluate=ev)
        if name == "sub":
            return sympy.Add(ch[0], sympy.Mul(sympy.Integer(-1), ch[1], evaluate=ev), evaluate=ev)
        if name == "mul":
            return sympy.Mul(ch[0], ch[1], evaluate=ev)
        if name == "div":
            return sympy.Mul(ch[0], sympy.Pow(ch[1], sympy.Integer(-1), evaluate=ev), evaluate=ev)
        if name == "adiv":
            den = sympy.Add(sympy.Abs(ch[1], evaluate=ev), eps_symbol(), evaluate=ev)
            return sympy.Mul(ch[0], sympy.Pow(den, sympy.Integer(-1), evaluate=ev), evaluate=ev)
        if name == "pow":
            return sympy.Pow(ch[0], ch[1], evaluate=ev)
        if name == "neg":
            return sympy.Mul(sympy.Integer(-1), ch[0], evaluate=ev)
        if name in _SYMPY_UNARY:
            return getattr(sympy, _SYMPY_UNARY[name])(ch[0], evaluate=ev)
        if name == "log":  # the protected log: of the magnitude (its floor at EPS aside)
            return sympy.log(sympy.Abs(ch[0], evaluate=ev), evaluate=ev)
        if name in ("min", "max"):
            return (sympy.Min if name == "min" else sympy.Max)(ch[0], ch[1], evaluate=ev)
        return sympy.Abs(ch[0], evaluate=ev)

    return fold(tree, leaf, op)


#: The extended language's functions that map one to one onto sympy's (exp: up to its
#: saturation at MAX_ABS, which the probe check of a simplification sees).
_SYMPY_UNARY = MappingProxyType({"sin": "sin", "cos": "cos", "tanh": "tanh", "exp": "exp"})


class _Unsupported(Exception):
    pass


def sympy_to_prefix(expr: "sympy.Basic", variables: Sequence[str]) -> str:
    """Write a sympy expression back in DEAP prefix form, using only our primitives.

    Raises ``_Unsupported`` for anything outside the language (Piecewise, sign, zoo, ...).
    A quotient by ``|b| + eps`` is written ``adiv(., b)``; any other ``eps`` becomes ``EPS``.
    """
    return _PrefixWriter(variables).conv(expr)


def _number(value: float | int) -> str:
    """A constant of a simplified form, as our prefix text shows it."""
    if not np.isfinite(value) or abs(value) > MAX_ABS:
        raise _Unsupported(f"constant {value!r}")
    if isinstance(value, float):  # sympy's float noise (0.020000000000000018) is not shown
        value = float(f"{value:.{SHOWN_DIGITS}g}")
    return format_number(value)


def _chain(name: str, items: list[str]) -> str:
    """``items`` folded left by the binary primitive ``name``: ``name(name(a, b), c)``."""
    out = items[0]
    for it in items[1:]:
        out = f"{name}({out}, {it})"
    return out


class _PrefixWriter:
    """The conversion of :func:`sympy_to_prefix`: :meth:`conv` tries the kinds of node in a
    fixed order and hands each to its own method."""

    def __init__(self, variables: Sequence[str]) -> None:
        import sympy

        self.sympy = sympy
        self.allowed = set(variables)
        self.eps = eps_symbol()

    def conv(self, e: "sympy.Basic") -> str:
        """The prefix text of ``e``."""
        sympy = self.sympy
        if e == self.eps:
            return _number(EPS)
        if e.is_Symbol:
            if e.name not in self.allowed:
                raise _Unsupported(f"symbol {e.name}")
            return e.name
        if e.is_Integer:
            return _number(int(e))
        if e.is_Rational:
            return f"div({_number(int(e.p))}, {_number(int(e.q))})"
        if e.is_Float or isinstance(e, sympy.NumberSymbol):
            return _number(float(e))
        if e.is_Add:
            return self._add(e)
        if e.is_Mul:
            return self._mul(e)
        if e.is_Pow:
            return self._pow(e)
        if isinstance(e, sympy.Abs):
            return f"abs({self.conv(e.args[0])})"
        for ours, theirs in _SYMPY_UNARY.items():
            if isinstance(e, getattr(sympy, theirs)):
                return f"{ours}({self.conv(e.args[0])})"
        if isinstance(e, sympy.log) and len(e.args) == 1:
            return self._log(e.args[0])
        if isinstance(e, (sympy.Min, sympy.Max)):
            return _chain("min" if isinstance(e, sympy.Min) else "max",
                          [self.conv(a) for a in e.args])
        raise _Unsupported(type(e).__name__)

    def _adiv_operand(self, den: "sympy.Basic") -> "sympy.Basic | None":
        """``b`` when ``den`` is ``|b| + eps``, else None."""
        eps = self.eps
        if den.is_Add and len(den.args) == 2 and eps in den.args:
            other = den.args[0] if den.args[1] == eps else den.args[1]
            if isinstance(other, self.sympy.Abs):
                return other.args[0]
        return None

    def _add(self, e: "sympy.Add") -> str:
        """A sum: constants first, then positive terms, then negative ones ("1 - a - b")."""
        terms = sorted(e.as_ordered_terms(),
                       key=lambda t: (bool(t.could_extract_minus_sign()), not t.is_number))
        out = self.conv(terms[0])
        for t in terms[1:]:
            if t.could_extract_minus_sign():
                out = f"sub({out}, {self.conv(-t)})"
            else:
                out = f"add({out}, {self.conv(t)})"
        return out

    def _mul(self, e: "sympy.Mul") -> str:
        """A product: numerator factors, then a ``div`` by the denominator's, then one ``adiv``
        per ``|b| + eps`` denominator, negated as a whole where the coefficient is negative."""
        coeff, factors = e.as_coeff_mul()
        negative = coeff.is_negative
        coeff = -coeff if negative else coeff
        num_items: list[str] = []
        den_items: list[str] = []
        adiv_items: list[str] = []
        if coeff != 1:
            if coeff.is_Rational and not coeff.is_Integer:
                if coeff.p != 1:
                    num_items.append(_number(int(coeff.p)))
                den_items.append(_number(int(coeff.q)))
            else:
                num_items.append(self.conv(coeff))
        for f in factors:
            if f.is_Pow and f.exp == -1 and self._adiv_operand(f.base) is not None:
                adiv_items.append(self.conv(self._adiv_operand(f.base)))
            elif f.is_Pow and f.exp.is_number and f.exp.is_negative:
                den_items.append(self.conv(self.sympy.Pow(f.base, -f.exp)))
            else:
                num_items.append(self.conv(f))
        out = _chain("mul", num_items) if num_items else "1"
        if den_items:
            out = f"div({out}, {_chain('mul', den_items)})"
        for b in adiv_items:
            out = f"adiv({out}, {b})"
        return f"neg({out})" if negative else out

    def _pow(self, e: "sympy.Pow") -> str:
        """A power: ``adiv(1, b)`` of ``1 / (|b| + eps)``, ``div(1, .)`` of a negative exponent."""
        base, exp = e.as_base_exp()
        if exp == -1 and self._adiv_operand(base) is not None:
            return f"adiv(1, {self.conv(self._adiv_operand(base))})"
        if exp.is_number and exp.is_negative:
            inner = self.conv(base) if exp == -1 else self.conv(self.sympy.Pow(base, -exp))
            return f"div(1, {inner})"
        return f"pow({self.conv(base)}, {self.conv(exp)})"

    def _log(self, arg: "sympy.Basic") -> str:
        """``log(arg)``, where it is our protected log (of the magnitude)."""
        if isinstance(arg, self.sympy.Abs):  # log|a| is ours exactly (its floor aside)
            return f"log({self.conv(arg.args[0])})"
        if arg.is_nonnegative:  # log a = log|a| where a >= 0 (0: both at the floor)
            return f"log({self.conv(arg)})"
        raise _Unsupported("log of a value that may be negative")


def _pset_for(variables: Sequence[str]):
    """A reading set (both divisions) over ``variables``: a simplified form may need ``div``
    where sympy merged an ``adiv`` denominator into a general quotient."""
    states = [v for v in variables if v != ACTION_NAME]
    return make_pset(states, with_action=ACTION_NAME in variables, division=ANY_DIVISION)


def _simplify_job(prefix: str, variables: list[str]) -> dict[str, Any]:
    """Runs in the child: parse, simplify, write back. Returns a JSON-able dict."""
    import sympy

    tree = parse_expr(prefix, _pset_for(variables))
    simp = sympy.simplify(to_sympy(tree, evaluate=True))
    try:
        out = sympy_to_prefix(simp, variables)
    except _Unsupported as exc:
        return {"status": "unsupported", "detail": str(exc)}
    return {"status": "ok", "prefix": out, "latex": sympy.latex(simp)}


def _child_write(fd: int, prefix: str, variables: list[str]) -> None:
    try:
        result = _simplify_job(prefix, variables)
    except BaseException as exc:  # noqa: BLE001 - report any failure to the parent
        result = {"status": "error", "detail": f"{type(exc).__name__}: {exc}"[:500]}
    data = json.dumps(result).encode()
    while data:
        data = data[os.write(fd, data):]


def _run_forked(prefix: str, variables: list[str], timeout_s: float) -> dict[str, Any] | None:
    """Run the job in a forked child; None on timeout (the child is killed)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        try:
            os.close(r)
            _child_write(w, prefix, variables)
        finally:
            os._exit(0)
    os.close(w)
    chunks: list[bytes] = []
    finished = False
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not select.select([r], [], [], remaining)[0]:
                break
            chunk = os.read(r, 1 << 16)
            if not chunk:
                finished = True
                break
            chunks.append(chunk)
    finally:
        os.close(r)
        if not finished:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        os.waitpid(pid, 0)
    if not finished:
        return None
    try:
        return json.loads(b"".join(chunks))
    except ValueError:
        return {"status": "error", "detail": "bad reply from child"}


def _worker_main() -> None:  # pragma: no cover - used where os.fork is missing
    job = json.loads(sys.stdin.read())
    try:
        result = _simplify_job(job["prefix"], job["variables"])
    except BaseException as exc:  # noqa: BLE001
        result = {"status": "error", "detail": f"{type(exc).__name__}: {exc}"[:500]}
    sys.stdout.write(json.dumps(result))


def _run_subprocess(prefix: str, variables: list[str], timeout_s: float) -> dict[str, Any] | None:  # pragma: no cover
    code = "from symreward.expr.symbolic import _worker_main; _worker_main()"
    try:
        done = subprocess.run([sys.executable, "-c", code], input=json.dumps(
            {"prefix": prefix, "variables": variables}), capture_output=True, text=True,
            timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired:
        return None
    try:
        return json.loads(done.stdout)
    except ValueError:
        return {"status": "error", "detail": done.stderr[-500:]}


def _name_rng(name: str) -> np.random.Generator:
    """A generator seeded by (PROBE_SEED, ``name``) only: sha256, not ``hash()``, which is salted."""
    digest = hashlib.sha256(name.encode("utf-8")).digest()
    words = [int.from_bytes(digest[i:i + 4], "little") for i in range(0, 16, 4)]
    return np.random.default_rng([PROBE_SEED, *words])


def _probe_column(name: str, n: int) -> np.ndarray:
    """(n,) probe values of one variable: uniform on +-scale, except on a name-chosen half of the
    rows, where the magnitude is log-uniform in [10**SMALL_DECADES * scale, scale].

    The small magnitudes reach the regions where the protected operators saturate (``div`` by
    almost 0, ``pow`` of a small base with a negative exponent), where sympy's identities such as
    ``1 / a**b == a**-b`` stop holding; uniform probes alone almost never get there.
    """
    rng = _name_rng(name)
    scale = PROBE_SCALE.get(name, DEFAULT_SCALE)
    uniform = rng.uniform(-1.0, 1.0, n)
    small = np.sign(uniform) * 10.0 ** rng.uniform(SMALL_DECADES, 0.0, n)
    return np.where(rng.random(n) < 0.5, small, uniform) * scale


def probe_states(variables: Sequence[str], *, n: int = N_PROBES) -> tuple[np.ndarray, np.ndarray]:
    """Fixed probe set: states (n, len(state vars)) (see :func:`_probe_column`), actions (n,)
    in {0, 1}.

    Each column is a function of its variable's name (and ``n``) alone, so a variable takes the
    same probe values whichever other variables are listed and in whatever order: agreement of
    two trees does not depend on the variable list, as long as it covers the variables they use.
    """
    names = [v for v in variables if v != ACTION_NAME]
    cols = [_probe_column(v, n) for v in names]
    states = np.stack(cols, axis=1) if cols else np.zeros((n, 0))
    return states, _name_rng(ACTION_NAME).integers(0, 2, n).astype(np.float64)


def trees_agree(a: Sequence[object], b: Sequence[object], variables: Sequence[str]) -> bool:
    """Whether two trees give the same outputs (rtol 1e-6, atol 1e-9) on the probe states.

    ``variables`` must cover the variables of both trees; any such list gives the same answer.
    """
    pset = _pset_for(variables)
    states, actions = probe_states(variables)
    ya = evaluate_numpy(a, states, actions, pset=pset)
    yb = evaluate_numpy(b, states, actions, pset=pset)
    return bool(np.allclose(ya, yb, rtol=RTOL, atol=ATOL))


def simplify_tree(tree: Sequence[object], *, timeout_s: float = 2.0) -> SimplifiedExpr:
    """Simplify with sympy under a hard time limit; keep the result only if it agrees.

    The child process doing the work is killed after ``timeout_s`` seconds.
    """
    prefix, infix = to_prefix(tree), to_infix(tree)
    size, depth = tree_size(tree), tree_depth(tree)
    variables = list(variables_used(tree))
    base = dict(prefix=prefix, infix=infix, size=size, depth=depth)

    def fallback(status: str) -> SimplifiedExpr:
        return SimplifiedExpr(**base, simplified=None, latex=to_latex(tree), agrees=False, status=status)

    import sympy  # noqa: F401 - imported once here so forked children start with it loaded

    runner = _run_forked if hasattr(os, "fork") else _run_subprocess
    reply = runner(prefix, variables, float(timeout_s))
    if reply is None:
        return fallback("timeout")
    if reply.get("status") != "ok":
        return fallback(str(reply.get("status", "error")))
    pset = _pset_for(variables)
    try:
        simple = parse_expr(reply["prefix"], pset)
    except ExprError:
        return fallback("unsupported")
    text = to_infix(simple)
    # what is reported is the text, so the text's own reading must be the tree that was checked
    try:
        if parse_expr(text, pset) != simple:
            return fallback("error")
    except ExprError:
        return fallback("error")
    if not trees_agree(tree, simple, variables):
        return fallback("disagrees")
    return SimplifiedExpr(**base, simplified=text, latex=str(reply["latex"]), agrees=True,
                          simplified_prefix=to_prefix(simple), status="ok")
