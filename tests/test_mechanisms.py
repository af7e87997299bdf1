"""Every built-in mechanism: generated code against hand-written forms and against the
derivation, the identity (3.7), and what the adaptive law achieves on each."""

import math
import re

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings, strategies as st

from apfc import Adaptive, Simulator, builtin_models, load


# Hand-written joint-space forms, typed in from each mechanism's description (the
# comments of its TOML file), with (2.7)-(2.9) as corrected in READING.md:
# Hp = Hp* J, Cp = Cp* + Hp* (dJ/dq) q'^2, Gp = Gp*. Returns J, H, C, G, Hp, Cp, Gp.
def single_link(q, qd, p, delta):
    J, dJ, x = p["r"] * np.cos(q), -p["r"] * np.sin(q), p["r"] * np.sin(q)
    return (J, p["d"], 0.0, -0.5 * p["m_r"] * p["g"] * p["r"] * np.sin(q), p["m"] * J,
            p["b"] * delta * J * qd + p["m"] * dJ * qd**2, p["k"] * delta * (x + p["L_m"] - p["L_r"]))


def prismatic_hunt_crossley(q, qd, p, delta):
    J, x = p["a"], p["a"] * q
    pen = max(x - p["L"], 0.0)
    return (J, p["M"], p["b_r"] * qd, 0.0, p["m"] * J,
            delta * p["b"] * pen ** p["n"] * J * qd, delta * p["k"] * pen ** p["n"])


def slotted_lever(q, qd, p, delta):
    r, D = p["r"], p["D"]
    num, den = D * r * np.cos(q) - r**2, r**2 + D**2 - 2 * D * r * np.cos(q)
    J = num / den
    dJ = (-D * r * np.sin(q) * den - num * 2 * D * r * np.sin(q)) / den**2
    x = math.atan2(r * np.sin(q), D - r * np.cos(q))
    return (J, p["d"], p["b_v"] * qd + p["f_c"] * np.tanh(qd / p["eps"]), 0.0, p["I_p"] * J,
            p["b_p"] * J * qd + p["I_p"] * dJ * qd**2, p["k_p"] * x)


def cubic_spring(q, qd, p, delta):
    J, dJ, x = p["r"] * np.cos(q), -p["r"] * np.sin(q), p["r"] * np.sin(q)
    pen = -p["h"] - x
    return (J, p["d"], 0.0, -0.5 * p["m_r"] * p["g"] * p["r"] * np.sin(q), p["m"] * J,
            p["b"] * delta * J * qd + p["m"] * dJ * qd**2,
            p["m"] * p["g"] - delta * (p["k_1"] * pen + p["k_3"] * pen**3))


def crank_slider(q, qd, p, delta):
    # slider at x = -a sin q + S, S = sqrt(l^2 - a^2 cos^2 q); J = dx/dq and J_q = dJ/dq by
    # hand; H = I + M J^2 (crank inertia and slider mass), so Lagrange's C = M J J_q q'^2
    a, length = p["a"], p["l"]
    s, c = np.sin(q), np.cos(q)
    S = np.sqrt(length**2 - a**2 * c**2)
    x = -a * s + S
    J = -a * c + a**2 * s * c / S
    Jq = a * s + a**2 * (c**2 - s**2) / S - a**4 * s**2 * c**2 / S**3
    return (J, p["I"] + p["M"] * J**2, p["M"] * J * Jq * qd**2 + p["b_r"] * qd, 0.0, p["m"] * J,
            p["b"] * delta * J * qd + p["m"] * Jq * qd**2, p["k"] * delta * (x - p["L"]))


HAND = {f.__name__: f for f in (single_link, prismatic_hunt_crossley, slotted_lever, cubic_spring, crank_slider)}


def one_joint_models():
    return [n for n in builtin_models() if load(n).n == 1]


def test_every_builtin_mechanism_has_hand_forms():
    """No one-joint built-in mechanism escapes the hand-written check (the n-joint ones:
    tests/test_joints.py)."""
    assert sorted(HAND) == one_joint_models()


