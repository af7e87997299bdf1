"""Assemble robot + passive mechanism + controller into one ODE, exactly.

The controller feeds back the measured F and F depends on tau, so the torque law is
first written with F as a free symbol, split as tau = tau0 + tau_F F (refused if it is
not affine in F), and the generated ``plant`` solves robot and mass together for
(q'', F). The result is an ODE in X = [q, q', controller states] with parameters
P = [p, s, F_d]: no algebraic loop is left for the integrator.

With a compliant sensor (:class:`Sensor`) there is no loop to solve: the sensor is a
spring-damper between the end-effector x(q) and the mass at x_m, F = k_s (x(q) - x_m) +
b_s (J q' - x_m'), the robot and the passive mechanism (in its own coordinates, guards on
x_m) are integrated separately, and X = [q, q', x_m, x_m', controller states]. The rigid
model is its limit as k_s grows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import chain
from typing import Any

import casadi as ca

from apfc.controllers.base import Controller, Signals, call_law
from apfc.controllers.checked import switches_on
from apfc.model import Model

__all__ = ["ClosedLoop", "Sensor", "build"]


Desired = Callable[[ca.SX], ca.SX]  # the desired force as an expression of time t

SENSOR_MAX = 1e12  # N/m and N s/m: stiffer or more damped than any sensor, and past CVODES' reach


@dataclass(frozen=True)
class Sensor:
    """A compliant force sensor: stiffness k_s (N/m, or N/rad for an angular passive
    coordinate) and damping b_s (N s/m), the same on every force component."""

    stiffness: float
    damping: float = 0.0

    def __post_init__(self) -> None:
        for name, value, low in (("sensor stiffness", self.stiffness, 0.0), ("sensor damping", self.damping, None)):
            if isinstance(value, (bool, str)):
                raise ValueError(f"{name} must be a number, got {value!r}")
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a number, got {value!r}") from None
            if not math.isfinite(v) or (v <= 0 if low is not None else v < 0) or v > SENSOR_MAX:
                raise ValueError(f"{name} must be {'positive' if low is not None else '>= 0'} and at most "
                                 f"{SENSOR_MAX:g}, got {v:g}")
            object.__setattr__(self, "stiffness" if low is not None else "damping", v)


@dataclass
class ClosedLoop:
    """Symbolic closed loop. ``ode(t, X, P)`` and ``outputs(t, X, P)`` are CasADi Functions."""

    model: Model
    controller: Controller
    state_names: list[str]
    output_names: list[str]
    singularity_names: list[str]
    t: ca.SX
    X: ca.SX
    P: ca.SX
    S: ca.SX        # the contact switches, a part of P
    rhs: ca.SX
    ode: ca.Function
    outputs: ca.Function

    sensor: Sensor | None = None
    gains: dict[str, int] = field(default_factory=dict)  # {name: size}: the law's gains made parameters, last in P
    switch_names: list[str] = field(default_factory=list)  # S's: the model's, then the saturation's (tau_max)
    _expressions: dict[str, ca.SX] | None = field(default=None, repr=False, compare=False)

    def expressions(self) -> dict[str, ca.SX]:
        """The outputs as SX expressions of (t, X, P), by name (built once)."""
        if self._expressions is None:
            self._expressions = dict(zip(self.outputs.name_out(), self.outputs(self.t, self.X, self.P), strict=True))
        return self._expressions

    @property
    def nx(self) -> int:
        return self.X.numel()

    @property
    def plant_states(self) -> int:
        """States before the controller's: q, q' (and x_m, x_m' with a compliant sensor)."""
        return (4 if self.sensor else 2) * self.model.n


def sensor_labels(model: Model) -> tuple[list[str], list[str]]:
    """Names of the sensed mass's coordinates and rates: x_m, x_mdot (x1_m, x1_mdot, ...)."""
    names = [f"{c}_m" for c in model.endpoint]
    return names, [c + "dot" for c in names]


def range_margins(model: Model, q: ca.SX) -> list[tuple[str, ca.SX, ca.SX]]:
    """(description, margin, scale) per joint with an operating range: the margin is 0 at
    or beyond the range's ends, so a run that leaves it stops there like at a singularity."""
    out = []
    for i, (name, rng) in enumerate(zip(model.coordinates, model.q_ranges or (), strict=False)):
        if rng is None:
            continue
        lo, hi = rng
        label = "q_range" if model.n == 1 else f"q_range[{i + 1}]"
        out.append(((f"the margin of {name} to its operating range [{lo:g}, {hi:g}] (the file's {label}; "
                     "stop_outside_range)"), ca.fmax(ca.fmin(q[i] - lo, hi - q[i]), 0.0), ca.SX(hi - lo)))
    return out


def build(model: Model, controller: Controller, desired: Desired | None = None, sensor: Sensor | None = None,
          stop_outside_range: bool = False, tunable: bool = False, tau_max: float | None = None,
          torque_input: bool = False) -> ClosedLoop:
    """Build the closed-loop ODE and its output map for ``model`` under ``controller``.

    ``desired(t)`` gives the desired force as a CasADi expression of time; by default it
    is the constant parameter F_d, the last entries of P (which stay in P either way). For
    an n-joint model q, qdot, F and F_d are n-vectors; X = [q, qdot, controller states].
    ``sensor``: a compliant :class:`Sensor` (default None: rigid). ``stop_outside_range``:
    a run stops where q leaves the model's operating range (``range_margins``).
    ``tunable``: the law's gains (``Controller.tunable``) are parameters, after F_d in P
    (the same bits as constants: a test holds them to it). ``tau_max``: every torque
    component saturates at +-tau_max, as switches of their own (``saturation``).
    ``torque_input``: a disturbance torque d_tau added at the joints, last in P (for the
    linear models of ``apfc.analyze``).
    """
    if sensor is not None:
        return _compliant(model, controller, desired, sensor, stop_outside_range, tunable, tau_max, torque_input)
    n = model.n
    names = [*chain(*model.state_labels()), *controller.state_names(model)]
    t, X, p, s, F_d_par, F_d = _symbols(model, names, desired)
    gains = _gains(model, controller, tunable)
    sat = Saturation(model, tau_max)
    d_tau = ca.SX.sym("d_tau", n if torque_input else 0)
    F = ca.SX.sym("F", n)
    q, qdot, xc = X[:n], X[n:2 * n], X[2 * n:]

    def signals(force: ca.SX) -> Signals:
        return Signals(t=t, q=q, qdot=qdot, F=force, F_d=F_d, xc=xc, p=p, s=s, gains=gains)

    tau_free = _disturbed(sat.applied(call_law(controller, model, signals(F))[0]), d_tau)
    switching = switches_on(tau_free, F)
    if switching:  # piecewise in F: its Jacobian in F is zero (or constant) between the switches
        raise ValueError(f"controller {controller.name!r}: the torque switches on the measured force F "
                         f"({', '.join(switching)} of an expression of F), so it is not affine in F over its whole "
                         "range and the force/torque loop cannot be solved exactly (the plant would be driven by the "
                         "torque of one branch while another is reported); switch on the states, t or F_d instead, "
                         "or run with a compliant sensor (--sensor-stiffness), where F is a state")
    tau_F = ca.jacobian(tau_free, F)
    if ca.depends_on(tau_F, F):
        raise ValueError(f"controller {controller.name!r}: the torque is not affine in the "
                         "measured force F; the force/torque loop cannot be solved exactly")
    tau0 = ca.substitute(tau_free, F, ca.SX.zeros(n))
    qddot, force, den, den_scale = model.plant(q, qdot, p, s, tau0, tau_F)
    sig = signals(force)
    tau_law, xc_dot = call_law(controller, model, sig)
    tau = _disturbed(sat.applied(tau_law), d_tau)
    rhs = ca.vertcat(qdot, qddot, xc_dot)
    S = ca.vertcat(s, sat.s)
    P = ca.vertcat(p, S, F_d_par, *gains.values(), d_tau)

    x_pos = model.joint_space(q, qdot, p, s).x
    guard, guard_rate = sat.guards(model.guards(q, qdot, p), tau_law, t, X, rhs)
    V = controller.lyapunov(model, sig)
    loop = "H + (J - dtau/dF) Hp" if n == 1 else "det(H + (J^T - dtau/dF) Hp)"
    sing = [(f"the force loop determinant {loop}", den, den_scale)]
    sing += controller.singularities(model, sig)
    sing += range_margins(model, q) if stop_outside_range else []
    sing_ratio = ca.vertcat(*[ca.fabs(v) / sc for _, v, sc in sing])
    theta_star = model.theta(p, s)
    outs = {
        "x": x_pos, "F": force, "F_d": F_d, "tau": tau, "V": ca.SX(float("nan")) if V is None else V,
        "guard": guard, "guard_rate": guard_rate, "singularity": sing_ratio,
        "theta_star": theta_star, "rhs": rhs,
    }
    ode = ca.Function("ode", [t, X, P], [rhs], ["t", "X", "P"], ["rhs"])
    outputs = ca.Function("outputs", [t, X, P], list(outs.values()), ["t", "X", "P"], list(outs))
    return ClosedLoop(model, controller, names, list(outs), [d for d, _, _ in sing],
                      t, X, P, S, rhs, ode, outputs, gains={k: v.numel() for k, v in gains.items()},
                      switch_names=list(model.switches) + sat.names)


def _symbols(model: Model, names: list[str], desired: Desired | None) -> tuple[ca.SX, ...]:
    """t, X (one entry per name), p, s, the parameter F_d and the desired force (F_d or desired(t))."""
    t = ca.SX.sym("t")
    X = ca.SX.sym("X", len(names))
    F_d_par = ca.SX.sym("F_d", model.n)
    F_d = F_d_par if desired is None else ca.SX(desired(t))
    return t, X, ca.SX.sym("p", len(model.parameters)), ca.SX.sym("s", len(model.switches)), F_d_par, F_d


class Saturation:
    """Torque saturation at +-tau_max as switches located like contacts: two per torque
    component, 'tau_high' (tau_high1, ...) on where the law's torque is above tau_max and
    'tau_low' where it is below -tau_max, the applied torque then exactly +-tau_max (and
    independent of F: the force loop is solved with it). Their guards are the law's own
    torque against the bound, evaluated with the force the applied torque makes, so both
    sides agree on the boundary. No bound (None): no switches, the law's torque as it is."""

    def __init__(self, model: Model, tau_max: float | None):
        self.tau_max, n = tau_max, model.n
        num = [""] if n == 1 else [str(i + 1) for i in range(n)]
        self.names = [] if tau_max is None else [f"tau_{side}{i}" for i in num for side in ("high", "low")]
        self.s = ca.SX.sym("s_tau", len(self.names))

    def applied(self, tau: ca.SX) -> ca.SX:
        if self.tau_max is None:
            return tau
        parts = [ca.if_else(self.s[2 * i] > 0.5, self.tau_max,
                            ca.if_else(self.s[2 * i + 1] > 0.5, -self.tau_max, tau[i])) for i in range(tau.numel())]
        return ca.vertcat(*parts)

    def guards(self, model_guards: Any, tau_law: ca.SX, t: ca.SX, X: ca.SX, rhs: ca.SX) -> tuple[ca.SX, ca.SX]:
        """The model's (guard, guard rate) with the saturation's after them (``model_guards``:
        the model's two-output call, which CasADi's stubs type as one SX)."""
        guard, rate = model_guards
        if self.tau_max is None:
            return guard, rate
        g = ca.vertcat(*[ca.vertcat(tau_law[i] - self.tau_max, -self.tau_max - tau_law[i])
                         for i in range(tau_law.numel())])
        return ca.vertcat(guard, g), ca.vertcat(rate, ca.jtimes(g, X, rhs) + ca.jacobian(g, t))


def _disturbed(tau: ca.SX, d_tau: ca.SX) -> ca.SX:
    """``tau`` plus a disturbance torque where there is one (none: ``tau`` itself)."""
    return tau + d_tau if d_tau.numel() else tau


def _gains(model: Model, controller: Controller, tunable: bool) -> dict[str, ca.SX]:
    """{name: SX parameter} of the law's tunable gains, or none."""
    return {k: ca.SX.sym(k, len(v)) for k, v in controller.tunable(model).items()} if tunable else {}


def _compliant(model: Model, controller: Controller, desired: Desired | None, sensor: Sensor, stop_outside_range: bool,
               tunable: bool = False, tau_max: float | None = None, torque_input: bool = False) -> ClosedLoop:
    """The closed loop with a compliant sensor: an ODE in [q, q', x_m, x_m', xc]."""
    n = model.n
    names = [*chain(*model.state_labels(), *sensor_labels(model)), *controller.state_names(model)]
    t, X, p, s, F_d_par, F_d = _symbols(model, names, desired)
    gains = _gains(model, controller, tunable)
    sat = Saturation(model, tau_max)
    d_tau = ca.SX.sym("d_tau", n if torque_input else 0)
    q, qdot, x_m, xdot_m, xc = X[:n], X[n:2 * n], X[2 * n:3 * n], X[3 * n:4 * n], X[4 * n:]
    js = model.joint_space(q, qdot, p, s)
    x_pos, xdot, J, H, C, G = js.x, js.xdot, js.J, js.H, js.C, js.G
    force = sensor.stiffness * (x_pos - x_m) + sensor.damping * (xdot - xdot_m)
    sig = Signals(t=t, q=q, qdot=qdot, F=force, F_d=F_d, xc=xc, p=p, s=s, gains=gains)
    tau_law, xc_dot = call_law(controller, model, sig)
    tau = _disturbed(sat.applied(tau_law), d_tau)
    Hp, Cp, Gp, guard, guard_rate = model.passive(x_m, xdot_m, p, s)
    robot = tau - C - G - ca.mtimes(J.T, force)
    mass = force - Cp - Gp
    qddot = robot / H if n == 1 else ca.solve(H, robot)
    xddot_m = mass / Hp if n == 1 else ca.solve(Hp, mass)
    rhs = ca.vertcat(qdot, qddot, xdot_m, xddot_m, xc_dot)
    S = ca.vertcat(s, sat.s)
    P = ca.vertcat(p, S, F_d_par, *gains.values(), d_tau)
    guard, guard_rate = sat.guards((guard, guard_rate), tau_law, t, X, rhs)
    V = None  # (3.13) is the rigid loop's: with a sensor V' is not -K_i s's

    def det_ratio(M: ca.SX) -> ca.SX:
        if n == 1:
            return ca.fabs(M) / ca.fmax(ca.fabs(M), 1e-300)  # 1, or NaN/0 where M is 0 or NaN
        scale = ca.norm_2(M[0, :])
        for i in range(1, n):
            scale = scale * ca.norm_2(M[i, :])
        return ca.fabs(ca.det(M)) / scale

    sing = [("the robot inertia H", det_ratio(H)),
            ("the passive inertia H_p* (a sensed mass needs one)", det_ratio(Hp))]
    more = controller.singularities(model, sig) + (range_margins(model, q) if stop_outside_range else [])
    sing += [(d, ca.fabs(v) / sc) for d, v, sc in more]
    outs = {
        "x": x_pos, "F": force, "F_d": F_d, "tau": tau, "V": ca.SX(float("nan")) if V is None else V,
        "guard": guard, "guard_rate": guard_rate, "singularity": ca.vertcat(*[r for _, r in sing]),
        "theta_star": model.theta(p, s), "rhs": rhs,
    }
    ode = ca.Function("ode", [t, X, P], [rhs], ["t", "X", "P"], ["rhs"])
    outputs = ca.Function("outputs", [t, X, P], list(outs.values()), ["t", "X", "P"], list(outs))
    return ClosedLoop(model, controller, names, list(outs), [d for d, _ in sing],
                      t, X, P, S, rhs, ode, outputs, sensor, gains={k: v.numel() for k, v in gains.items()},
                      switch_names=list(model.switches) + sat.names)
