"""A URDF robot's kinematics and dynamics agree with Pinocchio's to round-off (issue 34).

The reference is Pinocchio (``pin``) on the UR5's and the Panda's URDFs of
example-robot-data, both in the ``test`` extra (and in ``robots``). On 1000 random states
within the joint limits (rates within +-3 rad/s), apfc's chain (``derive.urdf``,
``derive.urdf_chain``) and its CasADi expressions (``apfc.rigid_body``) give H (crba),
C q' + G (nonLinearEffects), G (computeGeneralizedGravity), the tool's position and
rotation (the frame's placement) and x(q)'s Jacobian (position rows: the frame Jacobian's
linear rows in LOCAL_WORLD_ALIGNED; orientation rows, the rotation vector's: Jlog3 times
the body angular velocity's Jacobian) to 1e-10 relative (max|ours - pin| / max|pin| per
state and quantity). The rotation vector and its Jacobian are compared where the tool is
within 3 rad of the reference orientation: at a half turn the rotation vector jumps (both
codes agree that it does, not on which of the two it is) and its derivative has 1/sin.
"""

import importlib.metadata
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from apfc import rigid_body
from derive import urdf, urdf_chain

try:
    import pinocchio as pin
except ImportError:  # the cross-check is part of the suite: never a silent skip
    pin = None

N_STATES = 1000
RTOL = 1e-10
HALF_TURN_MARGIN = 3.0  # rad: the rotation vector is compared within this angle of the reference

ARM = Path(__file__).resolve().parents[1] / "derive" / "mechanisms" / "three_link_arm.urdf"
CASES = {  # name: (file in example-robot-data, tip frame, locked joints)
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0", {}),
    "ur5_three_joints": ("ur_description/urdf/ur5_robot.urdf", "tool0",
                         {"wrist_1_joint": 0.3, "wrist_2_joint": -0.7, "wrist_3_joint": 1.1}),
    "panda": ("panda_description/urdf/panda.urdf", "panda_hand_tcp", {"panda_finger_joint1": 0.02}),
    # apfc's own: rotated inertial frames, a skew axis, a prismatic joint, a fixed camera, a mimic finger
    "three_link_arm": (str(ARM), "tool", {"finger_left": 0.012}),
}


def robot_file(relative: str) -> str:
    """The path of one of example-robot-data's files (the package ships data, no module)."""
    if pin is None:
        pytest.fail("Pinocchio is not installed: pip install -e '.[test]' (or '.[robots]')")
    if Path(relative).is_absolute():
        return relative
    try:
        files = importlib.metadata.files("example-robot-data") or []
    except importlib.metadata.PackageNotFoundError:
        pytest.fail("example-robot-data is not installed: pip install -e '.[test]' (or '.[robots]')")
    found = [f for f in files if str(f).endswith("robots/" + relative)]
    assert len(found) == 1, f"{relative} in example-robot-data: {found}"
    return str(found[0].locate())


def pinocchio_model(path: str, locked: dict):
    """Pinocchio's model of the file with the locked joints (and their mimics) held."""
    from apfc.bench.robot import pinocchio_model as built

    return built(path, locked)


def ours(chain, reference):
    q, qd = ca.SX.sym("q", chain.n), ca.SX.sym("qd", chain.n)
    R, p = rigid_body.pose(chain.bodies, chain.tool, q)
    x = rigid_body.tool_pose(chain.bodies, chain.tool, q, reference)
    outs = [rigid_body.crba(chain.bodies, q), rigid_body.rnea(chain.bodies, q, qd, None),
            rigid_body.rnea(chain.bodies, q, None, None), p, R, x[3:], ca.jacobian(x, q)]
    return ca.Function("robot", [q, qd], outs)


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_chain_agrees_with_pinocchio(case):
    """Catches: a wrong URDF convention (rpy order, the inertial origin's rotation, an axis
    in the wrong frame), a fixed or locked subtree not folded (the Panda's hand and
    fingers), a sign or frame slip in the recursions, a Jacobian in the wrong frame."""
    relative, tip, locked = CASES[case]
    path = robot_file(relative)
    chain = urdf_chain.chain(urdf.read(path), tip, locked=locked)
    model = pinocchio_model(path, locked)
    data = model.createData()
    assert [model.names[j] for j in range(1, model.njoints)] == list(chain.joints)
    frame = model.getFrameId(tip)
    lower = np.array([b.lower for b in chain.bodies])
    upper = np.array([b.upper for b in chain.bodies])
    pin.framesForwardKinematics(model, data, (lower + upper) / 2)
    reference = data.oMf[frame].rotation.copy()
    f = ours(chain, reference)
    rng = np.random.default_rng(34)
    Q = lower + (upper - lower) * rng.random((N_STATES, chain.n))
    QD = rng.uniform(-3.0, 3.0, (N_STATES, chain.n))
    got = [np.asarray(o) for o in f.map(N_STATES)(Q.T, QD.T)]
    worst = dict.fromkeys(("H", "Cqd+G", "G", "p", "R", "phi", "J"), 0.0)
    compared = 0
    for k in range(N_STATES):
        q, qd = Q[k], QD[k]
        pin.framesForwardKinematics(model, data, q)
        p, R = data.oMf[frame].translation.copy(), data.oMf[frame].rotation.copy()
        J_local = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL).copy()
        J_world = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED).copy()
        rel = reference.T @ R
        ref = {"H": pin.crba(model, data, q).copy(), "Cqd+G": pin.nonLinearEffects(model, data, q, qd).copy(),
               "G": pin.computeGeneralizedGravity(model, data, q).copy(), "p": p, "R": R, "phi": pin.log3(rel),
               "J": np.vstack([J_world[:3], pin.Jlog3(rel) @ J_local[3:]])}
        n = chain.n
        mine = {"H": got[0][:, k * n:(k + 1) * n], "Cqd+G": got[1][:, k], "G": got[2][:, k], "p": got[3][:, k],
                "R": got[4][:, 3 * k:3 * k + 3], "phi": got[5][:, k], "J": got[6][:, k * n:(k + 1) * n]}
        near_half_turn = np.linalg.norm(ref["phi"]) > HALF_TURN_MARGIN
        compared += not near_half_turn
        for name, want in ref.items():
            rows = slice(0, 3) if near_half_turn and name == "J" else slice(None)  # J: the position rows only
            if not (near_half_turn and name == "phi"):
                error = np.abs(mine[name][rows] - want[rows]).max() / np.abs(want[rows]).max()
                worst[name] = max(worst[name], float(error))
    assert compared > N_STATES // 2, f"only {compared} states away from a half turn"
    print(case, {k: f"{v:.1e}" for k, v in worst.items()}, f"({compared} states for phi)")
    assert max(worst.values()) < RTOL, {k: f"{v:.1e}" for k, v in worst.items()}


