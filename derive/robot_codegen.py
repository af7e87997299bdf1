"""The generated module of a URDF robot and its passive mechanism (see :mod:`derive.robot_derive`).

Its constants and builders have the names and signatures of every generated module
(``apfc.model`` loads it as any other), plus ``known_torque``: the part of (3.7) with no
unknown parameter, which the model-based laws add to Phi theta.
"""

from __future__ import annotations

import sympy as sp

from derive.printer import PASSIVE_DOC, Writer, casadi_code, unpack
from derive.robot_derive import RobotDerivation, _matrix, _vector, header_constants

# names the module uses for its own variables: a file's parameter, switch or coordinate may not take them
OWN_NAMES = frozenset({"rigid_body", "BODIES", "TOOL", "REFERENCE", "X_OF_Q", "A", "Y", "w", "e0", "Mq", "rq",
                       "passive", "robot", "robot_unknown", "full", "theta_env", "UNKNOWN_ROBOT", "ENVIRONMENT",
                       "ENVIRONMENT_IDS", "ENVIRONMENT_SWITCHED"})


def render(d: RobotDerivation, header: list[str]) -> str:
    """The module's text after its ``header`` comment lines (without the body seal)."""
    mech = d.mechanism
    n, npar, ns = mech.n, len(mech.parameters), len(mech.switches)
    lines = list(header)
    w = _Writer(lines)
    w(f'"""Generated model {mech.name} (its description: DESCRIPTION).')
    w()
    robot_is = ("its numbers are BODIES, the plant's; unknown to the laws" if mech.robot_parameters == "unknown"
                else "known: its numbers are BODIES")
    w(f"Builders of CasADi functions for this {n}-joint URDF robot ({robot_is}) and")
    w("its passive mechanism (unknown). Inputs: q, qdot (joint coordinates/rates, in COORDINATES order),")
    w("F (measured force, one component per ENDPOINT coordinate), p (all parameters, in PARAMETERS")
    w("order), known (the controller's known parameters, in KNOWN order), s (contact switches).")
    w('"""')
    w()
    header_constants(w, d)
    w()
    w()
    params = [str(p) for p in mech.parameters]
    known = [str(p) for p in mech.known]
    switches = [str(s) for s in mech.switch_symbols]
    xs, xds = [str(s) for s in mech.x], [str(s) for s in mech.xdot]
    Fs = [str(s) for s in mech.F]
    robot = "x, xdot, J, Jdot, H, C, G = rigid_body.known_robot(BODIES, TOOL, X_OF_Q, REFERENCE, q, qdot)"
    passive = [("Hp_star", _matrix(mech.Hp_star)), ("Cp_star", _vector(mech.Cp_star)),
               ("Gp_star", _vector(mech.Gp_star))]
    sym = lambda name, size: f"ca.SX.sym({name!r}, {size})"  # noqa: E731
    ins_js = [("q", sym("q", n)), ("qdot", sym("qdot", n)), ("p", sym("p", npar)), ("s", sym("s", ns))]

    def unpack_x():
        unpack(w, xs, "x")
        unpack(w, xds, "xdot")

    w.function("joint_space", "Kinematics and joint-space dynamics, the matrix form of (2.3)-(2.9).", ins_js,
               [(params, "p"), (switches, "s")], [robot], unpack_x,
               passive + [("Hp", "ca.mtimes(Hp_star, J)"),
                          ("Cp", "Cp_star + ca.mtimes(Hp_star, ca.mtimes(Jdot, qdot))"), ("Gp", "Gp_star")],
               ["x", "xdot", "J", "Jdot", "H", "C", "G", "Hp", "Cp", "Gp"])
    w.function("plant", "Acceleration and force for the torque law tau = tau0 + tau_F F (tau_F n x n): the robot "
               "and\n    the passive mechanism give Mq qddot = rq with Mq = H + (J^T - tau_F) Hp_star J, solved "
               "inside the\n    graph; den = det Mq (ill-posed where it vanishes), den_scale the product of its "
               "row norms.",
               ins_js + [("tau0", sym("tau0", n)), ("tau_F", f"ca.SX.sym('tau_F', {n}, {n})")],
               [(params, "p"), (switches, "s")], [robot], unpack_x,
               passive + [("passive", "ca.mtimes(Hp_star, ca.mtimes(Jdot, qdot)) + Cp_star + Gp_star"),
                          ("Mq", "H + ca.mtimes(J.T - tau_F, ca.mtimes(Hp_star, J))"),
                          ("rq", "tau0 - C - G - ca.mtimes(J.T - tau_F, passive)"),
                          ("qddot", "ca.solve(Mq, rq)"),
                          ("F", "ca.mtimes(Hp_star, ca.mtimes(J, qddot)) + passive"),
                          ("den", "ca.det(Mq)"),
                          ("den_scale", "rigid_body.row_norms_product(Mq)")],
               ["qddot", "F", "den", "den_scale"])
    ins_reg = [("q", sym("q", n)), ("qdot", sym("qdot", n)), ("F", sym("F", n)), ("known", sym("known", len(known))),
               ("s", sym("s", ns))]
    unpack_reg = [(Fs, "F"), (known, "known"), (switches, "s")]
    Y = "ca.horzcat(" + ", ".join(_vector(col) for col in d.Y) + ")" if d.Y else f"ca.SX({n}, 0)"
    A = ("A", "ca.solve(J.T, H).T")  # H J^-1 (H symmetric)
    if mech.robot_parameters == "unknown":
        _unknown_robot(w, d, ins_reg, unpack_reg, robot, unpack_x, Y, [("p", sym("p", npar)), ("s", sym("s", ns))],
                       [(params, "p"), (switches, "s")])
    else:
        w.function("regressor", f"The regressor Phi(q, qdot, F) of (3.7), {n} x len(THETA): H J^-1 Y(x, xdot, F) "
                   "(s: known switches only).", ins_reg, unpack_reg, [robot], unpack_x,
                   [("Y", Y), A, ("regressor", "ca.mtimes(A, Y)")], ["regressor"])
        w.function("psi", "Psi = J^-T Phi (the error model's), one column per THETA.", ins_reg, unpack_reg, [robot],
                   unpack_x, [("Y", Y), A, ("psi", "ca.solve(J.T, ca.mtimes(A, Y))")], ["psi"])
        w.function("known_torque", "The known part of (3.7): H J^-1 (e0 - Jdot qdot) + C + G, e0 the terms of\n"
                   "    H_p*^-1 [F - C_p* - G_p*] without unknown parameters (the model-based laws add it).",
                   ins_reg, unpack_reg, [robot], unpack_x,
                   [("e0", _vector(d.e0)), A, ("w", "ca.mtimes(A, e0 - ca.mtimes(Jdot, qdot)) + C + G")], ["w"])
        w.function("theta", "The true parameter groups theta*(p, s), one entry per THETA.",
                   [("p", sym("p", npar)), ("s", sym("s", ns))], [(params, "p"), (switches, "s")], [], None,
                   [("theta", _vector(d.theta) if d.theta else "ca.SX(0, 1)")], ["theta"])
    guards = [s.guard for s in mech.switches]
    rates = [sum(sp.diff(g, x) * xd for x, xd in zip(mech.x, mech.xdot, strict=True)) for g in guards]
    guard_out = [("guard", _vector(guards) if guards else "ca.SX(0, 1)"),
                 ("guard_rate", _vector(rates) if guards else "ca.SX(0, 1)")]
    w.function("guards", "Contact guards (switch i is 1 where guard_i > 0) and their rates.",
               [("q", sym("q", n)), ("qdot", sym("qdot", n)), ("p", sym("p", npar))], [(params, "p")], [robot],
               unpack_x, guard_out, ["guard", "guard_rate"])
    w.function("passive", PASSIVE_DOC, [("x", sym("x", n)), ("xdot", sym("xdot", n)), ("p", sym("p", npar)),
                                        ("s", sym("s", ns))],
               [(params, "p"), (switches, "s")], [], unpack_x, passive + guard_out,
               ["Hp_star", "Cp_star", "Gp_star", "guard", "guard_rate"])
    w('def plant_jacobian():')
    w('"""d(qdot, qddot)/d(q, qdot) of the plant for a given torque law (CasADi AD)."""', 1)
    w("f = plant()", 1)
    w("q, qdot, p, s, tau0, tau_F = (ca.SX.sym(n, f.size1_in(i), f.size2_in(i)) for i, n in "
      "enumerate(f.name_in()))", 1)
    w("qddot = f(q, qdot, p, s, tau0, tau_F)[0]", 1)
    w("jac = ca.jacobian(ca.vertcat(qdot, qddot), ca.vertcat(q, qdot))", 1)
    w("return ca.Function('plant_jacobian', [q, qdot, p, s, tau0, tau_F], [jac],", 1)
    w("['q', 'qdot', 'p', 's', 'tau0', 'tau_F'], ['jac'])", 3)
    return "\n".join(lines) + "\n"


