"""What the commands share: flag parsing with one-line errors, the scenario flags of
``apfc simulate`` and ``apfc sweep`` and the scenario they set, the robust-adaptation
flags."""

from __future__ import annotations

import argparse
import math
import re

__all__ = ["Parser", "VALUE_FLAGS", "bounds", "flagged", "force", "joined", "numbers", "pairs",
           "robust_flags", "robust_options", "scenario", "scenario_flags"]


def _named(flag, items, parse, expected: str, twice: str) -> dict:
    """NAME=VALUE strings of a repeatable flag as {name: parse(VALUE)}: one-line errors, the
    flag named, ``expected`` the form, ``twice`` the word for a name given again."""
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            parsed = parse(value)
        except ValueError:
            raise ValueError(f"{flag}: expected {expected}, got {item!r}") from None
        if name.strip() in out:
            raise ValueError(f"{flag}: {name.strip()!r} is {twice}")
        out[name.strip()] = parsed
    return out


def pairs(flag, items):
    """NAME=VALUE strings of a repeatable flag as {name: float}; one-line errors."""
    return _named(flag, items, float, "NAME=NUMBER", "given twice")


def theta0s(items, model=None) -> dict:
    """--theta0: GROUP=VALUE pairs and @FILE, an identification's JSON (``apfc identify
    --json``, of ``model``: the run's) whose estimates start the groups it identified; a
    pair given after it overrides it."""
    from apfc.identify import theta0_from

    out: dict = {}
    for item in items or []:
        if item.startswith("@"):
            try:
                out.update(theta0_from(item[1:], model))
            except ValueError as err:
                text = str(err).removeprefix(f"{item[1:]}: ")  # the file is named once
                raise ValueError(f"--theta0 {item}: {text}") from None
        else:
            out.update(pairs("--theta0", [item]))
    return out


def _interval(value: str) -> tuple[float, float]:
    lo, colon, hi = value.partition(":")
    if not colon:
        raise ValueError
    return (float(lo) if lo.strip() else -math.inf, float(hi) if hi.strip() else math.inf)


def bounds(flag, items):
    """GROUP=LO:HI strings as {group: (lo, hi)}; an empty side is unbounded (GROUP=0: is >= 0)."""
    return _named(flag, items, _interval, "GROUP=LO:HI (a side may be empty)", "bounded twice")


def robust_options(args) -> dict:
    """The robust-adaptation flags given, as Adaptive's options (refused for other laws)."""
    robust = {"sigma": args.sigma, "dead_zone": args.dead_zone, "bounds": bounds("--bound", args.bound) or None}
    robust = {k: v for k, v in robust.items() if v is not None}
    if robust and args.controller != "adaptive":
        flag = {"sigma": "--sigma", "dead_zone": "--dead-zone", "bounds": "--bound"}[next(iter(robust))]
        raise ValueError(f"{flag}: applies to the adaptive law only")
    return robust


def robust_flags(parser) -> None:
    """--sigma, --dead-zone and --bound (robust adaptation), for simulate and codegen."""
    parser.add_argument("--sigma", type=float, metavar="SIGMA",
                        help="adaptive law: sigma-modification, a leak of the estimates towards theta0 at this "
                             "rate, 1/s (default 0: none)")
    parser.add_argument("--bound", action="append", metavar="GROUP=LO:HI",
                        help="adaptive law: project the estimate of a group onto [LO, HI] (repeatable; a side may "
                             "be empty: GROUP=0: keeps it >= 0)")
    parser.add_argument("--dead-zone", dest="dead_zone", type=float, metavar="N",
                        help="adaptive law: no adaptation while |K_i int F~| <= N, full beyond 2 N (default 0: none)")


def numbers(flag):
    """argparse type: a number, or numbers (one per joint) separated by ',' or ';' (the
    vector flags take either, as --F-d does)."""
    def parse(text):
        try:
            values = [float(v) for v in re.split("[,;]", text)]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number or numbers separated by ',' or ';', "
                                             f"got {text!r}") from None
        return values[0] if len(values) == 1 else values
    parse.__name__ = flag
    return parse


