"""A compliant force sensor: F = k_s (x(q) - x_m) + b_s (J q' - x_m'), the mass's x_m
and x_m' as states, contact guards on x_m; the rigid model is its limit."""

import itertools

import numpy as np
import pytest

from apfc import Simulator
from apfc.closed_loop import Sensor
from apfc.compliance import convergence
from apfc.controllers import Sampled, make
from apfc.model import load


def test_compliant_runs_converge_to_the_rigid_one_about_like_one_over_k_s():
    """The paper's mechanism, non-adaptive law, K_i = 5, b_s = 1000 N s/m, 5 s: the same
    contact and release at every stiffness, and the joint error, the event-time shift and
    the force error (after the relaxed start) shrink with k_s: measured 0.24, 0.058,
    0.0063, 0.00064 rad (4.2x, 9.2x, 9.9x per decade) and event shifts 6.6e-3 ... 1.2e-5 s.
    A sensor force of the wrong sign, or a guard read at the end-effector instead of the
    mass, or the damping left out of F makes these fail."""
    res = convergence()
    rows = res["rows"]
    assert res["events"] == 2 and all(r["events"] == 2 for r in rows)
    for key in ("q_err", "event_err", "F_err"):
        e = [r[key] for r in rows]
        ratios = [a / b for a, b in itertools.pairwise(e)]
        assert all(r > 3.5 for r in ratios) and all(7.0 < r < 14.0 for r in ratios[1:]), (key, e)
    assert rows[-1]["q_err"] < 1e-3 and rows[-1]["event_err"] < 3e-5 and rows[-1]["F_err"] < 2e-2
    # the docs' table
    assert [r["q_err"] for r in rows] == pytest.approx([0.244, 0.0583, 0.00633, 0.000638], rel=0.05)
    assert [r["event_err"] for r in rows] == pytest.approx([6.59e-3, 1.48e-3, 1.24e-4, 1.22e-5], rel=0.05)


def test_contact_guards_act_on_the_mass_not_the_end_effector():
    """At a located contact the mass is at the wall (x_m = L_r - L_m to the event
    tolerance) while the end-effector is not: it leads the mass by F/k_s (here about
    2 N / 1e4 N/m = 2e-4 m), far more than the tolerance."""
    sim = Simulator("single_link", make("nonadaptive", K_i=5.0), sensor=Sensor(1e4, 1000.0))
    r = sim.run(3.0)
    p = load("single_link").defaults
    wall = p["L_r"] - p["L_m"]
    i = int(np.nonzero(np.isclose(r.t, r.events[0].t, rtol=0, atol=0))[0][0])
    assert abs(r.x_m[i] - wall) < 1e-9
    assert abs(r.x[i] - wall) > 5e-5


@pytest.mark.parametrize("damping, stable", [(2.4e4, False), (3.0e4, True)])
def test_an_integral_force_law_needs_sensor_damping(damping, stable):
    """The paper's non-adaptive law (K_i = 800) through a k_s = 1e7 N/m sensor: the sensed
    mode is stable only if (J^2/H) b_s k_s + K_i (J^2/H) b_s^2 > K_i k_s (docs/tutorials/hardware.md), which at
    the contact angle (J = 0.436, H = 20) puts the boundary at b_s = 2.7e4 N s/m. Below it
    the contact force oscillates with a growing amplitude (about 80 N within 0.2 s);
    above it the force stays within 0.2 N of the rigid run's after the start."""
    rigid = Simulator("single_link", "nonadaptive").run(3.0)
    r = Simulator("single_link", "nonadaptive", sensor=Sensor(1e7, damping)).run(3.0)
    assert len(r.events) == len(rigid.events) == 2
    late = (r.t > 1.0) & (np.abs(r.t / 0.01 - np.round(r.t / 0.01)) < 1e-6)
    F_err = np.max(np.abs(r.F[late] - 2.0))
    assert (F_err < 0.5) if stable else (F_err > 20.0), F_err


def test_a_sampled_law_runs_through_a_compliant_sensor():
    """A sampled law reads the sensor's force: at 1 kHz with k_s = 1e6 N/m the run
    follows the rigid sampled one before the contact to 1e-3 rad (measured 3e-4) and
    makes its contact within 1 ms of it (after the release both runs are sensitive: the
    non-adaptive law keeps pressing on a free mass). The states after the sensor's are
    the held torque and the law's, as without a sensor; misplacing them fails this."""
    ctrl = Sampled(make("nonadaptive", K_i=5.0), 1000.0)
    rigid = Simulator("single_link", ctrl).run(2.2)
    r = Simulator("single_link", ctrl, sensor=Sensor(1e6, 1000.0)).run(2.2)
    assert r.x_m is not None and r.events[0].kind == rigid.events[0].kind == "contact"
    assert abs(r.events[0].t - rigid.events[0].t) < 1e-3
    before = np.linspace(0.0, 2.0, 201)
    err = np.max(np.abs(np.interp(before, r.t, r.q) - np.interp(before, rigid.t, rigid.q)))
    assert err < 1e-3, err


