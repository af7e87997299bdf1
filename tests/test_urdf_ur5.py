"""Six joints: a UR5 (example-robot-data's URDF, the robots extra) holding a part in a
six-axis compliant fixture, x(q) the tool's pose (position and rotation vector), derived and
run (issue 34).

The file is the tutorial's (docs/tutorials/urdf.md, "Six joints"; the UR5's URDF is a
package's file, not apfc's), derived into a temporary folder and loaded as a user's model.
Its plant and regressor are held to the same equations as the three-joint arm's
(tests/test_urdf_robot.py) near the holding pose, the non-adaptive law to the paper's
exponential force error, and the adaptive law, from theta_hat = 0 with the default gains, to
convergence in all six components.

The fixture is damped (b^2 >= Lambda k in each direction, Lambda the arm's operational-space
inertia at the pose: up to 9.8 kg, 0.31 kg m^2): from theta_hat = 0 the adaptive law starts as
integral force control of the part and the arm's apparent inertia on the fixture, which the
1-D Routh condition (b + K_i m)(k + K_i b) > (Lambda + m) K_i k keeps stable at every K_i
when b^2 >= Lambda k (tried: a 1 kg part on dampers of 10 and 50 N s/m, far from it, drives
the elbow straight within 0.4 s).
"""

import ctypes
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_control_step import CC, c_matches_python
from test_robots_pinocchio import robot_file
from test_urdf_robot import plant_holds, regressor_holds

from apfc import Simulator, load
from apfc.controllers import Adaptive, NonAdaptive, Sampled
from apfc.simulate import with_default_gains
from apfc.step import control_step, generate
from derive.codegen import write
from derive.mechfile import load as load_file

Q0 = [0.0, -1.2, 1.5, -1.9, -1.5708, 0.0]  # the tool down, 0.29 m above the base
TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "urdf.md"


def tutorial_text() -> str:
    """The UR5 mechanism file of docs/tutorials/urdf.md ("Six joints"), as the page has it
    (its URDF, ur5_robot.urdf, beside it)."""
    page = TUTORIAL.read_text()
    block = re.search(r"## Six joints.*?```toml\n(.*?)```", page, re.DOTALL)
    assert block, "docs/tutorials/urdf.md has no TOML block under 'Six joints'"
    assert 'urdf = "ur5_robot.urdf"' in block.group(1)
    return block.group(1)


def tutorial_file() -> str:
    """The tutorial's file, its URDF named by the path example-robot-data installed it at."""
    path = robot_file("ur_description/urdf/ur5_robot.urdf")
    return tutorial_text().replace('urdf = "ur5_robot.urdf"', f'urdf = "{path}"')


def derive_ur5(folder: Path):
    """The tutorial's file derived into ``folder`` and loaded as a user's model."""
    path = folder / "ur5_press.toml"
    path.write_text(tutorial_file())
    mech = load_file(path)
    assert mech.n == 6 and mech.chain.joints[0] == "shoulder_pan_joint"
    (module,) = write([mech], folder)
    return load(module)


@pytest.fixture(scope="module")
def ur5(tmp_path_factory):
    return derive_ur5(tmp_path_factory.mktemp("ur5"))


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


def test_six_joints_default_gains_bound_the_groups_the_run_does_not_excite(ur5):
    """Catches: the gain rule's unbounded gain for a group the nominal run leaves unexcited
    (F_d's torques are zero, so the rotation's columns of Psi are round-off: the rule gave
    1/I_p 1.7e12 and the force loop turned singular within 25 ms): each such group gets
    K_i theta*^2 / (T_a F_d,rms^2), every excited group the rule's own value."""
    from apfc import gains
    from apfc.simulate import default_gains

    g = default_gains(ur5, K_i=800.0, duration=5.0)
    theta = dict(zip(ur5.theta_names, np.array(ur5.theta(ur5.params(None), [1.0])).ravel(), strict=True))
    for name in ("1/I_p", "b_r/I_p", "k_r/I_p"):
        assert g[name] == pytest.approx(800.0 * theta[name] ** 2 / (gains.T_A * 30.0**2), rel=1e-9)
    assert max(g.values()) < 1e4


