"""The adaptive law (3.5)+(3.8), as (4.2)-(4.3):

    tau = Phi(q, q', F) theta_hat + J [F_d + K_i int F~]
    d theta_hat/dt = Gamma Psi int F~,      Psi = Phi / J

and for n joints (F, F_d, s = int F~ in R^n, Phi n x m, Psi = J^-T Phi):

    tau = Phi theta_hat + J^T [F_d + K_i s],   d theta_hat/dt = Gamma Psi^T s

Only the known parameters (those the model lists in KNOWN) enter the law. Gamma is
given per parameter group *by name* (paper note 3, docs/explanation/paper.md), never by position.

Robust adaptation (each off by default; the paper's law is the default):

* sigma-modification: ``- sigma (theta_hat - theta_hat(0))`` is added to the update, a
  leak towards the initial estimate at the rate sigma (1/s, the same for every group);
* projection: ``bounds`` per group; the update of a group is stopped where it would
  leave [lo, hi] (continuous time), and the discrete step clips the estimate to it;
* dead zone: the update is scaled by w = clip(e/dead_zone - 1, 0, 1) with e = |K_i int F~|
  (in N): off inside e <= dead_zone, full beyond twice it, continuous in between so that
  CVODES need not stop at its edge. e is the force error the update is driven by (the
  integral part of the error model F~ + K_i int F~ = -Psi theta~, the term of V' that
  the update must dominate); a dead zone on the measured |F~| itself was tried: it stops
  the update when F~ is small but int F~ is not, and the paper's run then never settles.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from apfc.controllers.base import Controller, GainLike, Signals, integral, jacobian_singularity, jacobian_transpose
from apfc.controllers.pi import _gain, _nonnegative, _positive, _values, shown

if TYPE_CHECKING:
    from apfc.model import Model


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
        Initial estimate per group (default 0 for every group; a bounded group starts at
        the point of its bounds nearest to it).
    sigma : float
        sigma-modification rate, 1/s (default 0: none).
    bounds : dict, optional
        {group: (lo, hi)}: projection of those estimates onto [lo, hi] (either may be
        infinite or None, not both).
    dead_zone : float
        Dead zone of the update on |K_i int F~|, N (default 0: none).
    """

    name = "adaptive"

    def __init__(self, K_i: GainLike = 800.0, gamma: dict[str, float] | None = None,
                 theta0: dict[str, float] | None = None, sigma: float = 0.0,
                 bounds: dict[str, tuple[float | None, float | None]] | None = None, dead_zone: float = 0.0) -> None:
        self.K_i = _gain(K_i=K_i)
        self.gamma = None if gamma is None else dict(gamma)
        self.theta0 = dict(theta0 or {})
        for name, value in (self.gamma or {}).items():
            _positive(**{f"gamma[{name}]": value})
        self.sigma, self.dead_zone = _nonnegative("sigma", sigma), _nonnegative("dead_zone", dead_zone)
        if self.sigma > 1e6 or self.dead_zone > 1e9:
            raise ValueError(f"{'sigma' if self.sigma > 1e6 else 'dead_zone'} must be at most "
                             f"{'1e6 (1/s)' if self.sigma > 1e6 else '1e9 (N)'}, got "
                             f"{self.sigma if self.sigma > 1e6 else self.dead_zone:g}")
        self.bounds: dict[str, tuple[float, float]] = {}
        if bounds is not None and not isinstance(bounds, dict):
            raise ValueError(f"bounds must be a dict {{group: (lo, hi)}}, got {type(bounds).__name__}")
        for name, pair in (bounds or {}).items():
            if not isinstance(name, str):
                raise ValueError(f"bounds: a group is named by a string, got {name!r}")
            try:
                a, b = pair
                lo, hi = -math.inf if a is None else float(a), math.inf if b is None else float(b)
            except (TypeError, ValueError):
                raise ValueError(f"bounds[{name}] must be a pair (lo, hi), got {pair!r}") from None
            if math.isnan(lo) or math.isnan(hi) or not lo < hi or (math.isinf(lo) and math.isinf(hi)):
                raise ValueError(f"bounds[{name}] must have lo < hi, at least one finite, got ({lo:g}, {hi:g})")
            if max(abs(v) for v in (lo, hi) if math.isfinite(v)) > 1e15:
                raise ValueError(f"bounds[{name}] must lie within +-1e15, got ({lo:g}, {hi:g})")
            self.bounds[name] = (lo, hi)

    def for_model(self, model: Model) -> Adaptive:
        """This law with every group of ``gamma``, ``theta0`` and ``bounds`` named as
        ``model`` names it (its THETA entry), so that what is recorded or written into C is
        the model's own text, never a spelling given by a user. Two spellings of one group
        in the same option are refused (one would silently win)."""
        out = copy.copy(self)
        for option in ("gamma", "theta0", "bounds"):
            given = getattr(self, option)
            if given is None:
                continue
            setattr(out, option, {model.theta_names[i]: value for i, _, value in model.spelled(option, given)})
        return out

    @property
    def robust(self) -> bool:
        """Whether any robust modification is on."""
        return bool(self.sigma or self.dead_zone or self.bounds)

    def bound_vectors(self, model: Model) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) in THETA order, -inf/inf where a group is not bounded."""
        lo, hi = np.full(len(model.theta_names), -np.inf), np.full(len(model.theta_names), np.inf)
        for name, (a, b) in self.bounds.items():
            i = model.theta_index(name)
            lo[i], hi[i] = a, b
        return lo, hi

    def gains(self, model: Model) -> dict[str, float]:
        """{group name: gain}: the model's table overridden by this controller's, by name."""
        out = {model.group(n): float(v) for n, v in model.gamma.items()}
        for name, value in (self.gamma or {}).items():
            out[model.group(name)] = float(value)
        return out

    def missing_gains(self, model: Model) -> list[str]:
        """The groups neither the model's table nor this controller gives a gain."""
        given = self.gains(model)
        return [n for n in model.theta_names if n not in given]

    def gamma_vector(self, model: Model) -> np.ndarray:
        """Gamma's diagonal in the model's THETA order, matched by name."""
        missing = self.missing_gains(model)
        if missing:
            raise ValueError(f"no adaptation gain given for parameter group(s) {missing}")
        given = self.gains(model)
        return np.array([given[n] for n in model.theta_names])

    def state_names(self, model: Model) -> list[str]:
        """int F~ (n of them), then one estimate per parameter group (named by identifier)."""
        return super().state_names(model) + [f"theta_hat_{i}" for i in model.theta_ids]

    def initial_state(self, model: Model, int_F_err0: float | Sequence[float] = 0.0) -> np.ndarray:
        """int F~(0) and theta_hat(0) (``theta0`` by name, else 0)."""
        x0 = super().initial_state(model, int_F_err0)
        for name, value in self.theta0.items():
            x0[model.n + model.theta_index(name)] = float(value)
        if self.bounds:
            lo, hi = self.bound_vectors(model)
            x0[model.n:] = np.clip(x0[model.n:], lo, hi)
        return x0

    def advance(self, model: Model, xc: ca.SX, xc_dot: ca.SX, h: ca.SX) -> ca.SX:
        """The discrete update: forward Euler, then the estimates clipped to their bounds."""
        nxt = xc + h * xc_dot
        if not self.bounds:
            return nxt
        lo, hi = self.bound_vectors(model)
        n = model.n
        theta = nxt[n:]
        parts = [ca.fmin(ca.fmax(theta[i], lo[i]), hi[i]) if np.isfinite(lo[i]) or np.isfinite(hi[i]) else theta[i]
                 for i in range(theta.numel())]
        return ca.vertcat(nxt[:n], *parts)

    def law(self, model: Model, sig: Signals) -> tuple[ca.SX, ca.SX]:
        known = ca.vertcat(*model.known_values(ca.vertsplit(sig.p)))
        Phi = model.Phi(sig.q, sig.qdot, sig.F, known, sig.s)
        Psi = model.Psi(sig.q, sig.qdot, sig.F, known, sig.s)
        z, theta_hat = integral(model, sig), sig.xc[model.n:]
        K_i = self.gain(model, sig, "K_i", self.K_i)
        tau = ca.mtimes(Phi, theta_hat) + ca.mtimes(jacobian_transpose(model, sig), sig.F_d + K_i * z)
        w = model.known_torque(sig.q, sig.qdot, sig.F, known, sig.s)
        if w is not None:  # a known robot's dynamics (a URDF's), fed forward
            tau = tau + w
        gamma = self._gamma(model, sig)
        # (Gamma Psi^T) s: for one joint the paper's (Gamma Psi) int F~, in its order
        rate = ca.mtimes(ca.mtimes(ca.diag(gamma), Psi.T), z)
        if self.robust:
            rate = self._robust(model, sig, theta_hat, rate)
        return tau, ca.vertcat(sig.F_d - sig.F, rate)

    def _robust(self, model: Model, sig: Signals, theta_hat: ca.SX, rate: ca.SX) -> ca.SX:
        """The update with the dead zone, sigma-modification and projection, in that order."""
        K_i = self.gain(model, sig, "K_i", self.K_i)
        if self.dead_zone:
            err = ca.norm_2(K_i * integral(model, sig))
            rate = rate * ca.fmin(ca.fmax(err / self.dead_zone - 1.0, 0.0), 1.0)
        if self.sigma:
            rate = rate - self.sigma * (theta_hat - ca.DM(self.initial_state(model)[model.n:]))
        if self.bounds:
            lo, hi = self.bound_vectors(model)
            parts = []
            for i in range(rate.numel()):
                r = rate[i]
                if np.isfinite(lo[i]) or np.isfinite(hi[i]):
                    outward = ca.logic_or(ca.logic_and(theta_hat[i] >= hi[i], r > 0),
                                          ca.logic_and(theta_hat[i] <= lo[i], r < 0))
                    r = ca.if_else(outward, 0.0, r)
                parts.append(r)
            rate = ca.vertcat(*parts)
        return rate

    def lyapunov(self, model: Model, sig: Signals) -> ca.SX | None:
        """V = 1/2 theta~' Gamma^-1 theta~ + 1/2 s's, s = int F~, theta* of the current mode (3.13);
        None with a robust modification (its V' is not -K_i s's)."""
        if self.robust:
            return None
        z = integral(model, sig)
        theta_err = sig.xc[model.n:] - model.theta(sig.p, sig.s)
        gamma = self._gamma(model, sig)
        return 0.5 * ca.sum1(theta_err**2 / gamma) + 0.5 * ca.dot(z, z)

    def _gamma(self, model: Model, sig: Signals) -> ca.SX | ca.DM:
        """Gamma's diagonal as the law reads it: the closed loop's parameter, else the gains."""
        if sig.gains and "gamma" in sig.gains:
            return sig.gains["gamma"]
        return ca.DM(self.gamma_vector(model))

    def tunable(self, model: Model) -> dict[str, np.ndarray]:
        """K_i and Gamma's diagonal (in THETA order); the robust options are not: each
        changes the Jacobian's structure, so the law is rebuilt for them."""
        return {"K_i": _values(model, "K_i", self.K_i), "gamma": self.gamma_vector(model)}

    def singularities(self, model: Model, sig: Signals) -> list[tuple[str, ca.SX, ca.SX]]:
        return jacobian_singularity(model, sig)

    def describe(self) -> str:
        gains = "the model's" if self.gamma is None else ", ".join(f"{k}: {v:g}" for k, v in self.gamma.items())
        out = f"adaptive (4.2)-(4.3), K_i = {shown(self.K_i)}, Gamma = {{{gains}}}"
        if self.sigma:
            out += f", sigma-modification {self.sigma:g} 1/s"
        if self.bounds:
            out += ", projection onto " + ", ".join(f"{k} in [{a:g}, {b:g}]" for k, (a, b) in self.bounds.items())
        if self.dead_zone:
            out += f", dead zone {self.dead_zone:g} N"
        return out
