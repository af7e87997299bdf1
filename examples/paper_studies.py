"""Two studies of the paper's adaptive law, through the Python API (``apfc.sweep``).

1. A map over the adaptation gain of the wall's stiffness group (d*delta*k/m, the
   paper: 1000) and the integral force gain K_i (the paper: 800): where does the law
   settle within the run, and how fast?
2. A Monte Carlo: every unknown parameter (d, m_r, m, b, k, L_m, L_r) drawn uniformly
   within +-30 % of its value, the law's gains held at the paper's.

Each writes <out>/<name>.csv (resumable: run again to finish an interrupted study) and
<out>/<name>.png, and prints a summary. The same studies from the command line:

    apfc sweep --controller adaptive --stop-outside-range --grid "gamma.d*delta*k/m=log:100:10000:5" \\
        --grid "K_i=log:100:1600:5" --out map.csv --plot
    apfc sweep --controller adaptive --stop-outside-range --random "set.d=uniform(14,26)" ... \\
        --samples 200 --seed 1 --out monte_carlo.csv --plot

Usage: python examples/paper_studies.py [OUT] [--quick]   (default: out/studies; --quick: a few runs of each)
"""

import argparse
import time
from pathlib import Path

import apfc
from apfc.model import load
from apfc.plot import save, study_figure
from apfc.study import parse_grid, parse_random


def main(out: Path, quick: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    duration = 10.0 if quick else 40.0
    # a run whose link leaves the mechanism's operating range (the wall beyond reach) stops
    # there, in milliseconds, instead of integrating a model no one vouched for
    base = {"controller": "adaptive", "duration": duration, "stop_outside_range": True}
    workers = 1 if quick else 2
    n = 2 if quick else 5
    grid = [f"gamma.d*delta*k/m=log:100:10000:{n}", f"K_i=log:100:1600:{n}"]
    t0 = time.perf_counter()
    rows = apfc.sweep(base, grid=grid, out=out / "map.csv", workers=workers)
    wall = time.perf_counter() - t0
    print(_summary("Gamma x K_i map", rows, wall))
    print(f"wrote {save(study_figure(rows, [parse_grid(g) for g in grid], 'adaptive'), out / 'map.png')}")

    defaults = load("single_link").defaults
    unknown = ("d", "m_r", "m", "b", "k", "L_m", "L_r")
    random = [f"set.{p}=uniform({0.7 * defaults[p]:.6g},{1.3 * defaults[p]:.6g})" for p in unknown]
    samples = 4 if quick else 200
    t0 = time.perf_counter()
    rows = apfc.sweep(base, random=random, samples=samples, seed=1, out=out / "monte_carlo.csv", workers=workers)
    wall = time.perf_counter() - t0
    print(_summary("Monte Carlo, +-30 % in every unknown parameter", rows, wall))
    print(f"wrote {save(study_figure(rows, [parse_random(r) for r in random], 'adaptive'), out / 'monte_carlo.png')}")


def _summary(title, rows, wall) -> str:
    ok = [r for r in rows if r["status"] == "ok"]
    settled = [r["settling_time"] for r in ok if r["settling_time"] is not None]
    median = sorted(settled)[len(settled) // 2] if settled else None
    return (f"{title}: {len(rows)} runs in {wall:.1f} s ({len(rows) / wall * 60:.0f} runs/min), "
            f"{len(rows) - len(ok)} failed, {len(settled)} settled"
            + (f" (median {median:.3g} s)" if median is not None else ""))


if __name__ == "__main__":
    cli = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    cli.add_argument("out", nargs="?", type=Path, default=Path("out/studies"),
                     help="the folder of map.csv, map.png, monte_carlo.csv and monte_carlo.png "
                          "(default: out/studies; out/ is git-ignored)")
    cli.add_argument("--quick", action="store_true", help="a few runs of each study, 10 s each")
    args = cli.parse_args()
    main(args.out, args.quick)
