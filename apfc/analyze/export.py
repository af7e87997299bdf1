"""The python-control export: the linear model's inputs and outputs, and its StateSpace.

Inputs a disturbance torque at the joints (``d_tau``, last in the loop's P) and the
desired force (``F_d``), outputs the force (``F``) and the joint coordinates (``q``),
over the states the analysis keeps. Continuous: CasADi's exact Jacobians at the
operating point. A sampled law's is discrete with dt = 1/rate: the one-sample map,
d_tau held over the sample (in the force measured at its start too), F and q at the
sample before its control step.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from apfc.analyze.point import gain_vector

__all__ = ["continuous_io", "io_names", "sampled_io", "statespace"]


def io_names(m) -> tuple[list, list]:
    """The linear model's input names (d_tau, F_d) and output names (F, q)."""
    return ([f"d_{c}" for c in m.component_names("tau")] + m.component_names("F_d"),
            m.component_names("F") + list(m.coordinates))


def _force_jacobians(F, X, d_tau, F_d) -> list:
    """The force's Jacobians over the states, d_tau and F_d: C_F, D_tau, D_Fd."""
    return [ca.jacobian(F, X), ca.jacobian(F, d_tau), ca.jacobian(F, F_d)]


def _matrices(B_tau, B_Fd, C_F, D_tau, D_Fd, n, nx, kept) -> tuple:
    """(B, C, D) over the kept states: inputs d_tau then F_d, outputs F then q."""
    B = np.hstack([B_tau, B_Fd])[kept]
    C = np.vstack([C_F, np.eye(nx)[:n]])[:, kept]
    D = np.vstack([np.hstack([D_tau, D_Fd]), np.zeros((n, 2 * n))])
    return B, C, D


def continuous_io(lin, point) -> tuple:
    """(A, B, C, D) of the continuous linear model ``lin`` (``apfc.analyze.linear``) at
    ``point``, over the kept states."""
    lp, n = lin.loop, lin.n
    mode, X = point
    i_Fd = len(lin.sim.model.parameters) + len(lin.sim.loop.switch_names)  # F_d after the switches in P
    d_tau, F_d = lp.P[lp.P.numel() - n:], lp.P[i_Fd:i_Fd + n]
    io = ca.Function("io", [lp.X, lp.P], [ca.jacobian(lp.rhs, d_tau), ca.jacobian(lp.rhs, F_d),
                                          *_force_jacobians(lp.expressions()["F"], lp.X, d_tau, F_d)])
    A = lin.matrix(point)
    B_tau, B_Fd, C_F, D_tau, D_Fd = (np.array(v) for v in io(X, lin.P(mode)))
    return (A, *_matrices(B_tau, B_Fd, C_F, D_tau, D_Fd, n, len(X), lin.kept))


def sampled_io(smp) -> tuple:
    """(A, B, C, D) of the discrete linear model at the one-sample map's (``smp``,
    ``apfc.analyze.sampled``) fixed point, over the kept states."""
    lp, n, m = smp.loop, smp.n, smp.sim.model
    X, P = lp.X, lp.P
    i_Fd, nP = len(m.parameters) + len(lp.switch_names), P.numel()
    x0, Fd, dt = ca.MX.sym("x0", lp.nx), ca.MX.sym("F_d", n), ca.MX.sym("d_tau", n)
    rest = ca.MX.sym("rest", nP - 2 * n)  # P less F_d and d_tau
    Pm = ca.vertcat(rest[:i_Fd], Fd, rest[i_Fd:], dt)
    Gm, hm = ca.MX.sym("G", smp.n_gains), ca.MX.sym("h")
    xn = smp.flow(x0=smp.update(x0, Pm, hm, Gm)[0], p=ca.vertcat(Pm, hm))["xf"]
    io = ca.Function("io", [x0, rest, Fd, dt, hm, Gm], [ca.jacobian(xn, dt), ca.jacobian(xn, Fd)])
    out = ca.Function("out", [X, P], _force_jacobians(lp.expressions()["F"], X, P[nP - n:], P[i_Fd:i_Fd + n]))
    A = smp.map(smp.h0)[0]
    G = gain_vector(smp.cont.gain_names, smp.cont.gains)
    rest_value = np.concatenate([smp.P[:i_Fd], smp.P[i_Fd + n:nP - n]])
    B_tau, B_Fd = (np.array(v) for v in io(smp.X, rest_value, smp.F_d, np.zeros(n), smp.h0, G))
    C_F, D_tau, D_Fd = (np.array(v) for v in out(smp.X, smp.P))
    return (A, *_matrices(B_tau, B_Fd, C_F, D_tau, D_Fd, n, len(smp.X), smp.kept))


def statespace(a):
    """The ``apfc.analyze.Analysis`` ``a`` as a ``control.StateSpace`` (see
    ``Analysis.statespace``)."""
    try:
        import control
    except ImportError:
        raise ImportError("statespace needs python-control: pip install 'apfc[analysis]'") from None
    B, C, D, inputs, outputs, dt = a.io
    return control.ss(a.A, B, C, D, dt, inputs=inputs, outputs=outputs, states=list(a.states),
                      name=f"{a.model}_{a.controller.split(' ')[0]}")
