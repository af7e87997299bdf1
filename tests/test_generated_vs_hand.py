"""Generated code against forms written by hand from section 4 of the paper.

The hand forms below are typed in from the paper's equations (with READING.md's
errata applied); the derive step never sees them. Agreement is checked symbolically
(SymPy) and numerically at seeded random points in and out of contact (hypothesis),
comparing three things: the generated CasADi functions, ``sympy.lambdify`` of the
derive step's expressions, and numpy versions of the hand forms.
"""

import numpy as np
import sympy as sp
from hypothesis import given, settings, strategies as st

from derive.mechanism import F, q, qdot


class S:
    """The paper's symbols, with the assumptions the mechanism file gives them."""
    r, g, d, m_r, m, b, k, L_m, L_r = sp.symbols("r g d m_r m b k L_m L_r", positive=True)
    delta = sp.Symbol("delta", nonnegative=True)


# Hand-written, from section 4: robot and passive mechanism in joint space.
x_h = S.r * sp.sin(q)
J_h = S.r * sp.cos(q)
dJdq_h = -S.r * sp.sin(q)
H_h, C_h, G_h = S.d, sp.Integer(0), -sp.Rational(1, 2) * S.m_r * S.g * S.r * sp.sin(q)
Hp_h = S.m * J_h                                             # (2.7)
Cp_h = S.b * S.delta * J_h * qdot + S.m * dJdq_h * qdot**2    # (2.8) as corrected
Gp_h = S.k * S.delta * (x_h + S.L_m - S.L_r)                  # (2.9)
# The regressor of paper note 2, docs/explanation/paper.md, keyed by name, with the signs (3.7) gives.
PHI_H = {
    "d/m": F / J_h,
    "b*d*delta/m": -qdot,
    "d*delta*k/m": -x_h / J_h,
    "d": -(dJdq_h / J_h) * qdot**2,
    "m_r": -sp.Rational(1, 2) * S.g * S.r * sp.sin(q),
    "d*delta*k*(L_m - L_r)/m": -1 / J_h,
}
THETA_H = {
    "d/m": S.d / S.m, "b*d*delta/m": S.d * S.b * S.delta / S.m, "d*delta*k/m": S.d * S.k * S.delta / S.m,
    "d": S.d, "m_r": S.m_r, "d*delta*k*(L_m - L_r)/m": S.d * S.k * S.delta * (S.L_m - S.L_r) / S.m,
}


def test_joint_space_equals_hand_form(derivation):
    """(2.6)-(2.9) obtained by substitution equal the hand forms, symbolically."""
    js = derivation.joint
    for got, want in [(js.x, x_h), (js.J, J_h), (js.H, H_h), (js.C, C_h), (js.G, G_h),
                      (js.Hp, Hp_h), (js.Cp, Cp_h), (js.Gp, Gp_h)]:
        assert sp.simplify(got - want) == 0, (got, want)


def test_regressor_has_the_six_groups_of_reading(derivation):
    """theta* consists of exactly READING.md's six parameter groups, and each column
    equals the hand-written one (by name, so ordering cannot hide a swap)."""
    reg = derivation.regressor
    assert sorted(reg.names) == sorted(PHI_H)
    for name, col, th in zip(reg.names, reg.Phi, reg.theta, strict=True):
        assert sp.simplify(col - PHI_H[name]) == 0, name
        assert sp.simplify(th - THETA_H[name]) == 0, name


def test_hand_regressor_satisfies_37():
    """The hand forms themselves satisfy (3.7): a check of the hand forms, so that the
    tests above compare against something correct."""
    lhs = sum(PHI_H[n] * THETA_H[n] for n in PHI_H)
    rhs = H_h / Hp_h * (F - Cp_h - Gp_h) + C_h + G_h
    assert sp.simplify(lhs - rhs) == 0


def hand_plant_force(qv, qdv, p, delta, tau):
    """Plant force by hand: eliminate q'' between (2.1) and (2.6) for a given tau."""
    r, g, d, m_r, m, b, k, L_m, L_r = (p[n] for n in ("r", "g", "d", "m_r", "m", "b", "k", "L_m", "L_r"))
    J, dJ = r * np.cos(qv), -r * np.sin(qv)
    G = -0.5 * m_r * g * r * np.sin(qv)
    Cp = b * delta * J * qdv + m * dJ * qdv**2
    Gp = k * delta * (r * np.sin(qv) + L_m - L_r)
    # d q'' + G + J F = tau0 + tau_F F  and  m J q'' + Cp + Gp = F
    tau0, tau_F = tau
    qdd = (tau0 - G - (J - tau_F) * (Cp + Gp)) / (d + (J - tau_F) * m * J)
    return qdd, m * J * qdd + Cp + Gp


finite = dict(allow_nan=False, allow_infinity=False)
points = st.fixed_dictionaries({
    "q": st.floats(-1.4, 1.4, **finite), "qdot": st.floats(-3, 3, **finite),
    "F": st.floats(-50, 50, **finite), "delta": st.sampled_from([0.0, 1.0]),
    "tau0": st.floats(-100, 100, **finite), "tau_F": st.floats(-0.5, 0.5, **finite),
    "scale": st.lists(st.floats(0.5, 2.0, **finite), min_size=9, max_size=9),
})


