"""The chain of a URDF robot from a base link to a tip link, as the dynamics needs it.

A chain is its movable joints from base to tip, each with the rigid body after it: every
link attached rigidly (through fixed joints, through joints locked at a given value, and
side branches that hang off the chain through them, such as a Panda's fingers) is folded
into the body of the movable joint before it, as Pinocchio's ``buildReducedModel`` does.
A movable joint off the chain that is not locked is refused (lock it or choose another
tip); so is a mimic joint on the chain. Everything is numbers (numpy), in the frames
Pinocchio uses: body i's frame is joint i's frame after its motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from derive.urdf import Joint, Robot, URDFError, mm

LIMIT_SLACK = 1e-12  # a locked value this far outside its joint's limits is taken as on them


@dataclass(frozen=True)
class Body:
    """One movable joint and the rigid body after it."""

    joint: str
    type: str          # "revolute" (a continuous joint too) or "prismatic"
    origin: np.ndarray  # (4, 4): the previous body's frame (the base's for the first) to the joint's, q = 0
    axis: np.ndarray   # (3,), unit, in the joint's frame
    mass: float
    h: np.ndarray      # (3,): mass times centre of mass, in the body's frame
    inertia: np.ndarray  # (3, 3): rotational inertia about the body frame's origin
    lower: float
    upper: float


@dataclass(frozen=True)
class Chain:
    robot: str
    source: str
    base: str
    tip: str
    bodies: tuple[Body, ...]
    tool: np.ndarray   # (4, 4): the last body's frame to the tool frame (the tip link's, times the tool offset)

    @property
    def n(self) -> int:
        return len(self.bodies)

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(b.joint for b in self.bodies)


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation by ``angle`` about the unit ``axis``."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * mm(K, K)


def _moved(j: Joint, value: float) -> np.ndarray:
    """The joint's transform at ``value`` (its origin, then its motion)."""
    T = np.eye(4)
    if j.type == "prismatic":
        T[:3, 3] = j.axis * value
    elif j.type != "fixed":
        T[:3, :3] = rotation(j.axis, value)
    return mm(j.origin, T)


class _Folder:
    """Inertia folded into one body: mass, first moment and inertia about its frame's origin."""

    def __init__(self) -> None:
        self.mass, self.h, self.inertia = 0.0, np.zeros(3), np.zeros((3, 3))

    def add(self, robot: Robot, link: str, T: np.ndarray) -> None:
        """Add ``link``'s inertia, the link's frame at ``T`` in the body's."""
        inertial = robot.links[link]
        if inertial is None:
            return
        R, p = T[:3, :3], T[:3, 3]
        c = mm(R, inertial.com) + p
        m = inertial.mass
        self.mass += m
        self.h = self.h + m * c
        self.inertia = self.inertia + mm(R, inertial.inertia, R.T) + m * (float(sum(v * v for v in c)) * np.eye(3)
                                                                        - c[:, None] * c[None, :])


