"""Robust adaptation: sigma-modification, projection and a dead zone, against the
gradient law's drift under measurement noise (1 kHz, seeded noise on the measured F)."""

import numpy as np
import pytest

from apfc import Simulator
from apfc.controllers import Adaptive, Sampled
from apfc.simulate import SimulationError
from apfc.step import control_step

NOISY = {"rate": 1000.0, "noise_F": 0.5, "seed": 1}


def _noisy(duration, **robust):
    """The paper's adaptive run at 1 kHz with 0.5 N noise on F: (result, failure time or None)."""
    sim = Simulator("single_link", Sampled(Adaptive(**robust), **NOISY), max_events=3000)
    try:
        return sim.run(duration), None
    except SimulationError as err:
        return err.result, err.t


def _estimate(r, group, times):
    i = r.theta_names.index(group)
    return np.array([r.theta_hat[np.searchsorted(r.t, t), i] for t in times])


def test_noise_makes_the_plain_estimate_drift_until_the_sampled_loop_fails():
    """Without a modification the estimate of d/m climbs under the noise (measured 2.0 at
    6 s, 3.4 at 54 s; the loop's sampled force gain theta_hat_1 m/(d + m J^2) approaches 1)
    and the run diverges before 60 s (measured 58.7 s)."""
    r, failed = _noisy(60.0)
    assert failed is not None and 50.0 < failed < 60.0, failed
    d_m = _estimate(r, "d/m", [10.0, 20.0, 30.0, 40.0, 50.0])
    assert np.all(np.diff(d_m) > 0) and d_m[-1] - d_m[0] > 0.6, d_m


@pytest.mark.parametrize("robust", [{"sigma": 0.1}, {"bounds": {"d/m": (0.0, 3.0)}}], ids=["sigma", "projection"])
def test_sigma_modification_and_projection_bound_the_estimate_under_the_same_noise(robust):
    """The same noise (same seed), 70 s, past the plain law's failure: with sigma = 0.1/s
    the estimate of d/m leaks to about -0.3 and stays there (measured -0.32 at 100 s);
    projected onto [0, 3] it never leaves the interval (the discrete step clips it) and
    rests at its bound. Either way the run completes. A leak of the wrong sign, or a
    projection only in continuous time, fails this."""
    r, failed = _noisy(70.0, **robust)
    assert failed is None, failed
    d_m = r.theta_hat[:, r.theta_names.index("d/m")]
    if "sigma" in robust:
        late = d_m[r.t > 30.0]
        assert np.max(np.abs(late)) < 1.0 and np.ptp(late) < 0.5, (late.min(), late.max())
    else:
        assert d_m.min() >= 0.0 and d_m.max() <= 3.0 and d_m[-1] > 2.9, (d_m.min(), d_m.max())


def test_the_dead_zone_scales_the_update_by_the_integral_force_error():
    """The control step's update of theta_hat with a dead zone of 0.5 N on |K_i int F~|:
    none at 0.4 N, half the plain update at 0.75 N, all of it at 1.5 N (and int F~ is
    still integrated everywhere)."""
    h = 1e-3
    plain, dz = (control_step("single_link", Adaptive(gamma=_paper_gains(), **kw)) for kw in ({}, {"dead_zone": 0.5}))
    args = [0.9, 0.1, 1.5, 2.0, None, h, 1.0]
    for e, share in ((0.4, 0.0), (0.75, 0.5), (1.5, 1.0)):
        xc = np.r_[e / 800.0, np.linspace(0.1, 0.6, 6)]
        args[4] = xc
        a, b = (np.array(f(*args)[1]).ravel() for f in (plain, dz))
        assert a[0] == b[0]  # int F~ advances either way
        assert np.allclose(b[1:] - xc[1:], share * (a[1:] - xc[1:]), rtol=1e-12, atol=1e-15), e


def _paper_gains():
    from apfc.model import load

    return load("single_link").gamma


@pytest.mark.parametrize("robust, settles, final", [
    ({}, 20.66, 1e-9), ({"sigma": 0.1}, 20.66, 1e-9), ({"bounds": {"d/m": (0.0, 3.0)}}, 20.42, 1e-9),
    ({"dead_zone": 0.2}, 20.68, 2e-2)], ids=["plain", "sigma", "projection", "dead-zone"])
def test_what_each_modification_costs_without_noise(robust, settles, final):
    """The paper's continuous adaptive run, 40 s: sigma-modification and projection keep
    its settling (20.66 s; 20.42 s projected) and its final error below 1e-9 N; a 0.2 N
    dead zone leaves a residual error (measured 9.9e-3 N at 40 s: the update stops while
    contact still changes Psi)."""
    r = Simulator("single_link", Adaptive(**robust)).run(40.0)
    assert r.settling_time() == pytest.approx(settles, abs=0.02)
    err = abs(r.F[-1] - r.F_d[-1])
    assert err < final and (err > 1e-3 if robust.get("dead_zone") else True), err


