"""Margins by bisection on the linear model, and the margin's sweep for the figure.

K_i's margin is the interval around the law's K_i (the same on every component), the
operating point found again at each K_i (a sampled law: its fixed point, the control
step with its gains as inputs): where the loop is stable there, from ``K_i_min`` to
``K_i_max`` (the adaptive law at its held estimates is unstable below 45); where it is
not, stable below ``K_i_max`` and again from ``K_i_min`` (PI: 0.408 and 933). A sampled
law's ``h_max`` is the longest sample period that keeps its map stable; with a sensor,
``b_s_min`` the smallest sensor damping (the stiffness, law and an adaptive law's held
estimates held). Each is local: the linear model at this operating point, the others
held. The sweep is the stability measure over the margin's quantity (K_i; a sampled
law: h) around it, drawn by ``apfc.analyze.figure``.
"""

from __future__ import annotations

import math

import numpy as np

from apfc import stops
from apfc.analyze.errors import AnalysisError
from apfc.analyze.held import scenario_F_d

__all__ = ["H_LIMIT", "K_I_LIMIT", "LIMITS", "K_i_sweep", "b_s_min", "continuous_K_i", "h_max", "h_sweep", "largest",
           "lower_edge", "sampled_K_i"]

K_I_LIMIT = 1e9     # K_i_max searched up to this
H_LIMIT = 1.0       # h_max searched up to this, s
LIMITS = {"K_i_max": K_I_LIMIT, "K_i_min": K_I_LIMIT, "h_max": H_LIMIT, "b_s_min": 1e12}


def largest(stable, x0: float, floor: float, limit: float, rel: float = 1e-6) -> float:
    """The largest x in (floor, limit] with ``stable(x)``, stable below it and not above:
    from x0 by factors of 4 to a bracket, then bisection on a log scale to ``rel``; inf
    where stable up to ``limit``, 0 where unstable down to ``floor``."""
    lo = hi = None
    if stable(x0):
        lo = x = x0
        while x < limit:
            x = min(4.0 * x, limit)
            if not stable(x):
                hi = x
                break
            lo = x
        if hi is None:
            return math.inf
    else:
        hi = x = x0
        while x > floor:
            x = max(x / 4.0, floor)
            if stable(x):
                lo = x
                break
            hi = x
        if lo is None:
            return 0.0
    while hi / lo > 1 + rel:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return float(lo)


def lower_edge(stable, x0: float, floor: float, limit: float, rel: float = 1e-6) -> float:
    """The other edge of a gain's margin from ``x0`` (``largest`` finds the upper one):
    where ``stable(x0)``, the smallest x in (floor, x0] with the loop stable from x to x0
    (0 where stable down to ``floor``); else the smallest x above x0 where it is stable
    again (inf where not up to ``limit``). From x0 by factors of 4 to a bracket, then
    bisection on a log scale to ``rel``."""
    if stable(x0):
        hi = x = x0
        while True:
            x /= 4.0
            if x < floor:
                return 0.0
            if not stable(x):
                lo = x
                break
            hi = x
    else:
        lo = x = x0
        while True:
            x = min(4.0 * x, limit)
            if stable(x):
                hi = x
                break
            if x >= limit:
                return math.inf
            lo = x
    while hi / lo > 1 + rel:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if stable(mid) else (mid, hi)
    return float(hi)


def _K_i_margins(gains, stable) -> tuple[float, float]:
    """(K_i_max, K_i_min) of the law's ``gains`` with ``stable(g)`` at the gains g = {K_i:
    one value on every component}: the largest K_i by bisection on a log scale (inf where
    stable up to K_I_LIMIT; 0 where unstable at every K_i tried down to 1e-6 of the
    law's), and the other edge (``lower_edge``)."""
    K0 = float(np.max(gains["K_i"]))
    n = len(gains["K_i"])

    def at(K):
        return stable({"K_i": np.full(n, K)})

    return largest(at, K0, K0 * 1e-6, K_I_LIMIT), lower_edge(at, K0, K0 * 1e-6, K_I_LIMIT)


def continuous_K_i(lin, point) -> tuple[float, float]:
    """(K_i_max, K_i_min) of the continuous linear model ``lin`` (``apfc.analyze.linear``)
    from its operating point ``point``: stable where no real part is off the axis's
    marginal ones above 0."""

    def stable(g):
        try:
            pt = lin.operating_point(None, g, guess=point)
        except AnalysisError:
            return False
        return lin.max_real(pt, g) < 0

    return _K_i_margins(lin.gains, stable)