@settings(max_examples=200, deadline=None, derandomize=True)
@given(pt=points)
def test_generated_functions_agree_numerically(model, derivation, pt):
    """At random points (in and out of contact, random parameters), the generated
    regressor, psi, theta*, plant and joint-space functions agree with lambdify of the
    derivation and with the numpy hand forms, to 1e-10 relative."""
    from conftest import PAPER

    p = {n: PAPER[n] * s for n, s in zip(model.parameters, pt["scale"], strict=True)}
    pv = np.array([p[n] for n in model.parameters])
    known = np.array([p[n] for n in model.known])
    qv, qdv, Fv, dl = pt["q"], pt["qdot"], pt["F"], pt["delta"]
    subs = {q: qv, qdot: qdv, F: Fv, S.delta: dl, **{sp.Symbol(n, positive=True): v for n, v in p.items()}}
    syms = [q, qdot, F, S.delta, S.r, S.g, S.d, S.m_r, S.m, S.b, S.k, S.L_m, S.L_r]
    vals = [subs[s_] for s_ in syms]

    def close(a, b, tol=1e-10):
        a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
        assert np.all(np.abs(a - b) <= tol * (1 + np.abs(b))), (a, b)

    reg = derivation.regressor
    Phi = np.array(model.regressor(qv, qdv, Fv, known, [dl])).ravel()
    lam = sp.lambdify(syms, list(reg.Phi), "numpy")
    close(Phi, lam(*vals))
    hand = {n: float(PHI_H[n].subs(subs)) for n in PHI_H}
    close(Phi, [hand[n] for n in model.theta_names])
    theta = np.array(model.theta(pv, [dl])).ravel()
    close(theta, [float(THETA_H[n].subs(subs)) for n in model.theta_names])
    # (3.7) numerically: Phi . theta* = H Hp^-1 (F - Cp - Gp) + C + G
    rhs = float((H_h / Hp_h * (F - Cp_h - Gp_h) + C_h + G_h).subs(subs))
    close(Phi @ theta, rhs)
    Psi = np.array(model.psi(qv, qdv, Fv, known, [dl])).ravel()
    close(Psi, Phi / (p["r"] * np.cos(qv)))
    qdd, force, _, _ = (float(v) for v in model.plant(qv, qdv, pv, [dl], pt["tau0"], pt["tau_F"]))
    qdd_h, force_h = hand_plant_force(qv, qdv, p, dl, (pt["tau0"], pt["tau_F"]))
    close([qdd, force], [qdd_h, force_h], 1e-9)
    js = [float(v) for v in model.joint_space(qv, qdv, pv, [dl])]
    close(js[:3], [p["r"] * np.sin(qv), p["r"] * np.cos(qv) * qdv, p["r"] * np.cos(qv)])


def test_plant_satisfies_both_equations_of_motion(model):
    """The generated plant's (q'', F) satisfy the robot (2.1) and the mass equation at
    once, for a torque law that feeds back F (the algebraic loop is solved exactly)."""
    rng = np.random.default_rng(1)
    p = model.params()
    r, g, d, m_r, m, b, k, L_m, L_r = p
    for _ in range(50):
        qv, qdv, dl = rng.uniform(-1.3, 1.3), rng.uniform(-2, 2), float(rng.integers(0, 2))
        tau0, tau_F = rng.uniform(-50, 50), rng.uniform(-1, 1)
        qdd, Fv, _, _ = (float(v) for v in model.plant(qv, qdv, p, [dl], tau0, tau_F))
        tau = tau0 + tau_F * Fv
        assert abs(d * qdd - 0.5 * m_r * g * r * np.sin(qv) + r * np.cos(qv) * Fv - tau) < 1e-9 * (1 + abs(tau))
        x, xd = r * np.sin(qv), r * np.cos(qv) * qdv
        xdd = r * np.cos(qv) * qdd - r * np.sin(qv) * qdv**2
        assert abs(m * xdd + b * dl * xd + k * dl * (x + L_m - L_r) - Fv) < 1e-9 * (1 + abs(Fv))


def test_plant_jacobian_matches_finite_differences(model):
    """The generated plant Jacobian (CasADi AD) agrees with central differences."""
    jac = model.module.plant_jacobian()
    p = model.params()
    f = model.plant
    for qv, qdv in [(0.3, 0.2), (1.1, -0.7)]:
        J = np.array(jac(qv, qdv, p, [1.0], 2.0, 0.1))
        h = 1e-6
        num = np.zeros((2, 2))
        for j, (dq, dqd) in enumerate([(h, 0), (0, h)]):
            up = float(f(qv + dq, qdv + dqd, p, [1.0], 2.0, 0.1)[0])
            dn = float(f(qv - dq, qdv - dqd, p, [1.0], 2.0, 0.1)[0])
            num[:, j] = [dqd / h if j else 0.0, (up - dn) / (2 * h)]
        num[0] = [0.0, 1.0]
        assert np.allclose(J, num, rtol=1e-6, atol=1e-6)
