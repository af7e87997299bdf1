"""One run of a study, in whatever process runs it: its settings (the base scenario with
its axis values) and key, a Simulator reused across runs that differ only in what a run
takes, and its row of outcomes; any failure is the row's status and message."""

from __future__ import annotations

import copy
import hashlib
import json
import time
from collections import OrderedDict

import numpy as np

from apfc.study.axes import COMPONENT

__all__ = ["COLUMNS", "RUN_KEYS", "apply", "key_of", "one_line", "run_one"]


COLUMNS = ("status", "message", "final_F_err", "settling_time", "contacts", "max_F_err_after_contact", "wall_s")


RUN_KEYS = ("duration", "q0", "qdot0", "set")  # what Simulator.run takes: no new Simulator for these


def apply(base: dict, values: dict, model) -> dict:
    """The settings of one run: the resolved base scenario with its axis values."""
    doc = copy.deepcopy(base)
    for name, v in values.items():
        if name.startswith("set."):
            doc["set"][name[4:]] = v
        elif name.startswith("identify."):
            doc["identify"][name[9:]] = v
        elif name.startswith("gamma."):
            doc["gamma"][model.group(name[6:])] = v
        elif COMPONENT.fullmatch(name):
            base_name, i = name.split(".")
            doc[base_name] = list(doc[base_name])
            doc[base_name][int(i) - 1] = v
        elif name in ("q0", "qdot0", "K_i", "F_d") and isinstance(doc.get(name), list):
            doc[name] = [v] * len(doc[name])
        else:
            doc[name] = v
    return doc


KEY = "settings_digest"  # the table's last column: the run's identity for a resume
LEGACY_KEY = "key"        # its name in tables written before (read as the same column)


def key_of(doc: dict, model_sha256: str) -> str:
    """The run's key, the table's ``settings_digest``: the first 20 hex digits (80 bits)
    of the SHA-256 of its settings and of the model file's SHA-256."""
    text = json.dumps({"settings": doc, "model_sha256": model_sha256}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


_SIMULATORS: OrderedDict = OrderedDict()  # per process: Simulators by their build settings


_CACHE_SIZE = 8
TUNABLE = ("K_i", "K_p", "gamma")  # a continuous built-in law's gains: a run's, not a Simulator's (``tunable``)


def _per_run(doc: dict) -> dict:
    """What a run of ``doc`` gives its Simulator's ``run`` beyond RUN_KEYS: a continuous
    built-in law's gains (K_i, K_p, the complete gamma of a resolved scenario) and a
    constant F_d, so that a study over them reuses one Simulator (same bits: a test)."""
    if "rate" in doc or doc.get("controller") not in ("pi", "nonadaptive", "adaptive"):
        return {}
    out = {"gains": {k: doc[k] for k in TUNABLE if k in doc}}
    F_d = doc.get("F_d")
    if F_d is not None and all(isinstance(v, (int, float)) for v in (F_d if isinstance(F_d, list) else [F_d])):
        out["F_d"] = F_d
    return out


def _simulator(doc: dict):
    from apfc.scenario import Scenario

    per_run = _per_run(doc)
    build = {k: v for k, v in doc.items() if k not in (*RUN_KEYS, "identify")}
    # the key leaves out what each run gives; the first doc of a key builds the Simulator
    key = json.dumps({k: v for k, v in build.items() if k not in (*per_run.get("gains", ()), *(
        ("F_d",) if "F_d" in per_run else ()))}, sort_keys=True)
    if key in _SIMULATORS:
        _SIMULATORS.move_to_end(key)
        return _SIMULATORS[key], per_run
    sc = Scenario()
    sc.update(build, lambda k: f"sweep: {k}")
    sim = sc.simulator(tunable=bool(per_run))[0]
    _SIMULATORS[key] = sim
    if len(_SIMULATORS) > _CACHE_SIZE:
        _SIMULATORS.popitem(last=False)
    return sim, per_run


def _metrics(r) -> dict:
    err = np.abs(r.F_err) if r.n == 1 else np.linalg.norm(r.F_err, axis=1)
    contacts = [e.t for e in r.events if e.kind == "contact"]
    after = err[r.t >= contacts[0]] if contacts else np.zeros(0)
    settle = r.settling_time()
    return {"final_F_err": float(err[-1]), "settling_time": "" if settle is None else settle,
            "contacts": len(contacts), "max_F_err_after_contact": float(after.max()) if len(after) else ""}


_LAST: dict = {}  # per process: the last run's settings (but its identification's) and result


def _run(sim, doc: dict, per_run: dict):
    """The run of ``doc``; the previous one's result again where only the identification's
    settings differ (a study over the log's noise simulates its run once)."""
    key = json.dumps({k: v for k, v in doc.items() if k != "identify"}, sort_keys=True)
    if "identify" in doc and _LAST.get("key") == key:
        return _LAST["result"]
    r = sim.run(doc["duration"], q0=doc["q0"], qdot0=doc["qdot0"], params=doc["set"], progress=False, **per_run)
    _LAST.clear()
    if "identify" in doc:
        _LAST.update(key=key, result=r)
    return r


def run_one(doc: dict, options: dict | None = None) -> dict:
    """Run one study point (its full settings ``doc``) and return its outcome columns.
    ``options``: ``max_events``, ``max_seconds`` (budgets of the run). Any failure is the
    row's status and message. A run interrupted by a signal has status ``interrupted``:
    the caller must not record it (it is to be run again)."""
    from apfc.simulate import SimulationError, SimulationStopped

    options = options or {}
    t0 = time.perf_counter()
    row: dict[str, object] = {"status": "ok", "message": "", "final_F_err": "", "settling_time": "", "contacts": "",
                              "max_F_err_after_contact": ""}
    if "identify" in doc:
        from apfc.study.identified import COLUMNS as IDENTIFIED

        row.update(dict.fromkeys(IDENTIFIED, ""))
    try:
        sim, per_run = _simulator(doc)
        sim.max_events = int(options.get("max_events", 100_000))
        sim.max_seconds = options.get("max_seconds")
        r = _run(sim, doc, per_run)
        row.update(_metrics(r))
        if "identify" in doc:
            from apfc.study.identified import outcome

            try:
                row.update(outcome(doc["identify"], r, sim.model, doc["set"]))
            except ValueError as err:
                row.update(status="failed", message=f"identify: {one_line(err).removeprefix('identify: ')}")
    except SimulationError as err:  # a solver stop, a budget or a signal (SimulationStopped)
        signalled = isinstance(err, SimulationStopped) and err.reason in ("SIGINT", "SIGTERM")
        row.update(status="interrupted" if signalled else "failed", message=one_line(err))
        if not signalled and err.result is not None and len(err.result.t):
            row["contacts"] = _metrics(err.result)["contacts"]  # made before it failed
    except (ValueError, KeyError, RuntimeError, ArithmeticError) as err:
        row.update(status="failed", message=one_line(err))
    row["wall_s"] = time.perf_counter() - t0
    return row


def one_line(err: BaseException) -> str:
    lines = str(err.args[0] if isinstance(err, KeyError) and err.args else err).strip().splitlines()
    text = lines[0] if lines else type(err).__name__
    return text if len(text) <= 300 else text[:297] + "..."
