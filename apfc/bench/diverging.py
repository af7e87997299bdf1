"""The diverging benchmark: wall time to its failure of a run that diverges against its
damped twin, which succeeds (``apfc bench --diverging``; no extra needed)."""

from __future__ import annotations

import statistics
import time


def diverging_benchmark(runs: int = 3, duration: float = 40.0) -> dict:
    """Wall time to its failure of the adaptive run with an undamped sensor (k_s = 1e6
    N/m, b_s = 0: no integral law is stable) against its damped twin (b_s = 1000 N s/m,
    a success), ``runs`` interleaved repetitions, each a new Simulator (as a CLI run
    builds one); medians and their ratio. The target of issue 19: at most 3x."""
    from apfc.simulate import SimulationError, Simulator

    times: dict[str, list[float]] = {"undamped (fails)": [], "damped (succeeds)": []}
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
