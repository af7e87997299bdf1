"""Cubic Hermite tools for locating guard crossings between solver outputs (numpy only).

Between two points where the state X and its rate f(X) are known, the cubic Hermite
interpolant is accurate to O(h^4); this is how SUNDIALS' own root finding works (on
its interpolating polynomial). Here it serves two purposes: to suspect a crossing *and
return* inside an interval where the guard has the same sign at both ends, and to find
the crossing time and state inside a short interval without integrating again.
"""

from __future__ import annotations

import math

import numpy as np

_U = np.linspace(0.0, 1.0, 65)


def hermite(u, y0, y1, d0, d1, h):
    """Cubic Hermite interpolant at fractions ``u`` of an interval of length ``h``.

    ``y0, y1`` are values at the ends and ``d0, d1`` their time derivatives; arrays
    broadcast with ``u`` along the first axis.
    """
    u = np.asarray(u, float)
    u2, u3 = u * u, u * u * u
    return ((2 * u3 - 3 * u2 + 1) * y0 + (u3 - 2 * u2 + u) * h * d0
            + (-2 * u3 + 3 * u2) * y1 + (u3 - u2) * h * d1)


def on_new_side(g, mode):
    """True where guard value ``g`` disagrees with switch value ``mode`` (1 iff g > 0)."""
    return (np.asarray(g) > 0) != (np.asarray(mode) > 0.5)


def _cubic(g0, g1, r0, r1, h):
    """Coefficients (a, b, c, d) of the Hermite cubic a u^3 + b u^2 + c u + d."""
    a = 2 * g0 + h * r0 - 2 * g1 + h * r1
    b = -3 * g0 - 2 * h * r0 + 3 * g1 - h * r1
    return a, b, h * r0, g0


def suspect_intervals(g, r, h, mode):
    """Intervals whose Hermite interpolant of g visits the other side.

    ``g, r``: guard values and rates at n + 1 points, shape (n_switch, n + 1); ``h``: the
    n interval lengths; ``mode``: switch values, shape (n_switch,). Returns (n,) bools.
    The interpolant's extremes inside an interval are at its ends or at the roots of its
    derivative, so checking those points is exact (an end on the other side counts).
    """
    side = mode[:, None] > 0.5
    hit = np.any(((g[:, :-1] > 0) != side) | ((g[:, 1:] > 0) != side), axis=0)
    # The g-part of the interpolant stays between g0 and g1 and the rate part is at most
    # (4/27) h (|r0| + |r1|): intervals farther than that from the guard cannot cross.
    near = np.minimum(np.abs(g[:, :-1]), np.abs(g[:, 1:])) <= (4 / 27) * h * (np.abs(r[:, :-1]) + np.abs(r[:, 1:]))
    if not np.any(near):
        return hit
    a, b, c, d = _cubic(g[:, :-1], g[:, 1:], r[:, :-1], r[:, 1:], h)
    # p'(u) = 3a u^2 + 2b u + c
    A, B, C = 3 * a, 2 * b, c
    disc = B * B - 4 * A * C
    sq = np.sqrt(np.where(disc > 0, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        u1 = np.where(A != 0, (-B - sq) / (2 * A), np.where(B != 0, -C / B, -1.0))
        u2 = np.where(A != 0, (-B + sq) / (2 * A), -1.0)
    for u in (u1, u2):
        inside = (disc >= 0) & (u > 0) & (u < 1)
        p = ((a * u + b) * u + c) * u + d
        hit |= np.any(inside & ((p > 0) != side), axis=0)
    return hit


def first_crossing(g0, g1, r0, r1, h, mode):
    """Fraction u in (0, 1] where the Hermite interpolant of g first reaches the new side.

    The first bracket is found on a 64-point sample; in it the crossing is the real root
    of the cubic (to round-off; the caller steps forward from there until the guard of
    the interpolated state is on the new side). Returns None if the interpolant never
    gets there.
    """
    p = hermite(_U, g0, g1, r0, r1, h)
    hit = np.nonzero(on_new_side(p, mode))[0]
    if len(hit) == 0:
        return None
    lo, hi = _U[hit[0] - 1], _U[hit[0]]
    roots = np.roots(_cubic(g0, g1, r0, r1, h))
    inside = [z.real for z in roots if abs(z.imag) <= 1e-9 and lo - 1e-9 <= z.real <= hi]
    return min(inside) if inside else hi


def first_positive_root(a, b, c):
    """Smallest tau > 0 with a tau^2 + b tau + c = 0, or None."""
    if a == 0:
        return -c / b if b and -c / b > 0 else None
    disc = b * b - 4 * a * c
    if disc < 0:
        return None
    sq = math.sqrt(disc)
    q = -0.5 * (b + math.copysign(sq, b))  # stable quadratic formula
    roots = [z for z in ((q / a), (c / q if q else -b / a)) if z > 0]
    return min(roots) if roots else None
