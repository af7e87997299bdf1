"""apfc analyze: the closed loop linearised at its steady contact, checked against the
paper's algebra and against simulation on both sides of each margin it predicts."""

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from apfc import Simulator
from apfc.analyze import AnalysisError, analyze
from apfc.cli import main as cli
from apfc.controllers import PI, Adaptive, NonAdaptive, Sampled
from apfc.model import builtin_models


@pytest.mark.parametrize("K_i", [800.0, 300.0])
def test_the_non_adaptive_law_has_the_force_errors_pole_at_minus_K_i(K_i):
    """With exact parameters the force error obeys F~ + K_i int F~ = 0 (3.1): the linear
    model at the steady contact has the eigenvalue -K_i (to 1e-9 relative), the others
    the mechanism's own damped oscillation (-1 +- 14.1j on the paper's model), whatever
    K_i. Catches a Jacobian in the wrong contact mode (no -K_i), a wrong operating point
    (F != F_d there), and a gain that does not reach the linear model."""
    a = analyze("single_link", NonAdaptive(K_i=K_i))
    lam = a.eigenvalues()
    assert np.min(np.abs(lam - (-K_i))) < 1e-9 * K_i
    rest = lam[np.abs(lam + K_i) > 1e-6 * K_i]
    assert np.allclose(sorted(rest.imag), [-14.1067, 14.1067], atol=1e-3) and np.allclose(rest.real, -1.0, atol=1e-4)
    assert a.modes[0]["verdict"] == "stable" and a.operating_point["F"]["F"] == pytest.approx(2.0, rel=1e-9)
    assert a.operating_point["mode"] == {"delta": 1.0}


def test_the_adaptive_law_is_marginal_along_its_parameter_directions_only():
    """At the estimates its run ends with, the adaptive law is an equilibrium for every
    estimate with the same torque: of its 9 eigenvalues on the paper's model, 5 (the 6
    estimates less the one the force error sees) are on the imaginary axis, their
    directions made of estimates only; the other 4 are stable. Catches a verdict that
    calls the loop stable or unstable, and directions that leak into q, q' or int F~."""
    a = analyze("single_link", "adaptive")
    m = a.modes[0]
    lam = a.eigenvalues()
    on_axis = np.abs(lam.real) <= 1e-8 * np.max(np.abs(lam))
    assert m["verdict"] == "marginal" and np.count_nonzero(on_axis) == 5 and np.all(lam[~on_axis].real < 0)
    assert len(m["marginal_directions"]) == 5 and m["max_real_off_axis"] < 0
    assert all(name.startswith("theta_hat_") for d in m["marginal_directions"] for name in d)
    assert "held where the continuous run of the scenario (40 s from q0) ends" in a.operating_point["how"]


def _perturbed(law, T=30.0):
    """|q - q*| early and late after a nudge of q' = 1e-3 rad/s from the operating point."""
    a = analyze("single_link", law, margins=False)
    op = a.operating_point["state"]
    r = Simulator("single_link", law).run(T, q0=op["q"], qdot0=1e-3, int_F_err0=op["int_F_err"])
    e = np.abs(r.q - op["q"])
    return a.modes[0]["verdict"], e[r.t < 3].max(), e[r.t > T - 5].max()


def test_the_pi_laws_k_i_margin_holds_in_simulation_on_both_sides():
    """The paper's PI law (K_p = 1) is unstable at its K_i = 10 at the steady contact
    (which is why its link turns over): the predicted K_i_max is 0.408; a nudge from the
    operating point decays at 0.8 K_i_max (the linear rate -0.027/s: halves in 25 s) and
    grows at 1.25 K_i_max (+0.033/s). Catches a margin from a bisection that does not
    bracket it, and a linear model that disagrees with the simulator's."""
    a = analyze("single_link", "pi")
    K = a.margins["K_i_max"]
    assert a.modes[0]["verdict"] == "unstable" and 0.40 < K < 0.42
    verdict, early, late = _perturbed(PI(K_i=0.8 * K))
    assert verdict == "stable" and late < 0.7 * early
    verdict, early, late = _perturbed(PI(K_i=1.25 * K))
    assert verdict == "unstable" and late > 1.5 * early


def test_the_sensor_damping_threshold_the_readme_simulated_is_predicted():
    """The non-adaptive law (K_i = 800) with a 1e7 N/m sensor: simulation put the damping
    it needs between 2.4e4 and 3.0e4 N s/m (docs/tutorials/hardware.md, 'A compliant sensor'; a test there
    runs both). The linear model is unstable at 2.4e4 (K_i_max 493 < 800) and stable at
    3.0e4 (K_i_max 1818). Catches a sensor left out of the linear model."""
    low = analyze("single_link", "nonadaptive", sensor=(1e7, 2.4e4))
    high = analyze("single_link", "nonadaptive", sensor=(1e7, 3.0e4))
    assert low.modes[0]["verdict"] == "unstable" and low.margins["K_i_max"] < 800.0
    assert high.modes[0]["verdict"] == "stable" and high.margins["K_i_max"] > 800.0
    assert "x_m" in low.operating_point["state"] and low.operating_point["state"]["x_mdot"] == 0.0


@pytest.mark.parametrize("model", builtin_models())
def test_every_builtin_has_a_steady_contact_and_a_verdict(model):
    """Every built-in model (one joint and two) has a steady contact with F = F_d under
    the non-adaptive law, which is stable there (exact parameters), and the adaptive law
    at theta* is marginal. Catches an operating-point search that misses a mechanism's
    contact (an n-joint one above all)."""
    a = analyze(model, "nonadaptive", margins=False)
    F = np.array(list(a.operating_point["F"].values()))
    F_d = np.atleast_1d(np.array(Simulator(model, "nonadaptive").F_d, dtype=float))
    assert a.modes[0]["verdict"] == "stable" and np.allclose(F, F_d, rtol=1e-6)
    assert analyze(model, "adaptive", margins=False).modes[0]["verdict"] == "marginal"


