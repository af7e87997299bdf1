"""The commands of single runs: ``apfc simulate`` (a run, its CSV, events, record and
figures), ``apfc plot`` (the figures again, from those files) and ``apfc reproduce``
(the paper's figures 3-6)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from apfc.cli.options import scenario

__all__ = ["plot", "reproduce", "simulate"]


def simulate(args) -> int:
    import json

    import numpy as np

    from apfc.files import atomic, check_writable
    from apfc.simulate import SimulationError, SimulationStopped
    from apfc.stops import Interrupted

    if not args.out.strip():
        print("apfc simulate: error: --out: empty path", file=sys.stderr)
        return 2
    out = Path(args.out)
    if not out.name or out.is_dir():
        print(f"apfc simulate: error: --out {args.out}: is a folder; give the path of the CSV to write "
              f"(e.g. {out / 'run.csv'})", file=sys.stderr)
        return 2
    record = out.with_name(out.stem + ".json")
    try:
        # every output checked before any work: a run is never lost to a bad --out
        outputs = [out, out.with_name(out.stem + ".events.csv"), record]
        if args.plot:
            outputs += [out.with_name(f"{out.stem}.{k}.png") for k in ("force", "motion", "torque", "parameters")]
        check_writable(*outputs)
        sc = scenario(args)
        if args.max_events < 1 or not (0 <= args.max_seconds < math.inf):
            raise ValueError("--max-events must be >= 1 and --max-seconds finite and >= 0 (0: no limit)")
        sim, run = sc.simulator(max_seconds=args.max_seconds or None)  # also the default gains' nominal run
        sim.max_events, sim.max_seconds = args.max_events, args.max_seconds or None
    except ValueError as err:
        print(f"apfc simulate: error: {err}", file=sys.stderr)
        return 2
    if sim.default_gains:
        print("default adaptation gains (apfc.gains; give --gamma or [gamma] to override): "
              + ", ".join(f"{n} = {v:.4g}" for n, v in sim.default_gains.items()))
    rate = getattr(sim.controller, "rate", None)
    if rate and getattr(sim.controller.inner, "K_i", None) is not None:  # a law of one's own may have no K_i
        # forward Euler on int F~ alone is unstable beyond h K_i = 2: a rough test, not the loop's margin
        k_i = max(np.atleast_1d(sim.controller.inner.K_i))
        if k_i / rate > 2:
            print(f"apfc simulate: note: h K_i = {k_i / rate:.3g} > 2 at {rate:g} Hz (K_i = {k_i:g}): forward Euler on "
                  "int F~ alone would be unstable, a rough test of the integral, not the sampled loop's margin (which "
                  "can need a faster rate, or less); apfc analyze with these flags gives the one-sample map's "
                  "longest stable period at the steady contact", file=sys.stderr)
    signal = None  # SIGINT or SIGTERM, where one stopped the run
    try:
        result = sim.run(sc.get("duration"), progress=True if args.progress else None, **run)
        code = 0
    except SimulationError as err:
        stopped = err if isinstance(err, SimulationStopped) else None
        signal = stopped.reason if stopped and stopped.reason in ("SIGINT", "SIGTERM") else None
        why = str(err)  # `err` itself is unbound after the clause
        message = f"apfc simulate: {'' if stopped else 'error: '}{why}"
        if err.result is None:
            if signal:
                raise Interrupted(signal, why) from None
            print(message, file=sys.stderr)
            return stopped.exit_code if stopped else 1
        result, code = err.result, stopped.exit_code if stopped else 1
    except ValueError as err:
        print(f"apfc simulate: error: {err}", file=sys.stderr)
        return 2
    try:
        every = sc.record_every() if "rate" in sc.settings else 1
        kept = result.every_nth_sample(every, sim.controller.rate) if every > 1 else None
        csv, events = result.to_csv(out, rows=kept)
        with atomic(record) as fh:
            fh.write(json.dumps(sc.record_of(sim, result), indent=2) + "\n")
        if code:  # one line: what stopped the run, and where its rows are
            saved = f"wrote the rows up to t={result.t[-1]:.6g} s to {csv}, {events} and {record}"
            if signal:  # the door says it (after a signal, its line is the only one)
                raise Interrupted(signal, f"{why}; {saved}")
            print(f"{message}; {saved}", file=sys.stderr)
            return code
        if args.plot:
            _plots(result, out, _sampling(sim.controller, sim.sensor))
    except OSError as err:  # a full disk: say what was computed and lost
        print(f"apfc simulate: error: --out {out}: cannot write ({err.strerror or err}); the run's {len(result.t)} "
              f"rows to t={result.t[-1]:.6g} s were computed but not all saved (each file is whole or absent); "
              "free space and run again", file=sys.stderr)
        return 1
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
    elif bouncing(result, s):
        print(f"apfc simulate: note: not settled after {s['contacts']} contacts, the last in the run's final 10 %: "
              "the mass is likely still bouncing on a lightly damped contact, which even the exact non-adaptive "
              "law need not bring to rest; more damping in the contact, a longer run, or for the adaptive law "
              "--theta0 nearer the contact's theta* (its estimates move at every bounce) may settle it",
              file=sys.stderr)
    settle = result.settling_words(s)  # the force's settling, and the contacts after it
    off = s["final_F_minus_F_d"]
    off_text = f"{off:.3g}" if result.n == 1 else "(" + ", ".join(f"{v:.3g}" for v in off) + ")"
    rows = f"{len(result.t)} rows" + ("" if kept is None else f" ({int(np.count_nonzero(kept))} in the CSV: every "
                                                            f"{every}th sample and the events')")
    print(f"{sim.controller.name}: {rows}, {s['contacts']} contact(s), final F - F_d = "
          f"{off_text} N, {settle}; wrote {csv}, {events} and {record}")
    return 0


def bouncing(result, summary, contacts: int = 5, final: float = 0.1) -> bool:
    """Whether a completed run that did not settle is still making contact at its end:
    ``contacts`` contacts or more and one in the final ``final`` fraction of the run."""
    if summary["settling_time"] is not None or summary["contacts"] < contacts:
        return False
    t0, t1 = float(result.t[0]), float(result.t[-1])
    last = max(e.t for e in result.events if e.kind == "contact")
    return last >= t1 - final * (t1 - t0)


def analyze(args) -> int:
    """apfc analyze: the scenario's closed loop linearised at its steady contact."""
    from apfc.analyze import analyze_simulator
    from apfc.analyze.errors import HeldRunError
    from apfc.analyze.held import scenario_held
    from apfc.analyze.report import check_outputs
    from apfc.files import check_writable

    try:
        kind = check_outputs(args.json, args.plot)  # one file for both, a figure format matplotlib has not
        for path in (args.json, args.plot):
            if path is not None:
                check_writable(Path(path))
        if not (0 <= args.max_seconds < math.inf):
            raise ValueError(f"--max-seconds must be finite and >= 0 (0: no limit), got {args.max_seconds:g}")
        sc = scenario(args)
        budget = args.max_seconds or None
        sim, run = sc.simulator(max_seconds=budget, tunable=True)
        sim.max_seconds = budget
        res = analyze_simulator(sim, params=run["params"], q0=run["q0"], qdot0=run["qdot0"],
                                margins=not args.no_margins, duration=sc.get("duration"), sweep=bool(args.plot),
                                held=lambda: scenario_held(sc, sim), held_seconds=budget)
    except HeldRunError as err:  # the held run diverged, failed or was stopped: as simulate says it
        print(f"apfc analyze: {'' if err.stopped else 'error: '}{err}", file=sys.stderr)
        return err.exit_code
    except ValueError as err:
        print(f"apfc analyze: error: {err}", file=sys.stderr)
        return 2
    print(res.table())
    if args.json is not None:
        try:
            res.write_json(Path(args.json))
        except OSError as err:
            print(f"apfc analyze: error: --json {args.json}: cannot write ({err.strerror or err})", file=sys.stderr)
            return 1
        print(f"wrote {args.json}")
    if kind is not None:  # (--plot)
        from apfc.analyze.figure import analysis_figure
        from apfc.plot import save

        try:
            save(analysis_figure(res), args.plot, format=kind)
        except OSError as err:
            print(f"apfc analyze: error: --plot {args.plot}: cannot write ({err.strerror or err})", file=sys.stderr)
            return 1
        except (ValueError, RuntimeError, KeyError) as err:  # a format this matplotlib or Pillow cannot write after all
            print(f"apfc analyze: error: --plot {args.plot}: cannot write it as {kind} ({err})", file=sys.stderr)
            return 1
        print(f"wrote {args.plot}")
    return 0


