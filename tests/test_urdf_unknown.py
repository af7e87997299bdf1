"""A URDF robot whose own inertial parameters are unknown (``[robot] parameters = "unknown"``,
issue 34): theta* holds the robot's base parameters and their products with the
environment's groups (``apfc.robot_unknown``). The file is the built-in arm_press with that
one line added; its known-robot twin (generated/arm_press.py) is the reference: both must
ask the same torque of the robot at every state, and the paper's laws must run on it.
"""

from pathlib import Path

import numpy as np
import pytest

from apfc import Simulator, load
from derive.codegen import write
from derive.mechfile import MechanismFileError, load as load_file

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "derive" / "mechanisms" / "arm_press.toml"


EXAMPLE = ROOT / "examples" / "arm_press_unknown.toml"


def unknown_text(text: str) -> str:
    """A URDF mechanism file with its robot's parameters declared unknown (and renamed)."""
    text = text.replace('name = "arm_press"', 'name = "arm_press_unknown"')
    return text.replace("[robot]\n", '[robot]\nparameters = "unknown"\n', 1)


@pytest.fixture(scope="module")
def unknown(tmp_path_factory):
    (module,) = write([load_file(EXAMPLE)], tmp_path_factory.mktemp("unknown"))
    return load(module)


def test_the_example_is_arm_press_with_its_robot_unknown():
    """Catches the example drifting from the built-in it is compared with (the tests below
    would compare two different mechanisms): its tables are arm_press's but for its name,
    description, the URDF's path and the one declaration."""
    import tomllib

    a, b = (tomllib.loads(p.read_text()) for p in (ARM, EXAMPLE))
    assert b["robot"].pop("parameters") == "unknown"
    for doc in (a, b):
        doc["mechanism"].pop("name"), doc["mechanism"].pop("description")
        assert Path(doc["robot"].pop("urdf")).name == "three_link_arm.urdf"
    assert a == b


def test_the_unknown_robot_asks_the_known_robots_torque(unknown):
    """Catches: gravity in the inertia's regressor Y_H, J^-1 applied to the wrong side, a
    product's column paired with another group's value, a reduction whose kept entries do not
    absorb the dependent ones: at 300 random states (q in the joint limits, q', F, both switch
    values), Phi theta* of the unknown robot equals Phi theta* + w of the known one to 1e-10 of
    its size (measured: 8e-13), with no known torque left over."""
    assert torque_gap(unknown) < 1e-10
    assert unknown.known_torque([0.1] * 3, [0] * 3, [0] * 3, [9.81], [0]) is None


def torque_gap(unknown) -> float:
    """The worst relative gap between the unknown robot's Phi theta* and the known one's
    Phi theta* + w over 300 random states."""
    known = load("arm_press")
    rng = np.random.default_rng(34)
    lo, hi = np.array(known.q_range).T
    p_u, p_k, g = unknown.params(), known.params(), [known.defaults["g"]]
    worst = 0.0
    for _ in range(300):
        q, qd, F, s = lo + (hi - lo) * rng.random(3), rng.uniform(-2, 2, 3), rng.uniform(-5, 5, 3), [
            float(rng.integers(0, 2))]
        a = np.array(unknown.regressor(q, qd, F, g, s)) @ np.array(unknown.theta(p_u, s)).ravel()
        b = (np.array(known.regressor(q, qd, F, g, s)) @ np.array(known.theta(p_k, s)).ravel()
             + np.array(known.known_torque(q, qd, F, g, s)).ravel())
        worst = max(worst, float(np.abs(a - b).max() / np.abs(b).max()))
    return worst


def test_its_robot_entries_are_the_base_parameters_and_every_group_is_held(unknown):
    """Catches: the robot's own entries not the base set apfc.base_params finds (12 of the
    arm's 30), or an environment group lost from theta*: 89 entries, 12 of them the robot's
    base parameters by name, the other 77 products naming each of the 8 groups."""
    from apfc.base_params import base

    reduced = unknown.module.UNKNOWN_ROBOT
    lo, hi = np.array(unknown.q_range).T
    assert reduced.names[:reduced.robot_only] == base(load("arm_press").module.BODIES, lo, hi).names
    assert reduced.robot_only == 12 and len(unknown.theta_names) == 89
    groups = {name.split(")*")[0][1:] for name in unknown.theta_names[12:]}
    assert groups == set(unknown.module.ENVIRONMENT) and len(groups) == 8


