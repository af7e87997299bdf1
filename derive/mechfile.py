"""Read a mechanism from a TOML file, safely, with one-line errors naming the field.

The format is ``TABLES`` and ``SCHEMA`` of :mod:`derive.mechfile_schema`: the tables and
keys a file may have, each with what it means. The reader refuses any other, naming the
nearest, and the docs' mechanism-file reference (docs/reference/mechanism-file.md) is
generated from them, so the two cannot disagree; ``derive/mechanisms/*.toml`` are worked
examples. Every expression is a string parsed by :mod:`derive.safe_expr` (nothing in a
file is run); a file with a ``[coordinates]`` table is read by :mod:`derive.multifile` (n
joints); a one-joint file's numbers on its operating range are checked by
:mod:`derive.mechfile_checks`.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import keyword
import re
import tomllib
import unicodedata
from collections import Counter
from pathlib import Path
from typing import NoReturn

import numpy as np
import sympy as sp

from derive import robotfile
from derive.bounded import read_bounded
from derive.mechanism import (
    FIELDS,
    MAX_SWITCHES,
    MAX_TERMS,
    Mechanism,
    MultiMechanism,
    Switch,
    column_names,
    expanded_terms,
    is_column_prefix,
    is_finite_number,
    q,
    qdot,
    x,
    xdot,
)
from derive.mechfile_checks import check_numbers
from derive.mechfile_schema import SCHEMA
from derive.safe_expr import FUNCTIONS, ExpressionError, parse

MAX_FILE = 16_000_000  # bytes: a larger file is refused before parsing
MAX_NAME = 64          # characters in a name (a mechanism's names a file)
MAX_PARAMETERS = 1000
MAX_UNIT = 32          # characters in a unit
UNIT = re.compile(r"[A-Za-z0-9 /*^.()%+-]+")
# Names a parameter or switch may not take: Python's keywords and the names expressions call.
FORBIDDEN = frozenset(keyword.kwlist) | frozenset(keyword.softkwlist) | frozenset(FUNCTIONS) | {"ifelse", "pi"}


def _short(text, limit: int = 80) -> str:
    """``text`` cut to ``limit`` characters for a one-line message."""
    text = str(text)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _nearest(key: str, valid) -> str:
    near = difflib.get_close_matches(key, sorted(valid), n=1)
    return f"; did you mean {near[0]!r}?" if near else f"; expected one of {', '.join(sorted(valid))}"


def _beyond_float(n: sp.Number) -> bool:
    """Whether the exact number ``n`` (1e15**20*1e15**20 is the integer 10**600) has no
    float near it: every evaluation would overflow, or be zero."""
    try:
        v = abs(float(n))
    except OverflowError:
        return True
    return v > 1e300 or (v < 1e-300 and n != 0)


class MechanismFileError(ValueError):
    """A mechanism file is malformed; the message is one line naming file and field."""


def load(path: str | Path, source: str | None = None) -> Mechanism | MultiMechanism | robotfile.RobotMechanism:
    """Parse ``path`` into a validated :class:`Mechanism` (nothing in it is executed)."""
    path = Path(path)
    where = source or _printable(str(path))
    raw = read_bounded(path, where, MAX_FILE, MechanismFileError)
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise MechanismFileError(f"{where}: not valid TOML: {_short(err, 200)}") from None
    except RecursionError:
        raise MechanismFileError(f"{where}: not valid TOML: nested too deeply") from None
    try:
        mech = _Reader(doc, where, path.parent).mechanism()
    except RecursionError:
        raise MechanismFileError(f"{where}: an expression is nested too deeply") from None
    return dataclasses.replace(mech, source_sha256=hashlib.sha256(raw).hexdigest())


def _printable(text: str) -> str:
    """``text`` as it may appear in messages and generated comments: printable, else repr()."""
    return text if text.isprintable() else repr(text)


class _Reader:
    def __init__(self, doc: dict, where: str, folder: Path | None = None):
        self.doc, self.where = doc, where
        self.folder = folder or Path(".")  # the file's own folder: what it names is relative to it
        self.fields = {f: f for f in FIELDS.values()}  # file field -> where its expression is given

    short = staticmethod(_short)  # for the checks of derive.mechfile_checks

    def fail(self, field: str, message: str) -> NoReturn:
        raise MechanismFileError(f"{self.where}: {field}: {message}")

    def check_keys(self) -> None:
        """Every table and key is one the format knows; a typo names the nearest."""
        for table, value in self.doc.items():
            if table not in SCHEMA:
                self.fail(table, f"unknown table{_nearest(table, SCHEMA)}")
            keys = SCHEMA[table]
            if keys is None:
                continue
            entries = value if table == "switch" and isinstance(value, list) else [value]
            for i, entry in enumerate(entries):
                if not isinstance(entry, dict):
                    continue
                where = f"switch[{i}]" if table == "switch" else table
                for key in entry:
                    if key not in keys:
                        self.fail(f"{where}.{key}", f"unknown field{_nearest(key, keys)}")

    def name(self, field: str, name) -> str:
        """A name the generated code can use safely: an ASCII identifier in NFKC form,
        not a keyword or a function of the expressions, at most MAX_NAME characters."""
        if not isinstance(name, str):
            self.fail(field, f"expected a name, got {type(name).__name__}")
        if not (name.isascii() and name.isidentifier()) or unicodedata.normalize("NFKC", name) != name:
            self.fail(field, f"{_short(repr(name))} is not an ASCII identifier (letters, digits, _)")
        if name in FORBIDDEN:
            self.fail(field, f"{name!r} is a Python keyword or a function of the expressions")
        if len(name) > MAX_NAME:
            self.fail(field, f"name is {len(name)} characters long (limit {MAX_NAME})")
        return name

    def text(self, field: str, value) -> str:
        """A description: printable text (no control characters), at most 1000 characters."""
        if not isinstance(value, str):
            self.fail(field, f"expected text, got {type(value).__name__}")
        if not value.isprintable():
            self.fail(field, "holds control characters (newlines, escapes); give one printable line")
        if len(value) > 1000:
            self.fail(field, f"is {len(value)} characters long (limit 1000)")
        return value

    def get(self, table: str, key: str, kind=str, default=..., doc=None):
        tab = self.doc.get(table) if doc is None else doc
        if not isinstance(tab, dict):
            if default is not ...:
                return default
            self.fail(table, "missing table")
        if key not in tab:
            if default is not ...:
                return default
            self.fail(f"{table}.{key}", "missing field")
        value = tab[key]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            try:
                value = float(value)
            except OverflowError:
                self.fail(f"{table}.{key}", f"the number {_short(value, 30)} is beyond float range")
        if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
            self.fail(f"{table}.{key}", f"expected {kind.__name__}, got {type(value).__name__}")
        return value

    def names(self, table, key, default=...):
        value = self.get(table, key, list, default)
        if len(value) > MAX_PARAMETERS:
            self.fail(f"{table}.{key}", f"{len(value)} names (limit {MAX_PARAMETERS})")
        for v in value:
            self.name(f"{table}.{key}", v)
        return value

    def expr(self, field, text, symbols, comparison=False):
        try:
            e = parse(text, symbols, f"{self.where}: {field}", comparison)
        except ExpressionError as err:
            raise MechanismFileError(str(err)) from None
        if comparison and not isinstance(e, sp.core.relational.Relational):  # "1 > 0" is True
            self.fail(field, "is always true or always false; a guard compares x with a threshold")
        if e.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
            self.fail(field, f"{_short(text)} is not finite (a division by zero, or log(0)?)")
        if any(_beyond_float(n) for n in e.atoms(sp.Number)):
            self.fail(field, f"{_short(text)} holds a constant beyond float range (1e-300 to 1e300 in magnitude)")
        n = expanded_terms(e.lhs - e.rhs if comparison else e)
        if n > MAX_TERMS:
            self.fail(field, f"expands into more than {MAX_TERMS} products; write it in a simpler form")
        return e

    def energies(self, table, symbols):
        """The table of one side's dynamics: None where it gives H, C, G directly, else its
        energies (T, U, D) (Lagrange), recording that H, C and G come from them. Both forms,
        or no table, is one line naming it."""
        tab = self.doc.get(table)
        if not isinstance(tab, dict):
            self.fail(table, "missing table")
        direct = [k for k in ("H", "C", "G") if k in tab]
        energy = [k for k in ("kinetic", "potential", "dissipation") if k in tab]
        if direct and energy:
            self.fail(table, f"give either H, C, G or energies, not both ({', '.join(direct + energy)})")
        if not energy:
            return None
        self.fields.update({f"{table}.H": f"{table}.kinetic", f"{table}.C": f"{table}.kinetic/dissipation",
                            f"{table}.G": f"{table}.potential"})
        return (self.expr(f"{table}.kinetic", self.get(table, "kinetic"), symbols),
                self.expr(f"{table}.potential", tab.get("potential", "0"), symbols),
                self.expr(f"{table}.dissipation", tab.get("dissipation", "0"), symbols))

    def dynamics(self, table, coord, rate, symbols):
        """(H, C, G) from a table giving them directly or as energies (Lagrange)."""
        energies = self.energies(table, symbols)
        if energies:
            T, U, D = energies
            H = sp.diff(T, rate, 2)
            if H.has(rate) or sp.expand(T - H * rate**2 / 2 - T.subs(rate, 0)).has(rate):
                self.fail(f"{table}.kinetic", f"kinetic energy must be (1/2) H({coord}) {rate}^2")
            C = sp.diff(T, rate, coord) * rate - sp.diff(T, coord) + sp.diff(D, rate)
            return sp.simplify(H), sp.expand(C), sp.expand(sp.diff(U, coord))
        return tuple(self.expr(f"{table}.{k}", self.get(table, k), symbols) for k in ("H", "C", "G"))

    def declarations(self, n: int = 1):
        """(name, known, unknown, positive, parameter symbols, raw switches, switch symbols)
        for a mechanism of ``n`` joints."""
        name = self.name("mechanism.name", self.get("mechanism", "name"))
        known = self.names("parameters", "known")
        unknown = self.names("parameters", "unknown")
        declared = known + unknown
        dup = sorted(n for n, c in Counter(declared).items() if c > 1)
        if dup:
            self.fail("parameters", f"declared twice: {', '.join(dup)}")
        positive = set(self.names("parameters", "positive", default=declared))
        if positive - set(declared):
            self.fail("parameters.positive", f"not declared: {', '.join(sorted(positive - set(declared)))}")
        sym = {n: sp.Symbol(n, positive=True) if n in positive else sp.Symbol(n, real=True) for n in declared}
        switches_raw = self.doc.get("switch", [])
        if not isinstance(switches_raw, list):
            self.fail("switch", "expected an array of tables [[switch]]")
        if len(switches_raw) > MAX_SWITCHES:
            self.fail("switch", f"{len(switches_raw)} switches (limit {MAX_SWITCHES}: the derivation proves (3.7) "
                                "for each of the 2**n combinations of their values)")
        sw_syms = {}
        for i, s in enumerate(switches_raw):
            sname = self.name(f"switch[{i}].name", self.get(f"switch[{i}]", "name", doc=s))
            if sname in sym or sname in sw_syms:
                self.fail(f"switch[{i}].name", f"{sname!r} is already declared")
            if sname in column_names(n) or is_column_prefix(sname):
                self.fail(f"switch[{i}].name", f"{sname!r} is one of the results' own columns (t, tau, V, ...), "
                                               "and a switch is a column too; choose another")
            sw_syms[sname] = sp.Symbol(sname, nonnegative=True)
        return name, known, unknown, positive, sym, switches_raw, sw_syms

    def mechanism(self) -> Mechanism | MultiMechanism | robotfile.RobotMechanism:
        self.check_keys()
        if robotfile.urdf_form(self):  # without robot.urdf, a key of that form is refused
            return robotfile.read(self)
        if "coordinates" in self.doc:
            from derive.multifile import read

            mech: Mechanism | MultiMechanism = read(self)
        else:
            mech = self.one_joint()
        return dataclasses.replace(mech, **self.units(mech))

    def unit(self, field: str, value) -> str:
        """A unit: short printable text of letters, digits and / * ^ . ( ) - + % and spaces
        (it goes into figure labels: no '$', which would start mathematics there)."""
        if not isinstance(value, str):
            self.fail(field, f"expected a unit as text, \"m\", got {type(value).__name__}")
        if not (1 <= len(value) <= MAX_UNIT) or not UNIT.fullmatch(value):
            self.fail(field, f"{_short(repr(value), 40)} is not a unit apfc writes: 1 to {MAX_UNIT} letters, digits, "
                             "spaces and / * ^ . ( ) - + %")
        return value

    def units(self, mech) -> dict:
        """x_units (declared in [kinematics].x_unit, else q's unit where x = +-q + const,
        else none) and parameter_units ([parameters].units)."""
        n = mech.n if isinstance(mech, MultiMechanism) else 1
        joints = list(mech.joint) if isinstance(mech, MultiMechanism) else [mech.joint]
        kin = self.doc.get("kinematics")
        declared = kin.get("x_unit") if isinstance(kin, dict) else None
        if declared is None:
            if isinstance(mech, MultiMechanism):
                J = mech.x_of_q.jacobian(sp.Matrix(mech.q))
            else:
                J = sp.Matrix([[sp.diff(mech.x_of_q, q)]])
            own = ["m" if j == "prismatic" else "rad" for j in joints]
            x_units = tuple(own[i] if all((J[i, k] in (1, -1)) if k == i else J[i, k] == 0 for k in range(n)) else ""
                            for i in range(n))
        elif isinstance(declared, list):
            if len(declared) != n:
                self.fail("kinematics.x_unit", f"{len(declared)} units for {n} passive coordinates")
            x_units = tuple(self.unit(f"kinematics.x_unit[{i + 1}]", u) for i, u in enumerate(declared))
        else:
            x_units = (self.unit("kinematics.x_unit", declared),) * n
        table = self.get("parameters", "units", dict, default={})
        names = {str(p) for p in mech.parameters}
        parameter_units = {}
        for name, u in table.items():
            if name not in names:
                self.fail(f"parameters.units.{_short(name, 40)}", f"not a declared parameter{_nearest(name, names)}")
            parameter_units[name] = self.unit(f"parameters.units.{name}", u)
        return {"x_units": x_units, "parameter_units": dict(sorted(parameter_units.items()))}

    def one_joint(self) -> Mechanism:
        """The one-joint form (no [coordinates] table)."""
        if "start" in self.doc:  # it was accepted and silently ignored
            self.fail("start", "a table of the [coordinates] form (n joints) only; a one-joint file's run takes "
                               "q0 and F_d from apfc simulate or a scenario file")
        name, known, unknown, positive, sym, switches_raw, sw_syms = self.declarations()
        declared = known + unknown
        robot_syms = {**sym, **sw_syms, "q": q, "qdot": qdot}
        passive_syms = {**sym, **sw_syms, "x": x, "xdot": xdot}
        H, C, G = self.dynamics("robot", q, qdot, robot_syms)
        x_of_q = self.expr("kinematics.x", self.get("kinematics", "x"), {**sym, "q": q})
        q_range = self.get("kinematics", "q_range", list, default=None)
        if q_range is not None:
            if len(q_range) != 2 or not all(map(is_finite_number, q_range)) or not q_range[0] < q_range[1]:
                self.fail("kinematics.q_range", "expected [low, high], finite numbers with low < high")
            q_range = (float(q_range[0]), float(q_range[1]))
        joint = self.get("kinematics", "joint", default="revolute")
        if joint not in ("revolute", "prismatic"):
            self.fail("kinematics.joint", f"expected \"revolute\" or \"prismatic\", got {joint!r}")
        Hp, Cp, Gp = self.dynamics("passive", x, xdot, passive_syms)
        switches = self.switches(switches_raw, sym, sw_syms, {"x": x})
        defaults, gamma = self.defaults(declared, positive), self.gamma()
        mech = Mechanism(
            name=name, description=self.text("mechanism.description", self.get("mechanism", "description", default="")),
            known=tuple(sym[n] for n in known), unknown=tuple(sym[n] for n in unknown),
            H=H, C=C, G=G, x_of_q=x_of_q, Hp_star=Hp, Cp_star=Cp, Gp_star=Gp,
            switches=tuple(switches), defaults=defaults, q_range=q_range, joint=joint, gamma=gamma,
            source=self.where, fields={a: self.fields[f] for a, f in FIELDS.items()})
        return self.validated(mech)

    def validated(self, mech, check=None):
        """``mech`` once its own validation passes (its messages name the file's fields)
        and its numbers are checked on the operating range (by ``check``, default
        ``check_numbers``)."""
        try:
            mech.validate()
        except ValueError as err:
            msg = str(err).split(": ", 1)[1]  # drop the mechanism name; name the file's field
            for attr, fld in mech.fields.items():
                msg = msg.replace(f"field {attr}:", f"{fld}:").replace(f"field {attr} ", f"{fld}: ")
            raise MechanismFileError(f"{self.where}: {msg}") from None
        (check or (lambda m: check_numbers(self, m)))(mech)
        return mech

    def switches(self, switches_raw, sym, sw_syms, coords) -> list[Switch]:
        """[[switch]] tables: each guard a comparison of the passive coordinates ``coords``."""
        switches = []
        for i, s in enumerate(switches_raw):
            guard = self.expr(f"switch[{i}].guard", self.get(f"switch[{i}]", "guard", doc=s),
                              {**sym, **coords}, comparison=True)
            if not isinstance(guard, sp.core.relational.Relational):  # "1 > 0" evaluates to True
                self.fail(f"switch[{i}].guard", "is always true or always false; a guard compares x with a threshold")
            g = guard.lhs - guard.rhs if guard.rel_op in (">", ">=") else guard.rhs - guard.lhs
            if not g.free_symbols & set(coords.values()):
                self.fail(f"switch[{i}].guard", "does not depend on x; a guard compares x with a threshold")
            desc = self.text(f"switch[{i}].description", self.get(f"switch[{i}]", "description", default="", doc=s))
            switches.append(Switch(sw_syms[s["name"]], g, desc,
                                   self.get(f"switch[{i}]", "known", bool, default=False, doc=s)))
        return switches

    def defaults(self, declared, positive) -> dict:
        """[defaults]: a finite number for every declared parameter, and nothing else."""
        defaults = {}
        for n in declared:
            v = self.get("defaults", n, float)
            if not np.isfinite(v):
                self.fail(f"defaults.{n}", f"not finite: {v}")
            if n in positive and v <= 0:
                self.fail(f"defaults.{n}", f"{n} is declared positive but its default is {v}")
            defaults[n] = v
        extra = set(self.doc.get("defaults", {})) - set(declared)
        if extra:
            self.fail("defaults", f"not declared: {', '.join(sorted(extra))}")
        return defaults

    def gamma(self) -> dict:
        """[gamma]: a positive finite gain per named group (matched to groups by derive)."""
        gamma = {}
        for k, v in (self.doc.get("gamma") or {}).items():
            if not (is_finite_number(v) and v > 0):
                self.fail(f"gamma.{_short(repr(k), 40)}",
                          f"expected a positive finite number, got {_short(repr(v), 40)}")
            gamma[self.text(f"gamma.{_short(repr(k), 40)}", k)] = float(v)
        return gamma