def _sampling(ctrl, sensor=None) -> str:
    """', 1000 Hz, noise F 0.01 N, |tau| <= 5, sensor 1e+06 N/m, sigma 0.1' (figure titles)
    of a law and a sensor: ``_facts`` of the settings a run's record gives them."""
    law = getattr(ctrl, "inner", ctrl)
    facts = {"sensor_stiffness": sensor.stiffness, "sensor_damping": sensor.damping} if sensor is not None else {}
    facts.update(sigma=getattr(law, "sigma", 0), bounds=getattr(law, "bounds", None),
                 dead_zone=getattr(law, "dead_zone", 0))
    if hasattr(ctrl, "rate"):
        facts.update(rate=ctrl.rate, noise_F=ctrl.noise_F, noise_q=ctrl.noise_q, tau_max=ctrl.tau_max)
    return _facts(facts)


def _facts(s: dict) -> str:
    """The titles' facts of a run from its settings (a record's, or ``_sampling``'s): the
    sensor, the robust options and a sampled law's rate, noise and bound."""
    parts = [f"sensor {s['sensor_stiffness']:g} N/m, {s.get('sensor_damping') or 0:g} N s/m"] \
        if s.get("sensor_stiffness") is not None else []
    parts += [f"sigma {s['sigma']:g}"] if s.get("sigma") else []
    parts += [f"bounds on {len(s['bounds'])} group(s)"] if s.get("bounds") else []
    parts += [f"dead zone {s['dead_zone']:g} N"] if s.get("dead_zone") else []
    if not s.get("rate"):
        return ", " + ", ".join(parts) if parts else ""
    parts = [f"{s['rate']:g} Hz"] + parts
    parts += [f"noise F {s['noise_F']:g} N"] if s.get("noise_F") else []
    parts += [f"noise q {s['noise_q']:g}"] if s.get("noise_q") else []
    parts += [f"|tau| <= {s['tau_max']:g}"] if s.get("tau_max") else []
    return ", " + ", ".join(parts)


