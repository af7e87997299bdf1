"""Simulate a closed loop with CVODES, locating every contact switch.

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
times, at most 4096). CVODES gets
the exact Jacobian from CasADi's AD of the SX graph. Integrators are built once per
Simulator (for sweeps: build once, call ``run`` many times).
"""

from __future__ import annotations

import copy
import math
import re
import sys
import time

import casadi as ca
import numpy as np

from apfc import expr, gains, jit
from apfc.closed_loop import Sensor, build
from apfc.controllers import Adaptive, Controller, Sampled, make
from apfc.cvodes import SINGULAR, Buffered, CallFailed, ModeIntegrator, regular as _regular
from apfc.model import Model, load
from apfc.result import Event, Result, Rows
from apfc.stops import Stops

__all__ = ["Simulator", "SimulationError", "SimulationStopped", "default_gains", "simulate", "with_default_gains"]


class SimulationError(RuntimeError):
    """The simulation stopped early. ``result`` holds what was computed up to ``t``."""

    def __init__(self, message: str, t: float, state: dict, result: Result | None = None):
        super().__init__(message)
        self.t, self.state, self.result = t, state, result


class SimulationStopped(SimulationError):
    """The run was stopped, not failed: a signal (``reason`` 'SIGINT' or 'SIGTERM') or a
    budget ('time budget', 'event budget'). ``exit_code`` is what a command exits with."""

    def __init__(self, message, t, state, reason: str, exit_code: int, result=None):
        super().__init__(message, t, state, result)
        self.reason, self.exit_code = reason, exit_code


MAX_ROWS = 20_000_000  # output rows of one run (duration / dt): memory is bounded up front
RTOL_RANGE, ATOL_RANGE = (1e-14, 0.1), (1e-20, 1.0)


