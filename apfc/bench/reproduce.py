"""The reproduce benchmark: ``apfc reproduce``, the main job, timed by part (each paper
run with its CVODES statistics, and the figures) (``apfc bench --reproduce``; no extra needed)."""

from __future__ import annotations

import statistics
import time
from pathlib import Path


def reproduce_benchmark(runs: int = 1, duration: float = 40.0) -> dict:
    """The main job, ``apfc reproduce``, timed by part: each paper run (Simulator built,
    then run) with its CVODES steps, Jacobian evaluations and time per step, and the
    figures; ``runs`` repetitions in this process (the first also pays the imports and
    matplotlib's start), medians. The target of issue 19: within 30 s of wall time."""
    import tempfile

    from apfc import reproduce

    parts: dict[str, list[float]] = {"pi": [], "adaptive": [], "figures": []}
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
