"""A URDF robot whose own inertial parameters are unknown (the paper's assumption): the
force-control regressor of (3.7) with theta* holding the robot's base parameters and their
products with the environment's groups.

With e = H_p*^-1 [F - C_p* - G_p*] = Y_e theta_e + e0 (``derive.robot_derive``) and the
robot's torque linear in its ten standard parameters a body, pi (``apfc.base_params``:
tau = Y(q, q', q'') pi), (3.7) reads

    Phi theta* = H J^-1 (e - J' q') + C q' + G
               = [Y_H(q, J^-1 (e0 - J' q')) + Y_CG(q, q')] pi + sum_j theta_e,j Y_H(q, J^-1 Y_e,j) pi,

with Y_H(q, v) = Y(q, 0, v) without gravity (H v = Y_H pi) and Y_CG(q, q') = Y(q, q', 0) with
it. These (1 + len(theta_e)) 10 n columns, one per pi_k and one per product theta_e,j pi_k,
are reduced to an independent set as a robot's base parameters are: stacked over random
states (q within its range, q' in [-2, 2], F in [-5, 5], the known parameters drawn about
their defaults, the switches at random), QR without pivoting in that order (the pi columns
first, each block last body first), a column kept where its |R_kk| is above 1e-8 of the
largest. Every other column is a combination of the kept, Phi_dep = Phi_kept B, so each kept
entry absorbs the others': theta*_i = theta_kept,i + (B theta_dep)_i, and Phi theta* is
unchanged. The relation is checked on fresh states (and other parameter values) before it is
used: one that does not hold everywhere is refused, never used.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from apfc.base_params import independent, parameter_names, parameters, regressor, stacked

__all__ = ["UnknownRobot", "columns", "reduce"]

TOL = 1e-8
CHECK = 1e-7  # the relation's residual on fresh states, relative to the columns' size


def columns(bodies: Sequence, q, qdot, J, Jdot, Y, e0) -> ca.SX:
    """Phi_full (n x (1 + len(theta_e)) 10 n): the pi columns, then one block per theta_e,j."""
    n = len(bodies)
    Y_H = regressor(bodies, gravity=(0.0, 0.0, 0.0))
    Y_CG = regressor(bodies)
    zero = ca.SX.zeros(n)
    out = [Y_H(q, zero, ca.solve(J, e0 - ca.mtimes(Jdot, qdot))) + Y_CG(q, qdot, zero)]
    V = ca.solve(J, Y)
    out += [Y_H(q, zero, V[:, j]) for j in range(Y.size2())]
    return ca.horzcat(*out)


@dataclass(frozen=True)
class UnknownRobot:
    """The reduced set: ``names`` (and ``ids``, ``switched``) of the kept columns, their
    indices ``kept`` into Phi_full and the others' ``dependent``, ``B`` (Phi_dep = Phi_kept B),
    ``pi`` the robot's true standard parameters (the URDF's), ``terms`` what each absorbs."""

    names: tuple[str, ...]
    ids: tuple[str, ...]
    switched: tuple[bool, ...]
    kept: tuple[int, ...]
    dependent: tuple[int, ...]
    B: np.ndarray
    pi: np.ndarray
    terms: tuple[str, ...]
    robot_only: int  # how many of the kept entries are the robot's own base parameters
    symbols: tuple[str, ...] = ()  # the robot's parameter names, as the entries spell them

    def regressor(self, full: ca.SX) -> ca.SX:
        """Phi: the kept columns of Phi_full."""
        return ca.horzcat(*[full[:, k] for k in self.kept]) if self.kept else ca.SX(full.size1(), 0)

    def theta(self, theta_env: ca.SX) -> ca.SX:
        """theta*: each kept entry of (pi, theta_e,1 pi, ...) with the dependent ones it absorbs."""
        full = ca.vertcat(ca.DM(self.pi), *[theta_env[j] * ca.DM(self.pi) for j in range(theta_env.numel())])
        kept = ca.vertcat(*[full[k] for k in self.kept])
        if not self.dependent:
            return kept
        return kept + ca.mtimes(ca.DM(self.B), ca.vertcat(*[full[d] for d in self.dependent]))


def _draws(rng, n_x: int, n: int, q_range, known_defaults, n_switches: int, samples: int):
    lo, hi = np.array(q_range, dtype=float).T
    Q = lo + (hi - lo) * rng.random((samples, n))
    QD = rng.uniform(-2.0, 2.0, (samples, n))
    F = rng.uniform(-5.0, 5.0, (samples, n_x))
    d = np.asarray(known_defaults, dtype=float)
    K = np.where(d != 0, d * rng.uniform(0.5, 1.5, (samples, len(d))), rng.uniform(-1.0, 1.0, (samples, len(d))))
    S = rng.integers(0, 2, (samples, n_switches)).astype(float)
    return Q, QD, F, K, S


def _stack(full: ca.Function, draws) -> np.ndarray:
    Q, QD, F, K, S = draws
    return stacked(np.array(full.map(Q.shape[0])(Q.T, QD.T, F.T, K.T, S.T)), full.size2_out(0))


def reduce(bodies: Sequence, q_range, full: ca.Function, env_names: Sequence[str], env_ids: Sequence[str],
           env_switched: Sequence[bool], known_defaults: Sequence[float], n_switches: int,
           seed: int = 0) -> UnknownRobot:
    """The reduced set of Phi_full (``full``: (q, qdot, F, known, s) -> Phi_full) for a
    robot of ``bodies`` within ``q_range``; see the module's text."""
    n = len(bodies)
    pnames = parameter_names(n)
    blocks = [("", "", False)] + list(zip(env_names, env_ids, env_switched, strict=True))
    width = 10 * n * len(blocks)
    if full.size2_out(0) != width:
        raise ValueError(f"the regressor has {full.size2_out(0)} columns, not (1 + {len(env_names)}) x {10 * n}")
    rng = np.random.default_rng(seed)
    samples = max(200, 3 * width // n)
    W = _stack(full, _draws(rng, full.size1_in(2), n, q_range, known_defaults, n_switches, samples))
    order = [10 * n * b + j for b in range(len(blocks)) for i in range(n - 1, -1, -1)
             for j in range(10 * i, 10 * i + 10)]  # pi first, each block last body first
    kept, dependent, B = independent(W, order, TOL, scaled=True)
    check = _stack(full, _draws(np.random.default_rng(seed + 1), full.size1_in(2), n, q_range, known_defaults,
                                n_switches, max(50, samples // 4)))
    size = max(float(np.abs(check).max()), 1e-300)
    residual = float(np.abs(check[:, list(dependent)] - check[:, list(kept)] @ B).max()) if dependent else 0.0
    if residual > CHECK * size:
        raise ValueError(f"the unknown robot's regressor: its dependent columns are combinations of the kept ones only "
                         f"at the states they were found on (residual {residual / size:.2g} of the columns' size on "
                         "others): its reduction depends on the parameters' values; declare the robot known")

    def name(k: int) -> tuple[str, str, bool]:
        group, gid, switched = blocks[k // (10 * n)]
        p = pnames[k % (10 * n)]
        return (f"({group})*{p}" if group else p), (f"{gid}__{p}" if gid else p), switched

    named = [name(k) for k in kept]
    terms = tuple(" ".join([named[i][0]] + [f"{c:+.6g} {name(d)[0]}" for c, d in zip(B[i], dependent, strict=True)
                                            if c]) for i in range(len(kept)))
    switched = tuple(s or any(c and name(d)[2] for c, d in zip(B[i], dependent, strict=True))
                     for i, (_, _, s) in enumerate(named))
    return UnknownRobot(tuple(a for a, _, _ in named), tuple(b for _, b, _ in named), switched, kept, dependent, B,
                        parameters(bodies), terms, sum(k < 10 * n for k in kept), pnames)
