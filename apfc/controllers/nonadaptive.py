"""The non-adaptive law (3.1): tau = Phi theta* + J [F_d + K_i int F~].

It reads the *true* parameters and the current contact mode (theta* of the current
delta, READING.md item 10). With it the force error obeys F~ + K_i int F~ = 0 exactly.
"""

from __future__ import annotations

import casadi as ca

from apfc.controllers.base import Controller, Signals
from apfc.controllers.pi import _positive


class NonAdaptive(Controller):
    """Model-based force control with exact parameters."""

    name = "nonadaptive"

    def __init__(self, K_i: float = 800.0):
        self.K_i = _positive(K_i=K_i)

    def law(self, model, sig: Signals):
        known = ca.vertcat(*model.known_values(ca.vertsplit(sig.p)))
        Phi = model.regressor(sig.q, sig.qdot, sig.F, known, sig.s)
        theta = model.theta(sig.p, sig.s)
        J = model.joint_space(sig.q, sig.qdot, sig.p, sig.s)[2]
        z = sig.xc[0]
        tau = ca.dot(Phi, theta) + J * (sig.F_d + self.K_i * z)
        return tau, sig.F_d - sig.F

    def lyapunov(self, model, sig: Signals):
        return 0.5 * sig.xc[0] ** 2

    def singularities(self, model, sig: Signals):
        return _jacobian_singularity(model, sig)

    def describe(self) -> str:
        """One line naming the law and its gains."""
        return f"non-adaptive (3.1), K_i = {self.K_i:g}"


def _jacobian_singularity(model, sig: Signals):
    """Phi and Psi divide by J: the law is undefined where J = 0."""
    J = model.joint_space(sig.q, sig.qdot, sig.p, sig.s)[2]
    J_q = ca.jacobian(J, sig.q)
    return [("the Jacobian J (Phi and Psi divide by it)", J, ca.sqrt(J**2 + J_q**2))]