def _unknown_robot(w, d: RobotDerivation, ins_reg, unpack_reg, robot, unpack_x, Y, ins_theta, unpack_theta) -> None:
    """The robot's own parameters unknown: the full columns of (3.7) (``environment``), their
    reduction at import (``UNKNOWN_ROBOT``, which THETA then names), Phi, Psi and theta*."""
    full = [("Y", Y), ("e0", _vector(d.e0)), ("full", "robot_unknown.columns(BODIES, q, qdot, J, Jdot, Y, e0)")]
    w.function("environment", "Phi_full of apfc.robot_unknown: [Y_H(q, J^-1 (e0 - Jdot qdot)) + Y_CG(q, qdot)] and "
               "Y_H(q, J^-1 Y_j)\n    per environment group j, every body's ten parameters each.", ins_reg,
               unpack_reg, [robot], unpack_x, full, ["full"])
    w("# The robot's own parameters are unknown: theta* holds its base parameters and their products with")
    w("# the environment's groups (ENVIRONMENT), reduced to an independent set when this module is imported")
    w("# (apfc.robot_unknown.reduce: numeric, over seeded random states; UNKNOWN_ROBOT.terms says what each")
    w("# entry absorbs). THETA names that set.")
    w("ENVIRONMENT, ENVIRONMENT_IDS, ENVIRONMENT_SWITCHED = THETA, THETA_IDS, THETA_SWITCHED")
    w("UNKNOWN_ROBOT = robot_unknown.reduce(BODIES, Q_RANGE, environment(), ENVIRONMENT, ENVIRONMENT_IDS,")
    w("ENVIRONMENT_SWITCHED, tuple(DEFAULTS[k] for k in KNOWN), len(SWITCHES))", 4)
    w("THETA, THETA_IDS, THETA_SWITCHED = UNKNOWN_ROBOT.names, UNKNOWN_ROBOT.ids, UNKNOWN_ROBOT.switched")
    w()
    w()
    n = d.mechanism.n
    w.function("regressor", f"The regressor Phi(q, qdot, F) of (3.7), {n} x len(THETA): the kept columns of "
               "Phi_full.", ins_reg, unpack_reg, [robot], unpack_x,
               full + [("regressor", "UNKNOWN_ROBOT.regressor(full)")], ["regressor"])
    w.function("psi", "Psi = J^-T Phi (the error model's), one column per THETA.", ins_reg, unpack_reg, [robot],
               unpack_x, full + [("psi", "ca.solve(J.T, UNKNOWN_ROBOT.regressor(full))")], ["psi"])
    w.function("theta", "The true theta*(p, s): the robot's (the URDF's numbers) and the environment's groups.",
               ins_theta, unpack_theta, [], None,
               [("theta_env", _vector(d.theta) if d.theta else "ca.SX(0, 1)"),
                ("theta", "UNKNOWN_ROBOT.theta(theta_env)")], ["theta"])


class _Writer(Writer):
    def function(self, name, doc, inputs, unpacks, statements, after, outputs, returned):
        """``def name(): ...``: symbols, unpacked vectors, the robot's statements, then ``after``
        (x's unpacking), the outputs, and the CasADi Function of ``returned``."""
        self.head(name, doc, inputs, unpacks)
        for st in statements:
            self(st, 1)
        if after is not None:
            after()
        for oname, code in outputs:
            self(f"{oname} = {code}", 1)
        ins = ", ".join(i for i, _ in inputs)
        self(f"return ca.Function({name!r}, [{ins}], [{', '.join(returned)}],", 1)
        self(f"[{', '.join(repr(i) for i, _ in inputs)}], [{', '.join(map(repr, returned))}])", 3)
        self()
        self()


__all__ = ["OWN_NAMES", "render", "casadi_code"]