def test_the_command_line_prints_a_table_and_writes_the_json_keys(tmp_path):
    """apfc analyze takes the scenario flags of apfc simulate, prints the table and with
    --json writes operating_point, modes (eigenvalues as [re, im] pairs, stable) and
    margins (K_i_max: null where no K_i up to 1e9 destabilises it). Bad input is one
    line: a desired force that moves, a force no contact reaches (exit 2; the adaptive
    law's held run fails on it first, which is said, exit 1)."""
    out = tmp_path / "a.json"
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "analyze", "--controller", "nonadaptive", "--K-i", "300",
                          "--json", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "stable" in res.stdout and "-300" in res.stdout
    doc = json.loads(out.read_text())
    assert set(doc) >= {"operating_point", "modes", "margins"} and doc["margins"]["K_i_max"] is None  # no bound: null
    assert all(len(pair) == 2 for pair in doc["modes"][0]["eigenvalues"]) and doc["modes"][0]["stable"] is True
    for law, flags, code, text in (("adaptive", ["--F-d", "2+sin(t)"], 2,
                                    "a steady contact needs a constant desired force"),
                                   ("nonadaptive", ["--F-d", "1e9"], 2, "no steady contact with F = F_d"),
                                   ("adaptive", ["--F-d", "1e9"], 1, "the held run")):
        res = subprocess.run([sys.executable, "-m", "apfc.cli", "analyze", "--controller", law, *flags],
                             capture_output=True, text=True)
        assert res.returncode == code and res.stderr.count("\n") == 1 and text in res.stderr, res.stderr


def test_theta0_freezes_the_estimates_out_of_the_linear_model():
    """--theta0 (an adaptive law's estimate) freezes the estimates: the linear model is of
    q, q' and int F~ only, at the estimate given (the other groups at theta*). Catches a
    frozen estimate still in the model, and theta0 for a law without estimates."""
    a = analyze("single_link", "adaptive", theta0={"d/m": 3.0})
    assert a.states == ["q", "qdot", "int_F_err"] and a.operating_point["state"]["theta_hat_d_per_m"] == 3.0
    with pytest.raises(AnalysisError, match="only the adaptive law has estimates"):
        analyze("single_link", "pi", theta0={"d/m": 3.0})


def _nudgedSampled(law, op, T):
    """max |F - F_d| early and late of a sampled run started at the operating point with a
    nudge of q' = 1e-4 rad/s (None where it diverged)."""
    from apfc.simulate import SimulationError

    try:
        r = Simulator("single_link", law).run(T, q0=op["q"], qdot0=1e-4, int_F_err0=op["int_F_err"])
    except SimulationError:
        return None
    e = np.abs(r.F - 2.0)
    return e[(r.t > 0.05) & (r.t < 0.5)].max(), e[r.t > T - 1].max()


def test_the_sampled_non_adaptive_laws_period_margin_holds_in_simulation_on_both_sides():
    """The one-sample map of the non-adaptive law (K_i = 800) at 1 kHz is stable, and its
    longest stable period is 1.18 ms (846 Hz: the force loop through the measured F, before
    forward Euler's h K_i = 2 at 400 Hz); a nudge from the operating point decays at 900 Hz
    and grows at 800 Hz. Catches a map without the measured force's loop (it would put the
    limit at 400 Hz) and a flow's sensitivity taken over the wrong interval."""
    a = analyze("single_link", Sampled(NonAdaptive(), 1000.0))
    h = a.margins["h_max"]
    assert a.modes[0]["verdict"] == "stable" and a.modes[0]["spectral_radius"] < 1 and 1.15e-3 < h < 1.21e-3
    assert a.modes[0]["fixed_point_residual"] < 1e-9
    op = a.operating_point["state"]
    early, late = _nudgedSampled(Sampled(NonAdaptive(), 1.06 / h), op, 5.0)
    assert late < 0.1 * early
    out = _nudgedSampled(Sampled(NonAdaptive(), 0.94 / h), op, 5.0)
    assert out is None or out[1] > 10 * out[0]


def test_the_sampled_adaptive_law_is_unstable_at_100_hz_and_stable_at_1_khz():
    """The paper's adaptive law at the estimates its run ends with: the one-sample map's
    spectral radius off the estimates' directions is above 1 at 100 Hz and below 1 at
    1 kHz (h_max 5.6 ms, 179 Hz, the same from either rate), as the simulations of the
    rate table of docs/tutorials/hardware.md find (100 Hz diverges by 0.23 s, 1 kHz settles). Catches a map
    linearised at theta* (which puts 1 kHz unstable: its radius is 1.03 there) and a
    period margin that depends on the rate it starts from."""
    slow, fast = (analyze("single_link", Sampled(Adaptive(), rate)) for rate in (100.0, 1000.0))
    assert slow.modes[0]["verdict"] == "unstable" and slow.modes[0]["radius_off_circle"] > 1.1
    assert fast.modes[0]["verdict"] == "marginal" and fast.modes[0]["radius_off_circle"] < 1
    assert 5.4e-3 < fast.margins["h_max"] < 5.8e-3 and slow.margins["h_max"] == pytest.approx(fast.margins["h_max"],
                                                                                              rel=1e-6)


def test_the_smallest_sensor_damping_is_the_readmes_boundary_and_holds_in_simulation():
    """The non-adaptive law (K_i = 800) through a 1e7 N/m sensor: b_s_min by bisection on
    the linear model is the boundary docs/tutorials/hardware.md derives by hand, (J^2/H) b_s k_s + K_i
    (J^2/H) b_s^2 = K_i k_s at the contact angle, 2.70e4 N s/m (to 1 %); 3 s runs at 0.9 and
    1.1 times it oscillate with a growing force (over 20 N off) and settle (within 0.5 N).
    Catches a damping margin that does not rebuild the sensor, or bisects the wrong way."""
    from apfc.closed_loop import Sensor

    b = analyze("single_link", "nonadaptive", sensor=(1e7, 3.0e4)).margins["b_s_min"]
    assert b == pytest.approx(2.70e4, rel=0.01)
    for factor, stable in ((0.9, False), (1.1, True)):
        r = Simulator("single_link", "nonadaptive", sensor=Sensor(1e7, factor * b)).run(3.0)
        late = (r.t > 1.0) & (np.abs(r.t / 0.01 - np.round(r.t / 0.01)) < 1e-6)
        F_err = np.max(np.abs(r.F[late] - 2.0))
        assert (F_err < 0.5) if stable else (F_err > 20.0), (factor, F_err)


