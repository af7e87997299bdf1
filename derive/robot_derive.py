"""A URDF robot (known) and a passive mechanism (unknown): (3.7) and the generated module.

With the robot known, (3.7) reads

    Phi theta* = H J^-1 H_p*^-1 [F - C_p* - G_p*] - H J^-1 J' q' + C q' + G,

and only e = H_p*^-1 [F - C_p* - G_p*] holds unknown parameters. SymPy splits e, in the
passive coordinates x, x' and the force F, into e = Y(x, x', F) theta* + e0(x, x', F) (e0:
the terms of known parameters only, the part's weight g, say) with the one-joint
machinery's grouping (``derive.regressor.group_columns``), and proves the split an
identity. The generated module builds the rest numerically inside the CasADi graph (SX,
so CVODES gets exact Jacobians): x(q), J = dx/dq and J' from the chain
(``apfc.rigid_body``), A = H J^-1 by a linear solve, Phi = A Y, the known torque
w = A (e0 - J' q') + C q' + G (the law adds it: ``known_torque``), Psi = J^-T Phi, and
the force loop solved by ``ca.solve`` instead of printed Cramer's rule.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from derive import progress
from derive.printer import casadi_code, group_constants, printable
from derive.regressor import Space, group_columns, identifier
from derive.robotfile import RobotMechanism
from derive.zero import is_zero

__all__ = ["RobotDerivation", "derive"]


@dataclass(frozen=True)
class RobotDerivation:
    mechanism: RobotMechanism
    Y: tuple          # columns (tuples of n components) in x, x', F, known parameters and switches
    theta: tuple
    names: tuple
    identifiers: tuple
    switched: tuple
    e0: tuple         # the known part of e, n components


def _known_part(expr: sp.Expr, unknown: set) -> tuple[sp.Expr, sp.Expr]:
    """(the terms of ``expr`` without unknowns, the rest), ``expr`` expanded."""
    known: list[sp.Expr] = []
    rest: list[sp.Expr] = []
    for term in sp.Add.make_args(sp.expand(expr)):
        (rest if term.free_symbols & unknown else known).append(term)
    return sp.Add(*known), sp.Add(*rest)


def derive(mech: RobotMechanism) -> RobotDerivation:
    """Validate ``mech``, split e = Y theta* + e0 and prove it."""
    mech.validate()
    progress.step(mech.name, "passive model", first=True)
    n = mech.n
    inv = mech.Hp_star.inv()
    Fv = sp.Matrix(mech.F)
    unknown = set(mech.unknown) | set(mech.unknown_switches)
    parts, e0 = [], [sp.Integer(0)] * n
    for vec in (inv * Fv, -inv * mech.Cp_star, -inv * mech.Gp_star):
        split = [_known_part(c, unknown) for c in vec]
        e0 = [a + k for a, (k, _) in zip(e0, split, strict=True)]
        parts.append(tuple(rest for _, rest in split))
    f = mech.fields
    origin = (f"{f['Hp_star']}", f"{f['Cp_star']} (or {f['Hp_star']})", f["Gp_star"])
    states = tuple((s, -1.0, 1.0) for s in mech.x) + tuple((s, -2.0, 2.0) for s in mech.xdot) \
        + tuple((s, -5.0, 5.0) for s in mech.F)
    known_sw = tuple(sw for sw in mech.switch_symbols if sw not in mech.unknown_switches)
    space = Space(states=states, opaque=(), back={}, known=mech.known, known_switches=known_sw,
                  defaults=mech.defaults)
    progress.step(mech.name, "regressor")
    columns = group_columns(parts, origin, unknown, space, mech.source or mech.name)
    Y = tuple(c for c, _ in columns)
    theta = tuple(t for _, t in columns)
    progress.step(mech.name, "identity check")
    target = inv * (Fv - mech.Cp_star - mech.Gp_star)
    for i in range(n):
        rebuilt = sp.Add(*(c[i] * t for c, t in zip(Y, theta, strict=True))) + e0[i]
        if not is_zero(rebuilt - target[i]):
            raise ValueError(f"{mech.source}: the regressor does not rebuild H_p*^-1 [F - C_p* - G_p*] "
                             f"(component {i + 1}); this is a bug in derive")
        if (e0[i].free_symbols & unknown):
            raise ValueError(f"{mech.source}: the known part holds an unknown parameter; this is a bug in derive")
    names = tuple(str(t) for t in theta)
    return RobotDerivation(mech, Y, theta, names, tuple(identifier(nm) for nm in names),
                           tuple(bool(t.free_symbols & set(mech.unknown_switches)) for t in theta),
                           tuple(sp.simplify(e) for e in e0))


def _floats(values) -> str:
    return "(" + ", ".join(repr(float(v)) for v in values) + ("," if len(values) == 1 else "") + ")"


def _rows(M) -> str:
    return "(" + ", ".join(_floats(row) for row in M) + ")"


def _vector(exprs) -> str:
    return "ca.vertcat(" + ", ".join(casadi_code(e) for e in exprs) + ")"


def _matrix(M: sp.Matrix) -> str:
    return "ca.vertcat(" + ", ".join("ca.horzcat(" + ", ".join(casadi_code(M[i, j]) for j in range(M.cols)) + ")"
                                     for i in range(M.rows)) + ")"


def header_constants(w, d: RobotDerivation) -> None:
    """The module's constants, as every generated module has them, and the chain's table."""
    mech = d.mechanism
    params = [str(p) for p in mech.parameters]
    w("import casadi as ca")
    w()
    w("from apfc import rigid_body" + (", robot_unknown" if mech.robot_parameters == "unknown" else ""))
    w()
    w(f"NAME = {mech.name!r}")
    w(f"DESCRIPTION = {mech.description!r}")
    w(f"KNOWN = {tuple(str(p) for p in mech.known)!r}")
    w(f"UNKNOWN = {tuple(str(p) for p in mech.unknown)!r}")
    w("PARAMETERS = KNOWN + UNKNOWN")
    positive = tuple(str(p) for p in mech.parameters if p.is_positive)
    w(f"POSITIVE = {positive!r}  # declared > 0 by the file")
    w("DEFAULTS = {")
    for p in params:
        w(f"{p!r}: {float(mech.defaults[p])!r},", 1)
    w("}")
    w(f"JOINTS = {mech.n}")
    w(f"COORDINATES = {tuple(str(s) for s in mech.q)!r}")
    w(f"ENDPOINT = {tuple(str(s) for s in mech.x)!r}  # the passive mechanism's coordinates")
    w(f"Q_RANGE = {tuple(tuple(float(v) for v in r) for r in mech.q_range or ())!r}  # the URDF's joint limits")
    w(f"JOINT = {mech.joint!r}  # per joint: rad and N m (revolute), or m and N (prismatic)")
    w(f"START = {mech.start!r}  # the file's default scenario ([start]: q0, qdot0, F_d)")
    group_constants(w, mech, d)
    c = mech.chain
    w(f"# The robot, known: the chain {printable(c.base)} -> {printable(c.tip)} of {printable(mech.urdf)}")
    w(f"# (sha256 {mech.urdf_sha256}), per body (type, origin, axis, mass, m c, inertia about its origin).")
    w(f"ROBOT_JOINTS = {c.joints!r}")
    w("BODIES = rigid_body.bodies((")
    for b in c.bodies:
        w(f"({b.type!r}, {_rows(b.origin)}, {_floats(b.axis)}, {float(b.mass)!r}, {_floats(b.h)},", 1)
        w(f"{_rows(b.inertia)}),", 2)
    w("))")
    w(f"TOOL = {_rows(c.tool)}")
    w(f"X_OF_Q = {mech.pose!r}  # x(q): the tool's position, or its pose (position, rotation vector)")
    w(f"REFERENCE = {_rows(mech.reference)}  # R_ref of the rotation vector (a pose)")
