"""The robot benchmark: a URDF robot's H, C q' + G, G and tool Jacobian at one state, apfc's
(the functions its generated modules build, compiled to C) against Pinocchio's C++ on the same
states (``apfc bench --robot``; needs the robots extra for Pinocchio and the robots' URDFs).

apfc's side is one compiled CasADi function mapped over the states, so one call from Python
evaluates them all and its overhead (tens of microseconds) is spread over 10 000 states.
Pinocchio's side is four Python calls per state (crba, nonLinearEffects,
computeGeneralizedGravity, computeFrameJacobian); the same loop with four calls that do next
to nothing (``pin.isNormalized`` on the state: the calls' and the arguments' conversion cost)
is timed beside it and subtracted, and printed, so the ratio is of the two libraries' own work.
apfc's Jacobian is that of its x(q) (the tool's position and rotation vector), Pinocchio's the
frame Jacobian (linear and angular velocity): the same size, apfc's a little more work.
"""

from __future__ import annotations

import importlib.metadata
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

# (example-robot-data's file, its tip, the joints locked) or apfc's own arm
ROBOTS = {"arm": (None, "tool", {"finger_left": 0.012}),
          "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0", {}),
          "panda": ("panda_description/urdf/panda.urdf", "panda_hand_tcp", {"panda_finger_joint1": 0.02})}


def _urdf(relative: str | None) -> str:
    if relative is None:
        return str(Path(__file__).resolve().parents[2] / "derive" / "mechanisms" / "three_link_arm.urdf")
    try:
        files = importlib.metadata.files("example-robot-data") or []
    except importlib.metadata.PackageNotFoundError:
        raise ValueError("--robot needs the robots extra: pip install 'apfc[robots]'") from None
    found = [f for f in files if str(f).endswith("robots/" + relative)]
    if len(found) != 1:
        raise ValueError(f"example-robot-data has no single {relative}")
    return str(found[0].locate())


def _pinocchio():
    try:
        import pinocchio as pin
    except ImportError:
        raise ValueError("--robot needs Pinocchio: pip install 'apfc[robots]'") from None
    return pin


def pinocchio_model(path: str, locked: dict):
    """Pinocchio's model of the URDF with the locked joints (and their mimics) held."""
    from derive import urdf, urdf_chain  # the URDF reader (no SymPy)

    pin = _pinocchio()
    full = pin.buildModelFromUrdf(path)
    robot = urdf.read(path)
    q_ref, ids = pin.neutral(full), []
    for jid in range(1, full.njoints):
        value = urdf_chain._locked_value(robot, full.names[jid], locked)
        if value is not None:  # Pinocchio reads a mimic joint as a joint of its own
            q_ref[full.idx_qs[jid]] = value
            ids.append(jid)
    return pin.buildReducedModel(full, ids, q_ref) if ids else full


def _compiled(f, folder: Path):
    """``f`` generated as C, compiled with -O2, loaded back (None without a compiler)."""
    import casadi as ca

    from apfc import jit

    cc = jit.compiler()
    if cc is None:
        return None
    src = folder / f"{f.name()}.c"
    f.generate(src.name, {"with_header": False})
    Path(src.name).replace(src)
    lib = folder / f"{f.name()}.so"
    subprocess.run([cc, "-O2", "-shared", "-fPIC", str(src), "-o", str(lib), "-lm"], check=True, capture_output=True)
    return ca.external(f.name(), str(lib))


