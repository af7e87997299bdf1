"""A study run: the base scenario resolved once and the axes checked against it, the
table resumed, the runs executed with progress and signals, the rows recorded."""

from __future__ import annotations

import difflib
import math
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from apfc import stops
from apfc.study.axes import COMPONENT, Axis, SweepError, parse_grid, parse_random, plan
from apfc.study.executors import SchedulerLost, execute
from apfc.study.runs import COLUMNS, KEY, apply, key_of
from apfc.study.table import Table, parquet, typed

if TYPE_CHECKING:
    from apfc.scenario import Scenario

__all__ = ["Study", "StudyInterrupted", "StudyFailed", "prepare", "run", "sweep"]


@dataclass
class Study:
    """A planned study: the base settings, the axes, the runs (settings and keys)."""

    base: dict[str, Any]
    axes: list[Axis]
    model: object
    runs: list[dict[str, Any]]   # axis values per run
    docs: list[dict[str, Any]]   # full settings per run
    keys: list[str]

    @property
    def columns(self) -> list[str]:
        from apfc.study import identified

        return [a.name for a in self.axes] + list(COLUMNS) + list(identified.COLUMNS if "identify" in self.base
                                                                  else ()) + [KEY]


def prepare(scenario: Scenario, axes: list[Axis], samples: int = 1, seed: int = 0,
            max_seconds: float | None = None, identify: bool = False) -> Study:
    """Resolve the base scenario once (apfc.scenario.Scenario), check the axes against its
    model and law, and plan the runs. ``max_seconds``: the budget of the nominal run that
    picks default gains, if one is needed; ``identify`` (or an ``identify.KEY`` axis): each
    run's log is also identified (apfc.study.identified)."""
    from apfc.controllers import Adaptive

    if not axes:
        raise SweepError("no axis: give at least one --grid or --random")
    sim, _ = scenario.simulator(max_seconds=max_seconds)
    model, ctrl = sim.model, sim.controller
    law = getattr(ctrl, "inner", ctrl)
    base = scenario.resolved(sim)
    base.pop("dt" if "rate" in base else "_", None)  # a sampled law's output interval is 1/rate
    if not isinstance(identify, bool):
        raise SweepError(f"identify: True or False, got {identify!r}")
    if identify or any(a.name.startswith("identify.") for a in axes):
        from apfc.study import identified

        if base.get("sensor_stiffness") is not None:
            raise SweepError("--identify: a run with a compliant sensor is not the plant (3.7) identifies (its F is "
                             "the sensor's); identify a run of a rigid one")
        base["identify"] = dict(identified.DEFAULTS)
    groups: dict[str, str] = {}  # group: the axis that sets it
    names = {a.name for a in axes}
    for a in axes:
        if a.name.startswith("set.") and a.name[4:] not in model.parameters:
            near = difflib.get_close_matches(a.name[4:], model.parameters, n=1)
            hint = f"; did you mean 'set.{near[0]}'?" if near else ""
            raise SweepError(f"axis {a.name}: {a.name[4:]!r} is not a parameter of {model.name}{hint} "
                             f"(parameters: {', '.join(model.parameters)})")
        if a.name.startswith("gamma."):
            if not isinstance(law, Adaptive):
                raise SweepError(f"axis {a.name}: applies to the adaptive law only, not {law.name}")
            try:
                group = model.group(a.name[6:])
            except KeyError as err:
                raise SweepError(f"axis {a.name}: {err.args[0]}") from None
            if group in groups and groups[group] != a.name:
                raise SweepError(f"axes {groups[group]} and {a.name} set the same parameter group {group!r}; "
                                 "give one axis")
            groups[group] = a.name
        m = COMPONENT.fullmatch(a.name)
        if m and m.group(1) in names:  # X sets every component: one of them would silently win
            raise SweepError(f"axes {m.group(1)} and {a.name} both set component {m.group(2)} of {m.group(1)}; "
                             "give one")
        if m and (model.n == 1 or int(m.group(2)) > model.n):
            raise SweepError(f"axis {a.name}: " + (f"{model.name} has one joint: use {m.group(1)}" if model.n == 1 else
                             f"{model.name} has {model.n} joints: the axes are {m.group(1)}.1 ... "
                             f"{m.group(1)}.{model.n}"))
        if m and not isinstance(base.get(m.group(1)), list):
            base[m.group(1)] = [base[m.group(1)]] * model.n  # a number for every component: now a list
        if a.name == "K_p" and law.name != "pi":
            raise SweepError(f"axis K_p: applies to the PI law only, not {law.name}")
    runs = plan(axes, samples, seed)
    _check_values(axes, runs, scenario.get("controller"))
    sha = scenario.model_sha256(model)
    docs = [apply(base, values, model) for values in runs]
    keys = [key_of(d, sha) for d in docs]
    return Study(base, axes, model, runs, docs, keys)


