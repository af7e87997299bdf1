"""One explicit Runge-Kutta step that can say when it cannot be trusted: Dormand-Prince 5(4).

The sampled loop's fast path (``apfc.sampling``) integrates the plant over a sample
interval with ``substeps`` steps of this pair, as one SX expression, instead of a CVODES
call from Python. Each step reports

- its local error estimate, the difference of the 5th- and 4th-order solutions, in
  CVODES' own scale: max over states of |err_i| / (rtol |x_i| + atol), so 1 is CVODES'
  acceptance threshold at the same tolerances (the step keeps the 5th-order solution,
  whose error is smaller still);
- whether a ``check(t, X)`` was ever nonzero at any of its seven stage points (the
  simulator's freezing test: a guard on the other side of its switch, or a law singular),
  or its result is not finite.

A sample whose estimate exceeds 1 (a stiff sensor mode, too few substeps) or whose check
fired (a contact or release inside the interval, a singularity) is not used: the caller
integrates that sample with CVODES, which locates the event as ever. The fast path never
decides an event; it only proves there is none.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["steps"]

C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
A = ((),
     (1 / 5,),
     (3 / 40, 9 / 40),
     (44 / 45, -56 / 15, 32 / 9),
     (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
     (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
     (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84))
B5 = A[6] + (0.0,)  # first same as last: the 5th-order solution is the 7th stage's point
B4 = (5179 / 57600, 0.0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100, 1 / 40)
E = tuple(b5 - b4 for b5, b4 in zip(B5, B4, strict=True))


def _finite(x):
    """1 where every entry of x is finite (NaN and inf fail |x| <= max double)."""
    return ca.mmin(ca.fabs(x) <= 1.7976931348623157e308)


def steps(f, check, t0, t1, X, substeps: int, rtol: float, atol: float):
    """Integrate X' = f(t, X) from t0 to t1 in ``substeps`` equal Dormand-Prince steps
    (SX expressions in, SX out). Returns (X(t1), error, bad): the largest error estimate of
    the steps in CVODES' scale (above 1: not accurate enough at rtol/atol), and 1 where
    ``check`` fired at a stage point or the result is not finite."""
    h = (t1 - t0) / substeps
    x, k1 = X, f(t0, X)
    error, bad = ca.SX(0.0), check(t0, X)
    for i in range(substeps):
        t = t0 + i * h if i else t0
        k = [k1]
        for s in range(1, 7):
            y = x + h * sum((a * k[j] for j, a in enumerate(A[s]) if a), ca.SX.zeros(x.shape))
            ts = t + C[s] * h if s < 6 else (t1 if i == substeps - 1 else t0 + (i + 1) * h)
            bad = ca.fmax(bad, check(ts, y))
            k.append(f(ts, y))
        err = h * sum((e * k[j] for j, e in enumerate(E) if e), ca.SX.zeros(x.shape))
        scale = rtol * ca.fmax(ca.fabs(x), ca.fabs(y)) + atol
        error = ca.fmax(error, ca.mmax(ca.fabs(err) / scale))
        x, k1 = y, k[6]
    return x, error, ca.fmax(bad, 1 - _finite(x))
