"""Scenarios: everything one run needs, from a file, flags, or the record of a run.

A scenario is a table of settings (the keys of :mod:`apfc.scenario_keys`). ``apfc
simulate`` reads it from ``--scenario FILE`` (TOML, or the JSON a run wrote), lets its flags
override it, checks every value against the model with one-line errors naming the flag or
field, builds the Simulator and runs it. Every run writes ``<stem>.json`` beside its CSV: the scenario
*resolved* (every parameter, every gain, the initial estimates) with the model's SHA-256
and the package versions, so that ``apfc simulate --scenario run.json`` runs it again.
"""

from __future__ import annotations

import difflib
import functools
import hashlib
import importlib.metadata
import json
import math
import platform
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from apfc.model import short as _short
from apfc.scenario_keys import CONTROLLER_KEYS, DEFAULTS, KEYS, SAMPLING

__all__ = ["ScenarioError", "Scenario"]

MAX_RECORD_EVERY = 10**9  # samples between two recorded ones, at most
RECORD = "record"  # the table of a run's record that is not a setting
MAX_FILE = 1_000_000  # bytes: a scenario or a record is a page of settings


class ScenarioError(ValueError):
    """A setting is unknown or invalid; the message names the flag or field."""


def _versions() -> dict:
    out = {"python": platform.python_version()}
    for dist in ("apfc", "casadi", "numpy"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "unknown"
    return out


def _sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _floats(value, where):
    """``value`` with every integer (in lists and tables too) as a float; an integer
    beyond float range (TOML allows any) refused by field."""
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        try:
            return float(value)
        except OverflowError:
            raise ScenarioError(f"{where()}: {str(value)[:20]}... is beyond float range") from None
    if isinstance(value, list):
        return [_floats(v, where) for v in value]
    if isinstance(value, dict):
        return {k: _floats(v, lambda k=k: f"{where()}: {str(k)[:80]}") for k, v in value.items()}
    return value


@dataclass
class Scenario:
    """Settings and, for each, where it came from (a flag or a file's field)."""

    settings: dict = field(default_factory=dict)
    origin: dict = field(default_factory=dict)
    record: dict = field(default_factory=dict)  # from a run's JSON: model_sha256, ...
    from_files: set = field(default_factory=set)  # keys a file set (and no flag since)

    @classmethod
    def from_file(cls, path: str | Path) -> Scenario:
        """A scenario file: TOML, or the JSON record of a run (by suffix)."""
        path = Path(path)
        try:
            if not path.is_file():  # a FIFO or a device is not read (it may block or never end)
                raise ScenarioError(f"--scenario: {path}: " + ("no such file" if not path.exists() else
                                    "not a regular file (a scenario is a .toml or a run's .json)"))
            with open(path, "rb") as fh:
                raw = fh.read(MAX_FILE + 1)
            if len(raw) > MAX_FILE:
                raise ScenarioError(f"--scenario: {path}: over {MAX_FILE} bytes, not a scenario")
            text = raw.decode("utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ScenarioError(f"--scenario: cannot read {path}: {getattr(err, 'strerror', None) or err}") from None
        kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
        try:
            doc = json.loads(text) if kind == "JSON" else tomllib.loads(text)
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as err:
            raise ScenarioError(f"{path}: not valid {kind}: {err}") from None
        except RecursionError:
            raise ScenarioError(f"{path}: not a scenario: nested too deep") from None
        if not isinstance(doc, dict):
            raise ScenarioError(f"{path}: expected a table of settings")
        sc = cls()
        record = doc.pop(RECORD, {})
        sc.record = record if isinstance(record, dict) else {}
        sc.origin[RECORD] = f"{path}: {RECORD}"
        model = doc.get("model")
        if isinstance(model, str) and model.endswith(".py") and not Path(model).is_absolute():
            doc["model"] = str(path.parent / model)  # a path relative to the scenario file
        sc.update(doc, lambda key: f"{path}: {key if len(key) <= 80 else key[:77] + '...'}", from_file=True)
        return sc

    def update(self, values: dict, where, from_file: bool = False) -> None:
        """Set ``values`` (key: value; None means unset), ``where(key)`` naming each;
        ``from_file``: they come from a file's text (which may not name code to run)."""
        for key, raw in values.items():
            if raw is None:
                continue
            (self.from_files.add if from_file else self.from_files.discard)(key)
            if key not in KEYS:
                near = difflib.get_close_matches(key, list(KEYS), n=1)
                hint = f"; did you mean {near[0]!r}?" if near else f"; settings are {', '.join(KEYS)}"
                raise ScenarioError(f"{where(key)}: unknown setting{hint}")
            kind = KEYS[key][0]
            value = _floats(raw, functools.partial(where, key))  # from here on, every number is a float
            if kind == "bounds":
                self._set_bounds(value, where)
                continue
            if isinstance(kind, tuple) and list in kind and isinstance(value, list):
                allowed = (str, float) if str in kind else (float,)
                if not value or any(isinstance(v, bool) or not isinstance(v, allowed) for v in value):
                    what = "numbers or expressions" if str in kind else "numbers"
                    raise ScenarioError(f"{where(key)}: expected a list of {what}, got {_short(value)}")
            if (isinstance(value, bool) and kind is not bool) or not isinstance(value, kind):
                raise ScenarioError(f"{where(key)}: expected {getattr(kind, '__name__', 'a number or an expression')}, "
                                    f"got {type(value).__name__} {_short(value)}")
            if kind is dict:
                merged = dict(self.settings.get(key, {}))
                for name, v in value.items():
                    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                        raise ScenarioError(f"{where(key)}: {name}: expected a finite number, got {_short(v)}")
                    merged[name] = float(v)
                    self.origin[key, name] = where(key)
                value = merged
            self.settings[key] = value
            self.origin[key] = where(key)

    def _set_bounds(self, value, where) -> None:
        """bounds: {group: [lo, hi]}, merged into any given before; +-inf for an open side."""
        if not isinstance(value, dict):
            raise ScenarioError(f"{where('bounds')}: expected a table of [lo, hi] by parameter group, "
                                f"got {type(value).__name__} {_short(value)}")
        merged = dict(self.settings.get("bounds", {}))
        for name, pair in value.items():
            ok = (isinstance(pair, (list, tuple)) and len(pair) == 2
                  and all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in pair))
            if not ok:
                raise ScenarioError(f"{where('bounds')}: {name}: expected [lo, hi] (null or inf for an open side), "
                                    f"got {_short(pair)}")
            merged[name] = [None if v is None else float(v) for v in pair]
            self.origin["bounds", name] = where("bounds")
        self.settings["bounds"] = merged
        self.origin["bounds"] = where("bounds")

    def get(self, key):
        return self.settings.get(key, DEFAULTS.get(key))

    def where(self, key, name=None) -> str:
        return self.origin.get((key, name) if name is not None else key, f"scenario: {key}")

    # -- building the run ----------------------------------------------------------------
    def simulator(self, max_seconds: float | None = None, tunable: bool = False):
        """The Simulator and the keyword arguments of its ``run``, every value checked.
        ``max_seconds``: the wall-time budget of the nominal run that picks default
        adaptation gains, if one is needed (else ``apfc.simulate.NOMINAL_SECONDS``);
        ``tunable``: the Simulator's ``tunable`` (its law's gains parameters of a run)."""
        from apfc.controllers import CONTROLLERS, make
        from apfc.inputs import numbers
        from apfc.model import file_may_name, is_sha256, load
        from apfc.simulate import Simulator, resolve_gains

        controller = self.get("controller")
        if controller is None:
            raise ScenarioError("--controller: required (pi, nonadaptive or adaptive), or set it in --scenario")
        duration = self.get("duration")
        if not (math.isfinite(duration) and duration > 0):  # before any work: a nominal run, a study's rows
            raise ScenarioError(f"{self.where('duration')} must be positive and finite, got {duration:g}")
        own = ":" in controller
        if own and "controller" in self.from_files:  # a file's text never runs code
            raise ScenarioError(f"{self.where('controller')}: {_short(controller)} names a module to import (run); "
                                f"only --controller on the command line may: give --controller {controller}")
        if not own and controller not in CONTROLLERS:
            raise ScenarioError(f"{self.where('controller')}: unknown controller {_short(controller)}; "
                                f"choose one of {', '.join(sorted(CONTROLLERS))}")
        for key, laws in CONTROLLER_KEYS.items():
            if key in self.settings and controller not in laws:
                raise ScenarioError(f"{self.where(key)}: applies to the {' and '.join(laws)} law only, "
                                    f"not {controller}")
        sha = self.record.get("model_sha256")
        if sha is not None and not is_sha256(sha):
            raise ScenarioError(f"{self.where(RECORD)}.model_sha256: expected 64 hexadecimal digits, "
                                f"got {_short(sha)}")
        try:
            if "model" in self.from_files:
                file_may_name(self.get("model"), self.where("model"))
            model = load(self.get("model"), sha256=sha)  # the record's hash checked before the module runs
        except (ValueError, FileNotFoundError) as err:
            text = str(err)
            raise ScenarioError(text if text.startswith(self.where("model")) else
                                f"{self.where('model')}: {text}") from None
        for key, value in model.start.items():  # the mechanism file's default scenario
            if key not in self.settings:
                self.settings[key] = value
                self.origin[key] = f"{model.name}'s [start] {key}"
        q0 = self.get("q0")
        q0 = q0 if isinstance(q0, list) else [q0] * model.n
        if len(q0) != model.n:
            raise ScenarioError(f"{self.where('q0')}: {len(q0)} values for the {model.n} joints of {model.name} "
                                f"({', '.join(model.coordinates)})")
        for i, value in enumerate(q0):
            rng = model.q_ranges[i] if model.q_ranges else None
            if rng is not None and not rng[0] <= value <= rng[1]:
                label, field = (("q0", "q_range") if model.n == 1 else
                                (f"q0 ({model.coordinates[i]})", f"q_range[{i + 1}]"))
                raise ScenarioError(f"{self.where('q0')}: {label} = {value:g} is outside the operating range of "
                                    f"{model.name}, {field} = [{rng[0]:g}, {rng[1]:g}]")
        params = self.get("set") or {}
        for name in params:
            if name not in model.parameters:
                near = difflib.get_close_matches(name, model.parameters, n=1)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                raise ScenarioError(f"{self.where('set', name)}: {_short(name)} is not a parameter of "
                                    f"{model.name}{hint} (parameters: {', '.join(model.parameters)})")
        options = {}
        for key in ("K_i", "K_p"):
            if key in self.settings:
                options[key] = self.settings[key]
        for key in ("gamma", "theta0", "bounds"):
            if key in self.settings:
                options[key] = self._groups(model, key)
        for key in ("sigma", "dead_zone"):
            if key in self.settings:
                options[key] = self.settings[key]
        try:
            ctrl = make(controller, **options)
        except ValueError as err:
            named = ("K_i", "K_p", "gamma", "sigma", "dead_zone", "bounds")
            key = next((k for k in named if k in str(err)), "controller")
            raise ScenarioError(f"{self.where(key)}: {err}") from None
        sampling = [k for k in (*SAMPLING, "batches", "record_every") if k in self.settings and k != "tau_max"]
        if sampling and "rate" not in self.settings:
            raise ScenarioError(f"{self.where(sampling[0])}: applies to a sampled law only; give a rate too")
        if "rate" in self.settings and "dt" in self.settings and not self.record:
            raise ScenarioError(f"{self.where('dt')}: with a rate the output interval is the sample time "
                                "1/rate; give one of them")
        if "rate" in self.settings:
            from apfc.controllers import Sampled

            self.record_every()  # checked before any work
            kw = {k: self.settings[k] for k in SAMPLING if k in self.settings}
            try:
                ctrl = Sampled(ctrl, self.settings["rate"], **kw)
            except ValueError as err:
                key = next((k for k in ("rate", *SAMPLING) if str(err).startswith(k)), "rate")
                raise ScenarioError(f"{self.where(key)}: {err}") from None
        if "sensor_damping" in self.settings and "sensor_stiffness" not in self.settings:
            raise ScenarioError(f"{self.where('sensor_damping')}: applies to a compliant sensor only; "
                                "give a sensor stiffness too")
        if "sensor_stiffness" in self.settings:
            from apfc.closed_loop import Sensor

            try:
                kw_sensor = Sensor(self.settings["sensor_stiffness"], self.settings.get("sensor_damping", 0.0))
            except ValueError as err:
                key = "sensor_damping" if "damping" in str(err) else "sensor_stiffness"
                raise ScenarioError(f"{self.where(key)}: {err}") from None
        else:
            kw_sensor = None
        nominal = {"duration": self.get("duration"), "q0": self.get("q0"), "qdot0": self.get("qdot0"),
                   "params": params, **({"max_seconds": max_seconds} if max_seconds else {})}
        kw = {k: self.get(k) for k in ("rtol", "atol", "dt", "jit", "stop_outside_range")}
        kw["batches"] = self.settings.get("batches", True)
        kw["F_d"] = self.settings.get("F_d")  # None: the model's [start], else 2 N per component
        if "tau_max" in self.settings and "rate" not in self.settings:
            kw["tau_max"] = self.settings["tau_max"]  # continuous: the saturation's switches
        try:
            model.params(params)
        except ValueError as err:
            raise ScenarioError(f"{self.where('set')}: {err}") from None
        try:
            numbers(kw["rtol"], kw["atol"], kw["dt"])  # refused before the nominal run, as the Simulator would
            ctrl, filled = resolve_gains(model, ctrl, kw["F_d"], nominal)  # the nominal run, if a gain is missing
            sim = Simulator(model, ctrl, default_gains=filled, sensor=kw_sensor, tunable=tunable, **kw)
        except ValueError as err:
            if str(err).startswith("default adaptation gains"):  # the scenario's nominal run, not one flag
                raise ScenarioError(f"{err} (the rule runs the non-adaptive law over this scenario: its F_d, "
                                    "duration, q0 and parameters)") from None
            key = next((k for k in ("rtol", "atol", "dt", "F_d", "q0", "qdot0", "K_i", "K_p", "tau_max")
                        if str(err).startswith(k)),
                       "controller")
            msg = str(err).removeprefix("F_d: ")
            raise ScenarioError(f"{self.where(key)}: {msg}") from None
        run = {"q0": self.get("q0"), "qdot0": self.get("qdot0"), "params": params}
        return sim, run

    def record_every(self) -> int:
        """N of record_every, checked: a positive integer, at most ``MAX_RECORD_EVERY``."""
        n = self.settings.get("record_every", 1)
        if not (math.isfinite(n) and float(n) == int(n) and 1 <= n <= MAX_RECORD_EVERY):
            raise ScenarioError(f"{self.where('record_every')}: must be a whole number of samples from 1 to "
                                f"{MAX_RECORD_EVERY:.0e}, got {n:g}")
        return int(n)

    def _groups(self, model, key) -> dict:
        """``key``'s table ({group: value}) by the model's group names. Two spellings of
        one group from the same file or flags are refused; from two sources, the later
        (a flag over a file) wins, as for any setting."""
        out: dict[str, object] = {}
        spelt: dict[str, str] = {}
        for name, value in self.settings[key].items():
            try:
                group = model.group(name)
            except KeyError as err:
                raise ScenarioError(f"{self.where(key, name)}: {err.args[0]}") from None
            if group in out and self.where(key, spelt[group]) == self.where(key, name):
                raise ScenarioError(f"{self.where(key, name)}: {_short(spelt[group])} and {_short(name)} name the same "
                                    f"parameter group {group!r}; give it once")
            out.pop(group, None)
            out[group], spelt[group] = value, name
        return out

    @staticmethod
    def model_sha256(model) -> str:
        return _sha256(model.module.__file__)

    def resolved(self, sim) -> dict:
        """Every setting with its value in effect (parameters and gains complete)."""
        from apfc.controllers import Adaptive

        model, ctrl = sim.model, sim.controller
        out = {"model": self.get("model") if model.module.__name__.startswith("generated.")
               else str(Path(model.module.__file__).resolve()),
               "controller": self.get("controller") if ":" in self.get("controller") else ctrl.name}
        for k in ("duration", "dt", "rtol", "atol", "q0", "qdot0", "F_d"):
            out[k] = self.get(k)
        if self.get("jit") is not None:
            out["jit"] = self.get("jit")
        out["F_d"] = list(sim.F_d) if isinstance(sim.F_d, tuple) else sim.F_d  # as in effect
        out["dt"] = sim.dt  # a sampled law: the sample time
        K_i = getattr(getattr(ctrl, "inner", ctrl), "K_i", None)  # a law of your own may have none
        if K_i is not None:
            out["K_i"] = list(K_i) if isinstance(K_i, tuple) else K_i
        if hasattr(ctrl, "rate"):  # a sampled law: its sampling, then the inner law's gains
            out.update(rate=ctrl.rate, noise_F=ctrl.noise_F, noise_q=ctrl.noise_q, seed=ctrl.seed)
            if ctrl.tau_max is not None:
                out["tau_max"] = ctrl.tau_max
            if not sim.batches:
                out["batches"] = False
            if self.record_every() != 1:
                out["record_every"] = self.record_every()
            ctrl = ctrl.inner
        if sim.stop_outside_range:
            out["stop_outside_range"] = True
        if sim.tau_max is not None:
            out["tau_max"] = sim.tau_max
        if sim.sensor is not None:
            out.update(sensor_stiffness=sim.sensor.stiffness, sensor_damping=sim.sensor.damping)
        if ctrl.name == "pi":
            out["K_p"] = ctrl.K_p
        out["set"] = dict(zip(model.parameters, map(float, model.params(self.get("set") or {})), strict=True))
        if isinstance(ctrl, Adaptive):
            out["gamma"] = ctrl.gains(model)
            x0 = ctrl.initial_state(model)[model.n:]
            out["theta0"] = dict(zip(model.theta_names, map(float, x0), strict=True))
            if ctrl.sigma:
                out["sigma"] = ctrl.sigma
            if ctrl.dead_zone:
                out["dead_zone"] = ctrl.dead_zone
            if ctrl.bounds:  # an open side as null: JSON has no infinity
                out["bounds"] = {k: [v if math.isfinite(v) else None for v in pair] for k, pair in ctrl.bounds.items()}
        return out

    def record_of(self, sim, result) -> dict:
        """The JSON a run writes: the resolved scenario and a record table."""
        doc = self.resolved(sim)
        doc[RECORD] = {"model_sha256": self.model_sha256(sim.model), "versions": _versions(),
                       "status": result.status, "message": result.message, "summary": result.summary(),
                       "default_gains": sim.default_gains, "units": result.column_units(),
                       "parameter_units": dict(sim.model.parameter_units), "model_name": sim.model.name,
                       "theta_names": list(sim.model.theta_names)}
        return doc
