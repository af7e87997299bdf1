"""What every force controller provides to the closed loop.

All controllers here integrate the force error, ``z = int_0^t F~``, with
``F~ = F_d - F``; adaptive ones carry more states. A controller's torque must be affine
in the measured force F (the closed loop solves the force/torque loop exactly).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass
class Signals:
    """Symbolic signals a controller law reads (CasADi SX scalars/vectors)."""

    t: ca.SX
    q: ca.SX
    qdot: ca.SX
    F: ca.SX        # measured force
    F_d: ca.SX      # desired force
    xc: ca.SX       # controller states; xc[0] is z = int F~
    p: ca.SX        # true plant parameters (only the non-adaptive law may read them)
    s: ca.SX        # contact switches (only the non-adaptive law may read them)


class Controller:
    """Base class: subclasses define ``name``, ``law`` and optionally more states."""

    name = "controller"

    def state_names(self, model) -> list[str]:
        """Names of the controller states; the first is always int F~."""
        return ["int_F_err"]

    def initial_state(self, model, int_F_err0: float = 0.0) -> np.ndarray:
        """Initial controller states."""
        x0 = np.zeros(len(self.state_names(model)))
        x0[0] = int_F_err0
        return x0

    def law(self, model, sig: Signals):
        """Return (tau, d(xc)/dt) as CasADi expressions."""
        raise NotImplementedError

    def lyapunov(self, model, sig: Signals):
        """The controller's Lyapunov function V, or None where it has none."""
        return None

    def singularities(self, model, sig: Signals) -> list[tuple[str, ca.SX, ca.SX]]:
        """(description, value, scale): the law is undefined where value/scale -> 0."""
        return []

    def describe(self) -> str:
        """One line naming the law and its gains."""
        return self.name
