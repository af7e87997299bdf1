"""A slide along a guard, and its remedy: a freeze that holds, for one output interval.

The slide. A CVODES step that crosses a guard counts the freeze (w > 0, ``cvodes.py``) at
its Newton iterates past the guard, and may accept a state a rounding error short of it, on
the mode's own side (the adaptive run at K_i = 500, 59 s: the release at 18.4511 s accepted
at g = +2.2e-16 with q' = -0.066 rad/s). From there every later step evaluates the mode's
dynamics, which point across the guard, and zero past it: its Newton iteration converges
only where h |f| is below its tolerance, 1.4e6 steps per simulated second for the rest of
the call (the run stalled at 18.16 s, the call's start). Which durations met it was decided
by round-off (the end of a call moves an earlier event by 4e-12 s).

Why a held freeze is the event. While it slides the state does not move (measured: q to
its last digit, q' by 2e-12 rad/s an interval): past the guard the mode is frozen (X' = 0),
and the only motion along a guard between f, pointing across it, and 0 is rest (a
combination of the two tangent to the guard has no f in it); and w grows with time
(measured: 0.01 s per 0.01 s interval). That is the state and the w of a freeze that holds
once counted (``ModeIntegrator(hold=True)``), which gets there in a few steps: the crossing
that a step of the mode's own integration reached, past which the hybrid integrator never
integrates a mode. ``HybridIntegrator.event`` locates it as it locates any freeze (one
Newton step back, or forward for a state on the guard to round-off).

Where it is taken. The held integrator is not today's: w's column in its Jacobian changes
CVODES' linear algebra and so every run's round-off, and a freeze that holds would hold
where issue 22's remedy needs it to thaw (a state at rest on a guard, which crosses by
round-off). So it integrates only an interval that failed its first attempt
(``HybridIntegrator.slide_steps``: at most ``SLIDE_RATE`` steps per simulated second, which a
slide exceeds 14-fold and no paper run reaches, raised by a run's own hard intervals), and
its result is kept only where it froze at a guard it crossed, or reached to round-off
moving across it: a held freeze short of a guard, at rest there, is not an event, and that
interval goes on as any failing one. A call that froze and then failed its first attempt
(the budget cut its slide after the freeze's interval) hands its event on from its last
completed output, whose state and w are the held freeze's.
"""

from __future__ import annotations

import numpy as np

from apfc.cvodes import CallFailed, ModeIntegrator

__all__ = ["Holder", "ago", "horizon", "at_guard"]


def ago(g, rate):
    """How long ago each guard was crossed, one Newton step back (negative: ahead; inf
    where the guard does not move)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.nan_to_num(np.where(rate != 0, g / rate, np.inf), nan=np.inf)


def horizon(t):
    """How near (in time) a crossing ahead counts as reached by round-off, at time t."""
    return 1e-6 * max(1.0, abs(t))


def at_guard(point, t, X, P, mode) -> bool:
    """Whether a frozen state X at time t is at a guard, as ``HybridIntegrator.event``
    locates a crossing: past one (its guard against its switch in ``mode``), or on one to
    round-off with its rate taking it across (within ``horizon``). A state at rest short
    of a guard is not (its rate ~ 0: the crossing is far ahead, if at all)."""
    g, rate = point(t, X, P)[:2]
    return bool(np.any((g > 0) != (np.asarray(mode) > 0.5)) or np.min(np.abs(ago(g, rate))) <= horizon(t))


class Holder:
    """The freeze that holds, for the intervals where a slide was detected.

    ``interval(X, P, t, times, mode, steps, stops, point)`` integrates the one output time
    ``times`` from (t, X) with a freeze that holds, at ``steps`` steps (None: the full
    budget), and returns (Xs, w) where that froze at a guard it crossed or reached to
    round-off with its rate taking it across, else None. ``point(t, X, P)`` gives (guard,
    guard rate, ...) at a point; ``mode`` the switches. Its CVODES work is added to the
    plain integrator's ``totals`` (the run's).
    """

    def __init__(self, plain: ModeIntegrator):
        self.plain = plain
        self.integrator: ModeIntegrator | None = None

    def release(self) -> None:
        if self.integrator is not None:
            self.integrator.stops = None

    def interval(self, X, P, t, times, mode, steps, stops, point):
        m = self.plain
        if self.integrator is None:  # built on the first slide only (never compiled: rarely run)
            self.integrator = ModeIntegrator(m.loop, m.rtol, m.atol, m.max_step, m.max_num_steps, hold=True)
        held = self.integrator
        held.stops = stops
        try:
            Xs, w = held.advance(X, P, t, times, steps=steps)
        except CallFailed:
            if stops is not None and stops.reason:
                raise KeyboardInterrupt from None
            return None
        finally:  # its work is the run's
            for key, value in held.totals.items():
                m.totals[key] += value
            held.reset_totals()
        if not (w[-1] > 0 and at_guard(point, times[-1] - w[-1], Xs[-1], P, mode)):
            return None  # it did not freeze, or held short of a guard it does not cross: no event
        return Xs, w
