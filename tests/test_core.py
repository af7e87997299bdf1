"""The simulator's core, pinned where each behaviour lives.

Each test names the bug it exists to catch; each was run once against that bug, planted
by hand, and failed. The event machinery (the Newton step back to a crossing, the order of
the two rows at an event, a singular law freezing the mode, the time map of a call's last
interval), the stops (budget, signals), the sampled loop (its row budget, saturation, the
rebuild with default gains), the compliant sensor, robust adaptation and the laws' own
formulas (PI's J^T, the non-adaptive V) are checked against values worked out by hand.
"""

import importlib
import math
import os
import re
import signal

import numpy as np
import pytest

from apfc import Adaptive, NonAdaptive, Simulator, load
from apfc.closed_loop import Sensor, build
from apfc.controllers import PI, Sampled, make
from apfc.cvodes import CallFailed
from apfc.result import Result, Rows
from apfc.simulate import MAX_ROWS, SimulationError, SimulationStopped
from apfc.stops import Stops


def test_a_run_passes_each_output_time_once():
    """The rows are the output grid, each time once, plus two rows per event: 1 + T/dt +
    2 x events, increasing. Under a budget of 20 s (the run takes a tenth of a second),
    and first in this file, so that a loop which stops advancing fails in seconds.
    Catches: output times passed counted one short (the run then never ends)."""
    r = Simulator("single_link", "adaptive", max_seconds=20.0).run(6.0)
    assert len(r.t) == 1 + 600 + 2 * len(r.events) and np.all(np.diff(r.t) >= 0)
    assert len(np.unique(r.t)) == 1 + 600 + len(r.events)


# -- the event: one Newton step back, two rows, the old mode first ----------------------

def test_the_event_is_one_newton_step_back_from_the_frozen_state():
    """From a frozen state past the guard (x = L + 1e-9 m, x' = J q'), the event is at
    t_f - (x - L)/x' with the state moved back by that step along the mode's own
    dynamics, on the new side by round-off only. Catches: the step taken forward (t_f +
    tau, twice as far past the guard), or not taken."""
    sim = Simulator("single_link", "nonadaptive")
    p = sim.model.params()
    L = 1.1 - 0.2  # L_r - L_m: the wall, where x = sin q reaches it
    X_f = np.zeros(sim.loop.nx)
    X_f[0], X_f[1] = math.asin(L + 1e-9), 0.5
    mode, times, w_end = np.zeros(1), np.array([2.0, 2.01]), 0.004
    t_f = times[-1] - w_end
    rows, events = Rows(1.99, X_f, mode), []
    t_e, X_e, new, _, passed = sim.hybrid.event(1.99, X_f, times, np.vstack([X_f, X_f]), w_end, p, 2.0, mode, rows,
                                                events)
    rate = math.cos(X_f[0]) * 0.5  # x' = J q'
    assert t_e == pytest.approx(t_f - 1e-9 / rate, abs=1e-13)  # the step: 4e-9 s
    assert 0 < math.sin(X_e[0]) - L < 1e-14  # just past the guard, on the contact side
    assert [(e.kind, e.t) for e in events] == [("contact", t_e)] and new[0] == 1.0 and passed == 1


def test_the_two_rows_at_an_event_are_the_left_then_the_right_limit():
    """At every event of the paper's adaptive run the two rows share t and the state (q, q',
    int F~, theta_hat, bit for bit); the first has the old switch value and theta* of the
    old mode, the second the new ones, and F jumps there (the passive dynamics change).
    Catches: the rows swapped (new mode first), or the state moved between them."""
    r = Simulator("single_link", "adaptive").run(8.0)
    model = load("single_link")
    p = model.params()
    pairs = [k for k in range(1, len(r.t)) if r.t[k] == r.t[k - 1]]
    assert len(pairs) == len(r.events) >= 4
    for k, e in zip(pairs, r.events, strict=True):
        old, new = (0.0, 1.0) if e.kind == "contact" else (1.0, 0.0)
        assert (r.delta[k - 1], r.delta[k]) == (old, new) and r.t[k] == e.t
        assert np.array_equal(r.q[k - 1], r.q[k]) and np.array_equal(r.qdot[k - 1], r.qdot[k])
        assert np.array_equal(r.theta_hat[k - 1], r.theta_hat[k])
        assert np.array_equal(r.theta_star[k - 1], np.array(model.theta(p, [old])).ravel())
        assert np.array_equal(r.theta_star[k], np.array(model.theta(p, [new])).ravel())
        assert abs(r.F[k] - r.F[k - 1]) > 1e-3


def test_the_first_contact_is_located_to_1e9_s_at_tight_tolerances():
    """Under the non-adaptive law F = F_d, so from rest the mass reaches the wall at
    sqrt(2 m (L_r - L_m)/F_d) exactly; at rtol 1e-12, atol 1e-14 the event is within 1e-9 s
    of it (measured 2.2e-10 s) on output grids of 0.5, 0.01 and 0.001 s."""
    exact = math.sqrt(2 * 5.0 * 0.9 / 2.0)
    for dt in (0.5, 0.01, 0.001):
        r = Simulator("single_link", "nonadaptive", rtol=1e-12, atol=1e-14, dt=dt).run(2.2)
        assert [e.kind for e in r.events] == ["contact"]
        assert abs(r.events[0].t - exact) < 1e-9, (dt, r.events[0].t - exact)


