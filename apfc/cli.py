"""The ``apfc`` command: derive, simulate, reproduce, bench."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path


def _derive(argv) -> int:
    # The derive step is the only part of the command that needs SymPy.
    from derive.cli import run

    code, written = run(argv)
    for path in written:  # the user's own mechanisms: their groups and gains
        try:
            _groups(path)
        except ValueError as err:
            print(f"apfc derive: note: {path.name}: {err}", file=sys.stderr)
    return code


def _groups(path: Path) -> None:
    """Print a generated model's parameter groups, values at the defaults and gains (the
    file's, or apfc.gains' default), and a [gamma] table to paste into the file."""
    import itertools

    import numpy as np

    from apfc.model import load
    from apfc.simulate import default_gains

    model = load(str(path))
    p = model.params()
    values = [np.array(model.theta(p, list(c))).ravel()
              for c in itertools.product((0.0, 1.0), repeat=len(model.switches))]
    rule = {} if all(n in model.gamma for n in model.theta_names) else default_gains(model)
    print(f"{model.name}: {len(model.theta_names)} parameter groups")
    width = max(len(n) for n in model.theta_names) + 2
    print(f"  {'group':<{width}}{'switches':<10}{'value at defaults':>20}  gain")
    table = []
    for i, (name, switched) in enumerate(zip(model.theta_names, model.theta_switched)):
        v = values[-1][i]
        off = values[0][i]
        value = f"{v:.6g}" + (f" ({off:.6g} off)" if switched and off != v else "")
        g, src = (model.gamma[name], "file") if name in model.gamma else (rule[name], "default rule")
        print(f"  {name:<{width}}{'yes' if switched else 'no':<10}{value:>20}  {g:.4g} ({src})")
        table.append(f'"{name}" = {g:.4g}')
    if rule:
        print(f"gains not in the file come from apfc.gains (see README); to fix them, paste into its [gamma]:")
        print("[gamma]\n" + "\n".join(table))


def _pairs(flag, items):
    """NAME=VALUE strings of a repeatable flag as {name: float}; one-line errors."""
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"{flag}: expected NAME=NUMBER, got {item!r}") from None
    return out


def _bounds(flag, items):
    """GROUP=LO:HI strings as {group: (lo, hi)}; an empty side is unbounded (GROUP=0: is >= 0)."""
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        lo, colon, hi = value.partition(":")
        try:
            if not sep or not colon or not name.strip():
                raise ValueError
            pair = (float(lo) if lo.strip() else -math.inf, float(hi) if hi.strip() else math.inf)
        except ValueError:
            raise ValueError(f"{flag}: expected GROUP=LO:HI (a side may be empty), got {item!r}") from None
        if name.strip() in out:
            raise ValueError(f"{flag}: {name.strip()!r} is bounded twice")
        out[name.strip()] = pair
    return out


def _robust_options(args) -> dict:
    """The robust-adaptation flags given, as Adaptive's options (refused for other laws)."""
    robust = {"sigma": args.sigma, "dead_zone": args.dead_zone, "bounds": _bounds("--bound", args.bound) or None}
    robust = {k: v for k, v in robust.items() if v is not None}
    if robust and args.controller != "adaptive":
        flag = {"sigma": "--sigma", "dead_zone": "--dead-zone", "bounds": "--bound"}[next(iter(robust))]
        raise ValueError(f"{flag}: applies to the adaptive law only")
    return robust


def _robust_flags(parser) -> None:
    """--sigma, --dead-zone and --bound (robust adaptation), for simulate and codegen."""
    parser.add_argument("--sigma", type=float, metavar="SIGMA",
                        help="adaptive law: sigma-modification, a leak of the estimates towards theta0 at this "
                             "rate, 1/s (default 0: none)")
    parser.add_argument("--bound", action="append", metavar="GROUP=LO:HI",
                        help="adaptive law: project the estimate of a group onto [LO, HI] (repeatable; a side may "
                             "be empty: GROUP=0: keeps it >= 0)")
    parser.add_argument("--dead-zone", dest="dead_zone", type=float, metavar="N",
                        help="adaptive law: no adaptation while |K_i int F~| <= N, full beyond 2 N (default 0: none)")


