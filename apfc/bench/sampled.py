"""The sampled benchmark: wall time of the paper's run sampled at each rate against the
continuous run (``apfc bench --sampled``; no extra needed)."""

from __future__ import annotations

import statistics
import time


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
    times: dict[str, list[float]] = {k: [] for k in sims}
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
