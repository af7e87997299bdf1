"""Robots with n joints: generated code against textbook forms typed in by hand, the
matrix identities of the derivation, and what the three laws do along trajectories.

The hand forms below are written from the mechanisms' descriptions (the comments of
their TOML files) and, for the two-link arm, from the standard textbook model of a
planar arm with centre-of-mass distances c1, c2 and inertias I1, I2 about the centres of
mass; the derive step never sees them.
"""

import math
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings, strategies as st

from apfc import Simulator, builtin_models, load
from apfc.controllers import NonAdaptive
from apfc.simulate import SimulationError

REPO = Path(__file__).resolve().parent.parent
FOLDER = REPO / "derive" / "mechanisms"


def planar_two_link(q, qd, p, delta):
    """(x, J, Jdot, H, C, G, Hp*, Cp*(x'), Gp*) of the two-link arm holding the mass."""
    q1, q2 = q
    v1, v2 = qd
    l1, l2, c1, c2, m1, m2, I1, I2, g = (p[k] for k in ("l1", "l2", "c1", "c2", "m1", "m2", "I1", "I2", "g"))
    s1, c1_, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
    x = np.array([l1 * c1_ + l2 * c12, l1 * s1 + l2 * s12])
    J = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1_ + l2 * c12, l2 * c12]])
    Jdot = np.array([[-l1 * c1_ * v1 - l2 * c12 * (v1 + v2), -l2 * c12 * (v1 + v2)],
                     [-l1 * s1 * v1 - l2 * s12 * (v1 + v2), -l2 * s12 * (v1 + v2)]])
    cq2, sq2 = np.cos(q2), np.sin(q2)
    H = np.array([[m1 * c1**2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * cq2) + I1 + I2, m2 * (c2**2 + l1 * c2 * cq2) + I2],
                  [m2 * (c2**2 + l1 * c2 * cq2) + I2, m2 * c2**2 + I2]])
    h = m2 * l1 * c2 * sq2
    C = np.array([-h * (2 * v1 * v2 + v2**2) + p["b1"] * v1, h * v1**2 + p["b2"] * v2])
    G = np.array([(m1 * c1 + m2 * l1) * g * c1_ + m2 * c2 * g * c12, m2 * c2 * g * c12])
    xd = J @ qd
    Hps = p["m"] * np.eye(2)
    Cps = np.array([p["b_w"] * delta * xd[0], p["b_s"] * xd[1]])
    Gps = np.array([p["k_w"] * delta * (x[0] - p["x_w"]), p["k_s"] * (x[1] - p["y_0"]) + p["m"] * g])
    return x, J, Jdot, H, C, G, Hps, Cps, Gps


def cartesian_hertz(q, qd, p, delta):
    """The Cartesian robot: H = diag(M1 + M2, M2), J = I, a Hertz pad under the block."""
    x, J, Jdot = np.array(q, float), np.eye(2), np.zeros((2, 2))
    H = np.diag([p["M1"] + p["M2"], p["M2"]])
    C = np.array([p["b1"] * qd[0], p["b2"] * qd[1]])
    G = np.array([0.0, p["M2"] * p["g"]])
    pen = max(p["h"] - x[1], 0.0)
    Cps = np.array([delta * p["b_t"] * qd[0], delta * p["b_h"] * pen**1.5 * qd[1]])
    Gps = np.array([p["k_c"] * (x[0] - p["c"]), p["m"] * p["g"] - delta * p["k_h"] * pen**1.5])
    return x, J, Jdot, H, C, G, p["m"] * np.eye(2), Cps, Gps


HAND = {f.__name__: f for f in (planar_two_link, cartesian_hertz)}


def joint_models():
    """The n-joint built-ins whose robot a file gives as expressions (a URDF robot's, numeric,
    is checked against Pinocchio and its equations in tests/test_urdf_robot.py)."""
    return [n for n in builtin_models() if load(n).n > 1 and not hasattr(load(n).module, "BODIES")]


