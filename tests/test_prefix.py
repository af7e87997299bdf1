"""A run's result and its cost do not depend on the duration asked.

A run of duration T1 gives the rows and events of a run of T2 > T1 up to T1, to the
solver's accuracy, and costs about as many CVODES steps per simulated second. The runs are
not bit-identical: a CVODES call ends where its output grid does (its last output time is
reached exactly, not interpolated), and the event of a call that froze is dated from the
end of the call, so the shorter run restarts CVODES at other times and states. A missed or
extra event, another mode or a run that stops fails the comparison by orders of magnitude.

The property is checked over random scenarios (hypothesis, derandomized: the same cases on
every machine): a built-in of one or two joints, the adaptive or non-adaptive law, K_i,
the adaptation gains, the output interval and both durations, at the default tolerances,
each run under a bound on its steps per simulated second. Hand-picked cases cover what no
random scenario does: PI, mechanisms derived here (a link pressing a mass onto a two-stage
wall, two springs engaging one after the other, switches known to the controller and
unknown to it, at a force in the second stage and at the force where the mass comes to
rest on the second spring's threshold), sampled laws (bit for bit) and a compliant sensor,
at rtol 1e-12: there the comparison allows what the solver itself does not resolve,
measured against rtol 1e-13 over those runs: event times up to 1.3e-8 s, q 1.2e-8 rad,
q' 4e-7 rad/s. Resting on a threshold is where the duration once decided whether a run
finished: the state froze and thawed by round-off at every step, CVODES took 100000 steps
per output interval there, and whether a call reached that interval depended on how long
the run was.
"""

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from apfc import Adaptive, NonAdaptive, Simulator
from apfc.controllers import Sampled
from apfc.cvodes import CallFailed
from apfc.simulate import SimulationError

TWO_STAGE = """
[mechanism]
name = "{name}"
description = "A link pressing a mass onto a two-stage wall: a spring at L1, a stiffer one from L2 on."

[parameters]
known = ["r", "g", "L1", "L2"]
unknown = ["d", "m_r", "m", "b1", "k1", "b2", "k2"]

[robot]
H = "d"
C = "0"
G = "-m_r*g*r*sin(q)/2"

[kinematics]
x = "r*sin(q)"
q_range = [-1.5, 1.5]

[passive]
H = "m"
C = "b1*d1*xdot + b2*d2*xdot"
G = "k1*d1*(x - L1) + k2*d2*(x - L2)"

[[switch]]
name = "d1"
guard = "x > L1"
known = {known}

[[switch]]
name = "d2"
guard = "x > L2"
known = {known}

[defaults]
r = 1.0
g = 9.81
d = 20.0
m_r = 20.0
m = 5.0
b1 = 10.0
k1 = 1000.0
b2 = 10.0
k2 = 5000.0
L1 = 0.9
L2 = 0.902
"""
# At F_d = k1 (L2 - L1) = 2 N the mass comes to rest exactly where the second spring begins.
F_REST = 2.0
TIGHT = dict(rtol=1e-12, atol=1e-14)
EVENT_TOL = 2e-8   # s, at TIGHT (the solver's own error: up to 1.3e-8 s, see above)
STATE_TOL = {"q": 2e-8, "qdot": 1e-6}  # rad, rad/s (likewise: 1.2e-8, 4e-7)
@pytest.fixture(scope="module")
def walls(tmp_path_factory):
    """The two-stage wall derived with known and with unknown switches: {kind: module path}."""
    from derive.codegen import write
    from derive.mechfile import load

    folder = tmp_path_factory.mktemp("two_stage")
    mechs = []
    for kind, known in (("known", "true"), ("unknown", "false")):
        path = folder / f"{kind}.toml"
        path.write_text(TWO_STAGE.format(name=f"two_stage_{kind}", known=known))
        mechs.append(load(path))
    write(mechs, folder)
    return {kind: folder / f"two_stage_{kind}.py" for kind in ("known", "unknown")}


