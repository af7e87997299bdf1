"""The Simulator: a scenario resolved, then run on the layers below, in one place.

A Simulator resolves what a run needs (the model, the law and its default gains, F_d,
the sensor), builds the closed loop (``apfc.closed_loop``) and runs it on the hybrid
integrator (``apfc.hybrid``: one contact mode at a time, every guard checked at every
solver step, events located), with the samples of a fixed-rate law around it
(``apfc.sampling``), as named steps: the output grid and the budgets (rows, events, wall
time) here, the loop under them in ``apfc.running``, the result in ``apfc.assemble``.
Integrators are built once per Simulator (build once, call ``run`` many times). Default
gains: ``resolve_gains``, a nominal run of its own, before the scenario's Simulator is built.
"""

from __future__ import annotations

import math
import time
from typing import Unpack

import numpy as np

from apfc import gains, inputs, watch
from apfc.assemble import Assembler
from apfc.closed_loop import build
from apfc.controllers import Controller, Sampled, make
from apfc.desired import DesiredForce, default_F_d, resolve
from apfc.files import memory_available
from apfc.hybrid import HybridIntegrator, SimulationError
from apfc.inputs import ForceLike, Nominal, Numbers, Params, PerJoint, RunGains, RunOptions, SensorLike
from apfc.jit import options as jit_options  # the argument ``jit`` hides the module's name
from apfc.model import Model, load
from apfc.result import Result, Rows
from apfc.running import Run, SimulationStopped, stopped
from apfc.sampling import SampledLoop
from apfc.stops import Interrupted, Stops, budget

__all__ = ["Simulator", "SimulationError", "SimulationStopped", "default_gains", "nominal_run", "resolve_gains",
           "simulate", "with_default_gains"]