def test_every_n_joint_builtin_has_hand_forms():
    """No n-joint built-in mechanism escapes the hand-written check below (or, from a URDF,
    tests/test_urdf_robot.py's)."""
    from test_urdf_robot import MODEL

    assert sorted(HAND) == joint_models()
    assert [n for n in builtin_models() if hasattr(load(n).module, "BODIES")] == [MODEL]


@pytest.fixture(scope="module")
def derived(tmp_path_factory):
    """The n-joint built-ins derived afresh from their mechanism files (about 6 s), so
    that the hand-form tests below check what derive/ produces today, not the checked-in
    modules (a derive bug would otherwise be caught by the freshness check alone)."""
    from derive.codegen import write
    from derive.mechfile import load as load_file

    out = tmp_path_factory.mktemp("derived")
    return {name: load(str(write([load_file(FOLDER / f"{name}.toml")], out / name)[0])) for name in HAND}


def _point(model, data):
    """Random joint state on the operating range, parameters within 20 % of the defaults."""
    (lo1, hi1), (lo2, hi2) = model.q_range
    q = np.array([data.draw(st.floats(lo1, hi1)), data.draw(st.floats(lo2, hi2))])
    qd = np.array([data.draw(st.floats(-2, 2)), data.draw(st.floats(-2, 2))])
    p = {k: v * data.draw(st.floats(0.8, 1.2)) for k, v in model.defaults.items()}
    delta = float(data.draw(st.integers(0, 1)))
    return model, q, qd, p, delta


@pytest.mark.parametrize("name", sorted(HAND))
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_joint_space_equals_hand_forms(derived, name, data):
    """x, J, J', H, C, G and the joint-space passive model H_p = H_p* J,
    C_p = C_p* + H_p* J' q', G_p = G_p* of the freshly derived module equal the hand forms
    at random states, parameters and switch values."""
    model, q, qd, p, delta = _point(derived[name], data)
    pv = np.array([p[n] for n in model.parameters])
    out = dict(zip(model.joint_space.name_out(), (np.array(v) for v in model.joint_space(q, qd, pv, [delta])),
                   strict=True))
    x, J, Jdot, H, C, G, Hps, Cps, Gps = HAND[name](q, qd, p, delta)
    want = {"x": x, "J": J, "Jdot": Jdot, "H": H, "C": C, "G": G, "Hp": Hps @ J,
            "Cp": Cps + Hps @ Jdot @ qd, "Gp": Gps, "xdot": J @ qd}
    for key, value in want.items():
        got = out[key].reshape(np.shape(value))
        assert np.allclose(got, value, rtol=1e-11, atol=1e-11), key


@pytest.mark.parametrize("name", sorted(HAND))
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_regressor_satisfies_37_against_hand_forms(derived, name, data):
    """Phi(q, q', F) theta* = H H_p^-1 [F - C_p - G_p] + C + G with every right-hand
    term by hand (the matrix (3.7)), Psi = J^-T Phi, and Phi uses only what the
    controller knows (unknown parameters set to NaN in its input change nothing)."""
    model, q, qd, p, delta = _point(derived[name], data)
    F = np.array([data.draw(st.floats(-20, 20)), data.draw(st.floats(-20, 20))])
    pv = np.array([p[n] for n in model.parameters])
    known = model.known_values(pv)
    Phi = np.array(model.regressor(q, qd, F, known, [delta]))
    Psi = np.array(model.psi(q, qd, F, known, [delta]))
    theta = np.array(model.theta(pv, [delta])).ravel()
    _, J, Jdot, H, C, G, Hps, Cps, Gps = HAND[name](q, qd, p, delta)
    Hp, Cp = Hps @ J, Cps + Hps @ Jdot @ qd
    target = H @ np.linalg.solve(Hp, F - Cp - Gps) + C + G
    scale = np.abs(H) @ np.abs(np.linalg.solve(Hp, np.abs(F) + np.abs(Cp) + np.abs(Gps))) + np.abs(C) + np.abs(G)
    assert Phi.shape == (2, len(model.theta_names))
    assert np.all(np.abs(Phi @ theta - target) <= 1e-10 * np.maximum(1.0, scale))
    assert np.allclose(Psi, np.linalg.solve(J.T, Phi), rtol=1e-9, atol=1e-9 * np.max(np.abs(Psi)))