def _theta_law(path, K_i=5.0):
    """The adaptive law started at theta* of the starting mode (no spring engaged; with
    known switches theta* is the same in every mode), with the paper's kind of gains (1000
    for a group that contains a spring, 10 for the others)."""
    from apfc import load

    model = load(path)
    theta = np.array(model.theta(model.params(), [0.0, 0.0])).ravel()
    theta0 = dict(zip(model.theta_names, map(float, theta), strict=True))
    gamma = {name: 1000.0 if "k1" in name or "k2" in name else 10.0 for name in model.theta_names}
    return Adaptive(K_i=K_i, gamma=gamma, theta0=theta0)


def assert_prefix(short, long, T1):
    """``short`` (duration T1) is ``long`` up to T1, to the solver's accuracy."""
    e1 = [(e.kind, e.switch) for e in short.events]
    e2 = [(e.kind, e.switch) for e in long.events if e.t <= T1]
    assert e1 == e2, (len(e1), len(e2))
    # the longer run's events after T1 have no partner: zip stops at the shorter's
    dt = max((abs(a.t - b.t) for a, b in zip(short.events, long.events, strict=False)), default=0.0)
    assert dt < EVENT_TOL, dt
    n = len(short.t)
    assert np.allclose(short.t, long.t[:n], rtol=0, atol=EVENT_TOL)
    for name, tol in STATE_TOL.items():
        err = np.max(np.abs(getattr(short, name) - getattr(long, name)[:n]))
        assert err < tol, (name, err)


def steps_per_second(r):
    return r.stats["cvodes_steps"] / r.t[-1]


# -- resting on a guard: the hybrid integrator alone -------------------------------------

def _near_the_threshold(walls, below):
    """A Simulator of the two-stage wall and a state at rest ``below`` the second spring's
    threshold (x = L2 - below, q' = 0, in the mode with only the first spring engaged),
    where the non-adaptive law holds F = F_d = k1 (L2 - L1): the mass settles towards the
    threshold, overshooting it by a little less than ``below``."""
    sim = Simulator(walls["known"], NonAdaptive(K_i=5.0), max_num_steps=5000)
    X = np.zeros(sim.loop.nx)
    X[0] = math.asin(0.902 - below)  # r = 1: x = L2 - below
    P = np.concatenate([sim.model.params(), [1.0, 0.0], [F_REST]])
    return sim, X, P


@pytest.mark.parametrize("below", [1e-12, 1e-10])
@pytest.mark.parametrize("n", [16, 256, 4096])
def test_a_state_settling_onto_a_guard_costs_few_steps_per_call(walls, n, below):
    """From rest 1e-12 m or 1e-10 m below a guard, settling onto it (round-off decides its
    side from step to step), a call of n output times succeeds in a few dozen steps,
    whatever n, and freezes just past the guard (within the solver's resolution): the freeze is not error-controlled
    through w. (With w's kink error-controlled, this call failed after 11 or 12 output
    times with 5000 steps in the next; with the default step limit, 100000 steps.)"""
    sim, X, P = _near_the_threshold(walls, below)
    m = sim.hybrid.mode
    m.reset_totals()
    Xs, w = m.advance(X, P, 0.0, 0.01 * np.arange(1, n + 1))
    assert m.totals["steps"] < 100, m.totals
    assert w[-1] > 0
    g = sim.hybrid.point(0.0, Xs[-1], P)[0]
    assert 0 < g[1] < 2e-10 and g[0] > 0  # within twice the resolution rtol |x| + atol = 1e-10 m


