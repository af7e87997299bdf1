"""A URDF robot's own inertial parameters as unknowns: its joint-torque regressor and its base
parameters (the minimal set), found numerically.

Per movable body the ten standard parameters in Pinocchio's order (``PARAMETERS``): the mass,
the first moment m c and the rotational inertia about the body's frame origin (xx, xy, yy,
xz, yz, zz), in the body's (joint's) frame. tau = H q'' + C q' + G is linear in them,
tau = Y(q, q', q'') pi: ``regressor`` is that Y, the Jacobian of apfc's own recursive
Newton-Euler (``apfc.rigid_body.rnea``) with the parameters as symbols.

Not every column of Y is excited (the first body's mass never moves a torque) and some are
combinations of others (a joint's parameters regroup with the next body's), so pi is not
identifiable from torques; its base set is. ``base`` finds it by the usual numeric rank
reduction: Y stacked over random states within the joint limits, QR without pivoting with
the columns last body first, a column kept where its |R_kk| is above a tolerance relative to
the largest; every other column is then a combination of the kept ones, Y_dep = Y_base B, and
the base parameters are pi_base = pi_kept + B pi_dep (``Base.values``), with
tau = Y_base pi_base exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from apfc.rigid_body import rnea

__all__ = ["PARAMETERS", "Base", "base", "independent", "parameter_names", "parameters", "regressor", "stacked"]

PARAMETERS = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
TOL = 1e-8  # |R_kk| below this times the largest: a dependent (or unexcited) column


def parameter_names(n: int) -> tuple[str, ...]:
    """``m_1, mcx_1, ..., Izz_n``: the ten parameters of each of n bodies."""
    return tuple(f"{p}_{i + 1}" for i in range(n) for p in PARAMETERS)


def parameters(bodies: Sequence) -> np.ndarray:
    """The bodies' standard parameters (10 n numbers, ``parameter_names`` order)."""
    out = []
    for b in bodies:
        inertia = np.asarray(b.inertia, dtype=float)
        out += [float(b.mass), *map(float, b.h), inertia[0, 0], inertia[0, 1], inertia[1, 1], inertia[0, 2],
                inertia[1, 2], inertia[2, 2]]
    return np.array(out)


def regressor(bodies: Sequence, gravity: Sequence[float] = (0.0, 0.0, -9.81)) -> ca.Function:
    """Y(q, q', q'') (n x 10 n): tau = Y pi for the bodies' kinematics and any parameters."""
    n = len(bodies)
    q, qd, qdd = (ca.SX.sym(name, n) for name in ("q", "qd", "qdd"))
    pi = ca.SX.sym("pi", 10 * n)
    symbolic = []
    for i, b in enumerate(bodies):
        m, h, (xx, xy, yy, xz, yz, zz) = pi[10 * i], pi[10 * i + 1:10 * i + 4], ca.vertsplit(pi[10 * i + 4:10 * i + 10])
        inertia = ca.vertcat(ca.horzcat(xx, xy, xz), ca.horzcat(xy, yy, yz), ca.horzcat(xz, yz, zz))
        symbolic.append(replace(b, mass=m, h=h, inertia=inertia))
    tau = rnea(symbolic, q, qd, qdd, gravity)
    return ca.Function("regressor", [q, qd, qdd], [ca.jacobian(tau, pi)])


@dataclass(frozen=True)
class Base:
    """The base parameters: ``kept`` (indices into ``parameter_names``, the independent
    columns), ``dependent`` (the others), ``B`` (Y_dep = Y_base B), and per base parameter
    its name, its value at the chain's numbers and what it regroups (``terms``)."""

    names: tuple[str, ...]
    kept: tuple[int, ...]
    dependent: tuple[int, ...]
    B: np.ndarray
    values: np.ndarray
    terms: tuple[str, ...]


def base(bodies: Sequence, lower, upper, samples: int = 200, seed: int = 0, tol: float = TOL) -> Base:
    """The base parameters of ``bodies`` over ``samples`` random states (q within [lower,
    upper], q' and q'' in [-3, 3]); see the module's text."""
    n = len(bodies)
    names = parameter_names(n)
    rng = np.random.default_rng(seed)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    Q = lower + (upper - lower) * rng.random((samples, n))
    QD, QDD = rng.uniform(-3.0, 3.0, (2, samples, n))
    W = stacked(np.array(regressor(bodies).map(samples)(Q.T, QD.T, QDD.T)), 10 * n)
    order = [j for i in range(n - 1, -1, -1) for j in range(10 * i, 10 * i + 10)]  # last body first
    kept, dependent, B = independent(W, order, tol)
    pi = parameters(bodies)
    values = pi[list(kept)] + B @ pi[list(dependent)]
    terms = tuple(" ".join([names[k]] + [f"{c:+.6g} {names[d]}" for c, d in zip(B[i], dependent, strict=True) if c])
                  for i, k in enumerate(kept))
    return Base(tuple(names[k] for k in kept), kept, dependent, B, values, terms)



def stacked(out: np.ndarray, width: int) -> np.ndarray:
    """A mapped call's n x (N width) output as each state's n rows, stacked: (N n) x width."""
    n, N = out.shape[0], out.shape[1] // width
    return out.reshape(n, N, width).transpose(1, 0, 2).reshape(N * n, width)


def independent(W: np.ndarray, order, tol: float = TOL, scaled: bool = False) -> tuple[tuple, tuple, np.ndarray]:
    """(kept, dependent, B) of the columns of W (rows: states stacked): QR without pivoting
    in ``order``, a column kept where its |R_kk| is above ``tol`` of the largest (``scaled``:
    the columns first scaled to unit norm, a zero one never kept); W_dep = W_kept B, its
    entries below 1e-10 of the largest set to 0."""
    cols = W[:, order]
    norms = np.linalg.norm(cols, axis=0)
    if scaled:
        cols = cols / np.where(norms > 0, norms, 1.0)
    diag = np.abs(np.diag(np.linalg.qr(cols, mode="r"))) * ((norms > 0) if scaled else 1.0)
    kept = tuple(sorted(order[k] for k in np.flatnonzero(diag > tol * diag.max())))
    dependent = tuple(sorted(set(range(W.shape[1])) - set(kept)))
    B = np.linalg.lstsq(W[:, list(kept)], W[:, list(dependent)], rcond=None)[0] if dependent else \
        np.zeros((len(kept), 0))
    B[np.abs(B) < 1e-10 * max(1.0, np.abs(B).max(initial=0.0))] = 0.0
    return kept, dependent, B
