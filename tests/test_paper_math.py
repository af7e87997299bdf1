"""The paper's mathematics along simulated trajectories, and what it reports."""

import itertools
import math

import casadi as ca
import numpy as np
import pytest

from apfc import Adaptive, NonAdaptive, Simulator
from apfc.closed_loop import build

from conftest import PAPER

K_I = 800.0  # the adaptive run's K_i


def mode_intervals(r):
    """Index ranges [a, b) of rows with constant contact mode (event rows split them)."""
    cuts = [0] + [i for i in range(1, len(r.t)) if r.t[i] == r.t[i - 1]] + [len(r.t)]
    return [(a, b) for a, b in itertools.pairwise(cuts) if b - a > 4]


def test_error_model_311_along_adaptive_trajectory(model, adaptive_run):
    """(3.11) with paper note 6, docs/explanation/paper.md: J (F~ + K_i int F~) + Phi theta~ = 0 at every output
    row, with theta* of the current mode. Residual relative to |J F~| + |Phi||theta~|."""
    r = adaptive_run
    p = model.params()
    known = np.array(model.known_values(p))
    n = len(r.t)
    Phi = np.array(model.regressor.map(n)(r.q, r.qdot, r.F, np.tile(known, (n, 1)).T, r.switches.T)).T
    J = p[0] * np.cos(r.q)
    theta_err = r.theta_hat - r.theta_star
    resid = J * (r.F_err + K_I * r.int_F_err) + np.sum(Phi * theta_err, axis=1)
    scale = np.abs(J * r.F_err) + np.abs(J * K_I * r.int_F_err) + np.sum(np.abs(Phi * theta_err), axis=1)
    assert np.max(np.abs(resid) / (scale + 1e-12)) < 1e-9


def test_lyapunov_derivative_is_minus_ki_z_squared(model):
    """(3.14) as an identity of the implemented closed loop: grad V . f = -K_i z^2 at
    random states, in and out of contact (AD of V against the ODE's right-hand side)."""
    ctrl = Adaptive()
    lp = build(model, ctrl)
    V = lp.outputs(lp.t, lp.X, lp.P)[lp.output_names.index("V")]
    Vdot = ca.Function("Vdot", [lp.t, lp.X, lp.P], [ca.jtimes(V, lp.X, lp.rhs)])
    rng = np.random.default_rng(7)
    p = model.params()
    for _ in range(200):
        X = np.concatenate([[rng.uniform(-1.3, 1.3), rng.uniform(-2, 2), rng.uniform(-0.1, 0.1)],
                            rng.uniform(-50, 50, len(model.theta_names))])
        # keep the force loop well posed: d + m J^2 - m theta_hat_(d/m) > 0
        X[3 + model.theta_index("d/m")] = rng.uniform(-5, 3)
        P = np.concatenate([p, [float(rng.integers(0, 2))], [2.0]])
        want = -K_I * X[2] ** 2
        got = float(Vdot(0.0, X, P))
        assert abs(got - want) <= 1e-8 * (1 + abs(want)) + 1e-9 * float(np.abs(X).max()) ** 2


def test_lyapunov_nonincreasing_between_switches(adaptive_run):
    """Along the 40 s adaptive run, V never increases on an interval of constant delta
    (3.14); it does jump at switches, where theta* jumps (paper note 7, docs/explanation/paper.md)."""
    r = adaptive_run
    intervals = mode_intervals(r)
    assert len(intervals) == len(r.events) + 1
    for a, b in intervals:
        V = r.V[a:b]
        assert np.all(np.diff(V) <= 1e-9 * np.abs(V[:-1]) + 1e-12), (r.t[a], r.t[b - 1])
    jumps = [i for i in range(1, len(r.t)) if r.t[i] == r.t[i - 1]]
    assert max(abs(r.V[i] - r.V[i - 1]) for i in jumps) > 1.0


def test_lyapunov_decrease_equals_integral_of_ki_z_squared():
    """(3.14) integrated: on each interval of constant delta, V(b) - V(a) equals
    -K_i * integral of (int F~)^2. A fine output grid (0.1 ms, z varies on a 1/K_i = 1.25 ms
    scale) over the first contact and release makes the trapezoid rule accurate to 1e-3."""
    r = Simulator("single_link", "adaptive", dt=1e-4, rtol=1e-10, atol=1e-12).run(3.0)
    assert [e.kind for e in r.events] == ["contact", "release"]
    for a, b in mode_intervals(r):
        t, z = r.t[a:b], r.int_F_err[a:b]
        decrease = r.V[b - 1] - r.V[a]
        want = -K_I * np.trapezoid(z**2, t)
        assert want < 0
        assert abs(decrease - want) <= 1e-3 * abs(want), (r.t[a], decrease, want)


