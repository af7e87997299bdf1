"""A Simulator's and a run's inputs checked: its numbers, the sensor, per-joint values, the
start and the gains a run may change; each refusal a ValueError of one line naming the input."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, TypedDict

import numpy as np

from apfc.closed_loop import Sensor
from apfc.desired import finite

__all__ = ["ATOL_RANGE", "RTOL_RANGE", "components", "gain_vector", "in_operating_range", "in_range", "numbers",
           "positive", "sensor", "start", "ForceLike", "Nominal", "Numbers", "Params", "PerJoint", "RunGains",
           "RunOptions", "SensorLike"]

RTOL_RANGE, ATOL_RANGE = (1e-14, 0.1), (1e-20, 1.0)

# The inputs' types, as the signatures of a Simulator and its run name them:
Numbers = float | Sequence[float]  # a number (one joint; n joints: each alike) or n numbers
PerJoint = Numbers | np.ndarray  # likewise, or n numbers in an array (a run's start)
ForceLike = float | str | Sequence[float | str]  # F_d: a number or an expression of t (one joint), or n of them
SensorLike = Sensor | Sequence[float]  # a Sensor, or (stiffness, damping)
Params = dict[str, float]  # {parameter: value}, the model's defaults for the others (``Model.params``)
RunGains = dict[str, float | Sequence[float] | dict[str, float]]  # K_i, K_p (a number or n); gamma {group: gain}
# the nominal run's scenario, default_gains' keywords by name (duration, q0, qdot0, params, max_seconds): Any,
# as each has its own type (a TypedDict would hold every caller's dict literal to it)
Nominal = dict[str, Any]


class RunOptions(TypedDict, total=False):
    """The keywords of ``Simulator.run`` after ``duration`` (``apfc.simulate.simulate`` passes them on)."""

    q0: PerJoint | None
    qdot0: PerJoint | None
    int_F_err0: PerJoint
    params: Params | None
    F_d: Numbers | None
    progress: bool | None
    gains: RunGains | None


def positive(name, value) -> float:
    """``value`` as a positive finite float, or a ValueError naming ``name``."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be positive and finite, got {value}")
    return value


def in_range(name, value, bounds) -> float:
    """``value`` positive and within ``bounds`` (inclusive)."""
    value = positive(name, value)
    if not bounds[0] <= value <= bounds[1]:
        raise ValueError(f"{name} must be in [{bounds[0]:g}, {bounds[1]:g}], got {value:g}")
    return value


def numbers(rtol, atol, dt, max_events=1, max_seconds=None, check_step=None) -> tuple:
    """(rtol, atol, max_events, max_seconds, dt, check_step) checked in that order (the
    order a Simulator refuses them in): a scenario checks its rtol, atol and dt with it
    before the nominal run behind default gains, which they would not let run."""
    rtol, atol = in_range("rtol", rtol, RTOL_RANGE), in_range("atol", atol, ATOL_RANGE)
    if int(max_events) != max_events or max_events < 1:
        raise ValueError(f"max_events must be a positive integer, got {max_events}")
    max_seconds = None if max_seconds is None else positive("max_seconds", max_seconds)
    dt = positive("dt", dt)
    check_step = None if check_step is None else positive("check_step", check_step)
    return rtol, atol, int(max_events), max_seconds, dt, check_step


def sensor(value) -> Sensor | None:
    """A Sensor, a pair (stiffness, damping) as one, or None (the rigid attachment)."""
    if value is None or isinstance(value, Sensor):
        return value
    if not (isinstance(value, (tuple, list)) and len(value) in (1, 2)):
        raise ValueError(f"sensor must be a Sensor(stiffness, damping) or a pair (stiffness, damping), "
                         f"got {value!r}")
    return Sensor(*value)


def components(model, name, value) -> np.ndarray:
    """``value`` as n finite numbers: a number (one joint; for n joints, all alike) or n."""
    n = model.n
    vals = np.atleast_1d(np.array(value, dtype=object))
    if vals.ndim != 1 or len(vals) not in (1, n):
        raise ValueError(f"{name} must be a number or {n} numbers "
                         f"({', '.join(model.coordinates)}), got {value!r}")
    out = np.array([finite(name, v) for v in vals])
    return np.repeat(out, n) if len(out) == 1 else out


def start(model, q0, qdot0, int_F_err0) -> tuple:
    """(q0, qdot0, int_F_err0) of a run as n numbers each; q0 and qdot0 by default the
    mechanism file's [start], else 0."""
    q0 = model.start.get("q0", 0.0) if q0 is None else q0
    qdot0 = model.start.get("qdot0", 0.0) if qdot0 is None else qdot0
    return tuple(components(model, nm, v) for nm, v in (("q0", q0), ("qdot0", qdot0), ("int_F_err0", int_F_err0)))


def in_operating_range(model, q0) -> None:
    """Refuse a start q0 outside the model's operating range (its file's q_range)."""
    n = model.n
    for i, (name, value) in enumerate(zip(model.coordinates, q0, strict=True)):
        rng = model.q_ranges[i] if model.q_ranges else None
        if rng is not None and not rng[0] <= value <= rng[1]:
            label = "q0" if n == 1 else f"q0 ({name})"
            field = "q_range" if n == 1 else f"q_range[{i + 1}]"
            raise ValueError(f"{label} = {value:g} is outside the operating range of {model.name}, "
                             f"{field} = [{rng[0]:g}, {rng[1]:g}] (its file's kinematics.{field})")


def gain_vector(model, order, base: dict, gains: dict | None) -> np.ndarray:
    """The gains of a run as the closed loop's last parameters (their names in ``order``):
    ``base`` ({name: values}, a Simulator's), with ``gains`` ({name: value}) in their place."""
    if gains is not None and not isinstance(gains, dict):
        raise ValueError(f"gains: expected {{name: value}} (K_i, K_p, gamma), got {type(gains).__name__} "
                         f"{str(gains)[:60]}")
    if gains and not base:
        raise ValueError("gains: this Simulator's law has no gains that a run may change (build it with "
                         "tunable=True, for a continuous built-in law); build a Simulator for each")
    out = {k: v.copy() for k, v in base.items()}
    for name, value in (gains or {}).items():
        if name not in out:
            raise ValueError(f"gains: {name!r} is not a gain a run of this law may change "
                             f"({', '.join(out)})")
        if name == "gamma":
            if not isinstance(value, dict):
                raise ValueError(f"gains: gamma must be {{group: gain}}, got {value!r}")
            for i, group, v in model.spelled("gains: gamma", value):
                out[name][i] = positive(f"gamma[{group}]", v)
            continue
        vals = np.atleast_1d(np.array(value, dtype=object)).ravel()
        size = len(out[name])
        if len(vals) not in (1, size):
            raise ValueError(f"gains: {name} must be {'a number' if size == 1 else f'a number or {size} numbers'}, "
                             f"got {value!r}")
        out[name][:] = [positive(name, v) for v in vals] if len(vals) == size else positive(name, vals[0])
    return np.concatenate([out[k] for k in order]) if out else np.zeros(0)
