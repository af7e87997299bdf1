"""What ``apfc.analyze`` checks around the linearisation, so that it never reports a
point, a verdict or a margin it cannot vouch for.

- **The held run.** An adaptive law's estimates are held where the scenario's continuous
  run ends: that run is the scenario as ``apfc simulate`` runs it (its tolerances, torque
  bound, range stop, sensor and F_d; a sampled law's scenario less its sampling, the
  torque bound then the continuous run's switches), with a wall-time budget. A held run
  that diverges, fails or is stopped is one line (``HeldRunError``), not an analysis of a
  point the run never reaches.
- **The sampled verdict.** A spectral radius above 1 (off the circle's round-off) is
  unstable, however little above. A rate so high that the one-sample map moves a mode of
  the continuous loop by less than ``RESOLVE`` a sample (|Re lambda| h) cannot tell that
  mode from the circle: it is refused with the continuous loop's verdict, never called
  stable or marginal.
- **Newton at round-off.** Where the rest equations' own round-off is larger than the
  step tolerance (a robot of 1e9 kg, whose forces cancel to 1e-6 N; K_i = 1e-9, whose
  integral state moves F by 1e-9 of itself), Newton's steps stall at the solution; the
  iterate of least residual is the solution where every component of its residual is
  within ``FLOOR_FACTOR`` of its round-off floor (``newton``). Where none is found the
  line says Newton failed, with its closest residual: a grid of starts proves nothing.
- **The margins' story.** K_i's margin is the interval around the law's K_i: where the
  loop is stable there, from ``K_i_min`` to ``K_i_max`` (the adaptive law at its held
  estimates is unstable below 45); where it is not, stable below ``K_i_max`` and again
  from ``K_i_min`` (PI: 0.408 and 933). ``margin_lines`` says each, what the margins are
  (local: the linear model at this operating point, the others held), and h_max beside
  ``apfc simulate``'s rough note (h K_i > 2: forward Euler on int F~ alone).
- **The outputs.** ``--json`` and ``--plot`` naming one file, and a figure's suffix no
  format of matplotlib's, are refused before any work (``check_outputs``); the figure is
  written in the format its suffix names.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["AnalysisError", "HELD_SECONDS", "HeldRunError", "check_outputs", "continuous_simulator", "held_run", "failed_text",
           "lower_edge", "map_verdict", "margin_lines", "newton", "resolved", "scenario_held"]

RESOLVE = 1e-10  # |Re lambda| h below this: a mode the map cannot tell from the circle (10x its tolerance)
FLOOR_FACTOR = 8.0  # a residual within this many times its round-off floor is zero
HELD_SECONDS = 600.0  # wall-time budget of the held run where its Simulator has none (apfc analyze's default)
SAMPLING_KEYS = ("rate", "noise_F", "noise_q", "seed", "batches", "record_every", "dt")  # a sampled scenario's own


class AnalysisError(ValueError):
    """No operating point, or a scenario the analysis does not cover: one line."""


class HeldRunError(AnalysisError):
    """The held run did not reach its end: it diverged or failed (``exit_code`` 1) or was
    stopped (by its budget, 1, or a signal, 130 or 143)."""

    def __init__(self, message: str, exit_code: int, stopped: bool):
        super().__init__(message)
        self.exit_code, self.stopped = exit_code, stopped


def continuous_simulator(sim):
    """The Simulator of ``sim``'s held run: ``sim`` itself for a continuous law; for a
    sampled one the same scenario run continuously (the inner law, the sampled law's
    torque bound as the continuous run's switches, the same tolerances, F_d, sensor,
    range stop and budgets). ``scenario_held`` builds it from a Scenario instead."""
    from apfc.controllers import Sampled
    from apfc.simulate import Simulator

    law = sim.controller
    if not isinstance(law, Sampled):
        return sim
    return Simulator(sim.model, law.inner, rtol=sim.rtol, atol=sim.atol, F_d=_F_d(sim), sensor=sim.sensor,
                     stop_outside_range=sim.stop_outside_range, tau_max=law.tau_max, max_seconds=sim.max_seconds,
                     max_events=sim.max_events, jit=sim.jit)


def scenario_held(sc, sim):
    """The held run's Simulator as the scenario ``sc`` gives it (``sim`` is the one
    ``sc.simulator`` built): ``sim`` for a continuous law, else the scenario less its
    sampling settings (``SAMPLING_KEYS``), its torque bound then the continuous run's,
    with the default gains the sampled law was given (no second nominal run)."""
    from apfc.controllers import Sampled
    from apfc.scenario import Scenario

    if not isinstance(sim.controller, Sampled):
        return sim
    cont = Scenario({k: v for k, v in sc.settings.items() if k not in SAMPLING_KEYS}, dict(sc.origin), dict(sc.record),
                    set(sc.from_files) - set(SAMPLING_KEYS))
    if sim.default_gains:
        cont.update({"gamma": dict(sim.default_gains)}, lambda key: "the default gains")
    held, _ = cont.simulator()
    held.max_seconds, held.max_events = sim.max_seconds, sim.max_events
    return held


def held_run(held, inner, params, theta0, start, duration, qdot0=None, budget: float | None = HELD_SECONDS):
    """(estimates, how found, q at the end) of the adaptive law ``inner``'s held run: the
    continuous run ``held`` of ``duration`` from (``start``, ``qdot0``), with its
    Simulator's wall-time budget or else ``budget`` (None: none); None where the law has
    no estimates or ``theta0`` freezes them. Raises ``HeldRunError`` where the run does
    not reach its end, ``AnalysisError`` where it cannot start."""
    from apfc.controllers import Adaptive
    from apfc.simulate import SimulationError, SimulationStopped

    if not isinstance(inner, Adaptive) or theta0:
        return None
    what = f"the held run (the scenario's continuous run of {duration:g} s, whose end gives the adaptive law's estimates)"
    own = held.max_seconds
    held.max_seconds = own or budget
    try:
        r = held.run(duration, q0=start, qdot0=qdot0, params=params, progress=False)
    except SimulationStopped as err:
        if err.reason in ("SIGINT", "SIGTERM"):  # the command's end, never a refusal of the analysis
            from apfc.stops import Interrupted

            raise Interrupted(err.reason, f"{err} (the held run; nothing analysed)") from None
        raise HeldRunError(f"{what} {err}; nothing analysed", err.exit_code, True) from None
    except SimulationError as err:
        raise HeldRunError(f"{what} failed: {err}; its end, which the analysis linearises at, is never reached "
                           "(--theta0 freezes the estimates to analyse the loop at a point of your choice)", 1,
                           False) from None
    except ValueError as err:
        raise AnalysisError(f"{what}: {err}") from None
    finally:
        held.max_seconds = own
    F_err = float(np.max(np.abs(r.F_err[-1])))
    settled = r.summary()["settling_time"] is not None
    how = (f"held where the continuous run of the scenario ({duration:g} s from q0) ends "
           f"(|F - F_d| = {F_err:.3g} N there" + ("" if settled else "; not settled: its estimates still move, a "
                                                   "longer --duration may end elsewhere") + ")")
    return r.theta_hat[-1].copy(), how, np.atleast_1d(r.q[-1]).astype(float)  # its end: a first start too


def map_verdict(mu, circle: float) -> str:
    """A one-sample map's verdict from its eigenvalues ``mu``: unstable where one is off
    the unit circle (by more than ``circle``, its round-off) outside it, else marginal
    where one is on it, else stable."""
    size = np.abs(mu)
    return "unstable" if np.any(size > 1.0 + circle) else "marginal" if np.any(size >= 1.0 - circle) else "stable"


def resolved(lam, h: float, rate: float, continuous: dict) -> None:
    """Refuse (AnalysisError, one line) a sample period ``h`` at which a mode of the
    continuous loop off the imaginary axis (``lam``) moves |mu| by less than ``RESOLVE``
    a sample: the map's verdict would be its round-off. ``continuous``: that loop's
    spectrum (verdict, max_real), said instead."""
    if not len(lam):
        return
    slow = lam[np.argmin(np.abs(lam.real))]
    if abs(slow.real) * h >= RESOLVE:
        return
    mode = f"{slow.real:.3g}" + (f" +- {abs(slow.imag):.3g}j" if slow.imag else "")
    raise AnalysisError(f"--rate {rate:g}: at h = {h:.3g} s the one-sample map cannot resolve the loop's slowest mode "
                        f"({mode} 1/s moves |mu| by {abs(slow.real) * h:.2g} a sample, below {RESOLVE:g}: round-off "
                        f"beside the unit circle); at this rate the sampled loop is the continuous loop, analyse it "
                        f"without --rate (the continuous loop: {continuous['verdict']}, max Re = "
                        f"{continuous['max_real']:.3g} 1/s)")


def newton(f, u, iters: int = 60, stall: int = 6):
    """Newton's method on ``f(u) -> (residual, Jacobian)`` (None where not finite) from
    ``u``: (solution or None, its round-off floor or None, the least residual). Converged
    where a step is below 1e-13 of u (no floor); where the residual stops falling first
    (``stall`` iterations without a new least), the iterate of least residual if every
    component is within ``FLOOR_FACTOR`` of its floor (the largest change of the residual
    under 8 perturbations of u by 1 to 4 ulps: the round-off of the equations there)."""
    best_u, best_r, since = None, None, 0
    for _ in range(iters):
        out = f(u)
        if out is None:
            break
        r, Ju = out
        if best_r is None or np.max(np.abs(r)) < np.max(np.abs(best_r)):
            best_u, best_r, since = u.copy(), r, 0
        else:
            since += 1
            if since >= stall:
                break
        try:
            step = np.linalg.solve(Ju, -r)
        except np.linalg.LinAlgError:
            break
        u = u + step
        if not np.all(np.isfinite(u)):
            break
        if np.max(np.abs(step)) <= 1e-13 * max(1.0, np.max(np.abs(u))):
            return u, None, r
    if best_u is None:
        return None, None, None
    floor = _floor(f, best_u, best_r)
    if floor is not None and np.all(np.abs(best_r) <= FLOOR_FACTOR * floor):
        return best_u, floor, best_r
    return None, None, best_r


def failed_text(F_d, starts: int, modes: int, closest, rejected: int, switch_names, tau_max) -> str:
    """The line of an operating-point search that found nothing: what Newton tried, its
    closest miss (least residual, start, mode), how many solutions the guards refused."""
    text = (f"no steady contact with F = F_d = {np.asarray(F_d).tolist()} N found: Newton's method on the rest "
            f"equations (q'' = 0, F = F_d) failed from {starts} start(s) in each of {modes} contact mode(s)")
    if closest is not None:
        res, q, mode = closest
        where = ", ".join(f"{k} = {v:g}" for k, v in zip(switch_names, mode)) or "no switches"
        text += (f" (the closest: residual {res:.3g} from q = {', '.join(f'{v:.6g}' for v in q)} in mode {where})")
    if rejected:
        text += (f"; {rejected} solution(s) it did find are out of contact, outside q_range, off F_d or in a mode "
                 "their guards disagree with")
    if tau_max:
        text += f"; or the torque it needs is past tau_max = {tau_max:g}"
    return text


def lower_edge(stable, x0: float, floor: float, limit: float, rel: float = 1e-6) -> float:
    """The other edge of a gain's margin from ``x0`` (``apfc.analyze._largest`` finds the
    upper one): where ``stable(x0)``, the smallest x in (floor, x0] with the loop stable
    from x to x0 (0 where stable down to ``floor``); else the smallest x above x0 where it
    is stable again (inf where not up to ``limit``). From x0 by factors of 4 to a bracket,
    then bisection on a log scale to ``rel``."""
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


def margin_lines(margins: dict, limits: dict, at: dict) -> list[str]:
    """The table's lines of ``margins`` (``limits``: each search's limit; ``at``: the
    law's ``K_i``, whether the loop is ``stable`` there off its marginal modes, a sampled
    law's ``h``), and one saying what they are."""
    lines, K0, h0 = [], at.get("K_i"), at.get("h")
    if "K_i_max" in margins:
        hi, lo, top, bottom = margins["K_i_max"], margins.get("K_i_min"), limits["K_i_max"], K0 * 1e-6
        if at.get("stable"):
            a = f"every value tried down to {bottom:g}" if lo == 0 else f"K_i_min = {lo:.6g} (unstable just below)"
            b = f"every value tried up to {top:g}" if math.isinf(hi) else f"K_i_max = {hi:.6g} (unstable just above)"
            lines.append(f"margin: K_i stable from {a} to {b}, the law's {K0:g} between")
        else:
            a = (f"stable below K_i_max = {hi:.6g}" if hi > 0 else f"unstable at every value tried down to {bottom:g}")
            b = (f"stable again from K_i_min = {lo:.6g}" if lo is not None and math.isfinite(lo)
                 else f"unstable at every value tried up to {top:g}")
            lines.append(f"margin: K_i unstable at the law's {K0:g}: {a}; {b}")
    if "h_max" in margins:
        h = margins["h_max"]
        if h == 0:
            lines.append(f"margin: h_max: unstable at every sample period tried, from the law's {h0:.6g} s "
                         f"down to 1e-07 s" if h0 > 1e-7 else f"margin: h_max: unstable at the law's {h0:.6g} s "
                         "(periods below 1e-07 s are not searched)")
        elif math.isinf(h):
            lines.append(f"margin: h_max: stable at every sample period tried up to {limits['h_max']:g} s")
        else:
            lines.append(f"margin: h_max = {h:.6g} s ({1 / h:.6g} Hz): the longest sample period with the "
                         "one-sample map stable here")
        if K0:
            lines.append(f"  (h K_i = {h0 * K0:.3g} at the law's rate; apfc simulate's note fires beyond h K_i = 2, "
                         f"{K0 / 2:g} Hz here: forward Euler on int F~ alone, a rough test, not this margin)")
    if "b_s_min" in margins:
        b = margins["b_s_min"]
        lines.append(f"margin: b_s_min = {b:.6g} N s/m" if math.isfinite(b) else
                     f"margin: b_s_min: stable for no value up to {limits['b_s_min']:g}")
    if lines:
        lines.append("  margins are local: the linear model at this operating point, each with the others held "
                     "(an adaptive law's estimates where its run ends); a run from q0 passes through other states, "
                     "which can need more (a faster rate, a smaller K_i)")
    return lines


