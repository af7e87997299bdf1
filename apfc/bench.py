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

Also here, needing no extra: the cost of one control step (``apfc bench --control-step``,
``step_benchmark``), the generated C timed in C against CasADi's two ways of calling it.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from apfc import peers
from apfc.simulate import Simulator, with_default_gains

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
        return data["t"], data["X"], list(zip(data["event_t"].tolist(), data["event_kind"].tolist()))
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
    e_time = max((abs(a[0] - b[0]) for a, b in zip(ev, evr)), default=0.0)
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
    for (e0, t0), (e1, t1) in zip(pts, pts[1:]):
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
    ladders = {m: LADDER[1:] if m in OURS else LADDER for m in methods}
    if quick:
        ladders = {m: lad[2:4] for m, lad in ladders.items()}
    sc.functions("numba")  # compile outside the timing
    runners, results, apfc_stats = {}, {}, {}
    for m in methods:
        results[m] = {}
        for rtol in ladders[m]:
            if m in OURS:
                apfc_stats[m, rtol] = []
                runners[m, rtol] = _apfc_runner(sc, rtol, apfc_stats[m, rtol], m == APFC_JIT)
            else:
                runners[m, rtol] = (lambda f, r: lambda: f(sc, r, r * 1e-2))(methods[m], rtol)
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
    for m in results:
        for rtol, res in results[m].items():
            res["time"] = statistics.median(res["times"])
            if m in OURS and apfc_stats[m, rtol]:
                wall, cv = zip(*apfc_stats[m, rtol])
                res["cvodes"] = statistics.median(cv) / statistics.median(wall)
    return results, ref


def report(results, ref, out: Path) -> list[str]:
    """The table, the equal-accuracy ratios and the PNG; returns the printed lines."""
    lines = [f"reference: scipy DOP853 at rtol {REFERENCE_RTOL:g}, {len(ref[2])} events", "",
             f"{'method':<44}{'rtol':>8}{'median time':>13}{'event error':>13}{'max |dq|':>11}"]
    for m, rows in results.items():
        for rtol, res in sorted(rows.items(), reverse=True):
            lines.append(f"{m:<44}{rtol:>8.0e}{1e3 * res['time']:>10.1f} ms{res['event_error']:>13.1e}{res['q_error']:>11.1e}")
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

    fig, (ax,) = plot._figure(height=4.5)
    for m, pts in curves.items():
        pts = sorted((e, t) for e, t in pts if math.isfinite(e))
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


