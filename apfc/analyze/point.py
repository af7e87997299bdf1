"""The operating point: the robot and the mass at rest with the force at F_d.

The closed loop as the Simulator builds it (with a disturbance torque d_tau last in P,
the linear model's first input), its rest equations and their Jacobian as numeric
functions. The unknowns are the positions (q, and x_m with a sensor) and int F~; the
equations are q'' = 0, x_m'' = 0 and F = F_d (int F~' = 0): Newton's method
(``apfc.analyze.newton``) on CasADi's exact Jacobian from starts spread over the joint
range (first where the held run ended), in every contact mode, each solution checked
against its mode's guards, the one nearest the run's start q0 kept. An adaptive law's
estimates are not unknowns: they are held (``apfc.analyze.held``), or frozen at theta0.
"""

from __future__ import annotations

import itertools
import math

import casadi as ca
import numpy as np

from apfc.analyze.errors import AnalysisError
from apfc.analyze.newton import FLOOR_FACTOR, failed_text, newton

__all__ = ["RestPoint", "gain_vector"]


def gain_vector(names, gains) -> np.ndarray:
    """The tunable gains ``names`` of ``gains`` as P holds them, one after the other."""
    return np.concatenate([gains[k] for k in names]) if names else np.zeros(0)


class RestPoint:
    """The closed loop's equations at rest and its Jacobian, as numeric functions, and the
    operating point they give."""

    def __init__(self, sim, params, theta0, hold=None):
        from apfc.closed_loop import build

        m = sim.model
        # the Simulator's closed loop with a disturbance torque d_tau last in P (the linear
        # model's first input): the same rows and states otherwise
        lp = build(m, sim.controller, None, sim.sensor, sim.stop_outside_range, tunable=True, tau_max=sim.tau_max,
                   torque_input=True)
        self.sim, self.loop = sim, lp
        n, self.n = m.n, m.n
        self.p = m.params(params)
        self.F_d = np.atleast_1d(np.array(sim.F_d, dtype=float)).reshape(-1)
        if len(self.F_d) == 1 and n > 1:
            self.F_d = np.repeat(self.F_d, n)
        names = lp.state_names
        rates = set(m.state_labels()[1])
        pos = list(range(n))
        if lp.sensor is not None:
            pos += list(range(2 * n, 3 * n))
            rates |= set(names[3 * n:4 * n])
        self.z = [names.index(c) for c in m.component_names("int_F_err")]
        self.theta = [i for i, c in enumerate(names) if c.startswith("theta_hat_")]
        self.unknown = pos + self.z
        self.rate_idx = [i for i, c in enumerate(names) if c in rates]
        # the equations: the rates' derivatives and int F~' (= F_d - F)
        self.eqs = self.rate_idx + self.z
        self.names = names
        self.frozen = bool(theta0)
        self.theta0 = theta0 or {}
        self.projected = []  # frozen groups outside the law's bounds, projected onto them
        self.hold = hold  # (estimates, how they were found): held as states, not frozen
        self.kept = [i for i in range(lp.nx) if not (self.frozen and i in self.theta)]
        self.kept_names = [names[i] for i in self.kept]
        out = lp.expressions()
        self._f = ca.Function("f", [lp.X, lp.P], [lp.rhs, ca.jacobian(lp.rhs, lp.X), out["F"], out["tau"],
                                                  out["guard"]])
        self.gain_names = list(lp.gains)
        self.gains = {k: v.copy() for k, v in sim.gains.items()}
        self.floor = self.closest = self.point_floor = None  # Newton's last round-off floor, its closest miss

    # -- numbers ---------------------------------------------------------------------
    def P(self, mode, gains=None):
        g = {**self.gains, **(gains or {})}
        G = gain_vector(self.gain_names, g)
        return np.concatenate([self.p, mode, self.F_d, G, np.zeros(self.n)])

    def estimate(self, mode):
        """The estimates the point holds: theta0 where given (frozen), else those ``hold``
        gives, else theta* of the mode."""
        m = self.sim.model
        k = len(m.switches)
        theta = np.array(m.theta(self.p, mode[:k])).ravel() if self.hold is None else self.hold[0].copy()
        for name, value in self.theta0.items():
            try:
                theta[m.theta_index(name)] = float(value)
            except KeyError as err:
                raise AnalysisError(f"theta0: {err.args[0]}") from None
        law = self.sim.controller
        if self.frozen and getattr(law, "bounds", None):  # a bounded law never holds an estimate outside
            lo, hi = law.bound_vectors(m)
            clipped = np.clip(theta, lo, hi)
            self.projected = [m.theta_names[i] for i in np.flatnonzero(clipped != theta)]
            theta = clipped
        return theta

    def evaluate(self, X, P):
        rhs, J, F, tau, g = self._f(X, P)
        return (np.array(rhs).ravel(), np.array(J), np.array(F).ravel(), np.array(tau).ravel(),
                np.array(g).ravel())

    def state(self, u, mode):
        X = np.zeros(self.sim.loop.nx)
        X[self.unknown] = u
        if self.theta:
            X[self.theta] = self.estimate(mode)
        return X

    def newton(self, u, mode, gains=None, iters=60):
        """Newton on the rest equations from u (``apfc.analyze.newton.newton``): the
        solution or None; ``floor`` the round-off floor it was accepted at (None: its
        step converged); ``closest`` (least residual, start, mode) of the failed ones."""
        P = self.P(mode, gains)

        def f(u):
            rhs, J, *_ = self.evaluate(self.state(u, mode), P)
            r = rhs[self.eqs]
            return (r, J[np.ix_(self.eqs, self.unknown)]) if np.all(np.isfinite(r)) else None

        u0 = u
        u, self.floor, r = newton(f, u, iters)
        if u is None and r is not None and (self.closest is None or np.max(np.abs(r)) < self.closest[0]):
            self.closest = (float(np.max(np.abs(r))), u0[:self.n].copy(), mode)
        return u

    def operating_point(self, q_start, gains=None, guess=None):
        """(X, mode) nearest q_start; AnalysisError where none."""
        m, n = self.sim.model, self.n
        k = len(self.sim.loop.switch_names)
        found, rejected, self.closest = [], 0, None
        if guess is not None:  # continuation from a point found before
            starts, modes, q_start = [guess[1][self.unknown]], [guess[0]], guess[1][:n]
        else:
            starts = self._starts(q_start)
            modes = [np.array(c, dtype=float) for c in itertools.product((0.0, 1.0), repeat=k)]
        for mode in modes:
            for u0 in starts:
                u = self.newton(u0, mode, gains)
                if u is None:
                    continue
                floor = self.floor
                X = self.state(u, mode)
                _, _, F, _, g = self.evaluate(X, self.P(mode, gains))
                # F to 1e-6 (a stiff sensor's force is x_m's round-off times k_s) or to the
                # round-off Newton stalled at (F_d - F is the last n equations), in contact
                contact = mode[:len(m.switches)]
                atol = 1e-9 if floor is None else max(1e-9, FLOOR_FACTOR * float(np.max(floor[-n:])))
                if (not np.allclose(F, self.F_d, rtol=1e-6, atol=atol) or not np.all((g > 0) == (mode > 0.5))
                        or (len(contact) and not np.any(contact > 0.5))
                        or (m.q_ranges and not all(r is None or r[0] <= v <= r[1]
                                                   for r, v in zip(m.q_ranges, X[:n], strict=True)))):
                    rejected += 1
                    continue
                found.append((float(np.linalg.norm(X[:n] - q_start)), mode, X, floor))
        if not found:
            raise AnalysisError(failed_text(self.F_d, len(starts), len(modes), self.closest, rejected,
                                            self.sim.loop.switch_names, self.sim.tau_max))
        found.sort(key=lambda f: f[0])
        if guess is None:
            self.point_floor = found[0][3]  # the describe text says where Newton stalled at round-off
        return found[0][1], found[0][2]

    def _starts(self, q_start) -> list:
        """Newton's starts: where the held run ended first, then a grid over the joint
        range (one joint; several: around q_start), the sensed mass where it touches."""
        m, n = self.sim.model, self.n
        rng = [(r if r is not None else (-math.pi, math.pi)) for r in (m.q_ranges or [None] * n)]
        grid = [np.linspace(lo, hi, 13) for lo, hi in rng] if n == 1 else [q_start + d for d in
                                                                           np.linspace(-0.5, 0.5, 5)]
        starts = []
        ends = [self.hold[2]] if self.hold is not None else []  # where the run ended, first
        for q in [*ends, *(grid[0] if n == 1 else grid)]:
            u = np.zeros(len(self.unknown))
            u[:n] = q
            if self.sim.loop.sensor is not None:
                x = m.joint_space(np.atleast_1d(q), np.zeros(n), self.p, np.ones(len(m.switches))).x
                u[n:2 * n] = np.array(x).ravel()
            starts.append(u)
        return starts

    def describe(self, point) -> dict:
        """The operating point as the report gives it: states, F, tau, mode, how found."""
        mode, X = point
        P = self.P(mode)
        _, _, F, tau, _ = self.evaluate(X, P)
        m = self.sim.model
        how = "at rest with F = F_d by Newton's method on the exact Jacobian, nearest the start q0"
        if self.point_floor is not None:
            how += (f" (its steps stalled at the rest equations' round-off: residual within {FLOOR_FACTOR:g}x its "
                    f"floor, F = F_d to {FLOOR_FACTOR * float(np.max(self.point_floor[-self.n:])):.2g} N)")
        if self.theta:
            how += "; estimates " + ("frozen at theta0 (the other groups at theta*)" if self.frozen
                                     else self.hold[1] if self.hold else "at theta* of the mode")
            if self.projected:
                how += (f"; theta0 of {', '.join(self.projected)} projected onto the law's bounds "
                        "(the bounded law never holds an estimate outside them)")
        return {"state": {self.names[i]: float(X[i]) for i in range(len(X))},
                "F": dict(zip(m.component_names("F"), map(float, F), strict=True)),
                "tau": dict(zip(m.component_names("tau"), map(float, tau), strict=True)),
                "mode": dict(zip(self.sim.loop.switch_names, map(float, mode), strict=True)), "how": how,
                "frozen": [self.names[i] for i in self.theta] if self.frozen else []}
