"""Mechanism files whose robot is a URDF: the ``[robot] urdf = ...`` form of :mod:`derive.multifile`.

The robot's parameters are taken as known (the URDF's): its H(q), C(q, q') q', G(q), the
tool's x(q) and J(q) are numeric functions apfc builds from the chain (``apfc.rigid_body``),
and only the passive mechanism is symbolic, in its own coordinates x. theta* then holds the
environment's groups alone, and the symbolic work grows with the environment, not with the
robot. ``[coordinates]`` names the chain's joint coordinates (as many as its movable joints)
and the passive ones (as many as x(q) has: 3 for the tool's position, 6 for its pose);
``[robot]`` names the file, the tip, optionally the base, the locked joints and the tool
frame; ``[kinematics] x`` says which x(q) ("position", or "pose": the position and the
rotation vector of R_ref^T R(q), R_ref from ``reference_rpy``). The rest (``[parameters]``,
``[passive]``, ``[[switch]]``, ``[defaults]``, ``[gamma]``, ``[start]``) is read as for any
n-joint file; the passive side may hold known and unknown parameters, the robot none,
unless ``[robot] parameters = "unknown"``: then theta* also holds the robot's base inertial
parameters and their products with the environment's groups (``apfc.robot_unknown``).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn, Protocol

import numpy as np
import sympy as sp

from derive import urdf, urdf_chain
from derive.mechanism import (
    Switch,
    _Declared,
    column_names,
    force_symbols,
    is_column_prefix,
    is_finite_number,
    reserved_for,
)

MAX_ROBOT_JOINTS = 7  # a Panda's arm; the force loop and J^-1 are solved numerically, not printed
POSES = {"position": 3, "pose": 6}


class _Reader(Protocol):
    """What this module reads a file with: ``derive.mechfile._Reader`` (not imported: that
    module imports this one)."""

    doc: dict
    where: str
    fields: dict
    folder: Path

    def fail(self, field: str, message: str) -> NoReturn: ...
    def names(self, table: str, key: str, default: Any = ...) -> list[str]: ...
    def name(self, field: str, name: Any) -> str: ...
    def text(self, field: str, value: Any) -> str: ...
    def get(self, table: str, key: str, kind: Any = ..., default: Any = ..., doc: Any = ...) -> Any: ...
    def declarations(self, n: int = ...) -> tuple: ...
    def switches(self, switches_raw: Any, sym: Any, sw_syms: Any, coords: Any) -> list[Switch]: ...
    def defaults(self, declared: Any, positive: Any) -> dict: ...
    def gamma(self) -> dict: ...
    def validated(self, mech: Any, check: Any = ...) -> Any: ...


URDF_ONLY = ("urdf", "tip", "base", "lock", "tool_xyz", "tool_rpy", "parameters")  # [robot] keys of this form alone


@dataclass(frozen=True)
class RobotMechanism(_Declared):
    """A URDF robot (known) holding an n-dimensional passive mechanism (unknown)."""

    name: str
    known: tuple[sp.Symbol, ...]
    unknown: tuple[sp.Symbol, ...]
    q: tuple[sp.Symbol, ...]
    qdot: tuple[sp.Symbol, ...]
    x: tuple[sp.Symbol, ...]
    xdot: tuple[sp.Symbol, ...]
    Hp_star: sp.Matrix
    Cp_star: sp.Matrix
    Gp_star: sp.Matrix
    chain: urdf_chain.Chain
    pose: str                    # "position" or "pose"
    reference: tuple[tuple[float, ...], ...]  # R_ref (3 x 3) of a "pose"
    urdf: str                    # the URDF as the file names it
    urdf_sha256: str
    switches: tuple[Switch, ...] = ()
    defaults: dict[str, float] = field(default_factory=dict)
    description: str = ""
    q_range: tuple | None = None
    joint: tuple[str, ...] = ()
    gamma: dict[str, float] = field(default_factory=dict)
    source: str = ""
    source_sha256: str = ""
    fields: dict[str, str] = field(default_factory=dict)
    start: dict = field(default_factory=dict)
    x_units: tuple[str, ...] = ()
    parameter_units: dict[str, str] = field(default_factory=dict)
    robot_parameters: str = "known"  # "unknown": theta* also holds the robot's base parameters

    @property
    def n(self) -> int:
        return len(self.q)

    @property
    def F(self) -> tuple[sp.Symbol, ...]:
        return force_symbols(self.n)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field when the description is inconsistent."""
        if not self.name.isidentifier():
            raise ValueError(f"mechanism name {self.name!r} is not a Python identifier")
        params, sw = set(self.parameters), set(self.switch_symbols)
        coords = set(self.x) | set(self.xdot)
        for attr in ("Hp_star", "Cp_star", "Gp_star"):
            extra = getattr(self, attr).free_symbols - coords - params - sw
            if extra:
                raise ValueError(f"{self.name}: field {attr}: uses undeclared symbol(s) "
                                 f"{', '.join(sorted(map(str, extra)))}")
        for s in self.switches:
            extra = s.guard.free_symbols - set(self.x) - params
            if extra:
                raise ValueError(f"{self.name}: guard of {s.symbol} uses undeclared symbol(s) "
                                 f"{', '.join(sorted(map(str, extra)))}")
        missing = [str(p) for p in self.parameters if str(p) not in self.defaults]
        if missing:
            raise ValueError(f"{self.name}: no default value for {', '.join(missing)}")


