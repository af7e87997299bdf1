"""A serial robot's kinematics and dynamics as CasADi expressions, from its chain's numbers.

The chain (``derive.urdf_chain.Chain``, or the table a generated module holds) is a list
of bodies, each a movable joint (revolute or prismatic, its unit axis in its own frame)
with the rigid body after it: its origin (4x4, the previous body's frame to the joint's
at q = 0), its mass, first moment h = m c and rotational inertia about its frame's
origin. The algorithms are the standard spatial-vector ones (Featherstone, "Rigid Body
Dynamics Algorithms", 2008), in Pinocchio's conventions (body i's frame is joint i's after
its motion; gravity a vector in the base frame, default [0, 0, -9.81]):

* :func:`pose`: the tool frame's rotation and position in the base frame;
* :func:`rnea`: inverse dynamics, tau = H(q) q'' + C(q, q') q' + G(q) (recursive Newton-Euler);
* :func:`crba`: H(q) (composite rigid bodies), the whole symmetric matrix;
* :func:`log3`: a rotation's rotation vector, finite with finite derivatives at the identity.

The chain's fixed numbers are constants of the expression; entries of fixed rotations
within ``SNAP`` of 0 or +-1 are made exactly that, so that the expression drops the terms
a URDF's cos(pi/2) = 6e-17 would keep alive. Everything is SX: exact derivatives for free.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

SNAP = 1e-14
GRAVITY = (0.0, 0.0, -9.81)


@dataclass(frozen=True)
class Body:
    """One body of a chain: a movable joint and the rigid body after it (numbers only; a
    ``derive.urdf_chain.Body`` has the same fields and serves as well)."""

    type: str
    origin: np.ndarray
    axis: np.ndarray
    mass: float
    h: np.ndarray
    inertia: np.ndarray


def bodies(table: Sequence[tuple]) -> tuple[Body, ...]:
    """The bodies of a generated module's table: per body (type, origin (4 rows of 4),
    axis, mass, h, inertia (3 rows of 3))."""
    return tuple(Body(kind, np.array(origin, dtype=float), np.array(axis, dtype=float), float(mass),
                      np.array(h, dtype=float), np.array(inertia, dtype=float))
                 for kind, origin, axis, mass, h, inertia in table)


def _snap(M) -> np.ndarray:
    M = np.array(M, dtype=float)
    for v in (0.0, 1.0, -1.0):
        M[np.abs(M - v) < SNAP] = v
    return M


def _dm(M) -> ca.SX:
    """A constant of the expression (SX: every quantity below is one type)."""
    return ca.SX(_snap(M))


def _rotation(axis, c: ca.SX, s: ca.SX) -> ca.SX:
    """The rotation about the unit ``axis`` whose angle has cosine c and sine s."""
    a = _snap(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return ca.SX.eye(3) + s * _dm(K) + (1 - c) * _dm(K @ K)


def _links(bodies: Sequence[Body], q: ca.SX) -> list[tuple[ca.SX, ca.SX]]:
    """Per body: (R, p), its frame's rotation and origin in the previous body's frame."""
    out = []
    for i, b in enumerate(bodies):
        R0, p0 = _dm(b.origin[:3, :3]), _dm(b.origin[:3, 3])
        if b.type == "prismatic":
            out.append((R0, p0 + ca.mtimes(R0, _dm(b.axis)) * q[i]))
        else:
            out.append((ca.mtimes(R0, _rotation(b.axis, ca.cos(q[i]), ca.sin(q[i]))), p0))
    return out


def frames(bodies: Sequence[Body], q: ca.SX) -> list[tuple[ca.SX, ca.SX]]:
    """Per body: its frame's rotation and origin in the base frame."""
    R, p = ca.SX.eye(3), ca.SX.zeros(3)
    out = []
    for Ri, pi in _links(bodies, q):
        R, p = ca.mtimes(R, Ri), p + ca.mtimes(R, pi)
        out.append((R, p))
    return out