def _plots(result, csv: Path, sampling: str = "") -> None:
    import textwrap

    from apfc import plot

    ended = "" if result.status == "ok" else (" (how the run ended is not recorded)" if result.status == "unknown"
                                              else f" (the run {result.status})")
    name = textwrap.fill(f"{result.model}, {result.controller} control{sampling}{ended}", 70)
    figs = {"force": plot.force_figure(result, f"{name}: applied and desired force", zoom=5.0),
            "motion": plot.motion_figure(result, f"{name}: joint q and passive coordinate x"),
            "torque": plot.torque_figure(result, f"{name}: control input")}
    if result.theta_hat is not None or result.states:
        what = "parameter estimates" if result.theta_hat is not None else "the law's own states"
        figs["parameters"] = plot.parameters_figure(result, f"{name}: {what}")
    for kind, fig in figs.items():
        print(f"wrote {plot.save(fig, csv.with_name(f'{csv.stem}.{kind}.png'))}")


def plot(args) -> int:
    """apfc plot: the figures of a run from its files alone (nothing imported, nothing run;
    a model is loaded only where --model names it)."""
    from apfc.files import check_writable
    from apfc.result import Result

    path = Path(args.csv)
    out = Path(args.out) if args.out else path.parent
    try:
        if args.out and out.suffix.lower() in (".png", ".pdf", ".svg", ".jpg") and not out.is_dir():
            raise ValueError(f"--out {args.out}: a folder for the figures ({path.stem}.force.png, .motion.png, "
                             "...), not a figure's file name (it would be made a folder of that name)")
        if not path.is_file():
            raise ValueError(f"{path}: " + ("no such file" if not path.exists() else "not a regular file"))
        result, record = Result.read_back(path, model=args.model)
        out.mkdir(parents=True, exist_ok=True)
        check_writable(*(out / f"{path.stem}.{k}.png" for k in ("force", "motion", "torque", "parameters")))
    except (ValueError, OSError) as err:
        print(f"apfc plot: error: {f'{path}: {err.strerror}' if isinstance(err, OSError) and err.strerror else err}",
              file=sys.stderr)
        return 2
    except MemoryError:
        print(f"apfc plot: error: {path}: out of memory reading it; free memory or raise the limit", file=sys.stderr)
        return 1
    _plots(result, out / path.name, _facts(record))
    return 0


def reproduce(args) -> int:
    from apfc.files import check_writable
    from apfc.reproduce import reproduce

    out = Path(args.out)
    try:
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise ValueError(f"--duration must be positive and finite, got {args.duration:g}")
        from apfc.simulate import MAX_ROWS

        if not (0 <= args.max_seconds < math.inf):
            raise ValueError("--max-seconds must be finite and >= 0 (0: no limit)")
        if args.duration / 0.01 > MAX_ROWS:  # the paper's output interval
            raise ValueError(f"--duration {args.duration:g}: {args.duration / 0.01:.3g} output rows at dt = 0.01 s, "
                             f"over the limit of {MAX_ROWS:.0e}; give a shorter duration")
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
    try:
        return reproduce(out, duration=args.duration, max_seconds=args.max_seconds or None)
    except OSError as err:  # a full disk: the files written so far are whole
        print(f"apfc reproduce: error: --out {out}: cannot write ({err.strerror or err}); the files written so far "
              "are whole, the others absent; free space and run again", file=sys.stderr)
        return 1
