"""Studies: one base scenario, axes over its settings, many runs, one table.

An axis is a setting and its values: ``--grid NAME=V1,V2,...`` (or ``A:B:N``, N values
linearly spaced, ``log:A:B:N`` logarithmically) or ``--random NAME=uniform(A,B)``
(``normal(MU,SIGMA)``, ``loguniform(A,B)``) drawn ``samples`` times from ``seed``. The runs
are every combination of the grid values, times ``samples`` draws of the random axes (the
same draws at every grid point). NAME is ``set.PARAM`` (a model parameter), ``gamma.GROUP``
(an adaptation gain), ``K_i``, ``K_p``, ``F_d``, ``q0``, ``qdot0`` (for n joints: every
component alike), ``duration``, ``rtol`` or ``atol``.

The base scenario is resolved once, before any run: its parameters, its adaptation gains
(those it leaves to ``apfc.gains`` are computed at the base scenario and then held, so
that a study of the plant never retunes the law) and every other setting in effect.
A run is that scenario with its axis values: the row of a run is what ``apfc simulate``
gives for the same settings. Each run is keyed by the SHA-256 of its full settings and of
the model file; a table that already holds a key is not run again (resume).

Runs go to local processes (``workers``; each keeps its Simulators and reuses them for
runs that differ only in what a run takes: duration, initial state, parameters) or to a
dask.distributed scheduler, through the same function, ``run_one``. A failed run is a
row (status ``failed``, its message), never the end of the study.
"""

from __future__ import annotations

import copy
import csv
import difflib
import hashlib
import itertools
import json
import math
import os
import re
import sys
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Axis", "SweepError", "parse_grid", "parse_random", "plan", "sweep", "run", "run_one", "COLUMNS"]

SIMPLE = ("K_i", "K_p", "F_d", "q0", "qdot0", "duration", "rtol", "atol")
COLUMNS = ("status", "message", "final_F_err", "settling_time", "contacts", "max_F_err_after_contact", "wall_s")
RUN_KEYS = ("duration", "q0", "qdot0", "set")  # what Simulator.run takes: no new Simulator for these
MAX_RUNS = 1_000_000
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


class SweepError(ValueError):
    """A bad axis or study setting; the message is one line naming it."""


@dataclass(frozen=True)
class Axis:
    """A setting and its values: a grid (``values``) or a distribution (``dist``)."""

    name: str
    values: tuple = ()
    dist: tuple | None = None  # (kind, a, b)

    @property
    def random(self) -> bool:
        return self.dist is not None

    def describe(self) -> str:
        if self.random:
            kind, a, b = self.dist
            return f"{self.name} ~ {kind}({a:g}, {b:g})"
        return f"{self.name} in {len(self.values)} values [{min(self.values):g}, {max(self.values):g}]"


def _split(flag: str, text: str) -> tuple[str, str]:
    name, sep, spec = text.partition("=")
    name, spec = name.strip(), spec.strip()
    if not sep or not name or not spec:
        raise SweepError(f"{flag}: expected NAME=VALUES, got {text!r}")
    return _check_name(flag, name), spec


COMPONENT = re.compile(r"(q0|qdot0|F_d|K_i)\.([1-9])")  # one component of an n-joint setting


