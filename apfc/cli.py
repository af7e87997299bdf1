"""The ``apfc`` command: derive, simulate, reproduce, bench."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path


def _derive(argv) -> int:
    # The derive step is the only part of the command that needs SymPy.
    from derive.cli import main

    return main(argv)


def _simulate(args) -> int:
    from apfc.simulate import SimulationError, Simulator

    try:
        sim = Simulator(args.model, args.controller, rtol=args.rtol, atol=args.atol, dt=args.dt, jit=args.jit)
        result = sim.run(args.duration, q0=args.q0, progress=args.progress)
    except SimulationError as err:
        if err.result is not None:
            csv, events = err.result.to_csv(args.out)
            print(f"wrote partial results up to t={err.t:.6g} s to {csv} and {events}", file=sys.stderr)
        print(f"apfc simulate: error: {err}", file=sys.stderr)
        return 1
    except (ValueError, FileNotFoundError, KeyError) as err:
        print(f"apfc simulate: error: {err}", file=sys.stderr)
        return 2
    csv, events = result.to_csv(args.out)
    if args.plot:
        _plots(result, Path(args.out))
    s = result.summary()
    print(f"{args.controller}: {len(result.t)} rows, {s['contacts']} contact(s), final F - F_d = "
          f"{-s['final_force_error']:.3g}; wrote {csv} and {events}")
    return 0


def _plots(result, csv: Path) -> None:
    from apfc import plot

    name = f"{result.model}, {result.controller} control"
    figs = {"force": plot.force_figure(result, f"{name}: applied and desired force", zoom=5.0),
            "angle": plot.angle_figure(result, f"{name}: angular position q")}
    if result.theta_hat is not None:
        figs["parameters"] = plot.parameters_figure(result, f"{name}: parameter estimates")
    for kind, fig in figs.items():
        print(f"wrote {plot.save(fig, csv.with_name(f'{csv.stem}.{kind}.png'))}")


def _reproduce(args) -> int:
    from apfc.reproduce import reproduce

    return reproduce(Path(args.out), duration=args.duration)


def _bench(args) -> int:
    from apfc.bench import main

    if args.runs < 1 or not (math.isfinite(args.duration) and args.duration > 0):
        print("apfc bench: error: --runs must be >= 1 and --duration positive and finite", file=sys.stderr)
        return 2
    return main(runs=args.runs, duration=args.duration, out=args.out, quick=args.quick)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "derive":
        return _derive(argv[1:])
    ap = argparse.ArgumentParser(prog="apfc", description="Adaptive pure force control toolkit.")
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("derive", help="derive regressors and write generated/ (see apfc derive -h)")
    sim = sub.add_parser("simulate", help="simulate one controller and write a CSV")
    sim.add_argument("--controller", required=True, choices=["pi", "nonadaptive", "adaptive"])
    sim.add_argument("--model", default="single_link", help="built-in name or path of a generated .py")
    sim.add_argument("--duration", type=float, default=40.0, help="seconds (default 40)")
    sim.add_argument("--q0", type=float, default=0.0, help="initial joint angle, rad (default 0)")
    sim.add_argument("--dt", type=float, default=0.01, help="output interval, s (default 0.01)")
    sim.add_argument("--rtol", type=float, default=1e-10, help="CVODES relative tolerance (default 1e-10)")
    sim.add_argument("--atol", type=float, default=1e-11, help="CVODES absolute tolerance (default 1e-11)")
    sim.add_argument("--out", required=True, help="CSV path; events go to <stem>.events.csv")
    sim.add_argument("--progress", action="store_true", help="print progress to stderr")
    sim.add_argument("--jit", action="store_true",
                     help="compile the model to C first (needs a C compiler; cached; pays for long runs)")
    sim.add_argument("--plot", action="store_true",
                     help="also draw <stem>.force.png, <stem>.angle.png (and .parameters.png)")
    rep = sub.add_parser("reproduce", help="redraw the paper's figures 3-6 and print a summary")
    rep.add_argument("--out", default="out", help="folder for the PNG figures (default out/)")
    rep.add_argument("--duration", type=float, default=40.0, help="seconds (default 40)")
    bench = sub.add_parser("bench", help="work-precision benchmark against scipy and SUNDIALS (needs the bench extra)")
    bench.add_argument("--runs", type=int, default=3, help="interleaved timed runs of each (default 3)")
    bench.add_argument("--duration", type=float, default=40.0, help="seconds (default 40)")
    bench.add_argument("--out", default="bench", help="folder for work_precision.png (default bench/)")
    bench.add_argument("--quick", action="store_true", help="two tolerances per method only")
    args = ap.parse_args(argv)
    return {"simulate": _simulate, "reproduce": _reproduce, "bench": _bench}[args.command](args)


if __name__ == "__main__":
    raise SystemExit(main())