# -- studies: runs per minute ----------------------------------------------------------------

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
    result = {"n_runs": n_runs, "duration": duration, "workers": {}}
    for w in workers:
        path = out / f"sweep_{w}_workers.csv"
        path.unlink(missing_ok=True)
        sc = Scenario()
        sc.update(base, lambda k: k)
        t0 = time.perf_counter()
        rows = study.run(sc, axes, path, samples=n_runs, seed=0, workers=w, progress=False)
        wall = time.perf_counter() - t0
        result["workers"][w] = {"wall_s": wall, "runs_per_min": n_runs / wall * 60.0,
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
        return max(abs(a - b[0]) for a, b in zip(events, ref)) if ref else 0.0
    result["event_error"] = {"apfc": event_error([e.t for e in ours]), "scipy": event_error([e[0] for e in loop])}
    return result


GAINS_AXES = ("gamma.d/m=5:20:{n}", "K_i=400:1200:{n}")  # n x n laws: gains of each run (tunable)
MASS_AXES = ("set.m=4:6:{n}", "set.d=18:22:{n}")  # n x n runs of one law: one Simulator


def gains_benchmark(duration: float = 40.0, workers=(1, 2), out: str | Path = "bench", n: int = 10) -> dict:
    """Runs per minute of a Gamma x K_i grid (``GAINS_AXES``: n x n adaptive laws, one
    Simulator whose gains are parameters, ``tunable``) against a grid of the same size
    over model parameters (``MASS_AXES``: one Simulator for all), ``duration`` s each, with
    each number of local workers (wall time of the whole study). Issue 19, item 5: the
    first was 0.71x-0.75x the second with a Simulator per law."""
    from apfc import study
    from apfc.scenario import Scenario

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = {"duration": duration, "grids": {}}
    for label, texts in (("Gamma x K_i", GAINS_AXES), ("m x d", MASS_AXES)):
        axes = [study.parse_grid(t.format(n=n)) for t in texts]
        for w in workers:
            path = out / f"gains_{len(result['grids'])}_{w}.csv"
            path.unlink(missing_ok=True)
            sc = Scenario()
            sc.update({"controller": "adaptive", "duration": float(duration)}, lambda k: k)
            t0 = time.perf_counter()
            rows = study.run(sc, axes, path, workers=w, progress=False)
            wall = time.perf_counter() - t0
            result["grids"][label, w] = {"runs": len(rows), "wall_s": wall, "runs_per_min": len(rows) / wall * 60.0,
                                         "failed": sum(r["status"] != "ok" for r in rows)}
    return result


def print_gains_benchmark(res: dict) -> None:
    """The table ``apfc bench --sweep --gains`` prints."""
    print(f"a grid over the law's gains against one over the model's parameters (adaptive law, "
          f"{res['duration']:g} s each; wall time of the whole study):")
    g = res["grids"]
    for (label, w), r in g.items():
        other = g.get(("m x d", w))
        ratio = f"  {r['runs_per_min'] / other['runs_per_min']:.2f}x the m x d grid" if label != "m x d" and other else ""
        print(f"  {label:<12} {w} worker{'s' if w > 1 else ' '} {r['runs_per_min']:9.1f} runs/min  ({r['runs']} runs in "
              f"{r['wall_s']:.1f} s, {r['failed']} failed){ratio}")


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


# -- the control step ------------------------------------------------------------------------

def step_benchmark(model: str = "single_link", controller: str = "adaptive", calls: int = 1_000_000,
                   repeats: int = 5) -> dict:
    """Nanoseconds per control step, median of ``repeats``, three ways in one process:
    the generated C compiled with -O2 and timed in C over ``calls`` steps; the CasADi
    Function through its buffer interface (preallocated arrays, no conversions); a plain
    call with numpy arguments. None for the C timing where no C compiler is found."""
    import re
    import subprocess
    import tempfile

    from apfc import jit
    from apfc.cvodes import Buffered
    from apfc.model import load
    from apfc.step import control_step, generate

    model = load(model)
    f = control_step(model, with_default_gains(model, controller))
    inputs = [np.full(f.numel_in(i), 0.1) for i in range(f.n_in())]
    inputs[3][:] = 2.0  # F_d
    inputs[5][:] = 1e-3  # h
    out = {"model": model.name, "controller": f.controller.name, "c_ns": None}
    cc = jit.compiler()
    if cc:
        with tempfile.TemporaryDirectory() as tmp:
            paths = generate(model, f.controller, tmp)
            exe = Path(tmp) / "loop"
            subprocess.run([cc, "-O2", str(paths[3]), str(paths[0]), "-lm", "-o", str(exe)], check=True,
                           capture_output=True)
            runs = []
            for _ in range(repeats):
                text = subprocess.run([str(exe), str(calls)], capture_output=True, text=True, check=True).stdout
                runs.append(float(re.search(r"([0-9.]+) ns CPU per step", text).group(1)))
            out["c_ns"] = statistics.median(runs)
    B = Buffered(f)
    for a, v in zip(B.args, inputs):
        a[:] = v.reshape(a.shape)
    n_buf, n_plain = max(1000, calls // 10), max(100, calls // 100)
    buf, plain = [], []
    for _ in range(repeats):  # interleaved
        t0 = time.perf_counter()
        for _ in range(n_buf):
            B()
        buf.append((time.perf_counter() - t0) / n_buf * 1e9)
        t0 = time.perf_counter()
        for _ in range(n_plain):
            f(*inputs)
        plain.append((time.perf_counter() - t0) / n_plain * 1e9)
    out["buffer_ns"], out["plain_ns"] = statistics.median(buf), statistics.median(plain)
    return out


def print_step_benchmark(results: dict) -> None:
    """The table ``apfc bench --control-step`` prints."""
    c = results["c_ns"]
    print(f"control step of {results['controller']} on {results['model']} (median ns per step):")
    rows = [("compiled C (timed in C)", c), ("CasADi, buffer interface", results["buffer_ns"]),
            ("CasADi, plain call", results["plain_ns"])]
    for label, v in rows:
        if v is None:
            print(f"  {label:<28}  no C compiler found")
            continue
        ratio = f"  {v / c:8.1f}x the C step" if c else ""
        print(f"  {label:<28}{v:10.1f} ns{ratio}")


def sampled_benchmark(duration: float = 40.0, rates=(1000.0, 10000.0), runs: int = 3,
                      controller: str = "adaptive") -> dict:
    """Wall time of the paper's run under ``controller`` continuous and sampled at each
    of ``rates``, ``runs`` interleaved repetitions each in this process (Simulators built
    once, outside the timing); medians and the sampled/continuous ratios. The target of
    issue 19: a 40 s run at 10 kHz in at most 5x the continuous run's time."""
    from apfc.controllers import Sampled, make
    from apfc.simulate import Simulator

    sims = {"continuous": Simulator("single_link", controller)}
    sims.update({f"{r:g} Hz": Simulator("single_link", Sampled(make(controller), r)) for r in rates})
    for sim in sims.values():
        sim.run(min(duration, 0.1))  # functions built and cached,
        sim.run(min(duration, 0.1))  # and compiled from the second run (the default): neither timed
    times = {k: [] for k in sims}
    for _ in range(runs):
        for name, sim in sims.items():
            t0 = time.perf_counter()
            sim.run(duration)
            times[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"controller": controller, "duration": duration, "runs": runs, "median_s": med,
            "ratio": {k: v / med["continuous"] for k, v in med.items()}}


def print_sampled_benchmark(res: dict) -> None:
    """The table ``apfc bench --sampled`` prints."""
    print(f"{res['controller']} on single_link, {res['duration']:g} s, median of {res['runs']} interleaved runs:")
    for name, s in res["median_s"].items():
        print(f"  {name:<12}{s:9.3f} s  {res['ratio'][name]:8.1f}x the continuous run")


def diverging_benchmark(runs: int = 3, duration: float = 40.0) -> dict:
    """Wall time to its failure of the adaptive run with an undamped sensor (k_s = 1e6
    N/m, b_s = 0: no integral law is stable) against its damped twin (b_s = 1000 N s/m,
    a success), ``runs`` interleaved repetitions, each a new Simulator (as a CLI run
    builds one); medians and their ratio. The target of issue 19: at most 3x."""
    from apfc.simulate import SimulationError, Simulator

    times = {"undamped (fails)": [], "damped (succeeds)": []}
    outcome = {}
    for _ in range(runs):
        for name, b in (("undamped (fails)", 0.0), ("damped (succeeds)", 1000.0)):
            t0 = time.perf_counter()
            try:
                Simulator("single_link", "adaptive", sensor=(1e6, b)).run(duration, progress=False)
                outcome[name] = "ok"
            except SimulationError as err:
                outcome[name] = str(err).split(";")[0][:100]
            times[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"median_s": med, "outcome": outcome, "runs": runs,
            "ratio": med["undamped (fails)"] / med["damped (succeeds)"]}


def print_diverging_benchmark(res: dict) -> None:
    """The table ``apfc bench --diverging`` prints."""
    print(f"adaptive law on single_link with a sensor of 1e6 N/m, median of {res['runs']} interleaved runs:")
    for name, s in res["median_s"].items():
        print(f"  {name:<20}{s:9.3f} s  {res['outcome'][name]}")
    print(f"  ratio failing / succeeding: {res['ratio']:.1f}x")


def reproduce_benchmark(runs: int = 1, duration: float = 40.0) -> dict:
    """The main job, ``apfc reproduce``, timed by part: each paper run (Simulator built,
    then run) with its CVODES steps, Jacobian evaluations and time per step, and the
    figures; ``runs`` repetitions in this process (the first also pays the imports and
    matplotlib's start), medians. The target of issue 19: within 30 s of wall time."""
    import tempfile

    from apfc import reproduce

    parts = {"pi": [], "adaptive": [], "figures": []}
    stats = {}
    for _ in range(runs):
        results = {}
        for name in ("pi", "adaptive"):
            t0 = time.perf_counter()
            sim = reproduce.paper_simulator(name)
            t1 = time.perf_counter()
            results[name] = r = sim.run(duration, progress=False)
            parts[name].append(time.perf_counter() - t0)
            stats[name] = {"build_s": t1 - t0, "steps": r.stats["cvodes_steps"],
                           "jacobian_evals": r.stats["cvodes_jacobian_evals"], "cvodes_s": r.stats["cvodes_time"],
                           "events": len(r.events), "contacts": r.summary()["contacts"]}
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            reproduce.draw(results, Path(tmp))
            parts["figures"].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in parts.items()}
    for s in stats.values():
        s["us_per_step"] = 1e6 * s["cvodes_s"] / max(s["steps"], 1)
    return {"duration": duration, "runs": runs, "median_s": med, "total_s": sum(med.values()), "stats": stats}


def print_reproduce_benchmark(res: dict) -> None:
    """The table ``apfc bench --reproduce`` prints."""
    st, med = res["stats"], res["median_s"]
    ref = st["adaptive"]["us_per_step"]
    print(f"apfc reproduce, by part ({res['duration']:g} s runs, median of {res['runs']}):")
    print(f"  {'part':<10}{'wall':>9}{'steps':>11}{'jac evals':>11}{'us/step':>9}{'vs adaptive':>13}{'contacts':>10}")
    for name in ("pi", "adaptive"):
        s = st[name]
        print(f"  {name:<10}{med[name]:8.2f}s{s['steps']:>11}{s['jacobian_evals']:>11}{s['us_per_step']:9.2f}"
              f"{s['us_per_step'] / ref:12.2f}x{s['contacts']:>10}")
    print(f"  {'figures':<10}{med['figures']:8.2f}s")
    print(f"  {'total':<10}{res['total_s']:8.2f}s  (plus the imports and the start of a new process)")
