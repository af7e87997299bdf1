"""Stability before simulation: the closed loop linearised at the steady contact it would settle at.

``analyze(...)`` builds the closed loop as ``apfc simulate`` would (a ``Simulator``, whose
law, default gains, F_d and sensor it shares) and

1. **finds the operating point**: the robot and the mass at rest (q' = 0, the sensed
   mass's x_m' = 0) with the force at F_d, in a contact mode whose guards agree with it.
   The unknowns are the positions (q, and x_m with a sensor) and int F~; the equations
   are q'' = 0, x_m'' = 0 and F = F_d (int F~' = 0): Newton's method on CasADi's exact
   Jacobian from starts spread over the joint range, in every contact mode, the
   solution nearest the run's start q0 kept. The adaptive law's estimates are not
   unknowns: they stop wherever the torque is right, which depends on the way there, so
   they are held where the continuous run of the scenario ends (its duration from q0,
   as ``apfc simulate`` runs it: ``apfc.analysis_checks``; a run that does not reach
   its end is said, not analysed) and come out as marginal directions; with ``theta0``
   they are frozen at that estimate instead (the loop of the other states at a point the
   adaptation passes through; the estimates are then constants of the linear model).
2. **linearises** the continuous closed loop there (CasADi's exact Jacobian of the
   right-hand side in that mode) and reports the eigenvalues, the slowest and the least
   damped mode and a verdict: stable (every real part below -tol), unstable (one above
   tol) or marginal (eigenvalues on the imaginary axis, tol = 1e-8 of the largest
   |eigenvalue|; their directions are named: the adaptive law's parameter directions).
   A sampled law: the one-sample map exactly as ``apfc simulate --rate`` runs it (the
   control step at the sample, then the plant over h with the torque held: the flow's
   sensitivity from CVODES), its eigenvalues, spectral radius and verdict against the
   unit circle; its noise is left out.
3. **margins** by bisection on the linear model: the largest K_i (the operating point
   found again at each K_i; sampled: the control step with its gains as inputs) and,
   sampled, the longest sample period h that keeps it stable, the others held.

With a sensor, also the smallest sensor damping b_s_min (the stiffness, law and an
adaptive law's held estimates held). ``Analysis.statespace()``: the linear model for
python-control (a sampled law's: the one-sample map's, discrete); an estimate frozen
outside the law's bounds is projected onto them. ``apfc.plot.analysis_figure``: the
eigenvalues and the margin's sweep (``sweep=True``).
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from apfc.analysis_checks import (FLOOR_FACTOR, HELD_SECONDS, AnalysisError, continuous_simulator, failed_text,
                                  held_run, lower_edge, map_verdict, margin_lines, newton, resolved)
from apfc import stops
from apfc.controllers.base import Signals

__all__ = ["Analysis", "AnalysisError", "analyze", "analyze_simulator"]

ZERO = 1e-10        # |eigenvalue| below ZERO x max|eigenvalue|: zero (round-off of the largest)
AXIS = 1e-9         # |Re| below AXIS x |eigenvalue|: on the imaginary axis
CIRCLE = 1e-11      # ||mu| - 1| below this: on the unit circle (a sampled map)
MAX_EIGENVALUE = 1e13  # 1/s: beyond, round-off of the largest swamps the mechanism's modes
K_I_LIMIT = 1e9     # K_i_max searched up to this
H_LIMIT = 1.0       # h_max searched up to this, s
LIMITS = {"K_i_max": K_I_LIMIT, "K_i_min": K_I_LIMIT, "h_max": H_LIMIT, "b_s_min": 1e12}


@dataclass
class Analysis:
    """What ``analyze`` found: ``operating_point`` (states, F, tau, mode), ``modes`` (one
    entry per contact mode the point lies in: eigenvalues, verdict, slowest and least
    damped mode, marginal directions) and ``margins``; ``A`` the linear model's matrix over
    ``states``."""

    model: str
    controller: str
    operating_point: dict
    modes: list
    margins: dict
    A: np.ndarray = field(repr=False)
    states: list = field(default_factory=list)
    io: tuple = field(default=(), repr=False)  # (B, C, D, input names, output names, dt: 0 continuous)
    sweep: dict | None = field(default=None, repr=False)  # the margin's sweep, for the figure (``sweep=True``)
    at: dict = field(default_factory=dict, repr=False)  # the law's K_i, stable there, h: what the margins are from

    def to_json(self) -> dict:
        """The JSON document: a margin no value up to the search's limit reaches is null."""
        margins = {k: (v if math.isfinite(v) else None) for k, v in self.margins.items()}
        return {"model": self.model, "controller": self.controller, "operating_point": self.operating_point,
                "modes": self.modes, "margins": margins, "margin_limit": {k: LIMITS[k] for k in margins}}

    def write_json(self, path) -> None:
        from apfc.files import atomic

        with atomic(path) as fh:
            json.dump(self.to_json(), fh, indent=1, allow_nan=False, default=_finite)

    def table(self) -> str:
        """The readable report ``apfc analyze`` prints."""
        op = self.operating_point
        lines = [f"{self.model}, {self.controller}",
                 f"operating point ({op['how']}):",
                 "  " + ", ".join(f"{k} = {v:.6g}" for k, v in op["state"].items()),
                 "  " + ", ".join(f"{k} = {v:.6g}" for k, v in {**op["F"], **op["tau"]}.items())
                 + f"; mode {', '.join(f'{k} = {v:g}' for k, v in op['mode'].items()) or '(no switches)'}"]
        for m in self.modes:
            if "spectral_radius" in m:
                off = (f"; {m['radius_off_circle']:.9g} off the marginal ones" if m["verdict"] == "marginal" else "")
                lines.append(f"the one-sample map (h = {m['sample_time']:.6g} s) in that mode: {m['verdict']} "
                             f"(spectral radius {m['spectral_radius']:.9g}{off})")
            else:
                off = (f"; {m['max_real_off_axis']:.6g} off the axis" if m["verdict"] == "marginal" else "")
                lines.append(f"linearised in that mode: {m['verdict']} (max Re = {m['max_real']:.6g} 1/s{off})")
            for re_, im in m["eigenvalues"]:
                mag = f"   |{abs(complex(re_, im)):.9g}|" if "spectral_radius" in m else ""
                lines.append(f"  {re_:14.6g} {'+' if im >= 0 else '-'} {abs(im):.6g}j{mag}")
            if m.get("slowest"):
                s = m["slowest"]
                lines.append(f"  slowest: {s['eigenvalue'][0]:.6g} (time constant {s['time_constant']:.6g} s)")
            if m.get("least_damped"):
                s = m["least_damped"]
                lines.append(f"  least damped: {s['eigenvalue'][0]:.6g} +- {abs(s['eigenvalue'][1]):.6g}j "
                             f"(damping ratio {s['damping_ratio']:.3g})")
            for d in m.get("marginal_directions", []):
                lines.append("  marginal direction: " + ", ".join(f"{k} {v:+.3g}" for k, v in d.items()))
        lines += margin_lines(self.margins, LIMITS, self.at)
        return "\n".join(lines)

    def statespace(self):
        """The linear model as a ``control.StateSpace`` (python-control, the ``analysis``
        extra): states as ``states``, inputs a disturbance torque at the joints (``d_tau``)
        and the desired force (``F_d``), outputs the force (``F``) and the joint
        coordinates (``q``). Continuous; a sampled law's is discrete with dt = 1/rate (the
        one-sample map, d_tau held over the sample, F and q at the sample before its control
        step). Its poles are ``eigenvalues()``."""
        try:
            import control
        except ImportError:
            raise ImportError("statespace needs python-control: pip install 'apfc[analysis]'") from None
        B, C, D, inputs, outputs, dt = self.io
        return control.ss(self.A, B, C, D, dt, inputs=inputs, outputs=outputs, states=list(self.states),
                          name=f"{self.model}_{self.controller.split(' ')[0]}")

    def eigenvalues(self) -> np.ndarray:
        """The first mode's eigenvalues as complex numbers."""
        return np.array([complex(a, b) for a, b in self.modes[0]["eigenvalues"]])