def _numbers(flag):
    """argparse type: a number, or comma-separated numbers (one per joint)."""
    def parse(text):
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number or numbers separated by commas, got {text!r}") from None
        return values[0] if len(values) == 1 else values
    parse.__name__ = flag
    return parse


def _force(text: str):
    """--F-d: a number or an expression of t, or n of them separated by ';' (n joints)."""
    def one(part):
        try:
            return float(part)
        except ValueError:
            return part.strip()  # an expression of t
    parts = text.split(";")
    return one(parts[0]) if len(parts) == 1 else [one(v) for v in parts]


def _scenario(args, seed_flag: str = "--seed"):
    """The scenario of ``apfc simulate`` (and ``sweep``, whose noise seed is --noise-seed):
    --scenario FILE, then the flags over it."""
    from apfc.scenario import Scenario

    sc = Scenario.from_file(args.scenario) if args.scenario else Scenario()
    flags = {"model": "--model", "controller": "--controller", "duration": "--duration", "dt": "--dt",
             "rtol": "--rtol", "atol": "--atol", "q0": "--q0", "qdot0": "--qdot0", "F_d": "--F-d",
             "K_i": "--K-i", "K_p": "--K-p", "set": "--set", "gamma": "--gamma", "theta0": "--theta0",
             "rate": "--rate", "noise_F": "--noise-F", "noise_q": "--noise-q", "tau_max": "--tau-max", "seed": seed_flag,
             "sensor_stiffness": "--sensor-stiffness", "sensor_damping": "--sensor-damping",
             "sigma": "--sigma", "dead_zone": "--dead-zone", "bounds": "--bound",
             "stop_outside_range": "--stop-outside-range"}
    dest = {"seed": "seed" if seed_flag == "--seed" else "noise_seed"}
    values = {k: getattr(args, dest.get(k, k)) for k in flags if k not in ("set", "gamma", "theta0", "bounds")}
    values["bounds"] = {k: [v if math.isfinite(v) else None for v in pair]
                        for k, pair in _bounds("--bound", args.bound).items()} or None
    if values["F_d"] is not None:
        values["F_d"] = _force(values["F_d"])
    values["jit"] = True if args.jit else None
    values["stop_outside_range"] = True if args.stop_outside_range else None
    for key in ("set", "gamma", "theta0"):
        values[key] = _pairs(flags[key], getattr(args, key)) or None
    sc.update(values, lambda key: flags.get(key, "--jit"))
    return sc