def test_the_passive_functions_match_the_mechanism_files():
    """The generated passive(x, xdot, p, s) against the files' forms typed by hand:
    single_link H_p* = m, C_p* = b delta x', G_p* = delta k (x + L_m - L_r), guard
    x + L_m - L_r; planar_two_link (wall along x1, spring-damper along x2 under gravity)."""
    m1 = load("single_link")
    p = m1.params({"m": 3.0, "b": 7.0, "k": 900.0, "L_m": 0.3, "L_r": 1.2})
    for x, xd, s in ((0.5, -0.2, 0.0), (0.95, 0.4, 1.0)):
        Hp, Cp, Gp, g, gd = (float(v) for v in m1.passive(x, xd, p, [s]))
        assert (Hp, Cp, Gp, g, gd) == pytest.approx((3.0, 7.0 * s * xd, s * 900.0 * (x + 0.3 - 1.2), x + 0.3 - 1.2, xd))
    m2 = load("planar_two_link")
    d = m2.defaults
    p = m2.params()
    x, xd = np.array([0.7, 0.2]), np.array([0.3, -0.1])
    Hp, Cp, Gp, g, gd = (np.array(v.full()) for v in m2.passive(x, xd, p, [1.0]))
    assert np.allclose(Hp, d["m"] * np.eye(2))
    assert np.allclose(Cp.ravel(), [d["b_w"] * xd[0], d["b_s"] * xd[1]])
    assert np.allclose(Gp.ravel(), [d["k_w"] * (x[0] - d["x_w"]), d["g"] * d["m"] + d["k_s"] * (x[1] - d["y_0"])])
    assert np.allclose(g.ravel(), [x[0] - d["x_w"]]) and np.allclose(gd.ravel(), [xd[0]])


def test_a_two_joint_arm_through_a_compliant_sensor_follows_the_rigid_run():
    """planar_two_link, adaptive law with the default-gain rule, 2 s: a stiff damped
    sensor (k_s = 1e7 N/m, b_s = 3e4 N s/m) gives the rigid run's contact to 1e-4 s
    and its joints to 1e-3 rad (the matrix solves for q'' and x_m'')."""
    rigid_sim = Simulator("planar_two_link", "adaptive")
    rigid = rigid_sim.run(2.0)
    r = Simulator("planar_two_link", rigid_sim.controller, sensor=Sensor(1e7, 3e4)).run(2.0)
    assert [e.kind for e in r.events] == [e.kind for e in rigid.events] == ["contact"]
    assert abs(r.events[0].t - rigid.events[0].t) < 1e-4
    grid = np.abs(r.t / 0.01 - np.round(r.t / 0.01)) < 1e-6
    grid_r = np.abs(rigid.t / 0.01 - np.round(rigid.t / 0.01)) < 1e-6
    assert np.max(np.abs(r.q[grid] - rigid.q[grid_r])) < 1e-3


def test_bad_sensors_are_refused_in_one_line():
    """Zero, negative or non-finite stiffness, negative damping: ValueError naming it."""
    for args in ((0.0,), (-1.0,), (float("inf"),), (1e6, -1.0), ("stiff",)):
        with pytest.raises(ValueError, match=r"sensor (stiffness|damping)"):
            Sensor(*args)


def test_a_sensor_is_given_as_a_sensor_or_a_pair_of_numbers():
    """Strings, booleans and bare numbers are refused (a bare 5 would silently have been
    a 5 N/m sensor); stiffness or damping beyond 1e12 are refused by name; the package
    exports Sensor."""
    import apfc

    assert apfc.Sensor is Sensor
    for args in (("1e6", "1000"), (True,), (1e13,), (1e6, 1e13)):
        with pytest.raises(ValueError, match=r"sensor (stiffness|damping)"):
            Sensor(*args)
    with pytest.raises(ValueError, match="a pair"):
        Simulator("single_link", "adaptive", sensor=5)
    assert Simulator("single_link", "nonadaptive", sensor=(1e6, 1e3)).sensor == Sensor(1e6, 1e3)


def test_a_run_that_ends_far_from_F_d_says_so(tmp_path):
    """The non-adaptive law through an under-damped stiff sensor (k_s = 1e7, b_s = 2.4e4,
    below the damping it needs) completes with |F - F_d| in the tens of kN: apfc simulate
    prints a note that the loop may be unstable, naming the sensor condition."""
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "apfc.cli", "simulate", "--controller", "nonadaptive",
                          "--sensor-stiffness", "1e7", "--sensor-damping", "24000", "--duration", "6",
                          "--out", str(tmp_path / "u.csv")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "may be unstable" in res.stderr and "enough sensor damping" in res.stderr, res.stderr