def _finite(value):
    raise TypeError(f"not JSON: {value!r}")


def analyze(model="single_link", controller="adaptive", *, params: dict | None = None, F_d=None,
            sensor=None, theta0: dict | None = None, margins: bool = True, q0=None, qdot0=None,
            duration: float = 40.0, sweep: bool = False, max_seconds: float | None = None) -> Analysis:
    """The closed loop of ``controller`` on ``model`` (as ``apfc.Simulator`` builds it:
    ``params``, ``F_d``, ``sensor`` likewise) linearised at its steady contact (see the
    module's text). ``theta0``: an adaptive law's estimate to freeze ({group: value};
    groups not given at theta*; default the law's own theta0, if it has one). ``q0``: the
    start the operating point is nearest to (default the model's); ``duration`` that of
    the continuous run whose end gives an adaptive law's estimates, ``max_seconds`` its
    wall-time budget (default ``apfc.analysis_checks.HELD_SECONDS``). Raises
    AnalysisError (one line) where there is none, ``HeldRunError`` where that run does
    not reach its end."""
    from apfc.simulate import Simulator

    sim = Simulator(model, controller, F_d=F_d, sensor=sensor, tunable=True, max_seconds=max_seconds)
    return analyze_simulator(sim, params=params, theta0=theta0, margins=margins, q0=q0, qdot0=qdot0,
                             duration=duration, sweep=sweep)


