"""The commands around the runs: ``apfc derive`` (generated models, with the parameter
groups and gains of a new one), ``apfc bench`` (the benchmarks) and ``apfc codegen``
(one control step as C)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from apfc.cli.options import flagged, pairs, robust_options

__all__ = ["bench", "codegen", "derive", "gains"]


def derive(argv) -> int:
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
    for i, (name, switched) in enumerate(zip(model.theta_names, model.theta_switched, strict=True)):
        v = values[-1][i]
        off = values[0][i]
        value = f"{v:.6g}" + (f" ({off + 0.0:.6g} off)" if switched and off != v else "")  # + 0.0: no "-0"
        g, src = (model.gamma[name], "file") if name in model.gamma else (rule[name], "default rule")
        print(f"  {name:<{width}}{'yes' if switched else 'no':<10}{value:>20}  {g:.4g} ({src})")
        table.append(f'"{name}" = {g:.4g}')
    if rule:
        where = _default_scenario(model)
        print(f"gains not in the file come from apfc.gains' rule (docs/tutorials/own-mechanism.md), which depends on "
              f"the scenario: these are for the model's default scenario ({where}); a run of another scenario "
              f"gets its own, and `apfc gains --model {path} [its flags]` prints them. To fix these for every "
              + ("scenario, paste into a scenario file (the robot's parameters unknown: the mechanism file names "
                 "no groups):" if hasattr(model.module, "UNKNOWN_ROBOT") else "scenario, paste into the file:"))
        print(f"[gamma]  # rule gains for {where}\n" + "\n".join(table))


def _default_scenario(model) -> str:
    """The scenario apfc.gains' rule is run over by default, in words."""
    from apfc.desired import default_F_d

    F_d = default_F_d(model)
    q0, qdot0 = model.start.get("q0", 0.0), model.start.get("qdot0", 0.0)
    return f"K_i = 800, F_d = {_words(F_d)} N, 40 s from q0 = {_words(q0)}, qdot0 = {_words(qdot0)}, default parameters"


def _words(v) -> str:
    return ", ".join(f"{x:g}" if isinstance(x, (int, float)) else str(x) for x in v) if isinstance(v, (list, tuple)) \
        else (f"{v:g}" if isinstance(v, (int, float)) else str(v))


def gains(args) -> int:
    """``apfc gains``: the adaptive law's gain of every parameter group for the scenario at
    hand (the file's, the flags', or apfc.gains' rule over this scenario), and the [gamma]
    table that fixes them."""
    from apfc.cli.options import scenario
    from apfc.controllers import Adaptive, Sampled

    if args.controller is None and args.scenario is None:
        args.controller = "adaptive"
    try:
        sc = scenario(args)
        sim, run = sc.simulator()
    except ValueError as err:
        print(f"apfc gains: error: {err}", file=sys.stderr)
        return 2
    law = sim.controller.inner if isinstance(sim.controller, Sampled) else sim.controller
    if not isinstance(law, Adaptive):
        print(f"apfc gains: error: --controller {sc.get('controller')}: only the adaptive law has adaptation gains",
              file=sys.stderr)
        return 2
    model, all_gains = sim.model, law.gains(sim.model)
    where = (f"K_i = {_words(law.K_i)}, F_d = {_words(sim.F_d)} N, {sc.get('duration') or 40:g} s from "
             f"q0 = {_words(run['q0'] if run['q0'] is not None else model.start.get('q0', 0.0))}, "
             + ("parameters " + ", ".join(f"{k} = {v:g}" for k, v in run["params"].items()) if run["params"]
                else "default parameters"))
    print(f"{model.name}: adaptation gains for {where}")
    width = max(len(n) for n in model.theta_names) + 2
    table = []
    for name in model.theta_names:
        src = ("apfc.gains' rule" if name in sim.default_gains else "the model's [gamma]" if name in model.gamma
               and model.gamma[name] == all_gains[name] else "given")
        print(f"  {name:<{width}}{all_gains[name]:.6g}  ({src})")
        table.append(f'"{name}" = {all_gains[name]:.6g}')
    print(f"[gamma]  # for {where}\n" + "\n".join(table))
    return 0