def test_a_run_that_comes_to_rest_on_a_threshold_finishes_at_any_duration(walls):
    """The non-adaptive law at F_d = k1 (L2 - L1) brings the mass to rest on the second
    spring's threshold: the 40 s run finishes (it ground at 31 s before: CV_TOO_MUCH_WORK,
    retried in halves, minutes per call), without a solver failure, at about the 20 s run's
    cost per simulated second, and gives the 20 s run's events and rows up to 20 s. At rest
    on the threshold the state crosses it at the solver's resolution (|x - L2| ~ 1e-11 m),
    which the event list records as such."""
    sim = Simulator(walls["known"], NonAdaptive(K_i=5.0), max_seconds=120, **TIGHT)
    short, long = sim.run(20.0, F_d=F_REST), sim.run(40.0, F_d=F_REST)
    assert_prefix(short, long, 20.0)
    assert short.stats["solver_failures"] == long.stats["solver_failures"] == 0
    assert steps_per_second(long) < 1.5 * steps_per_second(short)
    late = long.t > 38.0
    assert np.max(np.abs(long.x[late] - 0.902)) < 1e-9


def test_the_adaptive_law_with_known_switches_comes_to_rest_on_the_threshold(walls):
    """The adaptive law with known switches, gains given, started at theta*: 20 s and 40 s
    runs agree up to 20 s and the 40 s run costs about twice the 20 s one in steps (before,
    it stopped progressing at 31.28 s until its time budget)."""
    sim = Simulator(walls["known"], _theta_law(walls["known"]), max_seconds=120)
    short, long = sim.run(20.0, F_d=F_REST), sim.run(40.0, F_d=F_REST)
    assert [(e.kind, e.switch) for e in short.events] == [(e.kind, e.switch) for e in long.events if e.t <= 20.0]
    assert long.stats["solver_failures"] == 0
    assert long.stats["cvodes_steps"] < 3.0 * short.stats["cvodes_steps"]


# -- moving into a guard: a slide along it, held ------------------------------------------

def test_the_adaptive_run_at_K_i_500_of_59_s_is_the_58_s_run_at_its_cost():
    """`apfc simulate --controller adaptive --K-i 500 --duration 59` (issue 32, 3b): the 59 s
    run is the 58 s run up to 58 s (events and rows, to the default tolerances' accuracy)
    at about its cost in CVODES steps, and says it held a slide. Before, the call after the
    contact at 18.1508 s froze at the release at 18.4511 s with its accepted state a rounding
    error short of the guard (g = +2.2e-16, the contact's side) and the link moving into it:
    every later step froze and thawed within its Newton iteration, CVODES crept along the
    guard at 1.4e6 steps per simulated second, under the first attempt's budget, and the run
    stopped at 18.16 s on its time budget (the 58 s run: 19493 steps, 0.2 s). Catches a slide
    that no budget cuts short, and a remedy that records no event or another one."""
    sim = Simulator("single_link", Adaptive(K_i=500.0), jit=False, max_seconds=10.0)
    short, long = sim.run(58.0), sim.run(59.0)
    assert long.status == "ok", long.message
    assert not _stored_platform() or (long.stats["slides_held"] >= 1 and short.stats["slides_held"] == 0)
    assert long.stats["cvodes_steps"] < 2.0 * short.stats["cvodes_steps"], long.stats["cvodes_steps"]
    assert_prefix_at_defaults(short, long, 58.0)


def _stored_platform() -> bool:
    """Whether this is the platform tests/digests.json was stored on: where a slide happens
    is round-off's choice, so a test can say it happened only there."""
    import json

    from test_digests import STORE, platform_id

    return json.loads(STORE.read_text())["platform"] == platform_id()


