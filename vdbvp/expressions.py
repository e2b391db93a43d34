"""Safe evaluation of numeric expressions such as ``2*pi/3`` (CLI and YAML values).

Everything is bounded before it is computed: the text length, the number of
elements, integer literals (at most 20 digits) and every intermediate value
(floats, checked for overflow after each operation, so ``9**9**9`` is refused
at once instead of hanging).

Besides the float, an expression is kept as ``q*pi + rest`` with ``q`` an exact
rational and ``rest`` a float. Where pi enters linearly (``2*pi/3 + 2*pi*10**9``)
``q`` carries it, so that a periodic parameter can drop whole periods exactly
(:meth:`Number.reduced`); elsewhere (``sin(pi/3)``, ``pi**2``) q is 0.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass
from fractions import Fraction

from .errors import VdbvpError

MAX_LENGTH = 200          # characters of one expression
MAX_ELEMENTS = 100        # AST nodes of one expression
MAX_DIGITS = 20           # of an integer literal
MAX_BITS = 4096           # of the exact rational multiple of pi before it becomes a float

_NAMES = {"pi": (Fraction(1), 0.0), "tau": (Fraction(2), 0.0), "e": (Fraction(0), math.e)}
_FUNCS = {"sqrt": math.sqrt, "sin": math.sin, "cos": math.cos, "tan": math.tan,
          "asin": math.asin, "acos": math.acos, "atan": math.atan, "exp": math.exp,
          "log": math.log}
_HELP = ("allowed: numbers such as 0.5, 1e-3, 2E+2, .5, the operators + - * / ** and "
         "parentheses, pi, tau, e, " + ", ".join(_FUNCS))


class ExpressionError(VdbvpError, ValueError):
    """A value is not a number or an allowed arithmetic expression."""


@dataclass(frozen=True)
class Number:
    """A finite value: ``value`` is its ordinary float evaluation, and
    ``value == q*pi + rest`` up to rounding, with ``q`` exact."""

    value: float
    q: Fraction = Fraction(0)
    rest: float = 0.0

    def reduced(self, period: float) -> float:
        """The value with whole multiples of ``period`` removed exactly from its pi part,
        when ``period`` is a rational multiple of pi (e.g. 2*pi); the remainder (and
        a value with no exact pi part) is left for ``Periodic.wrap``."""
        r = _pi_ratio(period)
        if r is None or 0 <= self.q < r:
            return self.value
        q = self.q - r * math.floor(self.q / r)
        return float(q) * math.pi + self.rest


def _pi_ratio(period) -> Fraction | None:
    """``r`` with ``period == r*pi`` (to rounding), for small denominators; else None."""
    if isinstance(period, bool) or not isinstance(period, (int, float)) or not period > 0 \
            or not math.isfinite(period):
        return None
    r = Fraction(period / math.pi).limit_denominator(1000)
    return r if r > 0 and abs(float(r) * math.pi - period) <= 4e-16 * period else None


def evaluate(text: str | float | int) -> float:
    """A finite float from a number or an arithmetic expression in pi, e, sqrt, sin, ...

    Raises :class:`ExpressionError` (a ValueError) saying what is allowed.
    """
    return parse_number(text).value


def parse_number(text: str | float | int) -> Number:
    """The :class:`Number` of a number or an expression; see the module docstring."""
    if isinstance(text, bool):
        raise ExpressionError(f"{text!r} is not a number")
    if isinstance(text, int):
        return _from_int(text, repr(text))
    if isinstance(text, float):
        return Number(_finite(text, repr(text)), Fraction(0), text)
    if not isinstance(text, str):
        raise ExpressionError(f"{text!r} is not a number")
    src = text.strip()
    if not src:
        raise ExpressionError("an empty value is not a number")
    if len(src) > MAX_LENGTH:
        raise ExpressionError(f"an expression of {len(src)} characters is too long "
                              f"(at most {MAX_LENGTH})")
    try:
        tree = ast.parse(src, mode="eval")
    except (SyntaxError, ValueError, MemoryError, RecursionError):
        raise ExpressionError(f"{text!r} is not a number or an arithmetic expression such "
                              f"as 2*pi/3 ({_HELP})") from None
    if sum(1 for _ in ast.walk(tree)) > MAX_ELEMENTS:
        raise ExpressionError(f"{text!r} has more than {MAX_ELEMENTS} elements")
    return _Evaluator(text).number(tree.body)


def _finite(x: float, text: str) -> float:
    if not math.isfinite(x):
        raise ExpressionError(f"{text!r} is not a finite number")
    return x


def _from_int(n: int, text: str) -> Number:
    digits = len(str(abs(n))) if abs(n) < 10 ** (MAX_DIGITS + 1) else MAX_DIGITS + 1
    if digits > MAX_DIGITS:
        raise ExpressionError(f"{text[:24]}... is an integer of more than {MAX_DIGITS} digits; "
                              "write it as a float, e.g. 1.5e30")
    return Number(float(n), Fraction(0), float(n))


class _Evaluator:
    """Walks the AST once; every result is checked before it is used further."""

    def __init__(self, text: str):
        self.text = text

    def fail(self, why: str):
        raise ExpressionError(f"{self.text!r}: {why}")

    def not_a_number(self, why: str):
        raise ExpressionError(f"{self.text!r} is not a number or an arithmetic expression "
                              f"such as 2*pi/3: {why} ({_HELP})")

    def check(self, x) -> float:
        if isinstance(x, complex) or not math.isfinite(x):
            self.fail("a value in it is not a finite real number (too large, or undefined)")
        return float(x)

    def number(self, node) -> Number:
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                self.not_a_number(f"{v!r} is not a number")
            return _from_int(v, repr(v)) if isinstance(v, int) else \
                Number(self.check(v), Fraction(0), v)
        if isinstance(node, ast.Name):
            if node.id not in _NAMES:
                self.not_a_number(f"unknown name {node.id!r}")
            q, rest = _NAMES[node.id]
            return Number(q * math.pi + rest if q else rest, q, rest)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.UAdd, ast.USub)):
            a = self.number(node.operand)
            if isinstance(node.op, ast.UAdd):
                return a
            return Number(-a.value, -a.q, -a.rest)
        if isinstance(node, ast.BinOp):
            return self.binop(node)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in _FUNCS and len(node.args) == 1 and not node.keywords:
            a = self.number(node.args[0])
            try:
                v = _FUNCS[node.func.id](a.value)
            except (ValueError, OverflowError):
                self.fail(f"{node.func.id}({a.value:g}) is not defined or too large")
            return _plain(self.check(v))
        self.not_a_number("unsupported element")

    def binop(self, node) -> Number:
        a, b = self.number(node.left), self.number(node.right)
        op = type(node.op)
        try:
            if op is ast.Add or op is ast.Sub:
                s = 1 if op is ast.Add else -1
                v = self.check(a.value + s * b.value)
                return self.exact(v, a.q + s * b.q, a.rest + s * b.rest)
            if op is ast.Mult:
                v = self.check(a.value * b.value)
                if b.q == 0:
                    a, b = b, a                  # the pure number first
                if a.q == 0:
                    return self.exact(v, b.q * Fraction(a.rest), self.check(a.rest * b.rest))
                return _plain(v)
            if op is ast.Div:
                v = self.check(a.value / b.value)
                if b.q == 0:
                    return self.exact(v, a.q / Fraction(b.rest), self.check(a.rest / b.rest))
                return _plain(v)
            if op is ast.Pow:
                return _plain(self.check(math.pow(a.value, b.value)))
        except ExpressionError:
            raise
        except ZeroDivisionError:
            self.fail("division by zero")
        except (OverflowError, ValueError):
            self.fail("a power in it is too large or not a real number")
        self.not_a_number("unsupported operator")

    def exact(self, v: float, q: Fraction, rest: float) -> Number:
        if max(q.numerator.bit_length(), q.denominator.bit_length()) > MAX_BITS:
            return _plain(v)
        return Number(v, q, self.check(rest))


def _plain(v: float) -> Number:
    """A value whose multiples of pi, if any, are only known in floats."""
    return Number(v, Fraction(0), v)