@pytest.fixture(scope="module")
def derivations():
    from derive.codegen import derive
    from derive.mechanisms import builtin

    return {n: derive(m) for n, m in builtin().items()}


finite = dict(allow_nan=False, allow_infinity=False)


@pytest.mark.parametrize("name", sorted(HAND))
@settings(max_examples=60, deadline=None, derandomize=True)
@given(q=st.floats(-0.85, 0.85, **finite), qd=st.floats(-2, 2, **finite), F=st.floats(-20, 20, **finite),
       delta=st.sampled_from([0.0, 1.0]), tau0=st.floats(-50, 50, **finite), tau_F=st.floats(-0.3, 0.3, **finite),
       scale=st.lists(st.floats(0.7, 1.3, **finite), min_size=12, max_size=12))
def test_generated_against_hand_and_derivation(name, derivations, q, qd, F, delta, tau0, tau_F, scale):
    """At random points in and out of contact, with random parameters: Phi . theta* equals
    (3.7) built from the hand forms to 1e-10 relative; the generated plant's (q'', F) equal
    the hand solution of the robot/mass loop; the generated regressor and theta* equal
    lambdify of the derivation."""
    model = load(name)
    # twelve scales drawn, the first of them for the model's parameters (fewer)
    p = {n: model.defaults[n] * s for n, s in zip(model.parameters, scale, strict=False)}
    pv = np.array([p[n] for n in model.parameters])
    known = np.array([p[n] for n in model.known])
    s = [delta] * len(model.switches)
    dl = delta if model.switches else 0.0
    J, H, C, G, Hp, Cp, Gp = HAND[name](q, qd, p, dl)
    Phi = np.array(model.regressor(q, qd, F, known, s)).ravel()
    theta = np.array(model.theta(pv, s)).ravel()
    target = H / Hp * (F - Cp - Gp) + C + G
    scale37 = abs(H / Hp) * (abs(F) + abs(Cp) + abs(Gp)) + abs(C) + abs(G)
    assert abs(Phi @ theta - target) <= 1e-10 * max(1.0, scale37)
    qdd, force, _, _ = (float(v) for v in model.plant(q, qd, pv, s, tau0, tau_F))
    qdd_h = (tau0 - C - G - (J - tau_F) * (Cp + Gp)) / (H + (J - tau_F) * Hp)
    assert abs(qdd - qdd_h) <= 1e-9 * max(1.0, abs(qdd_h))
    assert abs(force - (Hp * qdd_h + Cp + Gp)) <= 1e-9 * max(1.0, abs(force))
    d = derivations[name]
    mech = d.mechanism
    from derive.mechanism import F as F_s, q as q_s, qdot as qd_s

    syms = [q_s, qd_s, F_s, *mech.parameters, *mech.switch_symbols]
    vals = [q, qd, F, *(p[str(x)] for x in mech.parameters), *s]
    lam_phi = np.array(sp.lambdify(syms, list(d.regressor.Phi), "numpy")(*vals), float)
    lam_theta = np.array(sp.lambdify(syms, list(d.regressor.theta), "numpy")(*vals), float)
    assert np.allclose(Phi, lam_phi, rtol=1e-10, atol=1e-10)
    assert np.allclose(theta, lam_theta, rtol=1e-10, atol=1e-10)


def test_regressor_sizes():
    """The number of regressor columns of each mechanism (after merging)."""
    sizes = {n: len(load(n).theta_names) for n in one_joint_models()}
    assert sizes == {"single_link": 6, "prismatic_hunt_crossley": 4, "slotted_lever": 5, "cubic_spring": 8,
                     "crank_slider": 9}


def test_slotted_lever_merges_the_two_dampings():
    """Robot viscous friction b_v q' and lever damping b_p x' reach (3.7) through the same
    column q', so they form one group: the minimal theta* cannot tell them apart."""
    names = load("slotted_lever").theta_names
    assert "(-I_p*b_v + b_p*d)/I_p" in names and "b_v" not in names