@pytest.mark.parametrize("name", sorted(HAND))
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_plant_solves_robot_and_passive_mechanism_together(derived, name, data):
    """For any torque law tau = tau0 + tau_F F (tau_F a full 2 x 2 matrix), the generated
    plant's (q'', F) satisfy H q'' + C + G + J^T F = tau and H_p* (J q'' + J' q') + C_p* +
    G_p* = F by hand, and den is det(H + (J^T - tau_F) H_p* J)."""
    model, q, qd, p, delta = _point(derived[name], data)
    tau0 = np.array([data.draw(st.floats(-50, 50)), data.draw(st.floats(-50, 50))])
    tau_F = np.array([[data.draw(st.floats(-1, 1)) for _ in range(2)] for _ in range(2)])
    pv = np.array([p[n] for n in model.parameters])
    qdd, F, den, scale = (np.array(v) for v in model.plant(q, qd, pv, [delta], tau0, tau_F))
    qdd, F = qdd.ravel(), F.ravel()
    _, J, Jdot, H, C, G, Hps, Cps, Gps = HAND[name](q, qd, p, delta)
    M = H + (J.T - tau_F) @ Hps @ J
    assert abs(den.item() - np.linalg.det(M)) <= 1e-9 * scale.item()
    size = np.abs(H) @ np.abs(qdd) + np.abs(tau0) + np.abs(tau_F) @ np.abs(F) + np.abs(J.T) @ np.abs(F)
    assert np.all(np.abs(H @ qdd + C + G + J.T @ F - tau0 - tau_F @ F) <= 1e-9 * np.maximum(1.0, size))
    assert np.all(np.abs(Hps @ (J @ qdd + Jdot @ qd) + Cps + Gps - F) <= 1e-9 * np.maximum(1.0, np.abs(F)))


def test_lagrange_gives_the_textbook_two_link_model():
    """derive's H, C, G for the two-link arm, from the file's kinetic and potential
    energies and Rayleigh dissipation, equal the textbook forms symbolically (a sign
    error in Lagrange's equations, or a missing Coriolis term, fails here)."""
    from derive.mechfile import load as load_file

    mech = load_file(FOLDER / "planar_two_link.toml")
    S = {str(s): s for s in mech.parameters + mech.q + mech.qdot}
    q1, q2, v1, v2 = S["q1"], S["q2"], S["q1dot"], S["q2dot"]
    l1, c1, c2, m1, m2, I1, I2, g = (S[k] for k in ("l1", "c1", "c2", "m1", "m2", "I1", "I2", "g"))
    H = sp.Matrix([[m1 * c1**2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * sp.cos(q2)) + I1 + I2,
                    m2 * (c2**2 + l1 * c2 * sp.cos(q2)) + I2],
                   [m2 * (c2**2 + l1 * c2 * sp.cos(q2)) + I2, m2 * c2**2 + I2]])
    h = m2 * l1 * c2 * sp.sin(q2)
    C = sp.Matrix([-h * (2 * v1 * v2 + v2**2) + S["b1"] * v1, h * v1**2 + S["b2"] * v2])
    G = sp.Matrix([(m1 * c1 + m2 * l1) * g * sp.cos(q1) + m2 * c2 * g * sp.cos(q1 + q2),
                   m2 * c2 * g * sp.cos(q1 + q2)])
    for got, want in ((mech.H, H), (mech.C, C), (mech.G, G)):
        assert (got - want).applyfunc(sp.simplify) == sp.zeros(*want.shape)