def _simulate(args) -> int:
    import json

    import numpy as np

    from apfc.files import atomic, check_writable
    from apfc.simulate import SimulationError, SimulationStopped

    if not args.out.strip():
        print("apfc simulate: error: --out: empty path", file=sys.stderr)
        return 2
    out = Path(args.out)
    record = out.with_name(out.stem + ".json")
    try:
        # every output checked before any work: a run is never lost to a bad --out
        outputs = [out, out.with_name(out.stem + ".events.csv"), record]
        if args.plot:
            outputs += [out.with_name(f"{out.stem}.{k}.png") for k in ("force", "motion", "torque", "parameters")]
        check_writable(*outputs)
        sc = _scenario(args)
        sim, run = sc.simulator()
        sim.max_events, sim.max_seconds = args.max_events, args.max_seconds
        if args.max_events < 1 or (args.max_seconds is not None and not args.max_seconds > 0):
            raise ValueError("--max-events must be >= 1 and --max-seconds positive")
    except ValueError as err:
        print(f"apfc simulate: error: {err}", file=sys.stderr)
        return 2
    if sim.default_gains:
        print("default adaptation gains (apfc.gains; give --gamma or [gamma] to override): "
              + ", ".join(f"{n} = {v:.4g}" for n, v in sim.default_gains.items()))
    rate = getattr(sim.controller, "rate", None)
    if rate:  # forward Euler on int F~ is unstable beyond h K_i = 2
        k_i = max(np.atleast_1d(sim.controller.K_i))
        if k_i / rate > 2:
            print(f"apfc simulate: note: h K_i = {k_i / rate:.3g} > 2: the sampled integral of F~ is unstable at "
                  f"{rate:g} Hz (K_i = {k_i:g}); raise --rate above {k_i / 2:g} Hz or lower --K-i", file=sys.stderr)
    try:
        result = sim.run(sc.get("duration"), progress=True if args.progress else None, **run)
        code = 0
    except SimulationError as err:
        stopped = isinstance(err, SimulationStopped)
        message = f"apfc simulate: {'' if stopped else 'error: '}{err}"
        if err.result is None:
            print(message, file=sys.stderr)
            return err.exit_code if stopped else 1
        result, code = err.result, err.exit_code if stopped else 1
    except ValueError as err:
        print(f"apfc simulate: error: {err}", file=sys.stderr)
        return 2
    csv, events = result.to_csv(out)
    with atomic(record) as fh:
        fh.write(json.dumps(sc.record_of(sim, result), indent=2) + "\n")
    if code:  # one line: what stopped the run, and where its rows are
        print(f"{message}; wrote the rows up to t={result.t[-1]:.6g} s to {csv}, {events} and {record}",
              file=sys.stderr)
        return code
    if args.plot:
        _plots(result, out, _sampling(sim.controller, sim.sensor))
    sat, samples = result.stats.get("saturated_samples", 0), result.stats.get("samples", 0)
    if sat:
        print(f"apfc simulate: note: the torque was saturated (--tau-max) at {sat} of {samples} samples "
              f"({100 * sat / max(samples, 1):.0f} %)", file=sys.stderr)
    s = result.summary()
    far = np.max(np.abs(np.atleast_1d(s["final_F_minus_F_d"]))) > max(1.0, float(np.max(np.abs(result.F_d[-1]))))
    if far:  # a completed run of a closed loop that does not hold F near F_d: say so
        hint = sim._sensor_hint().removeprefix("; ") if sim.sensor is not None else ""
        print(f"apfc simulate: note: the run ends far from F_d (|F - F_d| larger than |F_d| and 1 N): the closed "
              f"loop may be unstable{'; ' + hint if hint else ''}", file=sys.stderr)
    settle = "not settled" if s["settling_time"] is None else f"settles at {s['settling_time']:.4g} s"
    err = s["final_F_minus_F_d"]
    err = f"{err:.3g}" if result.n == 1 else "(" + ", ".join(f"{v:.3g}" for v in err) + ")"
    print(f"{sim.controller.name}: {len(result.t)} rows, {s['contacts']} contact(s), final F - F_d = "
          f"{err} N, {settle}; wrote {csv}, {events} and {record}")
    return 0


def _sampling(ctrl, sensor=None) -> str:
    """', 1000 Hz, noise F 0.01 N, |tau| <= 5, sensor 1e+06 N/m, sigma 0.1' (figure titles)."""
    law = getattr(ctrl, "inner", ctrl)
    parts = [f"sensor {sensor.stiffness:g} N/m, {sensor.damping:g} N s/m"] if sensor is not None else []
    parts += [f"sigma {law.sigma:g}"] if getattr(law, "sigma", 0) else []
    parts += [f"bounds on {len(law.bounds)} group(s)"] if getattr(law, "bounds", None) else []
    parts += [f"dead zone {law.dead_zone:g} N"] if getattr(law, "dead_zone", 0) else []
    if not hasattr(ctrl, "rate"):
        return ", " + ", ".join(parts) if parts else ""
    parts = [f"{ctrl.rate:g} Hz"] + parts
    parts += [f"noise F {ctrl.noise_F:g} N"] if ctrl.noise_F else []
    parts += [f"noise q {ctrl.noise_q:g}"] if ctrl.noise_q else []
    parts += [f"|tau| <= {ctrl.tau_max:g}"] if ctrl.tau_max else []
    return ", " + ", ".join(parts)


def _plots(result, csv: Path, sampling: str = "") -> None:
    from apfc import plot

    import textwrap

    name = textwrap.fill(f"{result.model}, {result.controller} control{sampling}", 70)
    figs = {"force": plot.force_figure(result, f"{name}: applied and desired force", zoom=5.0),
            "motion": plot.motion_figure(result, f"{name}: joint q and passive coordinate x"),
            "torque": plot.torque_figure(result, f"{name}: control input")}
    if result.theta_hat is not None:
        figs["parameters"] = plot.parameters_figure(result, f"{name}: parameter estimates")
    for kind, fig in figs.items():
        print(f"wrote {plot.save(fig, csv.with_name(f'{csv.stem}.{kind}.png'))}")


