"""The Simulator: a scenario resolved, then run on the layers below, in one place.

A Simulator resolves what a run needs (the model, the law and its default gains, F_d,
the sensor), builds the closed loop (``apfc.closed_loop``) and runs it on the hybrid
integrator (``apfc.hybrid``: one contact mode at a time, every guard checked at every
solver step, events located), with the samples of a fixed-rate law around it
(``apfc.sampling``). Here and only here: the output grid, the budgets (rows, events,
wall time), signals (``apfc.stops``), progress, and the result assembled. Integrators are
built once per Simulator (for sweeps: build once, call ``run`` many times).
"""

from __future__ import annotations

import math
import sys
import time

import casadi as ca
import numpy as np

from apfc import gains, watch
from apfc import jit as _jit  # the module, where the argument ``jit`` hides its name
from apfc.closed_loop import Sensor, build
from apfc.controllers import Adaptive, Controller, Sampled, make
from apfc.desired import DesiredForce, default_F_d, finite, resolve
from apfc.files import memory_available
from apfc.hybrid import HybridIntegrator, SimulationError
from apfc.model import Model, load
from apfc.result import Event, Result, Rows, law_states
from apfc.sampling import SampledLoop
from apfc.stops import Interrupted, Stops, budget

__all__ = ["Simulator", "SimulationError", "SimulationStopped", "default_gains", "simulate", "with_default_gains"]


class SimulationStopped(SimulationError):
    """The run was stopped, not failed: a signal (``reason`` 'SIGINT' or 'SIGTERM') or a
    budget ('time budget', 'event budget'). ``exit_code`` is what a command exits with."""

    def __init__(self, message, t, state, reason: str, exit_code: int, result=None):
        super().__init__(message, t, state, result)
        self.reason, self.exit_code = reason, exit_code


