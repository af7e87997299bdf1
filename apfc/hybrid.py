"""The hybrid integrator: one contact mode at a time, its guards, the event located and
the switch flipped: everything that makes a run's rows and events exact.

Guarantee: every guard is checked at every step CVODES takes, and at every output time, so
a contact or release is missed only if it begins and ends inside one internal step of the
solver (which SUNDIALS' own root finding would miss too).

How (see ``cvodes.py``): each contact mode is integrated with its switches held and its
dynamics frozen from the first step whose state is on the other side of a guard; one more
state w, the time spent frozen, tells whether and how long before the end of the call that
happened. Then

1. the frozen state X_f and the time it was reached, t_f = t_end - w, are CVODES' own
   state and time just past the crossing of guard j;
2. the crossing is one Newton step back: tau = g_j(X_f) / g_j'(X_f), t_e = t_f - tau,
   X_e = X_f - tau f(X_f) (tau is about as small as the last step, about 1e-9 s at rtol 1e-8);
3. the switch flips, two rows are recorded at t_e (left and right limits) and a new
   call starts there.

Nothing is re-integrated and no scan grid is needed: a mode costs one CVODES call to the
next output time and one to the end of the run (in calls of a power of two of output
times, at most 4096). CVODES gets the exact Jacobian from CasADi's AD of the SX graph.

A slide along a guard is held (``apfc.slides``): a step that crosses a guard may accept a
state a rounding error short of it, on the mode's own side; moving into the guard, it then
freezes and thaws within every later step, at 1.4e6 CVODES steps per simulated second.
Its cost gives it away (the first attempt's budget, ``slide_steps``), and that interval is
integrated once more with a freeze that holds, which stops at the crossing in a few steps.

A failed call keeps what it completed; a failing single interval is bisected; a law
that becomes singular, a switch below the solver's resolution and a solver failure are
``SimulationError``s naming time, state and cause, never a silent result. The caller
(``apfc.simulate.Simulator``) owns the run: output grid, budgets, signals (``stops``:
a reason set there makes a call under way end as KeyboardInterrupt), samples, progress.
"""

from __future__ import annotations

import math
import re
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from apfc.cvodes import SINGULAR, Buffered, CallFailed, ModeIntegrator, regular as _regular
from apfc.result import Event
from apfc.slides import Holder, ago as _ago, at_guard, horizon as _horizon

if TYPE_CHECKING:
    from apfc.stops import Stops

__all__ = ["HybridIntegrator", "SimulationError"]

FIRST_STEPS = 20_000  # CVODES steps an output interval in a call's first attempt (then the full budget)
# ... and at most this many per simulated second of the interval, at least SLIDE_FLOOR (a call's
# start, an event), while the run's own intervals need less: a slide along a guard takes 1.4e6
# per second (``apfc.slides``), the paper's runs at most 292 steps in an interval (PI at dt =
# 0.01 s; the sampled runs 42 in 1 ms: python tests/test_prefix.py --budgets). An interval that
# fails it and proves the run's own (no slide; the full budget finishes it) raises it to
# SLIDE_MARGIN times what that interval took, for the rest of the run.
SLIDE_RATE = 100_000
SLIDE_FLOOR = 500
SLIDE_MARGIN = 4


class SimulationError(RuntimeError):
    """The simulation stopped early. ``result`` holds what was computed up to ``t``."""

    def __init__(self, message: str, t: float, state: dict, result=None):
        super().__init__(message)
        self.t, self.state, self.result = t, state, result