def _reproduce(args) -> int:
    from apfc.files import check_writable
    from apfc.reproduce import reproduce

    out = Path(args.out)
    try:
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise ValueError(f"--duration must be positive and finite, got {args.duration:g}")
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out: {out} is not a folder")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise ValueError(f"--out: cannot create {out}: {err.strerror}") from None
        check_writable(out / "fig3_pi_force.png")
    except ValueError as err:
        print(f"apfc reproduce: error: {err}", file=sys.stderr)
        return 2
    return reproduce(out, duration=args.duration)


def _bench(args) -> int:
    if args.sweep:
        import importlib.util

        if importlib.util.find_spec("scipy") is None:
            print("apfc bench --sweep needs scipy (its baseline): pip install -e '.[bench]'", file=sys.stderr)
            return 2
        from apfc.bench import print_sweep_benchmark, sweep_benchmark

        if not 1 <= args.sweep_runs <= 100_000:
            print("apfc bench: error: --sweep-runs must be in [1, 100000]", file=sys.stderr)
            return 2
        print_sweep_benchmark(sweep_benchmark(args.sweep_runs, args.duration, out=args.out))
        return 0
    if args.sensor:
        from apfc.compliance import convergence, print_convergence

        if args.runs < 1:
            print("apfc bench: error: --runs must be >= 1", file=sys.stderr)
            return 2
        print_convergence(convergence(runs=args.runs))
        return 0
    if args.control_step:
        from apfc.bench import print_step_benchmark, step_benchmark

        if args.runs < 1:
            print("apfc bench: error: --runs must be >= 1", file=sys.stderr)
            return 2
        try:
            robust = _robust_options(args)
            controller = args.controller
            if robust:
                from apfc.controllers import make

                controller = make("adaptive", **robust)
            print_step_benchmark(step_benchmark(args.model, controller, repeats=max(1, args.runs)))
        except (ValueError, KeyError) as err:
            print(f"apfc bench: error: {_flagged(err)}", file=sys.stderr)
            return 2
        return 0
    from apfc.bench import main

    if args.runs < 1 or not (math.isfinite(args.duration) and args.duration > 0):
        print("apfc bench: error: --runs must be >= 1 and --duration positive and finite", file=sys.stderr)
        return 2
    return main(runs=args.runs, duration=args.duration, out=args.out, quick=args.quick)


class _Terminated(KeyboardInterrupt):
    """SIGTERM outside a run: stop like Ctrl-C, with exit status 143."""


def _terminated(signum, frame):
    raise _Terminated


def main(argv=None) -> int:
    """The ``apfc`` command. Ctrl-C or SIGTERM outside a simulation (a run handles them
    itself, keeping its rows) ends it with one line and exit status 130 or 143."""
    import signal

    previous = signal.signal(signal.SIGTERM, _terminated) if argv is None else None
    try:
        return _main(argv)
    except KeyboardInterrupt as err:
        print("apfc: terminated (SIGTERM)" if isinstance(err, _Terminated) else "apfc: interrupted (SIGINT)",
              file=sys.stderr)
        return 143 if isinstance(err, _Terminated) else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage is one ``--help`` away)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# flags whose value may start with '-' (a negative number first): "--q0 -0.5,1" is
# read as "--q0=-0.5,1", not as an unknown option
VALUE_FLAGS = ("--q0", "--qdot0", "--F-d", "--K-i", "--K-p", "--duration", "--dt", "--rtol", "--atol")