def test_the_python_control_export_has_the_eigenvalues_as_poles_and_integral_action():
    """Analysis.statespace() is a control.StateSpace with inputs d_tau (a disturbance
    torque at the joint) and F_d, outputs F and q, whose poles are the analysis's
    eigenvalues (three laws); the non-adaptive law's DC gain from F_d to F is 1 and from
    d_tau to F is 0 (its integral of F~ rejects a constant disturbance). Catches input or
    output columns swapped or missing, and a state-space model of other states."""
    control = pytest.importorskip("control")
    for law in ("nonadaptive", "adaptive", "pi"):
        a = analyze("single_link", law, margins=False)
        ss = a.statespace()
        assert ss.input_labels == ["d_tau", "F_d"] and ss.output_labels == ["F", "q"] and ss.state_labels == a.states
        scale = np.max(np.abs(a.eigenvalues()))
        assert np.allclose(np.sort_complex(control.poles(ss)), np.sort_complex(a.eigenvalues()), atol=1e-8 * scale)
        if law == "nonadaptive":
            dc = control.dcgain(ss)
            assert dc[0, 1] == pytest.approx(1.0, abs=1e-9) and abs(dc[0, 0]) < 1e-9


def test_the_export_without_python_control_is_one_line(monkeypatch):
    """Without python-control, statespace() says how to get it in one line."""
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(ImportError, match=r"pip install 'apfc\[analysis\]'"):
        analyze("single_link", "nonadaptive", margins=False).statespace()


@pytest.mark.parametrize("model", ["single_link", "planar_two_link"])
def test_the_sampled_export_is_discrete_with_the_maps_eigenvalues_as_poles(model):
    """A sampled law's statespace() is discrete with dt = 1/rate, its poles the one-sample
    map's eigenvalues; the non-adaptive law's DC gain from F_d to F is the identity and from
    d_tau to F zero (the held torque's integral action; D alone is not zero: a B without
    the disturbance's column breaks it). Catches a continuous model for a sampled law, and
    inputs that do not reach the map."""
    control = pytest.importorskip("control")
    a = analyze(model, Sampled(NonAdaptive(), 1000.0), margins=False)
    ss = a.statespace()
    n = len(ss.output_labels) // 2
    assert ss.dt == pytest.approx(1e-3, rel=1e-15) and ss.state_labels == a.states
    assert np.allclose(np.sort_complex(control.poles(ss)), np.sort_complex(a.eigenvalues()), atol=1e-12)
    dc = control.dcgain(ss)
    assert np.allclose(dc[:n, n:], np.eye(n), atol=1e-9) and np.allclose(dc[:n, :n], 0.0, atol=1e-9)
    assert np.max(np.abs(a.io[2][:n, :n])) > 1e-2  # D from d_tau to F: the step measures F under the torque


def test_the_sampled_exports_step_response_is_the_simulated_one():
    """A step of 1 mN in F_d, seen first by the sample at 20 s of a 1 kHz run settled at the
    steady contact: F at each of the next 300 samples is the discrete model's step response
    (y = C x + D u, x+ = A x + B u from 0) to 1e-3 of its size (the rest: the step's
    nonlinearity). Catches a wrong F_d column of B (1 % off fails), and outputs a sample
    early or late (9 % of the response off)."""
    law = Sampled(NonAdaptive(), 1000.0)
    a = analyze("single_link", law, margins=False)
    A, B, C, D = a.A, *a.io[:3]
    dF, T0 = 1e-3, 20.0
    r = Simulator("single_link", law, F_d=f"2 + {dF}*(1 + tanh(1e4*(t - {T0 - 5e-4})))/2").run(
        T0 + 0.3, q0=a.operating_point["state"]["q"])
    x, u, y = np.zeros(len(A)), np.array([0.0, dF]), []
    for _ in range(300):
        y.append(C @ x + D @ u)
        x = A @ x + B @ u
    y = np.array(y)
    rows = [np.flatnonzero(np.abs(r.t - (T0 + k * 1e-3)) < 1e-9)[0] for k in range(300)]  # before each step
    assert np.max(np.abs((r.F[rows] - 2.0) - y[:, 0])) < 1e-3 * np.max(np.abs(y[:, 0]))
    assert np.max(np.abs((r.q[rows] - a.operating_point["state"]["q"]) - y[:, 1])) < 1e-3 * np.max(np.abs(y[:, 1]))


def _held_estimates(m, op) -> dict:
    """{group: estimate} an analysis's operating point holds (its theta_hat_<id> states)."""
    return {g: op["theta_hat_" + i] for g, i in zip(m.theta_names, m.theta_ids, strict=True)}


def _frozen_run(law_kw, d_m, rate=10000.0, T=1.0):
    """(analysis, max |F - F_d| late, or None where the run diverged) of the adaptive law
    sampled at ``rate`` with d/m frozen at ``d_m`` (the other groups at theta*): analysed
    with theta0, simulated from the operating point nudged by q' = 1e-4 rad/s with every
    Gamma 1e-12 (the estimates do not move in 1 s)."""
    from apfc.simulate import SimulationError

    a = analyze("single_link", Sampled(Adaptive(**law_kw), rate), theta0={"d/m": d_m}, margins=False)
    op = a.operating_point["state"]
    m = Simulator("single_link", "adaptive").model
    law = Sampled(Adaptive(theta0=_held_estimates(m, op), gamma=dict.fromkeys(m.theta_names, 1e-12), **law_kw), rate)
    try:
        r = Simulator("single_link", law).run(T, q0=op["q"], qdot0=1e-4, int_F_err0=op["int_F_err"])
    except SimulationError:
        return a, None
    return a, float(np.max(np.abs(r.F[r.t > T - 0.1] - 2.0)))