def test_a_slide_at_an_output_interval_of_1_ms_is_cut_at_its_cost():
    """The adaptive run at K_i = 1042.66 with dt = 1 ms (found by a random search of
    durations and K_i): the call from 18.995 s freezes at a release and slides along the
    guard. Before, at 20000 steps an interval (2e7 per simulated second at 1 ms) nothing cut
    it: the run stopped at 18.995 s on a 100 s budget after 9.4e5 steps. Now the first
    attempt's budget (500 steps an interval) cuts it, the freeze is handed on, and the 30 s
    run gives the events and rows of the run at dt = 10 ms, which does not slide (events
    within 1e-6 s, measured 4.5e-9; q and q' at the common output times), at about its
    cost. Catches a first attempt's budget that does not scale with the output interval."""
    K_i = {"K_i": 1042.663863699021}
    fine = Simulator("single_link", "adaptive", dt=0.001, tunable=True, jit=False, max_seconds=10.0)
    coarse = Simulator("single_link", "adaptive", dt=0.01, tunable=True, jit=False, max_seconds=10.0)
    a, b = fine.run(30.0, gains=K_i), coarse.run(30.0, gains=K_i)
    assert a.status == "ok", a.message
    assert not _stored_platform() or a.stats["slides_held"] >= 1
    assert a.stats["cvodes_steps"] < 2.0 * b.stats["cvodes_steps"]
    assert [(e.kind, e.switch) for e in a.events] == [(e.kind, e.switch) for e in b.events]
    assert max(abs(x.t - y.t) for x, y in zip(a.events, b.events, strict=True)) < DEFAULT_EVENT_TOL

    def every_10_ms(r):  # {k: row} of the output rows at k x 10 ms
        k = np.round(r.t / 0.01)
        rows = np.nonzero(np.abs(r.t - 0.01 * k) < 1e-9)[0]
        return dict(zip(k[rows].astype(int), rows, strict=True))

    ra, rb = every_10_ms(a), every_10_ms(b)
    common = sorted(set(ra) & set(rb))
    assert len(common) == 3001
    for name, tol in DEFAULT_STATE_TOL.items():
        x, y = getattr(a, name), getattr(b, name)
        assert max(abs(x[ra[k]] - y[rb[k]]) for k in common) < tol, name


def test_the_papers_runs_never_reach_the_slide_remedy():
    """The paper's runs (those of tests/test_digests.py) never fail a first attempt, so
    never integrate an interval with the freeze that holds: their rows are today's
    integrator's, bit for bit (their digests). Catches a first attempt's budget that a
    paper run reaches (100 steps an interval fails it: PI takes up to 292 in an interval at
    dt = 0.01 s, python tests/test_prefix.py --budgets) and a remedy taken on a path that has
    not failed."""
    from test_digests import CVODES_ONLY, RUNS

    for name, (law, duration) in sorted(RUNS.items()):
        sim = Simulator("single_link", law())
        if name in CVODES_ONLY:
            sim.sampler.fast = False
        r = sim.run(duration)
        assert r.stats["solver_failures"] == 0 and r.stats["slides_held"] == 0, (name, r.stats)


def test_a_freeze_held_short_of_a_guard_at_rest_is_not_an_event(walls):
    """At rest 1e-12 m below the second spring's threshold (issue 22's case), the freeze
    that holds stops a rounding error short of the guard (g = -3e-13 m, rate 1e-11 m/s: the
    crossing 0.03 s ahead, not within round-off): that is no crossing, and the remedy
    hands the interval back (None) to today's integrator, whose freeze thaws there and
    crosses at the solver's resolution. Catches a remedy that takes any held freeze for
    an event (it would record a contact the state has not made)."""
    from apfc.cvodes import ModeIntegrator

    sim, X, P = _near_the_threshold(walls, 1e-12)
    times, mode = 0.01 * np.arange(1, 17), np.array([1.0, 0.0])
    plain = sim.hybrid.mode
    held = ModeIntegrator(sim.loop, plain.rtol, plain.atol, plain.max_step, plain.max_num_steps, hold=True)
    Xs, w = held.advance(X, P, 0.0, times)
    g = sim.hybrid.point(times[-1] - w[-1], Xs[-1], P)[0]
    assert w[-1] > 0 and -1e-10 < g[1] < 0  # held, short of the guard
    sim.hybrid.reset({})
    assert sim.hybrid.holder.interval(X, P, 0.0, times, mode, None, None, sim.hybrid.point) is None


# -- a failed call keeps what it completed ------------------------------------------------