PAPER_AS_ONE_OF_N = """
[mechanism]
name = "paper_vector"
[coordinates]
q = ["phi"]
x = ["y"]
[parameters]
known = ["r", "g"]
unknown = ["d", "m_r", "m", "b", "k", "L_m", "L_r"]
[robot]
H = [["d"]]
C = ["0"]
G = ["-m_r*g*r*sin(phi)/2"]
[kinematics]
x = ["r*sin(phi)"]
q_range = [[-1.5, 1.5]]
[passive]
H = [["m"]]
C = ["b*delta*ydot"]
G = ["k*delta*(y + L_m - L_r)"]
[[switch]]
name = "delta"
guard = "y > L_r - L_m"
[defaults]
r = 1.0
g = 9.81
d = 20.0
m_r = 20.0
m = 5.0
b = 10.0
k = 1000.0
L_m = 0.2
L_r = 1.1
[gamma]
"d/m" = 10.0
"b*d*delta/m" = 10.0
"d*delta*k/m" = 1000.0
"d" = 10.0
"m_r" = 10.0
"d*delta*k*(L_m - L_r)/m" = 1000.0
"""


def test_the_paper_written_for_n_joints_with_n_1_is_the_paper(tmp_path):
    """The paper's mechanism written in the n-joint form (one joint, lists and a 1 x 1
    matrix) derives the same six groups and runs the same adaptive simulation as the
    one-joint built-in: the vector path is the scalar one for n = 1 (same contacts, F and
    q to 1e-9 over 40 s)."""
    from derive.codegen import write
    from derive.mechfile import load as load_file

    src = tmp_path / "paper_vector.toml"
    src.write_text(PAPER_AS_ONE_OF_N)
    (path,) = write([load_file(src)], tmp_path)
    vector, scalar = load(str(path)), load("single_link")
    assert vector.multi and vector.n == 1
    assert sorted(vector.theta_names) == sorted(scalar.theta_names)
    a = Simulator(vector, "adaptive").run(40.0)
    b = Simulator(scalar, "adaptive").run(40.0)
    assert [(e.kind, round(e.t, 6)) for e in a.events] == [(e.kind, round(e.t, 6)) for e in b.events]
    assert np.allclose(a.F, b.F, atol=1e-9) and np.allclose(a.q, b.q, atol=1e-9)


@pytest.mark.parametrize("K_i", [4.0, (4.0, 9.0)], ids=["scalar", "diagonal"])
@pytest.mark.parametrize("name", sorted(HAND))
def test_nonadaptive_force_error_decays_exactly_per_component(name, K_i):
    """Under the non-adaptive law F~ + K_i int F~ = 0 exactly, per component: from
    int F~(0) = s0 the error is F~(t) = -K_i s0 exp(-K_i t), through contact and release,
    with a scalar gain or a diagonal one (each component at its own rate): a controller
    using J instead of J^T, or the wrong component's gain, fails here."""
    s0 = np.array([0.05, -0.08])
    r = Simulator(name, NonAdaptive(K_i=K_i)).run(3.0, int_F_err0=s0)
    K_i = np.array(K_i)
    assert r.events  # the run crosses a contact
    want = -K_i * s0[None, :] * np.exp(-np.outer(r.t, K_i))
    assert np.max(np.abs(r.F_err - want)) < 1e-7 * np.max(np.abs(want))


@pytest.fixture(scope="module")
def adaptive_runs():
    return {name: Simulator(name, "adaptive").run(40.0) for name in HAND}