def _check_name(flag: str, name: str) -> str:
    if name in SIMPLE or (name.startswith(("set.", "gamma.")) and name.split(".", 1)[1].strip()):
        return name
    if COMPONENT.fullmatch(name):
        return name
    same_letters = [n for n in SIMPLE if n.lower() == name.lower()]
    near = same_letters or difflib.get_close_matches(name, list(SIMPLE) + ["set.PARAM", "gamma.GROUP"], n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    raise SweepError(f"{flag}: unknown axis {name!r}{hint} (axes: set.PARAM, gamma.GROUP, {', '.join(SIMPLE)}; "
                     "for n joints also q0.I, qdot0.I, F_d.I, K_i.I, component I)")


def _float(flag, name, text) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SweepError(f"{flag} {name}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise SweepError(f"{flag} {name}: {text!r} is not finite")
    return value


def _count(flag, name, text) -> int:
    try:
        n = int(text)
    except ValueError:
        raise SweepError(f"{flag} {name}: the count {text!r} is not an integer") from None
    if not 1 <= n <= MAX_RUNS:
        raise SweepError(f"{flag} {name}: the count must be in [1, {MAX_RUNS}], got {n}")
    return n


def parse_grid(text: str) -> Axis:
    """``NAME=V1,V2,...``, ``NAME=A:B:N`` or ``NAME=log:A:B:N``."""
    flag = "--grid"
    name, spec = _split(flag, text)
    parts = spec.split(":")
    if len(parts) == 4 and parts[0].strip() == "log":
        a, b = (_float(flag, name, v) for v in parts[1:3])
        n = _count(flag, name, parts[3])
        if a <= 0 or b <= 0:
            raise SweepError(f"{flag} {name}: a log range needs positive ends, got {a:g}:{b:g}")
        values = np.geomspace(a, b, n) if n > 1 else np.array([a])
    elif len(parts) == 3:
        a, b = (_float(flag, name, v) for v in parts[:2])
        n = _count(flag, name, parts[2])
        values = np.linspace(a, b, n) if n > 1 else np.array([a])
    elif len(parts) == 1:
        items = [v for v in spec.split(",")]
        if any(not v.strip() for v in items):
            raise SweepError(f"{flag} {name}: an empty value in {spec!r}")
        values = np.array([_float(flag, name, v) for v in items])
    else:
        raise SweepError(f"{flag} {name}: expected V1,V2,..., A:B:N or log:A:B:N, got {spec!r}")
    if len(values) > 1 and parts[0].strip() != "log" and len(parts) == 3 and a == b:
        raise SweepError(f"{flag} {name}: an empty range {a:g}:{b:g} with {n} values")
    values = np.array([float(f"{v:.12g}") for v in values])  # 800, not 799.9999999999995
    if len(set(values.tolist())) != len(values):
        raise SweepError(f"{flag} {name}: a value is repeated in {spec!r}")
    return Axis(name, tuple(float(v) for v in values))


def parse_random(text: str) -> Axis:
    """``NAME=uniform(A,B)``, ``NAME=normal(MU,SIGMA)`` or ``NAME=loguniform(A,B)``."""
    flag = "--random"
    name, spec = _split(flag, text)
    m = re.fullmatch(rf"(\w+)\(\s*({_NUMBER})\s*,\s*({_NUMBER})\s*\)", spec)
    if not m:
        raise SweepError(f"{flag} {name}: expected uniform(A,B), normal(MU,SIGMA) or loguniform(A,B), got {spec!r}")
    kind, a, b = m.group(1), float(m.group(2)), float(m.group(3))
    if kind not in ("uniform", "normal", "loguniform"):
        near = difflib.get_close_matches(kind, ["uniform", "normal", "loguniform"], n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise SweepError(f"{flag} {name}: unknown distribution {kind!r}{hint}")
    if not (math.isfinite(a) and math.isfinite(b)):
        raise SweepError(f"{flag} {name}: {spec!r} has a non-finite argument")
    if kind == "normal" and not b > 0:
        raise SweepError(f"{flag} {name}: normal(MU, SIGMA) needs SIGMA > 0, got {b:g}")
    if kind != "normal" and not a < b:
        raise SweepError(f"{flag} {name}: {kind}(A, B) needs A < B, got ({a:g}, {b:g})")
    if kind == "loguniform" and not a > 0:
        raise SweepError(f"{flag} {name}: loguniform(A, B) needs A > 0, got {a:g}")
    return Axis(name, dist=(kind, a, b))


def plan(axes: list[Axis], samples: int = 1, seed: int = 0) -> list[dict]:
    """The runs: {axis name: value} for every grid combination times ``samples`` draws
    of the random axes (draw j is the same at every grid point; it depends on ``seed``
    and j only)."""
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise SweepError(f"axis {dup!r} is given twice")
    grid = [a for a in axes if not a.random]
    rand = [a for a in axes if a.random]
    if isinstance(samples, bool) or int(samples) != samples or samples < 1:
        raise SweepError(f"--samples must be a positive integer, got {samples}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise SweepError(f"--seed must be an integer >= 0, got {seed}")
    samples = int(samples) if rand else 1
    size = math.prod(len(a.values) for a in grid) * samples
    if size > MAX_RUNS:
        raise SweepError(f"{size} runs: more than the limit of {MAX_RUNS}; narrow the axes")
    draws = []
    for j in range(samples):
        rng = np.random.default_rng([int(seed), j])
        row = {}
        for a in rand:
            kind, p1, p2 = a.dist
            v = {"uniform": lambda: rng.uniform(p1, p2), "normal": lambda: rng.normal(p1, p2),
                 "loguniform": lambda: math.exp(rng.uniform(math.log(p1), math.log(p2)))}[kind]()
            row[a.name] = float(v)
        draws.append(row)
    runs = []
    for combo in itertools.product(*[a.values for a in grid]):
        point = dict(zip([a.name for a in grid], combo))
        for d in draws:
            runs.append({name: {**point, **d}[name] for name in names})
    return runs


# -- one run --------------------------------------------------------------------------------

def apply(base: dict, values: dict, model) -> dict:
    """The settings of one run: the resolved base scenario with its axis values."""
    doc = copy.deepcopy(base)
    for name, v in values.items():
        if name.startswith("set."):
            doc["set"][name[4:]] = v
        elif name.startswith("gamma."):
            doc["gamma"][model.theta_names[model.theta_index(name[6:])]] = v
        elif COMPONENT.fullmatch(name):
            base_name, i = name.split(".")
            doc[base_name] = list(doc[base_name])
            doc[base_name][int(i) - 1] = v
        elif name in ("q0", "qdot0", "K_i", "F_d") and isinstance(doc.get(name), list):
            doc[name] = [v] * len(doc[name])
        else:
            doc[name] = v
    return doc


def key_of(doc: dict, model_sha256: str) -> str:
    """The run's key: SHA-256 of its settings and of the model file."""
    text = json.dumps({"settings": doc, "model_sha256": model_sha256}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


_SIMULATORS: OrderedDict = OrderedDict()  # per process: Simulators by their build settings
_CACHE_SIZE = 8


def _simulator(doc: dict):
    from apfc.scenario import Scenario

    build = {k: v for k, v in doc.items() if k not in RUN_KEYS}
    key = json.dumps(build, sort_keys=True)
    if key in _SIMULATORS:
        _SIMULATORS.move_to_end(key)
        return _SIMULATORS[key]
    sc = Scenario()
    sc.update(build, lambda k: f"sweep: {k}")
    sim = sc.simulator()[0]
    _SIMULATORS[key] = sim
    if len(_SIMULATORS) > _CACHE_SIZE:
        _SIMULATORS.popitem(last=False)
    return sim


def _metrics(r) -> dict:
    err = np.abs(r.F_err) if r.n == 1 else np.linalg.norm(r.F_err, axis=1)
    contacts = [e.t for e in r.events if e.kind == "contact"]
    after = err[r.t >= contacts[0]] if contacts else np.zeros(0)
    settle = r.settling_time()
    return {"final_F_err": float(err[-1]), "settling_time": "" if settle is None else settle,
            "contacts": len(contacts), "max_F_err_after_contact": float(after.max()) if len(after) else ""}


def run_one(doc: dict, options: dict | None = None) -> dict:
    """Run one study point (its full settings ``doc``) and return its outcome columns.
    ``options``: ``max_events``, ``max_seconds`` (budgets of the run). Any failure is the
    row's status and message. A run interrupted by a signal has status ``interrupted``:
    the caller must not record it (it is to be run again)."""
    from apfc.simulate import SimulationError, SimulationStopped

    options = options or {}
    t0 = time.perf_counter()
    row = {"status": "ok", "message": "", "final_F_err": "", "settling_time": "", "contacts": "",
           "max_F_err_after_contact": ""}
    try:
        sim = _simulator(doc)
        sim.max_events = int(options.get("max_events", 100_000))
        sim.max_seconds = options.get("max_seconds")
        r = sim.run(doc["duration"], q0=doc["q0"], qdot0=doc["qdot0"], params=doc["set"], progress=False)
        row.update(_metrics(r))
    except SimulationError as err:  # a solver stop, a budget or a signal (SimulationStopped)
        signalled = isinstance(err, SimulationStopped) and err.reason in ("SIGINT", "SIGTERM")
        row.update(status="interrupted" if signalled else "failed", message=_one_line(err))
        if not signalled and err.result is not None and len(err.result.t):
            row["contacts"] = _metrics(err.result)["contacts"]  # made before it failed
    except (ValueError, KeyError, RuntimeError, ArithmeticError) as err:
        row.update(status="failed", message=_one_line(err))
    row["wall_s"] = time.perf_counter() - t0
    return row


def _one_line(err) -> str:
    text = str(err.args[0] if isinstance(err, KeyError) and err.args else err).strip().splitlines()
    text = text[0] if text else type(err).__name__
    return text if len(text) <= 300 else text[:297] + "..."


# -- the table ------------------------------------------------------------------------------

def _cell(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v)


class Table:
    """The CSV a study writes: read on start (resume), appended run by run, flushed."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = Path(path), columns
        self.rows: dict[str, dict] = {}
        if self.path.exists():
            self._read()
        self._rewrite()  # whole rows only: a run cut off while being written is dropped
        self._fh = open(self.path, "a", newline="")
        self._writer = csv.writer(self._fh)

    def _read(self) -> None:
        try:
            with open(self.path, newline="") as fh:
                reader = csv.reader(fh)
                header = next(reader, None)
                if header is None:
                    return
                if header != self.columns:
                    raise SweepError(f"--out: {self.path} holds another study (its columns are "
                                     f"{', '.join(header)}); give another --out")
                for cells in reader:
                    if len(cells) == len(self.columns) and cells[-1] and cells[-1] not in self.rows:
                        self.rows[cells[-1]] = dict(zip(self.columns, cells))
        except (OSError, UnicodeDecodeError, csv.Error) as err:
            raise SweepError(f"--out: cannot read {self.path}: {err}") from None

    def _rewrite(self, order: list[str] | None = None) -> None:
        from apfc.files import atomic

        keys = list(self.rows)
        if order is not None:
            known = [k for k in order if k in self.rows]
            keys = known + [k for k in keys if k not in set(known)]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic(self.path, newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for k in keys:
                w.writerow([self.rows[k][c] for c in self.columns])

    def drop(self, keys) -> None:
        """Forget rows (already removed from ``rows``): the file is rewritten without them."""
        self._fh.close()
        self._rewrite()
        self._fh = open(self.path, "a", newline="")
        self._writer = csv.writer(self._fh)

    def add(self, row: dict) -> None:
        cells = {c: _cell(row.get(c, "")) for c in self.columns}
        self._writer.writerow([cells[c] for c in self.columns])
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.rows[cells["key"]] = cells

    def close(self, order: list[str]) -> None:
        self._fh.close()
        self._rewrite(order)


def _parquet(path: Path, table: list[dict], columns: list[str]) -> Path | None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    out = path.with_suffix(".parquet")
    data = {c: [row[c] for row in table] for c in columns}
    pq.write_table(pa.table(data), out)
    return out


# -- the study ------------------------------------------------------------------------------

@dataclass
class Study:
    """A planned study: the base settings, the axes, the runs (settings and keys)."""

    base: dict
    axes: list[Axis]
    model: object
    runs: list[dict]   # axis values per run
    docs: list[dict]   # full settings per run
    keys: list[str]

    @property
    def columns(self) -> list[str]:
        return [a.name for a in self.axes] + list(COLUMNS) + ["key"]


def prepare(scenario, axes: list[Axis], samples: int = 1, seed: int = 0) -> Study:
    """Resolve the base scenario once (apfc.scenario.Scenario), check the axes against its
    model and law, and plan the runs."""
    from apfc.controllers import Adaptive

    if not axes:
        raise SweepError("no axis: give at least one --grid or --random")
    sim, _ = scenario.simulator()
    model, ctrl = sim.model, sim.controller
    law = getattr(ctrl, "inner", ctrl)
    base = scenario.resolved(sim)
    base.pop("dt" if "rate" in base else "_", None)  # a sampled law's output interval is 1/rate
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
                model.theta_index(a.name[6:])
            except KeyError as err:
                raise SweepError(f"axis {a.name}: {err.args[0]}") from None
        m = COMPONENT.fullmatch(a.name)
        if m and (model.n == 1 or int(m.group(2)) > model.n):
            raise SweepError(f"axis {a.name}: " + (f"{model.name} has one joint: use {m.group(1)}" if model.n == 1 else
                             f"{model.name} has {model.n} joints: the axes are {m.group(1)}.1 ... {m.group(1)}.{model.n}"))
        if m and not isinstance(base.get(m.group(1)), list):
            base[m.group(1)] = [base[m.group(1)]] * model.n  # a number for every component: now a list
        if a.name == "K_p" and law.name != "pi":
            raise SweepError(f"axis K_p: applies to the PI law only, not {law.name}")
    runs = plan(axes, samples, seed)
    sha = scenario.model_sha256(model)
    docs = [apply(base, values, model) for values in runs]
    keys = [key_of(d, sha) for d in docs]
    return Study(base, axes, model, runs, docs, keys)


def _check_resumed(table: Table, study: Study, out) -> None:
    """Refuse a table that holds runs of another study (same axes, other settings: the
    rows would mix), and run again the rows whose axis cells contradict their key."""
    planned = dict(zip(study.keys, study.runs))
    foreign = [k for k in table.rows if k not in planned]
    if foreign:
        raise SweepError(f"--out: {out} holds {len(foreign)} run(s) of another study (the same axes with other "
                         "settings or values); give another --out, or remove those rows")
    edited = []
    for key, row in table.rows.items():
        try:
            same = all(float(row[name]) == value for name, value in planned[key].items())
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


class StudyInterrupted(KeyboardInterrupt):
    """A study stopped by SIGINT or SIGTERM (``signum``); its rows so far are in the table."""

    def __init__(self, message: str, signum=None):
        super().__init__(message)
        self.signum = signum


class _Signals:
    """SIGINT and SIGTERM recorded, not raised, while a study runs (main thread only): a
    signal between two runs would otherwise raise inside CasADi, which can swallow it. A
    run's own handlers (apfc.stops) take over during the run and hand a signal back here."""

    def __init__(self, active: bool = True):
        import signal
        import threading

        self.signum, self._saved = None, {}
        if active and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._saved[sig] = signal.signal(sig, self._record)

    def _record(self, signum, frame):
        self.signum = self.signum or signum

    def restore(self):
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

    def update(self, row: dict) -> None:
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


def _worker_init(parent: int) -> None:
    """In a local worker: exit as soon as the study's process is gone (killed, even by
    SIGKILL), rather than finish runs no one will record."""
    import threading

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _connect(Client, scheduler: str, seconds: float = 15.0):
    """A dask Client of ``scheduler``, or one line saying why not. Connecting runs in a
    thread given ``seconds``: dask can wait forever on a port that is not a scheduler's."""
    import threading

    box = {}

    def connect():
        try:
            box["client"] = Client(scheduler, timeout=seconds)
        except Exception as err:  # noqa: BLE001 - any failure to connect is one line
            box["error"] = err

    thread = threading.Thread(target=connect, daemon=True)
    thread.start()
    thread.join(seconds + 5.0)
    if "client" in box:
        return box["client"]
    why = _one_line(box["error"]) if "error" in box else f"no answer in {seconds + 5:g} s; is it a dask scheduler's address?"
    raise SweepError(f"--scheduler: cannot reach {scheduler}: {why}")


def _execute(docs, options, workers: int, scheduler: str | None):
    """Yield (index, row) as runs finish: in this process, in ``workers`` local processes,
    or on the dask.distributed scheduler at ``scheduler``."""
    if scheduler:
        try:
            from dask.distributed import Client, as_completed
        except ImportError:
            raise SweepError("--scheduler needs dask.distributed: pip install 'apfc[studies]' "
                             "(or distributed)") from None
        client = _connect(Client, scheduler)
        if not client.scheduler_info().get("workers"):
            print(f"apfc sweep: the scheduler at {scheduler} has no workers yet; waiting for them "
                  "(Ctrl-C stops)", file=sys.stderr)
        futures = client.map(run_one, docs, [options] * len(docs), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in as_completed(futures):
                yield index[fut.key], fut.result()
        finally:
            client.cancel(futures)
            client.close()
        return
    if workers <= 1:
        for i, doc in enumerate(docs):
            yield i, run_one(doc, options)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed as done

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))
    try:
        futures = {pool.submit(run_one, doc, options): i for i, doc in enumerate(docs)}
        for fut in done(futures):
            yield futures[fut], fut.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def sweep(scenario, grid=(), random=(), *, out: str | Path, samples: int = 1, seed: int = 0, workers: int = 1,
          scheduler: str | None = None, progress: bool | None = None, max_events: int = 100_000,
          max_seconds: float | None = None) -> list[dict]:
    """A study from Python, as ``apfc sweep`` runs it: ``scenario`` a dict of settings
    (the keys of a scenario file), a scenario file's path or an ``apfc.scenario.Scenario``;
    ``grid``/``random`` axis texts as the flags take them (``"K_i=200:1000:5"``,
    ``"set.m=uniform(3.5,6.5)"``) or Axis objects. Returns the table: one dict per run in
    plan order (axis values and outcome columns, numbers as numbers, None where empty)."""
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
               progress=progress, max_events=max_events, max_seconds=max_seconds)
    return [typed(r) for r in rows]


def typed(row: dict) -> dict:
    """A table row with numbers as numbers and empty cells as None."""
    out = {}
    for k, v in row.items():
        if k in ("status", "message", "key"):
            out[k] = v
        elif v == "" or v is None:
            out[k] = None
        elif k == "contacts":
            out[k] = int(v)
        else:
            out[k] = float(v)
    return out


def run(scenario, axes: list[Axis], out: str | Path, *, samples: int = 1, seed: int = 0, workers: int = 1,
        scheduler: str | None = None, progress: bool | None = None, max_events: int = 100_000,
        max_seconds: float | None = None) -> list[dict]:
    """Run the study and return its table as written (one dict of cells per run, in plan
    order). Rows are appended to ``out`` as runs finish; runs whose key ``out`` already
    holds are skipped."""
    if isinstance(workers, bool) or int(workers) != workers or not 1 <= workers <= 256:
        raise SweepError(f"--workers must be an integer in [1, 256], got {workers}")
    study = prepare(scenario, axes, samples, seed)
    table = Table(Path(out), study.columns)
    _check_resumed(table, study, out)
    todo = [i for i, k in enumerate(study.keys) if k not in table.rows]
    bar = _Progress(len(study.keys), len(study.keys) - len(todo), progress)
    options = {"max_events": max_events, "max_seconds": max_seconds}
    interrupted = False
    caught = _Signals(active=scheduler is None and int(workers) <= 1)  # elsewhere Ctrl-C raises as usual
    try:
        for j, row in _execute([study.docs[i] for i in todo], options, int(workers), scheduler):
            if row["status"] == "interrupted" or caught.signum:  # stop, keep the rows so far
                interrupted = True
                if row["status"] == "interrupted" and not caught.signum:
                    import signal

                    caught.signum = signal.SIGTERM if "SIGTERM" in row["message"] else signal.SIGINT
                break
            i = todo[j]
            row.update({a.name: study.runs[i][a.name] for a in study.axes}, key=study.keys[i])
            table.add(row)
            bar.update(row)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        caught.restore()
        bar.close()
        table.close(study.keys)
    if interrupted or caught.signum:
        raise StudyInterrupted(f"{len(table.rows)} of {len(study.keys)} runs are in {out}; "
                               "run the same command again to resume", caught.signum)
    rows = [table.rows[k] for k in study.keys]
    _parquet(Path(out), rows, study.columns)
    return rows
