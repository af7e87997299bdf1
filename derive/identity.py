"""The identity (3.7) proved for a regressor before anything is written.

Phi . theta* == H H_p^-1 [F - C_p - G_p] + C + G, per force component: the columns use
nothing the controller does not know; the identity holds symbolically, for every
combination of switch values (in the opaque form, J and J' as symbols: then for every
J(q)), with every entry finite there; and numerically at random points near the
defaults. Any failure is an error naming the mechanism: a wrong regressor is never
written.
"""

from __future__ import annotations

import itertools
import random

import sympy as sp

from derive.mechanism import F, Mechanism, q, qdot
from derive.regressor import NotLinearInParameters, Regressor, zero_for_the_jacobian
from derive.zero import is_zero

__all__ = ["check_identity", "verify"]


def verify(mech: Mechanism, reg: Regressor, points: int = 20, seed: int = 0,
           symbolic: bool = True) -> None:
    """Refuse a regressor that does not satisfy (3.7), symbolically (unless the caller
    proved it already) and at random points."""
    ranges = {q: mech.q_range or (-1.2, 1.2)}
    check_identity(mech, reg.names, reg.theta, [(c,) for c in reg.Phi], (reg.target,),
                   [(c,) for c in reg.Phi_opaque], (reg.target_opaque,), dict(reg.back),
                   {q, qdot, F}, ranges, points, seed, symbolic)


def check_identity(mech, names, theta, Phi, target, Phi_opaque, target_opaque, back, state, ranges,
                   points=20, seed=0, symbolic=True) -> None:
    """(3.7) per component: the columns ``Phi`` (tuples of components) use nothing the
    controller does not know; Phi . theta* == target symbolically (unless ``symbolic`` is
    False: the caller proved it), for every combination of switch values (in the opaque
    form), and numerically at random points near the defaults with each coordinate in
    ``ranges`` (symbol -> (low, high); others in [-2, 2])."""
    if len(set(names)) != len(names):
        raise RuntimeError(f"{mech.name}: two parameter groups share a name")
    allowed = set(state) | set(mech.known) | (set(mech.switch_symbols) - set(mech.unknown_switches))
    for name, col in zip(names, Phi, strict=True):
        leak = set().union(*(c.free_symbols for c in col)) - allowed
        if leak:
            raise RuntimeError(f"{mech.name}: the column of {name} uses {leak}, unknown to the controller")
    lhs = [sp.Add(*(c[i] * t for c, t in zip(Phi, theta, strict=True))) for i in range(len(target))]
    if symbolic:
        for left, right in zip(lhs, target, strict=True):
            if not is_zero(left - right):
                raise RuntimeError(f"{mech.name}: Phi . theta* differs from (3.7) by {left - right}")
    _check_switch_values(mech, names, theta, Phi, Phi_opaque, target_opaque, back)
    rng = random.Random(seed)
    symbols = sorted(set().union(*(e.free_symbols for e in (*lhs, *target))), key=str)
    lhs_f = sp.lambdify(symbols, lhs, "math")
    rhs_f = sp.lambdify(symbols, list(target), "math")
    switches = set(mech.switch_symbols)
    checked = 0
    for _ in range(10 * points):
        # near the defaults, on the operating range: where the mechanism is defined
        vals = {s: float(rng.randint(0, 1)) if s in switches else
                mech.defaults[str(s)] * rng.uniform(0.8, 1.2) if str(s) in mech.defaults else
                rng.uniform(*ranges[s]) if s in ranges else rng.uniform(-2.0, 2.0) for s in symbols}
        try:
            got, want = lhs_f(*vals.values()), rhs_f(*vals.values())
        except (ValueError, ZeroDivisionError, OverflowError):
            continue  # outside the domain of some function: another point
        if any(abs(a - b) > 1e-10 * max(1.0, abs(b)) for a, b in zip(got, want, strict=True)):
            raise RuntimeError(f"{mech.name}: (3.7) fails numerically at {vals}")
        checked += 1
        if checked == points:
            return
    raise RuntimeError(f"{mech.name}: (3.7) could be evaluated at only {checked} of {10 * points} random points")


def _check_switch_values(mech, names, theta, Phi, Phi_opaque, target_opaque, back) -> None:
    """Every combination of switch values in {0, 1}: each theta* entry and each column is
    finite, and (3.7) holds with the values substituted (a switch divided out of a group
    would pass the symbolic check for a free switch symbol and fail here). The identity is
    checked in the opaque form (J, J' as symbols): it then holds for every J(q)."""
    switches = mech.switch_symbols
    bad = (sp.zoo, sp.oo, -sp.oo, sp.nan)
    for values in itertools.product((0, 1), repeat=len(switches)):
        sub = dict(zip(switches, map(sp.Integer, values), strict=True))
        where = ", ".join(f"{k} = {v}" for k, v in sub.items())
        for kind, exprs in (("parameter group", [(t,) for t in theta]), ("regressor column of", Phi)):
            for name, e in zip(names, exprs, strict=True):
                # only an entry holding a switch can become infinite when it is set
                if any(c.has(*bad) or (c.free_symbols & set(switches) and sp.cancel(c.xreplace(sub)).has(*bad))
                       for c in e):
                    raise NotLinearInParameters(
                        f"{mech.source or mech.name}: {kind} {name} is not finite where {where}")
        for i, want in enumerate(target_opaque):
            lhs = sp.Add(*(c[i].xreplace(sub) * t.xreplace(sub) for c, t in zip(Phi_opaque, theta, strict=True)))
            if not zero_for_the_jacobian(lhs - want.xreplace(sub), back):
                raise RuntimeError(f"{mech.name}: Phi . theta* differs from (3.7) where {where}")