def check_outputs(json_path, plot_path) -> str | None:
    """The figure format of ``plot_path`` (its suffix: png, pdf, svg, ...; None without a
    figure), both outputs checked before any work: ValueError (one line naming the flags)
    where they are one file, or the suffix names no format matplotlib writes here."""
    import os
    from pathlib import Path

    if json_path is not None and plot_path is not None:
        a, b = Path(json_path), Path(plot_path)
        if a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b)):
            raise ValueError(f"--json {json_path} and --plot {plot_path}: one file for both (the figure would replace "
                             "the JSON); give each its own")
    if plot_path is None:
        return None
    from matplotlib.backend_bases import FigureCanvasBase

    kinds = sorted(k for k in FigureCanvasBase.get_supported_filetypes() if k != "pgf")  # pgf needs LaTeX
    suffix = Path(plot_path).suffix.lower().removeprefix(".")
    if suffix not in kinds:
        what = f"'.{suffix}' is not a figure format" if suffix else "no suffix to name the figure's format"
        raise ValueError(f"--plot {plot_path}: {what} (give one of .{', .'.join(kinds)})")
    return suffix


def _floor(f, u, r):
    """The round-off floor of the residual ``r = f(u)[0]``: the largest change of each
    component under 8 perturbations of u by 1 to 4 ulps (a fixed seed: the same each time)."""
    rng = np.random.default_rng(0)
    floor = np.zeros_like(r)
    eps = np.finfo(float).eps
    for _ in range(8):
        du = u * eps * rng.integers(1, 5, len(u)) * rng.choice([-1.0, 1.0], len(u))
        out = f(u + du)
        if out is not None:
            floor = np.maximum(floor, np.abs(out[0] - r))
    return floor if np.any(floor > 0) else None


def _F_d(sim):
    return list(sim.F_d) if isinstance(sim.F_d, tuple) else sim.F_d
