"""``analyze`` and ``analyze_simulator``: the scenario checked, then the steps in order.

The held run (``held``), the operating point (``point``), the continuous linearisation
(``linear``) or a sampled law's one-sample map (``sampled``), the margins (``margins``),
the linear model's inputs and outputs (``export``), gathered in an ``Analysis``
(``report``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, cast

import numpy as np

from apfc.analyze.errors import AnalysisError
from apfc.analyze.export import continuous_io, io_names, sampled_io
from apfc.analyze.held import HELD_SECONDS, continuous_simulator, held_run
from apfc.analyze.linear import Linear
from apfc.analyze.margins import K_i_sweep, b_s_min, continuous_K_i, h_max, h_sweep, sampled_K_i
from apfc.analyze.report import Analysis
from apfc.analyze.sampled import SampledMap

if TYPE_CHECKING:
    from apfc.controllers import Controller, Sampled
    from apfc.inputs import ForceLike, Params, PerJoint, SensorLike
    from apfc.model import Model
    from apfc.simulate import Simulator

__all__ = ["analyze", "analyze_simulator"]

Hold = tuple[np.ndarray, str, np.ndarray] | None  # held_run's (estimates, how found, q at the end), or none


def analyze(model: str | Model = "single_link", controller: str | Controller = "adaptive", *,
            params: Params | None = None, F_d: ForceLike | None = None, sensor: SensorLike | None = None,
            theta0: dict[str, float] | None = None, margins: bool = True, q0: PerJoint | None = None,
            qdot0: PerJoint | None = None, duration: float = 40.0, sweep: bool = False,
            max_seconds: float | None = None) -> Analysis:
    """The closed loop of ``controller`` on ``model`` (as ``apfc.Simulator`` builds it:
    ``params``, ``F_d``, ``sensor`` likewise) linearised at its steady contact (see the
    text of ``apfc.analyze``). ``theta0``: an adaptive law's estimate to freeze ({group:
    value}; groups not given at theta*; default the law's own theta0, if it has one).
    ``q0``: the start the operating point is nearest to (default the model's);
    ``duration`` that of the continuous run whose end gives an adaptive law's estimates,
    ``max_seconds`` its wall-time budget (default ``apfc.analyze.held.HELD_SECONDS``).
    Raises AnalysisError (one line) where there is none, ``HeldRunError`` where that run
    does not reach its end."""
    from apfc.simulate import Simulator

    sim = Simulator(model, controller, F_d=F_d, sensor=sensor, tunable=True, max_seconds=max_seconds)
    return analyze_simulator(sim, params=params, theta0=theta0, margins=margins, q0=q0, qdot0=qdot0,
                             duration=duration, sweep=sweep)


def analyze_simulator(sim: Simulator, *, params: Params | None = None, theta0: dict[str, float] | None = None,
                      margins: bool = True, q0: PerJoint | None = None, duration: float = 40.0,
                      qdot0: PerJoint | None = None, sweep: bool = False,
                      held: Simulator | Callable[[], Simulator] | None = None,
                      held_seconds: float | None = HELD_SECONDS) -> Analysis:
    """``analyze`` of a Simulator built with ``tunable=True`` (``apfc analyze`` builds it
    from the scenario flags). ``sweep``: also the stability measure over the margin's
    quantity (K_i; a sampled law: h) around it, for ``apfc.analyze.figure.analysis_figure``.
    ``held``: the Simulator of an adaptive law's held run (or a function giving it;
    default ``apfc.analyze.held.continuous_simulator(sim)``: ``sim`` itself where
    continuous), its budget its ``max_seconds``, else ``held_seconds`` (None: none)."""
    from apfc.controllers import Adaptive, Sampled

    law = sim.controller
    inner = law.inner if isinstance(law, Sampled) else law
    theta0 = _covered(sim, inner, theta0)
    start = _start(sim.model, q0)
    if isinstance(inner, Adaptive) and not theta0:  # the held run: the scenario's continuous run
        held = held() if callable(held) else held if held is not None else continuous_simulator(sim)
    hold = held_run(held, inner, params, theta0, start, duration, qdot0, held_seconds)
    if isinstance(law, Sampled):
        return _sampled(sim, params, theta0, start, margins, hold, sweep)
    return _continuous(sim, params, theta0, start, margins, hold, sweep)


def _covered(sim: Simulator, inner: Controller, theta0: dict[str, float] | None) -> dict[str, float] | None:
    """The estimates to freeze (``theta0``, else the adaptive law's own theta0, if it has
    one), after refusing a scenario the analysis does not cover: a law of one's own, an F_d
    that tracks or is 0, theta0 of a law without estimates."""
    from apfc.controllers import PI, Adaptive, NonAdaptive

    law = sim.controller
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
    return theta0


def _start(model: Model, q0: PerJoint | None) -> np.ndarray:
    """The start the operating point is nearest to, one value per joint (default the
    model's q0), refused outside the model's operating range."""
    start = np.array(model.start.get("q0", 0.0) if q0 is None else q0, dtype=float).reshape(-1)
    start = np.repeat(start, model.n) if start.size == 1 else start
    for value, rng in zip(start, model.q_ranges or [None] * model.n, strict=True):
        if not np.isfinite(value) or (rng is not None and not rng[0] <= value <= rng[1]):
            raise AnalysisError(f"q0 = {value:g} is outside the operating range of {model.name}"
                                + (f" [{rng[0]:g}, {rng[1]:g}]" if rng else ""))
    return start


def _continuous(sim: Simulator, params: Params | None, theta0: dict[str, float] | None, start: np.ndarray,
                margins: bool, hold: Hold, sweep: bool) -> Analysis:
    """``analyze_simulator`` of a continuous law: the linear model (``Linear``)."""
    lin = Linear(sim, params, theta0, hold)
    point = lin.operating_point(start)
    modes = [lin.spectrum(point)]
    out: dict[str, float] = {}
    if margins and "K_i" in sim.gains:
        out["K_i_max"], out["K_i_min"] = continuous_K_i(lin, point)
    if margins and sim.sensor is not None:
        hold = lin.hold

        def stable(other: Simulator) -> bool:
            o = Linear(other, params, theta0, hold)
            return o.max_real(o.operating_point(start)) < 0

        out["b_s_min"] = b_s_min(sim, stable)
    A, B, C, D = continuous_io(lin, point)
    swept = K_i_sweep(lin, point, out) if sweep and "K_i" in sim.gains else None
    at = {"K_i": float(np.max(sim.gains["K_i"])), "stable": modes[0]["max_real_off_axis"] < 0} if "K_i" in sim.gains \
        else {}
    return Analysis(sim.model.name, sim.controller.describe(), lin.describe(point), modes, out, A, lin.kept_names,
                    (B, C, D, *io_names(sim.model), 0), swept, at)


def _sampled(sim: Simulator, params: Params | None, theta0: dict[str, float] | None, start: np.ndarray,
             margins: bool, hold: Hold, sweep: bool) -> Analysis:
    """``analyze_simulator`` of a sampled law: the one-sample map (``SampledMap``)."""
    law = cast("Sampled", sim.controller)  # analyze_simulator calls this for a sampled law only
    smp = SampledMap(sim, params, theta0, start, hold)
    tau = smp.X[smp.np:smp.np + sim.model.n]
    if law.tau_max is not None and np.any(np.abs(tau) > law.tau_max):
        raise AnalysisError(f"tau_max = {law.tau_max:g}: the steady contact needs |tau| = {np.max(np.abs(tau)):.6g}, "
                            "past the saturation: no steady contact")
    point = smp.cont.describe((smp.mode, np.delete(smp.X, range(smp.np, smp.np + sim.model.n))))
    point["state"] = dict(zip(sim.loop.state_names, map(float, smp.X), strict=True))
    point["how"] += (f"; sampled at {law.rate:g} Hz: the one-sample map (the control step, then the plant over "
                     "h = 1/rate with the torque held) at that point, its noise left out")
    mode = smp.spectrum()
    out = {"h_max": h_max(smp)} if margins else {}
    if margins and "K_i" in smp.cont.gains:
        out["K_i_max"], out["K_i_min"] = sampled_K_i(smp)
    if margins and sim.sensor is not None:
        out["b_s_min"] = b_s_min(sim, lambda other: SampledMap(other, params, theta0, start, hold).radius(smp.h0) < 1)
    swept = h_sweep(smp, out) if sweep else None
    A, B, C, D = sampled_io(smp)
    at = {"h": smp.h0, "stable": mode["radius_off_circle"] < 1.0}
    if "K_i" in smp.cont.gains:
        at["K_i"] = float(np.max(smp.cont.gains["K_i"]))
    return Analysis(sim.model.name, law.describe(), point, [mode], out, A, smp.kept_names,
                    (B, C, D, *io_names(sim.model), smp.h0), sweep=swept, at=at)
