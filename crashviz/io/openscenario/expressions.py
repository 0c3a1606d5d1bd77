"""Parameters and expressions of ASAM OpenSCENARIO 1.2, evaluated when an attribute is read.

A ``ParameterDeclaration`` names a parameter with or without a leading ``$`` (``name="owner"``
and ``name="$owner"`` declare the same parameter: the ASAM examples and scenariogeneration write
the ``$``, esmini accepts both). An attribute value ``$owner`` is a reference; ``${...}`` is an
expression in the standard's grammar (OpenSCENARIO 1.2, section "Expressions"):

- numbers (``12``, ``1.5e3``), parameter references ``$name``, the constants ``true``/``false``;
- unary ``-`` and ``not``; binary ``*  /  %``, ``+  -``, comparisons ``<  <=  >  >=  ==  !=``,
  ``and``, ``or`` (lowest), with parentheses;
- the functions ``round floor ceil sqrt pow sin cos tan asin acos atan sign abs max min``.

Booleans are 1 and 0 in arithmetic; ``round`` rounds half away from zero; a result is written
back as the shortest exact text (``repr``).

Scopes nest: every element that holds ``ParameterDeclarations`` opens one for itself and its
children. Values are resolved lazily: only the attributes crashviz reads are ever evaluated, so
an expression crashviz cannot evaluate in an element it ignores (e.g. a ``Condition`` name) does
no harm.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field

__all__ = ["ExpressionError", "Scope", "declared_name", "evaluate", "number_text", "resolve"]


class ExpressionError(ValueError):
    """A parameter reference or expression that cannot be resolved; the message is one line."""


def number_text(x: float) -> str:
    """A float as exact text (shortest repr, no ``-0.0``, ``INF`` for infinities)."""
    x = float(x)
    if math.isinf(x):
        return "INF" if x > 0 else "-INF"
    return repr(x + 0.0)  # + 0.0: no "-0.0"


def _round(x: float) -> float:
    return float(math.floor(abs(x) + 0.5)) * (1.0 if x >= 0 else -1.0)


_FUNCS: dict[str, tuple[int, Callable[..., float]]] = {
    "round": (1, _round),
    "floor": (1, lambda x: float(math.floor(x))),
    "ceil": (1, lambda x: float(math.ceil(x))),
    "sqrt": (1, math.sqrt),
    "pow": (2, math.pow),
    "sin": (1, math.sin),
    "cos": (1, math.cos),
    "tan": (1, math.tan),
    "asin": (1, math.asin),
    "acos": (1, math.acos),
    "atan": (1, math.atan),
    "sign": (1, lambda x: float((x > 0) - (x < 0))),
    "abs": (1, abs),
    "max": (2, max),
    "min": (2, min),
}

_TOKEN = re.compile(
    r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<par>\$[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*)|(?P<op><=|>=|==|!=|[-+*/%()<>,]))"
)

# binding powers of the binary operators (higher binds tighter)
_BINARY: dict[str, tuple[int, Callable[[float, float], float]]] = {
    "or": (1, lambda a, b: float(bool(a) or bool(b))),
    "and": (2, lambda a, b: float(bool(a) and bool(b))),
    "==": (3, lambda a, b: float(a == b)),
    "!=": (3, lambda a, b: float(a != b)),
    "<": (4, lambda a, b: float(a < b)),
    "<=": (4, lambda a, b: float(a <= b)),
    ">": (4, lambda a, b: float(a > b)),
    ">=": (4, lambda a, b: float(a >= b)),
    "+": (5, lambda a, b: a + b),
    "-": (5, lambda a, b: a - b),
    "*": (6, lambda a, b: a * b),
    "/": (6, lambda a, b: a / b),
    "%": (6, math.fmod),
}


def _tokens(text: str) -> list[str]:
    out, pos = [], 0
    text = text.rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            raise ExpressionError(f"unexpected {text[pos:].strip()[:12]!r}")
        out.append(m.group(m.lastgroup or 0))
        pos = m.end()
    return out


def evaluate(text: str, lookup: Callable[[str], str]) -> float:
    """The value of the expression ``text`` (without ``${`` ``}``); ``lookup(name)`` gives a
    parameter's resolved text. Raises :class:`ExpressionError`."""
    toks = _tokens(text)
    pos = 0

    def peek() -> str | None:
        return toks[pos] if pos < len(toks) else None

    def take(expected: str | None = None) -> str:
        nonlocal pos
        tok = peek()
        if tok is None or (expected is not None and tok != expected):
            raise ExpressionError(f"expected {expected or 'a value'}, got {tok or 'the end'}")
        pos += 1
        return tok

    def number(tok: str, what: str) -> float:
        if tok in ("true", "false"):
            return float(tok == "true")
        try:
            return float(tok)
        except ValueError:
            raise ExpressionError(f"{what} is not a number ({tok!r})") from None

    def atom() -> float:
        tok = take()
        if tok == "(":
            v = expr(0)
            take(")")
            return v
        if tok == "-":
            return -expr(7)
        if tok == "not":
            return float(not expr(7))
        if tok.startswith("$"):
            return number(lookup(tok[1:]), tok)
        if tok in _FUNCS:
            arity, fn = _FUNCS[tok]
            take("(")
            args = [expr(0)]
            while peek() == ",":
                take(",")
                args.append(expr(0))
            take(")")
            if len(args) != arity:
                raise ExpressionError(f"{tok} takes {arity} argument(s), got {len(args)}")
            return float(fn(*args))
        if tok in ("true", "false") or tok[0].isdigit() or tok[0] == ".":
            return number(tok, tok)
        raise ExpressionError(f"unknown name {tok!r}")

    def expr(min_power: int) -> float:
        left = atom()
        while (op := peek()) in _BINARY and _BINARY[op][0] > min_power:
            take()
            power, fn = _BINARY[op]
            right = expr(power)
            try:
                left = float(fn(left, right))
            except (ZeroDivisionError, ValueError, OverflowError) as exc:
                raise ExpressionError(f"{op}: {exc}") from None
        return left

    try:
        value = expr(0)
    except (ValueError, OverflowError) as exc:
        if isinstance(exc, ExpressionError):
            raise
        raise ExpressionError(str(exc)) from None
    if peek() is not None:
        raise ExpressionError(f"unexpected {peek()!r}")
    return value