def test_the_10_khz_loop_is_unstable_at_the_estimate_near_first_contact_and_stable_under_the_bound():
    """The paper's law at 10 kHz drives its estimate of d/m to -4.56 near its first contact
    (2.18 s; docs/tutorials/hardware.md, 'Sampled-data runs'): at that estimate the one-sample map's spectral
    radius is 1.089 (the sampled force loop's eigenvalue below -1), and with --bound
    "d/m=-3.5:3.5" the estimate is projected to -3.5, where the radius is below 1 (that
    eigenvalue -0.834). Simulations with the estimates frozen there confirm both: from the
    operating point the first diverges (at 0.018 s), the second settles (within 1e-4 N).
    Catches a theta0 outside a bound analysed as given, and a map without the measured
    force's loop (no eigenvalue near -1)."""
    bound = {"bounds": {"d/m": (-3.5, 3.5)}}
    a, late = _frozen_run({}, -4.5643)
    m = a.modes[0]
    assert m["verdict"] == "unstable" and 1.08 < m["spectral_radius"] < 1.10 and late is None
    assert min(re for re, im in m["eigenvalues"]) < -1.08
    a, late = _frozen_run(bound, -4.5643)
    m = a.modes[0]
    assert a.operating_point["state"]["theta_hat_d_per_m"] == -3.5 and "projected onto the law's bounds" in \
        a.operating_point["how"]
    assert m["verdict"] == "stable" and m["spectral_radius"] < 1 and late is not None and late < 1e-4
    assert min(re for re, im in m["eigenvalues"]) == pytest.approx(-0.834, abs=2e-3)


def test_the_sampled_non_adaptive_laws_gain_margin_holds_in_simulation_on_both_sides():
    """At 1 kHz the non-adaptive law's largest stable K_i on the one-sample map is 955
    (the control step with its gains as inputs, the fixed point found again at each K_i);
    a nudge from the operating point decays at 0.94 of it and grows at 1.06. Catches a
    sampled margin computed on the continuous loop (which has none: stable for every K_i)
    and a gain that does not reach the control step."""
    a = analyze("single_link", Sampled(NonAdaptive(), 1000.0))
    K = a.margins["K_i_max"]
    assert 900 < K < 1000
    op = a.operating_point["state"]
    early, late = _nudgedSampled(Sampled(NonAdaptive(K_i=0.94 * K), 1000.0), op, 5.0)
    assert late < 0.1 * early
    out = _nudgedSampled(Sampled(NonAdaptive(K_i=1.06 * K), 1000.0), op, 5.0)
    assert out is None or out[1] > 10 * out[0]


def test_a_stiff_gain_keeps_the_mechanisms_modes_off_the_axis():
    """K_i = 1e9 puts an eigenvalue at -1e9 1/s beside the mechanism's -1 +- 14.1j: the
    verdict is stable with no marginal direction and the slowest mode is -1 (a tolerance
    scaled by the largest eigenvalue called the loop marginal along q and q', and the
    fastest mode the slowest); K_i = 1e300 is refused in one line. Found by a new user."""
    a = analyze("single_link", NonAdaptive(K_i=1e9), margins=False)
    m = a.modes[0]
    assert m["verdict"] == "stable" and "marginal_directions" not in m and m["slowest"]["eigenvalue"][0] == \
        pytest.approx(-1.0, rel=1e-6)
    with pytest.raises(AnalysisError, match="eigenvalue of 1e\\+300 1/s"):
        analyze("single_link", NonAdaptive(K_i=1e300), margins=False)


@pytest.mark.parametrize("flags, text", [
    (["--controller", "nonadaptive", "--rate", "1e300"], "above 1e9 Hz the one-sample map is round-off"),
    (["--controller", "adaptive", "--qdot0", "nan"], "qdot0 must be finite"),
    (["--controller", "nonadaptive", "--F-d", "0"], "F_d = 0: there is no contact force to hold"),
    (["--controller", "nonadaptive", "--tau-max", "50"], "or the torque it needs is past tau_max = 50"),
    (["--controller", "examples.own_law:ExplicitForce"], "a law of your own is simulated, not analysed, yet"),
], ids=["rate", "qdot0", "F_d-0", "tau_max", "own-law"])
def test_what_a_new_user_tried_is_one_line(flags, text):
    """The hostile inputs a new user tried: a rate of 1e300 Hz (it hung, CVODES printing
    145 lines), a NaN q'0 (silently ignored), F_d = 0 (analysed a rest point out of
    contact), a torque bound below the rest torque (no hint why), a law of one's own: each
    one line, exit 2."""
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "analyze", *flags], capture_output=True, text=True,
                         timeout=120, cwd=Path(__file__).resolve().parent.parent)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and text in res.stderr, res.stderr


def test_a_stiff_sensors_steady_contact_is_found_and_a_start_out_of_range_refused():
    """A 1e9 N/m sensor (its force is x_m's round-off times k_s: F = F_d only to ~1e-7) has
    its steady contact found (it was 'no steady contact' where apfc simulate settles); a
    q0 outside the model's range is refused from Python as from the command line."""
    a = analyze("single_link", "nonadaptive", sensor=(1e9, 1e6), margins=False)
    assert a.modes[0]["verdict"] == "stable" and a.operating_point["F"]["F"] == pytest.approx(2.0, rel=1e-6)
    with pytest.raises(AnalysisError, match="q0 = 99 is outside the operating range"):
        analyze("single_link", "nonadaptive", q0=99.0)


def test_the_figure_draws_the_eigenvalues_and_a_sweep_that_crosses_at_the_margin(tmp_path):
    """--plot draws the eigenvalues and the margin's sweep; the sweep's largest real part
    (PI) changes sign between the K_i values around K_i_max and the sampled law's spectral
    radius crosses 1 between the periods around h_max, so the figure and the bisection
    agree. Catches a sweep of another quantity than the margin's, or over other gains."""
    from apfc import plot
    from apfc.analyze.figure import analysis_figure

    for law, key in (("pi", "K_i_max"), (Sampled(NonAdaptive(), 1000.0), "h_max")):
        a = analyze("single_link", law, sweep=True)
        sw, margin = a.sweep, a.margins[key]
        v, metric = np.array(sw["values"]), np.array(sw["metric"]) - sw["bound"]
        below, above = metric[v < 0.9 * margin], metric[(v > 1.1 * margin) & (v < 3 * margin)]
        assert len(below) and len(above) and below[-1] < 0 < above[0], (key, below[-3:], above[:3])
        fig = analysis_figure(a)
        assert len(fig.axes) == 2 and plot.save(fig, tmp_path / f"{key}.png").stat().st_size > 10_000
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "analyze", "--controller", "pi", "--plot",
                          str(tmp_path / "cli.png")], capture_output=True, text=True)
    assert res.returncode == 0 and (tmp_path / "cli.png").stat().st_size > 10_000, res.stderr