def _finite(name, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def _in_range(name, value, bounds):
    value = _positive(name, value)
    if not bounds[0] <= value <= bounds[1]:
        raise ValueError(f"{name} must be in [{bounds[0]:g}, {bounds[1]:g}], got {value:g}")
    return value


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

    Every guard is checked at every internal CVODES step and at every output time, so a
    switch is missed only if it comes and goes inside one solver step; events are located
    to the solver's accuracy with no further knob.

    Parameters
    ----------
    model : str, path or Model
        Built-in name (default ``"single_link"``) or path of a generated module.
    controller : str or Controller
        ``"pi"``, ``"nonadaptive"``, ``"adaptive"`` (paper gains) or an instance.
    rtol, atol : float
        CVODES relative and absolute tolerances (default 1e-10, 1e-11: event times to
        about 1e-6 s over tens of contacts; see the README on what rtol buys).
    dt : float
        Output interval in seconds.
    check_step : float or None
        Longest internal CVODES step in seconds, hence the longest interval between two
        guard checks (default None: the solver's own steps).
    max_num_steps : int
        CVODES step limit per output interval.
    jit : bool
        Compile the functions CVODES calls to C, cached on disk (``apfc.jit``): about a
        quarter less time inside CVODES, after a first compilation of about a second.
    max_events : int
        A run that reaches this many events stops (``SimulationStopped``, partial result
        kept): a chattering contact cannot run forever.
    max_seconds : float or None
        A run that takes longer (wall time) stops likewise.
    F_d : float or str, or a list of them
        The desired force in N: a number (the default for ``run``; each run may give
        another) or an expression of time t such as ``"2 + 0.5*sin(2*t)"`` (parsed safely,
        ``apfc.expr``), tracked by every run. For an n-joint model, a list of n such
        components.
    nominal : dict, optional
        The scenario (``duration``, ``q0``, ``qdot0``, ``params``) of the nominal run from
        which ``apfc.gains`` sets the adaptation gains no one gave (default: 40 s from rest
        at q = 0, default parameters). The gains it set are ``default_gains``.
    sensor : Sensor or (stiffness, damping), optional
        A compliant force sensor between the end-effector and the mass (``apfc.closed_loop.
        Sensor``): the mass's position x_m and rate become states, the contact guards act
        on x_m, and each run starts with the sensor relaxed (x_m = x(q0), x_m' = J q0').
        Default None: the paper's rigid attachment.
    stop_outside_range : bool
        Stop a run (a SimulationError naming joint, range and state) where q leaves the
        model's operating range (its file's q_range, where derive checked J), instead of
        integrating a model no one vouched for there. Default False: the paper's PI run
        turns the link over, and reproducing it needs that.
    """

    def __init__(self, model: str | Model = "single_link", controller: str | Controller = "adaptive",
                 *, rtol: float = 1e-10, atol: float = 1e-11, dt: float = 0.01,
                 check_step: float | None = None, max_num_steps: int = 100000, jit: bool = False,
                 F_d: float | str | list | None = None, nominal: dict | None = None, max_events: int = 100_000,
                 max_seconds: float | None = None, sensor: Sensor | tuple | None = None,
                 stop_outside_range: bool = False):
        if sensor is not None and not isinstance(sensor, Sensor):
            if not (isinstance(sensor, (tuple, list)) and len(sensor) in (1, 2)):
                raise ValueError(f"sensor must be a Sensor(stiffness, damping) or a pair (stiffness, damping), "
                                 f"got {sensor!r}")
            sensor = Sensor(*sensor)
        self.sensor = sensor
        self.rtol, self.atol = _in_range("rtol", rtol, RTOL_RANGE), _in_range("atol", atol, ATOL_RANGE)
        if int(max_events) != max_events or max_events < 1:
            raise ValueError(f"max_events must be a positive integer, got {max_events}")
        self.max_events = int(max_events)
        self.max_seconds = None if max_seconds is None else _positive("max_seconds", max_seconds)
        self.dt = _positive("dt", dt)
        self.check_step = None if check_step is None else _positive("check_step", check_step)
        self.model = load(model)
        if F_d is None:  # the mechanism file's [start], else 2 N (on every component)
            F_d = self.model.start.get("F_d", 2.0 if self.model.n == 1 else [2.0] * self.model.n)
        self.controller = make(controller) if isinstance(controller, str) else controller
        self.default_gains: dict = {}
        if isinstance(self.controller, Adaptive) and self.controller.missing_gains(self.model):
            self.controller = self._with_default_gains(self.controller, F_d, nominal or {})
        sampled = self.controller if isinstance(self.controller, Sampled) else None
        if sampled and isinstance(sampled.inner, Adaptive) and sampled.inner.missing_gains(self.model):
            inner = self._with_default_gains(sampled.inner, F_d, nominal or {})
            self.controller = sampled = Sampled(inner, sampled.rate, sampled.noise_F, sampled.noise_q,
                                                sampled.tau_max, sampled.seed)
        if sampled:
            self.dt = 1.0 / sampled.rate  # the output grid is the sample grid
        self.F_d, desired = self._desired(F_d)
        if desired is not None:  # F_d(t) at given times, to refuse a non-finite one up front
            t_sym = ca.SX.sym("t")
            self._F_d_of_t = ca.Function("F_d_of_t", [t_sym], [desired(t_sym)])
        self.stop_outside_range = bool(stop_outside_range)
        self.loop = lp = build(self.model, self.controller, desired, sensor, self.stop_outside_range)
        self._np = lp.plant_states  # states before the controller's
        max_step = None if self.check_step is None else self.check_step / self.dt
        self._mode = ModeIntegrator(lp, self.rtol, self.atol, max_step, max_num_steps, jit=jit)
        out = dict(zip(lp.outputs.name_out(), lp.outputs(lp.t, lp.X, lp.P)))
        self.ns = lp.S.numel()
        self._scan = Buffered(ca.Function("scan", [lp.t, lp.X, lp.P], [
            out["guard"], out["guard_rate"], out["singularity"], lp.rhs]))
        self._result_names = ["x", "F", "F_d", "tau", "V", "theta_star"]
        self._resultf = self._function("apfc_result", [lp.t, lp.X, lp.P], [out[k] for k in self._result_names])
        self._maps: dict = {}
        self.stats: dict = {}
        self._stops = Stops()
        if sampled:  # the control step (apfc.step, what the C code runs) and the force measured
            from apfc.step import control_step

            self._control = Buffered(control_step(self.model, sampled.inner))
            self._measure = Buffered(ca.Function("measure", [lp.t, lp.X, lp.P], [out["F"], out["F_d"]]))

    def _desired(self, F_d):
        """(F_d as kept, desired(t) or None): a number or an expression of t for one joint;
        n of them (a list) for n joints. Expressions are refused now, by name."""
        n = self.model.n
        if n == 1 and not isinstance(F_d, (list, tuple)):
            F_d = [F_d]
        if not isinstance(F_d, (list, tuple)) or len(F_d) != n:
            raise ValueError(f"F_d must give {n} components for the {n}-joint model {self.model.name} "
                             f"({', '.join(self.model.component_names('F_d'))}), got {F_d!r}")
        names = self.model.component_names("F_d")
        values = []
        for name, v in zip(names, F_d):
            if isinstance(v, str):
                expr.function(v, ["t"], name)
                values.append(v)
            else:
                values.append(_finite(name, v))
        kept = values[0] if n == 1 else tuple(values)
        if not any(isinstance(v, str) for v in values):
            return kept, None

        def desired(t):
            return ca.vertcat(*[expr.parse(v, {"t": t}, nm) if isinstance(v, str) else v
                                for nm, v in zip(names, values)])
        return kept, desired

    def _check_desired(self, times) -> None:
        """Refuse an F_d(t) that is not finite at some output time (log(t) at 0, 1/(t - 1))."""
        values = np.array(self._F_d_of_t.map(len(times))(times)).reshape(self.model.n, -1)
        bad = ~np.isfinite(values)
        if np.any(bad):
            i, k = (int(v[0]) for v in np.nonzero(bad))
            names = self.model.component_names("F_d")
            given = self.F_d if isinstance(self.F_d, tuple) else (self.F_d,)
            raise ValueError(f"F_d: {names[i]} = {given[i]} is not finite at t = {times[k]:g} s "
                             f"({values[i, k]})")

    def _tracks(self) -> bool:
        """Whether this Simulator tracks an F_d(t) given as expressions."""
        values = self.F_d if isinstance(self.F_d, tuple) else (self.F_d,)
        return any(isinstance(v, str) for v in values)

    def _with_default_gains(self, ctrl, F_d, nominal):
        """The adaptive controller with ``apfc.gains``' defaults for its missing groups."""
        missing = ctrl.missing_gains(self.model)
        rule = default_gains(self.model, K_i=ctrl.K_i, F_d=F_d, **nominal)
        self.default_gains = {n: rule[n] for n in missing}
        out = copy.copy(ctrl)  # every other option (theta0, robust modifications) kept
        out.gamma = {**ctrl.gains(self.model), **self.default_gains}
        return out

    def _function(self, name, args, outs) -> ca.Function:
        """A CasADi Function, compiled when the integrators are (``jit``)."""
        opts = self._mode.jit_options(name)
        if opts:
            try:
                with jit.building():
                    return ca.Function(name, args, outs, opts)
            except RuntimeError as err:
                jit.warn(f"compilation failed: {str(err).strip().splitlines()[-1][:100]}")
        return ca.Function(name, args, outs)

    # -- point evaluations ----------------------------------------------------------------
    def _point(self, t, X, P):
        """(guard, guard rate, singularity ratios, rhs) at one point, as copies."""
        S = self._scan
        S.args[0][0, 0], S.args[1][:, 0], S.args[2][:, 0] = t, X, P
        S()
        return tuple(r[:, 0].copy() for r in S.res)

    def _state_text(self, X) -> str:
        return ", ".join(f"{n}={v:.6g}" for n, v in zip(self.loop.state_names, X))

    def _state(self, X) -> dict:
        return dict(zip(self.loop.state_names, map(float, X)))

    def _check(self, t, X, P):
        """Raise a clear error where the state is not finite or a law is singular."""
        if not np.all(np.isfinite(X)):
            raise SimulationError(f"non-finite state at t={t:.6g} s: {self._state_text(X)}", t, self._state(X))
        ratio = self._point(t, X, P)[2]
        bad = np.nonzero(~(ratio > SINGULAR))[0]
        if len(bad):
            i = bad[0]
            if np.isnan(ratio[i]):
                raise SimulationError(
                    f"ill-posed at t={t:.6g} s: {self.loop.singularity_names[i]} is not defined (NaN) "
                    f"at the state {self._state_text(X)}; is it outside the mechanism's range?", t, self._state(X))
            raise SimulationError(
                f"ill-posed at t={t:.6g} s: {self.loop.singularity_names[i]} vanishes "
                f"(|value|/scale = {ratio[i]:.3g}); state {self._state_text(X)}", t, self._state(X))

    # -- integration ------------------------------------------------------------------------
    def _advance(self, X, P, t, times):
        """(times, Xs, w) from one CVODES call. A failing call keeps the output times it
        completed and returns them: if the mode froze before the failure, for the event to
        be handled (a call is never integrated again for a freeze), else the next call, from
        the last of them, covers the failing interval alone. A failing single interval
        is bisected: if the mode froze before the failure, that point is returned likewise,
        else the failure is raised as a SimulationError naming time, state and nearest
        singularity."""
        try:
            return (times, *self._mode.advance(X, P, t, times))
        except CallFailed as exc:
            if self._stops.reason:  # a signal or the time budget, not a solver failure
                raise KeyboardInterrupt from None
            self.stats["solver_failures"] += 1
            done = len(exc.Xs)
            if done:
                if exc.w[-1] == 0:
                    self._retry_at = times[done - 1]  # the next call: the failing interval alone
                return times[:done], exc.Xs, exc.w
            if len(times) > 1:
                return self._advance(X, P, t, times[:1])
            failure = exc
        lo, hi, X_lo = 0.0, times[0] - t, X
        while hi - lo > 1e-9 * (times[0] - t):
            mid = 0.5 * (lo + hi)
            try:
                Xs, w = self._mode.advance(X, P, t, np.array([t + mid]))
            except RuntimeError:
                if self._stops.reason:
                    raise KeyboardInterrupt from None
                hi = mid
                continue
            if not np.all(np.isfinite(Xs)):
                hi = mid
                continue
            lo, X_lo = mid, Xs[0]
            if w[0] > 0:  # frozen: a guard was crossed before the failure
                return np.array([t + mid]), Xs, w
        flag = re.search(r'returned "(\w+)"', str(failure))
        flag = flag.group(1) if flag else str(failure).strip().splitlines()[-1][:120]
        ratio = self._point(t + lo, X_lo, P)[2]
        order = np.argsort(ratio)
        near = [i for i in order if ratio[i] < 1e-2] or [int(order[0])]  # every one it is close to
        what = "; ".join(f"{self.loop.singularity_names[i]}, |value|/scale = {ratio[i]:.3g}" for i in near)
        raise SimulationError(
            f"CVODES failed at t={t + lo:.9g} s ({flag}); state {self._state_text(X_lo)}; "
            f"nearest singularit{'ies' if len(near) > 1 else 'y'}: {what}{self._sensor_hint()}", t + lo,
            self._state(X_lo))

    def _sensor_hint(self) -> str:
        """With a compliant sensor, the likeliest cause of a blow-up (README, "A compliant sensor")."""
        if self.sensor is None:
            return ""
        return (f"; with a compliant sensor (k_s = {self.sensor.stiffness:g}, b_s = {self.sensor.damping:g}) an "
                "integral force law needs enough sensor damping for its K_i (README, 'A compliant sensor': "
                "for one joint, b_s > K_i H (m J/den)^2 in the stiff limit, K_i H/J^2 for the non-adaptive "
                "law); if it is short of that, give more --sensor-damping or a lower --K-i")

    def _components(self, name, value) -> np.ndarray:
        """``value`` as n finite numbers: a number (one joint; for n joints, all alike) or n."""
        n = self.model.n
        vals = np.atleast_1d(np.array(value, dtype=object))
        if vals.ndim != 1 or len(vals) not in (1, n):
            raise ValueError(f"{name} must be a number or {n} numbers "
                             f"({', '.join(self.model.coordinates)}), got {value!r}")
        out = np.array([_finite(name, v) for v in vals])
        return np.repeat(out, n) if len(out) == 1 else out

    def _grid(self, T):
        """Output times in (0, T]: multiples of dt, and T."""
        n = int(math.floor(T / self.dt + 1e-9))
        grid = np.arange(1, n + 1) * self.dt
        if n == 0 or T - grid[-1] > 1e-9 * T:
            grid = np.append(grid, T)
        grid[-1] = T
        return grid

    # -- the run ------------------------------------------------------------------------
    def run(self, duration: float = 40.0, *, q0=None, qdot0=None,
            int_F_err0: float = 0.0, params: dict | None = None, F_d: float | None = None,
            progress: bool | None = None) -> Result:
        """Simulate from t = 0 to ``duration`` seconds. ``F_d`` (N) is a step applied at
        t = 0 (default: the Simulator's); a Simulator built with F_d(t) tracks that.
        ``progress``: print progress to stderr (default: on a terminal, after 2 s).

        Raises ``SimulationError`` (with the partial ``result``) when the solver fails or
        the closed loop becomes ill-posed, and ``SimulationStopped`` (likewise) on Ctrl-C,
        SIGTERM or a budget.
        """
        T = _positive("duration", duration)
        n_rows = T / self.dt * (2 if isinstance(self.controller, Sampled) else 1)  # a sample: two rows
        if n_rows > MAX_ROWS:
            mem = n_rows * (self.loop.nx + 8) * 8 / 1e9
            what = ("duration x rate x 2 (two rows per sample)" if isinstance(self.controller, Sampled)
                    else "duration / dt")
            fix = "a lower rate" if isinstance(self.controller, Sampled) else "a larger dt"
            raise ValueError(f"{what} = {n_rows:.3g} output rows (about {mem:.3g} GB; limit {MAX_ROWS:.0e}): "
                             f"give {fix} or a shorter duration")
        q0 = self.model.start.get("q0", 0.0) if q0 is None else q0
        qdot0 = self.model.start.get("qdot0", 0.0) if qdot0 is None else qdot0
        q0, qdot0, int_F_err0 = (self._components(nm, v) for nm, v in
                                 (("q0", q0), ("qdot0", qdot0), ("int_F_err0", int_F_err0)))
        n = self.model.n
        if self._tracks():
            if F_d is not None:
                raise ValueError(f"this Simulator tracks F_d(t) = {self.F_d}; build another for a constant F_d")
            F_d = np.zeros(n)  # unused: the closed loop reads its expression
        else:
            F_d = np.array(self._desired(self.F_d if F_d is None else F_d)[0], dtype=float).reshape(n)
        for i, (name, value) in enumerate(zip(self.model.coordinates, q0)):
            rng = self.model.q_ranges[i] if self.model.q_ranges else None
            if rng is not None and not rng[0] <= value <= rng[1]:
                label = "q0" if n == 1 else f"q0 ({name})"
                field = "q_range" if n == 1 else f"q_range[{i + 1}]"
                raise ValueError(f"{label} = {value:g} is outside the operating range of {self.model.name}, "
                                 f"{field} = [{rng[0]:g}, {rng[1]:g}] (its file's kinematics.{field})")
        p = self.model.params(params)
        X = np.concatenate([q0, qdot0, self._relaxed_sensor(q0, qdot0, p),
                            self.controller.initial_state(self.model, int_F_err0)])
        self.stats = {"solver_failures": 0}
        self._retried = None  # the time of the last unconfirmed freeze integrated again
        self._retry_at = None  # the last output time a failed call completed
        self._mode.reset_totals()
        start = time.perf_counter()
        grid = self._grid(T)
        if self._tracks():
            self._check_desired(np.concatenate([[0.0], grid]))
        P = np.concatenate([p, np.zeros(self.ns), F_d])
        mode = (self._point(0.0, X, P)[0] > 0).astype(float)
        P = np.concatenate([p, mode, F_d])
        rows = Rows(0.0, X, mode)
        sampled = self.controller if isinstance(self.controller, Sampled) else None
        noise = np.random.default_rng(sampled.seed) if sampled else None
        t_sample = 0.0  # the next sample time
        events: list[Event] = []
        t, k = 0.0, 0  # k: output times passed (grid[:k] <= t)
        next_report, last_print = 0.1, 0.0
        if progress is None:  # on a terminal, for runs longer than a few seconds
            progress = sys.stderr.isatty() and "auto"
        with Stops(self.max_seconds) as self._stops:
            self._mode.stops = self._stops
            try:
                self._check(0.0, X, P)
                while k < len(grid):
                    if self._stops.reason:
                        raise KeyboardInterrupt
                    elapsed = time.perf_counter() - start
                    if self.max_seconds and elapsed > self.max_seconds:
                        self._stops.reason = self._stops.reason or "time budget"
                        raise KeyboardInterrupt
                    due = t >= next_report * T or elapsed > last_print + 10.0  # also when stuck
                    if progress and due and (progress is True or elapsed > 2.0):
                        print(f"  t = {t:7.3f} s ({100 * t / T:3.0f} %), {len(events)} events, "
                              f"{elapsed:.1f} s", file=sys.stderr)
                        next_report = (math.floor(10 * t / T) + 1) / 10
                        last_print = elapsed
                    if sampled and t >= t_sample - 1e-12 * max(1.0, t_sample):
                        X = self._sample(t, X, P, mode, noise)
                        rows.add([t], [X], mode)
                        t_sample = grid[k] if k < len(grid) else np.inf  # the next output time
                    t, X, k, mode, P = self._step(t, X, k, mode, P, p, F_d, grid, rows, events)
            except KeyboardInterrupt:
                if not self._stops.reason:
                    raise
                err = self._stopped(t, X, len(events))
                err.result = self._result(rows, p, F_d, events, start, status=err.status, message=str(err))
                raise err from None
            except SimulationError as err:
                err.result = self._result(rows, p, F_d, events, start, status="failed", message=str(err))
                raise
            finally:
                self._mode.stops = None
        return self._result(rows, p, F_d, events, start)

    def _step(self, t, X, k, mode, P, p, F_d, grid, rows, events):
        """One CVODES call from (t, X): its rows, and the event it froze at, if any.
        Returns (t, X, output times passed, mode, P)."""
        on_grid = t == (grid[k - 1] if k else 0.0)
        # after an event the first call reaches the next output time only, so that every
        # later call integrates a regular grid at one speed
        # (a sampled law: one sample interval per call, its torque held)
        many = on_grid and not isinstance(self.controller, Sampled) and t != self._retry_at
        # a last interval other than dt (shorter, or longer by round-off: ``_grid`` puts T
        # there) gets a call of its own: a call's intervals are regular
        end = len(grid) - int(len(grid) > 1 and not _regular(grid[-1] - grid[-2], self.dt, grid[-1]))
        times = grid[k:k + self._mode.fit(end - k)] if many and k < end else grid[k:k + 1]
        times, Xs, w = self._advance(X, P, t, times)
        if w[-1] == 0.0:  # no step ended past a guard
            rows.add(times, Xs, mode)
            return times[-1], Xs[-1], k + len(times), mode, P
        t, X, mode, P, passed = self._event(t, X, times, Xs, w[-1], p, F_d, mode, rows, events)
        if len(events) >= self.max_events:
            self._stops.reason = "event budget"
            raise KeyboardInterrupt
        return t, X, k + passed, mode, P

    def _sample(self, t, X, P, mode, noise):
        """A sample at t: measure (with noise), run the control step, hold its torque
        (saturated) and keep the law's next state. Returns the state after the update."""
        n, ctrl = self.model.n, self.controller
        M = self._measure
        M.args[0][0, 0], M.args[1][:, 0], M.args[2][:, 0] = t, X, P
        M()
        F, F_d = M.res[0][:, 0].copy(), M.res[1][:, 0].copy()
        q, qdot, xc = X[:n].copy(), X[n:2 * n], X[self._np + n:]
        if ctrl.noise_q:
            q = q + noise.normal(0.0, ctrl.noise_q, n)
        if ctrl.noise_F:
            F = F + noise.normal(0.0, ctrl.noise_F, n)
        S = self._control
        for arg, value in zip(S.args, (q, qdot, F, F_d, xc, 1.0 / ctrl.rate, mode)):
            arg.reshape(-1, order="F")[:] = value
        S()
        tau, xc_next = S.res[0][:, 0], S.res[1][:, 0]
        if ctrl.tau_max is not None:
            clipped = np.clip(tau, -ctrl.tau_max, ctrl.tau_max)
            if np.any(clipped != tau):
                self.stats["saturated_samples"] = self.stats.get("saturated_samples", 0) + 1
            tau = clipped
        self.stats["samples"] = self.stats.get("samples", 0) + 1
        out = X.copy()
        out[self._np:self._np + n], out[self._np + n:] = tau, xc_next
        if not np.all(np.isfinite(out)):
            raise SimulationError(f"the control step gave a non-finite torque or state at t={t:.6g} s; "
                                  f"state {self._state_text(X)}", t, self._state(X))
        return out

    def _relaxed_sensor(self, q0, qdot0, p) -> np.ndarray:
        """x_m = x(q0), x_m' = J q0': a compliant sensor starts relaxed (none: empty)."""
        if self.sensor is None:
            return np.zeros(0)
        out = self.model.joint_space(q0, qdot0, p, np.zeros(len(self.model.switches)))
        return np.concatenate([out[0].full().ravel(), out[1].full().ravel()])

    def _stopped(self, t, X, n_events) -> SimulationStopped:
        """The exception of a stopped run, with its one-line message."""
        reason = self._stops.reason
        why = {"SIGINT": "interrupted (SIGINT)", "SIGTERM": "terminated (SIGTERM)",
               "time budget": f"stopped: the run took longer than max_seconds = {self.max_seconds:g} s"
                              if self.max_seconds else "stopped: time budget",
               "event budget": f"stopped: {n_events} events, the event budget (max_events; a chattering "
                               "contact?)"}[reason]
        err = SimulationStopped(f"{why} at t={t:.6g} s; state {self._state_text(X)}", t, self._state(X),
                                reason, self._stops.exit_code)
        err.status = "interrupted" if reason in ("SIGINT", "SIGTERM") else "stopped"
        return err

    def _event(self, t, X, times, Xs, w_end, p, F_d, mode, rows, events):
        """A call froze past a guard (or at a singularity): locate the crossing, record it,
        flip the switch. Returns (t_e, X_e, mode, P, output times passed)."""
        F_d = np.atleast_1d(F_d)
        P = np.concatenate([p, mode, F_d])
        X_f, t_f = Xs[-1], times[-1] - w_end
        g, rate, ratio, f = self._point(t_f, X_f, P)
        fired = (g > 0) != (mode > 0.5)
        with np.errstate(divide="ignore", invalid="ignore"):
            ago = np.nan_to_num(np.where(rate != 0, g / rate, np.inf), nan=np.inf)  # crossed this long ago
        horizon = 1e-6 * max(1.0, abs(t_f))
        if not np.any(fired):
            i = int(np.argmin(ratio))
            if not ratio[i] > SINGULAR:
                before = times < t_f
                rows.add(times[before], Xs[before], mode)  # the rows up to the freeze stand
                raise SimulationError(
                    f"ill-posed at t={t_f:.9g} s: {self.loop.singularity_names[i]} vanishes "
                    f"(|value|/scale = {ratio[i]:.3g}); state {self._state_text(X_f)}", t_f, self._state(X_f))
            j = int(np.argmin(np.abs(ago)))
            if abs(ago[j]) <= horizon:
                fired[j] = True  # at the guard to round-off: the crossing is this close ahead
            elif self._retried != t_f:
                # w counts a Newton iterate past a guard that the accepted state is not:
                # the rows before the freeze stand; integrate again from the last of them, once
                self._retried = t_f
                keep = times < t_f - 1e-9 * max(1.0, abs(t_f))
                rows.add(times[keep], Xs[keep], mode)
                if np.any(keep):
                    return times[keep][-1], Xs[keep][-1], mode, P, int(np.count_nonzero(keep))
                return t, X, mode, P, 0
            else:  # again there: a switch below the solver's resolution
                raise SimulationError(
                    f"unresolved switch at t={t_f:.9g} s: a CVODES step ended on the other side of "
                    f"the guard of {self.model.switches[j]!r} (now {g[j]:.3g}), below the solver's "
                    f"resolution; tighten rtol/atol; state {self._state_text(X_f)}", t_f, self._state(X_f))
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
            g_try = self._point(t_f - step, X_try, P)[0]
            if (g_try[j] > 0) == new_positive:
                t_e, X_e, g_e = t_f - step, X_try, g_try
                break
        else:
            if (g[j] > 0) != new_positive:
                raise SimulationError(
                    f"unresolved switch at t={t_f:.9g} s: the guard of {self.model.switches[j]!r} "
                    f"stays at {g[j]:.3g}, on neither side within round-off; tighten rtol/atol; "
                    f"state {self._state_text(X_f)}", t_f, self._state(X_f))
        keep = times < t_e
        rows.add(times[keep], Xs[keep], mode)
        new = (g_e > 0).astype(float)
        rows.add([t_e], [X_e], mode)
        for i in np.nonzero(new != mode)[0]:
            events.append(Event(float(t_e), "contact" if new[i] else "release", self.model.switches[i]))
        rows.add([t_e], [X_e], new)
        P = np.concatenate([p, new, F_d])
        self._check(t_e, X_e, P)
        return t_e, X_e, new, P, int(np.count_nonzero(keep))

    def _result(self, rows, p, F_d, events, start, status="ok", message=""):
        t, X, S = rows.arrays()
        n = len(t)
        P = np.column_stack([np.tile(p, (n, 1)), S, np.tile(F_d, (n, 1))])
        if n not in self._maps:  # one size at a time (repeated runs repeat sizes)
            self._maps = {n: Buffered(self._resultf.map(n))}
        B = self._maps[n]
        B.args[0][0], B.args[1][:], B.args[2][:] = t, X.T, P.T
        B()
        o = {name: r.copy() for name, r in zip(self._result_names, B.res)}
        V = o["V"].ravel()
        stats = dict(self.stats)
        stats.update({f"cvodes_{k}": v for k, v in self._mode.totals.items()})
        stats.update(wall_time=time.perf_counter() - start, events=len(events))
        m, k = self.model, self.model.n
        vec = (lambda a: a.ravel()) if k == 1 else (lambda a: a.T.copy())  # noqa: E731
        ctrl = X[:, self._np + self.controller.held_states(m):]
        return Result(
            model=m.name, controller=self.controller.name, t=t, q=vec(X[:, :k].T), qdot=vec(X[:, k:2 * k].T),
            x=vec(o["x"]), F=vec(o["F"]), F_d=vec(o["F_d"]), int_F_err=vec(ctrl[:, :k].T),
            tau=vec(o["tau"]), V=None if np.all(np.isnan(V)) else V, switches=S,
            switch_names=m.switches,
            theta_hat=ctrl[:, k:] if ctrl.shape[1] > k else None, theta_star=o["theta_star"].T,
            theta_names=m.theta_names, theta_ids=m.theta_ids,
            events=events, stats=stats, status=status, message=message, joint=m.joint,
            coordinates=m.coordinates, endpoint=m.endpoint,
            x_m=vec(X[:, 2 * k:3 * k].T) if self.sensor else None)


def default_gains(model: str | Model, K_i: float = 800.0, F_d=None, duration: float = 40.0, q0=None,
                  qdot0=None, params: dict | None = None) -> dict[str, float]:
    """Gamma per parameter group by ``apfc.gains.rule`` for ``model`` under the adaptive
    law with gain ``K_i`` and desired force ``F_d`` (a number or an expression of t), from
    a nominal non-adaptive run of ``duration`` seconds from (q0, qdot0) at ``params``;
    F_d, q0 and qdot0 default to the Simulator's (the mechanism file's [start], else 2 N,
    0, 0). A nominal run that stops is a ValueError naming it."""
    model = load(model)

    def run_nominal(law):
        try:
            return Simulator(model, law, F_d=F_d).run(duration, q0=q0, qdot0=qdot0, params=params)
        except SimulationError as err:
            raise ValueError(f"default adaptation gains: the nominal (non-adaptive) run stopped: {err}") from None

    return gains.rule(model, run_nominal, K_i=K_i, params=params)


def with_default_gains(model: str | Model, controller: str | Controller, params: dict | None = None) -> Controller:
    """``controller`` as a Simulator of ``model``'s default scenario at ``params`` runs
    it: an adaptive law (sampled or not) gets ``default_gains`` for the groups neither it
    nor the model's table gives; any other controller is returned as it is. For
    ``apfc.step.control_step`` and ``generate``, which need every gain."""
    model = load(model)
    ctrl = make(controller) if isinstance(controller, str) else controller
    inner = getattr(ctrl, "inner", ctrl)
    if not (isinstance(inner, Adaptive) and inner.missing_gains(model)):
        return ctrl
    return Simulator(model, ctrl, nominal={"params": params or {}}).controller


def simulate(controller: str | Controller = "adaptive", duration: float = 40.0, *,
             model: str | Model = "single_link", rtol: float = 1e-10, atol: float = 1e-11,
             dt: float = 0.01, **run_options) -> Result:
    """One-shot helper: ``Simulator(model, controller, ...).run(duration, ...)``."""
    return Simulator(model, controller, rtol=rtol, atol=atol, dt=dt).run(duration, **run_options)
