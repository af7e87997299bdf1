"""Assemble robot + passive mechanism + controller into one ODE, exactly.

The controller feeds back the measured F and F depends on tau, so the torque law is
first written with F as a free symbol, split as tau = tau0 + tau_F F (refused if it is
not affine in F), and the generated ``plant`` solves robot and mass together for
(q'', F). The result is an ODE in X = [q, q', controller states] with parameters
P = [p, s, F_d]: no algebraic loop is left for the integrator.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from apfc.controllers.base import Controller, Signals
from apfc.model import Model

__all__ = ["ClosedLoop", "build"]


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

    @property
    def nx(self) -> int:
        return self.X.numel()


def build(model: Model, controller: Controller, desired=None) -> ClosedLoop:
    """Build the closed-loop ODE and its output map for ``model`` under ``controller``.

    ``desired(t)`` gives the desired force as a CasADi expression of time; by default it
    is the constant parameter F_d, the last entries of P (which stay in P either way). For
    an n-joint model q, qdot, F and F_d are n-vectors; X = [q, qdot, controller states].
    """
    n = model.n
    q_names, qdot_names = model.state_labels()
    names = q_names + qdot_names + controller.state_names(model)
    t = ca.SX.sym("t")
    X = ca.SX.sym("X", len(names))
    p = ca.SX.sym("p", len(model.parameters))
    s = ca.SX.sym("s", len(model.switches))
    F_d_par = ca.SX.sym("F_d", n)
    F_d = F_d_par if desired is None else ca.SX(desired(t))
    F = ca.SX.sym("F", n)
    q, qdot, xc = X[:n], X[n:2 * n], X[2 * n:]

    def signals(force):
        return Signals(t=t, q=q, qdot=qdot, F=force, F_d=F_d, xc=xc, p=p, s=s)

    tau_free, _ = controller.law(model, signals(F))
    tau_F = ca.jacobian(tau_free, F)
    if ca.depends_on(tau_F, F):
        raise ValueError(f"controller {controller.name!r}: the torque is not affine in the "
                         "measured force F; the force/torque loop cannot be solved exactly")
    tau0 = ca.substitute(tau_free, F, ca.SX.zeros(n))
    qddot, force, den, den_scale = model.plant(q, qdot, p, s, tau0, tau_F)
    sig = signals(force)
    tau, xc_dot = controller.law(model, sig)
    rhs = ca.vertcat(qdot, qddot, xc_dot)
    P = ca.vertcat(p, s, F_d_par)

    x_pos = model.joint_space(q, qdot, p, s)[0]
    guard, guard_rate = model.guards(q, qdot, p)
    V = controller.lyapunov(model, sig)
    loop = "H + (J - dtau/dF) Hp" if n == 1 else "det(H + (J^T - dtau/dF) Hp)"
    sing = [(f"the force loop determinant {loop}", den, den_scale)]
    sing += controller.singularities(model, sig)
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
                      t, X, P, s, rhs, ode, outputs)