def test_a_failed_call_hands_back_the_output_times_it_completed():
    """A CVODES call that fails (here: a step limit of 50 per interval, too few to close in
    on the paper's first contact at 2.1213 s) raises CallFailed with the output times it
    completed before the failure, bit for bit those of a call that does not fail."""
    ok = Simulator("single_link", "nonadaptive")
    tight = Simulator("single_link", "nonadaptive", max_num_steps=50)
    P = np.concatenate([ok.model.params(), [0.0], [2.0]])
    Xs, _ = ok.hybrid.mode.advance(np.zeros(ok.loop.nx), P, 0.0, 0.01 * np.arange(1, 129))
    Xs, _ = ok.hybrid.mode.advance(Xs[-1], P, 1.28, 1.28 + 0.01 * np.arange(1, 65))
    X, times = Xs[-1], 1.92 + 0.01 * np.arange(1, 33)
    Xs, w = ok.hybrid.mode.advance(X, P, 1.92, times)
    assert w[-1] > 0  # the call froze at the contact
    with pytest.raises(CallFailed) as failed:
        tight.hybrid.mode.advance(X, P, 1.92, times)
    k = len(failed.value.Xs)
    assert k == 20  # 1.93 ... 2.12 s: the interval of the contact failed
    assert np.array_equal(failed.value.Xs, Xs[:k]) and np.array_equal(failed.value.w, w[:k])


def _failing_once(sim, at, frozen):
    """Make sim's first CVODES call that passes time ``at`` fail there, after completing the
    output times before it (with w > 0 in the last of them if ``frozen``). Returns the list
    of calls made, as (start time, number of output times)."""
    real = sim.hybrid.mode.advance
    calls, state = [], {"failed": False}

    def advance(X, P, t, times, steps=None):
        calls.append((t, len(times)))
        Xs, w = real(X, P, t, times, steps)
        if not state["failed"] and times[-1] > at:
            state["failed"] = True
            k = int(np.searchsorted(times, at))
            w = w.copy()
            if frozen:
                w[k - 1] = 0.5 * (times[k - 1] - times[k - 2])
            raise CallFailed("CVode returned \"CV_TOO_MUCH_WORK\"", Xs[:k], w[:k])
        return Xs, w

    sim.hybrid.mode.advance = advance
    return calls


def test_after_a_failed_call_only_its_failing_interval_is_integrated_again():
    """A call that failed after completing some output times is not integrated again from
    its start (nor retried in halves): the run goes on from the last completed time with the
    failing interval alone, and ends as the run without a failure does (rows to the
    solver's accuracy, the same events)."""
    ref = Simulator("single_link", "nonadaptive").run(5.0)
    sim = Simulator("single_link", "nonadaptive")
    calls = _failing_once(sim, 1.005, frozen=False)
    r = sim.run(5.0)
    i = next(i for i, (t, n) in enumerate(calls) if n > 1)
    assert calls[i] == (0.0, 256) and calls[i + 1] == (pytest.approx(1.0), 1)
    assert r.stats["solver_failures"] == 1
    assert [e.kind for e in r.events] == [e.kind for e in ref.events]
    assert max(abs(a.t - b.t) for a, b in zip(r.events, ref.events, strict=True)) < 1e-6
    assert len(r.t) == len(ref.t)


def test_a_call_that_froze_before_it_failed_hands_its_event_on():
    """A call that froze at a guard and failed later (a frozen interval cut short) is not
    integrated again: the event is handled from its last completed output time."""
    sim = Simulator("single_link", "nonadaptive")
    handled = []
    real_event = sim.hybrid.event

    def event(t, X, times, Xs, w_end, *args):
        handled.append((times[-1], w_end))
        return real_event(t, X, times, Xs, w_end, *args)

    sim.hybrid.event = event
    calls = _failing_once(sim, 2.205, frozen=True)
    r = sim.run(3.0)
    assert handled[0] == (pytest.approx(2.2), pytest.approx(0.005))
    i = next(i for i, (t, n) in enumerate(calls) if t < 2.2 < t + 0.01 * n)
    assert calls[i + 1][0] > calls[i][0]  # the next call starts at the event, not again at the start
    assert r.stats["solver_failures"] == 1