def _joined(argv: list[str]) -> list[str]:
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a in VALUE_FLAGS and i + 1 < len(argv) and argv[i + 1][:1] == "-" and argv[i + 1][1:2] in "0123456789.":
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _scenario_flags(sim, seed_flag: str = "--seed") -> None:
    """The flags that set a scenario (simulate and sweep)."""
    sim.add_argument("--scenario", help="a scenario file (.toml) or a run's record (.json)")
    sim.add_argument("--controller", help="pi, nonadaptive or adaptive (required here or in the scenario)")
    sim.add_argument("--model", help="built-in name or path of a generated .py (default single_link)")
    sim.add_argument("--duration", type=float, help="seconds (default 40)")
    sim.add_argument("--q0", type=_numbers("--q0"),
                     help="initial joint position, rad or m (default 0); n joints: Q1,Q2,...")
    sim.add_argument("--qdot0", type=_numbers("--qdot0"),
                     help="initial joint rate, rad/s or m/s (default 0); n joints: V1,V2,...")
    sim.add_argument("--F-d", dest="F_d", metavar="F_D",
                     help="desired force, N: a number or an expression of t such as '2 + 0.5*sin(2*t)' (default: "
                          "the model's [start], else 2); n joints: F1;F2;... (each a number or an expression)")
    sim.add_argument("--K-i", dest="K_i", type=_numbers("--K-i"), metavar="K_I",
                     help="integral force gain, 1/s (default: 800; PI 10); n joints: one, or K1,K2,... (diagonal)")
    sim.add_argument("--K-p", dest="K_p", type=float, metavar="K_P", help="PI proportional gain (default 1)")
    sim.add_argument("--set", action="append", metavar="NAME=VALUE", help="a model parameter (repeatable)")
    sim.add_argument("--gamma", action="append", metavar="GROUP=VALUE",
                     help="adaptation gain of a parameter group, any spelling of it (repeatable; "
                          "groups without one get apfc.gains' default)")
    sim.add_argument("--theta0", action="append", metavar="GROUP=VALUE",
                     help="initial estimate of a parameter group (repeatable; default 0)")
    _robust_flags(sim)
    sim.add_argument("--dt", type=float, help="output interval, s (default 0.01)")
    sim.add_argument("--rtol", type=float, help="CVODES relative tolerance (default 1e-10)")
    sim.add_argument("--atol", type=float, help="CVODES absolute tolerance (default 1e-11)")
    sim.add_argument("--rate", type=float, metavar="HZ",
                     help="run the law at HZ samples per second with a zero-order hold on tau (default: continuous)")
    sim.add_argument("--noise-F", dest="noise_F", type=float, metavar="SIGMA",
                     help="with --rate: Gaussian noise on the measured F, N (default 0)")
    sim.add_argument("--noise-q", dest="noise_q", type=float, metavar="SIGMA",
                     help="with --rate: Gaussian noise on the measured q, rad or m (default 0)")
    sim.add_argument("--tau-max", dest="tau_max", type=float, metavar="TAU", help="with --rate: torque saturation")
    sim.add_argument(seed_flag, dest="seed" if seed_flag == "--seed" else "noise_seed", type=int,
                     help="with --rate: seed of the noise, an integer >= 0 (default 0)")
    sim.add_argument("--sensor-stiffness", dest="sensor_stiffness", type=float, metavar="K_S",
                     help="a compliant force sensor between the end-effector and the mass, N/m (default: rigid); "
                          "the mass's position becomes a state and the contact guards act on it")
    sim.add_argument("--sensor-damping", dest="sensor_damping", type=float, metavar="B_S",
                     help="with --sensor-stiffness: the sensor's damping, N s/m (default 0; an integral force "
                          "law needs enough of it, see the README)")
    sim.add_argument("--jit", action="store_true",
                     help="compile the model to C first (needs a C compiler; cached; pays for long runs)")
    sim.add_argument("--stop-outside-range", dest="stop_outside_range", action="store_true",
                     help="stop a run where q leaves the model's operating range (its file's q_range)")