def force(text: str):
    """--F-d: a number or an expression of t, or n of them separated by ';' (n joints);
    numbers alone may be separated by ',' too, as the other vector flags' are (an
    expression's own commas, min(t, 1), are not separators: ';' separates expressions)."""
    def one(part):
        try:
            return float(part)
        except ValueError:
            return part.strip()  # an expression of t
    parts = text.split(";")
    if len(parts) == 1 and "," in text:
        try:
            return [float(v) for v in text.split(",")]
        except ValueError:
            pass  # one expression, its commas its own
    return one(parts[0]) if len(parts) == 1 else [one(v) for v in parts]


def scenario(args, seed_flag: str = "--seed"):
    """The scenario of ``apfc simulate`` (and ``sweep``, whose noise seed is --noise-seed):
    --scenario FILE, then the flags over it."""
    from apfc.scenario import Scenario

    sc = Scenario.from_file(args.scenario) if args.scenario else Scenario()
    flags = {"model": "--model", "controller": "--controller", "duration": "--duration", "dt": "--dt",
             "rtol": "--rtol", "atol": "--atol", "q0": "--q0", "qdot0": "--qdot0", "F_d": "--F-d",
             "K_i": "--K-i", "K_p": "--K-p", "set": "--set", "gamma": "--gamma", "theta0": "--theta0",
             "rate": "--rate", "noise_F": "--noise-F", "noise_q": "--noise-q", "tau_max": "--tau-max",
             "seed": seed_flag,
             "sensor_stiffness": "--sensor-stiffness", "sensor_damping": "--sensor-damping",
             "sigma": "--sigma", "dead_zone": "--dead-zone", "bounds": "--bound",
             "stop_outside_range": "--stop-outside-range", "batches": "--no-batches",
             "record_every": "--record-every"}
    dest = {"seed": "seed" if seed_flag == "--seed" else "noise_seed", "batches": "no_batches"}
    values = {k: getattr(args, dest.get(k, k)) for k in flags if k not in ("set", "gamma", "theta0", "bounds")}
    values["bounds"] = {k: [v if math.isfinite(v) else None for v in pair]
                        for k, pair in bounds("--bound", args.bound).items()} or None
    if values["F_d"] is not None:
        values["F_d"] = force(values["F_d"])
    if args.jit and args.no_jit:
        raise ValueError("--jit and --no-jit: give one of them")
    values["jit"] = True if args.jit else False if args.no_jit else None
    values["stop_outside_range"] = True if args.stop_outside_range else None
    values["batches"] = False if args.no_batches else None
    for key in ("set", "gamma"):
        values[key] = pairs(flags[key], getattr(args, key)) or None
    values["theta0"] = None
    sc.update(values, lambda key: flags.get(key, "--jit"))
    if args.theta0:  # an identification's file is checked against the run's model
        from apfc.model import load

        sc.update({"theta0": theta0s(args.theta0, load(sc.get("model") or "single_link"))}, lambda key: "--theta0")
    return sc


def flagged(err) -> str:
    """An error of a robust option (or a KeyError of a group name) as one line naming its flag."""
    text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
    for key, flag in (("sigma", "--sigma"), ("dead_zone", "--dead-zone"), ("bounds", "--bound"),
                      ("gamma", "--gamma"), ("theta0", "--theta0")):
        if text.startswith(key) and not text.startswith("--"):
            return f"{flag}: {text.removeprefix(key + ': ')}"
    return text


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage is one ``--help`` away)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# flags whose value may start with '-' (a negative number first): "--q0 -0.5,1" is
# read as "--q0=-0.5,1", not as an unknown option
VALUE_FLAGS = ("--q0", "--qdot0", "--F-d", "--K-i", "--K-p", "--duration", "--dt", "--rtol", "--atol")


def joined(argv: list[str]) -> list[str]:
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


