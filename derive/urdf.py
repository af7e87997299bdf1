"""Read a robot's kinematic tree from a URDF file, safely, with one-line errors naming the element.

Only what dynamics needs is read: each link's ``<inertial>`` (mass, centre of mass, inertia
tensor) and each joint's type, parent, child, ``<origin>``, ``<axis>``, ``<limit>`` and
``<mimic>``. Everything else (visual and collision geometry, ``package://`` meshes,
``<gazebo>``, ``<transmission>``, ``<dynamics>``, namespaces, comments) is ignored.

The file-safety promise of the mechanism files holds here too: nothing in a file runs; the
read is bounded (a regular file, at most ``MAX_FILE`` bytes, at most ``MAX_ELEMENTS``
elements nested at most ``MAX_DEPTH`` deep); a DOCTYPE, any entity declaration and any
external reference are refused before the parser expands anything (a billion-laughs file
is one line); and bad content (a NaN or non-positive-definite inertia, a missing link, a
loop, a joint type other than revolute, continuous, prismatic or fixed, a zero axis) is one
line naming the element and its line. :mod:`derive.urdf_chain` turns a :class:`Robot`
into the chain from a base link to a tip link that the dynamics is built on.
"""

from __future__ import annotations

import math
import xml.parsers.expat
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from derive.bounded import read_bounded

MAX_FILE = 4_000_000   # bytes: a UR5's URDF is 13 kB, a Panda's 15 kB, a humanoid's a few hundred
MAX_ELEMENTS = 200_000
MAX_DEPTH = 64
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
UNIT_AXIS = 1e-6       # | |axis| - 1 | allowed: URDFs print axes to a few digits ("0 0.7071 0.7071")


class URDFError(ValueError):
    """A URDF file is refused; the message is one line naming the file and the element."""


@dataclass
class _Element:
    tag: str
    attrib: dict[str, str]
    line: int
    children: list[_Element] = field(default_factory=list)

    def find(self, tag: str) -> _Element | None:
        return next((c for c in self.children if c.tag == tag), None)

    def findall(self, tag: str) -> list[_Element]:
        return [c for c in self.children if c.tag == tag]


@dataclass(frozen=True)
class Inertial:
    """A link's mass, centre of mass and inertia about it, in the link's frame."""

    mass: float
    com: np.ndarray     # (3,)
    inertia: np.ndarray  # (3, 3) about the centre of mass, the <inertial> origin's rotation applied


@dataclass(frozen=True)
class Joint:
    name: str
    type: str               # one of JOINT_TYPES
    parent: str
    child: str
    origin: np.ndarray      # (4, 4): the parent link's frame to the joint's frame at q = 0
    axis: np.ndarray        # (3,), unit
    lower: float
    upper: float
    mimic: tuple[str, float, float] | None  # (joint, multiplier, offset)
    line: int


@dataclass(frozen=True)
class Robot:
    """A URDF's tree: links (name: Inertial, or None for a massless frame) and joints."""

    name: str
    source: str
    links: dict[str, Inertial | None]
    joints: dict[str, Joint]
    root: str
    parent_joint: dict[str, str]        # link: the joint whose child it is
    child_joints: dict[str, list[str]]  # link: the joints whose parent it is, in file order


def read(path: str | Path, where: str | None = None) -> Robot:
    """The robot of the URDF at ``path`` (``where`` names it in messages)."""
    where = where or str(path)
    return parse(read_bounded(path, where, MAX_FILE, URDFError), where)


def parse(data: bytes, where: str = "<urdf>") -> Robot:
    """The robot of a URDF given as bytes."""
    root = _xml(data, where)
    if root.tag != "robot":
        raise URDFError(f"{where}: the root element is <{_short(root.tag)}> (line {root.line}), not <robot>")
    links: dict[str, Inertial | None] = {}
    for el in root.findall("link"):
        name = _name(el, where)
        if name in links:
            raise URDFError(f"{where}: link {name!r} (line {el.line}) is declared twice")
        links[name] = _inertial(el, f"{where}: link {name!r}")
    joints: dict[str, Joint] = {}
    for el in root.findall("joint"):
        name = _name(el, where)
        if name in joints:
            raise URDFError(f"{where}: joint {name!r} (line {el.line}) is declared twice")
        joints[name] = _joint(el, f"{where}: joint {name!r} (line {el.line})", links)
    return _tree(root.attrib.get("name", ""), where, links, joints)