# -- margins against simulation ---------------------------------------------------------
# A run from the operating point (its torque held from the start where sampled), nudged:
# its growth rate is the slope of the log of |error| (the largest in each of eight
# windows after the first tenth of the run, fitted by a line); inf where it diverged or
# left the operating point's contact mode.

def _growth(r, error, T):
    edges = np.linspace(T / 10, T, 9)
    peaks = [np.max(error[(r.t >= a) & (r.t < b)]) for a, b in itertools.pairwise(edges)]
    return float(np.polyfit(0.5 * (edges[:-1] + edges[1:]), np.log(peaks), 1)[0])


def _simulated_growth(model, law, T, monkeypatch, sensor=None, nudge=1e-4):
    """The growth rate of |F - F_d| (every component) in a run of ``law`` from its
    operating point with q'_1 nudged. A sampled law holds the operating point's torque from
    the start (monkeypatched: a run starts with none held, so its first sample measures F
    under zero torque, a kick that moves the adaptive law's estimates); an adaptive law
    starts at the estimates held there."""
    from apfc.simulate import SimulationError

    a = analyze(model, law, sensor=sensor, margins=False)
    op = a.operating_point["state"]
    sim = Simulator(model, law, sensor=sensor)
    m, n = sim.model, sim.model.n
    comp = lambda base: [op[c] for c in m.component_names(base)]  # noqa: E731
    inner = law.inner if isinstance(law, Sampled) else law
    if isinstance(inner, Adaptive):
        inner = Adaptive(theta0=_held_estimates(m, op), gamma=inner.gamma, bounds=inner.bounds)
        law = Sampled(inner, law.rate) if isinstance(law, Sampled) else inner
        sim = Simulator(model, law, sensor=sensor)
    if isinstance(law, Sampled):
        held, initial = np.array(comp("tau_held")), Sampled.initial_state
        monkeypatch.setattr(Sampled, "initial_state",
                            lambda self, mdl, i0=0.0: np.concatenate([held, initial(self, mdl, i0)[n:]]))
    q = [op[c] for c in m.coordinates]
    qdot = [nudge] + [0.0] * (n - 1)
    try:
        r = sim.run(T, q0=q if n > 1 else q[0], qdot0=qdot if n > 1 else nudge,
                    int_F_err0=comp("int_F_err") if n > 1 else op["int_F_err"])
    except SimulationError:
        return math.inf
    finally:
        monkeypatch.undo()
    if r.events:  # it left the operating point's contact (a bouncing limit cycle, at low damping)
        return math.inf
    F_d = np.atleast_1d(np.array(sim.F_d, dtype=float))
    error = np.max(np.abs(np.atleast_2d(r.F.T).T.reshape(len(r.t), -1) - F_d), axis=1)
    return _growth(r, error, T)


# name: (model, scenario of the analysis giving the margin, its key, the scenario at a
# value x: (law, sensor), the run's duration at x, stable below the margin)
SENSOR = (1e7, 3.0e4)
MARGINS = {
    "pi-K_i": ("single_link", ("pi", None), "K_i_max", lambda x: (PI(K_i=x), None), lambda x: 40.0, True),
    "sensor-b_s": ("single_link", ("nonadaptive", SENSOR), "b_s_min",
                   lambda x: (NonAdaptive(), (1e7, x)), lambda x: 3.0, False),
    "sensor-K_i": ("single_link", ("nonadaptive", SENSOR), "K_i_max",
                   lambda x: (NonAdaptive(K_i=x), SENSOR), lambda x: 3.0, True),
    "sampled-h": ("single_link", (Sampled(NonAdaptive(), 1000.0), None), "h_max",
                  lambda x: (Sampled(NonAdaptive(), 1.0 / x), None), lambda x: 2000 * x, True),
    "sampled-K_i": ("single_link", (Sampled(NonAdaptive(), 1000.0), None), "K_i_max",
                    lambda x: (Sampled(NonAdaptive(K_i=x), 1000.0), None), lambda x: 2.0, True),
    "sampled-adaptive-h": ("single_link", (Sampled(Adaptive(), 1000.0), None), "h_max",
                           lambda x: (Sampled(Adaptive(), 1.0 / x), None), lambda x: 2000 * x, True),
    "two-link-sampled-h": ("planar_two_link", (Sampled(NonAdaptive(), 1000.0), None), "h_max",
                           lambda x: (Sampled(NonAdaptive(), 1.0 / x), None), lambda x: 2000 * x, True),
    "two-link-sampled-K_i": ("planar_two_link", (Sampled(NonAdaptive(), 1000.0), None), "K_i_max",
                             lambda x: (Sampled(NonAdaptive(K_i=x), 1000.0), None), lambda x: 2.0, True),
}


def _stable_in_simulation(name, x, monkeypatch):
    model, _, _, scenario, duration, _ = MARGINS[name]
    law, sensor = scenario(x)
    return _simulated_growth(model, law, duration(x), monkeypatch, sensor=sensor) < 0


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MARGINS))
def test_every_readme_margin_is_the_threshold_simulation_bisects_to(name, monkeypatch):
    """Each margin docs/tutorials/stability.md quotes, bisected by simulation: from 1.5x either side of the
    prediction (checked to be stable on one side and unstable on the other), runs from
    the operating point, nudged, halve the bracket on a log scale until it is 2 % wide;
    the prediction is within 3 % of its middle (the issue asks 10 %; bisected to 0.5 %,
    each agrees to 0.3 %). A run is stable where the log of its error's envelope falls. Catches any margin
    the linear model gets wrong by more than that (a bisection to the wrong crossing, a
    model of another loop)."""
    model, (law, sensor), key, _, _, below = MARGINS[name]
    predicted = analyze(model, law, sensor=sensor).margins[key]
    lo, hi = predicted / 1.5, predicted * 1.5
    stable_lo, stable_hi = (_stable_in_simulation(name, v, monkeypatch) for v in (lo, hi))
    assert (stable_lo, stable_hi) == ((True, False) if below else (False, True)), (name, predicted)
    while hi / lo > 1.02:
        mid = math.sqrt(lo * hi)
        if _stable_in_simulation(name, mid, monkeypatch) == below:
            lo = mid
        else:
            hi = mid
    threshold = math.sqrt(lo * hi)
    assert abs(predicted / threshold - 1) < 0.03, (name, predicted, threshold)