def _check_values(axes: list[Axis], runs: list[dict[str, Any]], controller: str) -> None:
    """Refuse, before any run, axis values no run could take: a duration that is not
    positive, or a gain a law of one's own does not take (its constructor refuses it)."""
    for a in axes:
        if a.name.startswith("identify."):
            from apfc.study.identified import check

            why = check(a.name, [r[a.name] for r in runs])
            if why:
                raise SweepError(why)
        if a.name == "duration":
            bad = [r[a.name] for r in runs if not (math.isfinite(r[a.name]) and r[a.name] > 0)]
            if bad:
                raise SweepError(f"axis duration: a duration must be positive and finite, got {bad[0]:g}")
        gain = a.name.split(".")[0]
        if gain in ("K_i", "K_p") and ":" in controller:
            from apfc.controllers import make

            try:
                make(controller, **{gain: runs[0][a.name]})
            except ValueError as err:
                raise SweepError(f"axis {a.name}: the law {controller} does not take {gain}={runs[0][a.name]:g} "
                                 f"({err})") from None


def _check_resumed(table: Table, study: Study, out: str | Path) -> None:
    """Refuse a table that holds runs of another study (same axes, other settings: the
    rows would mix), and run again the rows whose axis cells contradict their key."""
    planned = dict(zip(study.keys, study.runs, strict=True))
    foreign = [k for k in table.rows if k not in planned]
    if foreign:
        raise SweepError(f"--out: {out} holds {len(foreign)} run(s) of another study (the same axes with other "
                         "settings or values); give another --out, or remove those rows")
    edited = []
    for key, row in table.rows.items():
        try:
            same = all(float(row[name]) == value for name, value in planned[key].items())
            typed(row)  # every outcome a number or empty
            same = same and row["status"] in ("ok", "failed")
        except ValueError:
            same = False
        if not same:
            edited.append(key)
    for key in edited:
        del table.rows[key]
    if edited:
        table.drop(edited)
        print(f"apfc sweep: {len(edited)} row(s) of {out} contradict their key (edited?): running them again",
              file=sys.stderr)


class StudyFailed(RuntimeError):
    """The study stopped before its end: its table could not be written (a full disk) or
    its scheduler was lost. The rows written so far stand; a resume runs the rest."""


class StudyInterrupted(KeyboardInterrupt):
    """A study stopped by SIGINT or SIGTERM (``signum``); its rows so far are in the table."""

    def __init__(self, message: str, signum: int | None = None) -> None:
        super().__init__(message)
        self.signum = signum


class _Signals:
    """SIGINT and SIGTERM recorded, not raised, while a study runs (main thread only): a
    signal between two runs would otherwise raise inside CasADi, which can swallow it. A
    run's own handlers (apfc.stops) take over during the run and hand a signal back here."""

    def __init__(self, active: bool = True) -> None:
        import signal
        import threading

        self.signum: int | None = None
        self._saved: dict[int, Any] = {}  # signal: its handler before
        if active and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._saved[sig] = signal.signal(sig, self._record)

    def _record(self, signum: int, frame: FrameType | None) -> None:
        self.signum = self.signum or signum
        stops.record(signum)

    def received(self) -> int | None:
        """The signal that stops the study: this study's, or one the command received
        before (during its set-up, where CasADi may have swallowed it)."""
        import signal

        pending = stops.pending()
        return self.signum or (None if pending is None else signal.SIGTERM if pending == "SIGTERM" else signal.SIGINT)

    def restore(self) -> None:
        import signal

        for sig, old in self._saved.items():
            signal.signal(sig, old)
        self._saved.clear()