def test_a_singular_law_freezes_the_mode_where_it_becomes_singular():
    """With the wall out of reach (L_r = 3) the link, pulled with F = F_d = m x'', reaches
    x = r = 1 at t = sqrt(2 m r/F_d) = sqrt(5) s, where J = cos q = 0 and the force loop is
    singular: the run stops there with the ill-posed error naming it, at that time. Catches:
    a singular law no longer freezing the mode (the solver then runs into the singularity
    and fails elsewhere, naming a CVODES flag)."""
    with pytest.raises(SimulationError, match=r"ill-posed at t=2\.236\d* s: the force loop determinant") as err:
        Simulator("single_link", "nonadaptive").run(5.0, params={"L_r": 3.0})
    assert err.value.t == pytest.approx(math.sqrt(5.0), abs=1e-6)
    # the rows up to the freeze are kept
    assert err.value.result is not None and err.value.result.t[-1] == pytest.approx(2.23, abs=0.01)


@pytest.mark.parametrize("T", [0.0537, 0.0712, 12.3456])
def test_a_run_ending_off_the_output_grid_is_mapped_to_its_own_times(T):
    """A tracking run F_d(t) = 2 + sin(20 t) under the non-adaptive law has F = F_d(t) at
    every row, the last one too, which ends off the output grid (T not a multiple of dt),
    and no solver failure: the shorter last interval has a CVODES call of its own, since a
    change of speed inside a call is a kink CVODES failed on (CV_ERR_FAILURE, then a
    retry, in every such run). Catches: that interval put back at the end of a regular
    call, or mapped to other times (the state at T would be the one for F_d(T + dt))."""
    r = Simulator("single_link", "nonadaptive", F_d="2 + sin(20*t)").run(T)
    assert r.t[-1] == T and r.t[-2] == pytest.approx(math.floor(T / 0.01) * 0.01)
    assert np.max(np.abs(r.F - (2 + np.sin(20 * r.t)))) < 1e-9
    assert r.stats["solver_failures"] == 0
    sim = Simulator("single_link", "nonadaptive")
    with pytest.raises(ValueError, match="regular output times"):
        sim.hybrid.mode.advance(np.zeros(sim.loop.nx), np.concatenate([sim.model.params(), [0.0], [2.0]]), 0.0,
                          np.array([0.01, 0.02, 0.03, 0.0312]))


def test_a_duration_a_hair_past_the_grid_runs():
    """T = 0.24 s (1 + 5e-10) puts its last output time at T, a hair longer than dt from
    the one before: that interval has a call of its own, like a shorter one. Catches: only
    shorter last intervals given their own call (this run then stopped with 'advance takes
    regular output times')."""
    r = Simulator("single_link", "pi").run(0.24 * (1 + 5e-10))
    assert r.t[-1] == 0.24 * (1 + 5e-10) and len(r.t) == 25 and r.stats["solver_failures"] == 0


def test_an_unconfirmed_freeze_is_integrated_again_once_per_freeze():
    """A call that froze with its frozen state on the mode's side of every guard is
    integrated again once for each such freeze: a second one, at another time, is
    integrated again too (only the same freeze twice is an unresolved switch). Catches:
    one retry per run."""
    sim = Simulator("single_link", "adaptive")
    sim.hybrid.retried = None
    p = sim.model.params()
    X, mode = np.zeros(sim.loop.nx), np.zeros(1)
    rows = Rows(0.0, X, mode)
    for w_end in (0.5, 0.3):
        t, _, _, _, passed = sim.hybrid.event(0.0, X, np.array([1.0]), X[None, :], w_end, p, 2.0, mode, rows, [])
        assert (t, passed) == (0.0, 0)


def test_a_guard_reached_to_round_off_is_crossed_just_ahead():
    """A call that froze 1e-10 m short of the guard (the frozen state on the old side, to
    the solver's resolution) records the contact just ahead, one Newton step forward
    (within the round-off horizon of 1e-6 s), on the new side. Catches: a horizon too small
    to accept it (the freeze would be integrated again as unconfirmed)."""
    sim = Simulator("single_link", "nonadaptive")
    sim.hybrid.retried = None
    p = sim.model.params()
    L = 0.9
    X_f = np.zeros(sim.loop.nx)
    X_f[0], X_f[1] = math.asin(L - 1e-10), 0.5
    mode, times, w_end = np.zeros(1), np.array([2.0, 2.01]), 0.004
    rows, events = Rows(1.99, X_f, mode), []
    t_e, X_e, new, _, _ = sim.hybrid.event(1.99, X_f, times, np.vstack([X_f, X_f]), w_end, p, 2.0, mode, rows, events)
    rate = math.cos(X_f[0]) * 0.5
    assert [e.kind for e in events] == ["contact"] and new[0] == 1.0
    assert t_e == pytest.approx(2.006 + 1e-10 / rate, abs=1e-13) and math.sin(X_e[0]) > L


def test_a_failed_call_hands_back_w_in_seconds():
    """When a call fails after completing output times at which the mode had frozen, the
    w it hands back is in seconds (the integrator's scaled w divided back), as a
    successful call's. Catches: the scaled w handed back from a failed call."""
    sim = Simulator("single_link", "nonadaptive")
    r = sim.run(2.1)
    X = np.array([r.q[-1], r.qdot[-1], r.int_F_err[-1]])
    P = np.concatenate([sim.model.params(), [0.0], [2.0]])
    times = 2.1 + 0.01 * np.arange(1, 5)  # 2.11 ... 2.14 s
    m = sim.hybrid.mode
    Xs, w = m.advance(X, P, 2.1, times)
    assert w[1] == 0 < w[2]  # the contact at 2.1213 s froze the third interval
    real = m._integrator(4)

    class FailsAfterThree:
        args, res, buffer, function = real.args, real.res, real.buffer, real.function

        def __call__(self):
            real()
            self.res[0][:, 3:] = np.nan
            raise RuntimeError('CVode returned "CV_TOO_MUCH_WORK"')

    m._cache[4] = FailsAfterThree()
    with pytest.raises(CallFailed) as failed:
        m.advance(X, P, 2.1, times)
    assert np.array_equal(failed.value.w, w[:3]) and np.array_equal(failed.value.Xs, Xs[:3])


