"""When is a derived expression zero? derive's identities, decided fast.

The identities derive proves (3.7), the plant solution, merged columns, are mostly
rational identities once function calls and roots are taken as atoms; where roots or
trigonometric identities must combine, a 50-digit evaluation decides; SymPy's cancel()
and simplify() come last.
"""

from __future__ import annotations

import random
import warnings

import mpmath
import sympy as sp

__all__ = ["is_zero"]


def _atoms_as_symbols(expr: sp.Expr) -> sp.Expr:
    """``expr`` with every function call (sin(q), ...) and every fractional power base
    b**(1/n) replaced by a fresh symbol: a rational function. Zero there means zero for
    the real atoms; the converse may fail (an identity that needs sin^2 + cos^2 = 1)."""
    roots, calls = {}, {}
    for node in sp.preorder_traversal(expr):
        if isinstance(node, sp.Pow) and node.exp.is_Rational and not node.exp.is_integer:
            roots.setdefault((node.base, node.exp.q), sp.Dummy())
        elif isinstance(node, sp.Function) or isinstance(node, sp.Pow) and not node.exp.is_Rational:
            calls.setdefault(node, sp.Dummy())  # sin(q), ..., and x**n with a symbolic n
    def atomize(e):
        if isinstance(e, sp.Pow) and e.exp.is_Rational and not e.exp.is_integer:
            return roots[(e.base, e.exp.q)] ** e.exp.p
        if isinstance(e, sp.Function) or isinstance(e, sp.Pow) and not e.exp.is_Rational:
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


def _size_at(expr: sp.Expr, point: dict, digits: int):
    """(|expr|, sum of |terms|) at ``point``, evaluated with ``digits`` digits (complex
    values allowed: an analytic identity holds off the real domain too). The terms are
    evaluated by mpmath with 20 guard digits (lambdify: a four-link arm's identities in
    seconds, where SymPy's evalf took minutes); a term mpmath cannot evaluate (a
    comparison of complex values) falls back to evalf."""
    terms = sp.Add.make_args(sp.expand(expr, deep=False))
    symbols = sorted(point, key=str)
    try:
        with mpmath.workdps(digits + 20), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f = sp.lambdify(symbols, list(terms), "mpmath")
            vals = [mpmath.mpmathify(v) for v in f(*(mpmath.mpf(point[s]) for s in symbols))]
            total = abs(mpmath.fsum(vals))
            return float(total), float(mpmath.fsum(abs(v) for v in vals))
    except (TypeError, ValueError, ZeroDivisionError, NameError, AttributeError):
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
