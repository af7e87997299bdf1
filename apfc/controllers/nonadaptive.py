"""The non-adaptive law (3.1): tau = Phi theta* + J^T [F_d + K_i int F~] (J for one joint).

It reads the *true* parameters and the current contact mode (theta* of the current
delta, paper note 10, docs/explanation/paper.md). With it the force error obeys F~ + K_i int F~ = 0 exactly.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from apfc.controllers.base import Controller, GainLike, Signals, integral, jacobian_singularity, jacobian_transpose
from apfc.controllers.pi import _gain, _values, shown

if TYPE_CHECKING:
    from apfc.model import Model


class NonAdaptive(Controller):
    """Model-based force control with exact parameters."""

    name = "nonadaptive"

    def __init__(self, K_i: GainLike = 800.0) -> None:
        self.K_i = _gain(K_i=K_i)

    def law(self, model: Model, sig: Signals) -> tuple[ca.SX, ca.SX]:
        known = ca.vertcat(*model.known_values(ca.vertsplit(sig.p)))
        Phi = model.Phi(sig.q, sig.qdot, sig.F, known, sig.s)
        theta = model.theta(sig.p, sig.s)
        z = integral(model, sig)
        K_i = self.gain(model, sig, "K_i", self.K_i)
        tau = ca.mtimes(Phi, theta) + ca.mtimes(jacobian_transpose(model, sig), sig.F_d + K_i * z)
        w = model.known_torque(sig.q, sig.qdot, sig.F, known, sig.s)
        if w is not None:  # a known robot's dynamics (a URDF's), fed forward
            tau = tau + w
        return tau, sig.F_d - sig.F

    def lyapunov(self, model: Model, sig: Signals) -> ca.SX:
        z = integral(model, sig)
        return 0.5 * ca.dot(z, z)

    def tunable(self, model: Model) -> dict[str, np.ndarray]:
        return {"K_i": _values(model, "K_i", self.K_i)}

    def singularities(self, model: Model, sig: Signals) -> list[tuple[str, ca.SX, ca.SX]]:
        return jacobian_singularity(model, sig)

    def describe(self) -> str:
        """One line naming the law and its gains."""
        return f"non-adaptive (3.1), K_i = {shown(self.K_i)}"
