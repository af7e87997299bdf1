"""A URDF robot holding a passive mechanism: the generated model and the paper's laws on it (issue 34).

derive/mechanisms/arm_press.toml names apfc's three-joint arm (three_link_arm.urdf, its
parameters known) and a part of unknown mass in a compliant fixture pressed against a
ceiling. Its generated module (generated/arm_press.py) builds the robot numerically
(``apfc.rigid_body``, checked against Pinocchio in tests/test_robots_pinocchio.py) and the
environment symbolically; these tests hold the module to the equations it stands for,
numerically at random states, and the laws to the paper's claims.
"""

from pathlib import Path

import numpy as np
import pytest

from apfc import Simulator, load
from apfc.controllers import NonAdaptive
from derive.mechfile import MechanismFileError, load as load_file

ROOT = Path(__file__).resolve().parents[1]
MODEL = "arm_press"
RNG = np.random.default_rng(34)


def states(m, count=50, around=None):
    """Random states within the joint limits (or within 0.5 of ``around``: a pose's
    rotation vector jumps at a half turn, and J there is no derivative of x)."""
    lo, hi = np.array(m.q_range).T
    for _ in range(count):
        q = lo + (hi - lo) * RNG.random(m.n) if around is None else np.asarray(around) + RNG.uniform(-0.5, 0.5, m.n)
        yield q, RNG.uniform(-1.5, 1.5, m.n)


def numbers(*values):
    return [np.array(v, dtype=float) for v in values]


def test_the_plant_solves_the_robot_and_the_passive_mechanism():
    """Catches: a wrong solve of the force loop (a transpose, tau_F's sign), a J' that is not
    dJ/dt, an x(q) whose J is not dx/dq. At random states, torque laws and both switch values:
    H q'' + C + G + J^T F = tau0 + tau_F F, and H_p* (J q'' + J' q') + C_p* + G_p* = F, with J
    and J' against central differences of x(q) and J(q)."""
    plant_holds(load(MODEL))


def plant_holds(m, around=None):
    """The check of the test above on the model ``m``."""
    p = m.params()
    js, pl, pas = m.module.joint_space(), m.plant, m.passive
    for q, qd in states(m, around=around):
        for s in ([0.0], [1.0]):
            tau0, tau_F = RNG.normal(0, 5, m.n), RNG.normal(0, 0.3, (m.n, m.n))
            x, xd, J, Jd, H, C, G, *_ = numbers(*js(q, qd, p, s))
            qdd, F, _, _ = numbers(*pl(q, qd, p, s, tau0, tau_F))
            qdd, F = qdd.ravel(), F.ravel()
            robot = H @ qdd + C.ravel() + G.ravel() + J.T @ F - (tau0 + tau_F @ F)
            Hs, Cs, Gs = numbers(*pas(x, xd, p, s)[:3])
            passive = Hs @ (J @ qdd + Jd @ qd) + Cs.ravel() + Gs.ravel() - F
            assert np.abs(robot).max() < 1e-9 * max(1.0, np.abs(tau0).max()), robot
            assert np.abs(passive).max() < 1e-9 * max(1.0, np.abs(F).max()), passive
            h = 1e-6
            def x_of(q_, qd=qd, s=s):
                return numbers(js(q_, qd, p, s)[0])[0].ravel()

            def J_of(q_, qd=qd, s=s):
                return numbers(js(q_, qd, p, s)[2])[0]

            J_fd = np.column_stack([(x_of(q + h * e) - x_of(q - h * e)) / (2 * h) for e in np.eye(m.n)])
            Jd_fd = (J_of(q + h * qd) - J_of(q - h * qd)) / (2 * h)
            assert np.abs(J - J_fd).max() < 1e-7 and np.abs(Jd - Jd_fd).max() < 1e-6


def test_the_regressor_and_the_known_torque_rebuild_37():
    """Catches: a group lost or doubled, the known part (the part's weight g, J' q', C, G)
    dropped or counted twice, H J^-1 for J^-1 H: Phi theta* + w equals the right-hand side of
    (3.7), H J^-1 H_p*^-1 [F - C_p* - G_p* - H_p* J' q'] + C + G, and Psi = J^-T Phi, at random
    states and forces, both switch values."""
    regressor_holds(load(MODEL))


def regressor_holds(m, around=None):
    """The check of the test above on the model ``m``."""
    p = m.params()
    known = m.known_values(p)
    js, pas = m.module.joint_space(), m.passive
    for q, qd in states(m, around=around):
        F = RNG.normal(0, 10, m.n)
        for s in ([0.0], [1.0]):
            x, xd, J, Jd, H, C, G, *_ = numbers(*js(q, qd, p, s))
            Hs, Cs, Gs = numbers(*pas(x, xd, p, s)[:3])
            rhs = H @ np.linalg.solve(J, np.linalg.solve(Hs, F - Cs.ravel() - Gs.ravel() - Hs @ Jd @ qd)) \
                + C.ravel() + G.ravel()
            Phi = np.array(m.Phi(q, qd, F, known, s))
            theta = np.array(m.theta(p, s)).ravel()
            w = np.array(m.known_torque(q, qd, F, known, s)).ravel()
            assert np.abs(Phi @ theta + w - rhs).max() < 1e-9 * np.abs(rhs).max()
            Psi = np.array(m.Psi(q, qd, F, known, s))
            assert np.abs(J.T @ Psi - Phi).max() < 1e-9 * np.abs(Phi).max()


