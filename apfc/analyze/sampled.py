"""The sampled one-sample map: a sampled law's loop as ``apfc simulate --rate`` runs it.

At a sample the law measures (q, q', F with the torque still held), its control step
gives the torque to hold and its next state, then the plant moves over h with that
torque. Linearised at the fixed point the continuous analysis of the inner law finds
(the plant at rest, the held torque the one that keeps it there): the map's Jacobian is
the flow's sensitivity over h (CVODES' forward sensitivities) times the sample's. Its
eigenvalues, spectral radius and verdict against the unit circle; its noise is left out.

A spectral radius above 1 (off the circle's round-off, ``CIRCLE``) is unstable, however
little above. A rate so high that the one-sample map moves a mode of the continuous loop
by less than ``RESOLVE`` a sample (|Re lambda| h) cannot tell that mode from the circle:
it is refused with the continuous loop's verdict, never called stable or marginal.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from apfc import stops
from apfc.analyze.errors import AnalysisError
from apfc.analyze.held import scenario_F_d
from apfc.analyze.linear import Linear, directions, on_axis
from apfc.analyze.point import gain_vector
from apfc.controllers.base import Signals

__all__ = ["CIRCLE", "RESOLVE", "SampledMap", "map_verdict", "resolved"]

CIRCLE = 1e-11   # ||mu| - 1| below this: on the unit circle (a sampled map)
RESOLVE = 1e-10  # |Re lambda| h below this: a mode the map cannot tell from the circle (10x its tolerance)


def map_verdict(mu, circle: float) -> str:
    """A one-sample map's verdict from its eigenvalues ``mu``: unstable where one is off
    the unit circle (by more than ``circle``, its round-off) outside it, else marginal
    where one is on it, else stable."""
    size = np.abs(mu)
    return "unstable" if np.any(size > 1.0 + circle) else "marginal" if np.any(size >= 1.0 - circle) else "stable"


def resolved(lam, h: float, rate: float, continuous: dict) -> None:
    """Refuse (AnalysisError, one line) a sample period ``h`` at which a mode of the
    continuous loop off the imaginary axis (``lam``) moves |mu| by less than ``RESOLVE``
    a sample: the map's verdict would be its round-off. ``continuous``: that loop's
    spectrum (verdict, max_real), said instead."""
    if not len(lam):
        return
    slow = lam[np.argmin(np.abs(lam.real))]
    if abs(slow.real) * h >= RESOLVE:
        return
    mode = f"{slow.real:.3g}" + (f" +- {abs(slow.imag):.3g}j" if slow.imag else "")
    raise AnalysisError(f"--rate {rate:g}: at h = {h:.3g} s the one-sample map cannot resolve the loop's slowest mode "
                        f"({mode} 1/s moves |mu| by {abs(slow.real) * h:.2g} a sample, below {RESOLVE:g}: round-off "
                        f"beside the unit circle); at this rate the sampled loop is the continuous loop, analyse it "
                        f"without --rate (the continuous loop: {continuous['verdict']}, max Re = "
                        f"{continuous['max_real']:.3g} 1/s)")


class SampledMap:
    """The one-sample map of a sampled law at its fixed point: ``flow`` (CVODES over one
    sample, the time scaled to [0, 1], h last in its p), ``update`` (the control step,
    the law's tunable gains as inputs) and their Jacobians."""

    def __init__(self, sim, params, theta0, start, hold=None):
        from apfc.closed_loop import build
        from apfc.simulate import Simulator

        m, n, law = sim.model, sim.model.n, sim.controller
        # the Simulator's sampled loop with a disturbance torque d_tau last in P, added to
        # the held torque (the discrete model's first input; zero otherwise)
        self.sim = sim
        self.loop = lp = build(m, law, None, sim.sensor, sim.stop_outside_range, torque_input=True)
        inner = Simulator(m, law.inner, F_d=scenario_F_d(sim), sensor=sim.sensor,
                          stop_outside_range=sim.stop_outside_range, tunable=True)
        self.cont = Linear(inner, params, theta0, hold)
        self.np = sim._np  # plant states, then the held torque, then the law's
        self.point = self.cont.operating_point(start)
        self.mode, self.X = self.fixed(self.point)
        self.p, self.F_d, self.h0 = self.cont.p, self.cont.F_d, 1.0 / law.rate
        if self.h0 < 1e-9:
            raise AnalysisError(f"--rate {law.rate:g}: above 1e9 Hz the one-sample map is round-off "
                                "(analyse the continuous law)")
        self.n = n
        self.P = np.concatenate([self.p, self.mode, self.F_d, np.zeros(n)])
        X, P, h = lp.X, lp.P, ca.SX.sym("h")
        s = ca.SX.sym("s")
        ode = h * ca.substitute(lp.rhs, lp.t, s * h)
        self.flow = flow = ca.integrator("flow", "cvodes", {"x": X, "p": ca.vertcat(P, h), "t": s, "ode": ode}, 0.0,
                                         1.0, {"abstol": 1e-14, "reltol": 1e-12, "show_eval_warnings": False,
                                               "disable_internal_warnings": True})
        x0, pp = ca.MX.sym("x0", lp.nx), ca.MX.sym("p", P.numel() + 1)
        xf = flow(x0=x0, p=pp)["xf"]
        self._flow = ca.Function("flow_jac", [x0, pp], [xf, ca.jacobian(xf, x0)])
        out = lp.expressions()
        q, qdot, xc = X[:n], X[n:2 * n], X[self.np + n:]
        # the control step as the sampler's (apfc.step.control_step at the run's
        # parameters), with the law's tunable gains as inputs
        gains = {k: ca.SX.sym(k, len(v)) for k, v in self.cont.gains.items()}
        sig = Signals(t=ca.SX(0), q=q, qdot=qdot, F=out["F"], F_d=out["F_d"], xc=xc, p=ca.DM(m.params(params)),
                      s=lp.S[:len(m.switches)], gains=gains)
        tau_new, xc_dot = law.inner.law(m, sig)
        xc_next = law.inner.advance(m, xc, xc_dot, h)
        Xs = ca.vertcat(X[:self.np], tau_new, xc_next)
        G = ca.vertcat(*[gains[k] for k in self.cont.gain_names])
        self.update = ca.Function("update", [X, P, h, G], [Xs, ca.jacobian(Xs, X)])
        self.n_gains = G.numel()
        names = lp.state_names
        theta = [i for i, c in enumerate(names) if c.startswith("theta_hat_")]
        self.kept = [i for i in range(lp.nx) if not (self.cont.frozen and i in theta)]
        self.kept_names = [names[i] for i in self.kept]

    def fixed(self, point, gains=None):
        """(mode, X) of the map's fixed point: the continuous point with its torque held."""
        mode, Xc = point
        tau = self.cont.evaluate(Xc, self.cont.P(mode, gains))[3]
        return mode, np.concatenate([Xc[:self.np], tau, Xc[self.np:]])

    def map(self, h, gains=None, X=None):
        """(the map's matrix over the kept states, the fixed point's residual)."""
        X = self.X if X is None else X
        g = {**self.cont.gains, **(gains or {})}
        G = gain_vector(self.cont.gain_names, g)
        Xs, U = (np.array(v) for v in self.update(X, self.P, h, G))
        try:
            xf, Phi = (np.array(v) for v in self._flow(Xs.ravel(), np.concatenate([self.P, [h]])))
        except RuntimeError:
            stops.check()  # a signal inside CVODES is the command's end, not a period too long
            raise AnalysisError(f"the plant's flow over h = {h:g} s failed in CVODES (a period that long or "
                                "short is not analysed)") from None
        M = Phi @ U
        return M[np.ix_(self.kept, self.kept)], float(np.max(np.abs(xf.ravel() - X)))

    def radius(self, h, gains=None, X=None):
        """The spectral radius off the marginal eigenvalues at 1 (the estimates' directions)."""
        mu = np.linalg.eigvals(self.map(h, gains, X)[0])
        off = mu[np.abs(np.abs(mu) - 1.0) > CIRCLE]
        return float(np.max(np.abs(off))) if len(off) else 1.0

    def spectrum(self) -> dict:
        lam = np.linalg.eigvals(self.cont.matrix(self.point))  # a rate too high to resolve them: refused
        resolved(lam[~on_axis(lam)], self.h0, self.sim.controller.rate, self.cont.spectrum(self.point))
        M, residual = self.map(self.h0)
        mu, _ = np.linalg.eig(M)
        mu = mu[np.argsort(-np.abs(mu))]
        on_circle = np.abs(np.abs(mu) - 1.0) <= CIRCLE
        rho = float(np.max(np.abs(mu)))
        verdict = map_verdict(mu, CIRCLE)
        out = {"mode": dict(zip(self.sim.loop.switch_names, map(float, self.mode), strict=True)),
               "eigenvalues": [[float(v.real), float(v.imag)] for v in mu], "stable": verdict == "stable",
               "verdict": verdict, "spectral_radius": rho,
               "max_real": float(np.log(rho) / self.h0) if rho > 0 else -math.inf,
               "fixed_point_residual": residual, "sample_time": self.h0}
        off = mu[~on_circle]
        out["radius_off_circle"] = float(np.max(np.abs(off))) if len(off) else 0.0
        out["marginal"] = [bool(v) for v in on_circle]
        if np.any(on_circle):  # the null space of M - I: the directions the map keeps
            out["marginal_directions"] = directions(M - np.eye(len(M)), CIRCLE, self.kept_names)
        return out
