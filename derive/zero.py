"""When is a derived expression zero? derive's identities, decided fast.

The identities derive proves (3.7), the plant solution, merged columns, are mostly
rational identities once function calls and roots are taken as atoms; where roots or
trigonometric identities must combine, a 50-digit evaluation decides; SymPy's cancel()
and simplify() come last.
"""

from __future__ import annotations

import random

import mpmath
import sympy as sp

__all__ = ["is_zero"]


def _atoms_as_symbols(expr: sp.Expr) -> sp.Expr:
    """``expr`` with every function call (sin(q), ...) and every fractional power base
    b**(1/n) replaced by a fresh symbol: a rational function. Zero there means zero for
    the real atoms; the converse may fail (an identity that needs sin^2 + cos^2 = 1)."""
    roots: dict[tuple, sp.Dummy] = {}
    calls: dict[sp.Expr, sp.Dummy] = {}
    for node in sp.preorder_traversal(expr):
        if isinstance(node, sp.Pow) and node.exp.is_Rational and not node.exp.is_integer:
            roots.setdefault((node.base, node.exp.q), sp.Dummy())
        elif isinstance(node, sp.Function) or (isinstance(node, sp.Pow) and not node.exp.is_Rational):
            calls.setdefault(node, sp.Dummy())  # sin(q), ..., and x**n with a symbolic n
    def atomize(e):
        if isinstance(e, sp.Pow) and e.exp.is_Rational and not e.exp.is_integer:
            return roots[(e.base, e.exp.q)] ** e.exp.p
        if isinstance(e, sp.Function) or (isinstance(e, sp.Pow) and not e.exp.is_Rational):
            return calls[e]
        if e.args:
            return e.func(*(atomize(a) for a in e.args))
        return e
    return atomize(expr)


def _vanishes_as_rational_function(expr: sp.Expr, points: int = 3, seed: int = 7) -> bool:
    """Whether a rational function is identically zero, by exact evaluation at random
    integer points in [2^40, 2^41) (rational arithmetic, no rounding): a nonzero rational
    function of degree d vanishes at such a point with probability at most d / 2^40, so
    three zeros leave a doubt below 1e-30 for any expression derive meets."""
    rng = random.Random(seed)
    symbols = sorted(expr.free_symbols, key=str)
    found = 0
    for _ in range(10 * points):
        value = expr.xreplace({s: sp.Integer(rng.randrange(2**40, 2**41)) for s in symbols})
        if value.has(sp.zoo, sp.nan, sp.oo) or not value.is_Rational:
            continue  # a denominator vanished there (or something did not evaluate): another point
        if value != 0:
            return False
        found += 1
        if found == points:
            return True
    return False


class _Unsupported(Exception):
    """A node _mp_value does not evaluate (a Piecewise, a comparison): evalf does."""


_MP_FUNCTIONS = {sp.sin: mpmath.sin, sp.cos: mpmath.cos, sp.tan: mpmath.tan, sp.asin: mpmath.asin,
                 sp.acos: mpmath.acos, sp.atan: mpmath.atan, sp.sinh: mpmath.sinh, sp.cosh: mpmath.cosh,
                 sp.tanh: mpmath.tanh, sp.exp: mpmath.exp, sp.log: mpmath.log, sp.Abs: abs}


def _mp_value(e, point: dict, memo: dict):
    """``e`` at ``point`` (symbol -> mpf) in mpmath arithmetic at the working precision,
    each distinct subexpression once (``memo``); principal branches as SymPy's evalf."""
    if e in memo:
        return memo[e]
    if e.is_Symbol:
        v = point[e]
    elif e.is_Integer:
        v = mpmath.mpf(int(e))
    elif e.is_Rational:
        v = mpmath.mpf(int(e.p)) / int(e.q)
    elif e.is_Float:
        v = mpmath.mpf(e)
    elif e is sp.pi:
        v = +mpmath.pi
    elif e is sp.E:
        v = mpmath.e()
    elif e.is_Add:
        v = mpmath.fsum(_mp_value(a, point, memo) for a in e.args)
    elif e.is_Mul:
        v = mpmath.fprod(_mp_value(a, point, memo) for a in e.args)
    elif e.is_Pow:
        base, ex = _mp_value(e.base, point, memo), e.exp
        v = base ** int(ex) if ex.is_Integer else mpmath.power(base, _mp_value(ex, point, memo))
    elif e.func in _MP_FUNCTIONS:
        v = _MP_FUNCTIONS[e.func](_mp_value(e.args[0], point, memo))
    elif e.func is sp.atan2:
        v = mpmath.atan2(_mp_value(e.args[0], point, memo), _mp_value(e.args[1], point, memo))
    else:
        raise _Unsupported(e.func)
    memo[e] = v
    return v


def _size_at(expr: sp.Expr, point: dict, digits: int):
    """(|expr|, sum of |terms|) at ``point``, evaluated with ``digits`` digits (complex
    values allowed: an analytic identity holds off the real domain too). The terms are
    evaluated in mpmath with 20 guard digits by walking the expression once (a four-link
    arm's identities in seconds, where SymPy's evalf per term took minutes); what that
    walk does not know (a Piecewise, atan2 of complex values) is left to evalf."""
    terms = sp.Add.make_args(sp.expand(expr, deep=False))
    try:
        with mpmath.workdps(digits + 20):
            at, memo = {s: mpmath.mpf(v) for s, v in point.items()}, dict[sp.Expr, object]()
            vals = [_mp_value(t, at, memo) for t in terms]
            return float(abs(mpmath.fsum(vals))), float(mpmath.fsum(abs(v) for v in vals))
    except (_Unsupported, TypeError, ValueError, ZeroDivisionError, RecursionError):
        pass
    vals = [t.evalf(digits, subs=point) for t in terms]  # summed at this precision, not in doubles
    return float(abs(sp.Add(*vals).evalf(digits))), float(sum(abs(complex(v)) for v in vals))


def _vanishes_numerically(expr: sp.Expr, points: int = 3, seed: int = 11):
    """True if zero to 1e-35 of the size of its terms at random points (50 digits), False
    if clearly not (1e-20), None if undecided."""
    rng = random.Random(seed)
    symbols = sorted(expr.free_symbols, key=str)
    for _ in range(points):
        point = {s: sp.Float(rng.uniform(0.5, 1.5), 50) for s in symbols}
        value, scale = _size_at(expr, point, 50)
        if value > 1e-20 * max(scale, 1e-300):
            return False
        if value > 1e-35 * max(scale, 1e-300):
            return None
    return True


def is_zero(expr: sp.Expr) -> bool:
    """Zero test for derive's identities, fastest first:

    1. with functions and roots as independent atoms the expression is a rational
       function; zero there is zero (exact evaluation at random integer points, a proof
       up to a probability below 1e-30); identities built by regrouping terms pass here;
    2. where roots or trigonometric identities must combine (sqrt(X)^2 = X, sin^2 + cos^2
       = 1), evaluation with 50 digits at random (possibly complex) points: zero to 1e-35
       of the terms' size is zero, above 1e-20 is not;
    3. cancel() and simplify() otherwise.
    """
    expr = sp.sympify(expr)
    if expr == 0 or _vanishes_as_rational_function(_atoms_as_symbols(expr)):
        return True
    numeric = _vanishes_numerically(expr)
    if numeric is not None:
        return numeric
    return sp.cancel(sp.expand(expr)) == 0 or sp.simplify(expr) == 0