def steady(r, n=200):
    """The last n output rows."""
    return slice(len(r.t) - n, None)


def test_adaptive_on_prismatic_hunt_crossley():
    """Prismatic robot on a Hunt-Crossley wall (k = 2000, b = 2000, n = 1.5): the mass
    bounces a few times, then stays in contact; F -> F_d and the penetration tends to
    (F_d/k)^(1/n)."""
    r = Simulator("prismatic_hunt_crossley", "adaptive").run(40.0)
    p = load("prismatic_hunt_crossley").defaults
    assert abs(r.F[-1] - 2.0) < 1e-5 and np.all(r.delta[steady(r)] == 1.0)
    assert abs(r.x[-1] - (p["L"] + (2.0 / p["k"]) ** (1 / p["n"]))) < 1e-5
    assert 2 <= sum(e.kind == "contact" for e in r.events) <= 20


def test_adaptive_on_a_stiff_lightly_damped_wall_keeps_bouncing():
    """What the simulation shows for k = 20000, b = 50 (restitution close to 1): even the
    exact non-adaptive law leaves the mass bouncing after 40 s; the adaptive law keeps F
    near F_d between impacts but does not bring the mass to rest against the wall."""
    params = {"k": 20000.0, "b": 50.0}
    exact = Simulator("prismatic_hunt_crossley", "nonadaptive").run(40.0, params=params)
    adaptive = Simulator("prismatic_hunt_crossley", "adaptive").run(40.0, params=params)
    assert len(exact.events) > 20 and exact.delta[-1] == 0.0
    assert adaptive.delta[-1] == 0.0 and len(adaptive.events) >= 10


def test_adaptive_on_slotted_lever():
    """Revolute link with Coulomb friction driving the lever (no contact switch): F -> F_d
    and the lever angle tends to F_d/k_p."""
    r = Simulator("slotted_lever", "adaptive").run(40.0)
    p = load("slotted_lever").defaults
    assert abs(r.F[-1] - 2.0) < 1e-5
    assert abs(r.x[-1] - 2.0 / p["k_p"]) < 1e-4
    assert r.events == [] and r.switches.shape[1] == 0


def test_adaptive_on_cubic_spring():
    """The mass lands on the hardening cushion under gravity: F -> F_d and the
    penetration solves k_1 pen + k_3 pen^3 = m g - F_d."""
    r = Simulator("cubic_spring", "adaptive").run(40.0)
    p = load("cubic_spring").defaults
    pen = -p["h"] - r.x[-1]
    assert abs(r.F[-1] - 2.0) < 1e-4 and r.delta[-1] == 1.0
    assert abs(p["k_1"] * pen + p["k_3"] * pen**3 - (p["m"] * p["g"] - 2.0)) < 1e-2


def _known_contact_variant(tmp_path, text, name):
    """Derive ``text`` with its contact switch declared known (measured) as ``name``."""
    from derive.codegen import write
    from derive.mechfile import load as load_file

    text = re.sub(r'name = "\w+"', f'name = "{name}"', text, count=1)
    text = text.replace('guard = "x > L_r - L_m"', 'guard = "x > L_r - L_m"\nknown = true')
    text = text.replace('guard = "x > L"', 'guard = "x > L"\nknown = true')
    for old, new in (("b*d*delta/m", "b*d/m"), ("d*delta*k/m", "d*k/m"),
                     ("d*delta*k*(L_m - L_r)/m", "d*k*(L_m - L_r)/m")):
        text = text.replace(f'"{old}"', f'"{new}"')  # the paper's gains, under the known-switch names
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    (path,) = write([load_file(f)], tmp_path)
    return load(str(path))


def _example_text():
    from pathlib import Path

    src = (Path(__file__).parent.parent / "examples" / "new_mechanism.py").read_text()
    return src.split("write_text(\'\'\'")[1].split("\'\'\')")[0]