# -- the prefix property over random scenarios ----------------------------------------------
# Measured over the default test's 150 scenarios (re-measure: python tests/test_prefix.py
# --measure; --wide for the slow test's 150): 42 to 7.6e3 CVODES steps per simulated second
# (median 560; the slow test's: 46 to 8.2e3), the shorter run's event times within 3.6e-8 s
# of the longer one's, q within 4.4e-8 and q' within 6.9e-7 (the slow test's: 2.7e-9, 4.8e-9,
# 9.7e-8). A call sliding along a guard (its state frozen and thawed at every step) takes
# 1.4e6 steps per simulated second. The bound is 2.4 times the worst measured cost; the
# tolerances are the accuracy the default tolerances promise for an event time (1e-6 s) and
# 20 and 14 times the worst q and q' measured.
STEPS_PER_SECOND = 20_000
DEFAULT_EVENT_TOL = 1e-6  # s: what the default tolerances promise for an event time
DEFAULT_STATE_TOL = {"q": 1e-6, "qdot": 1e-5}  # rad or m, rad/s or m/s
GRIDS = (0.002, 0.01, 0.05)
POOL = ("single_link", "prismatic_hunt_crossley", "cartesian_hertz")  # the last with two joints
WIDE_POOL = POOL + ("planar_two_link", "cubic_spring", "slotted_lever", "crank_slider")
_SIMULATORS: dict = {}
_MEASURED = None  # a list while ``--measure`` runs: (steps per second, event, q, q' differences) per scenario


def _tunable(model, law, dt):
    """One Simulator per (model, law, dt), its gains set per run (``tunable``: the same
    bits as a Simulator built with them); never compiled (compiled or not, the same bits)."""
    key = (model, law, dt)
    if key not in _SIMULATORS:
        _SIMULATORS[key] = Simulator(model, law, dt=dt, tunable=True, jit=False, max_seconds=30.0)
    return _SIMULATORS[key]


@st.composite
def scenarios(draw, pool):
    """(model, law, dt, gains, factor, T1, T2): a random built-in, law, output interval,
    K_i, a common factor on every adaptation gain (None for the non-adaptive law) and two
    durations, neither a multiple of dt as a rule."""
    model = draw(st.sampled_from(pool))
    law = draw(st.sampled_from(("adaptive", "nonadaptive")))
    dt = draw(st.sampled_from(GRIDS))
    gains = {"K_i": draw(st.floats(200.0, 2000.0))}
    factor = draw(st.floats(0.25, 4.0)) if law == "adaptive" else None
    T1 = draw(st.floats(0.5, 30.0))
    T2 = T1 + draw(st.floats(0.5, 30.0))
    return model, law, dt, gains, factor, T1, T2


def _run(sim, T, gains):
    try:
        return sim.run(T, gains=gains, progress=False)
    except SimulationError as err:  # a failure or a stop: its partial result, status and message
        return err.result


def assert_prefix_at_defaults(short, long, T1):
    """``short`` (duration T1, default tolerances) is ``long`` up to T1: the same events
    (kind, switch), times within DEFAULT_EVENT_TOL, and the same rows but the last (the
    short run's row at T1, off the longer run's grid) within DEFAULT_STATE_TOL."""
    e1 = [(e.kind, e.switch) for e in short.events]
    e2 = [(e.kind, e.switch) for e in long.events if e.t <= T1]
    assert e1 == e2, (e1[:5], e2[:5], len(e1), len(e2))
    # the longer run's events after T1 have no partner: zip stops at the shorter's
    dt = max((abs(a.t - b.t) for a, b in zip(short.events, long.events, strict=False)), default=0.0)
    assert dt < DEFAULT_EVENT_TOL, dt
    n = len(short.t) - 1
    assert len(long.t) > n
    assert np.allclose(short.t[:n], long.t[:n], rtol=0, atol=DEFAULT_EVENT_TOL)
    for name, tol in DEFAULT_STATE_TOL.items():
        err = np.max(np.abs(getattr(short, name)[:n] - getattr(long, name)[:n]), initial=0.0)
        assert err < tol, (name, err)


