"""The adaptive law (3.5)+(3.8), as (4.2)-(4.3):

    tau = Phi(q, q', F) theta_hat + J [F_d + K_i int F~]
    d theta_hat/dt = Gamma Psi int F~,      Psi = Phi / J

and for n joints (F, F_d, s = int F~ in R^n, Phi n x m, Psi = J^-T Phi):

    tau = Phi theta_hat + J^T [F_d + K_i s],   d theta_hat/dt = Gamma Psi^T s

Only the known parameters (those the model lists in KNOWN) enter the law. Gamma is
given per parameter group *by name* (READING.md item 3), never by position.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from apfc.controllers.base import Controller, Signals, integral, jacobian_singularity, jacobian_transpose
from apfc.controllers.pi import _gain, _positive, gain_of, shown



class Adaptive(Controller):
    """Adaptive pure force control.

    Parameters
    ----------
    K_i : float or tuple
        Integral force gain (the paper: 800); for n joints a number or a diagonal (n
        positive gains).
    gamma : dict, optional
        Adaptation gain per parameter group, keyed by name (any spelling of the same
        expression) or identifier; it overrides the model's GAMMA (its mechanism file's
        ``[gamma]`` table; for the paper's example the gains of section 4.2). A Simulator
        gives the groups left without a gain the default of ``apfc.gains``.
    theta0 : dict, optional
        Initial estimate per group (default 0 for every group).
    """

    name = "adaptive"

    def __init__(self, K_i: float = 800.0, gamma: dict | None = None, theta0: dict | None = None):
        self.K_i = _gain(K_i=K_i)
        self.gamma = None if gamma is None else dict(gamma)
        self.theta0 = dict(theta0 or {})
        for name, value in (self.gamma or {}).items():
            _positive(**{f"gamma[{name}]": value})

    def gains(self, model) -> dict:
        """{group name: gain}: the model's table overridden by this controller's, by name."""
        out = {model.theta_names[model.theta_index(n)]: float(v) for n, v in model.gamma.items()}
        for name, value in (self.gamma or {}).items():
            out[model.theta_names[model.theta_index(name)]] = float(value)
        return out

    def missing_gains(self, model) -> list[str]:
        """The groups neither the model's table nor this controller gives a gain."""
        given = self.gains(model)
        return [n for n in model.theta_names if n not in given]

    def gamma_vector(self, model) -> np.ndarray:
        """Gamma's diagonal in the model's THETA order, matched by name."""
        missing = self.missing_gains(model)
        if missing:
            raise ValueError(f"no adaptation gain given for parameter group(s) {missing}")
        given = self.gains(model)
        return np.array([given[n] for n in model.theta_names])

    def state_names(self, model) -> list[str]:
        """int F~ (n of them), then one estimate per parameter group (named by identifier)."""
        return super().state_names(model) + [f"theta_hat_{i}" for i in model.theta_ids]

    def initial_state(self, model, int_F_err0=0.0) -> np.ndarray:
        """int F~(0) and theta_hat(0) (``theta0`` by name, else 0)."""
        x0 = super().initial_state(model, int_F_err0)
        for name, value in self.theta0.items():
            x0[model.n + model.theta_index(name)] = float(value)
        return x0

    def law(self, model, sig: Signals):
        known = ca.vertcat(*model.known_values(ca.vertsplit(sig.p)))
        Phi = model.Phi(sig.q, sig.qdot, sig.F, known, sig.s)
        Psi = model.Psi(sig.q, sig.qdot, sig.F, known, sig.s)
        z, theta_hat = integral(model, sig), sig.xc[model.n:]
        K_i = gain_of(model, "K_i", self.K_i)
        tau = ca.mtimes(Phi, theta_hat) + ca.mtimes(jacobian_transpose(model, sig), sig.F_d + K_i * z)
        gamma = ca.DM(self.gamma_vector(model))
        # (Gamma Psi^T) s: for one joint the paper's (Gamma Psi) int F~, in its order
        return tau, ca.vertcat(sig.F_d - sig.F, ca.mtimes(ca.mtimes(ca.diag(gamma), Psi.T), z))

    def lyapunov(self, model, sig: Signals):
        """V = 1/2 theta~' Gamma^-1 theta~ + 1/2 s's, s = int F~, theta* of the current mode (3.13)."""
        z = integral(model, sig)
        theta_err = sig.xc[model.n:] - model.theta(sig.p, sig.s)
        gamma = ca.DM(self.gamma_vector(model))
        return 0.5 * ca.sum1(theta_err**2 / gamma) + 0.5 * ca.dot(z, z)

    def singularities(self, model, sig: Signals):
        return jacobian_singularity(model, sig)

    def describe(self) -> str:
        gains = "the model's" if self.gamma is None else ", ".join(f"{k}: {v:g}" for k, v in self.gamma.items())
        return f"adaptive (4.2)-(4.3), K_i = {shown(self.K_i)}, Gamma = {{{gains}}}"