def test_bad_robust_options_are_refused():
    """Negative or non-finite sigma or dead zone, an empty or reversed interval, an
    interval open on both sides, a bound that is not a pair: ValueError naming it."""
    for kw, match in (({"sigma": -0.1}, "sigma"), ({"dead_zone": float("nan")}, "dead_zone"),
                      ({"bounds": {"d/m": (3.0, 1.0)}}, "lo < hi"), ({"bounds": {"d/m": (1.0, 1.0)}}, "lo < hi"),
                      ({"bounds": {"d/m": (None, None)}}, "at least one finite"),
                      ({"bounds": {"d/m": 3.0}}, "a pair")):
        with pytest.raises(ValueError, match=match):
            Adaptive(**kw)


def test_a_bounded_estimate_starts_inside_its_bounds():
    """theta0 outside its interval starts at the nearest bound (here 0 -> 1 for d/m in
    [1, 10]); groups without bounds keep theirs."""
    from apfc.model import load

    model = load("single_link")
    x0 = Adaptive(bounds={"d/m": (1.0, 10.0)}, theta0={"d": 5.0}).initial_state(model)
    assert x0[1 + model.theta_index("d/m")] == 1.0 and x0[1 + model.theta_index("d")] == 5.0


def test_robust_flags_refuse_bad_input_in_one_line(tmp_path):
    """An unknown group, a group bounded twice, an excessive sigma: exit 2 and one line
    naming the flag, from simulate, codegen and bench --control-step alike."""
    import subprocess
    import sys

    base = [sys.executable, "-m", "apfc.cli"]
    cases = [(["simulate", "--controller", "adaptive", "--bound", "d/m=0:3", "--bound", "d/m=1:2", "--out",
               str(tmp_path / "a.csv")], "--bound: 'd/m' is bounded twice"),
             (["simulate", "--controller", "adaptive", "--sigma", "1e300", "--out", str(tmp_path / "b.csv")],
              "--sigma: sigma must be at most"),
             (["codegen", "--controller", "adaptive", "--sigma", "nan", "--out", str(tmp_path)], "--sigma: sigma"),
             (["bench", "--control-step", "--bound", "q=0:1", "--runs", "1"], "--bound: 'q' is not a parameter group")]
    for args, message in cases:
        res = subprocess.run(base + args, capture_output=True, text=True)
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and message in res.stderr, (args, res.stderr)


def test_an_open_bound_is_null_in_the_run_record_and_reruns(tmp_path):
    """--bound "m_r=0:" is written [0.0, null] (JSON has no infinity) and --scenario of that
    record reruns it byte for byte; the record shows no V (the modified law has none)."""
    import json
    import subprocess
    import sys

    out = tmp_path / "b.csv"
    cmd = [sys.executable, "-m", "apfc.cli", "simulate", "--controller", "adaptive", "--bound", "m_r=0:",
           "--duration", "2", "--out", str(out)]
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    text = out.with_suffix(".json").read_text()
    assert json.loads(text)["bounds"] == {"m_r": [0.0, None]} and "Infinity" not in text
    again = tmp_path / "again.csv"
    assert subprocess.run([sys.executable, "-m", "apfc.cli", "simulate", "--scenario", str(out.with_suffix(".json")),
                           "--out", str(again)], capture_output=True).returncode == 0
    assert again.read_bytes() == out.read_bytes() and ",V," not in out.read_text().splitlines()[0]


def test_bad_bounds_in_the_api_are_value_errors():
    """A list instead of a dict, a group named by a number, a bound beyond 1e15."""
    for kw, match in (({"bounds": [(0, 1)]}, "must be a dict"), ({"bounds": {0: (0, 3)}}, "named by a string"),
                      ({"bounds": {"d/m": (1e300, 1e301)}}, "within")):
        with pytest.raises(ValueError, match=match):
            Adaptive(**kw)


def test_the_noisy_10_khz_failure_is_the_sampled_force_loop_and_a_bound_on_d_m_cures_it():
    """At 10 kHz the plain law's estimate of d/m dips to -4.5 around the first contact, so
    the sampled force loop's gain g = theta_hat_1 m/(d + m J^2) stays below -1 for 24 ms:
    484 samples whose |g| multiply to 3e15, which turns 0.01 N of noise into a divergence
    (measured at 2.19 s). Projecting d/m onto [-3.5, 3.5] keeps |g| < 1 at every sample and
    the run goes on (40 s: settles at 20.80 s, docs)."""
    def run(**robust):
        sim = Simulator("single_link", Sampled(Adaptive(**robust), 10000.0, noise_F=0.01, seed=1), max_events=2000)
        try:
            return sim.run(2.4), None
        except SimulationError as err:
            return err.result, err.t

    r, failed = run()
    assert failed is not None and 2.15 < failed < 2.3, failed
    r, failed = run(bounds={"d/m": (-3.5, 3.5)})
    assert failed is None
    d, m = 20.0, 5.0
    g = r.theta_hat[:, r.theta_names.index("d/m")] * m / (d + m * np.cos(r.q) ** 2)
    assert np.max(np.abs(g)) < 1.0