@dataclass(eq=False)
class Scope:
    """Parameters in force at an element: its own declarations over its parent's.

    ``values`` maps a name (without ``$``) to its raw text; a raw value is resolved (it may
    itself be a reference or an expression) in the scope that declared it, when first read.
    """

    values: dict[str, str] = field(default_factory=dict)
    parent: Scope | None = None
    _cache: dict[str, str] = field(default_factory=dict)
    _busy: set[str] = field(default_factory=set)

    def declares(self, name: str) -> Scope | None:
        scope: Scope | None = self
        while scope is not None:
            if name in scope.values:
                return scope
            scope = scope.parent
        return None

    def lookup(self, name: str) -> str:
        owner = self.declares(name)
        if owner is None:
            raise ExpressionError(f"no parameter ${name} declared")
        if name not in owner._cache:
            if name in owner._busy:
                raise ExpressionError(f"parameter ${name} refers to itself")
            owner._busy.add(name)
            try:
                owner._cache[name] = resolve(owner.values[name], owner)
            finally:
                owner._busy.discard(name)
        return owner._cache[name]


def declared_name(raw: str) -> str:
    """A declaration's name without the optional leading ``$``."""
    return raw[1:] if raw.startswith("$") else raw


def resolve(value: str, scope: Scope) -> str:
    """An attribute's text with a reference ``$name`` or an expression ``${...}`` resolved."""
    if value.startswith("${") and value.endswith("}"):
        return number_text(evaluate(value[2:-1], scope.lookup))
    if value.startswith("$") and re.fullmatch(r"\$[A-Za-z_][A-Za-z0-9_]*", value):
        return scope.lookup(value[1:])
    return value
