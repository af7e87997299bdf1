"""Simulate a closed loop with CVODES, locating every contact switch.

Why not CasADi's own integrator events: they are marked experimental and fire in one
direction only. Here each contact mode is integrated as a smooth ODE (the switches held
as parameters) and crossings are located by the simulator itself:

1. integrate ``chunk`` scan intervals per CVODES call (the scan grid is the output grid,
   subdivided so that no interval exceeds ``check_step``);
2. at every scan point evaluate each guard g and its rate g'. A crossing is a change of
   mode (g > 0 <=> switch = 1); a crossing *and return* inside one interval is suspected
   when the cubic Hermite interpolant of (g, g') visits the other side;
3. a flagged interval is integrated again on a 16-point sub-grid (and a suspected
   sub-interval once more); in the first sub-interval where g changes sign the crossing
   time is the root of the Hermite interpolant of g, and the state there the Hermite
   interpolant of (X, f(X)): O(h^4) accurate, with h = check_step/16;
4. the integration restarts there with the new mode. The output gets two rows at the
   event time (left and right limits).

All integrations use one time-scaled ODE, dX/ds = h f(t0 + s h, X, P) on s in [0, 1],
so a new duration needs no new integrator; integrators are built once per Simulator
(for sweeps: build once, call ``run`` many times). CVODES gets the exact Jacobian from
CasADi's AD of the SX graph.
"""

from __future__ import annotations

import math
import re
import sys
import time

import casadi as ca
import numpy as np

from apfc import events as ev
from apfc.closed_loop import build
from apfc.controllers import Controller, make
from apfc.model import Model, load
from apfc.result import Event, Result, Rows

__all__ = ["Simulator", "SimulationError", "simulate"]