def test_nonadaptive_force_error_decays_exponentially():
    """(3.4): with the non-adaptive law F~(t) = F~(0) e^(-K_i t) exactly, across contacts.
    int F~(0) = 0.05 makes F~(0) = -K_i * 0.05 != 0. Error scaled as in scipy's tests."""
    K = 2.0
    r = Simulator("single_link", NonAdaptive(K_i=K), rtol=1e-10, atol=1e-12).run(8.0, int_F_err0=0.05)
    assert len(r.events) >= 2  # the law is exercised through contact and release
    exact = (-K * 0.05) * np.exp(-K * r.t)
    e = (r.F_err - exact) / (1e-9 + 1e-7 * np.abs(exact))
    assert np.sqrt(np.mean(e**2)) < 1.0
    assert abs(r.F_err[0] - (-0.1)) < 1e-12


EXACT_CONTACT = math.sqrt(2 * PAPER["m"] * (PAPER["L_r"] - PAPER["L_m"]) / 2.0)


@pytest.mark.parametrize("dt", [0.5, 0.01, 0.001])
@pytest.mark.parametrize("tolerances, bound", [((1e-12, 1e-12), 2e-9), (None, 2.5e-8)], ids=["tight", "defaults"])
def test_contact_located_to_its_documented_accuracy(dt, tolerances, bound):
    """Under the non-adaptive law F = F_d, so from rest the mass reaches the spring at
    sqrt(2 m (L_r - L_m)/F_d) = 2.1213203436 s; located on coarse and fine grids to the
    accuracy docs/explanation/events.md quotes with its tolerances: 1.1e-9 s at rtol =
    atol = 1e-12, 1.5e-8 s at the defaults (rtol 1e-10, atol 1e-11; the claim once said
    1e-8 s without saying at which). Catches an event located to the output grid or to
    the step, and a looser default tolerance."""
    assert abs(EXACT_CONTACT - 2.1213203436) < 1e-10
    kw = {} if tolerances is None else {"rtol": tolerances[0], "atol": tolerances[1]}
    r = Simulator("single_link", "nonadaptive", dt=dt, **kw).run(2.2)
    assert [e.kind for e in r.events] == ["contact"]
    assert abs(r.events[0].t - EXACT_CONTACT) < bound


def test_adaptive_converges(adaptive_run):
    """The paper's claim (fig. 5/6): from q(0) = 0, |F - F_d| < 1e-3 at 40 s and q goes to
    the steady contact angle asin(L_r - L_m + F_d/k)."""
    r = adaptive_run
    assert r.t[-1] == 40.0
    assert abs(r.F[-1] - 2.0) < 1e-3
    q_ref = math.asin(PAPER["L_r"] - PAPER["L_m"] + 2.0 / PAPER["k"])
    assert abs(r.q[-1] - q_ref) < 1e-6
    assert r.delta[-1] == 1.0


def test_adaptive_estimates_do_not_converge_to_theta_star(adaptive_run):
    """READING.md: the theorem gives boundedness only; without persistent excitation
    theta_hat stays far from theta* although F -> F_d."""
    r = adaptive_run
    rel = np.abs(r.theta_hat[-1] - r.theta_star[-1]) / np.abs(r.theta_star[-1])
    assert np.max(rel) > 0.5
    assert np.all(np.isfinite(r.theta_hat)) and np.max(np.abs(r.theta_hat)) < 1e4


def test_pi_fails(pi_run):
    """Section 4.1: PI force control does not achieve F -> F_d. What the simulation shows:
    the force oscillates with growing amplitude after the first contact (2 s by 2 s, up
    to 12 s) and the link turns over (q leaves [-2 pi, 2 pi])."""
    r = pi_run
    amplitude = [np.max(np.abs(r.F_err[(r.t > a) & (r.t <= a + 2)])) for a in (2, 4, 6, 8, 10)]
    assert amplitude[0] > 100.0 and np.all(np.diff(amplitude) > 0), amplitude
    assert np.max(np.abs(r.q)) > 2 * math.pi
    assert r.settling_time() is None


@pytest.mark.slow
def test_the_pi_run_over_40_s_is_the_readmes():
    """docs/getting-started.md, "What the simulation shows": the 40 s PI run at the defaults spins the link
    to |q| of about 3e4 rad with about 5300 contacts, and ends with |F - F_d| between 1e6
    and 1e7 N (measured 33244 rad, 5292 contacts, 2.8e6 N)."""
    r = Simulator("single_link", "pi").run(40.0)
    assert 5000 < sum(e.kind == "contact" for e in r.events) < 5600
    assert 2e4 < np.max(np.abs(r.q)) < 5e4
    assert 1e6 < abs(r.F_err[-1]) < 1e7


