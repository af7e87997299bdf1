"""Simulate a closed loop with CVODES, locating every contact switch.

Why not CasADi's own integrator events: they are marked experimental and fire in one
direction only. Here each contact mode is integrated as a smooth ODE and crossings are
located by the simulator itself:

1. integrate ``chunk`` output intervals at a time with the current switch values held;
2. at every output point evaluate each guard g and its rate g'. A crossing is a change
   of mode (g > 0 <=> switch = 1). A crossing *and return* inside one interval is caught
   by the cubic Hermite interpolant of (g, g') at the interval's ends: if it reaches the
   other side, the interval is re-integrated on a finer grid and scanned again;
3. the crossing time is bracketed and refined (Illinois regula falsi) by integrating
   from the interval's start for a variable duration, down to ``event_tol`` seconds;
4. the integration restarts from the far side of the bracket with the new mode; the
   output gets two rows at the event time (left and right limits).

All integrations use one time-scaled ODE, dX/ds = h f(t0 + s h, X, P) on s in [0, 1],
so a duration change needs no new integrator; integrators are built once per
Simulator (for sweeps: build once, call ``run`` many times). CVODES gets the exact
Jacobian from CasADi's AD of the SX graph.
"""

from __future__ import annotations

import math
import re
import sys
import time

import casadi as ca
import numpy as np

from apfc.closed_loop import build
from apfc.controllers import Controller, make
from apfc.model import Model, load
from apfc.result import Event, Result

__all__ = ["Simulator", "SimulationError", "simulate"]

SINGULAR = 1e-9  # |value|/scale below which a law is declared singular


class SimulationError(RuntimeError):
    """The simulation stopped early. ``result`` holds what was computed up to ``t``."""

    def __init__(self, message: str, t: float, state: dict, result: Result | None = None):
        super().__init__(message)
        self.t, self.state, self.result = t, state, result


