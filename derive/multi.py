"""n joints: the joint-space model, the regressor (3.7) and the generated module.

The matrix form of the paper's derivation (q, x, F in R^n, J = dx/dq square):

* robot ``H q'' + C + G + J^T F = tau``; passive mechanism ``H_p* x'' + C_p* + G_p* = F``;
* with x' = J q', x'' = J q'' + J' q': ``H_p = H_p* J``, ``C_p = C_p* + H_p* J' q'``,
  ``G_p = G_p*`` (the matrix form of (2.6)-(2.9));
* (3.7): ``Phi theta* = H H_p^-1 [F - C_p - G_p] + C + G``, Phi n x m, with
  ``H H_p^-1 = H J^-1 H_p*^-1``; J^-1 is written adj(J) / det(J) with the entries of J
  and J' that vary with q as opaque symbols (J11, Jdot12, ...) and det(J) as ``detJ``,
  so the algebra is rational and the identity, proved for free symbols, holds for
  every J(q);
* ``Psi = J^-T Phi`` (the adaptive law's error model F~ + K_i s = -Psi theta~).

For n = 1 this is the one-joint derivation (``derive.regressor``) up to how the
module is written; one-joint files without ``[coordinates]`` keep using that.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from derive import progress
from derive.identity import check_identity
from derive.mechanism import MultiMechanism
from derive.printer import PASSIVE_DOC, casadi_code, printable as _printable, unpack as _unpack
from derive.regressor import Space, group_columns, identifier

__all__ = ["MultiDerivation", "derive", "render_into"]

DET = sp.Symbol("detJ", real=True)


@dataclass(frozen=True)
class MultiDerivation:
    """Everything derived from an n-joint mechanism; the input of :func:`render`."""

    mechanism: MultiMechanism
    x: sp.Matrix        # x(q)
    J: sp.Matrix        # dx/dq
    Jdot: sp.Matrix     # dJ/dt
    Hp_star: sp.Matrix  # H_p*, C_p*, G_p* in joint coordinates
    Cp_star: sp.Matrix
    Gp_star: sp.Matrix
    J_opaque: sp.Matrix     # J with its varying entries as symbols J11, ...
    Jdot_opaque: sp.Matrix
    back: dict              # opaque symbol -> its expression (detJ -> det of J_opaque)
    Phi: tuple              # columns (tuples of n components) in the opaque symbols
    theta: tuple
    names: tuple
    identifiers: tuple
    switched: tuple
    inv_JT: sp.Matrix       # J^-T in the opaque symbols: Psi = inv_JT Phi

    @property
    def n(self) -> int:
        return self.mechanism.n


def _opaque(M: sp.Matrix, base: str, state: set) -> tuple[sp.Matrix, dict]:
    """M with every entry that depends on the state replaced by a symbol base{i}{j}."""
    out, back = sp.zeros(*M.shape), {}
    for i in range(M.rows):
        for j in range(M.cols):
            e = M[i, j]
            if e.free_symbols & state:
                s = sp.Symbol(f"{base}{i + 1}{j + 1}", real=True)
                out[i, j], back[s] = s, e
            else:
                out[i, j] = e
    return out, back


def derive(mech: MultiMechanism) -> MultiDerivation:
    """Validate ``mech`` and derive the joint-space model, (3.7) and Psi."""
    mech.validate()
    progress.step(mech.name, "kinematics", first=True)
    n = mech.n
    q, qd = sp.Matrix(mech.q), sp.Matrix(mech.qdot)
    xq = mech.x_of_q
    J = xq.jacobian(q)
    Jdot = sp.zeros(n, n)
    for k in range(n):
        Jdot += J.diff(mech.q[k]) * mech.qdot[k]
    state = set(mech.q) | set(mech.qdot)
    Jo, back = _opaque(J, "J", state)
    Jdo, back_d = _opaque(Jdot, "Jdot", state)
    back.update(back_d)
    progress.step(mech.name, "passive model")
    to_joint = {**dict(zip(mech.x, xq, strict=True)), **dict(zip(mech.xdot, J * qd, strict=True))}
    to_opaque = {**dict(zip(mech.x, xq, strict=True)), **dict(zip(mech.xdot, Jo * qd, strict=True))}
    Hps, Cps, Gps = (getattr(mech, a).xreplace(to_joint) for a in ("Hp_star", "Cp_star", "Gp_star"))
    Hps_o, Cps_o, Gps_o = (getattr(mech, a).xreplace(to_opaque) for a in ("Hp_star", "Cp_star", "Gp_star"))
    det = Jo.det(method="berkowitz")
    if det.free_symbols & set(back):  # J varies with q: det(J) by its name, detJ
        inv_J = Jo.adjugate() / DET
        back[DET] = sp.expand(det)
    else:
        inv_J = Jo.adjugate() / det
    Fv = sp.Matrix(mech.F)
    gain = mech.H * inv_J * Hps_o.inv()
    parts = [gain * Fv, -gain * Cps_o - mech.H * inv_J * Jdo * qd, -gain * Gps_o, mech.C, mech.G]
    parts = [tuple(p) for p in parts]
    f = mech.fields
    origin = (f"{f['H']} and {f['Hp_star']}", f"{f['Cp_star']} (or {f['Hp_star']})", f["Gp_star"], f["C"], f["G"])
    unknown = set(mech.unknown) | set(mech.unknown_switches)
    known_sw = tuple(sw for sw in mech.switch_symbols if sw not in mech.unknown_switches)
    ranges = dict(zip(mech.q, mech.q_range or [(-1.2, 1.2)] * n, strict=True))
    states = tuple((s, *ranges[s]) for s in mech.q) + tuple((s, -2.0, 2.0) for s in mech.qdot) \
        + tuple((s, -5.0, 5.0) for s in mech.F)
    full_back = _resolved(back)
    space = Space(states=states, opaque=tuple(back), back=full_back, known=mech.known,
                  known_switches=known_sw, defaults=mech.defaults)
    progress.step(mech.name, "regressor")
    columns = group_columns(parts, origin, unknown, space, mech.source or mech.name)
    Phi = tuple(c for c, _ in columns)
    theta = tuple(t for _, t in columns)
    names = tuple(str(t) for t in theta)
    target_opaque = tuple(sp.Add(*(p[i] for p in parts)) for i in range(n))
    target = tuple(t.xreplace(full_back) for t in target_opaque)
    Phi_full = tuple(tuple(e.xreplace(full_back) for e in c) for c in Phi)
    progress.step(mech.name, "identity check")
    check_identity(mech, names, theta, Phi_full, target, Phi, target_opaque, full_back,
                   set(mech.q) | set(mech.qdot) | set(mech.F), ranges)
    return MultiDerivation(
        mechanism=mech, x=xq, J=J, Jdot=Jdot, Hp_star=Hps, Cp_star=Cps, Gp_star=Gps,
        J_opaque=Jo, Jdot_opaque=Jdo, back=back, Phi=Phi, theta=theta, names=names,
        identifiers=tuple(identifier(nm) for nm in names),
        switched=tuple(bool(t.free_symbols & set(mech.unknown_switches)) for t in theta), inv_JT=inv_J.T)


def _resolved(back: dict) -> dict:
    """``back`` with detJ written in q itself (its entry is in the opaque J symbols)."""
    out = dict(back)
    if DET in out:
        out[DET] = out[DET].xreplace({k: v for k, v in back.items() if k != DET})
    return out


# -- the generated module ------------------------------------------------------------------

def _vector_code(exprs, indent: int = 8) -> str:
    pad = " " * indent
    return "ca.vertcat(" + "".join(f"\n{pad}{casadi_code(e)}," for e in exprs) + f"\n{pad[:-4]})"


def _matrix_code(M: sp.Matrix, indent: int = 8) -> str:
    pad = " " * indent
    rows = "".join(f"\n{pad}ca.horzcat({', '.join(casadi_code(e) for e in M.row(i))}),"
                   for i in range(M.rows))
    return "ca.vertcat(" + rows + f"\n{pad[:-4]})"


def render_into(w, d: MultiDerivation) -> None:
    """Append the n-joint module's constants and functions to the writer ``w`` (after
    the header and the shared constants that ``codegen.render`` writes)."""
    mech, n = d.mechanism, d.n
    params = [str(p) for p in mech.parameters]
    known = [str(p) for p in mech.known]
    switches = [str(s) for s in mech.switch_symbols]
    q_names, qd_names = [str(s) for s in mech.q], [str(s) for s in mech.qdot]
    F_names = [str(s) for s in mech.F]
    sx = lambda nm, *size: f"ca.SX.sym({nm!r}{''.join(f', {k}' for k in size)})"  # noqa: E731

    def unpack(names, vector):
        _unpack(w, names, vector)

    def header(name, doc, inputs, unpacks):
        w(f"def {name}():")
        w(f'"""{doc}"""', 1)
        for iname, ctor in inputs:
            w(f"{iname} = {ctor}", 1)
        for names, vector in unpacks:
            unpack(names, vector)

    def jacobians(used, full=False):
        """Lines computing the opaque J, J' entries (and detJ) that ``used`` needs."""
        need = set(used)
        if sp.Symbol("detJ", real=True) in need:
            need |= d.back[DET].free_symbols
        for sym, e in d.back.items():
            if sym != DET and (sym in need or full):
                w(f"{sym} = {casadi_code(e)}", 1)
        if DET in need:
            w(f"detJ = {casadi_code(d.back[DET])}", 1)

    def footer(name, inputs, outputs):
        ins = ", ".join(i for i, _ in inputs)
        outs = ", ".join(outputs)
        w(f"return ca.Function({name!r}, [{ins}], [{outs}],", 1)
        w(f"[{', '.join(repr(i) for i, _ in inputs)}], [{', '.join(repr(o) for o in outputs)}])", 3)
        w()
        w()

    q_in = [("q", sx("q", n)), ("qdot", sx("qdot", n))]
    p_in, s_in = ("p", sx("p", len(params))), ("s", sx("s", len(switches)))
    base = [(q_names, "q"), (qd_names, "qdot")]
    qd = sp.Matrix(mech.qdot)
    Hp, Cp = d.Hp_star * d.J, d.Cp_star + d.Hp_star * d.Jdot * qd

    header("joint_space", "Kinematics and joint-space dynamics, the matrix form of (2.3)-(2.9).",
           q_in + [p_in, s_in], base + [(params, "p"), (switches, "s")])
    outs = [("x", _vector_code(d.x)), ("xdot", _vector_code(d.J * qd)), ("J", _matrix_code(d.J)),
            ("Jdot", _matrix_code(d.Jdot)), ("H", _matrix_code(mech.H)), ("C", _vector_code(mech.C)),
            ("G", _vector_code(mech.G)), ("Hp", _matrix_code(Hp)), ("Cp", _vector_code(Cp)),
            ("Gp", _vector_code(d.Gp_star))]
    for nm, code in outs:
        w(f"{nm} = {code}", 1)
    footer("joint_space", q_in + [p_in, s_in], [nm for nm, _ in outs])

    # the force loop: robot H q'' + C + G + J^T F = tau0 + tau_F F and passive mechanism
    # F = Hp_star (J q'' + J' q') + Cp_star + Gp_star give M q'' = r with
    M = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"Mq{i + 1}{j + 1}"))
    r = sp.Matrix([sp.Symbol(f"rq{i + 1}") for i in range(n)])
    header("plant",
           "Acceleration and force for the torque law tau = tau0 + tau_F F (tau_F n x n): the robot and\n"
           "    the passive mechanism give Mq qddot = rq with Mq = H + (J^T - tau_F) Hp_star J, solved by\n"
           "    Cramer's rule; den = det Mq (ill-posed where it vanishes), den_scale the product of its row\n"
           "    norms (|den| <= den_scale).",
           q_in + [p_in, s_in, ("tau0", sx("tau0", n)), ("tau_F", sx("tau_F", n, n))],
           base + [(params, "p"), (switches, "s")])
    for nm, code in (("J", _matrix_code(d.J)), ("Jdot", _matrix_code(d.Jdot)), ("H", _matrix_code(mech.H)),
                     ("C", _vector_code(mech.C)), ("G", _vector_code(mech.G)),
                     ("Hp_star", _matrix_code(d.Hp_star)), ("Cp_star", _vector_code(d.Cp_star)),
                     ("Gp_star", _vector_code(d.Gp_star))):
        w(f"{nm} = {code}", 1)
    w("passive = ca.mtimes(Hp_star, ca.mtimes(Jdot, qdot)) + Cp_star + Gp_star  # F at qddot = 0", 1)
    w("Mq = H + ca.mtimes(J.T - tau_F, ca.mtimes(Hp_star, J))", 1)
    w("rq = tau0 - C - G - ca.mtimes(J.T - tau_F, passive)", 1)
    unpack([str(s) for s in M], "ca.vec(Mq.T)")
    unpack([str(s) for s in r], "rq")
    den = M.det(method="berkowitz").expand()
    w(f"den = {casadi_code(den)}", 1)
    adj = M.adjugate()
    w(f"qddot = {_vector_code([sp.expand((adj * r)[i]) for i in range(n)])}/den", 1)
    w("F = ca.mtimes(Hp_star, ca.mtimes(J, qddot)) + passive", 1)
    scale = sp.Mul(*(sp.sqrt(sum(e**2 for e in M.row(i))) for i in range(n)))
    w(f"den_scale = {casadi_code(scale)}", 1)
    footer("plant", q_in + [p_in, s_in, ("tau0", None), ("tau_F", None)], ["qddot", "F", "den", "den_scale"])

    known_in = ("known", sx("known", len(known)))
    reg_in = q_in + [("F", sx("F", n)), known_in, s_in]
    for name, doc in (
        ("regressor", (f"The regressor Phi(q, qdot, F) of (3.7), {n} x len(THETA): one column per THETA "
                       "(s: known switches only).")),
        ("psi", "Psi = J^-T Phi (the error model's), one column per THETA."),
    ):
        header(name, doc, reg_in, base + [(F_names, "F"), (known, "known"), (switches, "s")])
        used = set().union(*(e.free_symbols for c in d.Phi for e in c)) if d.Phi else set()
        if name == "psi":
            used |= d.inv_JT.free_symbols
        jacobians(used)
        w("regressor = ca.horzcat(" if d.Phi else f"regressor = ca.SX({n}, 0)", 1)
        for c, nm in zip(d.Phi, d.names, strict=True):
            w(f"ca.vertcat({', '.join(casadi_code(e) for e in c)}),  # {_printable(nm)}", 2)
        if d.Phi:
            w(")", 1)
        if name == "psi":
            w(f"invJT = {_matrix_code(d.inv_JT)}", 1)
            w("psi = ca.mtimes(invJT, regressor)", 1)
        footer(name, reg_in, [name])

    header("theta", "The true parameter groups theta*(p, s), one entry per THETA.", [p_in, s_in],
           [(params, "p"), (switches, "s")])
    w(f"theta = {_vector_code(d.theta) if d.theta else 'ca.SX(0, 1)'}", 1)
    footer("theta", [p_in, s_in], ["theta"])

    guards = [s.guard.xreplace(dict(zip(mech.x, d.x, strict=True))) for s in mech.switches]
    rates = [sum(sp.diff(g, qi) * qdi for qi, qdi in zip(mech.q, mech.qdot, strict=True)) for g in guards]
    header("guards", "Contact guards (switch i is 1 where guard_i > 0) and their rates.", q_in + [p_in],
           base + [(params, "p")])
    w(f"guard = {_vector_code(guards) if guards else 'ca.SX(0, 1)'}", 1)
    w(f"guard_rate = {_vector_code(rates) if rates else 'ca.SX(0, 1)'}", 1)
    footer("guards", q_in + [p_in], ["guard", "guard_rate"])

    x_in = [("x", sx("x", n)), ("xdot", sx("xdot", n))]
    header("passive", PASSIVE_DOC, x_in + [p_in, s_in],
           [([str(v) for v in mech.x], "x"), ([str(v) for v in mech.xdot], "xdot"), (params, "p"), (switches, "s")])
    x_guards = [s.guard for s in mech.switches]
    x_rates = [sum(sp.diff(g, xi) * xdi for xi, xdi in zip(mech.x, mech.xdot, strict=True)) for g in x_guards]
    for nm, code in (("Hp_star", _matrix_code(mech.Hp_star)), ("Cp_star", _vector_code(mech.Cp_star)),
                     ("Gp_star", _vector_code(mech.Gp_star)),
                     ("guard", _vector_code(x_guards) if x_guards else "ca.SX(0, 1)"),
                     ("guard_rate", _vector_code(x_rates) if x_rates else "ca.SX(0, 1)")):
        w(f"{nm} = {code}", 1)
    footer("passive", x_in + [p_in, s_in], ["Hp_star", "Cp_star", "Gp_star", "guard", "guard_rate"])

    w("def plant_jacobian():")
    w('"""d(qdot, qddot)/d(q, qdot) of the plant for a given torque law (CasADi AD)."""', 1)
    w("f = plant()", 1)
    w("q, qdot, p, s, tau0, tau_F = (ca.SX.sym(n, f.size1_in(i), f.size2_in(i)) for i, n in enumerate(f.name_in()))", 1)
    w("qddot = f(q, qdot, p, s, tau0, tau_F)[0]", 1)
    w("jac = ca.jacobian(ca.vertcat(qdot, qddot), ca.vertcat(q, qdot))", 1)
    w("return ca.Function('plant_jacobian', [q, qdot, p, s, tau0, tau_F], [jac],", 1)
    w("['q', 'qdot', 'p', 's', 'tau0', 'tau_F'], ['jac'])", 3)