# -- stops: the budget between calls, signals ------------------------------------------

def test_the_time_budget_is_checked_between_solver_calls(monkeypatch):
    """Without the alarm (off the main thread there is none) the wall-time budget still
    stops a run: between two CVODES calls. Catches: the budget checked by the alarm only."""
    monkeypatch.setattr(signal, "setitimer", lambda *args: None)
    with pytest.raises(SimulationStopped, match=re.escape("max_seconds = 0.05 s")) as err:
        Simulator("single_link", "pi", max_seconds=0.05).run(10.0)
    assert err.value.reason == "time budget" and err.value.result.t[-1] < 10.0


def test_a_call_cut_short_by_a_stop_is_not_retried_as_a_solver_failure():
    """A call that fails because a stop came during it (the handler aborts the call) ends
    the run at once as stopped: not counted as a solver failure, not retried. Catches: the
    stop reason not looked at before retrying."""
    sim = Simulator("single_link", "adaptive")
    real, calls = sim.hybrid.mode.advance, []

    def advance(X, P, t, times, steps=None):
        calls.append(t)
        if len(calls) == 2:
            sim._stops.reason = "time budget"
            raise CallFailed("rhs failed: KeyboardInterrupt", np.zeros((0, len(X))), np.zeros(0))
        return real(X, P, t, times, steps)

    sim.hybrid.mode.advance = advance
    with pytest.raises(SimulationStopped) as err:
        sim.run(5.0)
    assert len(calls) == 2 and err.value.result.stats["solver_failures"] == 0


def test_the_first_stop_wins():
    """A second signal does not replace the first one's reason (its clean-up must not be
    broken, nor its exit status changed). Catches: the last signal overriding the first."""
    stops = Stops()
    stops._handler(signal.SIGTERM, None)
    stops._handler(signal.SIGINT, None)
    assert stops.reason == "SIGTERM" and stops.exit_code == 143


def test_a_signal_after_the_runs_last_look_is_handed_back():
    """A SIGTERM that arrives after the run's last look at the stop reason is delivered
    again, to the handler in place before the run, when the run's context ends. Catches:
    such a signal dropped (a study's loop would not know it was asked to stop)."""
    seen = []
    old = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    try:
        with Stops():
            os.kill(os.getpid(), signal.SIGTERM)
            assert seen == []  # held by the run's own handler
        assert seen == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, old)


def test_a_signal_before_a_failure_is_handed_back_too():
    """A SIGTERM that arrives outside a solver call, followed by a failure of the run for
    another cause before it looks at its stop reason, is delivered again when the run
    ends: the caller gets the failure and the signal. Catches: a signal handed back only
    when the run ends without an exception (a study would record 'failed' and go on)."""
    seen = []
    old = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    try:
        sim = Simulator("single_link", "adaptive")

        def advance(X, P, t, times, steps=None):
            os.kill(os.getpid(), signal.SIGTERM)  # outside a call: only recorded
            raise SimulationError("a failure of another cause", t, {})

        sim.hybrid.mode.advance = advance
        with pytest.raises(SimulationError, match="another cause"):
            sim.run(1.0)
        assert seen == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, old)


# -- the sampled loop -------------------------------------------------------------------

def test_a_sampled_run_counts_two_rows_per_sample_against_the_row_budget():
    """A sampled run writes two rows per sample (before and after the update), so its
    budget is duration x rate x 2: 6000 s at 2 kHz is 2.4e7 rows, over the 2e7 limit
    although duration x rate is not. Catches: the factor 2 forgotten (the run would start;
    a time budget stops it within a second here)."""
    T, rate = 6000.0, 2000.0
    assert T * rate < MAX_ROWS < 2 * T * rate
    sim = Simulator("single_link", Sampled(NonAdaptive(), rate), max_seconds=1.0)
    with pytest.raises(ValueError, match=r"two rows per sample\) = 2\.4e\+07 output rows"):
        sim.run(T)


@pytest.mark.parametrize("model,law,dt,T", [
    ("single_link", "adaptive", 1e-4, 20.0),            # 2e5 rows: past the result function's chunk
    ("planar_two_link", "adaptive", 1e-4, 10.0),        # 33 states, 36 outputs
    ("single_link", Sampled(NonAdaptive(), 1000.0), 0.01, 20.0),  # rows one sample at a time
])
def test_the_memory_estimate_holds_a_run_to_it(model, law, dt, T):
    """The peak of Python's and numpy's allocations during a run is within 0.8x to 1.25x
    of the estimate the row check compares with the memory available (``Assembler.memory``).
    Catches: an estimate of state size alone (the old one: 2.9 GB printed for 8 GB used),
    rows kept as one small array each (a sampled run then used 870 bytes a row), the
    result function evaluated over the whole run at once (its buffers grow with it)."""
    import tracemalloc

    sim = Simulator(model, law, dt=dt)
    sim.run(0.1)  # functions built and cached outside the measurement
    tracemalloc.start()
    try:
        r = sim.run(T)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert 0.8 <= peak / sim.assembler.memory(len(r.t)) <= 1.25, (peak, sim.assembler.memory(len(r.t)))