def test_the_paper_laws_run_with_the_robot_unknown(unknown):
    """Catches: theta* or Psi wrong where it matters, in closed loop: the non-adaptive law
    (exact theta*) holds F = F_d to 1e-9 N; the adaptive law from theta_hat = 0, with the rule's
    gains for all 89 entries, ends 40 s within 1e-6 N of F_d in every component (measured:
    2.0e-7 N), through the ceiling's contacts and releases."""
    exact = Simulator(unknown, "nonadaptive", jit=False).run(10.0)
    assert np.abs(exact.F_err).max(axis=1)[-1] < 1e-9
    r = Simulator(unknown, "adaptive", jit=False).run(40.0)
    assert np.abs(r.F_err[-1]).max() < 1e-6
    assert [e.kind for e in r.events][:2] == ["contact", "release"]


def test_a_model_this_large_is_not_compiled_unasked(unknown):
    """Catches a Simulator's second run compiling functions this large (its result function:
    114543 operations, over AUTO_JIT_SIZE; gcc took 44 s, past the 30 s a compiler call has,
    and a study paid that per worker for nothing): run twice, it stays uncompiled, while the
    known arm's (58742) is within the limit."""
    from apfc.cvodes import AUTO_JIT_SIZE

    def size(sim):
        return sim.hybrid.mode.size(sim.assembler.function)

    sim = Simulator(unknown, "nonadaptive")
    assert size(sim) == 114543 > AUTO_JIT_SIZE >= size(Simulator("arm_press", "nonadaptive"))
    sim.run(0.05)
    sim.run(0.05)
    assert sim.hybrid.mode._jit is None


def test_a_reduction_found_on_unrepresentative_states_is_refused(unknown, monkeypatch):
    """Catches the reduction's check removed: found on one repeated state, every column but
    a few looks dependent; the relation fails on fresh states, and the reduction is refused in
    one line rather than used."""
    from apfc import robot_unknown

    draws = robot_unknown._draws
    calls = []

    def degenerate(rng, *args):
        out = draws(rng, *args)
        calls.append(1)
        return out if len(calls) > 1 else tuple(np.repeat(a[:1], len(a), axis=0) for a in out)

    monkeypatch.setattr(robot_unknown, "_draws", degenerate)
    m = unknown.module
    with pytest.raises(ValueError, match="combinations of the kept ones only at the states they were found on"):
        robot_unknown.reduce(m.BODIES, m.Q_RANGE, m.environment(), m.ENVIRONMENT, m.ENVIRONMENT_IDS,
                             m.ENVIRONMENT_SWITCHED, (9.81,), 1)