class HybridIntegrator:
    """The closed loop ``loop`` (``apfc.closed_loop.build``) of ``model`` integrated mode by
    mode, with its events located.

    Parameters
    ----------
    loop, model
        The closed loop and its model (switch names for events and messages).
    rtol, atol, max_step, max_num_steps, jit
        CVODES' settings (``apfc.cvodes.ModeIntegrator``); max_step in output intervals.
    dt : float
        The regular output interval (a call's intervals are regular).
    one_interval : bool
        One output interval per call (a sampled law: its torque is held over one sample).
    hint : str
        Appended to a solver failure's message (the likeliest cause, where one is known).
    """

    def __init__(self, loop, model, rtol, atol, max_step, max_num_steps, jit, dt, one_interval=False, hint=""):
        self.loop, self.switches, self.dt = loop, loop.switch_names, dt
        self._contacts = len(model.switches)  # then the saturation's switches (tau_max): other kinds of event
        self.one_interval, self.hint = one_interval, hint
        self.mode = ModeIntegrator(loop, rtol, atol, max_step, max_num_steps, jit=jit)
        # the step budget of a probe that bisects a failing interval: a tenth of a call's, at
        # least 10000 steps (a diverging run's failure took 18 s of probes with a call's, now 3 s)
        self.probe_steps = min(int(max_num_steps), max(int(max_num_steps) // 10, 10_000))
        # the step budget of a call's first attempt: a blow-up inside a call runs into it in a
        # fifth of the time the whole budget took (1.75 s of a 3.5 s failure, before); a slide
        # along a guard (``apfc.slides``) into ``slide_steps`` (at SLIDE_RATE, at least
        # SLIDE_FLOOR an interval, plus the steps a bound on the step forces; raised by ``advance``)
        self.first_steps = min(int(max_num_steps), FIRST_STEPS)
        self.slide_base = max(SLIDE_FLOOR, math.ceil(SLIDE_RATE * dt)) + (math.ceil(1.0 / max_step) if max_step else 0)
        self.watcher = None  # the watching integrator (``watch``), built on the first failure
        self.holder = Holder(self.mode)  # a freeze that holds, where a slide is found (``apfc.slides``)
        out = loop.expressions()
        self._scan = Buffered(ca.Function("scan", [loop.t, loop.X, loop.P], [
            out["guard"], out["guard_rate"], out["singularity"], loop.rhs]))
        self.stops: Stops | None = None  # a run's (none for a caller of this layer alone)
        self.reset({})

    def reset(self, stats: dict, stops=None, limits=None, growth=None, gains=None) -> None:
        """Before a run: count solver failures in ``stats``; ``stops`` (``apfc.stops.Stops``)
        is the run's, read between and during calls; ``limits`` (one per state, inf where
        not watched) and ``growth(t, X)`` (raises the run's divergence error) tell a blow-up
        inside a call (``watch``; None: not told); ``gains``: the run's values of the law's
        gains that the closed loop made parameters (P's last entries)."""
        self.stats, self.stops = stats, stops
        self.gains = np.zeros(0) if gains is None else np.asarray(gains, dtype=float)
        self.limits, self.growth = limits, growth
        if self.watcher is not None:
            self.watcher.stops = stops
        stats.setdefault("solver_failures", 0)
        stats.setdefault("slides_held", 0)
        self.slide_steps = self.slide_base  # the run's own hard intervals raise it (``advance``)
        self.retried = None  # the time of the last unconfirmed freeze integrated again
        self.retry_at = None  # the last output time a failed call completed
        self.mode.reset_totals()
        self.mode.stops = stops

    def release(self) -> None:
        """After a run: its stops no longer apply."""
        self.stops = self.mode.stops = None
        self.holder.release()
        if self.watcher is not None:
            self.watcher.stops = None

    def point(self, t, X, P):
        """(guard, guard rate, singularity ratios, rhs) at one point, as copies."""
        S = self._scan
        S.args[0][0, 0], S.args[1][:, 0], S.args[2][:, 0] = t, X, P
        S()
        return tuple(r[:, 0].copy() for r in S.res)

    def state_text(self, X) -> str:
        return ", ".join(f"{n}={v:.6g}" for n, v in zip(self.loop.state_names, X, strict=True))

    def state(self, X) -> dict:
        return dict(zip(self.loop.state_names, map(float, X), strict=True))

    def check(self, t, X, P):
        """Raise a clear error where the state is not finite or a law is singular."""
        if not np.all(np.isfinite(X)):
            raise SimulationError(f"non-finite state at t={t:.6g} s: {self.state_text(X)}", t, self.state(X))
        ratio = self.point(t, X, P)[2]
        bad = np.nonzero(~(ratio > SINGULAR))[0]
        if len(bad):
            i = bad[0]
            if np.isnan(ratio[i]):
                raise SimulationError(
                    f"ill-posed at t={t:.6g} s: {self.loop.singularity_names[i]} is not defined (NaN) "
                    f"at the state {self.state_text(X)}; is it outside the mechanism's range?", t, self.state(X))
            raise SimulationError(
                f"ill-posed at t={t:.6g} s: {self.loop.singularity_names[i]} vanishes "
                f"(|value|/scale = {ratio[i]:.3g}); state {self.state_text(X)}", t, self.state(X))

    def _call(self, X, P, t, times, steps):
        """``mode.advance``, a failure counted (and a pending stop raised as one)."""
        try:
            return self.mode.advance(X, P, t, times, steps=steps)
        except CallFailed:
            if self.stops is not None and self.stops.reason:  # a signal or the time budget, not a solver failure
                raise KeyboardInterrupt from None
            self.stats["solver_failures"] += 1
            raise

    def watch(self, X, P, t, t_end) -> None:
        """After a failure: integrate (t, X) to t_end once more, frozen also where a state
        passes its limit (``limits``); if it froze there, that is a blow-up: ``growth``
        raises its error at the frozen time and state. Anything else (it froze at a guard,
        completed, or failed) says nothing, and the caller goes on as without."""
        if self.growth is None:
            return
        if self.watcher is None:  # built on the first failure only (never compiled: rarely run)
            m = self.mode
            self.watcher = ModeIntegrator(self.loop, m.rtol, m.atol, m.max_step, m.max_num_steps, watch=True)
            self.watcher.stops = self.stops
        try:
            Xs, w = self.watcher.advance(X, np.concatenate([P, self.limits]), t, np.array([t_end]))
        except CallFailed:
            if self.stops is not None and self.stops.reason:
                raise KeyboardInterrupt from None
            return
        finally:  # its work is the run's
            for key, value in self.watcher.totals.items():
                self.mode.totals[key] += value
            self.watcher.reset_totals()
        if w[0] > 0:  # frozen: at a limit (growth raises) or at a guard (it does not)
            self.growth(t_end - w[0], Xs[0])

    def advance(self, X, P, t, times, mode=None):
        """(times, Xs, w) from one CVODES call in ``mode`` (its switches). A failing call
        keeps the output times it completed and returns them: if the mode froze before the
        failure, for the event to be handled (a call is never integrated again for a
        freeze), else the next call, from the last of them, covers the failing interval
        alone. A call first gets ``first_steps`` steps an output interval, at most
        ``slide_steps``; a single interval that fails there is integrated once more with a
        freeze that holds, which ends it at a guard it slid along (``apfc.slides``; counted
        in stats["slides_held"]), else by the watching integrator (``watch``), which tells
        a blow-up (a ``growth`` error) from a hard interval, then, if hard, with the full
        budget (which raises ``slide_steps`` to SLIDE_MARGIN times its steps), and
        if that fails too, bisected: if the mode froze before the failure, that point is
        returned likewise, else the failure is raised as a SimulationError naming time,
        state and nearest singularity."""
        failure = None
        first = min(self.first_steps, self.slide_steps)
        first = first if first < self.mode.max_num_steps else None
        if len(times) > 1 or t != self.retry_at:  # (else this interval just failed in a longer call)
            try:
                return (times, *self._call(X, P, t, times, first))
            except CallFailed as exc:
                done = len(exc.Xs)
                if done:
                    if exc.w[-1] == 0:
                        self.retry_at = times[done - 1]  # the next call: the failing interval alone
                    elif mode is not None and at_guard(self.point, times[done - 1] - exc.w[-1], exc.Xs[-1], P, mode):
                        self.stats["slides_held"] += 1  # it froze, then failed: it slid (see apfc.slides)
                    return times[:done], exc.Xs, exc.w
                if len(times) > 1:
                    self.retry_at = t  # it failed in the first interval: that alone, once more
                    return self.advance(X, P, t, times[:1], mode)
                failure = exc
        if mode is not None:  # a slide along a guard is held (the paper's runs never get here)
            held = self.holder.interval(X, P, t, times, mode, first, self.stops, self.point)
            if held is not None:
                self.stats["slides_held"] += 1
                return (times, *held)
        if first is not None or failure is None:
            self.watch(X, P, t, times[0])
            before = self.mode.totals["steps"]
            try:
                out = (times, *self._call(X, P, t, times, None))
            except CallFailed as exc:
                failure = exc
            else:  # the run's own dynamics, not a slide: they need that many steps an interval
                self.slide_steps = max(self.slide_steps, SLIDE_MARGIN * (self.mode.totals["steps"] - before))
                return out
        lo, hi, X_lo = 0.0, times[0] - t, X
        while hi - lo > 1e-9 * (times[0] - t):
            mid = 0.5 * (lo + hi)
            try:
                Xs, w = self.mode.advance(X, P, t, np.array([t + mid]), steps=self.probe_steps)
            except RuntimeError:
                if self.stops is not None and self.stops.reason:
                    raise KeyboardInterrupt from None
                hi = mid
                continue
            if not np.all(np.isfinite(Xs)):
                hi = mid
                continue
            lo, X_lo = mid, Xs[0]
            if w[0] > 0:  # frozen: a guard was crossed before the failure
                return np.array([t + mid]), Xs, w
        found = re.search(r'returned "(\w+)"', str(failure))
        flag = found.group(1) if found else str(failure).strip().splitlines()[-1][:120]
        ratio = self.point(t + lo, X_lo, P)[2]
        order = np.argsort(ratio)
        near = [i for i in order if ratio[i] < 1e-2] or [int(order[0])]  # every one it is close to
        what = "; ".join(f"{self.loop.singularity_names[i]}, |value|/scale = {ratio[i]:.3g}" for i in near)
        raise SimulationError(
            f"CVODES failed at t={t + lo:.9g} s ({flag}); state {self.state_text(X_lo)}; "
            f"nearest singularit{'ies' if len(near) > 1 else 'y'}: {what}{self.hint}", t + lo,
            self.state(X_lo))

    def settle(self, t, X, p, F_d, mode) -> np.ndarray:
        """``mode`` with every saturation switch on the side its guard says in that mode:
        a switch's flip moves the force (F depends on the applied torque), hence the law's
        torque, so the saturation is decided again until it agrees (at most 4 times; a
        model without saturation: ``mode`` as it is)."""
        if self._contacts == len(self.switches):
            return mode
        F_d = np.atleast_1d(F_d)
        for _ in range(4):
            g = self.point(t, X, np.concatenate([p, mode, F_d, self.gains]))[0]
            new = mode.copy()
            new[self._contacts:] = (g[self._contacts:] > 0).astype(float)
            if np.array_equal(new, mode):
                return mode
            mode = new
        raise SimulationError(
            f"unresolved switch at t={t:.9g} s: the torque saturation flips with the force it makes (on in one "
            f"mode, off in the other); state {self.state_text(X)}", t, self.state(X))

    def step(self, t, X, k, mode, P, p, F_d, grid, rows, events):
        """One CVODES call from (t, X) towards the output times ``grid[k:]``: its rows (added
        to ``rows``), and the event it froze at, if any (added to ``events``). Returns
        (t, X, output times passed, mode, P)."""
        on_grid = t == (grid[k - 1] if k else 0.0)
        # after an event the first call reaches the next output time only, so that every
        # later call integrates a regular grid at one speed
        # (a sampled law: one sample interval per call, its torque held)
        many = on_grid and not self.one_interval and t != self.retry_at
        # a last interval other than dt (shorter, or longer by round-off: ``_grid`` puts T
        # there) gets a call of its own: a call's intervals are regular
        end = len(grid) - int(len(grid) > 1 and not _regular(grid[-1] - grid[-2], self.dt, grid[-1]))
        times = grid[k:k + self.mode.fit(end - k)] if many and k < end else grid[k:k + 1]
        times, Xs, w = self.advance(X, P, t, times, mode)
        if w[-1] == 0.0:  # no step ended past a guard
            rows.add(times, Xs, mode)
            return times[-1], Xs[-1], k + len(times), mode, P
        t, X, mode, P, passed = self.event(t, X, times, Xs, w[-1], p, F_d, mode, rows, events)
        return t, X, k + passed, mode, P

    def event(self, t, X, times, Xs, w_end, p, F_d, mode, rows, events):
        """A call froze past a guard (or at a singularity): locate the crossing, record it,
        flip the switch. Returns (t_e, X_e, mode, P, output times passed)."""
        F_d = np.atleast_1d(F_d)
        P = np.concatenate([p, mode, F_d, self.gains])
        X_f, t_f = Xs[-1], times[-1] - w_end
        g, rate, ratio, f = self.point(t_f, X_f, P)
        fired = (g > 0) != (mode > 0.5)
        ago, horizon = _ago(g, rate), _horizon(t_f)  # crossed this long ago; round-off's reach
        if not np.any(fired):
            least = int(np.argmin(ratio))
            if not ratio[least] > SINGULAR:
                before = times < t_f
                rows.add(times[before], Xs[before], mode)  # the rows up to the freeze stand
                raise SimulationError(
                    f"ill-posed at t={t_f:.9g} s: {self.loop.singularity_names[least]} vanishes "
                    f"(|value|/scale = {ratio[least]:.3g}); state {self.state_text(X_f)}", t_f, self.state(X_f))
            j = int(np.argmin(np.abs(ago)))
            if abs(ago[j]) <= horizon:
                fired[j] = True  # at the guard to round-off: the crossing is this close ahead
            elif self.retried != t_f:
                # w counts a Newton iterate past a guard that the accepted state is not:
                # the rows before the freeze stand; integrate again from the last of them, once
                self.retried = t_f
                keep = times < t_f - 1e-9 * max(1.0, abs(t_f))
                rows.add(times[keep], Xs[keep], mode)
                if np.any(keep):
                    return times[keep][-1], Xs[keep][-1], mode, P, int(np.count_nonzero(keep))
                return t, X, mode, P, 0
            else:  # again there: a switch below the solver's resolution
                raise SimulationError(
                    f"unresolved switch at t={t_f:.9g} s: a CVODES step ended on the other side of "
                    f"the guard of {self.switches[j]!r} (now {g[j]:.3g}), below the solver's "
                    f"resolution; tighten rtol/atol; state {self.state_text(X_f)}", t_f, self.state(X_f))
        # the earliest crossing among the fired guards, one Newton step back from the frozen
        # state (forward, by round-off, for a guard it reached only to round-off)
        tau = np.clip(np.where(fired, ago, -np.inf), -horizon, t_f - t)
        j = int(np.argmax(np.where(fired, tau, -np.inf)))
        new_positive = mode[j] < 0.5  # a contact: the new side is g > 0
        t_e, X_e, g_e = t_f, X_f, g
        for k in range(4):  # land just beyond the guard, on the new side
            eta = abs(rate[j]) * 1e-15 * 10**k * (1.0 + abs(t_f))
            step = (g[j] - (eta if new_positive else -eta)) / rate[j] if rate[j] != 0 else 0.0
            step = float(np.clip(step, -horizon, t_f - t))
            X_try = X_f - step * f
            g_try = self.point(t_f - step, X_try, P)[0]
            if (g_try[j] > 0) == new_positive:
                t_e, X_e, g_e = t_f - step, X_try, g_try
                break
        else:
            if (g[j] > 0) != new_positive:
                raise SimulationError(
                    f"unresolved switch at t={t_f:.9g} s: the guard of {self.switches[j]!r} "
                    f"stays at {g[j]:.3g}, on neither side within round-off; tighten rtol/atol; "
                    f"state {self.state_text(X_f)}", t_f, self.state(X_f))
        keep = times < t_e
        rows.add(times[keep], Xs[keep], mode)
        new = self.settle(t_e, X_e, p, F_d, (g_e > 0).astype(float))
        rows.add([t_e], [X_e], mode)
        for i in np.nonzero(new != mode)[0]:
            on, off = ("contact", "release") if i < self._contacts else ("saturate", "desaturate")
            events.append(Event(float(t_e), on if new[i] else off, self.switches[i]))
        rows.add([t_e], [X_e], new)
        P = np.concatenate([p, new, F_d, self.gains])
        self.check(t_e, X_e, P)
        return t_e, X_e, new, P, int(np.count_nonzero(keep))