def chain(robot: Robot, tip: str, base: str | None = None, locked: dict[str, float] | None = None,
          tool: np.ndarray | None = None) -> Chain:
    """The chain of ``robot`` from ``base`` (default: its root) to ``tip``, the joints in
    ``locked`` held at their values, the tool frame ``tool`` (4x4) in the tip link's frame."""
    locked = dict(locked or {})
    where = robot.source
    base = robot.root if base is None else base
    for end, link in (("base", base), ("tip", tip)):
        if link not in robot.links:
            raise URDFError(f"{where}: the {end} link {link!r} is not a link of robot {robot.name!r}")
    for name, value in locked.items():
        _check_locked(robot, name, value)
    path: list[str] = []
    link = tip
    while link != base:
        if link not in robot.parent_joint:
            raise URDFError(f"{where}: the chain from {base!r} does not reach the tip {tip!r} (going up from the "
                            f"tip ends at the root {link!r}, not at the base)")
        path.append(robot.parent_joint[link])
        link = robot.joints[path[-1]].parent
    path.reverse()

    def rigid(name: str) -> np.ndarray | None:
        """The transform of a fixed or locked joint, None for a movable one."""
        j = robot.joints[name]
        if j.type == "fixed":
            return j.origin
        value = _locked_value(robot, name, locked)
        return None if value is None else _moved(j, value)

    def fold(folder: _Folder, link: str, T: np.ndarray) -> None:
        """``link`` and every side branch rigidly attached to it, into ``folder``."""
        folder.add(robot, link, T)
        for name in robot.child_joints[link]:
            if name in on_path:
                continue
            moved = rigid(name)
            if moved is None:
                j = robot.joints[name]
                raise URDFError(f"{where}: joint {name!r} (line {j.line}, {j.type}) hangs off the chain {base!r} "
                                f"-> {tip!r} and is not locked: lock it at a value or choose another tip")
            fold(folder, robot.joints[name].child, mm(T, moved))

    on_path = set(path)
    for name in path:
        j = robot.joints[name]
        if j.mimic is not None and rigid(name) is None:
            raise URDFError(f"{where}: joint {name!r} (line {j.line}) on the chain mimics {j.mimic[0]!r}: "
                            "a mimic joint is supported only locked (lock the joint it mimics)")
    bodies: list[Body] = []
    folder, T = _Folder(), np.eye(4)  # T: the current body's frame to the current link's
    fold(folder, base, T)  # what is welded to the base moves not: it has no effect
    current: tuple[Joint, np.ndarray] | None = None
    for name in path:
        j = robot.joints[name]
        moved = rigid(name)
        if moved is not None:
            T = mm(T, moved)
        else:
            if current is not None:
                bodies.append(_body(*current, folder))
            current, folder, T = (j, _prefix(T, j)), _Folder(), np.eye(4)
        fold(folder, j.child, T)
    if current is None:
        raise URDFError(f"{where}: the chain {base!r} -> {tip!r} has no movable joint (all fixed or locked)")
    bodies.append(_body(*current, folder))
    return Chain(robot.name, where, base, tip, tuple(bodies), mm(T, np.eye(4) if tool is None else tool))


def _prefix(T: np.ndarray, j: Joint) -> np.ndarray:
    """The previous body's frame to joint j's frame: what lies between, then j's origin."""
    return mm(T, j.origin)


def _body(j: Joint, origin: np.ndarray, folder: _Folder) -> Body:
    return Body(j.name, "prismatic" if j.type == "prismatic" else "revolute", origin, j.axis.copy(),
                folder.mass, folder.h, folder.inertia, j.lower, j.upper)


def _check_locked(robot: Robot, name: str, value: float) -> None:
    where = robot.source
    if name not in robot.joints:
        raise URDFError(f"{where}: the locked joint {name!r} is not a joint of robot {robot.name!r}")
    j = robot.joints[name]
    if j.type == "fixed":
        raise URDFError(f"{where}: the locked joint {name!r} (line {j.line}) is fixed already")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise URDFError(f"{where}: the locked joint {name!r}: expected a finite number, got {value!r}")
    if j.type != "continuous" and not j.lower - LIMIT_SLACK <= value <= j.upper + LIMIT_SLACK:
        raise URDFError(f"{where}: the locked joint {name!r}: {value:g} is outside its limits "
                        f"[{j.lower:g}, {j.upper:g}]")


def _locked_value(robot: Robot, name: str, locked: dict[str, float], depth: int = 0) -> float | None:
    """A locked joint's value, or a mimic's of a locked joint; None for a free joint."""
    if name in locked:
        return float(locked[name])
    mimic = robot.joints[name].mimic
    if mimic is None or depth > len(robot.joints):
        return None
    source = _locked_value(robot, mimic[0], locked, depth + 1)
    return None if source is None else mimic[1] * source + mimic[2]
