"""The gains benchmark: runs per minute of a grid over the adaptive law's gains (one
tunable Simulator) against a grid of the same size over the model's parameters
(``apfc bench --sweep --gains``; no extra needed)."""

from __future__ import annotations

import time
from pathlib import Path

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
    grids: dict[tuple[str, int], dict] = {}
    result = {"duration": duration, "grids": grids}
    for label, texts in (("Gamma x K_i", GAINS_AXES), ("m x d", MASS_AXES)):
        axes = [study.parse_grid(t.format(n=n)) for t in texts]
        for w in workers:
            path = out / f"gains_{len(grids)}_{w}.csv"
            path.unlink(missing_ok=True)
            sc = Scenario()
            sc.update({"controller": "adaptive", "duration": float(duration)}, lambda k: k)
            t0 = time.perf_counter()
            rows = study.run(sc, axes, path, workers=w, progress=False)
            wall = time.perf_counter() - t0
            grids[label, w] = {"runs": len(rows), "wall_s": wall, "runs_per_min": len(rows) / wall * 60.0,
                                         "failed": sum(r["status"] != "ok" for r in rows)}
    return result


def print_gains_benchmark(res: dict) -> None:
    """The table ``apfc bench --sweep --gains`` prints."""
    print(f"a grid over the law's gains against one over the model's parameters (adaptive law, "
          f"{res['duration']:g} s each; wall time of the whole study):")
    g = res["grids"]
    for (label, w), r in g.items():
        other = g.get(("m x d", w))
        ratio = ""
        if label != "m x d" and other:
            ratio = f"  {r['runs_per_min'] / other['runs_per_min']:.2f}x the m x d grid"
        workers = f"{w} worker{'s' if w > 1 else ' '}"
        print(f"  {label:<12} {workers} {r['runs_per_min']:9.1f} runs/min  ({r['runs']} runs in "
              f"{r['wall_s']:.1f} s, {r['failed']} failed){ratio}")