def is_urdf_file(doc: dict) -> bool:
    """Whether a mechanism file's text has the URDF form."""
    robot = doc.get("robot")
    return "coordinates" in doc and isinstance(robot, dict) and "urdf" in robot


def urdf_form(r: _Reader) -> bool:
    """Whether the file's robot is a URDF (``is_urdf_file``); a file without robot.urdf that
    gives a key of that form is one line naming it."""
    if is_urdf_file(r.doc):
        return True
    stray = [k for k in URDF_ONLY if k != "urdf" and k in (r.doc.get("robot") or {})]
    if stray or "reference_rpy" in (r.doc.get("kinematics") or {}):
        r.fail(f"robot.{stray[0]}" if stray else "kinematics.reference_rpy",
               "only for a robot from a URDF (robot.urdf)")
    return False


def read(r: _Reader) -> RobotMechanism:
    """The URDF mechanism of the reader ``r`` (a ``mechfile._Reader``)."""
    from derive.multifile import _dynamics, _start

    robot = r.doc["robot"]
    energies = sorted(set(robot) - set(URDF_ONLY))
    if energies:
        r.fail("robot", f"{', '.join(energies)}: a robot from a URDF takes its dynamics from the file; give "
                        f"only {', '.join(URDF_ONLY)}")
    chain = _chain(r, robot)
    robot_parameters = robot.get("parameters", "known")
    if robot_parameters not in ("known", "unknown"):
        r.fail("robot.parameters", f"\"known\" (the URDF's numbers, the default) or \"unknown\" (theta* also "
                                   f"holds the robot's base parameters), got {str(robot_parameters)[:60]!r}")
    if robot_parameters == "unknown" and r.doc.get("gamma"):
        r.fail("gamma", "with robot.parameters = \"unknown\" theta*'s groups are named when the generated module is "
                        "imported, not here: give their gains in a scenario file's [gamma], or with --gamma")
    q_names = r.names("coordinates", "q")
    x_names = r.names("coordinates", "x")
    n = len(q_names)
    if n != chain.n:
        r.fail("coordinates.q", f"{n} joint coordinates for the {chain.n} movable joints of the chain "
                                f"{chain.base!r} -> {chain.tip!r} ({', '.join(chain.joints)}); give {chain.n}")
    if n > MAX_ROBOT_JOINTS:
        r.fail("coordinates.q", f"{n} joints; a URDF robot may have 1 to {MAX_ROBOT_JOINTS} (lock the others)")
    kin_table = r.doc.get("kinematics")
    kin: dict = kin_table if isinstance(kin_table, dict) else {}
    extra = sorted(set(kin) - {"x", "reference_rpy", "x_unit"})
    if extra:
        r.fail(f"kinematics.{extra[0]}", "not read for a URDF robot (its x(q), joint kinds and ranges come from "
                                         "the URDF); give only x, reference_rpy and x_unit")
    pose = r.get("kinematics", "x")
    if pose not in POSES:
        r.fail("kinematics.x", f"a URDF robot's x(q) is \"position\" (3 coordinates) or \"pose\" (6: position "
                               f"and rotation vector), got {pose!r}")
    if POSES[pose] != n or len(x_names) != n:
        r.fail("coordinates.x", f"x(q) = the tool's {pose} has {POSES[pose]} coordinates and J = dx/dq must be "
                                f"square: give {POSES[pose]} joint coordinates and {POSES[pose]} in x "
                                f"(now {n} and {len(x_names)})")
    name, known, unknown, positive, sym, switches_raw, sw_syms = r.declarations(n)
    reserved = reserved_for(n) | column_names(n)
    for fld, names in (("coordinates.q", q_names), ("coordinates.x", x_names)):
        for nm in names:
            r.name(fld, nm + "dot")
            if nm in reserved or nm + "dot" in reserved or is_column_prefix(nm) or nm in sym or nm in sw_syms:
                r.fail(fld, f"{nm!r} is a name apfc uses itself, or a parameter's or switch's; choose another")
    if len(set(q_names + x_names)) != 2 * n:
        r.fail("coordinates", "a coordinate is named twice")
    qs = tuple(sp.Symbol(nm, real=True) for nm in q_names)
    qds = tuple(sp.Symbol(nm + "dot", real=True) for nm in q_names)
    xs = tuple(sp.Symbol(nm, real=True) for nm in x_names)
    xds = tuple(sp.Symbol(nm + "dot", real=True) for nm in x_names)
    passive_syms = {**sym, **sw_syms, **{str(s): s for s in xs + xds}}
    Hp, Cp, Gp = _dynamics(r, "passive", xs, xds, passive_syms)
    switches = r.switches(switches_raw, sym, sw_syms, {str(s): s for s in xs})
    defaults = r.defaults(known + unknown, positive)
    reference = _rotation(r, "kinematics", "reference_rpy", kin) if pose == "pose" else np.eye(3)
    path = _urdf_path(r, robot)
    mech = RobotMechanism(
        name=name, description=r.text("mechanism.description", r.get("mechanism", "description", default="")),
        known=tuple(sym[nm] for nm in known), unknown=tuple(sym[nm] for nm in unknown), q=qs, qdot=qds, x=xs,
        xdot=xds, Hp_star=Hp, Cp_star=Cp, Gp_star=Gp, chain=chain, pose=pose,
        reference=tuple(tuple(float(v) for v in row) for row in reference), urdf=str(robot["urdf"]),
        urdf_sha256=hashlib.sha256(path.read_bytes()).hexdigest(), switches=tuple(switches), defaults=defaults,
        q_range=tuple((b.lower, b.upper) for b in chain.bodies),
        joint=tuple(b.type for b in chain.bodies), gamma=r.gamma(), source=r.where,
        fields={"Hp_star": r.fields["passive.H"], "Cp_star": r.fields["passive.C"],
                "Gp_star": r.fields["passive.G"]},
        start=_start(r, n), robot_parameters=robot_parameters)
    return r.validated(mech, check=lambda _: None)  # the reader's own messages; no symbolic robot to check


