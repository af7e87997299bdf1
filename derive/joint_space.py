"""Joint-space form of the passive mechanism, (2.3)-(2.9), and the closed-loop plant.

Everything is obtained by substitution of (2.3)-(2.5) into (2.2); nothing is typed in.
Note (READING.md, erratum 1): the paper's (2.8) is wrong as printed. Substitution gives

    H_p(q) = H_p* J,   C_p(q, q') = C_p*(x, x') + H_p* J'(q) q',   G_p(q) = G_p*(x)

where J'(q) = dJ/dt = (dJ/dq) q'. The friction force is *not* multiplied by J.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from derive.mechanism import F, Mechanism, q, qdot, x, xdot

# Symbols of the controller's torque law, which must be affine in the measured force:
# tau = tau0 + tau_F * F.
tau0, tau_F = sp.symbols("tau0 tau_F", real=True)


@dataclass(frozen=True)
class JointSpace:
    """The mechanism's kinematics and dynamics in the robot's joint coordinate ``q``."""

    x: sp.Expr      # x(q)                      (2.3)
    J: sp.Expr      # dx/dq                     (2.4)
    Jdot: sp.Expr   # dJ/dt = (dJ/dq) q'        (2.5)
    xdot: sp.Expr   # J q'
    H: sp.Expr
    C: sp.Expr
    G: sp.Expr
    Hp: sp.Expr     # H_p* J                    (2.7)
    Cp: sp.Expr     # C_p* + H_p* J' q'         (2.8), corrected
    Gp: sp.Expr     # G_p*                      (2.9)
    Hp_star: sp.Expr  # H_p*, C_p*, G_p* in joint coordinates
    Cp_star: sp.Expr
    Gp_star: sp.Expr


def joint_space(mech: Mechanism) -> JointSpace:
    """Substitute x = x(q), x' = J q' into the passive model and collect (2.6)-(2.9)."""
    xq = mech.x_of_q
    J = sp.diff(xq, q)
    Jdot = sp.diff(J, q) * qdot
    xd = J * qdot
    to_joint = {x: xq, xdot: xd}
    Hp_star = mech.Hp_star.xreplace(to_joint)
    Cp_star = mech.Cp_star.xreplace(to_joint)
    Gp_star = mech.Gp_star.xreplace(to_joint)
    # (2.2) with (2.5): H_p*(J q'' + J' q') + C_p* + G_p* = F, i.e. (2.6) with:
    Hp = Hp_star * J
    Cp = Cp_star + Hp_star * Jdot * qdot
    Gp = Gp_star
    return JointSpace(x=xq, J=J, Jdot=Jdot, xdot=xd, H=mech.H, C=mech.C, G=mech.G,
                      Hp=Hp, Cp=Cp, Gp=Gp, Hp_star=Hp_star, Cp_star=Cp_star, Gp_star=Gp_star)


@dataclass(frozen=True)
class Plant:
    """Acceleration and force of the rigidly attached system for tau = tau0 + tau_F F.

    The robot (2.1) and the passive mechanism (2.6) share q, so the unknowns q'' and F
    satisfy two linear equations. Their determinant is ``den``; the loop is ill-posed
    where it vanishes.
    """

    qddot: sp.Expr
    F: sp.Expr
    den: sp.Expr
    den_scale: sp.Expr  # a positive magnitude against which |den| is judged


def plant(js: JointSpace) -> Plant:
    """Solve robot + passive mechanism + affine torque law for (q'', F), exactly.

    ``js`` may be written with the opaque symbols J, Jdot (see ``regressor.opaque``); the
    solution is then in the same symbols, and Cramer's rule is checked as a rational
    identity, which holds for every J(q).
    """
    qdd_s = sp.Symbol("qddot_unknown")
    robot = sp.Eq(js.H * qdd_s + js.C + js.G + js.J * F, tau0 + tau_F * F)
    passive = sp.Eq(js.Hp * qdd_s + js.Cp + js.Gp, F)
    A, rhs = sp.linear_eq_to_matrix([robot, passive], [qdd_s, F])
    den = A.det()
    # Cramer's rule keeps the common denominator explicit (and visible in the output).
    qdd = (rhs[0] * A[1, 1] - A[0, 1] * rhs[1])
    force = (A[0, 0] * rhs[1] - rhs[0] * A[1, 0])
    sign = -1 if sp.expand(den).could_extract_minus_sign() else 1
    den = sp.expand(sign * den)
    qdd = sp.expand(sign * qdd) / den
    force = sp.expand(sign * force) / den
    scale = sum(abs(t) for t in sp.Add.make_args(den))
    return Plant(qddot=qdd, F=force, den=den, den_scale=scale)


def verify_plant(js: JointSpace, pl: Plant) -> None:
    """Refuse a plant solution that does not satisfy both equations of motion identically
    (Cramer's rule is a rational identity: ``zero.is_zero`` decides it fast)."""
    from derive.zero import is_zero

    robot = js.H * pl.qddot + js.C + js.G + js.J * pl.F - (tau0 + tau_F * pl.F)
    passive = js.Hp * pl.qddot + js.Cp + js.Gp - pl.F
    for name, resid in (("robot", robot), ("passive mechanism", passive)):
        if not is_zero(resid):
            raise RuntimeError(f"plant solution does not satisfy the {name}'s equation of motion")
