"""The sampled loop: the samples of a fixed-rate law around the hybrid integrator.

At each sample time the law reads q (with its seeded noise), q' and F (noise), runs its
control step (``apfc.step``: the function its C code runs), saturates the torque and
holds it; the held torque and the law's states are states of the closed loop with zero
derivative, reset here. The Simulator calls ``sample`` at each sample time and then
integrates one sample interval (``apfc.hybrid``); events inside it are located as ever.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from apfc.cvodes import Buffered
from apfc.hybrid import SimulationError
from apfc.step import control_step

__all__ = ["SampledLoop"]


class SampledLoop:
    """The samples of ``controller`` (an ``apfc.controllers.Sampled``) on ``model``'s closed
    loop ``loop``; ``plant_states`` is the number of states before the controller's (the
    held torque, then the law's own); ``hybrid`` (the loop's ``HybridIntegrator``) names
    states in messages."""

    def __init__(self, model, controller, loop, plant_states: int, hybrid):
        self.n, self.controller, self._np, self._hybrid = model.n, controller, plant_states, hybrid
        self.control = Buffered(control_step(model, controller.inner))
        out = loop.expressions()
        self._measure = Buffered(ca.Function("measure", [loop.t, loop.X, loop.P], [out["F"], out["F_d"]]))
        self.reset({})

    def reset(self, stats: dict) -> None:
        """Before a run: the noise from the law's seed; samples counted in ``stats``."""
        self.stats, self.noise = stats, np.random.default_rng(self.controller.seed)

    def sample(self, t, X, P, mode):
        """A sample at t: measure (with noise), run the control step, hold its torque
        (saturated) and keep the law's next state. Returns the state after the update."""
        n, ctrl, noise = self.n, self.controller, self.noise
        M = self._measure
        M.args[0][0, 0], M.args[1][:, 0], M.args[2][:, 0] = t, X, P
        M()
        F, F_d = M.res[0][:, 0].copy(), M.res[1][:, 0].copy()
        q, qdot, xc = X[:n].copy(), X[n:2 * n], X[self._np + n:]
        if ctrl.noise_q:
            q = q + noise.normal(0.0, ctrl.noise_q, n)
        if ctrl.noise_F:
            F = F + noise.normal(0.0, ctrl.noise_F, n)
        S = self.control
        for arg, value in zip(S.args, (q, qdot, F, F_d, xc, 1.0 / ctrl.rate, mode)):
            arg.reshape(-1, order="F")[:] = value
        S()
        tau, xc_next = S.res[0][:, 0], S.res[1][:, 0]
        if ctrl.tau_max is not None:
            clipped = np.clip(tau, -ctrl.tau_max, ctrl.tau_max)
            if np.any(clipped != tau):
                self.stats["saturated_samples"] = self.stats.get("saturated_samples", 0) + 1
            tau = clipped
        self.stats["samples"] = self.stats.get("samples", 0) + 1
        out = X.copy()
        out[self._np:self._np + n], out[self._np + n:] = tau, xc_next
        if not np.all(np.isfinite(out)):
            raise SimulationError(f"the control step gave a non-finite torque or state at t={t:.6g} s; "
                                  f"state {self._hybrid.state_text(X)}", t, self._hybrid.state(X))
        return out
