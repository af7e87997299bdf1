"""A study's axes and its plan: ``--grid`` and ``--random`` parsed with one-line errors,
and the runs they make (every grid combination times the draws of the random axes)."""

from __future__ import annotations

import difflib
import itertools
import math
import re
from dataclasses import dataclass

import numpy as np

__all__ = ["Axis", "COMPONENT", "MAX_RUNS", "SIMPLE", "SweepError", "parse_grid", "parse_random", "plan"]


SIMPLE = ("K_i", "K_p", "F_d", "q0", "qdot0", "duration", "rtol", "atol")


MAX_RUNS = 100_000  # planned up front, settings and key each: 1e5 runs take 2.4 s and 150 MB (1e6: 22 s, 1.1 GB)


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
# one draw of a random axis from its generator and the distribution's two parameters
_DRAW = {"uniform": lambda rng, p1, p2: rng.uniform(p1, p2), "normal": lambda rng, p1, p2: rng.normal(p1, p2),
         "loguniform": lambda rng, p1, p2: math.exp(rng.uniform(math.log(p1), math.log(p2)))}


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
        if self.dist is not None:  # random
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
    if name.startswith("identify."):
        from apfc.study.identified import DEFAULTS, DESCRIBE

        key = name.split(".", 1)[1]
        if key in DEFAULTS:
            return name
        near = difflib.get_close_matches(key, list(DEFAULTS), n=1)
        hint = f"; did you mean 'identify.{near[0]}'?" if near else ""
        raise SweepError(f"{flag}: unknown axis {name!r}{hint} (identify.KEY: {DESCRIBE})")
    same_letters = [n for n in SIMPLE if n.lower() == name.lower()]
    near = same_letters or difflib.get_close_matches(name, list(SIMPLE) + ["set.PARAM", "gamma.GROUP"], n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    raise SweepError(f"{flag}: unknown axis {name!r}{hint} (axes: set.PARAM, gamma.GROUP, identify.KEY, "
                     f"{', '.join(SIMPLE)}; for n joints also q0.I, qdot0.I, F_d.I, K_i.I, component I)")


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
        items = spec.split(",")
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
    if kind == "uniform" and not math.isfinite(b - a):
        raise SweepError(f"{flag} {name}: uniform(A, B) needs B - A within float range, got ({a:g}, {b:g})")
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
    rand = {a.name: a.dist for a in axes if a.dist is not None}  # the random axes' distributions
    if isinstance(samples, bool) or int(samples) != samples or samples < 1:
        raise SweepError(f"--samples must be a positive integer, got {samples}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise SweepError(f"--seed must be an integer >= 0, got {seed}")
    samples = int(samples) if rand else 1
    size = math.prod(len(a.values) for a in grid) * samples
    if size > MAX_RUNS:
        raise SweepError(f"{size} runs: more than the limit of {MAX_RUNS}; narrow the axes, or split the study "
                         "into several (one --out each)")
    draws = []
    for j in range(samples):
        rng = np.random.default_rng([int(seed), j])
        row = {}
        for name, (kind, p1, p2) in rand.items():
            row[name] = float(_DRAW[kind](rng, p1, p2))
        draws.append(row)
    runs: list[dict] = []
    for combo in itertools.product(*[a.values for a in grid]):
        point = dict(zip([a.name for a in grid], combo, strict=True))
        runs.extend({name: {**point, **d}[name] for name in names} for d in draws)
    return runs