def analyze_simulator(sim, *, params: dict | None = None, theta0: dict | None = None, margins: bool = True,
                      q0=None, duration: float = 40.0, qdot0=None, sweep: bool = False, held=None,
                      held_seconds: float | None = HELD_SECONDS) -> Analysis:
    """``analyze`` of a Simulator built with ``tunable=True`` (``apfc analyze`` builds it
    from the scenario flags). ``sweep``: also the stability measure over the margin's
    quantity (K_i; a sampled law: h) around it, for ``apfc.plot.analysis_figure``.
    ``held``: the Simulator of an adaptive law's held run (or a function giving it;
    default ``apfc.analysis_checks.continuous_simulator(sim)``: ``sim`` itself where
    continuous), its budget its ``max_seconds``, else ``held_seconds`` (None: none)."""
    from apfc.controllers import PI, Adaptive, NonAdaptive, Sampled

    law = sim.controller
    inner = law.inner if isinstance(law, Sampled) else law
    if not isinstance(inner, (PI, NonAdaptive, Adaptive)):
        raise AnalysisError(f"controller {law.name!r}: the analysis knows the built-in laws' states only "
                            "(pi, nonadaptive, adaptive); a law of your own is simulated, not analysed, yet")
    if sim.desired.tracks:
        raise AnalysisError(f"F_d = {sim.F_d}: a steady contact needs a constant desired force")
    if not np.any(np.atleast_1d(np.array(sim.F_d, dtype=float))):
        raise AnalysisError("F_d = 0: there is no contact force to hold (a steady contact needs F_d != 0)")
    if theta0 and not isinstance(inner, Adaptive):
        raise AnalysisError("theta0: only the adaptive law has estimates")
    if theta0 is None and isinstance(inner, Adaptive) and inner.theta0:
        theta0 = inner.theta0
    start = np.array(sim.model.start.get("q0", 0.0) if q0 is None else q0, dtype=float).reshape(-1)
    start = np.repeat(start, sim.model.n) if start.size == 1 else start
    for i, (value, rng) in enumerate(zip(start, sim.model.q_ranges or [None] * sim.model.n)):
        if not np.isfinite(value) or (rng is not None and not rng[0] <= value <= rng[1]):
            raise AnalysisError(f"q0 = {value:g} is outside the operating range of {sim.model.name}"
                                + (f" [{rng[0]:g}, {rng[1]:g}]" if rng else ""))
    if isinstance(inner, Adaptive) and not theta0:  # the held run: the scenario's continuous run
        held = held() if callable(held) else held if held is not None else continuous_simulator(sim)
    hold = held_run(held, inner, params, theta0, start, duration, qdot0, held_seconds)
    if isinstance(law, Sampled):
        return _sampled(sim, params, theta0, start, margins, hold, sweep)
    lin = _Linear(sim, params, theta0, hold)
    point = lin.operating_point(start)
    modes = [lin.spectrum(point)]
    out = {}
    if margins and "K_i" in sim.gains:
        out["K_i_max"], out["K_i_min"] = lin.K_i_margins(point)
    if margins and sim.sensor is not None:
        hold = lin.hold

        def stable(other):
            o = _Linear(other, params, theta0, hold)
            return o.max_real(o.operating_point(start)) < 0

        out["b_s_min"] = _b_s_min(sim, stable)
    A, B, C, D = lin.io(point)
    m = sim.model
    names = _io_names(m)
    swept = None
    if sweep and "K_i" in sim.gains:
        K0, n = float(np.max(sim.gains["K_i"])), len(sim.gains["K_i"])
        lo, hi = K0 / 100.0, K0 * 100.0
        edges = [(k, out[k]) for k in ("K_i_min", "K_i_max") if k in out and 0 < out[k] < math.inf]
        for _, v in edges:
            lo, hi = min(lo, v / 10.0), max(hi, v * 10.0)
        values, metric = [], []
        for K in np.geomspace(lo, hi, 41):
            g = {"K_i": np.full(n, K)}
            try:
                metric.append(lin.max_real(lin.operating_point(None, g, guess=point), g))
                values.append(float(K))
            except AnalysisError:
                continue
        swept = {"name": "K_i", "unit": "1/s", "values": values, "metric": metric, "at": K0,
                 "metric_name": "largest real part off the axis [1/s]", "bound": 0.0, "margin": out.get("K_i_max"),
                 "edges": edges}
    at = {"K_i": float(np.max(sim.gains["K_i"])), "stable": modes[0]["max_real_off_axis"] < 0} if "K_i" in sim.gains \
        else {}
    return Analysis(m.name, law.describe(), lin.describe(point), modes, out, A, lin.kept_names,
                    (B, C, D, *names, 0), swept, at)