def _main(argv=None) -> int:
    argv = _joined(list(sys.argv[1:] if argv is None else argv))
    if argv and argv[0] == "derive":
        return _derive(argv[1:])
    from apfc.scenario import KEYS

    ap = Parser(prog="apfc", description="Adaptive pure force control toolkit.")
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("derive", help="derive regressors and write generated/ (see apfc derive -h)")
    sim = sub.add_parser(
        "simulate", help="simulate one controller and write a CSV, its events and a run record",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Simulate one controller on one model. Settings come from --scenario FILE "
                    "(TOML, or the .json a run wrote) and the flags, which override it. Writes "
                    "<stem>.csv, <stem>.events.csv and <stem>.json (every setting in effect, the "
                    "model's SHA-256, the versions: --scenario <stem>.json runs it again). Scenario "
                    f"keys: {', '.join(k for k in KEYS if KEYS[k][0] not in (dict, 'bounds'))}, and the tables "
                    "[set], [gamma], [theta0], [bounds] (GROUP = [lo, hi], inf or null for an open side); "
                    "a model path is relative to the file.",
        epilog="examples:\n"
               "  apfc simulate --controller adaptive --out run.csv --plot\n"
               "  apfc simulate --controller adaptive --F-d '2 + 0.5*sin(2*t)' --duration 20 --out track.csv\n"
               "  apfc simulate --model gen/my.py --controller adaptive --set k=2000 "
               "--gamma 'd*k*delta/m=500' --out my.csv\n"
               "  apfc simulate --scenario run.json --out again.csv\n"
               "A --model PATH.py is a generated module, which is imported (it is Python code): "
               "use only modules you generated.")
    _scenario_flags(sim)
    sim.add_argument("--out", required=True, help="CSV path; also <stem>.events.csv and <stem>.json")
    sim.add_argument("--progress", action="store_true",
                     help="print progress to stderr (default: on a terminal, for runs over 2 s)")
    sim.add_argument("--max-events", dest="max_events", type=int, default=100_000,
                     help="stop (keeping the rows so far) after this many events (default 100000)")
    sim.add_argument("--max-seconds", dest="max_seconds", type=float, default=None,
                     help="stop (keeping the rows so far) after this much wall time, s (default: none)")
    sim.add_argument("--plot", action="store_true",
                     help="also draw <stem>.force.png, .motion.png, .torque.png (and .parameters.png)")
    sw = sub.add_parser(
        "sweep", help="a study: one scenario, axes over its settings, a table of outcomes (and plots)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run a base scenario (the flags of apfc simulate, or --scenario) over axes: every "
                    "combination of the --grid values, times --samples draws of the --random axes. "
                    "Axis names: set.PARAM, gamma.GROUP, K_i, K_p, F_d, q0, qdot0, duration, rtol, atol "
                    "(for n joints q0.I, qdot0.I, F_d.I, K_i.I: component I alone). "
                    "Rows go to --out as runs finish; the same command again resumes (runs already in "
                    "the table are skipped). Gains the base scenario leaves to apfc.gains are computed "
                    "once, at the base scenario, and held for every run.",
        epilog="examples:\n"
               "  apfc sweep --controller adaptive --grid 'gamma.d/m=log:1:100:5' --grid K_i=200:1000:5 "
               "--out map.csv --plot\n"
               "  apfc sweep --controller adaptive --random 'set.m=uniform(3.5,6.5)' --samples 100 --seed 1 "
               "--workers 2 --out mc.csv --plot\n"
               "  apfc sweep ... --scheduler tcp://10.0.0.5:8786   (a dask.distributed scheduler)")
    _scenario_flags(sw, seed_flag="--noise-seed")
    sw.add_argument("--grid", action="append", default=[], metavar="NAME=VALUES",
                    help="V1,V2,..., A:B:N (N linearly spaced) or log:A:B:N (repeatable)")
    sw.add_argument("--random", action="append", default=[], metavar="NAME=DIST",
                    help="uniform(A,B), normal(MU,SIGMA) or loguniform(A,B) (repeatable)")
    sw.add_argument("--samples", type=int, default=1, help="draws of the random axes (default 1)")
    sw.add_argument("--seed", type=int, default=0, help="seed of the random axes (default 0)")
    sw.add_argument("--workers", type=int, default=None,
                    help="local worker processes (default: the number of cores)")
    sw.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this dask.distributed scheduler instead")
    sw.add_argument("--out", required=True, help="the table, CSV (also .parquet when pyarrow is installed)")
    sw.add_argument("--plot", action="store_true", help="also draw <stem>.png (outcomes against the axes)")
    sw.add_argument("--progress", action="store_true", help="progress lines on stderr (default: on a terminal)")
    sw.add_argument("--max-events", dest="max_events", type=int, default=100_000,
                    help="a run that reaches this many events fails (default 100000)")
    sw.add_argument("--max-seconds", dest="max_seconds", type=float, default=600.0,
                    help="a run that takes longer fails, s of wall time (default 600)")
    rep = sub.add_parser("reproduce", help="redraw the paper's figures 3-6 and print a summary")
    rep.add_argument("--out", default="out", help="folder for the PNG figures (default out/)")
    rep.add_argument("--duration", type=float, default=40.0, help="seconds (default 40)")
    bench = sub.add_parser("bench", help="work-precision benchmark against scipy and SUNDIALS (needs the bench extra)")
    bench.add_argument("--runs", type=int, default=3, help="interleaved timed runs of each (default 3)")
    bench.add_argument("--duration", type=float, default=40.0, help="seconds (default 40)")
    bench.add_argument("--out", default="bench", help="folder for work_precision.png (default bench/)")
    bench.add_argument("--quick", action="store_true", help="two tolerances per method only")
    bench.add_argument("--control-step", dest="control_step", action="store_true",
                       help="instead: ns per control step, compiled C against CasADi (needs no extra)")
    bench.add_argument("--sweep", action="store_true",
                       help="instead: runs per minute of a 200-run paper study with 1 and 2 workers, and of a "
                            "plain scipy solve_ivp loop (needs scipy)")
    bench.add_argument("--sweep-runs", dest="sweep_runs", type=int, default=200,
                       help="with --sweep: the study's size (default 200)")
    bench.add_argument("--sensor", action="store_true",
                       help="instead: a compliant sensor against the rigid model, error and time per run against "
                            "k_s = 1e4 ... 1e7 N/m (needs no extra)")
    bench.add_argument("--model", default="single_link", help="with --control-step: the model (default single_link)")
    bench.add_argument("--controller", default="adaptive", choices=["pi", "nonadaptive", "adaptive"],
                       help="with --control-step: the law (default adaptive)")
    _robust_flags(bench)
    cg = sub.add_parser("codegen", help="write one control step of a law as self-contained C (for a fixed-rate loop)")
    cg.add_argument("--model", default="single_link", help="built-in name or path of a generated .py (default single_link)")
    cg.add_argument("--controller", required=True, choices=["pi", "nonadaptive", "adaptive"])
    cg.add_argument("--out", required=True, help="folder for <model>_<controller>_step.c, .h, _apfc.h and _main.c")
    cg.add_argument("--set", action="append", metavar="NAME=VALUE", help="a model parameter (repeatable)")
    cg.add_argument("--K-i", dest="K_i", type=_numbers("--K-i"), metavar="K_I", help="integral force gain")
    cg.add_argument("--K-p", dest="K_p", type=float, metavar="K_P", help="PI proportional gain")
    cg.add_argument("--gamma", action="append", metavar="GROUP=VALUE", help="adaptation gain of a group (repeatable)")
    _robust_flags(cg)
    pl = sub.add_parser("plot", help="redraw a run's figures from the files it wrote (no simulation)",
                        description="Read a run's CSV, its events and (if there) its .json record back and "
                                    "draw the figures `apfc simulate --plot` draws: <stem>.force.png, "
                                    ".motion.png, .torque.png and (adaptive) .parameters.png.")
    pl.add_argument("csv", help="the run's CSV (with <stem>.events.csv and <stem>.json beside it)")
    pl.add_argument("--out", help="folder for the figures (default: the CSV's)")
    pl.add_argument("--model", help="the run's model, where there is no .json record to name it")
    args = ap.parse_args(argv)
    return {"simulate": _simulate, "reproduce": _reproduce, "bench": _bench, "codegen": _codegen,
            "sweep": _sweep, "plot": _plot}[args.command](args)