def test_the_two_link_sampled_margin_holds_in_simulation_on_both_sides(monkeypatch):
    """The n-joint case: the planar two-link arm under the non-adaptive law at 1 kHz has a
    stable one-sample map and a longest stable period of 1.196 ms (836 Hz); runs from its
    operating point, nudged, decay at 0.9 h_max and grow at 1.1 h_max (a slow test bisects
    it). Catches an n-joint map with the joints' coupling left out."""
    a = analyze("planar_two_link", Sampled(NonAdaptive(), 1000.0))
    h = a.margins["h_max"]
    assert a.modes[0]["verdict"] == "stable" and 1.18e-3 < h < 1.21e-3
    assert _stable_in_simulation("two-link-sampled-h", 0.9 * h, monkeypatch)
    assert not _stable_in_simulation("two-link-sampled-h", 1.1 * h, monkeypatch)


@pytest.mark.parametrize("name", ["sensor-K_i", "sampled-adaptive-h"])
def test_the_other_margins_hold_in_simulation_on_both_sides(name, monkeypatch):
    """The margins the tests above do not spot-check next to their value: the sensor's
    K_i_max (1818 at b_s = 3e4 N s/m) and the sampled adaptive law's h_max (5.6 ms): runs
    from the operating point, nudged, decay at 0.9 of the margin and grow at 1.1 (the slow
    test bisects each). Catches a margin of the sensor's loop computed without the sensor,
    and an adaptive map whose estimates are not the ones the run holds."""
    model, (law, sensor), key, _, _, below = MARGINS[name]
    margin = analyze(model, law, sensor=sensor).margins[key]
    assert _stable_in_simulation(name, 0.9 * margin, monkeypatch) == below
    assert _stable_in_simulation(name, 1.1 * margin, monkeypatch) != below


# -- the held run, the sampled verdict, Newton, the margins' story, the outputs (issue 32, 3c) ----

def _analyze_cli(*flags, timeout=300):
    return subprocess.run([sys.executable, "-m", "apfc.cli", "analyze", *flags], capture_output=True, text=True,
                          timeout=timeout, cwd=Path(__file__).resolve().parent.parent)


def test_the_held_run_is_the_scenarios_run_and_a_run_that_diverges_is_said():
    """The adaptive law's estimates are held where the scenario's continuous run ends: that
    run is the scenario as apfc simulate runs it. With --tau-max 300 simulate diverges at
    4.05 s (the saturated transient), and analyze said "marginal" of a converged run that
    dropped the bound; now it says the held run diverged, in one line, exit 1, with no
    table of a point the run never reaches. Catches a held run built without the
    scenario's torque bound."""
    res = _analyze_cli("--controller", "adaptive", "--tau-max", "300")
    assert res.returncode == 1 and res.stderr.count("\n") == 1 and res.stdout == "", (res.stdout, res.stderr)
    assert "held run" in res.stderr and "diverged at t=4.05" in res.stderr, res.stderr


@pytest.mark.parametrize("rate", [None, "1000"])
def test_the_held_run_has_every_setting_of_the_scenario_and_a_budget(rate, monkeypatch, capsys):
    """The held run's Simulator carries every setting simulate's would: rtol, atol, the
    torque bound (a sampled law's as the continuous run's switches), the range stop, the
    sensor, and a wall-time budget (--max-seconds, 600 s by default; it had none, so a
    stalling held run never ended). Catches a setting re-listed by hand and forgotten."""
    from apfc.cli import main
    from apfc.simulate import Simulator as Sim

    seen, run = [], Sim.run

    def spy(self, *args, **kw):
        seen.append({"sampled": isinstance(self.controller, Sampled), "rtol": self.rtol, "atol": self.atol,
                     "tau_max": self.tau_max, "range": self.stop_outside_range, "budget": self.max_seconds,
                     "sensor": None if self.sensor is None else (self.sensor.stiffness, self.sensor.damping)})
        return run(self, *args, **kw)

    monkeypatch.setattr(Sim, "run", spy)
    flags = ["analyze", "--controller", "adaptive", "--tau-max", "2000", "--rtol", "1e-9", "--atol", "1e-10",
             "--stop-outside-range", "--sensor-stiffness", "1e7", "--sensor-damping", "1e5", "--no-margins",
             "--duration", "5"] + (["--rate", rate] if rate else [])
    assert main(flags) == 0, capsys.readouterr().err
    assert seen == [{"sampled": False, "rtol": 1e-9, "atol": 1e-10, "tau_max": 2000.0, "range": True,
                     "budget": 600.0, "sensor": (1e7, 1e5)}]
    seen.clear()
    assert main(flags + ["--max-seconds", "7"]) == 0 and seen[0]["budget"] == 7.0


def test_a_held_run_over_its_budget_is_one_line():
    """A held run longer than --max-seconds stops with one line naming the budget, exit 1,
    as apfc simulate's run does. Catches a held run with no budget."""
    res = _analyze_cli("--controller", "adaptive", "--duration", "400", "--max-seconds", "0.05")
    assert res.returncode == 1 and res.stderr.count("\n") == 1 and res.stdout == "", res.stderr
    assert "held run" in res.stderr and "max_seconds = 0.05 s" in res.stderr, res.stderr