def _positive(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be positive and finite, got {value}")
    return value


class Simulator:
    """A model under a controller, ready to simulate many times.

    Parameters
    ----------
    model : str, path or Model
        Built-in name (default ``"single_link"``) or path of a generated module.
    controller : str or Controller
        ``"pi"``, ``"nonadaptive"``, ``"adaptive"`` (paper gains) or an instance.
    rtol, atol : float
        CVODES relative and absolute tolerances.
    dt : float
        Output interval in seconds.
    chunk : int
        Output intervals integrated per CVODES call.
    event_tol : float
        Width, in seconds, of the final bracket around each event.
    """

    def __init__(self, model: str | Model = "single_link", controller: str | Controller = "adaptive",
                 *, rtol: float = 1e-8, atol: float = 1e-10, dt: float = 0.01, chunk: int = 100,
                 event_tol: float = 1e-12, max_num_steps: int = 10000):
        self.rtol, self.atol = _positive("rtol", rtol), _positive("atol", atol)
        self.dt = _positive("dt", dt)
        self.event_tol = _positive("event_tol", event_tol)
        if int(chunk) != chunk or chunk < 1:
            raise ValueError(f"chunk must be a positive integer, got {chunk}")
        self.chunk = int(chunk)
        self.model = load(model)
        self.controller = make(controller) if isinstance(controller, str) else controller
        self.loop = build(self.model, self.controller)
        lp = self.loop
        t0, h, s = ca.SX.sym("t0"), ca.SX.sym("h"), ca.SX.sym("s")
        scaled = h * ca.substitute(lp.rhs, lp.t, t0 + s * h)
        self._dae = {"x": lp.X, "p": ca.vertcat(lp.P, t0, h), "t": s, "ode": scaled}
        self._opts = {"abstol": self.atol, "reltol": self.rtol, "max_num_steps": int(max_num_steps),
                      "disable_internal_warnings": True}
        self._integrators: dict[int, ca.Function] = {}
        self._outputs = lp.outputs
        self.ns = len(self.model.switches)
        self.stats = {"integrator_calls": 0, "cvodes_steps": 0}

    # -- integration --------------------------------------------------------------------
    def _integrator(self, n: int) -> ca.Function:
        if n not in self._integrators:
            grid = [i / n for i in range(1, n + 1)]
            self._integrators[n] = ca.integrator(f"cvodes_{n}", "cvodes", self._dae, 0.0, grid, self._opts)
        return self._integrators[n]

    def _integrate(self, X, P, t0, h, n=1) -> np.ndarray:
        """States at t0 + h*i/n, i = 1..n (shape (n, nx)). Raises RuntimeError on failure."""
        f = self._integrator(n)
        out = f(x0=X, p=np.concatenate([P, [t0, h]]))["xf"]
        self.stats["integrator_calls"] += 1
        self.stats["cvodes_steps"] += int(f.stats().get("nsteps", 0))
        return out.full().T.reshape(n, -1)

    def _eval(self, t, X, P):
        o = self._outputs(t, X, P)
        return {name: v.full().ravel() for name, v in zip(self._outputs.name_out(), o)}

    def _guard(self, t, X, P):
        o = self._eval(t, X, P)
        return o["guard"], o["guard_rate"]

    # -- checks and diagnosis ---------------------------------------------------------
    def _state_text(self, X) -> str:
        return ", ".join(f"{n}={v:.6g}" for n, v in zip(self.loop.state_names, X))

    def _check(self, t, X, P):
        """Raise a clear error where the state is not finite or a law is singular."""
        if not np.all(np.isfinite(X)):
            raise SimulationError(f"non-finite state at t={t:.6g} s: {self._state_text(X)}", t, self._state(X))
        ratio = self._eval(t, X, P)["singularity"]
        bad = np.nonzero(~(ratio > SINGULAR))[0]
        if len(bad):
            i = bad[0]
            raise SimulationError(
                f"ill-posed at t={t:.6g} s: {self.loop.singularity_names[i]} vanishes "
                f"(|value|/scale = {ratio[i]:.3g}); state {self._state_text(X)}", t, self._state(X))

    def _state(self, X) -> dict:
        return dict(zip(self.loop.state_names, map(float, X)))

    def _reach(self, X, P, t0, h):
        """How far a failing integration gets: (tau, X(t0 + tau)), bisected."""
        lo, hi, X_lo = 0.0, h, X
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            try:
                X_mid = self._integrate(X, P, t0, mid)[0]
                if not np.all(np.isfinite(X_mid)):
                    raise RuntimeError("non-finite state")
                lo, X_lo = mid, X_mid
            except RuntimeError:
                hi = mid
            if hi - lo < 1e-9 * h:
                break
        return lo, X_lo

    def _failure(self, exc, t_fail, X, P) -> SimulationError:
        """A clear error for a CVODES failure at ``t_fail``: what is singular there."""
        flag = re.search(r'returned "(\w+)"', str(exc))
        flag = flag.group(1) if flag else str(exc).strip().splitlines()[-1][:120]
        ratio = self._eval(t_fail, X, P)["singularity"]
        i = int(np.argmin(ratio))
        return SimulationError(
            f"CVODES failed at t={t_fail:.9g} s ({flag}); state {self._state_text(X)}; "
            f"nearest singularity: {self.loop.singularity_names[i]}, |value|/scale = {ratio[i]:.3g}",
            t_fail, self._state(X))

    def _scan_function(self, n: int) -> ca.Function:
        key = ("scan", n)
        if key not in self._integrators:
            o = self._outputs
            names = ["guard", "guard_rate", "singularity"]
            sub = ca.Function("scan", [self.loop.t, self.loop.X, self.loop.P],
                              [o(self.loop.t, self.loop.X, self.loop.P)[o.name_out().index(k)] for k in names])
            self._integrators[key] = sub.map(n)
        return self._integrators[key]

    def _scan(self, t, X, targets, Xs, P, mode) -> int:
        """Index of the first output point that needs a closer look (len(targets) if none):
        a mode change, a Hermite-suspected double crossing, a non-finite state or a
        singular law. Vectorised over the chunk."""
        n = len(targets)
        ts = np.concatenate([[t], targets])
        Xall = np.vstack([X, Xs])
        g, r, sing = (v.full() for v in self._scan_function(n + 1)(ts, Xall.T, P))
        bad = ~np.all(np.isfinite(Xs), axis=1) | np.any(~(sing[:, 1:] > SINGULAR), axis=0)
        changed = np.any((g[:, 1:] > 0) != (mode[:, None] > 0.5), axis=0)
        h = np.diff(ts)
        u = np.linspace(0.0, 1.0, 33)[1:-1, None, None]
        g0, g1, r0, r1 = g[:, :-1], g[:, 1:], r[:, :-1] * h, r[:, 1:] * h
        herm = ((2 * u**3 - 3 * u**2 + 1) * g0 + (u**3 - 2 * u**2 + u) * r0
                + (-2 * u**3 + 3 * u**2) * g1 + (u**3 - u**2) * r1)
        suspect = np.any(np.any((herm > 0) != (mode[:, None] > 0.5), axis=0), axis=0)
        flagged = np.nonzero(bad | changed | suspect)[0]
        return int(flagged[0]) if len(flagged) else n

    def _chunk_limit(self, t, X, P, limit) -> int:
        """Output intervals to integrate before a guard could be reached.

        Only efficiency depends on this (crossings are found by the scan whatever it
        says): a chunk that runs far past a guard integrates the old mode's dynamics
        where they may be singular, which wastes solver steps.
        """
        g, r = self._guard(t, X, P)
        n = limit
        for gj, rj in zip(g, r):
            if gj * rj < 0:  # moving toward the guard
                n = min(n, int(abs(gj) / (abs(rj) * self.dt) / 2) + 1)
            elif rj == 0 or abs(gj) < abs(rj) * self.dt:
                n = min(n, 4)
        return 1 << (max(1, n).bit_length() - 1)  # a power of two: few integrators to build

    # -- events --------------------------------------------------------------------------
    @staticmethod
    def _mode(g) -> np.ndarray:
        return (np.asarray(g) > 0).astype(float)

    def _hermite_crosses(self, g0, r0, g1, r1, h, mode) -> bool:
        """Does the cubic Hermite interpolant of g reach the other side inside the interval?"""
        u = np.linspace(0.0, 1.0, 33)[1:-1]
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        p = h00 * g0 + h10 * h * r0 + h01 * g1 + h11 * h * r1
        return bool(np.any((p > 0) != bool(mode)))

    def _locate(self, t_a, X_a, P, h, j, mode_j):
        """Bracket the crossing of guard j in (t_a, t_a + h]; return (tau_hi, X_hi) or None."""
        def g(tau):
            Xt = self._integrate(X_a, P, t_a, tau)[0]
            return self._guard(t_a + tau, Xt, P)[0][j], Xt

        side = lambda v: (v > 0) != bool(mode_j)  # True once on the new side
        g_lo = self._guard(t_a, X_a, P)[0][j]
        g_hi, X_hi = g(h)
        if not side(g_hi):
            return None
        lo, hi, last = 0.0, h, 0
        for _ in range(200):
            if hi - lo <= self.event_tol:
                break
            tau = hi - g_hi * (hi - lo) / (g_hi - g_lo) if g_hi != g_lo else 0.5 * (lo + hi)
            if not (lo < tau < hi):
                tau = 0.5 * (lo + hi)
            g_mid, X_mid = g(tau)
            if side(g_mid):
                hi, g_hi, X_hi = tau, g_mid, X_mid
                if last == +1:
                    g_lo *= 0.5  # Illinois step
                last = +1
            else:
                lo, g_lo = tau, g_mid
                if last == -1:
                    g_hi *= 0.5
                last = -1
        return hi, X_hi

    def _first_crossing(self, t_a, X_a, t_b, X_b, P, mode, depth=0):
        """Earliest crossing in (t_a, t_b]: (t_event, X_event, switch index) or None."""
        g_a, r_a = self._guard(t_a, X_a, P)
        g_b, r_b = self._guard(t_b, X_b, P)
        h = t_b - t_a
        changed = [j for j in range(self.ns) if (g_b[j] > 0) != bool(mode[j])]
        if not changed:
            suspect = [j for j in range(self.ns)
                       if self._hermite_crosses(g_a[j], r_a[j], g_b[j], r_b[j], h, mode[j])]
            if not suspect or depth >= 3:
                return None
            n = 16  # re-integrate on a finer grid and scan again
            Xs = self._integrate(X_a, P, t_a, h, n)
            prev_t, prev_X = t_a, X_a
            for i in range(n):
                ti = t_a + h * (i + 1) / n
                hit = self._first_crossing(prev_t, prev_X, ti, Xs[i], P, mode, depth + 1)
                if hit:
                    return hit
                prev_t, prev_X = ti, Xs[i]
            return None
        best = None
        for j in changed:
            found = self._locate(t_a, X_a, P, h, j, mode[j])
            if found and (best is None or found[0] < best[0]):
                best = (found[0], found[1], j)
        if best is None:
            return None
        return t_a + best[0], best[1], best[2]

    # -- the run ------------------------------------------------------------------------
    def run(self, duration: float = 40.0, *, q0: float = 0.0, qdot0: float = 0.0,
            int_F_err0: float = 0.0, params: dict | None = None, F_d: float = 2.0,
            progress: bool = False) -> Result:
        """Simulate from t = 0 to ``duration`` seconds; F_d is a step applied at t = 0.

        Raises ``SimulationError`` (with the partial ``result``) when the solver fails or
        the closed loop becomes ill-posed.
        """
        T = _positive("duration", duration)
        for name, v in (("q0", q0), ("qdot0", qdot0), ("int_F_err0", int_F_err0), ("F_d", F_d)):
            if not math.isfinite(float(v)):
                raise ValueError(f"{name} must be finite, got {v}")
        p = self.model.params(params)
        X = np.concatenate([[q0, qdot0], self.controller.initial_state(self.model, int_F_err0)])
        self.stats = {"integrator_calls": 0, "cvodes_steps": 0, "solver_failures": 0}
        start = time.perf_counter()
        grid = np.arange(1, int(math.floor(T / self.dt + 1e-9)) + 1) * self.dt
        if len(grid) == 0 or T - grid[-1] > 1e-9 * T:
            grid = np.append(grid, T)
        grid[-1] = T if abs(grid[-1] - T) <= 1e-9 * T else grid[-1]
        mode = self._mode(self._guard(0.0, X, np.concatenate([p, np.zeros(self.ns), [F_d]]))[0])
        P = np.concatenate([p, mode, [F_d]])
        rows_t, rows_X, rows_s, events = [0.0], [X], [mode.copy()], []
        t, k = 0.0, 0  # k: number of grid points passed
        limit = self.chunk  # chunk length, shrunk after a failed chunk
        next_report = 0.1
        try:
            self._check(0.0, X, P)
            while k < len(grid):
                if progress and t >= next_report * T:
                    print(f"  t = {t:7.3f} s ({100 * t / T:3.0f} %), {len(events)} events", file=sys.stderr)
                    next_report += 0.1
                on_grid = (k == 0 and t == 0.0) or (k > 0 and t == grid[k - 1])
                n = 1
                if on_grid:
                    n = min(self.chunk, len(grid) - k, self._chunk_limit(t, X, P, limit))
                    while n > 1 and abs((grid[k + n - 1] - t) - n * (grid[k] - t)) > 1e-9 * T:
                        n -= 1  # the last point of an irregular grid is taken on its own
                targets = grid[k:k + n]
                h = targets[-1] - t
                try:
                    Xs = self._integrate(X, P, t, h, n)
                    limit = min(self.chunk, 2 * limit)
                except RuntimeError as exc:
                    self.stats["solver_failures"] += 1
                    limit = 1
                    if n > 1:
                        continue  # again, one output interval at a time
                    # The old mode's dynamics may be singular just past a guard: if the
                    # guard is crossed before the failure, that is an event, not an error.
                    tau, X_ok = self._reach(X, P, t, h)
                    hit = self._first_crossing(t, X, t + tau, X_ok, P, mode) if tau > 0 else None
                    if not hit:
                        raise self._failure(exc, t + tau, X_ok, P) from None
                    t, X, mode, P = self._switch(hit, p, F_d, mode, rows_t, rows_X, rows_s, events)
                    continue
                first = self._scan(t, X, targets, Xs, P, mode)
                rows_t.extend(targets[:first]); rows_X.extend(Xs[:first])
                rows_s.extend([mode.copy()] * first)
                if first:
                    t, X, k = targets[first - 1], Xs[first - 1], k + first
                if first == len(targets):
                    continue
                ti, Xi = targets[first], Xs[first]
                hit = self._first_crossing(t, X, ti, Xi, P, mode)
                if not hit:
                    self._check(ti, Xi, P)
                    rows_t.append(ti); rows_X.append(Xi); rows_s.append(mode.copy())
                    t, X, k = ti, Xi, k + 1
                    continue
                t, X, mode, P = self._switch(hit, p, F_d, mode, rows_t, rows_X, rows_s, events)
        except SimulationError as err:
            err.result = self._result(rows_t, rows_X, rows_s, p, F_d, events, start,
                                      status="failed", message=str(err))
            raise
        return self._result(rows_t, rows_X, rows_s, p, F_d, events, start)

    def _switch(self, hit, p, F_d, mode, rows_t, rows_X, rows_s, events):
        """Record a located event (left and right limits) and flip the switch."""
        t_e, X_e, j = hit
        P_old = np.concatenate([p, mode, [F_d]])
        self._check(t_e, X_e, P_old)
        rows_t.append(t_e); rows_X.append(X_e); rows_s.append(mode.copy())
        mode = mode.copy()
        mode[j] = 1.0 - mode[j]
        P = np.concatenate([p, mode, [F_d]])
        kind = "contact" if mode[j] == 1.0 else "release"
        events.append(Event(float(t_e), kind, self.model.switches[j]))
        rows_t.append(t_e); rows_X.append(X_e); rows_s.append(mode.copy())
        self._check(t_e, X_e, P)
        return t_e, X_e, mode, P

    def _result(self, rows_t, rows_X, rows_s, p, F_d, events, start, status="ok", message=""):
        t = np.array(rows_t)
        X = np.array(rows_X)
        S = np.array(rows_s).reshape(len(t), self.ns)
        n = len(t)
        P = np.column_stack([np.tile(p, (n, 1)), S, np.full(n, F_d)])
        outs = self._outputs.map(n)(t, X.T, P.T)
        o = {name: np.array(v) for name, v in zip(self._outputs.name_out(), outs)}
        has_theta = isinstance(self.controller, type(self.controller)) and X.shape[1] > 3
        V = o["V"].ravel()
        stats = dict(self.stats)
        stats.update(wall_time=time.perf_counter() - start, events=len(events),
                     integrators_built=len(self._integrators))
        return Result(
            model=self.model.name, controller=self.controller.name, t=t, q=X[:, 0], qdot=X[:, 1],
            x=o["x"].ravel(), F=o["F"].ravel(), F_d=np.full(n, F_d), int_F_err=X[:, 2],
            tau=o["tau"].ravel(), V=None if np.all(np.isnan(V)) else V, switches=S,
            switch_names=self.model.switches,
            theta_hat=X[:, 3:] if has_theta else None, theta_star=o["theta_star"].T,
            theta_names=self.model.theta_names, theta_ids=self.model.theta_ids,
            events=events, stats=stats, status=status, message=message)


def simulate(controller: str | Controller = "adaptive", duration: float = 40.0, *,
             model: str | Model = "single_link", rtol: float = 1e-8, atol: float = 1e-10,
             dt: float = 0.01, **run_options) -> Result:
    """One-shot helper: ``Simulator(model, controller, ...).run(duration, ...)``."""
    return Simulator(model, controller, rtol=rtol, atol=atol, dt=dt).run(duration, **run_options)