def test_the_nonadaptive_law_gives_the_exponential_force_error():
    """Catches: a known term not fed forward (gravity, the robot's Coriolis torque): the
    non-adaptive law (3.1) with exact parameters makes F~ + K_i int F~ = 0, so each component
    of F~ is F~(0) e^(-K_i t) = -K_i z(0) e^(-K_i t) through the contact, to 1e-9 of F~(0)."""
    K_i, z0 = 40.0, np.array([0.01, -0.02, 0.03])
    r = Simulator(MODEL, NonAdaptive(K_i=K_i)).run(0.5, int_F_err0=list(z0))
    assert r.status == "ok" and len(r.events) >= 1  # the part reaches the ceiling
    err = r.F_d - r.F
    want = -K_i * z0 * np.exp(-K_i * r.t)[:, None]  # F~(0) = -K_i z(0)
    assert np.abs(err - want).max() < 1e-9 * np.abs(want[0]).max()


def test_the_adaptive_law_converges_in_every_component():
    """Catches: a wrong Psi (the adaptation then drifts), a sign of the known torque, a
    regressor column in the wrong order: the adaptive law (3.5)+(3.8), from theta_hat = 0 with
    the default gains, presses the part against the ceiling with |F - F_d| < 1e-6 N in each
    component at 80 s (measured: 1.2e-7 N; 1.0e-6 N at 40 s, the error falling about 5 % a
    second)."""
    r = Simulator(MODEL, "adaptive").run(80.0)
    assert r.status == "ok" and any(e.kind == "contact" for e in r.events), r.events
    assert np.abs(r.F[-1] - r.F_d[-1]).max() < 1e-6


HEAD = """[mechanism]
name = "bad"
[coordinates]
q = ["q1", "q2", "q3"]
x = ["x1", "x2", "x3"]
[parameters]
known = []
unknown = ["m"]
[robot]
urdf = "URDF"
tip = "tool"
lock = { finger_left = 0.01 }
[kinematics]
x = "position"
[passive]
kinetic = "m/2*(x1dot**2 + x2dot**2 + x3dot**2)"
[defaults]
m = 1.0
"""
BAD = {  # name: (edit, what the one line says)
    "energies beside the URDF": (('tip = "tool"', 'tip = "tool"\nkinetic = "q1dot**2"'),
                                 "robot: kinetic: a robot from a URDF takes its dynamics from the file"),
    "too few joint coordinates": (('q = ["q1", "q2", "q3"]', 'q = ["q1", "q2"]'),
                                  "coordinates.q: 2 joint coordinates for the 3 movable joints"),
    "an x(q) of no kind": (('x = "position"', 'x = "orientation"'), "kinematics.x: a URDF robot's x(q) is"),
    "a pose for three joints": (('x = "position"', 'x = "pose"'), "coordinates.x: x(q) = the tool's pose has 6"),
    "a missing URDF": (('urdf = "URDF"', 'urdf = "none.urdf"'), "robot.urdf: "),
    "a tip of no link": (('tip = "tool"', 'tip = "gripper"'), "the tip link 'gripper' is not a link"),
    "a finger not locked": (("lock = { finger_left = 0.01 }", ""), "joint 'finger_left' (line 74, prismatic) hangs"),
    "a q_range for a URDF": (('x = "position"', 'x = "position"\nq_range = [[0, 1], [0, 1], [0, 1]]'),
                             "kinematics.q_range: not read for a URDF robot"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_a_bad_urdf_mechanism_file_is_one_line(name, tmp_path):
    """Catches: a URDF file's error reaching the user as a traceback, a field of the TOML form
    silently ignored beside a URDF, a chain whose joints do not match the coordinates."""
    (old, new), says = BAD[name]
    path = tmp_path / "bad.toml"
    path.write_text(HEAD.replace(old, new).replace('"URDF"', f'"{ROOT / "derive/mechanisms/three_link_arm.urdf"}"'))
    with pytest.raises(MechanismFileError) as err:
        load_file(path)
    assert "\n" not in str(err.value) and says in str(err.value), str(err.value)


def test_the_tip_fields_belong_to_a_urdf_robot(tmp_path):
    """Catches: [robot] tip (or lock, base, tool_xyz) silently ignored in a file whose robot
    is given by energies."""
    text = ROOT / "derive/mechanisms/planar_two_link.toml"
    path = tmp_path / "two.toml"
    path.write_text(text.read_text().replace("[robot]\n", '[robot]\ntip = "tool"\n', 1))
    with pytest.raises(MechanismFileError, match=r"robot\.tip: only for a robot from a URDF"):
        load_file(path)


def test_the_urdf_is_found_beside_its_mechanism_file_wherever_apfc_runs(tmp_path, monkeypatch):
    """Catches: a URDF path resolved against the file's label in messages (a built-in's is
    derive/mechanisms/arm_press.toml) or the working folder instead of the file's own folder:
    the installed wheel's `apfc derive --check`, run elsewhere, could not read the arm's URDF."""
    monkeypatch.chdir(tmp_path)
    mech = load_file(ROOT / "derive/mechanisms/arm_press.toml", source="derive/mechanisms/arm_press.toml")
    assert mech.chain.joints == ("shoulder_yaw", "shoulder_pitch", "slide") and mech.urdf == "three_link_arm.urdf"