def _io_names(m) -> tuple[list, list]:
    """The linear model's input names (d_tau, F_d) and output names (F, q)."""
    return ([f"d_{c}" for c in m.component_names("tau")] + m.component_names("F_d"),
            m.component_names("F") + list(m.coordinates))


def _gain_vector(names, gains) -> np.ndarray:
    """The tunable gains ``names`` of ``gains`` as P holds them, one after the other."""
    return np.concatenate([gains[k] for k in names]) if names else np.zeros(0)


def _directions(A, tol, names) -> list[dict]:
    """The null space of A (singular values below tol of the largest) as directions over
    ``names``, each scaled to a largest entry of 1, entries below 1e-6 of it left out."""
    _, sv, vt = np.linalg.svd(A)
    out = []
    for v in vt[sv <= tol * max(1.0, sv[0])]:
        big = np.max(np.abs(v))
        out.append({names[i]: float(v[i] / big) for i in np.flatnonzero(np.abs(v) > 1e-6 * big)})
    return out


def _on_axis(lam) -> np.ndarray:
    """Which eigenvalues are on the imaginary axis: zero to the round-off of the largest,
    or with a real part tiny against their own size (a stiff mode of 1e9 1/s must not put
    the mechanism's -1 +- 14j there)."""
    big = max(1.0, float(np.max(np.abs(lam)))) if len(lam) else 1.0
    return (np.abs(lam) <= ZERO * big) | (np.abs(lam.real) <= AXIS * np.abs(lam))


def _largest(stable, x0: float, floor: float, limit: float, rel: float = 1e-6) -> float:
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
            x /= 4.0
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


def _b_s_min(sim, stable) -> float:
    """The smallest sensor damping with ``stable(Simulator)`` (the law, gains, F_d and
    stiffness held), by bisection on a log scale from the scenario's: 0 where the loop is
    stable undamped, inf where not even at the largest damping a sensor may have."""
    from apfc.closed_loop import SENSOR_MAX, Sensor
    from apfc.simulate import Simulator

    k_s = sim.sensor.stiffness
    F_d = list(sim.F_d) if isinstance(sim.F_d, tuple) else sim.F_d

    def ok(b):
        try:
            return stable(Simulator(sim.model, sim.controller, F_d=F_d, sensor=Sensor(k_s, b), tunable=True))
        except AnalysisError:
            return False

    if ok(0.0):
        return 0.0
    inv = _largest(lambda u: ok(1.0 / u), 1.0 / max(sim.sensor.damping, 1.0), 1.0 / SENSOR_MAX, 1e9, rel=1e-4)
    return 0.0 if math.isinf(inv) else math.inf if inv == 0.0 else 1.0 / inv


def _sampled(sim, params, theta0, start, margins, hold, sweep=False) -> Analysis:
    """``analyze_simulator`` of a sampled law: the one-sample map (``_Sampled``)."""
    law = sim.controller
    smp = _Sampled(sim, params, theta0, start, hold)
    tau = smp.X[smp.np:smp.np + sim.model.n]
    if law.tau_max is not None and np.any(np.abs(tau) > law.tau_max):
        raise AnalysisError(f"tau_max = {law.tau_max:g}: the steady contact needs |tau| = {np.max(np.abs(tau)):.6g}, "
                            "past the saturation: no steady contact")
    point = smp.cont.describe((smp.mode, np.delete(smp.X, range(smp.np, smp.np + sim.model.n))))
    point["state"] = dict(zip(sim.loop.state_names, map(float, smp.X)))
    point["how"] += (f"; sampled at {law.rate:g} Hz: the one-sample map (the control step, then the plant over "
                     "h = 1/rate with the torque held) at that point, its noise left out")
    mode = smp.spectrum()
    out = {"h_max": smp.h_max()} if margins else {}
    if margins and "K_i" in smp.cont.gains:
        out["K_i_max"], out["K_i_min"] = smp.K_i_margins()
    if margins and sim.sensor is not None:
        out["b_s_min"] = _b_s_min(sim, lambda other: _Sampled(other, params, theta0, start, hold).radius(smp.h0) < 1)
    swept = None
    if sweep:
        lo, hi = smp.h0 / 10.0, smp.h0 * 10.0
        if math.isfinite(out.get("h_max", math.inf)) and out.get("h_max", 0) > 0:
            lo, hi = min(lo, out["h_max"] / 10.0), max(hi, out["h_max"] * 3.0)
        values, metric = [], []
        for h in np.geomspace(lo, min(hi, H_LIMIT), 41):
            try:
                metric.append(smp.radius(float(h)))
                values.append(float(h))
            except AnalysisError:
                continue
        swept = {"name": "h", "unit": "s", "values": values, "metric": metric, "at": smp.h0,
                 "metric_name": "spectral radius off the unit circle", "bound": 1.0, "margin": out.get("h_max"),
                 "edges": [("h_max", out["h_max"])] if 0 < out.get("h_max", 0) < math.inf else []}
    A, B, C, D = smp.io()
    m = sim.model
    names = _io_names(m)
    at = {"h": smp.h0, "stable": mode["radius_off_circle"] < 1.0}
    if "K_i" in smp.cont.gains:
        at["K_i"] = float(np.max(smp.cont.gains["K_i"]))
    return Analysis(m.name, law.describe(), point, [mode], out, A, smp.kept_names, (B, C, D, *names, smp.h0),
                    sweep=swept, at=at)


