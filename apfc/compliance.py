"""How far a compliant force sensor moves a run from the paper's rigid one.

``convergence`` runs one scenario rigid and with sensors of growing stiffness (the same
damping) and measures, against the rigid run: the largest joint error on the output
grid, the largest shift of an event time, and the largest force error on the grid after
the start-up (a compliant sensor starts relaxed, reading 0, where the rigid one reads
the force at once); with the median wall time per run. ``apfc bench --sensor`` prints
the table; ``tests/test_sensor.py`` holds the code to its ~1/k_s convergence.

The default scenario is the paper's mechanism under the non-adaptive law (3.1) with
K_i = 5 and b_s = 1000 N s/m for 5 s (one contact, one release). It is chosen so that
the sensed loop is stable at every stiffness: in the stiff limit an integral force law
needs b_s > K_i H / J^2 (docs/tutorials/hardware.md, "A compliant sensor"); the paper's K_i = 800 would need
b_s > 8e4 N s/m at the contact angle.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from apfc.closed_loop import Sensor
from apfc.controllers import NonAdaptive
from apfc.simulate import Simulator

__all__ = ["STIFFNESSES", "convergence", "print_convergence"]

STIFFNESSES = (1e4, 1e5, 1e6, 1e7)


def _on_grid(r, dt):
    """Rows at the output times only (an event's two rows dropped)."""
    k = np.abs(r.t / dt - np.round(r.t / dt)) < 1e-6
    k &= np.r_[np.diff(r.t) > 0, True]
    return r.t[k], np.atleast_2d(r.q.T).T[k], np.atleast_2d(r.F.T).T[k]


def _timed(sim, duration, runs):
    """(the last result, median seconds per run) of ``runs`` runs of ``sim``."""
    times, result = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        result = sim.run(duration)
        times.append(time.perf_counter() - t0)
    return result, statistics.median(times)


def convergence(stiffnesses=STIFFNESSES, damping: float = 1000.0, controller=None,
                model: str = "single_link", duration: float = 5.0, runs: int = 1, settle: float = 1.0) -> dict:
    """Rigid against compliant runs. Returns {"rigid_s": median seconds per rigid run,
    "events": the rigid run's event count, "rows": [{k_s, q_err, event_err, F_err,
    events, steps, wall_s}, ...]}; ``F_err`` is taken after ``settle`` seconds."""
    controller = NonAdaptive(K_i=5.0) if controller is None else controller
    rigid_sim = Simulator(model, controller)
    rigid, rigid_s = _timed(rigid_sim, duration, runs)
    t_r, q_r, F_r = _on_grid(rigid, rigid_sim.dt)
    ev_r = [e.t for e in rigid.events]
    rows = []
    for k_s in stiffnesses:
        sim = Simulator(model, rigid_sim.controller, sensor=Sensor(k_s, damping))
        r, wall_s = _timed(sim, duration, runs)
        _, q_c, F_c = _on_grid(r, sim.dt)
        ev_c = [e.t for e in r.events]
        late = t_r > settle
        rows.append({
            "k_s": k_s, "q_err": float(np.max(np.abs(q_c - q_r))),
            "event_err": (float(max(abs(a - b) for a, b in zip(ev_r, ev_c, strict=True)))
                          if len(ev_c) == len(ev_r) and ev_r else float("nan")),
            "F_err": float(np.max(np.abs(F_c - F_r)[late])), "events": len(ev_c),
            "steps": r.stats["cvodes_steps"], "wall_s": wall_s,
        })
    return {"rigid_s": rigid_s, "events": len(ev_r), "rigid_steps": rigid.stats["cvodes_steps"],
            "damping": damping, "controller": rigid_sim.controller.describe(), "model": model,
            "duration": duration, "rows": rows}


def print_convergence(res: dict) -> None:
    """The table ``apfc bench --sensor`` prints."""
    print(f"compliant sensor against rigid: {res['model']}, {res['controller']}, b_s = {res['damping']:g} N s/m, "
          f"{res['duration']:g} s ({res['events']} events in the rigid run)")
    print(f"  {'k_s [N/m]':>10}  {'max |q - q_rigid|':>17}  {'event shift':>11}  {'max |F - F_rigid|':>17}  "
          f"{'events':>6}  {'CVODES steps':>12}  {'s per run':>9}  {'x rigid':>7}")
    print(f"  {'rigid':>10}  {'':>17}  {'':>11}  {'':>17}  {res['events']:>6}  {res['rigid_steps']:>12}  "
          f"{res['rigid_s']:9.4f}  {1.0:7.2f}")
    for row in res["rows"]:
        print(f"  {row['k_s']:10.0e}  {row['q_err']:13.3e} rad  {row['event_err']:9.2e} s  {row['F_err']:15.3e} N  "
              f"{row['events']:>6}  {row['steps']:>12}  {row['wall_s']:9.4f}  {row['wall_s'] / res['rigid_s']:7.2f}")
    print("  (errors on the output grid; F after the first second: the sensor starts relaxed)")