# (3.7) written by hand with the switch delta known to the controller: every column may
# hold delta, no parameter group may. {group: column(q, qd, F, p, delta)}.
KNOWN_CONTACT = {
    "paper": {
        "d/m": lambda q, qd, F, p, dl: F / (p["r"] * np.cos(q)),
        "d": lambda q, qd, F, p, dl: np.tan(q) * qd**2,
        "b*d/m": lambda q, qd, F, p, dl: -dl * qd,
        "d*k/m": lambda q, qd, F, p, dl: -dl * np.tan(q),
        "d*k*(L_m - L_r)/m": lambda q, qd, F, p, dl: -dl / (p["r"] * np.cos(q)),
        "m_r": lambda q, qd, F, p, dl: -p["g"] * p["r"] * np.sin(q) / 2,
    },
    "example": {
        "d/m": lambda q, qd, F, p, dl: F / (p["r"] * np.cos(q)),
        "d": lambda q, qd, F, p, dl: np.tan(q) * qd**2,
        "b*d/m": lambda q, qd, F, p, dl: -dl * qd,
        "d*k/m": lambda q, qd, F, p, dl: -dl * (p["r"] * np.sin(q) - p["L"]) / (p["r"] * np.cos(q)),
        "b_r": lambda q, qd, F, p, dl: qd,
    },
}


@pytest.mark.parametrize("which", ["paper", "example"])
def test_known_switch_against_hand_forms(tmp_path, which):
    """A contact switch declared known moves into Phi, right: the parameter groups are the
    hand-written ones (none holds delta, none switches), theta* is finite and the same in
    and out of contact, and each column equals its hand form, delta included, at random
    states for delta = 0 and 1 (before the fix a group was (b d delta - b_r m)/(delta m):
    infinite out of contact)."""
    from derive.mechanisms import FOLDER

    text = (FOLDER / "single_link.toml").read_text() if which == "paper" else _example_text()
    model = _known_contact_variant(tmp_path, text, f"{which}_known_contact")
    hand = KNOWN_CONTACT[which]
    assert model.known_switches == ("delta",) and not any(model.theta_switched)
    assert sorted(model.theta_names) == sorted(hand)
    p = model.defaults
    pv = model.params()
    known = np.array(model.known_values(pv))
    rng = np.random.default_rng(5)
    theta = {dl: np.array(model.theta(pv, [dl])).ravel() for dl in (0.0, 1.0)}
    assert np.all(np.isfinite(theta[0.0])) and np.array_equal(theta[0.0], theta[1.0])
    for _ in range(50):
        q, qd, F, dl = rng.uniform(-1.1, 1.1), rng.uniform(-2, 2), rng.uniform(-5, 5), float(rng.integers(0, 2))
        Phi = np.array(model.regressor(q, qd, F, known, [dl])).ravel()
        for name, col in zip(model.theta_names, Phi, strict=True):
            want = hand[name](q, qd, F, p, dl)
            assert abs(col - want) <= 1e-12 * max(1.0, abs(want)), (name, dl)


def test_adaptive_with_known_contact_converges(tmp_path):
    """The paper's run with the contact measured (delta known) and the paper's gains:
    F -> F_d (|F - F_d| < 1e-6 N at 40 s), q -> asin(L_r - L_m + F_d/k), and it settles,
    later than with delta unknown (measured 21.94 s and 14 contacts, pinned to 0.5 s and
    exactly)."""
    from derive.mechanisms import FOLDER

    model = _known_contact_variant(tmp_path, (FOLDER / "single_link.toml").read_text(), "paper_known_contact")
    r = Simulator(model, "adaptive").run(40.0)
    assert abs(r.F[-1] - 2.0) < 1e-6
    assert abs(r.q[-1] - math.asin(1.1 - 0.2 + 2.0 / 1000.0)) < 1e-7
    assert abs(r.settling_time() - 21.94) < 0.5
    assert r.summary()["contacts"] == 14


@pytest.fixture(scope="module")
def loops():
    from apfc.closed_loop import build

    return {n: build(load(n), Adaptive()) for n in one_joint_models()}