def robot_benchmark(names=("arm", "ur5", "panda"), states: int = 10_000, repeats: int = 21) -> list[dict]:
    """Per robot: ns per state of apfc's compiled functions and of Pinocchio's (median of
    ``repeats`` passes over ``states`` random states within the joint limits), with the
    largest difference between the two on those states (relative)."""
    import os

    import casadi as ca

    from apfc import rigid_body
    from derive import urdf, urdf_chain  # the URDF reader (no SymPy)

    pin = _pinocchio()
    rows = []
    for name in names:
        relative, tip, locked = ROBOTS[name]
        path = _urdf(relative)
        chain = urdf_chain.chain(urdf.read(path), tip, locked=locked)
        model = pinocchio_model(path, locked)
        data, frame = model.createData(), model.getFrameId(tip)
        n = chain.n
        bodies = tuple(rigid_body.Body(b.type, b.origin, b.axis, b.mass, b.h, b.inertia) for b in chain.bodies)
        q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
        lower = np.array([b.lower for b in chain.bodies])
        upper = np.array([b.upper for b in chain.bodies])
        pin.framesForwardKinematics(model, data, (lower + upper) / 2)
        x = rigid_body.tool_pose(bodies, chain.tool, q, data.oMf[frame].rotation.copy())
        f = ca.Function(f"robot_{name}", [q, qd], [rigid_body.crba(bodies, q), rigid_body.rnea(bodies, q, qd, None),
                                                   rigid_body.rnea(bodies, q, None, None), ca.jacobian(x, q)])
        rng = np.random.default_rng(7)
        Q = lower + (upper - lower) * rng.random((states, n))
        QD = rng.uniform(-3.0, 3.0, (states, n))
        here = os.getcwd()
        with tempfile.TemporaryDirectory() as tmp:
            os.chdir(tmp)  # CasADi writes the C file into the current folder
            try:
                lib = _compiled(f.map(states), Path(tmp))
            finally:
                os.chdir(here)
            fm = lib if lib is not None else f.map(states)
            mine = [np.asarray(o) for o in fm(Q.T, QD.T)]
            ours, theirs, overhead = [], [], []
            for _ in range(repeats):  # interleaved
                t0 = time.perf_counter()
                fm(Q.T, QD.T)
                ours.append((time.perf_counter() - t0) / states * 1e9)
                t0 = time.perf_counter()
                for k in range(states):
                    pin.crba(model, data, Q[k])
                    pin.nonLinearEffects(model, data, Q[k], QD[k])
                    pin.computeGeneralizedGravity(model, data, Q[k])
                    pin.computeFrameJacobian(model, data, Q[k], frame, pin.LOCAL_WORLD_ALIGNED)
                theirs.append((time.perf_counter() - t0) / states * 1e9)
                t0 = time.perf_counter()
                for k in range(states):  # the same loop, four calls that do next to nothing
                    pin.isNormalized(model, Q[k])
                    pin.isNormalized(model, Q[k])
                    pin.isNormalized(model, Q[k])
                    pin.isNormalized(model, Q[k])
                overhead.append((time.perf_counter() - t0) / states * 1e9)
        worst = 0.0
        for k in range(0, states, 100):
            H = pin.crba(model, data, Q[k])
            nle = pin.nonLinearEffects(model, data, Q[k], QD[k])
            worst = max(worst, float(np.abs(mine[0][:, k * n:(k + 1) * n] - H).max() / np.abs(H).max()),
                        float(np.abs(mine[1][:, k] - nle).max() / np.abs(nle).max()))
        call = statistics.median(overhead)
        rows.append({"robot": name, "n": n, "states": states, "repeats": repeats, "compiled": lib is not None,
                     "apfc_ns": statistics.median(ours), "pinocchio_ns": statistics.median(theirs), "call_ns": call,
                     "pinocchio_own_ns": statistics.median(theirs) - call, "worst": worst})
    return rows


def print_robot_benchmark(rows: list[dict]) -> None:
    """The table ``apfc bench --robot`` prints."""
    print(f"H, C q' + G, G and the tool Jacobian at one state (median ns per state, {rows[0]['repeats']} passes "
          f"over {rows[0]['states']} random states):")
    print(f"  {'robot':<7}{'joints':>7}{'apfc (C)':>11}{'Pinocchio':>11}{'- 4 calls':>11}{'apfc / Pinocchio':>18}"
          f"{'H, nle agree to':>17}")
    for r in rows:
        kind = "" if r["compiled"] else " (no C compiler: CasADi's virtual machine)"
        print(f"  {r['robot']:<7}{r['n']:>7}{r['apfc_ns']:>11.0f}{r['pinocchio_ns']:>11.0f}"
              f"{r['pinocchio_own_ns']:>11.0f}{r['apfc_ns'] / r['pinocchio_own_ns']:>17.2f}x{r['worst']:>17.1e}{kind}")
    call = statistics.median(r["call_ns"] for r in rows)
    print(f"Pinocchio's column is four Python calls per state; '- 4 calls' subtracts the same loop with four "
          f"calls that do next to nothing (pin.isNormalized on the state: {call:.0f} ns a state, the calls' and "
          "the arguments' cost); apfc's is one call over all the states.")