class _Progress:
    """tqdm on a terminal (if installed), else a line every 10 s and at the end."""

    def __init__(self, total: int, done: int, enabled: bool | None):
        self.total, self.done, self.failed, self.start = total, done, 0, time.perf_counter()
        self.new = 0
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.bar, self.last = None, self.start
        if self.enabled and sys.stderr.isatty():
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, initial=done, unit="run", file=sys.stderr, smoothing=0.1)
            except ImportError:
                pass

    def update(self, row: dict[str, Any]) -> None:
        self.done += 1
        self.new += 1
        self.failed += row["status"] != "ok"
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(failed=self.failed)
            return
        now = time.perf_counter()
        if self.enabled and (now - self.last > 10.0 or self.done == self.total):
            rate = self.new / (now - self.start) * 60.0
            eta = (self.total - self.done) / rate if rate > 0 else math.inf
            print(f"  {self.done}/{self.total} runs ({self.failed} failed), {rate:.1f} runs/min, "
                  f"ETA {eta:.1f} min", file=sys.stderr)
            self.last = now

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def sweep(scenario: dict[str, Any] | str | Path | Scenario, grid: Iterable[str | Axis] = (),
          random: Iterable[str | Axis] = (), *, out: str | Path, samples: int = 1, seed: int = 0, workers: int = 1,
          scheduler: str | None = None, progress: bool | None = None, max_events: int = 100_000,
          max_seconds: float | None = None, identify: bool = False) -> list[dict[str, Any]]:
    """A study from Python, as ``apfc sweep`` runs it: ``scenario`` a dict of settings
    (the keys of a scenario file), a scenario file's path or an ``apfc.scenario.Scenario``;
    ``grid``/``random`` axis texts as the flags take them (``"K_i=200:1000:5"``,
    ``"set.m=uniform(3.5,6.5)"``) or Axis objects. Returns the table: one dict per run in
    plan order (axis values and outcome columns, numbers as numbers, None where empty).
    ``identify``: each run's log is also identified (the ``ident_*`` columns)."""
    from apfc.scenario import Scenario

    if isinstance(scenario, dict):
        sc = Scenario()
        sc.update(scenario, lambda k: f"scenario: {k}")
    elif isinstance(scenario, (str, Path)):
        sc = Scenario.from_file(scenario)
    else:
        sc = scenario
    axes = [a if isinstance(a, Axis) else parse_grid(a) for a in grid]
    axes += [a if isinstance(a, Axis) else parse_random(a) for a in random]
    rows = run(sc, axes, out, samples=samples, seed=seed, workers=workers, scheduler=scheduler,
               progress=progress, max_events=max_events, max_seconds=max_seconds, identify=identify)
    return [typed(r) for r in rows]


def run(scenario: Scenario, axes: list[Axis], out: str | Path, *, samples: int = 1, seed: int = 0, workers: int = 1,
        scheduler: str | None = None, progress: bool | None = None, max_events: int = 100_000,
        max_seconds: float | None = None, identify: bool = False) -> list[dict[str, Any]]:
    """Run the study and return its table as written (one dict of cells per run, in plan
    order). Rows are appended to ``out`` as runs finish; runs whose key ``out`` already
    holds are skipped."""
    if isinstance(workers, bool) or int(workers) != workers or not 1 <= workers <= 256:
        raise SweepError(f"--workers must be an integer in [1, 256], got {workers}")
    study = prepare(scenario, axes, samples, seed, max_seconds, identify)
    table = Table(Path(out), study.columns)
    try:
        _check_resumed(table, study, out)
    except BaseException:
        table.release()
        raise
    todo = [i for i, k in enumerate(study.keys) if k not in table.rows]
    if len(todo) < len(study.keys):  # a resumed study says what it found
        print(f"apfc sweep: resuming: {len(study.keys) - len(todo)} of {len(study.keys)} runs are already in {out}; "
              f"running the other {len(todo)}", file=sys.stderr)
    bar = _Progress(len(study.keys), len(study.keys) - len(todo), progress)
    options = {"max_events": max_events, "max_seconds": max_seconds}
    interrupted = False
    failure: OSError | SchedulerLost | None = None
    caught = _Signals(active=scheduler is None and int(workers) <= 1)  # elsewhere Ctrl-C raises as usual
    try:
        for j, row in execute([study.docs[i] for i in todo], options, int(workers), scheduler):
            if row["status"] == "interrupted" or caught.received():  # stop, keep the rows so far
                interrupted = True
                if row["status"] == "interrupted" and not caught.signum:
                    import signal

                    caught.signum = signal.SIGTERM if "SIGTERM" in row["message"] else signal.SIGINT
                break
            i = todo[j]
            row.update({a.name: study.runs[i][a.name] for a in study.axes})
            row[KEY] = study.keys[i]
            try:
                table.add(row)
            except OSError as err:  # a full disk: stop, keep what is written
                failure = err
                break
            bar.update(row)
    except SchedulerLost as err:
        failure = err
    except KeyboardInterrupt as err:  # with workers or a scheduler, signals raise here
        interrupted = True
        if not caught.signum:
            import signal

            caught.signum = getattr(err, "signum", None) or signal.SIGINT  # SIGTERM (apfc's Terminated) kept
    finally:
        caught.restore()
        bar.close()
        try:
            table.close(study.keys)
        except OSError as err:
            failure = failure or err
    if isinstance(failure, SchedulerLost):
        raise StudyFailed(f"{failure}: {len(table.rows)} of {len(study.keys)} runs are in {out}; run the same "
                          "command again to resume")
    if failure is not None:
        raise StudyFailed(f"--out: cannot write {out} ({failure.strerror or failure}): {len(table.rows)} of "
                          f"{len(study.keys)} runs are in it (a row the failure cut is run again); free space "
                          "and run the same command again to resume")
    if interrupted or caught.received():
        caught.signum = caught.received()
        raise StudyInterrupted(f"{len(table.rows)} of {len(study.keys)} runs are in {out}; "
                               "run the same command again to resume", caught.signum)
    rows = [table.rows[k] for k in study.keys]
    parquet(Path(out), rows, study.columns)
    return rows