def test_bench_robot_times_both_on_states_where_they_agree(capsys):
    """Catches: the benchmark timing functions that are not the robot's (its table says how
    far apfc's H and C q' + G are from Pinocchio's on the timed states: round-off), or a row
    without its ratio."""
    from apfc.cli import main as cli

    assert cli(["bench", "--robot", "arm", "--runs", "1"]) == 0
    out = capsys.readouterr().out
    row = re.search(r"^  arm\s+3\s+(\d+)\s+(\d+)\s+(-?\d+)\s+([0-9.]+)x\s+(\S+)$", out, re.MULTILINE)
    assert row, out
    assert float(row.group(5)) < 1e-12 and float(row.group(1)) > 0
    assert "pin.isNormalized" in out


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_robots_regressor_and_base_parameters_agree_with_pinocchio(case):
    """Catches: a regressor column in another order or frame than Pinocchio's (its inertia
    about the joint origin, xx xy yy xz yz zz), a base set that is not one (a kept column
    dependent, a dropped one not a combination of the kept), base values that do not rebuild
    the torque: apfc's Y(q, q', q'') against computeJointTorqueRegressor on 1000 random states,
    both reduced to the base set, to 1e-10 relative; Y_base pi_base against Pinocchio's rnea."""
    from apfc.base_params import base, parameters, regressor

    relative, tip, locked = CASES[case]
    path = robot_file(relative)
    chain = urdf_chain.chain(urdf.read(path), tip, locked=locked)
    model = pinocchio_model(path, locked)
    data = model.createData()
    lower = np.array([b.lower for b in chain.bodies])
    upper = np.array([b.upper for b in chain.bodies])
    found = base(chain.bodies, lower, upper)
    want_pi = np.concatenate([model.inertias[j].toDynamicParameters() for j in range(1, model.njoints)])
    assert np.abs(parameters(chain.bodies) - want_pi).max() < 1e-12 * np.abs(want_pi).max()
    rng = np.random.default_rng(35)
    Q = lower + (upper - lower) * rng.random((N_STATES, chain.n))
    QD, QDD = rng.uniform(-3.0, 3.0, (2, N_STATES, chain.n))
    Y = np.array(regressor(chain.bodies).map(N_STATES)(Q.T, QD.T, QDD.T))
    n, kept, dep = chain.n, list(found.kept), list(found.dependent)
    worst = {"Y": 0.0, "base": 0.0, "B": 0.0}
    for k in range(N_STATES):
        mine = Y[:, 10 * n * k:10 * n * (k + 1)]
        theirs = pin.computeJointTorqueRegressor(model, data, Q[k], QD[k], QDD[k]).copy()
        tau = pin.rnea(model, data, Q[k], QD[k], QDD[k]).copy()
        scale = np.abs(theirs).max()
        worst["Y"] = max(worst["Y"], float(np.abs(mine[:, kept] - theirs[:, kept]).max() / scale))
        worst["B"] = max(worst["B"], float(np.abs(theirs[:, kept] @ found.B - theirs[:, dep]).max() / scale))
        worst["base"] = max(worst["base"], float(np.abs(theirs[:, kept] @ found.values - tau).max()
                                                 / max(np.abs(tau).max(), 1.0)))
    print(case, f"{len(found.names)} base parameters of {10 * n}", {k: f"{v:.1e}" for k, v in worst.items()})
    assert max(worst.values()) < RTOL, worst
    assert np.linalg.matrix_rank(Y[:, :10 * n * 50].reshape(n, 50, 10 * n).transpose(1, 0, 2).reshape(-1, 10 * n)
                                 [:, kept]) == len(kept)  # the kept columns independent