GROWTH = 1e6  # a rate, integral of F~ or estimate this many times its scale: the run has diverged
MAX_ROWS = 20_000_000  # output rows of one run (duration / dt): memory is bounded up front
RESULT_CHUNK = 65_536  # rows the result function's map evaluates per call, at most
RESULT_UNROLL = 16  # rows the result function evaluates at a time
RTOL_RANGE, ATOL_RANGE = (1e-14, 0.1), (1e-20, 1.0)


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
    rtol : float
        CVODES relative tolerance (default 1e-10; with ``atol``, event times to about
        1e-6 s over tens of contacts; see docs/benchmarks.md, 'What rtol buys').
    atol : float
        CVODES absolute tolerance (default 1e-11).
    dt : float
        Output interval in seconds.
    check_step : float or None
        Longest internal CVODES step in seconds, hence the longest interval between two
        guard checks (default None: the solver's own steps).
    max_num_steps : int
        CVODES step limit per output interval.
    jit : bool or None
        True: compile the functions CVODES calls to C, cached on disk (``apfc.jit``): about
        a quarter less time inside CVODES, after a first compilation of about a second.
        None (default): where a C compiler exists, compile a sampled run's batches where a
        first compilation pays back (``apfc.sampling.compile_pays``: a million samples
        or more, 500 s at 2 kHz), and the functions CVODES calls from a
        Simulator's second run on (a Simulator run again, by a study or a script, pays a
        compilation once; a single run does not). False: compile nothing. Compiled or not,
        runs are the same to the bit.
    max_events : int
        A run that reaches this many events stops (``SimulationStopped``, partial result
        kept): a chattering contact cannot run forever.
    max_seconds : float or None
        A run that takes longer (wall time) stops likewise. None (default): the budget
        of the command that runs it (``apfc.stops.budget``; every ``apfc`` command sets
        one), else none.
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
    batches : bool
        A sampled law: run as many samples per CasADi call as can be vouched for
        (``apfc.sampling``: Dormand-Prince 5(4) with its error held to rtol/atol and every
        guard checked at every stage; an interval with an event goes through CVODES).
        Default True; False takes every sample through CVODES (a reference, 10-20x slower).
    stop_outside_range : bool
        Stop a run (a SimulationError naming joint, range and state) where q leaves the
        model's operating range (its file's q_range, where derive checked J), instead of
        integrating a model no one vouched for there. Default False: the paper's PI run
        turns the link over, and reproducing it needs that.
    tau_max : float or None
        Saturate every torque component of a continuous law at +-tau_max (N m or N): two
        switches per component (``tau_high``, ``tau_low``; events 'saturate' and
        'desaturate'), located like contacts, the applied torque exactly the bound while
        one is on. Default None. (A sampled law saturates at its samples: its own
        ``tau_max``.)
    tunable : bool
        Make the law's gains (``Controller.tunable``: K_i, K_p, Gamma; not the robust
        options, nor a sampled law's, which are its control step's constants) parameters
        of the compiled functions, so that ``run(gains=...)`` changes them with no
        rebuild (a study over gains). A run is the same to the bit either way (a test).
        Default False.
    """

    def __init__(self, model: str | Model = "single_link", controller: str | Controller = "adaptive",
                 *, rtol: float = 1e-10, atol: float = 1e-11, dt: float = 0.01,
                 check_step: float | None = None, max_num_steps: int = 100000, jit: bool | None = None,
                 F_d: float | str | list | None = None, nominal: dict | None = None, max_events: int = 100_000,
                 max_seconds: float | None = None, sensor: Sensor | tuple | None = None,
                 stop_outside_range: bool = False, batches: bool = True, tunable: bool = False,
                 tau_max: float | None = None):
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
            F_d = default_F_d(self.model)
        controller = make(controller) if isinstance(controller, str) else controller
        nominal = {"max_seconds": self.max_seconds or NOMINAL_SECONDS, **(nominal or {})}  # its own budget
        self.controller, self.default_gains = _fill_gains(self.model, controller, F_d, nominal)
        sampled = self.controller if isinstance(self.controller, Sampled) else None
        if sampled:
            self.dt = 1.0 / sampled.rate  # the output grid is the sample grid
        self.desired = DesiredForce(self.model, F_d)
        self.F_d, desired = self.desired.kept, self.desired.expression
        self.stop_outside_range = bool(stop_outside_range)
        if tau_max is not None:
            if sampled:
                raise ValueError("tau_max: a sampled law saturates at its samples; give it to the law "
                                 "(Sampled(..., tau_max=...), --tau-max with --rate)")
            tau_max = _positive("tau_max", tau_max)
        self.tau_max = tau_max
        self.loop = lp = build(self.model, self.controller, desired, sensor, self.stop_outside_range, tunable,
                               tau_max)
        self.gains = {k: v.copy() for k, v in self.controller.tunable(self.model).items() if k in lp.gains}
        self._np = lp.plant_states  # states before the controller's
        max_step = None if self.check_step is None else self.check_step / self.dt
        self.hybrid = HybridIntegrator(lp, self.model, self.rtol, self.atol, max_step, max_num_steps, jit is True, self.dt,
                                       one_interval=sampled is not None, hint=self._sensor_hint())
        self.ns = lp.S.numel()
        self._result_names = ["x", "F", "F_d", "tau", "V", "theta_star"]
        self._resultf = self._result_function()
        self._maps: dict = {}
        self.stats: dict = {}
        self._stops = Stops()
        # the samples: the control step (apfc.step, what the C code runs) and the force measured
        compiled = _jit.options("apfc_sample") if jit is not False else None  # None: no compiler
        self.sampler = SampledLoop(self.model, sampled, lp, self._np, self.hybrid, self.rtol, self.atol,
                                   compiled, always=jit is True) if sampled else None
        self.jit, self._runs = jit, 0
        self.batches = bool(batches)
        if self.sampler:
            self.sampler.fast = self.batches

    def _result_function(self) -> ca.Function:
        """The outputs of ``RESULT_UNROLL`` rows from (rows, p, [F_d, gains]): rows as ``Rows`` holds
        them, [t, X, switches] side by side (so a block of rows is the input as it lies in
        memory), each output one column per row; compiled when the integrators are. A call
        costs about as much as two rows' work: so many rows a call."""
        lp, K = self.loop, RESULT_UNROLL
        nx, ns, n_p = lp.nx, lp.S.numel(), len(self.model.parameters)
        rows, p = ca.SX.sym("rows", 1 + nx + ns, K), ca.SX.sym("p", n_p)
        tail = ca.SX.sym("F_d_gains", lp.P.numel() - n_p - ns)  # P after the switches: F_d, the gains
        cols = [dict(zip(lp.outputs.name_out(), lp.outputs(r[0], r[1:1 + nx], ca.vertcat(p, r[1 + nx:], tail))))
                for r in (rows[:, j] for j in range(K))]
        outs = [ca.horzcat(*[c[k] for c in cols]) for k in self._result_names]
        return self._function("apfc_result", [rows, p, tail], outs)

    def _function(self, name, args, outs) -> ca.Function:
        """A CasADi Function, compiled when the integrators are (``jit``)."""
        opts = self.hybrid.mode.jit_options(name)
        if opts:
            try:
                with _jit.building():
                    return ca.Function(name, args, outs, opts)
            except RuntimeError as err:
                _jit.warn(f"compilation failed: {str(err).strip().splitlines()[-1][:100]}")
        return ca.Function(name, args, outs)

    # -- point evaluations ----------------------------------------------------------------
    # -- integration ------------------------------------------------------------------------
    def _sensor_hint(self) -> str:
        """With a compliant sensor, the likeliest cause of a blow-up (docs/tutorials/hardware.md, "A compliant sensor")."""
        if self.sensor is None:
            return ""
        return (f"; with a compliant sensor (k_s = {self.sensor.stiffness:g}, b_s = {self.sensor.damping:g}) an "
                "integral force law needs enough sensor damping for its K_i (docs/tutorials/hardware.md, 'A compliant sensor': "
                "for one joint, b_s > K_i H (m J/den)^2 in the stiff limit, K_i H/J^2 for the non-adaptive "
                "law); if it is short of that, give more --sensor-damping or a lower --K-i")

    def _components(self, name, value) -> np.ndarray:
        """``value`` as n finite numbers: a number (one joint; for n joints, all alike) or n."""
        n = self.model.n
        vals = np.atleast_1d(np.array(value, dtype=object))
        if vals.ndim != 1 or len(vals) not in (1, n):
            raise ValueError(f"{name} must be a number or {n} numbers "
                             f"({', '.join(self.model.coordinates)}), got {value!r}")
        out = np.array([finite(name, v) for v in vals])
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
            progress: bool | None = None, gains: dict | None = None) -> Result:
        """Simulate from t = 0 to ``duration`` seconds. ``F_d`` (N) is a step applied at
        t = 0 (default: the Simulator's); a Simulator built with F_d(t) tracks that.
        ``progress``: print progress to stderr (default: on a terminal, after 2 s).
        ``gains`` (a Simulator built with ``tunable=True``): this run's ``K_i``, ``K_p``
        (a number, or n) and ``gamma`` ({group: gain}, any spelling; groups not given keep
        the Simulator's); the others are the Simulator's.

        Raises ``SimulationError`` (with the partial ``result``) when the solver fails or
        the closed loop becomes ill-posed, and ``SimulationStopped`` (likewise) on Ctrl-C,
        SIGTERM or a budget.
        """
        T = _positive("duration", duration)
        if self.jit is None and self._runs == 1 and self.hybrid.mode.compile():
            self._resultf, self._maps = self._result_function(), {}  # run again: compiled from now on
        self._runs += 1
        n_rows = T / self.dt * (2 if self.sampler else 1)  # a sample: two rows
        mem, free = self._memory(n_rows) / 1e9, memory_available()
        if n_rows > MAX_ROWS or free is not None and mem > free:
            what = ("duration x rate x 2 (two rows per sample)" if isinstance(self.controller, Sampled)
                    else "duration / dt")
            fix = "a lower rate" if isinstance(self.controller, Sampled) else "a larger dt"
            limit = f"limit {MAX_ROWS:.0e}" if n_rows > MAX_ROWS else f"{free:.3g} GB of memory available"
            raise ValueError(f"{what} = {n_rows:.3g} output rows (about {mem:.3g} GB; {limit}): "
                             f"give {fix} or a shorter duration")
        q0 = self.model.start.get("q0", 0.0) if q0 is None else q0
        qdot0 = self.model.start.get("qdot0", 0.0) if qdot0 is None else qdot0
        q0, qdot0, int_F_err0 = (self._components(nm, v) for nm, v in
                                 (("q0", q0), ("qdot0", qdot0), ("int_F_err0", int_F_err0)))
        n = self.model.n
        if self.desired.tracks:
            if F_d is not None:
                raise ValueError(f"this Simulator tracks F_d(t) = {self.F_d}; build another for a constant F_d")
            F_d = np.zeros(n)  # unused: the closed loop reads its expression
        else:
            F_d = np.array(resolve(self.model, self.F_d if F_d is None else F_d)[0], dtype=float).reshape(n)
        for i, (name, value) in enumerate(zip(self.model.coordinates, q0)):
            rng = self.model.q_ranges[i] if self.model.q_ranges else None
            if rng is not None and not rng[0] <= value <= rng[1]:
                label = "q0" if n == 1 else f"q0 ({name})"
                field = "q_range" if n == 1 else f"q_range[{i + 1}]"
                raise ValueError(f"{label} = {value:g} is outside the operating range of {self.model.name}, "
                                 f"{field} = [{rng[0]:g}, {rng[1]:g}] (its file's kinematics.{field})")
        p = self.model.params(params)
        G = self._gain_vector(gains)
        X = np.concatenate([q0, qdot0, self._relaxed_sensor(q0, qdot0, p),
                            self.controller.initial_state(self.model, int_F_err0)])
        self.stats = {"solver_failures": 0}
        start = time.perf_counter()
        grid = self._grid(T)
        if self.sampler:
            self.sampler.reset(self.stats, len(grid), params)  # the run's step; the noise from the law's seed
        if self.desired.tracks:
            self.desired.check(np.concatenate([[0.0], grid]))
        P = np.concatenate([p, np.zeros(self.ns), F_d, G])
        watched, scale = self._scales(X, p, F_d)
        self.hybrid.gains = G
        mode = self.hybrid.settle(0.0, X, p, F_d, (self.hybrid.point(0.0, X, P)[0] > 0).astype(float))
        P = np.concatenate([p, mode, F_d, G])
        tail = np.concatenate([F_d, G])  # the result function's parameters after the switches
        rows = Rows(0.0, X, mode, capacity=int(n_rows) + 256)  # room for 127 events
        t_sample = 0.0  # the next sample time
        events: list[Event] = []
        t, k = 0.0, 0  # k: output times passed (grid[:k] <= t)
        next_report, last_print = 0.1, 0.0
        if progress is None:  # on a terminal, for runs longer than a few seconds
            progress = sys.stderr.isatty() and "auto"
        limit = self.max_seconds if self.max_seconds is not None else budget.default()  # a command's, if none
        with Stops(limit) as self._stops:
            limits = np.full(len(X), np.inf)
            limits[watched] = GROWTH * scale
            self.hybrid.reset(self.stats, self._stops, limits, lambda t_, X_: self._check_growth(t_, X_, watched, scale),
                              gains=G)
            try:
                self.hybrid.check(0.0, X, P)
                while k < len(grid):
                    if self._stops.reason:
                        raise KeyboardInterrupt
                    elapsed = time.perf_counter() - start
                    if limit and elapsed > limit:
                        self._stops.reason = self._stops.reason or "time budget"
                        raise KeyboardInterrupt
                    due = t >= next_report * T or elapsed > last_print + 10.0  # also when stuck
                    if progress and due and (progress is True or elapsed > 2.0):
                        print(f"  t = {t:7.3f} s ({100 * t / T:3.0f} %), {len(events)} events, "
                              f"{elapsed:.1f} s", file=sys.stderr)
                        next_report = (math.floor(10 * t / T) + 1) / 10
                        last_print = elapsed
                    if self.sampler and t >= t_sample - 1e-12 * max(1.0, t_sample):
                        if self.sampler.fast:  # as many samples as a batch vouches for
                            t, X, k, done = self.sampler.batch(t, X, k, P, mode, grid, rows)
                            if done:
                                self._check_growth(t, X, watched, scale)
                                t_sample = t  # the next sample is due at once
                                continue
                        X = self.sampler.sample(t, X, P, mode)
                        rows.add([t], [X], mode)
                        t_sample = grid[k] if k < len(grid) else np.inf  # the next output time
                    t, X, k, mode, P = self.hybrid.step(t, X, k, mode, P, p, F_d, grid, rows, events)
                    self._check_growth(t, X, watched, scale)
                    if len(events) >= self.max_events:
                        self._stops.reason = "event budget"
                        raise KeyboardInterrupt
            except KeyboardInterrupt:
                if not self._stops.reason:
                    raise
                err = self._stopped(t, X, len(events), limit)
                err.result = self._result(rows, p, tail, events, start, status=err.status, message=str(err))
                raise err from None
            except SimulationError as err:
                err.result = self._result(rows, p, tail, events, start, status="failed", message=str(err))
                raise
            finally:
                self.hybrid.release()
        return self._result(rows, p, tail, events, start)

    def _gain_vector(self, gains: dict | None) -> np.ndarray:
        """The gains of a run as the closed loop's last parameters: the Simulator's, with
        ``gains`` ({name: value}, names of ``self.gains``) in their place."""
        if gains is not None and not isinstance(gains, dict):
            raise ValueError(f"gains: expected {{name: value}} (K_i, K_p, gamma), got {type(gains).__name__} "
                             f"{str(gains)[:60]}")
        if gains and not self.gains:
            raise ValueError("gains: this Simulator's law has no gains that a run may change (build it with "
                             "tunable=True, for a continuous built-in law); build a Simulator for each")
        out = {k: v.copy() for k, v in self.gains.items()}
        for name, value in (gains or {}).items():
            if name not in out:
                raise ValueError(f"gains: {name!r} is not a gain a run of this law may change "
                                 f"({', '.join(out)})")
            if name == "gamma":
                if not isinstance(value, dict):
                    raise ValueError(f"gains: gamma must be {{group: gain}}, got {value!r}")
                spelled: dict = {}  # group index -> the spelling that set it
                for group, v in value.items():
                    try:
                        i = self.model.theta_index(group)
                    except KeyError as err:
                        raise ValueError(f"gains: gamma: {err.args[0]}") from None
                    if i in spelled:
                        raise ValueError(f"gains: gamma: {spelled[i]!r} and {group!r} name the same parameter group "
                                         f"{self.model.theta_names[i]!r}; give it once")
                    spelled[i] = group
                    out[name][i] = _positive(f"gamma[{group}]", v)
                continue
            vals = np.atleast_1d(np.array(value, dtype=object)).ravel()
            size = len(out[name])
            if len(vals) not in (1, size):
                raise ValueError(f"gains: {name} must be {'a number' if size == 1 else f'a number or {size} numbers'}, "
                                 f"got {value!r}")
            out[name][:] = [_positive(name, v) for v in vals] if len(vals) == size else _positive(name, vals[0])
        return np.concatenate([out[k] for k in self.loop.gains]) if out else np.zeros(0)

    def _scales(self, X0, p, F_d):
        """(indices, scales) of the states watched for divergence (``apfc.watch``: the
        rates at the decade of the model's operating range, int F~, the estimates)."""
        return watch.scales(self.loop, self.model, self.sensor is not None, X0, p, F_d)

    def _check_growth(self, t, X, watched, scale) -> None:
        """Stop (SimulationError) a run whose watched state is GROWTH times its scale."""
        ratio = np.abs(X[watched]) / scale
        if len(ratio) and np.max(ratio) > GROWTH:
            j = int(np.argmax(ratio))
            name = self.loop.state_names[watched[j]]
            raise SimulationError(
                f"diverged at t={t:.6g} s: {name} = {X[watched[j]]:.3g}, more than {GROWTH:.0e} times its scale "
                f"{scale[j]:.3g} (a run stops where a rate, int F~ or an estimate grows a millionfold); state "
                f"{self.hybrid.state_text(X)}{self._sensor_hint()}", t, self.hybrid.state(X))

    def _memory(self, n_rows: float) -> float:
        """Bytes a run of ``n_rows`` output rows holds at its peak: the rows (t, state,
        switches), the result function's outputs (written in place: no buffers) and the
        result's own copies of the joint columns. Checked against the peak of Python's and
        numpy's allocations by tests/test_core.py."""
        f, k = self._resultf, self.model.n
        outputs = sum(f.size1_out(i) for i in range(f.n_out()))  # per row
        per_row = 1 + self.loop.nx + self.loop.S.numel() + outputs + 7 * k + 2
        return 8.0 * n_rows * per_row

    def _relaxed_sensor(self, q0, qdot0, p) -> np.ndarray:
        """x_m = x(q0), x_m' = J q0': a compliant sensor starts relaxed (none: empty)."""
        if self.sensor is None:
            return np.zeros(0)
        out = self.model.joint_space(q0, qdot0, p, np.zeros(len(self.model.switches)))
        return np.concatenate([out[0].full().ravel(), out[1].full().ravel()])

    def _stopped(self, t, X, n_events, limit) -> SimulationStopped:
        """The exception of a stopped run, with its one-line message."""
        reason = self._stops.reason
        why = {"SIGINT": "interrupted (SIGINT)", "SIGTERM": "terminated (SIGTERM)",
               "time budget": f"stopped: the run took longer than max_seconds = {limit:g} s of wall time,"
                              if limit else "stopped: time budget,",
               "event budget": f"stopped: {n_events} events, the event budget (max_events; a chattering "
                               "contact?)"}[reason]
        at = "at simulated t" if reason == "time budget" else "at t"
        err = SimulationStopped(f"{why} {at}={t:.6g} s; state {self.hybrid.state_text(X)}", t, self.hybrid.state(X),
                                reason, self._stops.exit_code)
        err.status = "interrupted" if reason in ("SIGINT", "SIGTERM") else "stopped"
        return err

    def _evaluate(self, count: int, args: list, outs: list) -> None:
        """The result function over ``count`` blocks of rows: C-ordered arrays in and out."""
        if count not in self._maps:  # a map per block count (repeated runs repeat them)
            if len(self._maps) > 3:
                self._maps = {}
            self._maps[count] = self._resultf.map("result", "serial", count, [1, 2], []).buffer()
        buf, call = self._maps[count]
        for i, v in enumerate(args):
            buf.set_arg(i, memoryview(v.reshape(-1)))
        for i, v in enumerate(outs):
            buf.set_res(i, memoryview(v.reshape(-1)))
        call()

    def _result(self, rows, p, tail, events, start, status="ok", message=""):
        whole = rows.whole()
        t, X, S = rows.arrays()
        n, K, f = len(t), RESULT_UNROLL, self._resultf
        # C-ordered (n, size): a block of rows of it is the column-major (size, rows) CasADi writes
        o = {name: np.empty((n, f.size1_out(i))) for i, name in enumerate(self._result_names)}
        args = [np.ascontiguousarray(v, dtype=float) for v in (p, tail)]
        full = n // K * K
        m = max(K, min(full, RESULT_CHUNK) // K * K)  # rows a call of the map: its work space is bounded
        for a in range(0, full, m):  # views in and out, no copies
            c = min(m, full - a)
            self._evaluate(c // K, [whole[a:a + c]] + args, [o[k][a:a + c] for k in self._result_names])
        if full < n:  # the last n % K rows, through a block of K padded with the last row
            block = np.empty((K, whole.shape[1]))
            block[:n - full], block[n - full:] = whole[full:], whole[-1]
            outs = [np.empty((K, o[k].shape[1])) for k in self._result_names]
            self._evaluate(1, [block] + args, outs)
            for k, out in zip(self._result_names, outs):
                o[k][full:] = out[:n - full]
        o = {k: v.T for k, v in o.items()}
        V = o["V"].ravel()
        stats = dict(self.stats)
        stats.update({f"cvodes_{k}": v for k, v in self.hybrid.mode.totals.items()})
        stats.update(wall_time=time.perf_counter() - start, events=len(events))
        m, k = self.model, self.model.n
        vec = (lambda a: a.ravel()) if k == 1 else (lambda a: a.T.copy())  # noqa: E731
        ctrl = X[:, self._np + self.controller.held_states(m):]
        theta_hat, own = law_states(m, self.loop.state_names[X.shape[1] - ctrl.shape[1]:], ctrl)
        return Result(
            model=m.name, controller=self.controller.name, t=t, q=vec(X[:, :k].T), qdot=vec(X[:, k:2 * k].T),
            x=vec(o["x"]), F=vec(o["F"]), F_d=vec(o["F_d"]), int_F_err=vec(ctrl[:, :k].T),
            tau=vec(o["tau"]), V=None if np.all(np.isnan(V)) else V, switches=S,
            switch_names=tuple(self.loop.switch_names),
            theta_hat=theta_hat, theta_star=o["theta_star"].T, theta_names=m.theta_names, theta_ids=m.theta_ids,
            events=events, stats=stats, status=status, message=message, joint=m.joint, x_units=m.x_units, states=own,
            coordinates=m.coordinates, endpoint=m.endpoint,
            x_m=vec(X[:, 2 * k:3 * k].T) if self.sensor else None)


NOMINAL_SECONDS = 30.0  # wall-time budget of default_gains' nominal run (it takes a second or less)


def default_gains(model: str | Model, K_i: float = 800.0, F_d=None, duration: float = 40.0, q0=None,
                  qdot0=None, params: dict | None = None,
                  max_seconds: float | None = NOMINAL_SECONDS) -> dict[str, float]:
    """Gamma per parameter group by ``apfc.gains.rule`` for ``model`` under the adaptive
    law with gain ``K_i`` and desired force ``F_d`` (a number or an expression of t), from
    a nominal non-adaptive run of ``duration`` seconds from (q0, qdot0) at ``params``;
    F_d, q0 and qdot0 default to the Simulator's (the mechanism file's [start], else 2 N,
    0, 0). A nominal run that stops (a solver failure, its ``max_seconds`` of wall time)
    is a ValueError naming it."""
    model = load(model)

    def run_nominal(law):
        try:
            return Simulator(model, law, F_d=F_d, max_seconds=max_seconds).run(duration, q0=q0, qdot0=qdot0,
                                                                                params=params, progress=False)
        except SimulationError as err:
            if isinstance(err, SimulationStopped) and err.reason in ("SIGINT", "SIGTERM"):
                raise Interrupted(err.reason, f"{err} (the nominal run behind the default gains)") from None
            raise ValueError(f"default adaptation gains: the nominal (non-adaptive) run stopped: {err}; give "
                             "--gamma (or [gamma]) for every group to need no nominal run") from None

    return gains.rule(model, run_nominal, K_i=K_i, params=params)


def _fill_gains(model: Model, ctrl: Controller, F_d, nominal: dict) -> tuple[Controller, dict]:
    """(``ctrl`` with ``default_gains`` for the groups neither it nor the model's table
    gives, those gains): an adaptive law, sampled or not; any other law as it is."""
    law = ctrl.inner if isinstance(ctrl, Sampled) else ctrl
    if not isinstance(law, Adaptive):
        return ctrl, {}
    out = law.for_model(model)  # groups as the model names them; two spellings of one refused
    missing = out.missing_gains(model)
    filled = {}
    if missing:
        rule = default_gains(model, K_i=law.K_i, F_d=F_d, **nominal)
        filled = {n: rule[n] for n in missing}
        out.gamma = {**out.gains(model), **filled}  # every other option (theta0, robust modifications) kept
    if isinstance(ctrl, Sampled):
        out = Sampled(out, ctrl.rate, ctrl.noise_F, ctrl.noise_q, ctrl.tau_max, ctrl.seed)
    return out, filled


def with_default_gains(model: str | Model, controller: str | Controller, params: dict | None = None) -> Controller:
    """``controller`` as a Simulator of ``model``'s default scenario at ``params`` runs
    it: an adaptive law (sampled or not) gets ``default_gains`` for the groups neither it
    nor the model's table gives; any other controller is returned as it is. For
    ``apfc.step.control_step`` and ``generate``, which need every gain."""
    model = load(model)
    ctrl = make(controller) if isinstance(controller, str) else controller
    return _fill_gains(model, ctrl, None, {"params": params or {}})[0]


def simulate(controller: str | Controller = "adaptive", duration: float = 40.0, *,
             model: str | Model = "single_link", rtol: float = 1e-10, atol: float = 1e-11,
             dt: float = 0.01, **run_options) -> Result:
    """One-shot helper: ``Simulator(model, controller, ...).run(duration, ...)``."""
    return Simulator(model, controller, rtol=rtol, atol=atol, dt=dt).run(duration, **run_options)
