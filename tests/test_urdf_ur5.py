"""Six joints: a UR5 (example-robot-data's URDF, the robots extra) holding a part in a
six-axis compliant fixture, x(q) the tool's pose (position and rotation vector), derived and
run (issue 34).

The file is written here (the UR5's URDF is a package's file, not apfc's), derived into a
temporary folder and loaded as a user's model. Its plant and regressor are held to the same
equations as the three-joint arm's (tests/test_urdf_robot.py), near the holding pose, and the
non-adaptive law to the paper's exponential force error. (The adaptive law on it is open
work: with the gain rule's gains its force loop turns singular within 10 ms; docs/open-work.md.)
"""

import numpy as np
import pytest
from test_robots_pinocchio import robot_file
from test_urdf_robot import plant_holds, regressor_holds

from apfc import Simulator, load
from apfc.controllers import NonAdaptive
from derive.codegen import write
from derive.mechfile import load as load_file

Q0 = [0.0, -1.2, 1.5, -1.9, -1.5708, 0.0]  # the tool down, 0.29 m above the base
POTENTIAL = ("k_t/2*((x1 - a1)**2 + (x2 - a2)**2 + (x3 - a3)**2) + k_r/2*(x4**2 + x5**2 + x6**2) + m*g*x3"
             " + delta*k_w/2*(x3 - z_t)**2")
FILE = """[mechanism]
name = "ur5_press"
[coordinates]
q = ["q1", "q2", "q3", "q4", "q5", "q6"]
x = ["x1", "x2", "x3", "x4", "x5", "x6"]
[parameters]
known = ["g"]
unknown = ["m", "I_p", "k_t", "k_r", "b_t", "b_r", "a1", "a2", "a3", "k_w", "b_w", "z_t"]
[robot]
urdf = "URDF"
tip = "tool0"
[kinematics]
x = "pose"
reference_rpy = [-3.1123889803698033, 0.0, -1.570796434050731]  # the tool's orientation at Q0
[passive]
kinetic = "m/2*(x1dot**2 + x2dot**2 + x3dot**2) + I_p/2*(x4dot**2 + x5dot**2 + x6dot**2)"
potential = "POTENTIAL"
dissipation = "b_t/2*(x1dot**2 + x2dot**2 + x3dot**2) + b_r/2*(x4dot**2 + x5dot**2 + x6dot**2) + delta*b_w/2*x3dot**2"
[[switch]]
name = "delta"
guard = "x3 < z_t"
[defaults]
g = 9.81
m = 1.0
I_p = 0.01
k_t = 500.0
k_r = 20.0
b_t = 10.0
b_r = 0.5
a1 = 0.62
a2 = 0.11
a3 = 0.30
k_w = 20000.0
b_w = 50.0
z_t = 0.27
[start]
q0 = [0.0, -1.2, 1.5, -1.9, -1.5708, 0.0]
F_d = [0.0, 0.0, -30.0, 0.0, 0.0, 0.0]
"""


@pytest.fixture(scope="module")
def ur5(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ur5")
    path = folder / "ur5_press.toml"
    path.write_text(FILE.replace("URDF", robot_file("ur_description/urdf/ur5_robot.urdf")).replace("POTENTIAL",
                                                                                                    POTENTIAL))
    mech = load_file(path)
    assert mech.n == 6 and mech.chain.joints[0] == "shoulder_pan_joint"
    (module,) = write([mech], folder)
    return load(module)


def test_six_joints_derive_with_the_environments_groups_alone(ur5):
    """Catches: the robot's numbers leaking into theta*, a pose's orientation groups lost:
    eleven groups, each of the environment's parameters (mass, inertia, springs, dampers, the
    anchor, the table)."""
    assert len(ur5.theta_names) == 11 and "k_r/I_p" in ur5.theta_names and "1/m" in ur5.theta_names


def test_six_joints_hold_the_plant_and_37(ur5):
    """Catches: a 6x6 force loop or H J^-1 solved wrongly, the rotation vector's J' wrong:
    the three-joint arm's checks near the holding pose."""
    plant_holds(ur5, around=Q0)
    regressor_holds(ur5, around=Q0)


def test_six_joints_non_adaptive_law_gives_the_exponential_error(ur5):
    """Catches: a known torque or a 6-D Jacobian wrong in the running law: the non-adaptive
    law's F~ = -K_i z(0) e^(-K_i t) in all six components, through the table's contact."""
    K_i, z0 = 40.0, np.array([0.01, -0.02, 0.03, 0.001, -0.002, 0.003])
    r = Simulator(ur5, NonAdaptive(K_i=K_i)).run(0.5, int_F_err0=list(z0))
    assert r.status == "ok" and any(e.kind == "contact" for e in r.events)
    want = -K_i * z0 * np.exp(-K_i * r.t)[:, None]
    assert np.abs((r.F_d - r.F) - want).max() < 1e-9 * np.abs(want[0]).max()