class _Linear:
    """The closed loop's equations at rest and its Jacobian, as numeric functions."""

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
        # the linear model's inputs (d_tau, F_d: the last n of P, and F_d after the switches)
        # and outputs (F, q)
        k = len(self.sim.loop.switch_names)
        i_Fd = len(self.sim.model.parameters) + k
        self._io = ca.Function("io", [lp.X, lp.P], [
            ca.jacobian(lp.rhs, lp.P[lp.P.numel() - n:]), ca.jacobian(lp.rhs, lp.P[i_Fd:i_Fd + n]),
            ca.jacobian(out["F"], lp.X), ca.jacobian(out["F"], lp.P[lp.P.numel() - n:]),
            ca.jacobian(out["F"], lp.P[i_Fd:i_Fd + n])])
        self.gain_names = list(lp.gains)
        self.gains = {k: v.copy() for k, v in sim.gains.items()}
        self.floor = self.closest = self.point_floor = None  # Newton's last round-off floor, its closest miss

    # -- numbers ---------------------------------------------------------------------
    def P(self, mode, gains=None):
        g = {**self.gains, **(gains or {})}
        G = _gain_vector(self.gain_names, g)
        return np.concatenate([self.p, mode, self.F_d, G, np.zeros(self.n)])

    def io(self, point):
        """(A, B, C, D) of the linear model over the kept states: inputs d_tau then F_d,
        outputs F then q."""
        mode, X = point
        A = self.matrix(point)
        B_tau, B_Fd, C_F, D_tau, D_Fd = (np.array(v) for v in self._io(X, self.P(mode)))
        n, kept = self.n, self.kept
        C_q = np.eye(len(X))[:n]
        B = np.hstack([B_tau, B_Fd])[kept]
        C = np.vstack([C_F, C_q])[:, kept]
        D = np.vstack([np.hstack([D_tau, D_Fd]), np.zeros((n, 2 * n))])
        return A, B, C, D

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
        """Newton on the rest equations from u (``apfc.analysis_checks.newton``): the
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
            rng = [(r if r is not None else (-math.pi, math.pi)) for r in (m.q_ranges or [None] * n)]
            grid = [np.linspace(lo, hi, 13) for lo, hi in rng] if n == 1 else [q_start + d for d in
                                                                               np.linspace(-0.5, 0.5, 5)]
            starts = []
            ends = [self.hold[2]] if self.hold is not None else []  # where the run ended, first
            for q in [*ends, *(grid[0] if n == 1 else grid)]:
                u = np.zeros(len(self.unknown))
                u[:n] = q
                if self.sim.loop.sensor is not None:
                    u[n:2 * n] = np.array(m.joint_space(np.atleast_1d(q), np.zeros(n), self.p,
                                                        np.ones(len(m.switches)))[0]).ravel()
                starts.append(u)
            modes = [np.array(c, dtype=float) for c in itertools.product((0.0, 1.0), repeat=k)]
        for mode in modes:
            for u0 in starts:
                u = self.newton(u0, mode, gains)
                if u is None:
                    continue
                floor = self.floor
                X = self.state(u, mode)
                rhs, _, F, _, g = self.evaluate(X, self.P(mode, gains))
                # F to 1e-6 (a stiff sensor's force is x_m's round-off times k_s) or to the
                # round-off Newton stalled at (F_d - F is the last n equations), in contact
                contact = mode[:len(m.switches)]
                atol = 1e-9 if floor is None else max(1e-9, FLOOR_FACTOR * float(np.max(floor[-n:])))
                if (not np.allclose(F, self.F_d, rtol=1e-6, atol=atol) or not np.all((g > 0) == (mode > 0.5))
                        or (len(contact) and not np.any(contact > 0.5))
                        or m.q_ranges and not all(r is None or r[0] <= v <= r[1] for r, v in zip(m.q_ranges, X[:n]))):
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
        off = lam[~_on_axis(lam)]
        return float(np.max(off.real)) if len(off) else 0.0

    def spectrum(self, point) -> dict:
        A = self.matrix(point)
        lam, vec = np.linalg.eig(A)
        if np.max(np.abs(lam)) > MAX_EIGENVALUE:
            raise AnalysisError(f"the linear model has an eigenvalue of {np.max(np.abs(lam)):.3g} 1/s: beside it "
                                "double precision cannot resolve the mechanism's modes (a gain too large?)")
        order = np.lexsort((lam.imag, lam.real))
        lam, vec = lam[order], vec[:, order]
        marginal = _on_axis(lam)
        tol = ZERO * max(1.0, float(np.max(np.abs(lam))))
        verdict = "unstable" if np.any(lam.real > tol) else "marginal" if np.any(marginal) else "stable"
        out = {"mode": dict(zip(self.sim.loop.switch_names, map(float, point[0]))),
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
            out["marginal_directions"] = _directions(A, tol, self.kept_names)
        return out

    def K_i_margins(self, point) -> tuple[float, float]:
        """(K_i_max, K_i_min): the largest K_i (the same on every component) with the linear
        model stable, by bisection on a log scale (inf where stable up to K_I_LIMIT; 0 where
        unstable at every K_i tried down to 1e-6 of the law's), and the other edge
        (``apfc.analysis_checks.lower_edge``)."""
        K0 = float(np.max(self.gains["K_i"]))
        n = len(self.gains["K_i"])

        def stable(K):
            g = {"K_i": np.full(n, K)}
            try:
                pt = self.operating_point(None, g, guess=point)
            except AnalysisError:
                return False
            return self.max_real(pt, g) < 0

        return _largest(stable, K0, K0 * 1e-6, K_I_LIMIT), lower_edge(stable, K0, K0 * 1e-6, K_I_LIMIT)

    def describe(self, point) -> dict:
        mode, X = point
        P = self.P(mode)
        _, _, F, tau, _ = self.evaluate(X, P)
        m = self.sim.model
        how = "at rest with F = F_d by Newton's method on the exact Jacobian, nearest the start q0"
        if self.point_floor is not None:
            how += (f" (its steps stalled at the rest equations' round-off: residual within {FLOOR_FACTOR:g}x its floor, "
                    f"F = F_d to {FLOOR_FACTOR * float(np.max(self.point_floor[-self.n:])):.2g} N)")
        if self.theta:
            how += "; estimates " + ("frozen at theta0 (the other groups at theta*)" if self.frozen
                                     else self.hold[1] if self.hold else "at theta* of the mode")
            if self.projected:
                how += (f"; theta0 of {', '.join(self.projected)} projected onto the law's bounds "
                        "(the bounded law never holds an estimate outside them)")
        return {"state": {self.names[i]: float(X[i]) for i in range(len(X))},
                "F": dict(zip(m.component_names("F"), map(float, F))),
                "tau": dict(zip(m.component_names("tau"), map(float, tau))),
                "mode": dict(zip(self.sim.loop.switch_names, map(float, mode))), "how": how,
                "frozen": [self.names[i] for i in self.theta] if self.frozen else []}


class _Sampled:
    """The one-sample map of a sampled law, as ``apfc simulate --rate`` runs it: at a
    sample the law measures (q, q', F with the torque still held), its control step gives
    the torque to hold and its next state, then the plant moves over h with that torque.
    Linearised at the fixed point the continuous analysis of the inner law finds (the
    plant at rest, the held torque the one that keeps it there): the map's Jacobian is
    the flow's sensitivity over h (CVODES' forward sensitivities) times the sample's."""

    def __init__(self, sim, params, theta0, start, hold=None):
        from apfc.simulate import Simulator

        from apfc.closed_loop import build

        m, n, law = sim.model, sim.model.n, sim.controller
        # the Simulator's sampled loop with a disturbance torque d_tau last in P, added to
        # the held torque (the discrete model's first input; zero otherwise)
        self.sim = sim
        self.loop = lp = build(m, law, None, sim.sensor, sim.stop_outside_range, torque_input=True)
        inner = Simulator(m, law.inner, F_d=sim.F_d if not isinstance(sim.F_d, tuple) else list(sim.F_d),
                          sensor=sim.sensor, stop_outside_range=sim.stop_outside_range, tunable=True)
        self.cont = _Linear(inner, params, theta0, hold)
        self.np = sim._np  # plant states, then the held torque, then the law's
        self.point = self.cont.operating_point(start)
        self.mode, self.X = self.fixed(self.point)
        self.p, self.F_d, self.h0 = self.cont.p, self.cont.F_d, 1.0 / law.rate
        if self.h0 < 1e-9:
            raise AnalysisError(f"--rate {law.rate:g}: above 1e9 Hz the one-sample map is round-off "
                                "(analyse the continuous law)")
        self.n = n
        self.P = np.concatenate([self.p, self.mode, self.F_d, np.zeros(n)])
        X, P, h = lp.X, lp.P, ca.SX.sym("h")
        s = ca.SX.sym("s")
        ode = h * ca.substitute(lp.rhs, lp.t, s * h)
        flow = ca.integrator("flow", "cvodes", {"x": X, "p": ca.vertcat(P, h), "t": s, "ode": ode}, 0.0, 1.0,
                             {"abstol": 1e-14, "reltol": 1e-12, "show_eval_warnings": False,
                              "disable_internal_warnings": True})
        x0, pp = ca.MX.sym("x0", lp.nx), ca.MX.sym("p", P.numel() + 1)
        xf = flow(x0=x0, p=pp)["xf"]
        self._flow = ca.Function("flow_jac", [x0, pp], [xf, ca.jacobian(xf, x0)])
        out = lp.expressions()
        q, qdot, xc = X[:n], X[n:2 * n], X[self.np + n:]
        # the control step as the sampler's (apfc.step.control_step at the run's
        # parameters), with the law's tunable gains as inputs
        gains = {k: ca.SX.sym(k, len(v)) for k, v in self.cont.gains.items()}
        sig = Signals(t=ca.SX(0), q=q, qdot=qdot, F=out["F"], F_d=out["F_d"], xc=xc, p=ca.DM(m.params(params)),
                      s=lp.S[:len(m.switches)], gains=gains)
        tau_new, xc_dot = law.inner.law(m, sig)
        xc_next = law.inner.advance(m, xc, xc_dot, h)
        Xs = ca.vertcat(X[:self.np], tau_new, xc_next)
        G = ca.vertcat(*[gains[k] for k in self.cont.gain_names])
        self._update = ca.Function("update", [X, P, h, G], [Xs, ca.jacobian(Xs, X)])
        # the discrete model: X+ = map(X, d_tau, F_d) over one sample (d_tau held over it, in
        # the force measured at its start too), outputs F and q at the sample
        i_Fd, nP = len(m.parameters) + len(lp.switch_names), P.numel()
        Fd, dt = ca.MX.sym("F_d", n), ca.MX.sym("d_tau", n)
        rest = ca.MX.sym("rest", nP - 2 * n)  # P less F_d and d_tau
        Pm = ca.vertcat(rest[:i_Fd], Fd, rest[i_Fd:], dt)
        Gm, hm = ca.MX.sym("G", G.numel()), ca.MX.sym("h")
        xn = flow(x0=self._update(x0, Pm, hm, Gm)[0], p=ca.vertcat(Pm, hm))["xf"]
        self._io = ca.Function("io", [x0, rest, Fd, dt, hm, Gm],
                               [ca.jacobian(xn, dt), ca.jacobian(xn, Fd)])
        self._split = (i_Fd, nP)
        self._out = ca.Function("out", [X, P], [ca.jacobian(out["F"], X), ca.jacobian(out["F"], P[nP - n:]),
                                                ca.jacobian(out["F"], P[i_Fd:i_Fd + n])])
        names = lp.state_names
        theta = [i for i, c in enumerate(names) if c.startswith("theta_hat_")]
        self.kept = [i for i in range(lp.nx) if not (self.cont.frozen and i in theta)]
        self.kept_names = [names[i] for i in self.kept]

    def fixed(self, point, gains=None):
        """(mode, X) of the map's fixed point: the continuous point with its torque held."""
        mode, Xc = point
        tau = self.cont.evaluate(Xc, self.cont.P(mode, gains))[3]
        return mode, np.concatenate([Xc[:self.np], tau, Xc[self.np:]])

    def map(self, h, gains=None, X=None):
        """(the map's matrix over the kept states, the fixed point's residual)."""
        X = self.X if X is None else X
        g = {**self.cont.gains, **(gains or {})}
        G = _gain_vector(self.cont.gain_names, g)
        Xs, U = (np.array(v) for v in self._update(X, self.P, h, G))
        try:
            xf, Phi = (np.array(v) for v in self._flow(Xs.ravel(), np.concatenate([self.P, [h]])))
        except RuntimeError:
            stops.check()  # a signal inside CVODES is the command's end, not a period too long
            raise AnalysisError(f"the plant's flow over h = {h:g} s failed in CVODES (a period that long or "
                                "short is not analysed)") from None
        M = Phi @ U
        return M[np.ix_(self.kept, self.kept)], float(np.max(np.abs(xf.ravel() - X)))

    def io(self):
        """(A, B, C, D) of the discrete linear model at the fixed point, over the kept states:
        inputs d_tau then F_d, outputs F then q (at the sample, before its control step)."""
        n, kept, (i_Fd, nP) = self.n, self.kept, self._split
        A = self.map(self.h0)[0]
        G = _gain_vector(self.cont.gain_names, self.cont.gains)
        rest = np.concatenate([self.P[:i_Fd], self.P[i_Fd + n:nP - n]])
        B_tau, B_Fd = (np.array(v) for v in self._io(self.X, rest, self.F_d, np.zeros(n), self.h0, G))
        C_F, D_tau, D_Fd = (np.array(v) for v in self._out(self.X, self.P))
        B = np.hstack([B_tau, B_Fd])[kept]
        C = np.vstack([C_F, np.eye(len(self.X))[:n]])[:, kept]
        D = np.vstack([np.hstack([D_tau, D_Fd]), np.zeros((n, 2 * n))])
        return A, B, C, D

    def radius(self, h, gains=None, X=None):
        """The spectral radius off the marginal eigenvalues at 1 (the estimates' directions)."""
        mu = np.linalg.eigvals(self.map(h, gains, X)[0])
        off = mu[np.abs(np.abs(mu) - 1.0) > CIRCLE]
        return float(np.max(np.abs(off))) if len(off) else 1.0

    def spectrum(self) -> dict:
        lam = np.linalg.eigvals(self.cont.matrix(self.point))  # a rate too high to resolve them: refused
        resolved(lam[~_on_axis(lam)], self.h0, self.sim.controller.rate, self.cont.spectrum(self.point))
        M, residual = self.map(self.h0)
        mu, _ = np.linalg.eig(M)
        mu = mu[np.argsort(-np.abs(mu))]
        on_circle = np.abs(np.abs(mu) - 1.0) <= CIRCLE
        rho = float(np.max(np.abs(mu)))
        verdict = map_verdict(mu, CIRCLE)
        out = {"mode": dict(zip(self.sim.loop.switch_names, map(float, self.mode))),
               "eigenvalues": [[float(v.real), float(v.imag)] for v in mu], "stable": verdict == "stable",
               "verdict": verdict, "spectral_radius": rho, "max_real": float(np.log(rho) / self.h0) if rho > 0 else -math.inf,
               "fixed_point_residual": residual, "sample_time": self.h0}
        off = mu[~on_circle]
        out["radius_off_circle"] = float(np.max(np.abs(off))) if len(off) else 0.0
        out["marginal"] = [bool(v) for v in on_circle]
        if np.any(on_circle):  # the null space of M - I: the directions the map keeps
            out["marginal_directions"] = _directions(M - np.eye(len(M)), CIRCLE, self.kept_names)
        return out

    def K_i_margins(self) -> tuple[float, float]:
        """(K_i_max, K_i_min) as ``_Linear.K_i_margins``, with the map's spectral radius
        below 1 at its rate, the fixed point found again at each K_i."""
        K0 = float(np.max(self.cont.gains["K_i"]))
        n = len(self.cont.gains["K_i"])

        def stable(K):
            g = {"K_i": np.full(n, K)}
            try:
                X = self.fixed(self.cont.operating_point(None, g, guess=self.point), g)[1]
                return self.radius(self.h0, g, X) < 1.0
            except (AnalysisError, RuntimeError):
                stops.check()  # never read a signal as "unstable"
                return False

        return _largest(stable, K0, K0 * 1e-6, K_I_LIMIT), lower_edge(stable, K0, K0 * 1e-6, K_I_LIMIT)

    def h_max(self) -> float:
        """The longest sample period keeping the map's spectral radius below 1 (bisection on
        a log scale from 1/rate); inf where stable up to 1 s, 0 below 1e-7 s."""
        h0 = self.h0

        def stable(h):
            try:
                return self.radius(h) < 1.0
            except AnalysisError:  # CVODES failed over h: a period that long is not analysed
                return False

        return _largest(stable, h0, 1e-7, H_LIMIT)