# -- XML, with every declaration refused -------------------------------------------------------
def _xml(data: bytes, where: str) -> _Element:
    head = data[:4096].lstrip()
    if head.startswith((b"\xff\xfe", b"\xfe\xff")) or (len(head) > 1 and head[1:2] == b"\x00"):
        raise URDFError(f"{where}: not UTF-8 (a URDF is read as UTF-8 only)")
    parser = xml.parsers.expat.ParserCreate(encoding="utf-8")

    def refuse(what: str):
        def handler(*_args) -> None:
            raise URDFError(f"{where}: {what} (line {parser.CurrentLineNumber}) is refused: a URDF needs "
                            "no DOCTYPE, entity or external reference")
        return handler

    parser.StartDoctypeDeclHandler = refuse("a DOCTYPE declaration")
    parser.EntityDeclHandler = refuse("an ENTITY declaration")
    parser.UnparsedEntityDeclHandler = refuse("an unparsed ENTITY declaration")
    parser.ExternalEntityRefHandler = refuse("an external entity reference")
    parser.SetParamEntityParsing(xml.parsers.expat.XML_PARAM_ENTITY_PARSING_NEVER)
    stack: list[_Element] = []
    top: list[_Element] = []
    count = 0

    def start(tag: str, attrib: dict[str, str]) -> None:
        nonlocal count
        count += 1
        if count > MAX_ELEMENTS:
            raise URDFError(f"{where}: more than {MAX_ELEMENTS} elements (the limit)")
        if len(stack) >= MAX_DEPTH:
            raise URDFError(f"{where}: <{_short(tag)}> (line {parser.CurrentLineNumber}) is nested deeper than "
                            f"{MAX_DEPTH} (the limit)")
        el = _Element(tag, dict(attrib), parser.CurrentLineNumber)
        (stack[-1].children if stack else top).append(el)
        stack.append(el)

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda _tag: stack.pop()
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as err:
        raise URDFError(f"{where}: not well-formed XML: {err}") from None
    except RecursionError:
        raise URDFError(f"{where}: nested too deeply") from None
    return top[0]


def _short(text: object, limit: int = 60) -> str:
    s = str(text)
    s = s if s.isprintable() else repr(s)
    return s if len(s) <= limit else s[:limit - 3] + "..."


def _name(el: _Element, where: str) -> str:
    name = el.attrib.get("name", "")
    if not name.strip():
        raise URDFError(f"{where}: <{el.tag}> (line {el.line}) has no name")
    if len(name) > 200 or not name.isprintable():
        raise URDFError(f"{where}: <{el.tag}> (line {el.line}): name {_short(name)} is not a printable name of "
                        "at most 200 characters")
    return name


def _numbers(el: _Element, attr: str, n: int, who: str, default: tuple[float, ...] | None = None) -> list[float]:
    text = el.attrib.get(attr)
    if text is None:
        if default is None:
            raise URDFError(f"{who}: <{el.tag}> (line {el.line}) has no {attr}")
        return list(default)
    parts = text.split()
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != n:
        raise URDFError(f"{who}: <{el.tag} {attr}={_short(text)!r}> (line {el.line}): expected {n} number"
                        + ("s" if n > 1 else ""))
    if not all(math.isfinite(v) for v in values):
        raise URDFError(f"{who}: <{el.tag} {attr}={_short(text)!r}> (line {el.line}) is not finite")
    return values


def mm(*factors: np.ndarray) -> np.ndarray:
    """The product of the matrices (or a last vector) ``factors``, in plain Python floats
    summed in a fixed order: the same bits on every machine (numpy's matmul may go through a
    BLAS whose kernels, and so whose last bits, depend on the processor), so that a
    generated module holding a chain's numbers is byte for byte the same wherever derived."""
    out = np.asarray(factors[0], dtype=float).tolist()
    for f in factors[1:]:
        b = np.asarray(f, dtype=float)
        if b.ndim == 1:
            return np.array([sum((r[k] * float(b[k]) for k in range(len(b))), 0.0) for r in out])
        cols = b.T.tolist()
        out = [[sum((r[k] * c[k] for k in range(len(c))), 0.0) for c in cols] for r in out]
    return np.array(out)


def rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's rotation: R = Rz(yaw) Ry(pitch) Rx(roll) (about the fixed axes x, then y, then z)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _origin(el: _Element, who: str) -> np.ndarray:
    T = np.eye(4)
    o = el.find("origin")
    if o is not None:
        T[:3, :3] = rpy(*_numbers(o, "rpy", 3, who, (0.0, 0.0, 0.0)))
        T[:3, 3] = _numbers(o, "xyz", 3, who, (0.0, 0.0, 0.0))
    return T