def _urdf_path(r: _Reader, robot: dict) -> Path:
    text = r.text("robot.urdf", robot["urdf"])
    path = Path(text)
    if not path.is_absolute():  # relative to the mechanism file (not to its label in messages)
        path = r.folder / path
    return path


def _chain(r: _Reader, robot: dict) -> urdf_chain.Chain:
    path = _urdf_path(r, robot)
    tip = r.text("robot.tip", r.get("robot", "tip"))
    base = r.text("robot.base", robot["base"]) if "base" in robot else None
    lock = robot.get("lock", {})
    if not isinstance(lock, dict) or not all(is_finite_number(v) for v in lock.values()):
        r.fail("robot.lock", f"expected a table JOINT = VALUE of finite numbers, got {lock!r}"[:200])
    tool = np.eye(4)
    tool[:3, :3] = _rotation(r, "robot", "tool_rpy", robot)
    tool[:3, 3] = _triple(r, "robot", "tool_xyz", robot)
    try:
        return urdf_chain.chain(urdf.read(path, str(path)), tip, base=base,
                                locked={str(k): float(v) for k, v in lock.items()}, tool=tool)
    except urdf.URDFError as err:
        r.fail("robot.urdf", str(err))


def _triple(r: _Reader, table: str, key: str, tab: dict) -> list[float]:
    value = tab.get(key, [0.0, 0.0, 0.0])
    if not (isinstance(value, list) and len(value) == 3 and all(is_finite_number(v) for v in value)):
        r.fail(f"{table}.{key}", f"expected three finite numbers, got {value!r}"[:200])
    return [float(v) for v in value]


def _rotation(r: _Reader, table: str, key: str, tab: dict) -> np.ndarray:
    roll, pitch, yaw = _triple(r, table, key, tab)
    if max(abs(roll), abs(pitch), abs(yaw)) > 2 * math.pi:
        r.fail(f"{table}.{key}", "angles in rad, each within [-2 pi, 2 pi]")
    return urdf.rpy(roll, pitch, yaw)