def _check_scenario(model, law, dt, gains, factor, T1, T2):
    sim = _tunable(model, law, dt)
    if factor is not None:
        gains = {**gains, "gamma": {k: v * factor for k, v in sim.controller.gains(sim.model).items()}}
    short, long = _run(sim, T1, gains), _run(sim, T2, gains)
    if _MEASURED is not None:
        k = len(short.t) - 1
        _MEASURED.append([max(r.stats["cvodes_steps"] / r.t[-1] for r in (short, long)),
                          max((abs(a.t - b.t) for a, b in zip(short.events, long.events, strict=False)), default=0.0),
                          np.max(np.abs(short.q[:k] - long.q[:k]), initial=0.0),
                          np.max(np.abs(short.qdot[:k] - long.qdot[:k]), initial=0.0)])
    for r, T in ((short, T1), (long, T2)):
        assert r.stats["cvodes_steps"] < STEPS_PER_SECOND * r.t[-1], (T, r.t[-1], r.stats["cvodes_steps"])
    assert long.status == "ok" or long.message.startswith(("diverged", "CVODES failed", "ill-posed")), long.message
    if long.status != "ok" and long.t[-1] <= T1:  # it ended before T1: the shorter run ends there too
        assert short.status == long.status and short.t[-1] == long.t[-1], (short.message, long.message)
        (what, at), (what2, at2) = (re.match(r"(.*?) at t=(\S+) s", r.message).groups() for r in (short, long))
        assert what == what2 and abs(float(at) - float(at2)) < DEFAULT_EVENT_TOL, (short.message, long.message)
        return
    assert short.status == "ok", short.message
    assert_prefix_at_defaults(short, long, T1)


@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(scenarios(POOL))
def test_a_run_is_a_prefix_of_a_longer_one_at_a_bounded_cost(case):
    """Random scenarios (a built-in of one or two joints, the adaptive or non-adaptive law,
    K_i and the adaptation gains, the output interval, two durations): each run costs fewer
    than STEPS_PER_SECOND CVODES steps per simulated second (measured: at most 7.6e3), and
    the shorter run is the longer one up to its end (events, rows; to the default
    tolerances' accuracy), or both fail alike before its end. Catches a run whose result
    depends on its duration (an event dated off by 1e-6 of the frozen rest of its call
    fails it), a run that grinds (a step bound of 2e-5 s fails it) and a run that stops."""
    _check_scenario(*case)


@pytest.mark.slow
@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(scenarios(WIDE_POOL))
def test_a_run_is_a_prefix_of_a_longer_one_at_a_bounded_cost_over_the_built_ins(case):
    """The property above over seven built-ins and 150 scenarios."""
    _check_scenario(*case)


# -- hand-picked: what no random scenario covers ------------------------------------------
# a law outside the random pool (PI, which turns the link over), the two-stage walls derived
# here (switches known to the controller and unknown to it, two springs engaging in turn, at
# rest on a threshold), sampled laws (one CVODES call per sample: bit for bit) and the
# compliant sensor, all at rtol 1e-12.
FAST = [
    ("single_link", "pi", {}, 3.0),
    ("known", "nonadaptive5", {"F_d": 5.0}, 6.0),
    ("unknown", "nonadaptive5", {"F_d": 5.0}, 6.0),
    ("single_link", "sampled", {}, 1.0),
]
SLOW = [
    ("single_link", "pi", {}, 6.0),
    ("known", "adaptive_theta", {"F_d": F_REST}, 20.0),
    ("unknown", "nonadaptive5", {"F_d": F_REST}, 20.0),
    ("known", "sampled_nonadaptive", {"F_d": 5.0}, 4.0),
    ("single_link", "sensor", {}, 5.0),
]