def _plot(args) -> int:
    from apfc.files import check_writable
    from apfc.result import Result
    from apfc.scenario import Scenario

    path = Path(args.csv)
    out = Path(args.out) if args.out else path.parent
    try:
        if not path.is_file():
            raise ValueError(f"{path}: no such file")
        result = Result.from_csv(path, model=args.model)
        record = path.with_name(path.stem + ".json")
        sampling = ""
        if record.is_file():  # the titles name the sampling, sensor and robust options, as simulate's do
            sim, _ = Scenario.from_file(record).simulator()
            sampling = _sampling(sim.controller, sim.sensor)
        out.mkdir(parents=True, exist_ok=True)
        check_writable(*(out / f"{path.stem}.{k}.png" for k in ("force", "motion", "torque", "parameters")))
    except (ValueError, OSError, UnicodeDecodeError) as err:
        print(f"apfc plot: error: {getattr(err, 'strerror', None) and f'{path}: {err.strerror}' or err}",
              file=sys.stderr)
        return 2
    _plots(result, out / path.name, sampling)
    return 0


def _flagged(err) -> str:
    """An error of a robust option (or a KeyError of a group name) as one line naming its flag."""
    text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
    for key, flag in (("sigma", "--sigma"), ("dead_zone", "--dead-zone"), ("bounds", "--bound"),
                      ("is not a parameter group", "--bound")):
        if (text.startswith(key) or key in text) and not text.startswith("--"):
            return f"{flag}: {text}"
    return text