def sampled_K_i(smp) -> tuple[float, float]:
    """(K_i_max, K_i_min) of a one-sample map (``apfc.analyze.sampled``): its spectral
    radius below 1 at its rate, the fixed point found again at each K_i."""

    def stable(g):
        try:
            X = smp.fixed(smp.cont.operating_point(None, g, guess=smp.point), g)[1]
            return smp.radius(smp.h0, g, X) < 1.0
        except (AnalysisError, RuntimeError):
            stops.check()  # never read a signal as "unstable"
            return False

    return _K_i_margins(smp.cont.gains, stable)


def h_max(smp) -> float:
    """The longest sample period keeping the map's spectral radius below 1 (bisection on
    a log scale from 1/rate); inf where stable up to 1 s, 0 below 1e-7 s."""

    def stable(h):
        try:
            return smp.radius(h) < 1.0
        except AnalysisError:  # CVODES failed over h: a period that long is not analysed
            return False

    return largest(stable, smp.h0, 1e-7, H_LIMIT)


def b_s_min(sim, stable) -> float:
    """The smallest sensor damping with ``stable(Simulator)`` (the law, gains, F_d and
    stiffness held), by bisection on a log scale from the scenario's: 0 where the loop is
    stable undamped, inf where not even at the largest damping a sensor may have."""
    from apfc.closed_loop import SENSOR_MAX, Sensor
    from apfc.simulate import Simulator

    k_s = sim.sensor.stiffness
    F_d = scenario_F_d(sim)

    def ok(b):
        try:
            return stable(Simulator(sim.model, sim.controller, F_d=F_d, sensor=Sensor(k_s, b), tunable=True))
        except AnalysisError:
            return False

    if ok(0.0):
        return 0.0
    inv = largest(lambda u: ok(1.0 / u), 1.0 / max(sim.sensor.damping, 1.0), 1.0 / SENSOR_MAX, 1e9, rel=1e-4)
    return 0.0 if math.isinf(inv) else math.inf if inv == 0.0 else 1.0 / inv


def _sweep(xs, measure) -> tuple[list, list]:
    """(values, metric): ``measure(x)`` at each x of ``xs`` where it has one (an
    AnalysisError there leaves x out)."""
    values, metric = [], []
    for x in xs:
        try:
            metric.append(measure(x))
            values.append(float(x))
        except AnalysisError:
            continue
    return values, metric


def K_i_sweep(lin, point, margins: dict) -> dict:
    """The largest real part off the axis over K_i, 41 values from 1/100 to 100 times the
    law's (widened to a tenth and ten times each finite edge of ``margins``)."""
    K0, n = float(np.max(lin.gains["K_i"])), len(lin.gains["K_i"])
    lo, hi = K0 / 100.0, K0 * 100.0
    edges = [(k, margins[k]) for k in ("K_i_min", "K_i_max") if k in margins and 0 < margins[k] < math.inf]
    for _, v in edges:
        lo, hi = min(lo, v / 10.0), max(hi, v * 10.0)

    def measure(K):
        g = {"K_i": np.full(n, K)}
        return lin.max_real(lin.operating_point(None, g, guess=point), g)

    values, metric = _sweep(np.geomspace(lo, hi, 41), measure)
    return {"name": "K_i", "unit": "1/s", "values": values, "metric": metric, "at": K0,
            "metric_name": "largest real part off the axis [1/s]", "bound": 0.0, "margin": margins.get("K_i_max"),
            "edges": edges}


def h_sweep(smp, margins: dict) -> dict:
    """The map's spectral radius off the unit circle over h, 41 values from a tenth to ten
    times the law's period (widened to a tenth and three times a finite h_max), up to 1 s."""
    lo, hi = smp.h0 / 10.0, smp.h0 * 10.0
    if math.isfinite(margins.get("h_max", math.inf)) and margins.get("h_max", 0) > 0:
        lo, hi = min(lo, margins["h_max"] / 10.0), max(hi, margins["h_max"] * 3.0)
    values, metric = _sweep(np.geomspace(lo, min(hi, H_LIMIT), 41), lambda h: smp.radius(float(h)))
    return {"name": "h", "unit": "s", "values": values, "metric": metric, "at": smp.h0,
            "metric_name": "spectral radius off the unit circle", "bound": 1.0, "margin": margins.get("h_max"),
            "edges": [("h_max", margins["h_max"])] if 0 < margins.get("h_max", 0) < math.inf else []}