@pytest.mark.parametrize("name", sorted(HAND))
def test_error_model_and_lyapunov_derivative_along_the_trajectory(name, adaptive_runs):
    """At every output row of the adaptive run, with the row's switches: the error model
    F~ + K_i s = -Psi theta~ (s = int F~, theta~ = theta_hat - theta*) and
    V' = dV/dX . X' = -K_i s's, V = s's/2 + theta~' Gamma^-1 theta~/2 (the proof of
    section 3 for n joints, on each interval of constant switches)."""
    from apfc.closed_loop import build

    r = adaptive_runs[name]
    sim = Simulator(name, "adaptive")
    lp = build(sim.model, sim.controller)
    out = lp.outputs(lp.t, lp.X, lp.P)
    V = out[lp.output_names.index("V")]
    Vdot = ca.Function("Vdot", [lp.t, lp.X, lp.P], [ca.jtimes(V, lp.X, lp.rhs)])
    model, K_i = sim.model, sim.controller.K_i
    p = model.params()
    known = model.known_values(p)
    gamma = sim.controller.gamma_vector(model)
    for i in range(0, len(r.t), 37):
        s, F = r.int_F_err[i], r.F[i]
        X = np.concatenate([r.q[i], r.qdot[i], s, r.theta_hat[i]])
        P = np.concatenate([p, r.switches[i], r.F_d[i]])
        Psi = np.array(model.psi(r.q[i], r.qdot[i], F, known, r.switches[i]))
        theta_err = r.theta_hat[i] - r.theta_star[i]
        lhs, rhs = r.F_err[i] + K_i * s, -Psi @ theta_err
        assert np.all(np.abs(lhs - rhs) <= 1e-8 * max(1.0, np.max(np.abs(Psi) @ np.abs(theta_err))))
        vd = float(Vdot(r.t[i], X, P))
        assert abs(vd + K_i * s @ s) <= 1e-7 * max(1e-12, K_i * s @ s, np.sum(np.abs(theta_err) / gamma))


def _inverse_kinematics(p, x1, x2):
    """Elbow-up (q2 > 0) joint angles of the two-link arm whose tip is at (x1, x2)."""
    c2 = (x1**2 + x2**2 - p["l1"]**2 - p["l2"]**2) / (2 * p["l1"] * p["l2"])
    q2 = math.acos(c2)
    return math.atan2(x2, x1) - math.atan2(p["l2"] * math.sin(q2), p["l1"] + p["l2"] * math.cos(q2)), q2


def test_two_link_adaptive_run_reaches_the_hand_solved_force_balance(adaptive_runs):
    """The two-link arm's default scenario ([start]: 10 N into the wall, 10 N up) under the
    adaptive law with the default-gain rule: |F_i - F_d,i| < 1e-9 N at 40 s (measured
    1e-14), one contact at t = 0.1709 s, settled at 0.33 s; the mass rests where the wall
    and spring balance F_d (x1 = x_w + F_d1/k_w, x2 = y_0 + (F_d2 - m g)/k_s) and the arm
    at the inverse kinematics of that point."""
    r, p = adaptive_runs["planar_two_link"], load("planar_two_link").defaults
    assert np.all(np.abs(r.F[-1] - r.F_d[-1]) < 1e-9)
    x1 = p["x_w"] + r.F_d[-1, 0] / p["k_w"]
    x2 = p["y_0"] + (r.F_d[-1, 1] - p["m"] * p["g"]) / p["k_s"]
    assert np.allclose(r.x[-1], [x1, x2], atol=1e-9)
    assert np.allclose(r.q[-1], _inverse_kinematics(p, x1, x2), atol=1e-8)
    assert [(e.kind, round(e.t, 4)) for e in r.events] == [("contact", 0.1709)]
    assert abs(r.settling_time() - 0.33) <= 0.015


def test_cartesian_adaptive_run_reaches_the_hand_solved_force_balance(adaptive_runs):
    """The Cartesian robot's default scenario (2 N sideways, 20 N down onto the pad): at
    40 s |F_i - F_d,i| < 1e-3 N (measured 7e-6 and 1.6e-4), settled at 0.47 s after one
    contact; the block rests where side spring and Hertz pad balance F_d
    (x1 = c + F_d1/k_c, x2 = h - ((m g - F_d2)/k_h)^(2/3))."""
    r, p = adaptive_runs["cartesian_hertz"], load("cartesian_hertz").defaults
    assert np.all(np.abs(r.F[-1] - r.F_d[-1]) < 1e-3)
    x1 = p["c"] + r.F_d[-1, 0] / p["k_c"]
    x2 = p["h"] - ((p["m"] * p["g"] - r.F_d[-1, 1]) / p["k_h"]) ** (2 / 3)
    assert np.allclose(r.x[-1], [x1, x2], atol=1e-5)
    assert r.summary()["contacts"] == 1
    assert abs(r.settling_time() - 0.47) <= 0.015