def bench(args) -> int:
    if args.sweep and args.gains:
        from apfc.bench.gains import gains_benchmark, print_gains_benchmark

        print_gains_benchmark(gains_benchmark(args.duration, out=args.out))
        return 0
    if args.sweep:
        import importlib.util

        if importlib.util.find_spec("scipy") is None:
            print("apfc bench --sweep needs scipy (its baseline): pip install -e '.[bench]'", file=sys.stderr)
            return 2
        from apfc.bench.sweep import print_sweep_benchmark, sweep_benchmark

        if not 1 <= args.sweep_runs <= 100_000:
            print("apfc bench: error: --sweep-runs must be in [1, 100000]", file=sys.stderr)
            return 2
        print_sweep_benchmark(sweep_benchmark(args.sweep_runs, args.duration, out=args.out))
        return 0
    if args.batches is not None:
        from apfc.bench_batches import batches_benchmark, header, row

        if args.runs < 1 or not all(math.isfinite(v) and v > 0 for v in (args.duration, args.rate)):
            print("apfc bench: error: --runs must be >= 1, --duration and --rate positive and finite", file=sys.stderr)
            return 2
        print(header(args.rate, args.duration, args.runs), flush=True)
        try:
            batches_benchmark(args.batches or None, args.rate, args.duration, args.runs,
                              report=lambda name, r: print(row(name, r), flush=True))
        except (ValueError, FileNotFoundError) as err:
            print(f"apfc bench: error: {err}", file=sys.stderr)
            return 2
        return 0
    if args.reproduce:
        from apfc.bench.reproduce import print_reproduce_benchmark, reproduce_benchmark

        if args.runs < 1:
            print("apfc bench: error: --runs must be >= 1", file=sys.stderr)
            return 2
        print_reproduce_benchmark(reproduce_benchmark(args.runs, args.duration))
        return 0
    if args.sampled or args.diverging:
        from apfc.bench import diverging, sampled

        if args.runs < 1 or not (math.isfinite(args.duration) and args.duration > 0):
            print("apfc bench: error: --runs must be >= 1 and --duration positive and finite", file=sys.stderr)
            return 2
        if args.sampled:
            sampled.print_sampled_benchmark(sampled.sampled_benchmark(args.duration, runs=args.runs))
        else:
            diverging.print_diverging_benchmark(diverging.diverging_benchmark(args.runs, args.duration))
        return 0
    if args.sensor:
        from apfc.compliance import convergence, print_convergence

        if args.runs < 1:
            print("apfc bench: error: --runs must be >= 1", file=sys.stderr)
            return 2
        print_convergence(convergence(runs=args.runs))
        return 0
    if args.robot is not None:
        from apfc.bench.robot import print_robot_benchmark, robot_benchmark

        if args.runs < 1:
            print("apfc bench: error: --runs must be >= 1", file=sys.stderr)
            return 2
        try:
            rows = robot_benchmark(tuple(args.robot) or ("arm", "ur5", "panda"), repeats=max(args.runs, 1))
        except ValueError as err:
            print(f"apfc bench: error: {err}", file=sys.stderr)
            return 2
        print_robot_benchmark(rows)
        return 0
    if args.control_step:
        from apfc.bench.control_step import print_step_benchmark, step_benchmark

        if args.runs < 1:
            print("apfc bench: error: --runs must be >= 1", file=sys.stderr)
            return 2
        try:
            robust = robust_options(args)
            controller = args.controller
            if robust:
                from apfc.controllers import make

                controller = make("adaptive", **robust)
            print_step_benchmark(step_benchmark(args.model, controller, repeats=max(1, args.runs)))
        except (ValueError, KeyError) as err:
            print(f"apfc bench: error: {flagged(err)}", file=sys.stderr)
            return 2
        return 0
    from apfc.bench.work_precision import main

    if args.runs < 1 or not (math.isfinite(args.duration) and args.duration > 0):
        print("apfc bench: error: --runs must be >= 1 and --duration positive and finite", file=sys.stderr)
        return 2
    return main(runs=args.runs, duration=args.duration, out=args.out, quick=args.quick)


def codegen(args) -> int:
    from apfc.controllers import make
    from apfc.model import load
    from apfc.simulate import with_default_gains
    from apfc.step import generate

    try:
        model = load(args.model)
        options = {k: getattr(args, k) for k in ("K_i", "K_p") if getattr(args, k) is not None}
        gamma = pairs("--gamma", args.gamma)
        if gamma:
            if args.controller != "adaptive":
                raise ValueError("--gamma: applies to the adaptive law only")
            options["gamma"] = gamma
        options.update(robust_options(args))
        if "K_p" in options and args.controller != "pi":
            raise ValueError("--K-p: applies to the PI law only")
        params = pairs("--set", args.set)
        model.params(params)
        if not str(args.out).strip():
            raise ValueError("--out: empty path")
        law = with_default_gains(model, make(args.controller, **options), params)  # for --set's scenario
        paths = generate(model, law, args.out, params)
    except (ValueError, KeyError) as err:
        print(f"apfc codegen: error: {flagged(err)}", file=sys.stderr)
        return 2
    except OSError as err:  # a full disk: the files written so far are whole, the others absent
        print(f"apfc codegen: error: --out {args.out}: cannot write there: {err.strerror or err}", file=sys.stderr)
        return 1
    for path in paths:
        print(f"wrote {path}")
    print(f"the law, its gains and the parameters are recorded in {paths[2]}")
    main = paths[-1]
    print(f"build the example loop: cc -O2 {main.name} {paths[0].name} -lm -o {main.stem.removesuffix('_main')}_loop "
          f"(in {main.parent})")
    return 0