def _inertial(link: _Element, who: str) -> Inertial | None:
    el = link.find("inertial")
    if el is None:
        return None
    mass_el = el.find("mass")
    inertia_el = el.find("inertia")
    if mass_el is None or inertia_el is None:
        raise URDFError(f"{who}: <inertial> (line {el.line}) needs <mass> and <inertia>")
    (mass,) = _numbers(mass_el, "value", 1, who)
    v = {k: _numbers(inertia_el, k, 1, who)[0] for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    inertia = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                        [v["ixz"], v["iyz"], v["izz"]]])
    if mass < 0:
        raise URDFError(f"{who}: <mass value={mass:g}> (line {mass_el.line}) is negative")
    if mass == 0:
        if np.any(inertia != 0):
            raise URDFError(f"{who}: <inertia> (line {inertia_el.line}) is not zero on a zero mass")
        return None  # a massless frame (a tool flange, a sensor frame)
    eig = np.linalg.eigvalsh(inertia)
    if eig[0] <= 0:
        raise URDFError(f"{who}: <inertia> (line {inertia_el.line}) is not positive definite (eigenvalues "
                        f"{', '.join(f'{e:.3g}' for e in eig)})")
    T = _origin(el, who)
    R = T[:3, :3]
    return Inertial(mass, T[:3, 3].copy(), mm(R, inertia, R.T))


def _joint(el: _Element, who: str, links: dict[str, Inertial | None]) -> Joint:
    kind = el.attrib.get("type", "")
    if kind not in JOINT_TYPES:
        raise URDFError(f"{who}: type {_short(kind)!r} is not supported (only {', '.join(JOINT_TYPES)})")
    ends = []
    for end in ("parent", "child"):
        e = el.find(end)
        link = e.attrib.get("link", "") if e is not None else ""
        if not link:
            raise URDFError(f"{who}: no <{end} link=...>")
        if link not in links:
            raise URDFError(f"{who}: <{end} link={_short(link)!r}> names no link of the file")
        ends.append(link)
    if ends[0] == ends[1]:
        raise URDFError(f"{who}: its parent and child are the same link {ends[0]!r} (a loop)")
    axis = np.array([1.0, 0.0, 0.0])  # URDF's default
    axis_el = el.find("axis")
    if kind != "fixed" and axis_el is not None:
        axis = np.array(_numbers(axis_el, "xyz", 3, who))
        norm = float(np.linalg.norm(axis))
        if norm == 0 or abs(norm - 1) > UNIT_AXIS:
            raise URDFError(f"{who}: <axis xyz={axis_el.attrib['xyz']!r}> (line {axis_el.line}) is not a unit "
                            f"vector (norm {norm:.9g})")
        axis = axis / norm
    lower, upper = -math.pi, math.pi  # a continuous joint's range for random states
    limit = el.find("limit")
    if kind in ("revolute", "prismatic"):
        if limit is None:
            raise URDFError(f"{who}: a {kind} joint needs <limit lower=... upper=...>")
        lower = _numbers(limit, "lower", 1, who, (0.0,))[0]
        upper = _numbers(limit, "upper", 1, who, (0.0,))[0]
        if not lower < upper:
            raise URDFError(f"{who}: <limit lower={lower:g} upper={upper:g}> (line {limit.line}) is empty")
    mimic = None
    mimic_el = el.find("mimic")
    if mimic_el is not None and kind != "fixed":
        mimic = (mimic_el.attrib.get("joint", ""), _numbers(mimic_el, "multiplier", 1, who, (1.0,))[0],
                 _numbers(mimic_el, "offset", 1, who, (0.0,))[0])
    return Joint(el.attrib["name"], kind, ends[0], ends[1], _origin(el, who), axis, lower, upper, mimic, el.line)


def _tree(name: str, where: str, links: dict[str, Inertial | None], joints: dict[str, Joint]) -> Robot:
    """The links and joints as a tree: one root, each link one parent joint, no loop."""
    if not links:
        raise URDFError(f"{where}: <robot> has no <link>")
    parent_joint: dict[str, str] = {}
    child_joints: dict[str, list[str]] = {link: [] for link in links}
    for j in joints.values():
        if j.child in parent_joint:
            raise URDFError(f"{where}: joint {j.name!r} (line {j.line}): link {j.child!r} is already the child of "
                            f"joint {parent_joint[j.child]!r} (a closed chain; a URDF is a tree)")
        parent_joint[j.child] = j.name
        child_joints[j.parent].append(j.name)
        if j.mimic is not None and j.mimic[0] not in joints:
            raise URDFError(f"{where}: joint {j.name!r} (line {j.line}): <mimic joint={_short(j.mimic[0])!r}> "
                            "names no joint of the file")
    for link in links:  # follow the parents up from every link: a loop never reaches a root
        seen, cur = {link}, link
        while cur in parent_joint:
            cur = joints[parent_joint[cur]].parent
            if cur in seen:
                raise URDFError(f"{where}: the joints form a loop through link {cur!r} (a URDF is a tree)")
            seen.add(cur)
    roots = [link for link in links if link not in parent_joint]
    if len(roots) != 1:
        raise URDFError(f"{where}: {len(roots)} root links ({', '.join(map(repr, roots[:4]))}"
                        f"{', ...' if len(roots) > 4 else ''}): the links are not one tree")
    return Robot(name, where, links, joints, roots[0], parent_joint, child_joints)
