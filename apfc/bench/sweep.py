"""The sweep benchmark: runs per minute of one paper study by ``apfc.study``, against a
plain Python loop calling scipy's solve_ivp (``apfc bench --sweep``; scipy from the
``bench`` extra)."""

from __future__ import annotations

import math
import time
from pathlib import Path

from apfc import peers
from apfc.bench.work_precision import REFERENCE_RTOL
from apfc.simulate import Simulator

SWEEP_AXIS = "set.m=uniform(3.5,6.5)"  # the mass the adaptive law does not know, +-30 %


def sweep_benchmark(n_runs: int = 200, duration: float = 40.0, workers=(1, 2), scipy_runs: int | None = None,
                    scipy_rtol: float = 1e-9, out: str | Path = "bench") -> dict:
    """Runs per minute of one paper study (``n_runs`` draws of the mass, the adaptive law,
    ``duration`` s each) by ``apfc.study`` with each number of local workers (wall time of
    the whole study, process start-up included), and by a plain Python loop calling
    scipy's solve_ivp (LSODA, a Python right-hand side: ``peers.run_scipy``) for the same
    draws (the first ``scipy_runs`` of them, default all). The event-time error of the first
    run against DOP853 at rtol 1e-13 is given for apfc and the loop: the two are compared
    at the accuracy printed, not at equal tolerance."""
    from apfc import study
    from apfc.scenario import Scenario

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    axes = [study.parse_random(SWEEP_AXIS)]
    base = {"controller": "adaptive", "duration": float(duration)}
    per_workers: dict[int, dict] = {}
    result = {"n_runs": n_runs, "duration": duration, "workers": per_workers}
    for w in workers:
        path = out / f"sweep_{w}_workers.csv"
        path.unlink(missing_ok=True)
        scenario = Scenario()
        scenario.update(base, lambda k: k)
        t0 = time.perf_counter()
        rows = study.run(scenario, axes, path, samples=n_runs, seed=0, workers=w, progress=False)
        wall = time.perf_counter() - t0
        per_workers[w] = {"wall_s": wall, "runs_per_min": n_runs / wall * 60.0,
                          "failed": sum(r["status"] != "ok" for r in rows)}
    masses = [r["set.m"] for r in study.plan(axes, n_runs, 0)]
    m_index = 4  # peers.Scenario's constants: r, g, d, m_r, m, ...
    k = n_runs if scipy_runs is None else min(scipy_runs, n_runs)
    t0 = time.perf_counter()
    for m in masses[:k]:
        sc = peers.Scenario(duration=duration)
        sc.c[m_index] = m
        peers.run_scipy(sc, "LSODA", scipy_rtol, scipy_rtol * 1e-1)
    wall = time.perf_counter() - t0
    result["scipy"] = {"runs": k, "wall_s": wall, "runs_per_min": k / wall * 60.0, "rtol": scipy_rtol}
    ref_sc = peers.Scenario(duration=duration)
    ref_sc.c[m_index] = masses[0]
    ref = peers.run_scipy(ref_sc, "DOP853", REFERENCE_RTOL, REFERENCE_RTOL * 1e-2)[2]
    loop = peers.run_scipy(ref_sc, "LSODA", scipy_rtol, scipy_rtol * 1e-1)[2]
    ours = Simulator("single_link", "adaptive").run(duration, params={"m": masses[0]}).events

    def event_error(events):
        if len(events) != len(ref):
            return math.inf
        return max(abs(a - b[0]) for a, b in zip(events, ref, strict=True)) if ref else 0.0
    result["event_error"] = {"apfc": event_error([e.t for e in ours]), "scipy": event_error([e[0] for e in loop])}
    return result


def print_sweep_benchmark(res: dict) -> None:
    """The table ``apfc bench --sweep`` prints."""
    print(f"a study of {res['n_runs']} paper runs (adaptive law, {res['duration']:g} s each, the mass drawn "
          f"from {SWEEP_AXIS.split('=')[1]}), wall time of the whole study:")
    one = res["workers"].get(1)
    for w, r in res["workers"].items():
        scale = f"  {r['runs_per_min'] / one['runs_per_min']:.2f}x one worker" if one and w != 1 else ""
        print(f"  apfc sweep, {w} worker{'s' if w > 1 else ' '}  {r['runs_per_min']:9.1f} runs/min  "
              f"({r['wall_s']:.1f} s, {r['failed']} failed){scale}")
    s = res["scipy"]
    ratio = ", ".join(f"{w} worker{'s' if w > 1 else ''} {r['runs_per_min'] / s['runs_per_min']:.1f}x"
                      for w, r in res["workers"].items())
    print(f"  scipy solve_ivp loop      {s['runs_per_min']:9.1f} runs/min  ({s['runs']} runs in {s['wall_s']:.1f} s; "
          f"LSODA, Python RHS, rtol {s['rtol']:g})")
    print(f"  apfc against the loop: {ratio}")
    e = res["event_error"]
    print(f"  event-time error of the first run against DOP853 (rtol 1e-13): apfc {e['apfc']:.2g} s, "
          f"the loop {e['scipy']:.2g} s")
