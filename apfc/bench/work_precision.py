"""Work-precision benchmark: apfc against the strongest peers, at equal accuracy.

The 40 s paper scenario (adaptive law, paper note 8, docs/explanation/paper.md) is run by apfc and by each peer
of ``peers.py`` over a ladder of tolerances (atol = rtol * 1e-2). For each run:

- time: the median over ``runs`` repetitions, interleaved (every method and tolerance once
  per round) so that the noise of a shared machine is shared; apfc's Simulator is built
  once per tolerance, outside the timing;
- accuracy, against an independent reference computed once (scipy DOP853, an explicit
  method apfc does not use, at rtol 1e-13) and cached on disk: the largest event-time
  error over all events (infinite when the event sequence differs), and the largest
  |q - q_ref| on the output grid, away (2 dt) from the events.

Then the speed ratio of apfc against each peer at equal accuracy (log-log interpolation of
time against event-time error along each curve, at 1e-6 s and 1e-8 s), apfc's total time
against its time inside CVODES, and a work-precision PNG.

Run: ``apfc bench`` (needs the ``bench`` extra: ``pip install -e ".[bench]"``).
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import itertools
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from apfc import peers
from apfc.simulate import Simulator

LADDER = (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12, 1e-13)
TARGETS = (1e-6, 1e-8)
REFERENCE_RTOL = 1e-13
APFC = "apfc (CasADi + CVODES)"
APFC_JIT = "apfc, --jit"
OURS = (APFC, APFC_JIT)


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "apfc"


def reference(sc: peers.Scenario, cache: Path | None = None):
    """(t, X, events) of DOP853 at rtol 1e-13, cached by scenario and peer source."""
    key = hashlib.sha256(repr((sc.duration, sc.dt, sc.c.tolist(), REFERENCE_RTOL,
                               inspect.getsource(peers))).encode()).hexdigest()[:16]
    path = (cache or _cache_dir()) / f"bench-reference-{key}.npz"
    if path.is_file():
        data = np.load(path, allow_pickle=False)
        return data["t"], data["X"], list(zip(data["event_t"].tolist(), data["event_kind"].tolist(), strict=True))
    print(f"computing the reference (scipy DOP853, rtol {REFERENCE_RTOL:g}) once; cached in {path}", flush=True)
    t, X, events = peers.run_scipy(sc, "DOP853", REFERENCE_RTOL, REFERENCE_RTOL * 1e-2, engine="numba")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, t=t, X=X, event_t=np.array([e[0] for e in events]), event_kind=np.array([e[1] for e in events]))
    tmp.replace(path)
    return t, X, events


def on_grid(t, X, dt):
    """Rows at output times k*dt (the last row of each), as {k: X}."""
    k = np.round(t / dt)
    rows = {}
    for i in np.nonzero(np.abs(t - k * dt) <= 1e-9 * max(1.0, dt))[0]:
        rows[int(k[i])] = X[i]
    return rows


def errors(run, ref, dt):
    """(max event-time error, max |q - q_ref| on the grid 2 dt away from events)."""
    (t, X, ev), (tr, Xr, evr) = run, ref
    if [k for _, k in ev] != [k for _, k in evr]:
        return math.inf, math.inf
    e_time = max((abs(a[0] - b[0]) for a, b in zip(ev, evr, strict=True)), default=0.0)
    got, want = on_grid(t, X, dt), on_grid(tr, Xr, dt)
    near = np.array([e[0] for e in evr])
    e_q = 0.0
    for k, xr in want.items():
        if k in got and (len(near) == 0 or np.min(np.abs(near - k * dt)) > 2 * dt):
            e_q = max(e_q, abs(got[k][0] - xr[0]))
    return e_time, e_q


def interpolate(points, target):
    """Time at event error ``target`` along a curve [(error, time)], log-log, or None
    when the curve does not bracket it."""
    pts = sorted((e, t) for e, t in points if math.isfinite(e) and e > 0)
    for (e0, t0), (e1, t1) in itertools.pairwise(pts):
        if e0 <= target <= e1:
            if e1 == e0:
                return min(t0, t1)
            w = (math.log(target) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(t0) + w * (math.log(t1) - math.log(t0)))
    return None


def _apfc_runner(sc, rtol, stats, jit):
    sim = Simulator("single_link", "adaptive", rtol=rtol, atol=rtol * 1e-2, dt=sc.dt, jit=True if jit else None)

    def run():
        r = sim.run(sc.duration)
        stats.append((r.stats["wall_time"], r.stats["cvodes_time"]))
        assert r.theta_hat is not None  # the adaptive law's
        X = np.column_stack([r.q, r.qdot, r.int_F_err, r.theta_hat])
        return r.t, X, [(e.t, e.kind) for e in r.events]

    run()  # the first run builds the integrators,
    run()  # the second (the default's first run again) compiles them: neither is timed
    stats.clear()
    return run


def measure(sc, runs, max_seconds, quick=False):
    """{method: {rtol: dict(time, times, event_error, q_error, cvodes)}} and the reference."""
    ref = reference(sc)
    methods = {APFC: None, APFC_JIT: None, **peers.PEERS}
    ladders: dict[str, tuple[float, ...]] = {m: LADDER[1:] if m in OURS else LADDER for m in methods}
    if quick:
        ladders = {m: lad[2:4] for m, lad in ladders.items()}
    sc.functions("numba")  # compile outside the timing
    runners: dict = {}
    results: dict[str, dict] = {}
    apfc_stats: dict[tuple[str, float], list] = {}
    def peer_runner(solve, rtol):
        return lambda: solve(sc, rtol, rtol * 1e-2)

    for m, solve in methods.items():
        results[m] = {}
        for rtol in ladders[m]:
            if m in OURS:
                apfc_stats[m, rtol] = []
                runners[m, rtol] = _apfc_runner(sc, rtol, apfc_stats[m, rtol], m == APFC_JIT)
            else:
                runners[m, rtol] = peer_runner(solve, rtol)
    skipped = set()
    for m in methods:  # warm-up, untimed: first calls of a library set things up
        runners[m, ladders[m][0]]()
    for rnd in range(runs):
        print(f"round {rnd + 1}/{runs}", flush=True)
        for (m, rtol), run in runners.items():
            if (m, rtol) in skipped:
                continue
            start = time.perf_counter()
            try:
                out = run()
            except RuntimeError as err:
                print(f"  {m}, rtol {rtol:g}: failed ({err})")
                skipped.add((m, rtol))
                continue
            elapsed = time.perf_counter() - start
            res = results[m].setdefault(rtol, {"times": []})
            res["times"].append(elapsed)
            if "event_error" not in res:
                res["event_error"], res["q_error"] = errors(out, ref, sc.dt)
            # tighter rungs would take longer still, or buy accuracy no target needs
            if rnd == 0 and (elapsed > max_seconds or res["event_error"] < min(TARGETS) / 3):
                skipped.update((m, r) for r in ladders[m] if r < rtol)
    for m, rows in results.items():
        for rtol, res in rows.items():
            res["time"] = statistics.median(res["times"])
            if m in OURS and apfc_stats[m, rtol]:
                wall, cv = zip(*apfc_stats[m, rtol], strict=True)
                res["cvodes"] = statistics.median(cv) / statistics.median(wall)
    return results, ref


def report(results, ref, out: Path) -> list[str]:
    """The table, the equal-accuracy ratios and the PNG; returns the printed lines."""
    lines = [f"reference: scipy DOP853 at rtol {REFERENCE_RTOL:g}, {len(ref[2])} events", "",
             f"{'method':<44}{'rtol':>8}{'median time':>13}{'event error':>13}{'max |dq|':>11}"]
    for m, rows in results.items():
        for rtol, res in sorted(rows.items(), reverse=True):
            cells = f"{1e3 * res['time']:>10.1f} ms{res['event_error']:>13.1e}{res['q_error']:>11.1e}"
            lines.append(f"{m:<44}{rtol:>8.0e}{cells}")
    lines.append("")
    curves = {m: [(res["event_error"], res["time"]) for res in rows.values()] for m, rows in results.items()}
    at = {m: {tg: interpolate(c, tg) for tg in TARGETS} for m, c in curves.items()}
    ours = [m for m in OURS if m in results]
    short = {APFC: "apfc", APFC_JIT: "apfc --jit"}
    head = "".join(f"{f'{short[o]} @ {tg:g} s':>22}" for o in ours for tg in TARGETS)
    lines.append(f"{'speed-up at equal event-time error':<44}{head}")
    for m in results:
        if m in OURS:
            continue
        cells = ""
        for o in ours:
            for tg in TARGETS:
                a, p = at[o][tg], at[m][tg]
                cells += f"{(f'{p / a:.1f}x' if a and p else 'n/a'):>22}"
        lines.append(f"{m:<44}{cells}")
    lines.append("")
    for o in ours:
        ratio = ", ".join(f"{1 / res['cvodes']:.2f} (rtol {rtol:g})"
                          for rtol, res in sorted(results[o].items(), reverse=True) if res.get("cvodes"))
        lines.append(f"{o}: total time / time inside CVODES: {ratio}")
    png = _plot(curves, out / "work_precision.png")
    lines.append(f"wrote {png}")
    return lines


def _plot(curves, path):
    from apfc import plot
    from apfc.canvas import figure

    fig, (ax,) = figure(height=4.5)
    for m, curve in curves.items():
        pts = sorted((e, t) for e, t in curve if math.isfinite(e))
        if pts:
            ax.loglog([e for e, _ in pts], [1e3 * t for _, t in pts], "o-", lw=1.8 if m in OURS else 1.0, label=m)
    for tg in TARGETS:
        ax.axvline(tg, color="0.6", ls=":", lw=0.8)
    ax.set_xlabel("max event-time error [s] (against DOP853 at rtol 1e-13)")
    ax.set_ylabel("median time per 40 s run [ms]")
    ax.set_title("Work-precision: the paper's adaptive run (25 events)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return plot.save(fig, path)


def main(runs: int = 3, duration: float = 40.0, out: str | Path = "bench", quick: bool = False,
         max_seconds: float = 20.0) -> int:
    missing = [m for m in ("scipy", "numba", "sksundae") if importlib.util.find_spec(m) is None]
    if missing:
        print(f"apfc bench needs {', '.join(missing)} (the benchmark's peers): "
              "pip install -e '.[bench]'", file=sys.stderr)
        return 2
    sc = peers.Scenario(duration=duration)
    print(f"the paper's adaptive run, {duration:g} s, dt {sc.dt:g} s; medians of {runs} interleaved runs", flush=True)
    results, ref = measure(sc, runs, max_seconds, quick)
    for line in report(results, ref, Path(out)):
        print(line)
    return 0