def scenario_flags(sim, seed_flag: str = "--seed") -> None:
    """The flags that set a scenario (simulate and sweep)."""
    sim.add_argument("--scenario", help="a scenario file (.toml) or a run's record (.json)")
    sim.add_argument("--controller", metavar="LAW",
                     help="pi, nonadaptive or adaptive (required here or in the scenario), or MODULE:CLASS, a "
                          "Controller subclass of your own: MODULE is imported from the working folder or the "
                          "Python path, which runs its code (a scenario file or record may not name one)")
    sim.add_argument("--model", help="built-in name or path of a generated .py (default single_link)")
    sim.add_argument("--duration", type=float, help="seconds (default 40)")
    sim.add_argument("--q0", type=numbers("--q0"),
                     help="initial joint position, rad or m (default 0); n joints: Q1,Q2,... (or Q1;Q2;...)")
    sim.add_argument("--qdot0", type=numbers("--qdot0"),
                     help="initial joint rate, rad/s or m/s (default 0); n joints: V1,V2,... (or V1;V2;...)")
    sim.add_argument("--F-d", dest="F_d", metavar="F_D",
                     help="desired force, N: a number or an expression of t such as '2 + 0.5*sin(2*t)' (default: "
                          "the model's [start], else 2); n joints: F1;F2;... (each a number or an expression; "
                          "numbers alone also F1,F2,...)")
    sim.add_argument("--K-i", dest="K_i", type=numbers("--K-i"), metavar="K_I",
                     help="integral force gain, 1/s (default: 800; PI 10); n joints: one, or K1,K2,... or "
                          "K1;K2;... (diagonal)")
    sim.add_argument("--K-p", dest="K_p", type=float, metavar="K_P", help="PI proportional gain (default 1)")
    sim.add_argument("--set", action="append", metavar="NAME=VALUE", help="a model parameter (repeatable)")
    sim.add_argument("--gamma", action="append", metavar="GROUP=VALUE",
                     help="adaptation gain of a parameter group, any spelling of it (repeatable; "
                          "groups without one get apfc.gains' default)")
    sim.add_argument("--theta0", action="append", metavar="GROUP=VALUE",
                     help="initial estimate of a parameter group (repeatable; default 0), or @FILE: the estimates "
                          "of an identification (apfc identify --json FILE)")
    robust_flags(sim)
    sim.add_argument("--dt", type=float, help="output interval, s (default 0.01)")
    sim.add_argument("--rtol", type=float, help="CVODES relative tolerance (default 1e-10)")
    sim.add_argument("--atol", type=float, help="CVODES absolute tolerance (default 1e-11)")
    sim.add_argument("--rate", type=float, metavar="HZ",
                     help="run the law at HZ samples per second with a zero-order hold on tau (default: continuous)")
    sim.add_argument("--noise-F", dest="noise_F", type=float, metavar="SIGMA",
                     help="with --rate: Gaussian noise on the measured F, N (default 0)")
    sim.add_argument("--noise-q", dest="noise_q", type=float, metavar="SIGMA",
                     help="with --rate: Gaussian noise on the measured q, rad or m (default 0)")
    sim.add_argument("--tau-max", dest="tau_max", type=float, metavar="TAU",
                     help="saturate every torque component at +-TAU (N m or N): with --rate at each sample, "
                          "else as switches located like contacts (events saturate, desaturate)")
    sim.add_argument(seed_flag, dest="seed" if seed_flag == "--seed" else "noise_seed", type=int,
                     help="with --rate: seed of the noise, an integer >= 0 (default 0)")
    sim.add_argument("--sensor-stiffness", dest="sensor_stiffness", type=float, metavar="K_S",
                     help="a compliant force sensor between the end-effector and the mass, N/m (default: rigid); "
                          "the mass's position becomes a state and the contact guards act on it")
    sim.add_argument("--sensor-damping", dest="sensor_damping", type=float, metavar="B_S",
                     help="with --sensor-stiffness: the sensor's damping, N s/m (default 0; an integral force "
                          "law needs enough of it: docs/tutorials/hardware.md)")
    sim.add_argument("--jit", action="store_true",
                     help="compile the model to C first (needs a C compiler; cached; pays for long runs)")
    sim.add_argument("--no-jit", dest="no_jit", action="store_true",
                     help="compile nothing (by default a sampled run's batches are compiled where that pays back and "
                          "a C compiler exists; the results are the same to the bit)")
    sim.add_argument("--record-every", dest="record_every", type=int, metavar="N",
                     help="with --rate: write the rows of every N-th sample to the CSV (and both rows of every "
                          "event; the run and its summary use every row; default 1)")
    sim.add_argument("--no-batches", dest="no_batches", action="store_true",
                     help="with --rate: integrate every sample with CVODES (as before the batches; a reference, "
                          "10-20x slower)")
    sim.add_argument("--stop-outside-range", dest="stop_outside_range", action="store_true",
                     help="stop a run where q leaves the model's operating range (its file's q_range)")