SINGULAR = 1e-9  # |value|/scale below which a law is declared singular
SUBGRID = 16     # sub-intervals of a flagged interval
SLOW_START = 8   # chunk length cap right after an event
# Chunk lengths (scan intervals per CVODES call) for which integrators are built.
LADDER = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512)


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
    check_step : float
        Longest interval, in seconds, between two guard checks. Output intervals longer
        than this are subdivided for the scan; only output rows are recorded.
    chunk : int
        Most scan intervals integrated per CVODES call.
    max_num_steps : int
        CVODES step limit per scan interval.
    count_steps : bool
        Count CVODES steps into ``Result.stats["cvodes_steps"]`` (costs some speed).
    """

    def __init__(self, model: str | Model = "single_link", controller: str | Controller = "adaptive",
                 *, rtol: float = 1e-8, atol: float = 1e-10, dt: float = 0.01,
                 check_step: float = 0.01, chunk: int = 128, max_num_steps: int = 10000,
                 count_steps: bool = False):
        self.rtol, self.atol = _positive("rtol", rtol), _positive("atol", atol)
        self.dt = _positive("dt", dt)
        self.check_step = _positive("check_step", check_step)
        if int(chunk) != chunk or chunk < 1:
            raise ValueError(f"chunk must be a positive integer, got {chunk}")
        self.chunk = int(chunk)
        self.count_steps = bool(count_steps)
        self.model = load(model)
        self.controller = make(controller) if isinstance(controller, str) else controller
        self.loop = lp = build(self.model, self.controller)
        t0, h, s = ca.SX.sym("t0"), ca.SX.sym("h"), ca.SX.sym("s")
        scaled = h * ca.substitute(lp.rhs, lp.t, t0 + s * h)
        self._dae = {"x": lp.X, "p": ca.vertcat(lp.P, t0, h), "t": s, "ode": scaled}
        self._opts = {"abstol": self.atol, "reltol": self.rtol, "max_num_steps": int(max_num_steps),
                      "disable_internal_warnings": True, "show_eval_warnings": False}
        self._cache: dict = {}
        o = lp.outputs(lp.t, lp.X, lp.P)
        out = dict(zip(lp.outputs.name_out(), o))
        self.ns = len(self.model.switches)
        self._nsing = out["singularity"].numel()
        # One small function for the scan: [guard; guard rate; singularity ratios; rhs].
        guard_acc = ca.jtimes(out["guard_rate"], lp.X, lp.rhs)
        args = [lp.t, lp.X, lp.P]
        # The scan of a chunk needs guards, rates and singularity ratios; a refinement also
        # the rhs (for the Hermite state), a chunk start the guard acceleration.
        self._scanf = {
            False: ca.Function("scan", args, [ca.vertcat(out["guard"], out["guard_rate"], out["singularity"])]),
            True: ca.Function("scan_full", args, [ca.vertcat(
                out["guard"], out["guard_rate"], out["singularity"], lp.rhs, guard_acc)]),
        }
        self._result_names = ["x", "F", "tau", "V", "theta_star"]
        self._resultf = ca.Function("result", args, [out[k] for k in self._result_names])
        self.stats: dict = {}

    # -- integration --------------------------------------------------------------------
    def _integrator(self, n: int) -> ca.Function:
        key = ("cvodes", n)
        if key not in self._cache:
            grid = [i / n for i in range(1, n + 1)]
            self._cache[key] = ca.integrator(f"cvodes_{n}", "cvodes", self._dae, 0.0, grid, self._opts)
        return self._cache[key]

    def _integrate(self, X, P, t0, h, n=1) -> np.ndarray:
        """States at t0 + h*i/n, i = 1..n (shape (n, nx)). Raises RuntimeError on failure."""
        f = self._integrator(n)
        self.stats["integrator_calls"] += 1
        out = f(x0=X, p=np.concatenate([P, [t0, h]]))["xf"]
        if self.count_steps:  # Function.stats() costs about as much as a short integration
            self.stats["cvodes_steps"] += int(f.stats().get("nsteps", 0))
        return out.full().T.reshape(n, -1)

    def _scan_data(self, ts, Xs, P, full=False):
        """Guard values, rates and singularity ratios at points (columns); with ``full``
        also the rhs and the guard accelerations (else None)."""
        n = len(ts)
        key = ("scan", full, n)
        if key not in self._cache:
            self._cache[key] = self._scanf[full].map(n)
        Y = self._cache[key](ts, np.asarray(Xs).T, P).full()
        ns, nsg = self.ns, self._nsing
        g, r, sing = Y[:ns], Y[ns:2 * ns], Y[2 * ns:2 * ns + nsg]
        if not full:
            return g, r, sing, None, None
        return g, r, sing, Y[2 * ns + nsg:2 * ns + nsg + self.loop.nx], Y[Y.shape[0] - ns:]

    # -- checks and diagnosis ---------------------------------------------------------
    def _state_text(self, X) -> str:
        return ", ".join(f"{n}={v:.6g}" for n, v in zip(self.loop.state_names, X))

    def _state(self, X) -> dict:
        return dict(zip(self.loop.state_names, map(float, X)))

    def _check(self, t, X, P):
        """Raise a clear error where the state is not finite or a law is singular."""
        if not np.all(np.isfinite(X)):
            raise SimulationError(f"non-finite state at t={t:.6g} s: {self._state_text(X)}", t, self._state(X))
        ratio = self._scan_data([t], [X], P)[2][:, 0]
        bad = np.nonzero(~(ratio > SINGULAR))[0]
        if len(bad):
            i = bad[0]
            raise SimulationError(
                f"ill-posed at t={t:.6g} s: {self.loop.singularity_names[i]} vanishes "
                f"(|value|/scale = {ratio[i]:.3g}); state {self._state_text(X)}", t, self._state(X))

    def _reach(self, X, P, t0, h):
        """How far a failing integration gets: (tau, X(t0 + tau)), bisected."""
        lo, hi, X_lo = 0.0, h, X
        while hi - lo > 1e-9 * h:
            mid = 0.5 * (lo + hi)
            try:
                X_mid = self._integrate(X, P, t0, mid)[0]
                if not np.all(np.isfinite(X_mid)):
                    raise RuntimeError("non-finite state")
                lo, X_lo = mid, X_mid
            except RuntimeError:
                hi = mid
        return lo, X_lo

    def _failure(self, exc, t_fail, X, P) -> SimulationError:
        """A clear error for a CVODES failure at ``t_fail``: what is singular there."""
        flag = re.search(r'returned "(\w+)"', str(exc))
        flag = flag.group(1) if flag else str(exc).strip().splitlines()[-1][:120]
        ratio = self._scan_data([t_fail], [X], P)[2][:, 0]
        i = int(np.argmin(ratio))
        return SimulationError(
            f"CVODES failed at t={t_fail:.9g} s ({flag}); state {self._state_text(X)}; "
            f"nearest singularity: {self.loop.singularity_names[i]}, |value|/scale = {ratio[i]:.3g}",
            t_fail, self._state(X))

    # -- events --------------------------------------------------------------------------
    def _chunk_length(self, g, r, a, h_scan, limit) -> int:
        """Scan intervals to integrate before a guard could be reached (a ladder value).

        The guard is extrapolated quadratically from its value g, rate r and
        acceleration a. Only efficiency depends on this (crossings are found by the scan
        whatever it says): a chunk that runs far past a guard integrates the old mode's
        dynamics where they may be singular, which wastes solver steps.
        """
        n = limit
        for gj, rj, aj in zip(g, r, a):
            tau = ev.first_positive_root(0.5 * aj, rj, gj)
            if tau is not None:
                n = min(n, int(min(tau / h_scan, 1e9)) + 2)
        return max(v for v in LADDER if v <= max(1, n))

    def _refine(self, t_a, X_a, h, P, mode, depth=0):
        """Look closely at (t_a, t_a + h]: ('event', t_e, X_e, j) or ('none', t_b, X_b).

        The interval is integrated on a sub-grid; the first sub-interval where a guard
        changes sign holds the event, located on the Hermite interpolants. A sub-interval
        only suspected of a crossing and return is refined once more.
        """
        Xs = self._integrate(X_a, P, t_a, h, SUBGRID)
        ts = t_a + h * np.arange(SUBGRID + 1) / SUBGRID
        Xall = np.vstack([X_a, Xs])
        g, r, _, f, _ = self._scan_data(ts, Xall, P, full=True)
        hs = h / SUBGRID
        suspect = ev.suspect_intervals(g, r, np.full(SUBGRID, hs), mode)
        for i in range(SUBGRID):
            changed = np.nonzero(ev.on_new_side(g[:, i + 1], mode))[0]
            if len(changed):
                best = None
                for j in changed:
                    u = ev.first_crossing(g[j, i], g[j, i + 1], r[j, i], r[j, i + 1], hs, mode[j])
                    u = 1.0 if u is None else u
                    if best is None or u < best[0]:
                        best = (u, j)
                u0, j = best
                # The guard of the interpolated state may differ from the interpolated
                # guard by round-off: step forward until the state is on the new side.
                for step in (0.0, 1e-12, 1e-10, 1e-8, 1e-6, 1e-4, 1.0):
                    u = min(1.0, u0 + step)
                    X_e = ev.hermite(u, Xall[i], Xall[i + 1], f[:, i], f[:, i + 1], hs)
                    if u == 1.0:
                        X_e = Xall[i + 1]
                    g_e = self._scan_data([ts[i] + u * hs], [X_e], P)[0][j, 0]
                    if ev.on_new_side(g_e, mode[j]) or u == 1.0:
                        break
                return ("event", ts[i] + u * hs, X_e, j)
            if suspect[i] and depth < 1:
                found = self._refine(ts[i], Xall[i], hs, P, mode, depth + 1)
                if found[0] == "event":
                    return found
        return ("none", ts[-1], Xall[-1])

    def _scan_grid(self, T):
        """Scan times in (0, T] and which of them are output times."""
        sub = max(1, math.ceil(self.dt / self.check_step - 1e-9))
        n_out = int(math.floor(T / self.dt + 1e-9))
        grid = np.arange(1, n_out * sub + 1) / sub * self.dt
        output = np.arange(1, n_out * sub + 1) % sub == 0
        last = grid[-1] if n_out else 0.0
        if T - last > 1e-9 * T:  # an irregular final output interval, subdivided too
            m = max(1, math.ceil((T - last) / self.check_step - 1e-9))
            grid = np.append(grid, last + (T - last) * np.arange(1, m + 1) / m)
            output = np.append(output, np.arange(1, m + 1) == m)
        grid[-1] = T
        return grid, output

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
        self.stats = {"integrator_calls": 0, "solver_failures": 0}
        if self.count_steps:
            self.stats["cvodes_steps"] = 0
        start = time.perf_counter()
        # The scan grid: output times, each output interval cut into `sub` scan intervals.
        grid, output = self._scan_grid(T)
        h_scan = min(self.dt, self.check_step)
        P0 = np.concatenate([p, np.zeros(self.ns), [F_d]])
        mode = (self._scan_data([0.0], [X], P0)[0][:, 0] > 0).astype(float)
        P = np.concatenate([p, mode, [F_d]])
        rows = Rows(0.0, X, mode)
        events: list[Event] = []
        t, k = 0.0, 0  # k: number of scan-grid points passed
        # Chunk length cap: doubled after each successful chunk, reset to SLOW_START after
        # an event and to 1 after a solver failure. What a chunk computes past a
        # crossing is discarded, so this bounds the waste by the time since the event.
        limit = SLOW_START
        next_report = 0.1
        try:
            self._check(0.0, X, P)
            g0, r0, _, _, a0 = self._scan_data([t], [X], P, full=True)
            while k < len(grid):
                if progress and t >= next_report * T:
                    print(f"  t = {t:7.3f} s ({100 * t / T:3.0f} %), {len(events)} events", file=sys.stderr)
                    next_report += 0.1
                n = 1
                if t == (grid[k - 1] if k else 0.0):  # on the grid (not just after an event)
                    n = min(self._chunk_length(g0[:, 0], r0[:, 0], a0[:, 0], h_scan, limit), len(grid) - k)
                    while n > 1 and abs((grid[k + n - 1] - t) - n * (grid[k] - t)) > 1e-9 * T:
                        n -= 1  # the irregular last point is taken on its own
                targets = grid[k:k + n]
                try:
                    Xs = self._integrate(X, P, t, targets[-1] - t, n)
                    limit = min(self.chunk, 2 * limit)
                except RuntimeError as exc:
                    self.stats["solver_failures"] += 1
                    limit = 1
                    if n > 1:
                        continue  # again, one scan interval at a time
                    # The old mode's dynamics may be singular just past a guard: if the
                    # guard is crossed before the failure, that is an event, not an error.
                    t, X, mode, P = self._past_failure(exc, t, X, targets[0] - t, p, F_d, mode, rows, events)
                    limit = SLOW_START
                    g0, r0, _, _, a0 = self._scan_data([t], [X], P, full=True)
                    continue
                ts = np.concatenate([[t], targets])
                g, r, sing, _, _ = self._scan_data(ts, np.vstack([X, Xs]), P)
                bad = ~np.all(np.isfinite(Xs), axis=1) | np.any(~(sing[:, 1:] > SINGULAR), axis=0)
                changed = np.any(ev.on_new_side(g[:, 1:], mode[:, None]), axis=0)
                suspect = ev.suspect_intervals(g, r, np.diff(ts), mode)
                flagged = np.nonzero(bad | changed | suspect)[0]
                first = int(flagged[0]) if len(flagged) else n
                rows.add(targets[:first], Xs[:first], mode, output[k:k + first])
                if first:
                    t, X, k = targets[first - 1], Xs[first - 1], k + first
                if first == n:
                    # the guard acceleration at the new start, by a difference of rates
                    # (it only sizes the next chunk)
                    g0, r0 = g[:, -1:], r[:, -1:]
                    a0 = (r[:, -1:] - r[:, -2:-1]) / (ts[-1] - ts[-2])
                    continue
                try:
                    found = self._refine(t, X, targets[first] - t, P, mode)
                except RuntimeError as exc:
                    t, X, mode, P = self._past_failure(exc, t, X, targets[first] - t, p, F_d, mode, rows, events)
                    g0, r0, _, _, a0 = self._scan_data([t], [X], P, full=True)
                    continue
                if found[0] == "event":
                    t, X, mode, P = self._switch(found, p, F_d, mode, rows, events)
                    limit = SLOW_START
                else:  # a false alarm of the Hermite check: take the re-integrated point
                    t, X = targets[first], found[2]  # (exactly on the grid)
                    self._check(t, X, P)
                    rows.add([t], [X], mode, output[k:k + 1])
                    k += 1
                g0, r0, _, _, a0 = self._scan_data([t], [X], P, full=True)
        except SimulationError as err:
            err.result = self._result(rows, p, F_d, events, start, status="failed", message=str(err))
            raise
        return self._result(rows, p, F_d, events, start)

    def _past_failure(self, exc, t, X, h, p, F_d, mode, rows, events):
        """CVODES failed in (t, t + h]. The old mode's dynamics may be singular just past a
        guard: if the guard is crossed before the failure, that is an event; else an error."""
        P = np.concatenate([p, mode, [F_d]])
        tau, X_ok = self._reach(X, P, t, h)
        found = ("none",)
        if tau > 0:
            try:
                found = self._refine(t, X, tau, P, mode)
            except RuntimeError:
                pass
        if found[0] != "event":
            raise self._failure(exc, t + tau, X_ok, P) from None
        return self._switch(found, p, F_d, mode, rows, events)

    def _switch(self, found, p, F_d, mode, rows, events):
        """Record a located event (left and right limits) and flip the switch."""
        _, t_e, X_e, j = found
        rows.add([t_e], [X_e], mode)
        mode = mode.copy()
        mode[j] = 1.0 - mode[j]
        P = np.concatenate([p, mode, [F_d]])
        events.append(Event(float(t_e), "contact" if mode[j] == 1.0 else "release", self.model.switches[j]))
        rows.add([t_e], [X_e], mode)
        self._check(t_e, X_e, P)
        return t_e, X_e, mode, P

    def _result(self, rows, p, F_d, events, start, status="ok", message=""):
        t, X, S = rows.arrays()
        n = len(t)
        P = np.column_stack([np.tile(p, (n, 1)), S, np.full(n, F_d)])
        key = ("result", n)
        if key not in self._cache:
            self._cache[key] = self._resultf.map(n)
        o = {name: v.full() for name, v in zip(self._result_names, self._cache[key](t, X.T, P.T))}
        V = o["V"].ravel()
        stats = dict(self.stats)
        stats.update(wall_time=time.perf_counter() - start, events=len(events),
                     functions_built=len(self._cache))
        return Result(
            model=self.model.name, controller=self.controller.name, t=t, q=X[:, 0], qdot=X[:, 1],
            x=o["x"].ravel(), F=o["F"].ravel(), F_d=np.full(n, F_d), int_F_err=X[:, 2],
            tau=o["tau"].ravel(), V=None if np.all(np.isnan(V)) else V, switches=S,
            switch_names=self.model.switches,
            theta_hat=X[:, 3:] if X.shape[1] > 3 else None, theta_star=o["theta_star"].T,
            theta_names=self.model.theta_names, theta_ids=self.model.theta_ids,
            events=events, stats=stats, status=status, message=message)


def simulate(controller: str | Controller = "adaptive", duration: float = 40.0, *,
             model: str | Model = "single_link", rtol: float = 1e-8, atol: float = 1e-10,
             dt: float = 0.01, **run_options) -> Result:
    """One-shot helper: ``Simulator(model, controller, ...).run(duration, ...)``."""
    return Simulator(model, controller, rtol=rtol, atol=atol, dt=dt).run(duration, **run_options)