def test_an_outstretched_arm_stops_with_an_error_naming_the_jacobian():
    """Pulled outwards with no wall in reach, the arm stretches towards q2 = 0 where
    det J = 0: the run stops with one error naming the time, the state (q2 near 0) and the
    singular Jacobian, and keeps the rows computed. (A step limit of 5000 per output
    interval instead of 100000: the same error, found in a seventh of the time.)"""
    sim = Simulator("planar_two_link", "nonadaptive", F_d=[40.0, 0.0], max_num_steps=5000)
    with pytest.raises(SimulationError) as info:
        sim.run(10.0, params={"x_w": 5.0})
    message = str(info.value)
    assert "the Jacobian J (det J = 0" in message and " s " in message and "q2=" in message
    assert abs(info.value.state["q2"]) < 0.05
    assert info.value.result is not None and len(info.value.result.t) > 10


def test_csv_columns_are_named_per_component(adaptive_runs):
    """The CSV of an n-joint run names every component: the joint coordinates and rates
    by name, F, F_d, int F~ and tau numbered."""
    cols = list(adaptive_runs["planar_two_link"].columns())
    assert cols[:16] == ["t", "q1", "q2", "q1dot", "q2dot", "x1", "x2", "F1", "F2", "F_d1", "F_d2",
                         "int_F_err1", "int_F_err2", "delta", "tau1", "tau2"]


def test_simulate_command_runs_an_n_joint_model(tmp_path):
    """`apfc simulate` for an n-joint model: --q0 and --F-d take one value per component
    (',' and ';' separated; a negative first value is a value, not an option), the figures
    have one panel per component, and a wrong number of components (of q0, or of a
    diagonal K_i) is one line naming the flag."""
    cmd = [sys.executable, "-m", "apfc.cli", "simulate", "--model", "planar_two_link", "--controller",
           "adaptive", "--duration", "2", "--q0", "-0.1,1.4", "--F-d", "8;12", "--out", str(tmp_path / "r.csv"),
           "--plot"]
    ok = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert ok.returncode == 0, ok.stderr
    assert "final F - F_d = (" in ok.stdout
    header = (tmp_path / "r.csv").read_text().splitlines()[0].split(",")
    assert header[1:3] == ["q1", "q2"] and "F_d2" in header
    assert (tmp_path / "r.force.png").is_file()
    bad = subprocess.run(cmd[:-5] + ["--q0", "0.1,1.4,2", "--out", str(tmp_path / "b.csv")],
                         capture_output=True, text=True, cwd=REPO)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert "--q0" in bad.stderr and "Traceback" not in bad.stderr
    bad = subprocess.run(cmd[:-5] + ["--K-i", "800,400,3", "--out", str(tmp_path / "b.csv")],
                         capture_output=True, text=True, cwd=REPO)
    assert bad.returncode == 2 and bad.stderr.startswith("apfc simulate: error: --K-i: K_i has 3 entries")


# -- bad files: one line naming the field ------------------------------------------------

def _two_link_with(tmp_path, old, new):
    text = (FOLDER / "planar_two_link.toml").read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new))
    return path