def test_the_pi_runs_agree_across_tolerances_until_the_link_spins():
    """docs/getting-started.md: between rtol 1e-8 and 1e-11 the PI runs agree on q to 1.3e-5 rad up to 4 s
    and find the same 212 contacts and releases in the first 10 s."""
    a = Simulator("single_link", "pi", rtol=1e-8, atol=1e-9).run(10.0)
    b = Simulator("single_link", "pi", rtol=1e-11, atol=1e-12).run(10.0)
    assert len(a.events) == len(b.events) == 212
    assert [e.kind for e in a.events] == [e.kind for e in b.events]
    early = a.t <= 4.0
    assert np.max(np.abs(a.q[early] - np.interp(a.t[early], b.t, b.q))) < 2e-5


def test_simulator_is_reusable_and_repeatable(adaptive_run):
    """A Simulator built once gives the same result on every run and after runs with
    other parameters (what sweeps and Monte Carlo studies rely on)."""
    sim = Simulator("single_link", "adaptive")
    a = sim.run(40.0)
    other = sim.run(5.0, params={"k": 1500.0, "m": 4.0})
    b = sim.run(40.0)
    assert other.t[-1] == 5.0 and len(other.events) >= 1
    assert np.array_equal(a.F, b.F) and np.array_equal(a.theta_hat, b.theta_hat)
    assert [e.t for e in a.events] == [e.t for e in b.events] == [e.t for e in adaptive_run.events]


def test_adaptive_run_is_pinned_to_its_measured_numbers(adaptive_run):
    """The paper's adaptive run at the default settings, held to what the docs quote:
    13 contacts and 12 releases, the last contact at 19.180 s, settled at 20.66 s and
    |F - F_d| < 1e-9 N at 40 s (measured 3.3e-12). A change of gains breaks it: swapping
    the gains of b*d*delta/m and d*delta*k/m gives 9 contacts and no settling."""
    r = adaptive_run
    s = r.summary()
    assert (s["contacts"], s["releases"]) == (13, 12)
    assert abs(r.events[-1].t - 19.180) < 0.002 and r.events[-1].kind == "contact"
    assert abs(s["settling_time"] - 20.66) < 0.015
    assert abs(s["final_F_minus_F_d"]) < 1e-9


def _pi_by_hand(T, h=1e-4, K_p=1.0, K_i=10.0, F_d=2.0):
    """PI (4.1) on the paper's link before any contact, written by hand and integrated by
    classical RK4 (no CasADi, no CVODES): {t: (q, F)} every 0.1 s."""
    p = PAPER
    def f(X):
        q, qd, z = X
        J, Jq = p["r"] * math.cos(q), -p["r"] * math.sin(q)
        G = -0.5 * p["m_r"] * p["g"] * p["r"] * math.sin(q)
        rest = p["m"] * Jq * qd * qd  # F = m J q'' + m J' q' (free flight)
        # d q'' + G + J F = K_p (F_d - F) + K_i z, solved with F for q''
        qdd = (K_p * F_d + K_i * z - G - (J + K_p) * rest) / (p["d"] + (J + K_p) * p["m"] * J)
        F = p["m"] * J * qdd + rest
        return np.array([qd, qdd, F_d - F]), F
    X, out = np.zeros(3), {}
    for i in range(1, round(T / h) + 1):
        k1 = f(X)[0]
        k2 = f(X + h / 2 * k1)[0]
        k3 = f(X + h / 2 * k2)[0]
        k4 = f(X + h * k3)[0]
        X = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if i % 1000 == 0:
            out[round(i * h, 6)] = (X[0], f(X)[1])
    return out


def test_pi_agrees_with_an_independent_integration_before_contact(pi_run):
    """PI's first 2 s (the mass reaches the spring at 2.09 s) against the same law written
    by hand and integrated by RK4: q within 1e-7 rad and F within 1e-6 N every 0.1 s
    (measured 2.4e-9 and 8.4e-8). A wrong sign of K_p moves q by 1e-2 rad by then."""
    assert pi_run.events[0].t > 2.0
    for t, (q, F) in _pi_by_hand(2.0).items():
        i = int(np.argmin(np.abs(pi_run.t - t)))
        assert abs(pi_run.t[i] - t) < 1e-12
        assert abs(pi_run.q[i] - q) < 1e-7 and abs(pi_run.F[i] - F) < 1e-6, (t, pi_run.q[i] - q, pi_run.F[i] - F)