def test_a_spectral_radius_above_one_is_never_stable():
    """PI at 3e8 Hz: the one-sample map's radius is 1 + 5.5e-9 (= exp(1.65 h), the
    continuous loop's +1.65 1/s, which the map resolves to 1e-6 of it); the verdict was
    "stable" (unstable needed 1e-8 above the circle). Now any radius off the circle above
    1 is unstable, and the table says so. Catches a verdict tolerance wider than the
    circle's."""
    a = analyze("single_link", Sampled(PI(), 3e8), margins=False)
    m = a.modes[0]
    assert m["spectral_radius"] > 1 and m["verdict"] == "unstable" and m["stable"] is False
    res = _analyze_cli("--controller", "pi", "--rate", "3e8", "--no-margins")
    assert res.returncode == 0 and "unstable (spectral radius 1.00000001)" in res.stdout, (res.stdout, res.stderr)


def test_a_rate_too_high_to_resolve_the_loop_is_said_with_the_continuous_verdict():
    """PI with K_i = 0.4 (just under its margin: the slowest mode -0.00255 +- 4.99j 1/s) at
    1e9 Hz moves |mu| by 2.6e-12 a sample, inside the circle's round-off tolerance: the map
    called it "marginal". Now a mode the map cannot tell from the circle (|Re lambda| h
    below 1e-10) is refused in one line that names the rate and gives the continuous
    loop's verdict; at 1e6 Hz (2.6e-9) it is resolved, and stable. Catches a verdict
    from round-off."""
    with pytest.raises(AnalysisError, match=r"--rate 1e\+09: .*cannot resolve.*continuous loop.*: stable"):
        analyze("single_link", Sampled(PI(K_i=0.4), 1e9), margins=False)
    m = analyze("single_link", Sampled(PI(K_i=0.4), 1e6), margins=False).modes[0]
    assert m["verdict"] == "stable" and m["spectral_radius"] < 1
    res = _analyze_cli("--controller", "pi", "--K-i", "0.4", "--rate", "1e9")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "cannot resolve" in res.stderr, res.stderr


@pytest.mark.parametrize("law, params", [(NonAdaptive(), {"m_r": 1e9}), (NonAdaptive(K_i=1e-9), None)],
                         ids=["m_r=1e9", "K_i=1e-9"])
def test_a_steady_contact_simulate_settles_on_is_found_where_newton_stalls_at_round_off(law, params):
    """A robot of 1e9 kg (its forces cancel to 1e-6 N of round-off) and K_i = 1e-9 (the
    integral's state moves F by 1e-9 of itself: Newton's steps in it are round-off over
    K_i, 5e-3 each) stall Newton above its step tolerance at the very point simulate
    settles on: analyze said no steady contact exists. Now an iterate whose residual is
    within its round-off floor (the residual's spread under perturbations of a few ulps)
    is the point: q is the simulated run's end to 1e-6 (at 1e9 kg a 40 s run takes 20 s:
    it is the contact angle of the default robot, which F = F_d alone fixes, the 40 s run
    ending within 1e-6 of it), the eigenvalues the non-adaptive
    law's with exact parameters (-K_i to 1e-6 of it, the mechanism's -1 +- 14.1j; at
    K_i = 1e-9 the verdict is marginal, -1e-9 1/s being below the axis tolerance of 1e-10
    of the largest), and the text says the residual was at round-off. Catches a step
    tolerance tighter than the equations' round-off."""
    a = analyze("single_link", law, params=params, margins=False)
    q = analyze("single_link", law, margins=False).operating_point["state"]["q"] if params else \
        float(Simulator("single_link", law).run(40.0).q[-1])
    assert a.operating_point["state"]["q"] == pytest.approx(q, abs=1e-6)
    assert "round-off" in a.operating_point["how"] and abs(a.operating_point["F"]["F"] - 2.0) < 1e-5
    lam = a.eigenvalues()
    assert np.min(np.abs(lam + law.K_i)) < 1e-6 * law.K_i and np.all(lam.real < 0)
    assert a.modes[0]["verdict"] == ("stable" if law.K_i > 1 else "marginal")


def test_newton_failing_is_said_as_such_not_as_no_contact_existing():
    """Where Newton finds no steady contact, the line says Newton's method failed (from how
    many starts, the closest residual), not that no solution exists (a grid of starts
    cannot prove that). Catches the old claim."""
    with pytest.raises(AnalysisError) as info:
        analyze("single_link", "nonadaptive", F_d=1e9, margins=False)
    text = str(info.value)
    assert "Newton's method" in text and "failed" in text and "residual" in text and "have no solution" not in text


def test_the_gain_margin_is_the_stable_interval_around_the_laws_gain_as_the_figure_draws_it():
    """The adaptive law at the estimates its run ends with is stable from K_i = 45 to
    every K_i searched (1e9), unstable below 45: the table said "stable for every value up
    to 1e9" beside a sweep unstable below 45. Now K_i_min is that lower edge (bisected: the
    sweep's measure changes sign there), the table names both edges and what the margins
    mean (local: at this operating point, the others held). The PI law (unstable at its
    K_i = 10) is stable below K_i_max = 0.408 and again from K_i_min = 933, where the
    sweep also crosses. Catches a margin bisected on one side of the law's gain only."""
    for law, lo, hi in (("adaptive", 40.0, 50.5), ("pi", 900.0, 1000.0)):
        a = analyze("single_link", law, sweep=True)
        K = a.margins["K_i_min"]
        assert lo < K < hi, (law, K)
        v, metric = np.array(a.sweep["values"]), np.array(a.sweep["metric"])
        assert np.all(metric[(v < K / 1.05) & (v > K / 4)] > 0) and np.all(metric[(v > K * 1.05) & (v < K * 4)] < 0)
        edges = dict(a.sweep["edges"])  # the finite ones, which the figure marks
        assert edges["K_i_min"] == K and edges.get("K_i_max", math.inf) == a.margins["K_i_max"]
        text = a.table()
        assert f"K_i_min = {K:.6g}" in text and "local" in text and "the others held" in text, text
    assert a.margins["K_i_max"] == pytest.approx(0.408, abs=0.002) and "stable again" in text
    doc = analyze("single_link", "adaptive", margins=True).to_json()
    assert doc["margins"]["K_i_max"] is None and 40 < doc["margins"]["K_i_min"] < 50.5


