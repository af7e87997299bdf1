"""The continuous linearisation: the closed loop's Jacobian at the operating point.

CasADi's exact Jacobian of the right-hand side in the point's contact mode, over the
states the analysis keeps (an estimate frozen at theta0 is a constant of the model, not
a state), its eigenvalues, the slowest and the least damped mode and a verdict: stable
(every real part below -tol), unstable (one above tol) or marginal (eigenvalues on the
imaginary axis, tol = ``ZERO`` of the largest |eigenvalue|; their directions are named:
the adaptive law's parameter directions).
"""

from __future__ import annotations

import numpy as np

from apfc.analyze.errors import AnalysisError
from apfc.analyze.point import RestPoint

__all__ = ["Linear", "directions", "on_axis"]

ZERO = 1e-10        # |eigenvalue| below ZERO x max|eigenvalue|: zero (round-off of the largest)
AXIS = 1e-9         # |Re| below AXIS x |eigenvalue|: on the imaginary axis
MAX_EIGENVALUE = 1e13  # 1/s: beyond, round-off of the largest swamps the mechanism's modes


def directions(A, tol, names) -> list[dict]:
    """The null space of A (singular values below tol of the largest) as directions over
    ``names``, each scaled to a largest entry of 1, entries below 1e-6 of it left out."""
    _, sv, vt = np.linalg.svd(A)
    out = []
    for v in vt[sv <= tol * max(1.0, sv[0])]:
        big = np.max(np.abs(v))
        out.append({names[i]: float(v[i] / big) for i in np.flatnonzero(np.abs(v) > 1e-6 * big)})
    return out


def on_axis(lam) -> np.ndarray:
    """Which eigenvalues are on the imaginary axis: zero to the round-off of the largest,
    or with a real part tiny against their own size (a stiff mode of 1e9 1/s must not put
    the mechanism's -1 +- 14j there)."""
    big = max(1.0, float(np.max(np.abs(lam)))) if len(lam) else 1.0
    return (np.abs(lam) <= ZERO * big) | (np.abs(lam.real) <= AXIS * np.abs(lam))


class Linear(RestPoint):
    """The continuous closed loop linearised at a rest point: its matrix and spectrum."""

    def matrix(self, point, gains=None):
        mode, X = point
        J = self.evaluate(X, self.P(mode, gains))[1]
        if not np.all(np.isfinite(J)):
            raise AnalysisError("the linear model is not finite at the operating point (a gain or estimate too "
                                "large for double precision?)")
        return J[np.ix_(self.kept, self.kept)]

    def max_real(self, point, gains=None):
        """The largest real part off the imaginary axis's marginal ones (the adaptive law's
        equilibrium directions stay at 0 whatever K_i)."""
        lam = np.linalg.eigvals(self.matrix(point, gains))
        off = lam[~on_axis(lam)]
        return float(np.max(off.real)) if len(off) else 0.0

    def spectrum(self, point) -> dict:
        A = self.matrix(point)
        lam, vec = np.linalg.eig(A)
        if np.max(np.abs(lam)) > MAX_EIGENVALUE:
            raise AnalysisError(f"the linear model has an eigenvalue of {np.max(np.abs(lam)):.3g} 1/s: beside it "
                                "double precision cannot resolve the mechanism's modes (a gain too large?)")
        order = np.lexsort((lam.imag, lam.real))
        lam, vec = lam[order], vec[:, order]
        marginal = on_axis(lam)
        tol = ZERO * max(1.0, float(np.max(np.abs(lam))))
        verdict = "unstable" if np.any(lam.real > tol) else "marginal" if np.any(marginal) else "stable"
        out = {"mode": dict(zip(self.sim.loop.switch_names, map(float, point[0]), strict=True)),
               "eigenvalues": [[float(v.real), float(v.imag)] for v in lam], "stable": verdict == "stable",
               "verdict": verdict, "max_real": float(np.max(lam.real))}
        rest = lam[~marginal]
        out["max_real_off_axis"] = float(np.max(rest.real)) if len(rest) else 0.0
        if len(rest) and np.all(rest.real < 0):
            s = rest[np.argmax(rest.real)]
            out["slowest"] = {"eigenvalue": [float(s.real), float(s.imag)], "time_constant": float(-1.0 / s.real)}
        osc = rest[np.abs(rest.imag) > tol]
        if len(osc):
            zeta = -osc.real / np.abs(osc)
            s = osc[np.argmin(zeta)]
            out["least_damped"] = {"eigenvalue": [float(s.real), float(s.imag)], "damping_ratio": float(np.min(zeta))}
        out["marginal"] = [bool(v) for v in marginal]
        if np.any(marginal):  # the null space of A: the directions that neither grow nor decay
            out["marginal_directions"] = directions(A, tol, self.kept_names)
        return out