def _simulator(walls, model, law):
    model = walls.get(model, model)
    if law == "nonadaptive5":
        return Simulator(model, NonAdaptive(K_i=5.0), **TIGHT)
    if law == "adaptive_theta":
        return Simulator(model, _theta_law(model), **TIGHT)
    if law == "sampled":
        return Simulator(model, Sampled(Adaptive(K_i=800.0), 1000.0), **TIGHT)
    if law == "sampled_nonadaptive":
        return Simulator(model, Sampled(NonAdaptive(K_i=5.0), 1000.0), **TIGHT)
    if law == "sensor":
        return Simulator(model, NonAdaptive(K_i=5.0), sensor=(1e6, 1000.0), **TIGHT)
    return Simulator(model, law, **TIGHT)


def _check(walls, model, law, kw, T1):
    sim = _simulator(walls, model, law)
    short, long = sim.run(T1, **kw), sim.run(2 * T1, **kw)
    assert_prefix(short, long, T1)
    if law.startswith("sampled"):  # one CVODES call per sample: the same calls, bit for bit
        n = len(short.t)
        assert np.array_equal(short.q, long.q[:n]) and short.stats["cvodes_steps"] <= long.stats["cvodes_steps"]


@pytest.mark.parametrize("model,law,kw,T1", FAST, ids=[f"{m}-{c}" for m, c, _, _ in FAST])
def test_a_shorter_run_is_a_prefix_of_a_longer_one(walls, model, law, kw, T1):
    """Runs of T1 and 2 T1 of the hand-picked cases: the same events up to T1 (kind, switch,
    times within 2e-8 s at rtol 1e-12) and the same rows to the solver's accuracy; a sampled
    run, one CVODES call per sample either way, is bit-identical."""
    _check(walls, model, law, kw, T1)


@pytest.mark.slow
@pytest.mark.parametrize("model,law,kw,T1", SLOW, ids=[f"{m}-{c}" for m, c, _, _ in SLOW])
def test_a_shorter_run_is_a_prefix_of_a_longer_one_for_the_whole_family(walls, model, law, kw, T1):
    """The hand-picked cases over longer horizons, at rest on a threshold and with the sensor."""
    _check(walls, model, law, kw, T1)



def _measure(test):
    """Print the cost and the prefix differences over the scenarios ``test`` draws (the
    same ones: a derandomized test draws by its own name)."""
    global _MEASURED  # noqa: PLW0603 - the script's --measure switches the recording on
    _MEASURED = []
    test()
    cost, event, q, qdot = np.array(_MEASURED).T
    print(f"{len(cost)} scenarios: steps per simulated second {cost.min():.0f} to {cost.max():.0f} (median "
          f"{np.median(cost):.0f}); worst differences: event times {event.max():.2g} s, q {q.max():.2g}, "
          f"q' {qdot.max():.2g}")


def _budgets():
    """Print, for each of the paper's runs, the least first-attempt budget (CVODES steps an
    output interval) at which it fails no first attempt, and the budget it is given."""
    from test_digests import CVODES_ONLY, RUNS

    for name, (law, duration) in sorted(RUNS.items()):
        sim = Simulator("single_link", law())
        if name in CVODES_ONLY:
            sim.sampler.fast = False
        given = min(sim.hybrid.first_steps, sim.hybrid.slide_base)

        def fails(budget, sim=sim, duration=duration):
            sim.hybrid.first_steps = budget
            return sim.run(duration, progress=False).stats["solver_failures"] > 0

        lo, hi = 1, given  # fails at lo, not at hi
        assert fails(lo) and not fails(hi), name
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if fails(mid) else (lo, mid)
        print(f"{name} (dt = {sim.dt:g} s): at least {hi} steps an interval; given {given}")


if __name__ == "__main__":
    import sys

    if sys.argv[1:] == ["--budgets"]:
        _budgets()
        sys.exit()
    if sys.argv[1:] not in (["--measure"], ["--measure", "--wide"]):
        sys.exit("usage: python tests/test_prefix.py --measure [--wide] | --budgets")
    _measure(test_a_run_is_a_prefix_of_a_longer_one_at_a_bounded_cost_over_the_built_ins if "--wide" in sys.argv
             else test_a_run_is_a_prefix_of_a_longer_one_at_a_bounded_cost)
