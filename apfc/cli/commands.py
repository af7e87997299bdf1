"""The ``apfc`` command's parser and its sub-commands, one per job (``runs``, ``sweep``,
``tools``), in ``COMMANDS``. Every command goes through the one door, ``apfc.cli.door.main``
(``apfc.cli.door``: signals, budgets, a full disk, warnings, what escapes), which calls
``dispatch`` here."""

from __future__ import annotations

import argparse
import math

from apfc.cli import ident, runs, sweep, tools
from apfc.cli.options import Parser, joined, numbers, robust_flags, scenario_flags

__all__ = ["COMMANDS", "dispatch", "parser"]

# sub-command: the module whose function of the same name runs it (``apfc derive`` parses
# its own arguments); the fault-matrix test enumerates the commands from the parser
COMMANDS = {"derive": tools, "simulate": runs, "reproduce": runs, "bench": tools, "codegen": tools, "sweep": sweep,
            "plot": runs, "analyze": runs, "gains": tools, "identify": ident}


def dispatch(argv: list[str]) -> int:
    """Parse ``argv`` and run its sub-command (inside the door: ``main``)."""
    argv = joined(list(argv))
    if argv and argv[0] == "derive":
        return tools.derive(argv[1:])
    args = parser().parse_args(argv)
    seconds = getattr(args, "max_seconds", None)
    if seconds is None:
        return getattr(COMMANDS[args.command], args.command)(args)
    from apfc.stops import budget

    with budget(seconds if math.isfinite(seconds) and seconds > 0 else None):  # its runs' budget (0: none)
        return getattr(COMMANDS[args.command], args.command)(args)