GROWTH = 1e6  # a rate, integral of F~ or estimate this many times its scale: the run has diverged
MAX_ROWS = 20_000_000  # output rows of one run (duration / dt): memory is bounded up front
NOMINAL_SECONDS = 30.0  # wall-time budget of default_gains' nominal run (it takes a second or less)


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
        Simulator's second run on (a single run pays no compilation) where its largest function
        has at most ``apfc.cvodes.AUTO_JIT_SIZE`` operations (True compiles any). False: none.
        Compiled or not, runs are the same to the bit.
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
        at q = 0, default parameters), by ``resolve_gains`` before anything is built. The
        gains it set are ``default_gains``.
    default_gains : dict, optional
        The gains of ``controller`` that ``resolve_gains`` set where the scenario was
        resolved (its second value), kept in ``default_gains`` for the run's record.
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
                 F_d: ForceLike | None = None, nominal: Nominal | None = None, max_events: int = 100_000,
                 max_seconds: float | None = None, sensor: SensorLike | None = None,
                 stop_outside_range: bool = False, batches: bool = True, tunable: bool = False,
                 tau_max: float | None = None, default_gains: dict[str, float] | None = None) -> None:
        self.sensor = inputs.sensor(sensor)
        (self.rtol, self.atol, self.max_events, self.max_seconds, self.dt,
         self.check_step) = inputs.numbers(rtol, atol, dt, max_events, max_seconds, check_step)
        self.model = load(model)
        if F_d is None:  # the mechanism file's [start], else 2 N (on every component)
            F_d = default_F_d(self.model)
        nominal = {"max_seconds": self.max_seconds or NOMINAL_SECONDS, **(nominal or {})}  # its own budget
        self.controller, filled = resolve_gains(self.model, controller, F_d, nominal)  # nothing built yet
        self.default_gains = {**(default_gains or {}), **filled}
        self._build(F_d, stop_outside_range, tau_max, tunable, max_num_steps, jit, batches)

    def _build(self, F_d: ForceLike, stop_outside_range: bool, tau_max: float | None, tunable: bool,
               max_num_steps: int, jit: bool | None, batches: bool) -> None:
        """What every run uses, built once: F_d, the closed loop, its integrators, the
        result's assembler and, for a sampled law, the sampler."""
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
            tau_max = inputs.positive("tau_max", tau_max)
        self.tau_max = tau_max
        self.loop = lp = build(self.model, self.controller, desired, self.sensor, self.stop_outside_range, tunable,
                               tau_max)
        self.gains = {k: v.copy() for k, v in self.controller.tunable(self.model).items() if k in lp.gains}
        self._np = lp.plant_states  # states before the controller's
        max_step = None if self.check_step is None else self.check_step / self.dt
        self.hybrid = HybridIntegrator(lp, self.model, self.rtol, self.atol, max_step, max_num_steps, jit is True,
                                       self.dt, one_interval=sampled is not None, hint=self._sensor_hint())
        self.ns = lp.S.numel()
        self.assembler = Assembler(self.model, self.controller, lp, self.hybrid.mode, self.sensor)
        self.stats: dict[str, int] = {}  # the run's counts: solver failures, slides held, samples
        self._stops = Stops()
        # the samples: the control step (apfc.step, what the C code runs) and the force measured
        compiled = jit_options("apfc_sample") if jit is not False else None  # None: no compiler
        self.sampler = SampledLoop(self.model, sampled, lp, self._np, self.hybrid, self.rtol, self.atol,
                                   compiled, always=jit is True) if sampled else None
        self.jit, self._runs = jit, 0
        self.batches = bool(batches)
        if self.sampler:
            self.sampler.fast = self.batches

    def _sensor_hint(self) -> str:
        """With a compliant sensor, the likeliest cause of a blow-up (hardware.md, "A compliant sensor")."""
        if self.sensor is None:
            return ""
        return (f"; with a compliant sensor (k_s = {self.sensor.stiffness:g}, b_s = {self.sensor.damping:g}) an "
                "integral force law needs enough sensor damping for its K_i "
                "(docs/tutorials/hardware.md, 'A compliant sensor': for one joint, b_s > K_i H (m J/den)^2 in the "
                "stiff limit, K_i H/J^2 for the non-adaptive law); if it is short of that, give more "
                "--sensor-damping or a lower --K-i")

    # -- the run: its steps -----------------------------------------------------------------
    def run(self, duration: float = 40.0, *, q0: PerJoint | None = None, qdot0: PerJoint | None = None,
            int_F_err0: PerJoint = 0.0, params: Params | None = None, F_d: Numbers | None = None,
            progress: bool | None = None, gains: RunGains | None = None) -> Result:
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
        T = inputs.positive("duration", duration)
        self._compile_when_run_again()
        n_rows = self._check_rows(T)
        X, p, F_step, G = self._initial_state(q0, qdot0, int_F_err0, F_d, params, gains)
        self.stats = {"solver_failures": 0}
        start = time.perf_counter()
        grid = self._plan_grid(T, params)
        now = self._start(grid, X, p, F_step, G, n_rows)
        self._integrate(now, start, progress)
        return self._assemble(now, start)

    def _compile_when_run_again(self) -> None:
        """``jit`` None: from a Simulator's second run on, the functions CVODES calls and the
        result function are compiled (a single run pays no compilation)."""
        if self.jit is None and self._runs == 1 and self.hybrid.mode.compile(self.assembler.function):
            self.assembler.rebuild()  # run again: compiled from now on
        self._runs += 1

    def _check_rows(self, T: float) -> float:
        """The output rows of a run of ``T`` seconds, refused up front past ``MAX_ROWS`` or
        past the memory available."""
        n_rows = T / self.dt * (2 if self.sampler else 1)  # a sample: two rows
        mem, free = self.assembler.memory(n_rows) / 1e9, memory_available()
        if n_rows > MAX_ROWS or (free is not None and mem > free):
            what = ("duration x rate x 2 (two rows per sample)" if isinstance(self.controller, Sampled)
                    else "duration / dt")
            fix = "a lower rate" if isinstance(self.controller, Sampled) else "a larger dt"
            limit = f"limit {MAX_ROWS:.0e}" if n_rows > MAX_ROWS else f"{free:.3g} GB of memory available"
            raise ValueError(f"{what} = {n_rows:.3g} output rows (about {mem:.3g} GB; {limit}): "
                             f"give {fix} or a shorter duration")
        return n_rows

    def _initial_state(self, q0: PerJoint | None, qdot0: PerJoint | None, int_F_err0: PerJoint, F_d: Numbers | None,
                       params: Params | None, gains: RunGains | None) -> tuple[np.ndarray, ...]:
        """(X(0), p, F_d, gains) of a run: the start (default the mechanism file's [start],
        else rest at 0) per joint and inside the operating range, F_d as a step (unused
        where the Simulator tracks F_d(t)), the parameters and the run's gain vector."""
        m, n = self.model, self.model.n
        q, qdot, int0 = inputs.start(m, q0, qdot0, int_F_err0)  # n numbers each
        if self.desired.tracks:
            if F_d is not None:
                raise ValueError(f"this Simulator tracks F_d(t) = {self.F_d}; build another for a constant F_d")
            step = np.zeros(n)  # unused: the closed loop reads its expression
        else:
            step = np.array(resolve(m, self.F_d if F_d is None else F_d)[0], dtype=float).reshape(n)
        inputs.in_operating_range(m, q)
        p = m.params(params)
        G = inputs.gain_vector(m, self.loop.gains, self.gains, gains)
        X = np.concatenate([q, qdot, self._relaxed_sensor(q, qdot, p), self.controller.initial_state(m, int0)])
        return X, p, step, G

    def _plan_grid(self, T: float, params: Params | None) -> np.ndarray:
        """The output times in (0, T] (multiples of dt, and T), the sampler set up for a
        run over them, and F_d(t) checked finite at each."""
        n = math.floor(T / self.dt + 1e-9)
        grid = np.arange(1, n + 1) * self.dt
        if n == 0 or T - grid[-1] > 1e-9 * T:
            grid = np.append(grid, T)
        grid[-1] = T
        if self.sampler:
            self.sampler.reset(self.stats, len(grid), params)  # the run's step; the noise from the law's seed
        if self.desired.tracks:
            self.desired.check(np.concatenate([[0.0], grid]))
        return grid

    def _start(self, grid: np.ndarray, X: np.ndarray, p: np.ndarray, F_d: np.ndarray, G: np.ndarray,
               n_rows: float) -> Run:
        """The run at t = 0: its contact mode settled, the states watched for divergence
        with their scales, and room for its rows."""
        P = np.concatenate([p, np.zeros(self.ns), F_d, G])
        watched, scale = self._scales(X, p, F_d)
        self.hybrid.gains = G
        mode = self.hybrid.settle(0.0, X, p, F_d, (self.hybrid.point(0.0, X, P)[0] > 0).astype(float))
        P = np.concatenate([p, mode, F_d, G])
        tail = np.concatenate([F_d, G])  # the result function's parameters after the switches
        rows = Rows(0.0, X, mode, capacity=int(n_rows) + 256)  # room for 127 events
        return Run(grid, 0.0, X, 0, mode, P, p, F_d, G, tail, rows, watched, scale)

    def _integrate(self, now: Run, start: float, progress: bool | None) -> None:
        """Modes, events and samples from t = 0 to the grid's end (``Run.integrate``) under
        the budgets (signals, wall time: the Simulator's or its command's; events) and the
        divergence check; a stop or a failure is raised with the partial result."""
        limit = self.max_seconds if self.max_seconds is not None else budget.default()  # a command's, if none
        with Stops(limit) as self._stops:
            limits = np.full(len(now.X), np.inf)
            limits[now.watched] = GROWTH * now.scale
            self.hybrid.reset(self.stats, self._stops, limits,
                              lambda t_, X_: self._check_growth(t_, X_, now.watched, now.scale), gains=now.G)
            try:
                now.integrate(self.hybrid, self.sampler, self._check_growth, stops=self._stops, start=start,
                              limit=limit, max_events=self.max_events, progress=progress)
            except KeyboardInterrupt:
                if not self._stops.reason:
                    raise
                err = stopped(self._stops, self.hybrid, now.t, now.X, len(now.events), limit)
                err.result = self._assemble(now, start, status=err.status, message=str(err))
                raise err from None
            except SimulationError as err:
                err.result = self._assemble(now, start, status="failed", message=str(err))
                raise
            finally:
                self.hybrid.release()

    def _assemble(self, now: Run, start: float, status: str = "ok", message: str = "") -> Result:
        """The run's Result (``apfc.assemble``) from its rows and events so far."""
        return self.assembler.result(now.rows, now.p, now.tail, now.events, self.stats, start, status, message)

    # -- what the steps share ---------------------------------------------------------------
    def _scales(self, X0: np.ndarray, p: np.ndarray, F_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(indices, scales) of the states watched for divergence (``apfc.watch``: the
        rates at the decade of the model's operating range, int F~, the estimates)."""
        return watch.scales(self.loop, self.model, self.sensor is not None, X0, p, F_d)

    def _check_growth(self, t: float, X: np.ndarray, watched: np.ndarray, scale: np.ndarray) -> None:
        """Stop (SimulationError) a run whose watched state is GROWTH times its scale."""
        ratio = np.abs(X[watched]) / scale
        if len(ratio) and np.max(ratio) > GROWTH:
            j = int(np.argmax(ratio))
            name = self.loop.state_names[watched[j]]
            raise SimulationError(
                f"diverged at t={t:.6g} s: {name} = {X[watched[j]]:.3g}, more than {GROWTH:.0e} times its scale "
                f"{scale[j]:.3g} (a run stops where a rate, int F~ or an estimate grows a millionfold); state "
                f"{self.hybrid.state_text(X)}{self._sensor_hint()}", t, self.hybrid.state(X))

    def _relaxed_sensor(self, q0: np.ndarray, qdot0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """x_m = x(q0), x_m' = J q0': a compliant sensor starts relaxed (none: empty)."""
        if self.sensor is None:
            return np.zeros(0)
        out = self.model.joint_space(q0, qdot0, p, np.zeros(len(self.model.switches)))
        return np.concatenate([out.x.full().ravel(), out.xdot.full().ravel()])


# -- default gains: resolved before a Simulator is built -------------------------------------
def nominal_run(model: Model, law: Controller, F_d: ForceLike | None = None, duration: float = 40.0,
                q0: PerJoint | None = None, qdot0: PerJoint | None = None, params: Params | None = None,
                max_seconds: float | None = NOMINAL_SECONDS) -> Result:
    """The nominal run behind default gains: ``law`` on ``model`` over the scenario (F_d,
    duration, q0, qdot0, params), within ``max_seconds`` of wall time, every other option
    a Simulator's default. A run that stops is a ValueError naming it; a signal that
    stops it, ``apfc.stops.Interrupted``."""
    try:
        return Simulator(model, law, F_d=F_d, max_seconds=max_seconds).run(duration, q0=q0, qdot0=qdot0,
                                                                            params=params, progress=False)
    except SimulationError as err:
        if isinstance(err, SimulationStopped) and err.reason in ("SIGINT", "SIGTERM"):
            raise Interrupted(err.reason, f"{err} (the nominal run behind the default gains)") from None
        raise ValueError(f"default adaptation gains: the nominal (non-adaptive) run stopped: {err}; give "
                         "--gamma (or [gamma]) for every group to need no nominal run") from None


def default_gains(model: str | Model, K_i: Numbers = 800.0, F_d: ForceLike | None = None, duration: float = 40.0,
                  q0: PerJoint | None = None, qdot0: PerJoint | None = None, params: Params | None = None,
                  max_seconds: float | None = NOMINAL_SECONDS) -> dict[str, float]:
    """Gamma per parameter group by ``apfc.gains.rule`` for ``model`` under the adaptive
    law with gain ``K_i`` and desired force ``F_d`` (a number or an expression of t), from
    a nominal non-adaptive run of ``duration`` seconds from (q0, qdot0) at ``params``;
    F_d, q0 and qdot0 default to the Simulator's (the mechanism file's [start], else 2 N,
    0, 0). A nominal run that stops (a solver failure, its ``max_seconds`` of wall time)
    is a ValueError naming it."""
    model = load(model)
    return gains.rule(model, lambda law: nominal_run(model, law, F_d, duration, q0, qdot0, params, max_seconds),
                      K_i=K_i, params=params)


def resolve_gains(model: str | Model, controller: str | Controller, F_d: ForceLike | None = None,
                  nominal: Nominal | None = None) -> tuple[Controller, dict[str, float]]:
    """(``controller`` with every gain, the gains the rule set): an adaptive law (sampled
    or not) gets ``default_gains`` at its K_i, over the nominal run of ``model`` at ``F_d``
    and ``nominal`` (the scenario: ``duration``, ``q0``, ``qdot0``, ``params``,
    ``max_seconds``), for the groups neither it nor the model's table gives; any other law
    is returned as it is. Where a scenario is resolved (``apfc.scenario.Scenario.simulator``,
    ``simulate``) it runs before the scenario's Simulator is built, and a Simulator given
    a law without every gain calls it before it builds anything."""
    model = load(model)
    ctrl = make(controller) if isinstance(controller, str) else controller
    return gains.fill(model, ctrl, lambda K_i: default_gains(model, K_i=K_i, F_d=F_d, **(nominal or {})))


def with_default_gains(model: str | Model, controller: str | Controller, params: Params | None = None) -> Controller:
    """``controller`` as a Simulator of ``model``'s default scenario at ``params`` runs
    it: an adaptive law (sampled or not) gets ``default_gains`` for the groups neither it
    nor the model's table gives; any other controller is returned as it is. For
    ``apfc.step.control_step`` and ``generate``, which need every gain."""
    return resolve_gains(model, controller, None, {"params": params or {}})[0]


def simulate(controller: str | Controller = "adaptive", duration: float = 40.0, *, model: str | Model = "single_link",
             rtol: float = 1e-10, atol: float = 1e-11, dt: float = 0.01, **run_options: Unpack[RunOptions]) -> Result:
    """One-shot helper: ``Simulator(model, controller, ...).run(duration, ...)``, the
    default gains resolved first (``resolve_gains``), after rtol, atol and dt are checked."""
    inputs.numbers(rtol, atol, dt)
    model = load(model)
    law, filled = resolve_gains(model, controller)
    return Simulator(model, law, rtol=rtol, atol=atol, dt=dt, default_gains=filled).run(duration, **run_options)