@pytest.mark.parametrize("edit, needle", [
    (lambda t: t.replace('parameters = "unknown"', 'parameters = "guessed"'),
     'robot.parameters: "known" (the URDF\'s numbers, the default) or "unknown"'),
])
def test_a_bad_parameters_key_is_one_line(tmp_path, edit, needle):
    """Catches a misspelt declaration read as the default (the robot silently known)."""
    (tmp_path / "three_link_arm.urdf").write_bytes((ARM.parent / "three_link_arm.urdf").read_bytes())
    path = tmp_path / "bad.toml"
    path.write_text(edit(unknown_text(ARM.read_text())))
    with pytest.raises(MechanismFileError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        load_file(path)


@pytest.mark.parametrize("builtin", ["planar_two_link", "single_link"])
def test_parameters_is_only_for_a_urdf_robot(tmp_path, builtin):
    """Catches the key accepted (and ignored) on a robot of energies, of n joints or of one
    (a one-joint file derived the same module with it as without)."""
    text = (ROOT / "derive" / "mechanisms" / f"{builtin}.toml").read_text()
    assert "[robot]\n" in text
    path = tmp_path / "two.toml"
    path.write_text(text.replace("[robot]\n", '[robot]\nparameters = "unknown"\n', 1))
    with pytest.raises(MechanismFileError, match=r"robot\.parameters: only for a robot from a URDF"):
        load_file(path)


def test_gains_of_an_unknown_robot_go_in_a_scenario_not_the_mechanism_file(tmp_path, capsys, unknown):
    """Catches a [gamma] table checked against the environment's groups (derive's own
    suggestion refused, a group of the environment taken and then unknown at run time): with
    the robot unknown the file's [gamma] is refused in one line, and any spelling of an
    entry (m_3/m for (1/m)*m_3) is its group while a group of the environment alone is no
    entry of theta*: one line naming the groups, not an expression error."""
    text = EXAMPLE.read_text().replace('urdf = "../derive/', f'urdf = "{ROOT}/derive/')
    path = tmp_path / "g.toml"
    path.write_text(text + '\n[gamma]\n"1/m" = 2.0\n')
    with pytest.raises(MechanismFileError, match=r"gamma: with robot\.parameters = .unknown. theta\*'s groups"):
        load_file(path)
    assert unknown.group("m_3/m") == "(1/m)*m_3" and unknown.group("(k_f/m) * Ixx_3") == "(k_f/m)*Ixx_3"
    with pytest.raises(KeyError, match="'k_f/m' is not a parameter group of arm_press_unknown"):
        unknown.group("k_f/m")


def test_a_group_whose_true_value_is_zero_gets_no_default_gain():
    """Catches the rule dividing by a zero |theta*| (an unbounded gain: the UR5 with its
    robot unknown has 225 entries of true value 0, its links' first moments along their
    axes) or refusing the scenario: the paper's link with the spring's rest length at the
    wall (L_r = L_m), its group d*delta*k*(L_m - L_r)/m zero, gets the gain 0, every other
    group a positive finite one."""
    from apfc import load
    from apfc.simulate import default_gains

    L_m = load("single_link").defaults["L_m"]
    gains = default_gains("single_link", duration=5.0, params={"L_r": L_m})
    assert gains.pop("d*delta*k*(L_m - L_r)/m") == 0.0
    assert all(0 < v < float("inf") for v in gains.values()), gains


@pytest.mark.slow
def test_the_ur5_with_its_robot_unknown_runs_the_adaptive_law(tmp_path, capsys):
    """How far it scales (docs/tutorials/urdf.md): the tutorial's UR5 with its parameters
    unknown has 407 entries, 36 of them its base parameters; 225 are zero at the URDF's
    numbers and get no default gain; the adaptive law from theta_hat = 0 ends 10 s within
    1e-5 N of F_d in every component (measured: 2.8e-6 N). Prints the Simulator's build time,
    the run's wall time and CVODES steps. Catches the reduction or the gain rule failing at
    six joints (a zero |theta*| gave an unbounded gain and a singular force loop at 1e-9 s)."""
    import re
    import time

    from test_urdf_ur5 import tutorial_file

    text = re.sub(r"\[robot\]\n", '[robot]\nparameters = "unknown"\n', tutorial_file(), count=1)
    path = tmp_path / "ur5_unknown.toml"
    path.write_text(text.replace('name = "ur5_press"', 'name = "ur5_press_unknown"'))
    (module,) = write([load_file(path)], tmp_path)
    m = load(module)
    assert len(m.theta_names) == 407 and m.module.UNKNOWN_ROBOT.robot_only == 36
    start = time.perf_counter()
    sim = Simulator(m, "adaptive", jit=False)
    built = time.perf_counter() - start
    assert sum(v == 0 for v in sim.controller.gamma.values()) == 225
    start = time.perf_counter()
    r = sim.run(10.0)
    wall = time.perf_counter() - start
    with capsys.disabled():
        print(f"\n  UR5, robot unknown: Simulator built in {built:.1f} s; 10 s run in {wall:.1f} s, "
              f"{r.stats['cvodes_steps']} CVODES steps, |F - F_d| = {np.abs(r.F_err[-1]).max():.2g} N at 10 s")
    assert np.abs(r.F_err[-1]).max() < 1e-5