def test_six_joints_adaptive_law_converges_in_every_component(ur5):
    """Catches: the six-joint adaptive law diverging or stalling (a rotation group's gain
    unbounded, a wrong known torque, an estimate's sign): from theta_hat = 0 with the default
    gains (the rule, K_i = 800), the table's contact located, |F - F_d| below 1e-6 N in each of
    the six components after 80 s (2.2e-7 N measured; 1.5e-6 N at 40 s)."""
    r = Simulator(ur5, Adaptive(K_i=800.0)).run(80.0)
    assert r.status == "ok" and [e.kind for e in r.events] == ["contact"]
    err = np.abs(r.F - r.F_d)
    assert err[-1].max() < 1e-6, err[-1]
    assert err[np.searchsorted(r.t, 40.0)].max() > 1e-6  # still converging at 40 s: the test sees the tail


def apparent_inertia(model) -> tuple[float, float]:
    """The largest eigenvalue of the arm's operational-space inertia Lambda = (J H^-1 J^T)^-1
    at Q0, in translation (kg) and in rotation (kg m^2)."""
    js = model.joint_space(np.array(Q0), np.zeros(6), model.params(None), [0.0])
    H, J = np.array(js.H), np.array(js.J)
    L = np.linalg.inv(J @ np.linalg.solve(H, J.T))
    L = (L + L.T) / 2
    return float(np.linalg.eigvalsh(L[:3, :3])[-1]), float(np.linalg.eigvalsh(L[3:, 3:])[-1])


def test_the_tutorials_fixture_meets_its_own_damping_condition(ur5):
    """Catches: the tutorial's defaults edited out of the condition it states (b^2 >= Lambda k
    in each direction, out of contact and on the table), or Lambda misquoted."""
    lt, lr = apparent_inertia(ur5)
    d = ur5.defaults
    assert d["b_t"] ** 2 >= lt * d["k_t"] and (d["b_t"] + d["b_w"]) ** 2 >= lt * (d["k_t"] + d["k_w"])
    assert d["b_r"] ** 2 >= lr * d["k_r"]


@pytest.fixture(scope="module")
def law(ur5):
    """The adaptive law with the default gains (K_i = 800), resolved once."""
    return with_default_gains(ur5, Adaptive(K_i=800.0))


def test_six_joints_adaptive_law_sampled_at_1_khz_converges(ur5, law):
    """Catches: a six-joint law broken by sampling (the zero-order hold, the discrete
    update): at 1 kHz the run touches the table once and its error falls thirtyfold from
    2 s to 10 s (2.6e-3 N to 8.3e-5 N measured, the continuous run's 8.3e-5 N)."""
    r = Simulator(ur5, Sampled(law, 1000.0)).run(10.0)
    assert r.status == "ok" and [e.kind for e in r.events] == ["contact"]
    err = np.abs(r.F - r.F_d).max(axis=1)
    assert err[-1] < 1e-4 and err[-1] < err[np.searchsorted(r.t, 2.0)] / 20


@pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
def test_six_joints_c_step_compiles_warning_free_and_matches_python(ur5, law, tmp_path):
    """Catches: a six-joint C step that warns (-Wall -Werror), allocates, or differs from
    the Python step (the 6x6 solves, the known torque): 40 points near the holding pose to
    1e-12 relative."""
    f = control_step(ur5, law)
    paths = generate(ur5, law, tmp_path)
    assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", paths[0].read_text())
    lib = tmp_path / "step.so"
    subprocess.run([CC, "-O2", "-Wall", "-Werror", "-shared", "-fPIC", str(paths[0]), "-o", str(lib), "-lm"],
                   check=True, capture_output=True)
    rng = np.random.default_rng(3)
    points = [[np.array(Q0) + rng.uniform(-0.2, 0.2, 6), rng.uniform(-1, 1, 6), rng.uniform(-40, 40, 6),
               rng.uniform(-40, 40, 6), rng.uniform(-0.5, 0.5, f.numel_in(4)), 1e-3, [float(rng.integers(0, 2))]]
              for _ in range(40)]
    c_matches_python(ctypes.CDLL(str(lib)), f, points)
