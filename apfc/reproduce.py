"""Redraw figures 3-6 of the paper and print a summary for each controller.

Fig. 3/4: PI control (4.1), applied vs desired force and the angle q.
Fig. 5/6: adaptive control (4.2)-(4.3), the same. Initial conditions and horizon are
those of paper note 8, docs/explanation/paper.md: q(0) = q'(0) = 0, int F~(0) = 0, theta_hat(0) = 0, 40 s.
"""

from __future__ import annotations

import math
from pathlib import Path

from apfc import jit as _jit, plot
from apfc.files import atomic
from apfc.simulate import SimulationError, SimulationStopped, Simulator
from apfc.stops import Interrupted


def _steady_angle(model_defaults: dict, F_d: float) -> float:
    p = model_defaults
    return math.asin((p["L_r"] - p["L_m"] + F_d / p["k"]) / p["r"])


def paper_simulator(name: str, max_seconds: float | None = None) -> Simulator:
    """The Simulator of the paper's run under ``name``. The PI run's spinning link is
    3.7 million CVODES steps: compiled where a C compiler exists (a fifth less time, after
    a first compilation of about a second that the on-disk cache keeps; the same bits)."""
    jit = True if name == "pi" and _jit.compiler() else None
    return Simulator("single_link", name, max_seconds=max_seconds, jit=jit)


def run_paper(duration: float = 40.0, progress: bool = True, max_seconds: float | None = None) -> dict:
    """Simulate the paper's PI and adaptive runs (each stopped, its rows kept, after
    ``max_seconds`` of wall time); return {controller: Result}. SIGINT or SIGTERM ends it
    (``apfc.stops.Interrupted``): no figure is drawn from a run a signal cut short."""
    results = {}
    for name in ("pi", "adaptive"):
        if progress:
            print(f"simulating {name} control for {duration:g} s ...", flush=True)
        sim = paper_simulator(name, max_seconds)
        try:
            results[name] = sim.run(duration, progress=progress)
        except SimulationError as err:
            if isinstance(err, SimulationStopped) and err.reason in ("SIGINT", "SIGTERM"):
                raise Interrupted(err.reason, f"{err} (the {name} run; no figure drawn)") from None
            print(f"  {name}: stopped early: {err}")
            results[name] = err.result
    return results


def summary_lines(results: dict) -> list[str]:
    lines = [f"{'controller':<12}{'status':<8}{'final F - F_d [N]':>20}{'settling (2%) [s]':>20}{'contacts':>10}"]
    for name, r in results.items():
        s = r.summary()
        settle = "not settled" if s["settling_time"] is None else f"{s['settling_time']:.2f}"
        lines.append(f"{name:<12}{s['status']:<8}{s['final_F_minus_F_d']:>20.3g}{settle:>20}{s['contacts']:>10}")
    return lines


def reproduce(out: Path, duration: float = 40.0, max_seconds: float | None = None) -> int:
    """Write fig3..fig6 (and the adaptive parameters) as PNG into ``out``, and the summary
    it prints as ``out/summary.txt``."""
    results = run_paper(duration, max_seconds=max_seconds)
    for path in draw(results, out):
        print(f"wrote {path}")
    lines = summary_lines(results)
    with atomic(out / "summary.txt") as fh:
        fh.write("\n".join(lines) + "\n")
    print(f"wrote {out / 'summary.txt'}\n")
    for line in lines:
        print(line)
    ok = all(r.status == "ok" for r in results.values())
    return 0 if ok else 1


def draw(results: dict, out: Path) -> list[Path]:
    """Figures 3-6 and the adaptive parameters of ``run_paper``'s results as PNG in
    ``out``; returns their paths."""
    pi, ad = results["pi"], results["adaptive"]
    from apfc.model import load

    q_ref = _steady_angle(load("single_link").defaults, float(ad.F_d[0]))
    figs = {
        "fig3_pi_force.png": plot.force_figure(pi, "Fig. 3 - PI control (4.1): applied and desired force", zoom=3.5),
        "fig4_pi_angle.png": plot.angle_figure(pi, "Fig. 4 - PI control (4.1): angular position q", zoom=3.5),
        "fig5_adaptive_force.png": plot.force_figure(ad, "Fig. 5 - adaptive control (4.2)-(4.3): applied and "
                                                         "desired force"),
        "fig6_adaptive_angle.png": plot.angle_figure(ad, "Fig. 6 - adaptive control: angular position q", q_ref),
        "adaptive_parameters.png": plot.parameters_figure(ad, "Adaptive control: parameter estimates, V and |F~|"),
    }
    return [plot.save(fig, out / name) for name, fig in figs.items()]