def _sweep(args) -> int:
    from apfc import study
    from apfc.files import check_writable

    try:
        if not args.out.strip():
            raise ValueError("--out: empty path")
        out = Path(args.out)
        check_writable(out, *([out.with_suffix(".png")] if args.plot else []))
        axes = [study.parse_grid(g) for g in args.grid] + [study.parse_random(r) for r in args.random]
        if args.random and not args.samples >= 1:
            raise ValueError(f"--samples must be >= 1, got {args.samples}")
        if args.max_events < 1 or not (args.max_seconds > 0 and math.isfinite(args.max_seconds)):
            raise ValueError("--max-events must be >= 1 and --max-seconds positive and finite")
        sc = _scenario(args, seed_flag="--noise-seed")
        workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
        rows = study.run(sc, axes, out, samples=args.samples, seed=args.seed, workers=workers,
                         scheduler=args.scheduler, progress=True if args.progress else None,
                         max_events=args.max_events, max_seconds=args.max_seconds)
    except KeyboardInterrupt as stop:
        import signal

        print(f"apfc sweep: interrupted: {stop.args[0] if stop.args else ''}", file=sys.stderr)
        term = isinstance(stop, _Terminated) or getattr(stop, "signum", None) == signal.SIGTERM
        return 143 if term else 130
    except ValueError as err:
        print(f"apfc sweep: error: {err}", file=sys.stderr)
        return 2
    failed = sum(r["status"] != "ok" for r in rows)
    print(f"{len(rows)} runs ({failed} failed); wrote {out}")
    if args.plot:
        from apfc.plot import save, study_figure

        print(f"wrote {save(study_figure([study.typed(r) for r in rows], axes, sc.get('controller')), out.with_suffix('.png'))}")
    return 0


def _codegen(args) -> int:
    from apfc.controllers import make
    from apfc.model import load
    from apfc.simulate import with_default_gains
    from apfc.step import generate

    try:
        model = load(args.model)
        options = {k: getattr(args, k) for k in ("K_i", "K_p") if getattr(args, k) is not None}
        gamma = _pairs("--gamma", args.gamma)
        if gamma:
            if args.controller != "adaptive":
                raise ValueError("--gamma: applies to the adaptive law only")
            options["gamma"] = gamma
        options.update(_robust_options(args))
        if "K_p" in options and args.controller != "pi":
            raise ValueError("--K-p: applies to the PI law only")
        params = _pairs("--set", args.set)
        model.params(params)
        if not str(args.out).strip():
            raise ValueError("--out: empty path")
        law = with_default_gains(model, make(args.controller, **options), params)  # for --set's scenario
        paths = generate(model, law, args.out, params)
    except (ValueError, KeyError) as err:
        print(f"apfc codegen: error: {_flagged(err)}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"apfc codegen: error: --out {args.out}: cannot write there: {err.strerror or err}", file=sys.stderr)
        return 2
    for path in paths:
        print(f"wrote {path}")
    print(f"the law, its gains and the parameters are recorded in {paths[2]}")
    main = paths[-1]
    print(f"build the example loop: cc -O2 {main.name} {paths[0].name} -lm -o {main.stem.removesuffix('_main')}_loop "
          f"(in {main.parent})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