def test_a_run_larger_than_the_memory_available_is_refused_up_front(monkeypatch):
    """A run whose estimated memory is over what the system has free is refused before it
    starts, naming both. Catches: the row limit as the only check (a 2e7-row run of a large
    model would start on a machine with less memory than it needs, and be killed)."""
    simulate = importlib.import_module("apfc.simulate")  # the module (apfc.simulate is also a function)

    monkeypatch.setattr(simulate, "memory_available", lambda: 0.0005)  # 0.5 MB
    sim = Simulator("single_link", "adaptive")
    with pytest.raises(ValueError,
                       match=r"= 4e\+03 output rows \(about 0\.00[0-9]+ GB; 0\.0005 GB of memory available\)"):
        sim.run(40.0)
    monkeypatch.setattr(simulate, "memory_available", lambda: None)  # unknown: the row limit alone
    assert sim.run(1.0).status == "ok"


@pytest.mark.parametrize("law", ["adaptive", "sampled"])
def test_result_columns_do_not_depend_on_how_rows_are_chunked(monkeypatch, law):
    """The rows collected in a first block of 5 and chunks of 7 (a sampled run's pairs of
    rows then straddle chunks) and evaluated by the result function 4 rows at a time, 12 a
    call (a last call of 4 or 8, then the last rows padded to 4), give the same result, bit for
    bit, as one block and calls of 16. Catches: a chunk's offset off by one, a pair of rows
    split wrongly, the padding's rows written out, the rows past the last whole call left
    unevaluated (they were, in a first version: 3 rows of garbage at the end of a long run)."""
    simulate = importlib.import_module("apfc.simulate")  # the module (apfc.simulate is also a function)

    def run():
        if law == "adaptive":
            r = Simulator("single_link", "adaptive").run(3.0)
        else:
            r = Simulator("single_link", Sampled(make("adaptive"), 1000.0)).run(2.503)
        return {k: getattr(r, k) for k in ("t", "q", "qdot", "F", "tau", "V", "switches", "theta_hat",
                                             "theta_star")}
    whole = run()
    assemble = importlib.import_module("apfc.assemble")  # where the result function's blocks are sized
    monkeypatch.setattr(assemble, "RESULT_CHUNK", 12)
    monkeypatch.setattr(assemble, "RESULT_UNROLL", 4)
    monkeypatch.setattr(simulate, "Rows", lambda t, X, mode, capacity=0: Rows(t, X, mode, capacity=5))
    monkeypatch.setattr(Rows, "CHUNK", 7)
    parts = run()
    n = len(whole["t"])
    assert n % 4 and (n // 4 * 4) % 12, n  # a last call of fewer rows and a padded one
    for k in whole:
        assert (whole[k] is None and parts[k] is None) or np.array_equal(whole[k], parts[k], equal_nan=True), k


def test_saturation_is_symmetric():
    """The unsaturated sampled run's torque spans -905 to 87 N m in 5 s; with tau_max = 50
    the held torque reaches both -50 and 50 and never leaves [-50, 50]. Catches: saturation
    from above only."""
    r = Simulator("single_link", Sampled(NonAdaptive(), 1000.0, tau_max=50.0)).run(5.0)
    assert np.min(r.tau) == -50.0 and np.max(r.tau) == 50.0


def test_a_sampled_law_given_default_gains_keeps_its_settings():
    """A sampled adaptive law without all its gains (cartesian_hertz's file gives none) is
    rebuilt with the default gains: rate, noise on F and on q, saturation and seed all
    kept, each in its place. Catches: two of them swapped in the rebuild (noise_F and
    noise_q, say)."""
    sim = Simulator("cartesian_hertz", Sampled(Adaptive(), 500.0, noise_F=0.01, noise_q=0.002, tau_max=300.0,
                                                seed=7))
    c = sim.controller
    assert isinstance(c, Sampled) and sim.default_gains
    assert all(c.inner.gamma[name] == value for name, value in sim.default_gains.items())
    assert (c.rate, c.noise_F, c.noise_q, c.tau_max, c.seed) == (500.0, 0.01, 0.002, 300.0, 7)


# -- the compliant sensor -----------------------------------------------------------------

def test_a_compliant_sensor_starts_relaxed_when_the_link_moves():
    """Started at q0' = 0.5 rad/s, the sensor starts relaxed: x_m = x(q0), x_m' = J q0', so
    F(0) = k_s (x - x_m) + b_s (x' - x_m') = 0. Catches: x_m' = 0 (F(0) = b_s J q0' = 500 N)."""
    r = Simulator("single_link", "nonadaptive", sensor=(1e6, 1000.0)).run(0.05, qdot0=0.5)
    assert r.F[0] == 0.0


@pytest.fixture(scope="module")
def mass_may_vanish(tmp_path_factory):
    """MASS_MAY_VANISH (below) derived into a temporary folder: the module's path."""
    from derive.codegen import write
    from derive.mechfile import load as load_file

    folder = tmp_path_factory.mktemp("mass_may_vanish")
    (folder / "m.toml").write_text(MASS_MAY_VANISH)
    write([load_file(folder / "m.toml")], folder)
    return folder / "mass_may_vanish.py"


def test_a_sensed_mass_must_have_inertia(mass_may_vanish):
    """A mass parameter the file does not declare positive may be set to 0: under the PI
    law (which does not divide by m) the rigid loop runs, but through a compliant sensor the mass's
    acceleration divides by H_p* = m: that run is refused at t = 0 naming it. Catches: the
    guard on the sensed mass removed."""
    path = mass_may_vanish
    assert Simulator(path, "pi").run(0.5, params={"m": 0.0}).t[-1] == 0.5
    with pytest.raises(SimulationError, match=r"t=0 s.*the passive inertia H_p\* \(a sensed mass needs one\)"):
        Simulator(path, "pi", sensor=(1e6, 1000.0)).run(0.5, params={"m": 0.0})


MASS_MAY_VANISH = """
[mechanism]
name = "mass_may_vanish"
description = "A link pressing a mass onto a spring wall; the mass is not declared positive."

[parameters]
known = ["r", "L"]
unknown = ["d", "m", "k"]
positive = ["r", "L", "d", "k"]

[robot]
H = "d"
C = "0"
G = "0"

[kinematics]
x = "r*sin(q)"
q_range = [-1.2, 1.2]

[passive]
H = "m"
C = "0"
G = "delta*k*(x - L)"

[[switch]]
name = "delta"
guard = "x > L"

[defaults]
r = 1.0
L = 0.5
d = 2.0
m = 1.0
k = 1000.0
"""


def test_a_sensor_may_be_undamped():
    """b_s = 0 is a sensor (an undamped spring; the integral laws then need damping
    elsewhere, docs): accepted, negative refused. Catches: zero damping refused."""
    assert Sensor(1e6, 0.0).damping == 0.0
    with pytest.raises(ValueError, match="sensor damping"):
        Sensor(1e6, -1e-9)


# -- robust adaptation, the laws' own formulas -------------------------------------------

def test_the_sigma_leak_pulls_towards_theta_hat_0_also_inside_the_dead_zone():
    """With int F~ = 0 the gradient update is zero and the state is inside any dead zone,
    so theta_hat' = -sigma (theta_hat - theta_hat(0)) exactly. Catches: the leak pulling
    towards 0, and the dead zone switching the leak off with the gradient."""
    model = load("single_link")
    theta0 = {name: 0.5 * (i + 1) for i, name in enumerate(model.theta_names)}
    gamma = dict.fromkeys(model.theta_names, 10.0)
    ctrl = Adaptive(gamma=gamma, theta0=theta0, sigma=0.1, dead_zone=0.5)
    start = np.array(list(theta0.values()))
    offset = np.linspace(-1.0, 2.0, len(start))
    loop = build(model, ctrl, None, None, False)
    X = np.zeros(loop.nx)
    X[3:] = start + offset  # q, q', int F~ (= 0), then theta_hat, no contact
    rhs = np.array(loop.ode(0.0, X, np.concatenate([model.params(), [0.0], [2.0]]))).ravel()
    assert np.allclose(rhs[3:], -0.1 * offset, rtol=1e-12, atol=0)


def test_the_non_adaptive_lyapunov_function_is_half_s_squared():
    """V = s's/2 with s = int F~ (3.13 without the estimate term): a run started at
    int F~(0) = 0.05 has V(0) = 0.00125 and V = s's/2 at every row. Catches: V = s's."""
    r = Simulator("single_link", NonAdaptive(K_i=2.0)).run(1.0, int_F_err0=0.05)
    assert r.V[0] == pytest.approx(0.00125, rel=1e-12)
    s = r.int_F_err if hasattr(r, "int_F_err") else r.columns()["int_F_err"]
    assert np.allclose(r.V, 0.5 * s**2, rtol=1e-12, atol=1e-18)


def test_the_n_joint_pi_law_maps_the_force_error_through_J_transpose():
    """PI for n joints: tau = J^T (K_p F~ + K_i int F~), evaluated by hand at a state of the
    two-link arm with J from its kinematics. Catches: J^T left out (the force error used as
    a joint torque)."""
    model = load("planar_two_link")
    ctrl = PI(K_p=0.3, K_i=2.0)
    sim = Simulator("planar_two_link", ctrl)
    X = np.zeros(sim.loop.nx)
    X[:2], X[4:6] = [0.3, 1.1], [0.02, -0.01]  # q1, q2; int F~ (two components)
    p = model.params()
    P = np.concatenate([p, np.zeros(sim.ns), [4.0, 1.0]])
    out = dict(zip(sim.loop.outputs.name_out(), sim.loop.outputs(0.0, X, P), strict=True))
    F, tau = np.array(out["F"]).ravel(), np.array(out["tau"]).ravel()
    l1, l2 = (p[model.parameters.index(n)] for n in ("l1", "l2"))
    q1, q2 = X[:2]
    J = np.array([[-l1 * math.sin(q1) - l2 * math.sin(q1 + q2), -l2 * math.sin(q1 + q2)],
                  [l1 * math.cos(q1) + l2 * math.cos(q1 + q2), l2 * math.cos(q1 + q2)]])
    expected = J.T @ (0.3 * (np.array([4.0, 1.0]) - F) + 2.0 * X[4:6])
    assert np.allclose(tau, expected, rtol=1e-12, atol=1e-12)


# -- default gains --------------------------------------------------------------------------

def test_the_gain_rule_scales_by_the_rms_of_F_d():
    """apfc.gains' rule, Gamma_i = K_i |theta*_i| / (T_a rms(Psi_i) F_d,rms), recomputed
    here row by row from its own nominal run, for F_d(t) = 2 + 1.5 sin(3 t), whose rms
    (2.26 N) is not its mean (2 N). Catches: the mean |F_d| used for the rms, or rms(Psi)
    taken over another run."""
    from apfc.gains import T_A
    from apfc.simulate import default_gains

    model, F_d = load("single_link"), "2 + 1.5*sin(3*t)"
    gains = default_gains(model, K_i=800.0, F_d=F_d, duration=10.0)
    r = Simulator(model, NonAdaptive(K_i=800.0), F_d=F_d).run(10.0)
    p = model.params()
    known = np.array(model.known_values(p))
    Psi = np.array([np.array(model.psi(r.q[i], r.qdot[i], r.F[i], known, r.switches[i])).ravel()
                    for i in range(len(r.t))])
    rms_psi = np.sqrt(np.mean(Psi**2, axis=0))
    rms_F = np.sqrt(np.mean(r.F_d**2))
    assert abs(rms_F - np.mean(np.abs(r.F_d))) > 0.2
    theta = np.max([np.abs(np.array(model.theta(p, [s])).ravel()) for s in (0.0, 1.0)], axis=0)
    for name, th, ps in zip(model.theta_names, theta, rms_psi, strict=True):
        assert gains[name] == pytest.approx(800.0 * th / (T_A * ps * rms_F), rel=1e-9), name


def test_codegen_computes_default_gains_at_the_set_parameters(tmp_path):
    """`apfc codegen --set` for a model without gains (cartesian_hertz): the gains in
    effect, recorded in the header, are the default rule's at the --set parameters, not at
    the file's defaults (they differ: m enters theta* and the nominal run). Catches: the
    default gains computed at the default parameters."""
    import subprocess
    import sys

    from apfc.simulate import default_gains

    model = load("cartesian_hertz")
    cmd = [sys.executable, "-m", "apfc.cli", "codegen", "--model", "cartesian_hertz", "--controller", "adaptive",
           "--set", "m=2", "--out", str(tmp_path)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    header = next(tmp_path.glob("*_apfc.h")).read_text()
    line = next(ln for ln in header.splitlines() if "Gamma in effect:" in ln)
    written = line.split("Gamma in effect: ", 1)[1].rstrip(".")
    at_set, at_defaults = default_gains(model, params={"m": 2.0}), default_gains(model)
    for name, value in at_set.items():
        assert f"{name}: {value:.17g}" in written, name
    assert any(at_set[n] != pytest.approx(at_defaults[n], rel=1e-6) for n in at_set)


def test_default_gains_fill_only_the_missing_groups_at_the_laws_K_i():
    """cartesian_hertz's file gives no gains: a gain the user gives is kept, the others come
    from the rule at the law's own K_i (under the exact non-adaptive law F = F_d whatever
    K_i, so the rule's gains scale with K_i: a quarter at 200 of those at 800), and a
    diagonal K_i counts by its geometric mean ([100, 400] as 200). Catches: the rule
    overriding a given gain; the rule at K_i = 800 whatever the law's; the arithmetic mean."""
    from apfc.simulate import default_gains

    model = load("cartesian_hertz")
    mine = model.theta_names[0]
    sim = Simulator(model, Adaptive(K_i=200.0, gamma={mine: 123.0}))
    assert sim.controller.gamma[mine] == 123.0 and mine not in sim.default_gains
    at_200, at_800 = default_gains(model, K_i=200.0), default_gains(model, K_i=800.0)
    for name, value in sim.default_gains.items():
        assert value == at_200[name] and at_800[name] == pytest.approx(4 * value, rel=1e-6)
    diagonal = default_gains(model, K_i=[100.0, 400.0])
    assert all(diagonal[n] == pytest.approx(at_200[n], rel=1e-6) for n in at_200)


def test_the_control_step_is_built_at_the_parameters_it_is_given():
    """control_step(..., params) evaluates the law at those parameters: its torque equals
    the law's own at the same signals with m = 7 instead of 5, not the defaults'. Catches:
    the step built at the default parameters."""
    import casadi as ca

    from apfc.controllers.base import Signals
    from apfc.step import control_step

    model, params = load("single_link"), {"m": 7.0}
    q, qdot, F, F_d, z = 0.4, 0.3, 1.5, 2.0, 0.01
    tau = float(control_step(model, "nonadaptive", params)(q, qdot, F, F_d, [z], 1e-3, [1.0])[0])
    default = float(control_step(model, "nonadaptive")(q, qdot, F, F_d, [z], 1e-3, [1.0])[0])
    sig = Signals(t=ca.SX(0), q=ca.SX(q), qdot=ca.SX(qdot), F=ca.SX(F), F_d=ca.SX(F_d), xc=ca.SX(z),
                  p=ca.DM(model.params(params)), s=ca.SX(1.0))
    expected = float(ca.evalf(NonAdaptive().law(model, sig)[0]))
    assert tau == pytest.approx(expected, rel=1e-12) and abs(tau - default) > 1e-3


def test_noise_on_q_is_drawn_with_its_own_deviation():
    """A sampled run with noise on q only (noise_F = 0) differs from the noise-free run,
    and at the first sample the torque's deviation is ten times larger for ten times the
    deviation (same seed: the same standard normal draws). Catches: q's noise drawn with
    noise_F's deviation (here: none at all)."""
    def tau(noise_q):
        return Simulator("single_link", Sampled(NonAdaptive(), 1000.0, noise_q=noise_q, seed=3)).run(0.01).tau

    clean, small, large = tau(0.0), tau(1e-6), tau(1e-5)
    first = 1  # the row after the first sample's update
    d_small, d_large = small[first] - clean[first], large[first] - clean[first]
    assert abs(d_small) > 0 and d_large / d_small == pytest.approx(10.0, rel=1e-3)


def test_a_torque_not_affine_in_the_measured_force_is_refused():
    """The closed loop solves the force/torque loop exactly only for a torque affine in F:
    a law with an F^2 term is refused in one line saying so. Catches: the check removed
    (the loop would be solved as if tau were affine, wrongly)."""
    class Squared(NonAdaptive):
        def law(self, model, sig):
            tau, rate = super().law(model, sig)
            return tau + 1e-3 * sig.F**2, rate

    with pytest.raises(ValueError, match="not affine in the measured force F"):
        Simulator("single_link", Squared())


def test_a_nan_singularity_at_the_start_is_refused(mass_may_vanish):
    """A law that divides by a parameter set to 0 (the non-adaptive law's m) has a NaN
    force-loop determinant at t = 0: refused there as not defined, never integrated.
    Catches: the state check letting a NaN ratio through (only ratios below the threshold
    refused)."""
    with pytest.raises(SimulationError, match=r"ill-posed at t=0 s: .* is not defined \(NaN\)"):
        Simulator(mass_may_vanish, "nonadaptive").run(0.5, params={"m": 0.0})


def test_the_time_budgets_alarm_is_cleared_after_the_run():
    """A run with max_seconds arms an alarm (SIGALRM) for its budget; when the run ends the
    alarm is off, so it cannot fire later in the caller's process. Catches: the timer left
    running."""
    Simulator("single_link", "nonadaptive", max_seconds=30.0).run(0.5)
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


@pytest.mark.slow
def test_a_failing_interval_is_bisected_alike_with_the_probe_budget(monkeypatch):
    """The probes that bisect a failing interval have a tenth of a call's step budget (at
    least 10000): a diverging run (the adaptive law, undamped sensor; its divergence watch
    off, so that the failure is bisected) fails at the same time, with the same message and
    the same rows as with probes of a call's budget, in a sixth of the time (3 s against
    18 s). Catches: a probe budget too small to reach the failure point (the bisection then
    stops short of it)."""
    monkeypatch.setattr(importlib.import_module("apfc.simulate"), "GROWTH", np.inf)

    def run(probe_steps):
        sim = Simulator("single_link", "adaptive", sensor=(1e6, 0.0))
        sim.hybrid.probe_steps = probe_steps or sim.hybrid.mode.max_num_steps
        with pytest.raises(SimulationError) as info:
            sim.run(40.0)
        return str(info.value), info.value.result

    assert Simulator("single_link", "adaptive").hybrid.probe_steps == 10_000
    (fast, r_fast), (full, r_full) = run(10_000), run(0)
    # the time moved from 0.400228736 s to ...735 with issue 32's slide held at its freeze (4335443):
    # a state a rounding error short of the guard is no longer taken, so the steps differ by round-off
    assert fast == full and "CVODES failed at t=0.400228735 s (CV_TOO_MUCH_WORK)" in fast
    assert np.array_equal(r_fast.t, r_full.t) and np.array_equal(r_fast.theta_hat, r_full.theta_hat)


# -- gains as parameters (tunable) ------------------------------------------------------

def _columns(r):
    return [getattr(r, k) for k in ("t", "q", "qdot", "F", "tau", "theta_hat", "int_F_err", "V")
            if getattr(r, k) is not None]


@pytest.mark.parametrize("model,law,gains,fresh,sensor,T", [
    ("single_link", "adaptive", {"K_i": 500.0, "gamma": {"d/m": 3.0}}, lambda: Adaptive(K_i=500.0, gamma={"d/m": 3.0}),
     None, 8.0),
    ("single_link", "pi", {"K_i": 20.0, "K_p": 2.0}, lambda: PI(K_p=2.0, K_i=20.0), None, 4.0),
    ("single_link", "nonadaptive", {"K_i": 300.0}, lambda: NonAdaptive(K_i=300.0), (1e6, 3e4), 3.0),
    ("planar_two_link", "adaptive", {"K_i": (300.0, 200.0)}, None, None, 2.0),
], ids=["adaptive", "pi", "nonadaptive-sensor", "two-link-diagonal"])
def test_a_tunable_simulator_runs_given_gains_to_the_bit_of_a_simulator_built_with_them(model, law, gains, fresh,
                                                                                           sensor, T):
    """One Simulator with its gains as parameters (tunable=True), run with other gains,
    twice (the second run compiled), gives bit for bit the run of a Simulator built with
    those gains as constants (two joints: K_i as a diagonal where the Simulator had a
    number). Catches a gain parameter that is not read (the Simulator's own gains run), a
    gain put in the wrong slot of P, and parameters that change the arithmetic."""
    tun = Simulator(model, law, tunable=True, sensor=sensor)
    if fresh is None:  # the same Gamma as the tunable Simulator's defaults, K_i as given
        gamma = dict(zip(tun.model.theta_names, tun.gains["gamma"], strict=True))
        fresh = lambda: Adaptive(K_i=gains["K_i"], gamma=gamma)  # noqa: E731
    ref = Simulator(model, fresh(), sensor=sensor)
    first, second, want = tun.run(T, gains=gains), tun.run(T, gains=gains), ref.run(T)
    assert len(want.events) >= 1
    for a, b, c in zip(_columns(first), _columns(second), _columns(want), strict=True):
        assert np.array_equal(a, c, equal_nan=True) and np.array_equal(b, c, equal_nan=True)
    default = tun.run(T)  # no gains: the Simulator's own
    assert not np.array_equal(default.F, want.F)


@pytest.mark.parametrize("sim,gains,message", [
    (lambda: Simulator("single_link", "adaptive"), {"K_i": 5.0}, "this Simulator's law has no gains that a run may"),
    (lambda: Simulator("single_link", Sampled(Adaptive(), 1000.0), tunable=True), {"K_i": 5.0},
     "this Simulator's law has no gains"),
    (lambda: Simulator("single_link", "adaptive", tunable=True), {"K_p": 5.0}, "'K_p' is not a gain a run of this"),
    (lambda: Simulator("single_link", "adaptive", tunable=True), {"K_i": -1.0}, "K_i must be positive"),
    (lambda: Simulator("single_link", "adaptive", tunable=True), {"K_i": [1.0, 2.0]}, "K_i must be a number, got"),
    (lambda: Simulator("single_link", "adaptive", tunable=True), {"gamma": {"nope": 1.0}}, "gains: gamma: "),
    (lambda: Simulator("single_link", "adaptive", tunable=True), {"gamma": 3.0}, "gamma must be {group: gain}"),
    (lambda: Simulator("single_link", "pi", tunable=True), {"K_p": float("nan")}, "K_p must be positive"),
])
def test_bad_gains_for_a_run_are_one_line(sim, gains, message):
    """Gains a run cannot take are a one-line ValueError before anything runs: a Simulator
    that is not tunable, a sampled law (its gains are its control step's constants), a
    gain the law has not, a non-positive or non-finite value, the wrong number of
    components, an unknown group. Catches a gain silently ignored or a NaN gain run."""
    with pytest.raises(ValueError, match=re.escape(message)) as info:
        sim().run(1.0, gains=gains)
    assert "\n" not in str(info.value)


# -- torque saturation of a continuous law (tau_max) -------------------------------------

def test_a_continuous_saturation_holds_its_bound_with_located_switches():
    """The paper's PI law with |tau| <= 100 N m, 12 s (unsaturated it reaches -1046 N m):
    the applied torque never leaves [-100, 100] but on an event's left-limit row, located
    just past the guard (by under 1e-9 relative); it saturates at both bounds, each switch a
    located event ('saturate', 'desaturate' of tau_high or tau_low) at which the law's own
    torque (the row before a 'saturate' that no contact's jump of F made) is at the bound
    to 1e-6 N m; a tight reference (rtol 1e-13) has the same events to 1e-6 s. Catches a
    clip inside the right-hand side
    (no events), a switch not located, and a contact's jump of the force that carries the
    law's torque past the bound with the saturation not decided again (the torque reached
    123 N m)."""
    def run(rtol):
        return Simulator("single_link", "pi", tau_max=100.0, rtol=rtol, atol=rtol / 10).run(12.0)

    r, ref = run(1e-10), run(1e-13)
    at_event = np.isin(r.t, [e.t for e in r.events])
    assert np.max(np.abs(r.tau[~at_event])) <= 100.0 and np.max(np.abs(r.tau)) <= 100.0 * (1 + 1e-9)
    assert r.switch_names == ("delta", "tau_high", "tau_low")
    sat = [e for e in r.events if e.kind in ("saturate", "desaturate")]
    assert {e.switch for e in sat if e.kind == "saturate"} == {"tau_high", "tau_low"} and len(sat) >= 10
    jumps = {e.t for e in r.events if e.kind in ("contact", "release")}  # F jumps: the saturation may too
    crossed = [e for e in sat if e.kind == "saturate" and e.t not in jumps]
    assert len(crossed) >= 3 and len(crossed) < len(sat)
    for e in crossed:
        k = int(np.flatnonzero(r.t == e.t)[0])  # the first of the event's two rows
        assert abs(abs(r.tau[k]) - 100.0) < 1e-6 and abs(r.tau[k + 1]) == 100.0, (e, r.tau[k])
    assert [(e.kind, e.switch) for e in r.events] == [(e.kind, e.switch) for e in ref.events]
    assert max(abs(a.t - b.t) for a, b in zip(r.events, ref.events, strict=True)) < 1e-6


def test_tau_max_of_a_continuous_run_from_the_command_line_and_its_bad_values(tmp_path):
    """--tau-max without --rate saturates the continuous law (recorded in the run's JSON,
    its switches columns of the CSV, read back with them); a bad value and a sampled law
    given the continuous saturation are one line each."""
    import json
    import subprocess
    import sys

    out = tmp_path / "sat.csv"
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "simulate", "--controller", "pi", "--tau-max", "100",
                          "--duration", "8", "--out", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert json.loads(out.with_suffix(".json").read_text())["tau_max"] == 100.0
    back = Result.from_csv(out)
    assert back.switch_names == ("delta", "tau_high", "tau_low") and np.max(np.abs(back.tau)) <= 100.0 * (1 + 1e-9)
    assert back.switches.shape == (len(back.t), 3) and np.any(back.switches[:, 1]) and np.any(back.switches[:, 2])
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "simulate", "--controller", "pi", "--tau-max", "0",
                          "--out", str(out)], capture_output=True, text=True)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "tau_max must be positive" in res.stderr
    with pytest.raises(ValueError, match="a sampled law saturates at its samples"):
        Simulator("single_link", Sampled(PI(), 1000.0), tau_max=5.0)