@pytest.mark.parametrize("name", sorted(HAND))
def test_adaptive_closed_loop_against_hand_forms(name, loops, derivations):
    """The assembled adaptive closed loop at random states: its torque is
    Phi(F) theta_hat + J (F_d + K_i int F~) with Phi from lambdify of the derivation and J
    by hand, and its (q'', F) satisfy the hand-written robot and passive equations under
    that torque: controller, algebraic loop and plant agree with the hand forms."""
    from derive.mechanism import F as F_s, q as q_s, qdot as qd_s

    lp, model, d = loops[name], load(name), derivations[name]
    mech = d.mechanism
    syms = [q_s, qd_s, F_s, *mech.parameters, *mech.switch_symbols]
    lam_phi = sp.lambdify(syms, list(d.regressor.Phi), "numpy")
    rng = np.random.default_rng(3)
    p = model.defaults
    pv = np.array([p[n] for n in model.parameters])
    for _ in range(50):
        q, qd, z = rng.uniform(-0.8, 0.8), rng.uniform(-1, 1), rng.uniform(-0.01, 0.01)
        th = rng.uniform(-1, 1, len(model.theta_names))
        s = [float(rng.integers(0, 2))] * len(model.switches)
        X = np.concatenate([[q, qd, z], th])
        P = np.concatenate([pv, s, [2.0]])
        out = dict(zip(lp.outputs.name_out(), lp.outputs(0.0, X, P), strict=True))
        F, tau, qdd = float(out["F"]), float(out["tau"]), float(out["rhs"][1])
        J, H, C, G, Hp, Cp, Gp = HAND[name](q, qd, p, s[0] if s else 0.0)
        phi = np.array(lam_phi(q, qd, F, *pv, *s), float)
        assert abs(tau - (phi @ th + J * (2.0 + 800.0 * z))) <= 1e-9 * max(1.0, abs(tau))
        assert abs(H * qdd + C + G + J * F - tau) <= 1e-9 * max(1.0, abs(tau), abs(H * qdd))
        assert abs(Hp * qdd + Cp + Gp - F) <= 1e-9 * max(1.0, abs(F), abs(Hp * qdd))


@pytest.mark.parametrize("name", sorted(HAND))
def test_adaptive_law_converges_with_default_gains(name):
    """Without any [gamma] entry, apfc.gains' rule sets every gain and the adaptive law
    still brings F to F_d on every built-in mechanism: |F - F_d| < 1e-4 N at 40 s, settled
    (measured: 2.7e-12, 4.1e-13, 6.4e-6, 6.6e-7, 1.3e-15 N)."""
    model = load(name)
    model.gamma = {}
    sim = Simulator(model, Adaptive())
    assert sorted(sim.default_gains) == sorted(model.theta_names)
    r = sim.run(40.0)
    assert abs(r.F[-1] - 2.0) < 1e-4 and r.settling_time() is not None


def test_crank_slider_inertia_from_its_kinetic_energy():
    """The crank-slider's robot is given as a kinetic energy with a configuration-
    dependent inertia: the generated H and C equal I + M J(q)^2 and M J J_q q'^2 + b_r q'
    written by hand (a wrong sign in Lagrange's equations would flip C), and the slider's
    configuration-dependent term C vanishes with q' but H does not."""
    model = load("crank_slider")
    p = model.defaults
    pv = model.params()
    rng = np.random.default_rng(9)
    for _ in range(30):
        q, qd = rng.uniform(-1.3, 1.3), rng.uniform(-3, 3)
        J, H, C, *_ = crank_slider(q, qd, p, 0.0)
        out = dict(zip(model.joint_space.name_out(), model.joint_space(q, qd, pv, [0.0]), strict=True))
        assert abs(float(out["J"]) - J) < 1e-12 and abs(float(out["H"]) - H) < 1e-12 * H
        assert abs(float(out["C"]) - C) < 1e-11 * max(1.0, abs(C))
    at_rest = dict(zip(model.joint_space.name_out(), model.joint_space(0.4, 0.0, pv, [0.0]), strict=True))
    assert float(at_rest["C"]) == 0.0
