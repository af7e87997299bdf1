"""The exact event sequence of a mass bouncing on a spring-damper under a constant force.

Under the non-adaptive law F = F_d exactly (paper note 10, docs/explanation/paper.md), so the passive mass obeys

    m x'' = F_d                                  for x <= L  (free flight),
    m x'' + b x' + k (x - L) = F_d               for x >  L  (contact),

a piecewise linear ODE with a closed-form solution in each phase. This module chains the
phases with no ODE solver: flight times from the quadratic, releases as the first root
of the closed-form damped oscillation (bracketed between its first extremes and bisected
to round-off). Used by the tests as an independent reference for event times.
"""

from __future__ import annotations

import math


def _bisect(f, lo, hi):
    """Root of f in [lo, hi] (f(lo) > 0 > f(hi)), to round-off."""
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if f(mid) > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def contact_phase(m, k, b, F_d, v_in):
    """(duration, exit speed < 0, deepest penetration) of a contact entered at speed
    v_in > 0, or None when the mass never leaves the spring. Underdamped contacts only."""
    sigma, w0sq = b / (2 * m), k / m
    wd = math.sqrt(w0sq - sigma**2)
    y0 = -F_d / k                      # x - x_eq at the wall
    A, B = y0, (v_in + sigma * y0) / wd

    def y(t):
        return math.exp(-sigma * t) * (A * math.cos(wd * t) + B * math.sin(wd * t))

    def ydot(t):
        e, c, s = math.exp(-sigma * t), math.cos(wd * t), math.sin(wd * t)
        return e * ((-sigma * A + wd * B) * c + (-sigma * B - wd * A) * s)

    # y' = 0 where tan(wd t) = (wd B - sigma A) / (sigma B + wd A): the first maximum,
    # then the first minimum half a damped period later.
    phi = math.atan2(wd * B - sigma * A, sigma * B + wd * A)
    t_max = phi / wd if phi > 0 else (phi + math.pi) / wd
    t_min = t_max + math.pi / wd
    if y(t_min) >= y0:
        return None
    t_out = _bisect(lambda t: y(t) - y0, t_max, t_min)
    return t_out, ydot(t_out), y(t_max) - y0


def bounce_events(m, k, b, F_d, L, x0, duration, resolvable=0.0):
    """[(t, 'contact' | 'release')] for the mass starting at rest at x0 < L, up to
    ``duration`` or to the first phase whose extent (deepest penetration of a contact,
    height of a flight) is below ``resolvable``, where the list stops: a bounce smaller
    than a solver's resolution cannot be compared with it. Returns (events, end time)."""
    a = F_d / m
    t = math.sqrt(2 * (L - x0) / a)
    v = a * t
    flight = t                       # the end time is set mid-phase, never at an event
    events = []
    while t <= duration:
        phase = contact_phase(m, k, b, F_d, v)
        if phase is not None and phase[2] < resolvable:
            return events, t - flight / 2
        events.append((t, "contact"))
        if phase is None:
            break
        dt, v_out, _ = phase
        if v_out**2 / (2 * a) < resolvable:
            return events, t + dt / 2
        t += dt
        if t > duration:
            break
        events.append((t, "release"))
        flight = -2 * v_out / a      # free flight back to the wall, arriving at -v_out
        t += flight
        v = -v_out
    return events, duration