def pose(bodies: Sequence[Body], tool: np.ndarray, q: ca.SX) -> tuple[ca.SX, ca.SX]:
    """The tool frame's rotation (3x3) and position (3) in the base frame."""
    tool = np.asarray(tool, dtype=float)
    R, p = frames(bodies, q)[-1]
    return ca.mtimes(R, _dm(tool[:3, :3])), p + ca.mtimes(R, _dm(tool[:3, 3]))


def _motion_subspace(b: Body) -> tuple[ca.SX, ca.SX]:
    """The joint's motion subspace S as (angular, linear) parts."""
    a, z = _dm(b.axis), ca.SX.zeros(3)
    return (z, a) if b.type == "prismatic" else (a, z)


def _inertia_times(b: Body, w: ca.SX, v: ca.SX) -> tuple[ca.SX, ca.SX]:
    """The body's spatial inertia times the motion (w, v): the force (moment, force); its
    inertial numbers may be symbols (``apfc.base_params``: the regressor is their Jacobian)."""
    h, inertia = (M if isinstance(M, ca.SX) else _dm(M) for M in (b.h, b.inertia))
    return ca.mtimes(inertia, w) + ca.cross(h, v), b.mass * v - ca.cross(h, w)


def rnea(bodies: Sequence[Body], q: ca.SX, qdot: ca.SX | None, qddot: ca.SX | None,
         gravity: Sequence[float] = GRAVITY) -> ca.SX:
    """tau = H(q) q'' + C(q, q') q' + G(q); ``qdot`` or ``qddot`` None means zero, so
    ``rnea(b, q, None, None)`` is G(q) and ``rnea(b, q, qdot, None)`` is C(q, q') q' + G(q)."""
    links = _links(bodies, q)
    w, v = ca.SX.zeros(3), ca.SX.zeros(3)
    dw, dv = ca.SX.zeros(3), -ca.SX(np.asarray(gravity, dtype=float))  # the base accelerating up: gravity
    forces = []
    for i, b in enumerate(bodies):
        R, p = links[i]
        Rt = R.T
        sw, sv = _motion_subspace(b)
        w, v, dw, dv = (ca.mtimes(Rt, w), ca.mtimes(Rt, v + ca.cross(w, p)), ca.mtimes(Rt, dw),
                        ca.mtimes(Rt, dv + ca.cross(dw, p)))
        if qdot is not None:
            w, v = w + sw * qdot[i], v + sv * qdot[i]
            dw = dw + ca.cross(w, sw) * qdot[i]
            dv = dv + (ca.cross(w, sv) + ca.cross(v, sw)) * qdot[i]
        if qddot is not None:
            dw, dv = dw + sw * qddot[i], dv + sv * qddot[i]
        n, f = _inertia_times(b, dw, dv)
        if qdot is not None:
            mn, mf = _inertia_times(b, w, v)
            n, f = n + ca.cross(w, mn) + ca.cross(v, mf), f + ca.cross(w, mf)
        forces.append([n, f])
    tau = [ca.SX(0)] * len(bodies)
    for i in range(len(bodies) - 1, -1, -1):
        n, f = forces[i]
        sw, sv = _motion_subspace(bodies[i])
        tau[i] = ca.dot(sw, n) + ca.dot(sv, f)
        if i > 0:
            R, p = links[i]
            f_parent = ca.mtimes(R, f)
            forces[i - 1][0] += ca.mtimes(R, n) + ca.cross(p, f_parent)
            forces[i - 1][1] += f_parent
    return ca.vertcat(*tau)