BAD = [
    ('x = ["x1", "x2"]', 'x = ["x1", "x2", "x3"]', "coordinates.x: 3 passive coordinates for 2 joints"),
    ('x = ["l1*cos(q1) + l2*cos(q1 + q2)", "l1*sin(q1) + l2*sin(q1 + q2)"]', 'x = ["l1*cos(q1) + l2*cos(q1 + q2)"]',
     "kinematics.x: has 1 entry, expected 2"),
    ("q_range = [[-1.2, 1.2], [0.3, 2.8]]", "q_range = [[-1.2, 1.2], [-0.3, 2.8]]",
     "kinematics.x: J = dx/dq is singular inside q_range"),
    ('H = [["m", "0"], ["0", "m"]]', 'H = [["m", "0"], ["0", "m"], ["0", "0"]]', "passive.H: expected 2 rows of 2"),
    ('H = [["m", "0"], ["0", "m"]]', 'H = [["m", "m/10"], ["0", "m"]]', "passive.H: inertia must be symmetric"),
    ('H = [["m", "0"], ["0", "m"]]', 'H = [["m", "2*m"], ["2*m", "m"]]',
     "passive.H: inertia must be positive definite"),
    ('H = [["m", "0"], ["0", "m"]]', 'H = [["m + b_s*x1**2", "0"], ["0", "m"]]', "not linear in any function"),
    ('q = ["q1", "q2"]', 'q = ["q1", "q"]', "coordinates.q: 'q' is a name apfc uses itself"),
    ('q = ["q1", "q2"]', 'q = ["q1", "t"]', "coordinates.q: 't' is a name apfc uses itself"),
    ('x = ["x1", "x2"]', 'x = ["x1", "tau1"]', "coordinates.x: 'tau1' is a name apfc uses itself"),
    ('q = ["q1", "q2"]', 'q = ["q1", "q1"]', "coordinates.q: q1 declared twice"),
    ('name = "delta"', 'name = "int_F_err1"', "one of the results' own columns"),
    ('q_range = [[-1.2, 1.2], [0.3, 2.8]]', 'q_range = [[-1.2, 1.2], [0.3, 2.8]]\njoint = 3',
     "kinematics.joint: expected"),
    ("q_range = [[-1.2, 1.2], [0.3, 2.8]]", "q_range = [[-1.2, 1.2], [-0.5, 2.8]]",
     "kinematics.x: J = dx/dq is singular inside q_range near (q1 = -1.2, q2 = -0.02"),
]


@pytest.mark.parametrize("old,new,message", BAD, ids=[m.split(":")[0] for *_, m in BAD])
def test_bad_n_joint_file_is_one_line_naming_the_field(tmp_path, old, new, message):
    """Each malformed n-joint file (a non-square J, a wrong vector length, a singular J on
    the range (at a grid point, or between two where det J changes sign), a matrix of the
    wrong size, an asymmetric or indefinite inertia, a passive inertia not linear in the
    unknowns, a coordinate or switch named like generated code or a result column (which
    would overwrite that CSV column), a name twice, a joint kind that is not a name)
    fails `apfc derive` with exit 2 and one line that names file and field."""
    path = _two_link_with(tmp_path, old, new)
    out = subprocess.run([sys.executable, "-m", "apfc.cli", "derive", str(path), "--out", str(tmp_path)],
                         capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 2, out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and message in lines[0], lines


def test_three_joint_example_derives_and_converges(tmp_path):
    """examples/three_link_arm.toml (three joints; the body's position and orientation)
    derives with (3.7) proved (58 groups; about 15 s here) and the adaptive law with the
    default-gain rule brings all three force components to F_d: |F_i - F_d,i| < 1e-4 at
    40 s (measured 8e-8, 8e-7, 2.7e-6), settled."""
    from derive.codegen import write
    from derive.mechfile import load as load_file

    (path,) = write([load_file(REPO / "examples" / "three_link_arm.toml")], tmp_path)
    model = load(str(path))
    assert model.n == 3 and len(model.theta_names) == 58
    r = Simulator(model, "adaptive").run(40.0)
    assert np.all(np.abs(r.F[-1] - r.F_d[-1]) < 1e-4) and r.settling_time() is not None