def test_the_period_margin_and_simulates_rate_note_tell_one_story(tmp_path):
    """The sampled adaptive law at 300 Hz: h K_i = 2.67 > 2, and simulate's note said "the
    sampled integral of F~ is unstable at 300 Hz; raise --rate above 400 Hz", while the
    one-sample map at the steady contact is stable up to h_max = 5.6 ms (179 Hz; a nudged
    run from there decays at -1.3 1/s at 300 Hz), and the non-adaptive law diverges at
    450 Hz (h K_i = 1.78, no note; h_max 1.18 ms, 846 Hz). The note now says it is forward
    Euler on int F~ alone, a rough test, and points to apfc analyze; analyze's h_max line
    says what it is (local, at the operating point) beside that rough test's rate."""
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "simulate", "--controller", "adaptive", "--rate", "300",
                          "--duration", "0.1", "--out", str(tmp_path / "a.csv")], capture_output=True, text=True)
    note = [line for line in res.stderr.splitlines() if "h K_i" in line]
    assert len(note) == 1 and "h K_i = 2.67 > 2" in note[0] and "apfc analyze" in note[0], res.stderr
    assert "is unstable at 300 Hz" not in note[0] and "above 400 Hz" not in note[0], note
    a = analyze("single_link", Sampled(Adaptive(), 300.0))
    assert a.modes[0]["radius_off_circle"] < 1 and 5.4e-3 < a.margins["h_max"] < 5.8e-3
    text = a.table()
    assert "h K_i = 2.67" in text and "forward Euler on int F~ alone" in text and "400 Hz" in text, text


def test_one_path_for_json_and_plot_is_refused_before_any_work(tmp_path):
    """--json X --plot X wrote the JSON and then the figure over it: one output lost, exit
    0. Now the same file (under any spelling) for both is one line naming the flags, exit
    2, before any analysis, and nothing is written. Catches outputs checked one by one."""
    out = tmp_path / "a.png"
    for other in (str(out), str(tmp_path / "." / "a.png")):
        res = _analyze_cli("--controller", "nonadaptive", "--json", str(out), "--plot", other)
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and res.stdout == "", res.stderr
        assert "--json" in res.stderr and "--plot" in res.stderr and not out.exists(), res.stderr


def test_the_figure_is_written_in_the_format_its_suffix_names(tmp_path):
    """--plot a.pdf wrote PNG bytes under a .pdf name; now .pdf is a PDF, .svg an SVG, .png
    a PNG, and a suffix matplotlib cannot write (or none) is one line naming --plot, exit
    2, before any analysis. Catches a format fixed to PNG."""
    magic = {"pdf": b"%PDF", "svg": b"<?xml", "png": b"\x89PNG"}
    for suffix, head in magic.items():
        path = tmp_path / f"a.{suffix}"
        res = _analyze_cli("--controller", "nonadaptive", "--no-margins", "--plot", str(path))
        assert res.returncode == 0 and path.read_bytes()[:len(head)] == head, (suffix, res.stderr)
    for name in ("a.xyz", "noformat"):
        res = _analyze_cli("--controller", "nonadaptive", "--plot", str(tmp_path / name))
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and res.stdout == "", res.stderr
        assert res.stderr.startswith("apfc analyze: error: --plot") and not (tmp_path / name).exists(), res.stderr


def test_apfc_analyze_stays_the_function_beside_the_package_of_its_steps():
    """``apfc.analyze`` (the docs' ``apfc.analyze(...)``) is the function, and the package
    ``apfc.analyze`` re-exports analyze, analyze_simulator, Analysis and AnalysisError,
    even once every module of the package is loaded (in a fresh interpreter, before and
    after ``import apfc``). Catches: apfc/__init__'s ``_Package`` property dropped (the
    import of a step module binds ``apfc.analyze`` to the package), a step module named
    ``analyze`` (rebinding the package's name to that module)."""
    code = ("import importlib, pkgutil, sys\n"
            "pkg = importlib.import_module('apfc.analyze')\n"
            "steps = [importlib.import_module(f'apfc.analyze.{m.name}') for m in pkgutil.iter_modules(pkg.__path__)]\n"
            "import apfc\n"
            "from apfc.analyze import Analysis, AnalysisError, analyze, analyze_simulator\n"
            "print(len(steps), apfc.analyze is analyze is pkg.analyze, callable(apfc.analyze),\n"
            "      sys.modules['apfc.analyze'] is pkg, analyze_simulator is pkg.analyze_simulator)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=Path(__file__).parent.parent)
    assert res.returncode == 0, res.stderr
    count, *checks = res.stdout.split()
    assert int(count) >= 8 and checks == ["True"] * 4, res.stdout


def test_a_margin_search_never_tries_a_value_past_its_floor_or_limit():
    """``largest`` searches by factors of 4 within (floor, limit]: a predicate unstable
    everywhere is asked nothing below the floor (it returned 0 after asking a quarter of
    it), one stable everywhere nothing above the limit. Catches the b_s_min search asking
    for a sensor damping past the sensor's maximum, which refused the whole analysis
    (`apfc analyze --controller pi --rate 1000 --sensor-stiffness 1e5 --sensor-damping 50`
    exited 2: "sensor damping must be ... at most 1e+12, got 3.43597e+12")."""
    from apfc.analyze.margins import largest

    asked = []
    assert largest(lambda x: asked.append(x) or False, 1.0, 1e-3, 1e3) == 0.0
    assert min(asked) >= 1e-3 and asked[-1] == 1e-3, asked
    asked.clear()
    assert largest(lambda x: asked.append(x) or True, 1.0, 1e-3, 1e3) == math.inf
    assert max(asked) <= 1e3 and asked[-1] == 1e3, asked


def test_the_sensor_damping_margin_of_a_sampled_pi_loop_is_found(tmp_path):
    """The reported case, through the command: exit 0 and a b_s_min within the sensor's
    range (0, 1e12] N s/m in its JSON (9.88e11 here: the loop at 1 kHz needs a damping near
    the largest a sensor may have)."""
    out = tmp_path / "a.json"
    assert cli(["analyze", "--controller", "pi", "--rate", "1000", "--sensor-stiffness", "1e5",
                "--sensor-damping", "50", "--json", str(out)]) == 0
    b_s_min = json.loads(out.read_text())["margins"]["b_s_min"]
    assert 0.0 < b_s_min <= 1e12, b_s_min