def _skew(v: ca.SX) -> ca.SX:
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def crba(bodies: Sequence[Body], q: ca.SX) -> ca.SX:
    """H(q), the joint-space inertia, symmetric (composite rigid body algorithm)."""
    links, n = _links(bodies, q), len(bodies)
    mass = [b.mass for b in bodies]
    h = [_dm(b.h) for b in bodies]
    inertia = [_dm(b.inertia) for b in bodies]
    for i in range(n - 1, 0, -1):  # each composite body into its parent's frame
        R, p = links[i]
        hr, P = ca.mtimes(R, h[i]), _skew(p)
        H_r = _skew(hr)
        inertia[i - 1] += (ca.mtimes(ca.mtimes(R, inertia[i]), R.T) - ca.mtimes(H_r, P) - ca.mtimes(P, H_r)
                           - mass[i] * ca.mtimes(P, P))
        h[i - 1] += mass[i] * p + hr
        mass[i - 1] += mass[i]
    H = [[ca.SX(0)] * n for _ in range(n)]
    for i in range(n):
        sw, sv = _motion_subspace(bodies[i])
        fn, ff = ca.mtimes(inertia[i], sw) + ca.cross(h[i], sv), mass[i] * sv - ca.cross(h[i], sw)
        H[i][i] = ca.dot(sw, fn) + ca.dot(sv, ff)
        for j in range(i, 0, -1):  # the composite force carried down to each joint below
            R, p = links[j]
            ff = ca.mtimes(R, ff)
            fn = ca.mtimes(R, fn) + ca.cross(p, ff)
            sw, sv = _motion_subspace(bodies[j - 1])
            H[i][j - 1] = H[j - 1][i] = ca.dot(sw, fn) + ca.dot(sv, ff)
    return ca.vertcat(*[ca.horzcat(*row) for row in H])


def log3(R: ca.SX) -> ca.SX:
    """The rotation vector phi of R (R = exp(skew(phi)), |phi| <= pi).

    theta from atan2 (not acos: accurate near pi); phi = theta / (2 sin theta) vee(R - R^T).
    Near the identity (1 - cos theta < 1e-5) the factor is its series in 1 - cos theta, a
    polynomial in R's entries, so phi and its derivatives are finite at R = I. phi jumps at
    theta = pi (the two rotation vectors of a half turn): keep the tool's orientation away
    from a half turn from the reference it is measured against."""
    w = ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
    x = (3 - (R[0, 0] + R[1, 1] + R[2, 2])) / 2  # 1 - cos(theta)
    s2 = ca.norm_2(w)  # 2 sin(theta)
    k = ca.if_else(x < 1e-5, (1 + x / 3 + 2 * x**2 / 15) / 2, ca.atan2(s2, 2 * (1 - x)) / s2)
    return k * w


def tool_position(bodies: Sequence[Body], tool: np.ndarray, q: ca.SX) -> ca.SX:
    """x(q): the tool's position in the base frame, three numbers."""
    return pose(bodies, tool, q)[1]


def tool_pose(bodies: Sequence[Body], tool: np.ndarray, q: ca.SX, reference: np.ndarray | None = None) -> ca.SX:
    """x(q): the tool's position and its orientation as the rotation vector of
    R_ref^T R(q) (``reference``: R_ref, default the identity), six numbers."""
    R, p = pose(bodies, tool, q)
    ref = np.eye(3) if reference is None else reference
    return ca.vertcat(p, log3(ca.mtimes(_dm(ref).T, R)))


def known_robot(bodies: Sequence[Body], tool: np.ndarray, kind: str, reference: np.ndarray, q: ca.SX,
                qdot: ca.SX) -> tuple[ca.SX, ...]:
    """A known robot at (q, q'): x(q) (``kind`` "position" or "pose"), x', J = dx/dq, J',
    H, C (the velocity forces C(q, q') q') and G, as a generated module uses them."""
    x = tool_position(bodies, tool, q) if kind == "position" else tool_pose(bodies, tool, q, np.asarray(reference))
    J = ca.jacobian(x, q)
    Jdot = ca.reshape(ca.mtimes(ca.jacobian(ca.vec(J), q), qdot), J.size1(), J.size2())
    G = rnea(bodies, q, None, None)
    C = rnea(bodies, q, qdot, None, gravity=(0.0, 0.0, 0.0))
    return x, ca.mtimes(J, qdot), J, Jdot, crba(bodies, q), C, G


def row_norms_product(M: ca.SX) -> ca.SX:
    """The product of M's row norms: |det M| <= it (Hadamard), the scale of a det's smallness."""
    out = ca.SX(1)
    for i in range(M.size1()):
        out = out * ca.norm_2(M[i, :])
    return out