def parser() -> Parser:
    """The ``apfc`` command's parser (``apfc derive`` has its own: ``derive.cli.parser``);
    the docs' command-line reference is generated from it."""
    from apfc import __version__
    from apfc.scenario_keys import KEYS

    ap = Parser(prog="apfc", description="Adaptive pure force control toolkit.")
    ap.add_argument("--version", action="version", version=f"apfc {__version__}")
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
    scenario_flags(sim)
    sim.add_argument("--out", required=True, help="CSV path; also <stem>.events.csv and <stem>.json")
    sim.add_argument("--progress", action="store_true",
                     help="print progress to stderr (default: on a terminal, for runs over 2 s)")
    sim.add_argument("--max-events", dest="max_events", type=int, default=100_000,
                     help="stop (keeping the rows so far) after this many events (default 100000)")
    sim.add_argument("--max-seconds", dest="max_seconds", type=float, default=600.0,
                     help="stop (keeping the rows so far) after this much wall time, s (default 600; 0: no limit)")
    sim.add_argument("--plot", action="store_true",
                     help="also draw <stem>.force.png, .motion.png, .torque.png (and .parameters.png)")
    an = sub.add_parser(
        "analyze", help="linearise the closed loop at the steady contact it would settle at: eigenvalues, "
                        "verdict, margins (no simulation)",
        description="The closed loop of the scenario (the flags of apfc simulate) at rest with F = F_d, "
                    "linearised with CasADi's exact Jacobian: its eigenvalues, a stable/unstable/marginal "
                    "verdict and the largest K_i that keeps it stable; with --rate the one-sample map of the "
                    "sampled loop (spectral radius) and the longest stable sample period. An adaptive law's "
                    "estimates are held where the continuous run of the scenario ends; --theta0 freezes them.")
    scenario_flags(an)
    an.add_argument("--json", metavar="FILE", help="also write the analysis as JSON (operating_point, modes, margins)")
    an.add_argument("--no-margins", dest="no_margins", action="store_true", help="skip the margins' bisection")
    an.add_argument("--max-seconds", dest="max_seconds", type=float, default=600.0,
                    help="wall-time budget of the held run (an adaptive law's continuous run of the scenario) "
                         "and of a nominal run for default gains, s (default 600; 0: no limit)")
    an.add_argument("--plot", metavar="FILE",
                    help="also draw the eigenvalues (s-plane or unit circle) and the margin's sweep (largest real "
                         "part or spectral radius against K_i or h), in the format its suffix names (.png, .pdf, "
                         ".svg, ...)")
    sw = sub.add_parser(
        "sweep", help="a study: one scenario, axes over its settings, a table of outcomes (and plots)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run a base scenario (the flags of apfc simulate, or --scenario) over axes: every "
                    "combination of the --grid values, times --samples draws of the --random axes. "
                    "Axis names: set.PARAM, gamma.GROUP, K_i, K_p, F_d, q0, qdot0, duration, rtol, atol "
                    "(for n joints q0.I, qdot0.I, F_d.I, K_i.I: component I alone), and with --identify "
                    "identify.KEY: the noise added to the run's log before it is identified (noise_q, noise_qdot, "
                    "noise_F, noise_tau, its seed), filter_hz and guard. "
                    "Rows go to --out as runs finish; the same command again resumes (runs already in "
                    "the table are skipped). Gains the base scenario leaves to apfc.gains are computed "
                    "once, at the base scenario, and held for every run.",
        epilog="examples:\n"
               "  apfc sweep --controller adaptive --grid 'gamma.d/m=log:1:100:5' --grid K_i=200:1000:5 "
               "--out map.csv --plot\n"
               "  apfc sweep --controller adaptive --random 'set.m=uniform(3.5,6.5)' --samples 100 --seed 1 "
               "--workers 2 --out mc.csv --plot\n"
               "  apfc sweep --controller nonadaptive --F-d '2 + 1.5*sin(3*t)' --dt 0.001 --identify "
               "--grid duration=2,5,10,20 --grid identify.noise_tau=log:0.001:0.1:3 --out ident.csv --plot\n"
               "  apfc sweep ... --scheduler tcp://10.0.0.5:8786   (a dask.distributed scheduler)")
    scenario_flags(sw, seed_flag="--noise-seed")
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
    sw.add_argument("--identify", action="store_true",
                    help="also identify theta* from each run's log as apfc identify does (with the identify.KEY "
                         "axes' noise, filter and guard; the log's length is duration): columns ident_rank, "
                         "ident_entries, ident_identified, ident_max_rel_err, ident_max_rel_se (worst over the "
                         "identified, relative to |theta*|) and ident_covered (share within 1.96 standard errors)")
    sw.add_argument("--progress", action="store_true", help="progress lines on stderr (default: on a terminal)")
    sw.add_argument("--max-events", dest="max_events", type=int, default=100_000,
                    help="a run that reaches this many events fails (default 100000)")
    sw.add_argument("--max-seconds", dest="max_seconds", type=float, default=600.0,
                    help="a run that takes longer fails, s of wall time (default 600)")
    gn = sub.add_parser(
        "gains", help="the adaptive law's gain of every parameter group for a scenario, and the [gamma] table",
        description="The adaptation gain of every parameter group for the scenario the flags (or --scenario) "
                    "describe: the mechanism file's [gamma], --gamma, or apfc.gains' rule, which runs the "
                    "non-adaptive law over this scenario (its K_i, F_d, duration, q0 and parameters), so "
                    "another scenario gets other rule gains. Prints a [gamma] table that fixes them. "
                    "--controller defaults to adaptive.")
    scenario_flags(gn)
    for action in gn._actions:  # here the law defaults to the adaptive one (the only one with gains)
        if action.dest == "controller":
            action.help = "adaptive (the default), or a scenario's law if it is adaptive"
    rep = sub.add_parser("reproduce", help="redraw the paper's figures 3-6 and print a summary")
    rep.add_argument("--out", default="out", help="folder for the PNG figures (default out/)")
    rep.add_argument("--duration", type=float, default=40.0, help="seconds (default 40)")
    rep.add_argument("--max-seconds", dest="max_seconds", type=float, default=600.0,
                     help="stop a run (keeping its rows) after this much wall time, s (default 600; 0: no limit)")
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
    bench.add_argument("--gains", action="store_true",
                       help="with --sweep: instead, a Gamma x K_i grid (gains as parameters) against an m x d grid "
                            "of the same size (one Simulator), 1 and 2 workers (needs no extra)")
    bench.add_argument("--sweep-runs", dest="sweep_runs", type=int, default=200,
                       help="with --sweep: the study's size (default 200)")
    bench.add_argument("--sensor", action="store_true",
                       help="instead: a compliant sensor against the rigid model, error and time per run against "
                            "k_s = 1e4 ... 1e7 N/m (needs no extra)")
    bench.add_argument("--sampled", action="store_true",
                       help="instead: wall time of the paper's run sampled at 1 and 10 kHz against the continuous "
                            "run (needs no extra)")
    bench.add_argument("--batches", nargs="*", metavar="MODEL",
                       help="instead: a sampled run's batches compiled, uncompiled and as by default, side by side, "
                            "on each MODEL (default every built-in; a generated .py adds your own); needs a C compiler")
    bench.add_argument("--rate", type=float, default=2000.0, help="with --batches: samples per second (default 2000)")
    bench.add_argument("--reproduce", action="store_true",
                       help="instead: the main job (apfc reproduce) timed by part, with each run's CVODES steps, "
                            "Jacobian evaluations and time per step (needs no extra)")
    bench.add_argument("--diverging", action="store_true",
                       help="instead: time to failure of a diverging run (undamped sensor) against its damped twin "
                            "(needs no extra)")
    bench.add_argument("--robot", nargs="*", choices=["arm", "ur5", "panda"], metavar="ROBOT",
                       help="instead: a URDF robot's H, C q' + G, G and tool Jacobian, apfc's compiled functions "
                            "against Pinocchio's on the same states: arm (apfc's three-joint arm), ur5, panda "
                            "(default all three; needs the robots extra)")
    bench.add_argument("--model", default="single_link", help="with --control-step: the model (default single_link)")
    bench.add_argument("--controller", default="adaptive", choices=["pi", "nonadaptive", "adaptive"],
                       help="with --control-step: the law (default adaptive)")
    robust_flags(bench)
    cg = sub.add_parser("codegen", help="write one control step of a law as self-contained C (for a fixed-rate loop)")
    cg.add_argument("--model", default="single_link",
                    help="built-in name or path of a generated .py (default single_link)")
    cg.add_argument("--controller", required=True, metavar="LAW",
                    help="pi, nonadaptive, adaptive, or MODULE:CLASS (a law of your own; imports, that is runs, "
                         "MODULE)")
    cg.add_argument("--out", required=True, help="folder for <model>_<controller>_step.c, .h, _apfc.h and _main.c")
    cg.add_argument("--set", action="append", metavar="NAME=VALUE", help="a model parameter (repeatable)")
    cg.add_argument("--K-i", dest="K_i", type=numbers("--K-i"), metavar="K_I", help="integral force gain")
    cg.add_argument("--K-p", dest="K_p", type=float, metavar="K_P", help="PI proportional gain")
    cg.add_argument("--gamma", action="append", metavar="GROUP=VALUE", help="adaptation gain of a group (repeatable)")
    robust_flags(cg)
    ident.add_parser(sub)
    pl = sub.add_parser("plot", help="redraw a run's figures from the files it wrote (no simulation)",
                        description="Read a run's CSV, its events and (if there) its .json record back and "
                                    "draw the figures `apfc simulate --plot` draws: <stem>.force.png, "
                                    ".motion.png, .torque.png and (adaptive, or a law with states of its "
                                    "own) .parameters.png. Nothing the record names is imported or run.")
    pl.add_argument("csv", help="the run's CSV (with <stem>.events.csv and <stem>.json beside it)")
    pl.add_argument("--out", help="folder for the figures (default: the CSV's)")
    pl.add_argument("--model", help="the run's model, where there is no .json record to name it")
    return ap
