"""Contact events: none missed, located to the solver's accuracy, independent of every grid.

The reference is exact: under the non-adaptive law F = F_d, so the passive mass bounces on
its spring-damper with a closed-form solution (``exact_events.py``, no ODE solver). The
mechanisms are derived from a template file into a temporary folder, as a user would.
"""

import itertools
import math

import numpy as np
import pytest

from apfc import Simulator

from exact_events import bounce_events

TEMPLATE = """
[mechanism]
name = "{name}"
description = "A {joint} robot pressing a mass onto a linear spring-damper wall at x = L."

[parameters]
known = ["r", "L"]
unknown = ["d", "b_r", "m", "k", "b"]
positive = ["r", "L", "d", "b_r", "m", "k"]   # b may be 0: an undamped wall

[robot]
H = "d"
C = "b_r*qdot"
G = "0"

[kinematics]
x = "{x}"
q_range = [-1.2, 1.2]
joint = "{joint}"

[passive]
H = "m"
C = "delta*b*xdot"
G = "delta*k*(x - L)"

[[switch]]
name = "delta"
guard = "x > L"

[defaults]
r = 1.0
L = 0.5
d = 2.0
b_r = 0.5
m = 1.0
k = 1000.0
b = 1.0
"""
JOINTS = {"revolute": "r*sin(q)", "prismatic": "r*q"}
F_D, L = 2.0, 0.5


@pytest.fixture(scope="module")
def family(tmp_path_factory):
    """The template derived for a revolute and a prismatic joint: {joint: module path}."""
    from derive.codegen import write
    from derive.mechfile import load

    folder = tmp_path_factory.mktemp("family")
    mechs = []
    for joint, x in JOINTS.items():
        path = folder / f"{joint}.toml"
        path.write_text(TEMPLATE.format(name=f"wall_{joint}", joint=joint, x=x))
        mechs.append(load(path))
    write(mechs, folder)
    return {joint: folder / f"wall_{joint}.py" for joint in JOINTS}


def member(contact, zeta):
    """Parameters for contacts of about ``contact`` seconds (pi sqrt(m/k)) with damping
    ratio zeta; lighter masses for shorter contacts keep the penetration resolvable."""
    m = min(1.0, 100 * contact)
    k = m * (math.pi / contact) ** 2
    return {"m": m, "k": k, "b": 2 * zeta * math.sqrt(k * m)}


def exact(p, events=20):
    """The first ``events`` exact events of the member from rest at x = 0, and a horizon
    ending mid-phase after them (bounces below 1e-6 m, which the solver cannot resolve,
    end the list early)."""
    ex, end = bounce_events(p["m"], p["k"], p["b"], F_D, L, 0.0, 12.0, resolvable=1e-6)
    if len(ex) > events:
        end, ex = 0.5 * (ex[events - 1][0] + ex[events][0]), ex[:events]
    return ex, end


@pytest.mark.parametrize("joint", sorted(JOINTS))
@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.3])
@pytest.mark.parametrize("contact", [0.3, 3e-2, 3e-3, 3e-4, 3e-5, 1e-5])
def test_events_match_the_closed_form_at_default_settings(family, joint, zeta, contact):
    """Every contact and release of the exact solution, in order, times to 1e-6 s, at the
    default settings (rtol 1e-10, dt 0.01 s: a 1e-5 s contact lies inside one output
    interval), for contacts from 0.3 s down to 1e-5 s, undamped and damped."""
    p = member(contact, zeta)
    ex, end = exact(p)
    r = Simulator(family[joint], "nonadaptive").run(end, params=p)
    assert [e.kind for e in r.events] == [kind for _, kind in ex]
    assert len(ex) >= 3
    err = max(abs(e.t - t) for e, (t, _) in zip(r.events, ex, strict=True))
    assert err < 1e-6, err


def test_the_family_spans_the_stated_contact_durations():
    """The members really have the contact durations the test names (to 20 %): the
    exact contact phases of the undamped members, from 0.3 s to 1e-5 s."""
    for contact in (0.3, 3e-2, 3e-3, 3e-4, 3e-5, 1e-5):
        ex, _ = exact(member(contact, 0.0))
        durations = [b[0] - a[0] for a, b in itertools.pairwise(ex) if a[1] == "contact"]
        assert durations and all(abs(d / contact - 1) < 0.2 for d in durations), (contact, durations)


def test_paper_events_do_not_depend_on_output_grid_or_step_bound():
    """The paper's adaptive run (25 events in 40 s) with the output interval dt in
    {1, 0.1, 0.01, 0.001} s and the largest CVODES step (the longest interval between
    guard checks) in {1, 0.1, 0.01} s: the same events, times within 1e-6 s, at rtol 1e-11.
    With dt = 1 s a contact and its release (0.22 s apart) often share one output interval."""
    tight = dict(rtol=1e-11, atol=1e-13)
    ref = Simulator("single_link", "adaptive", **tight).run(40.0)
    assert len(ref.events) == 25
    for dt in (1.0, 0.1, 0.01, 0.001):
        for check_step in (1.0, 0.1, 0.01):
            r = Simulator("single_link", "adaptive", dt=dt, check_step=check_step, **tight).run(40.0)
            assert [(e.kind, e.switch) for e in r.events] == [(e.kind, e.switch) for e in ref.events], (dt, check_step)
            err = max(abs(a.t - b.t) for a, b in zip(r.events, ref.events, strict=True))
            assert err < 1e-6, (dt, check_step, err)
            assert len(r.t) == 1 + round(40.0 / dt) + 2 * len(r.events)


def test_event_rows_are_left_and_right_limits_on_the_new_side(model):
    """At each event two rows share t: the old mode, then the new one, with one state
    whose guard is on the new side (so the next mode does not start frozen); between
    events the rows lie on the output grid."""
    r = Simulator("single_link", "nonadaptive").run(6.0)
    i = [k for k in range(1, len(r.t)) if r.t[k] == r.t[k - 1]]
    assert len(i) == len(r.events) == 4
    p = model.params()
    for k, e in zip(i, r.events, strict=True):
        assert r.delta[k - 1] != r.delta[k] and r.q[k - 1] == r.q[k]
        g = float(model.guards(r.q[k], r.qdot[k], p)[0])
        assert (g > 0) == (e.kind == "contact")
    grid = np.delete(r.t, i)[1:]
    grid = grid[~np.isin(grid, [e.t for e in r.events])]
    assert np.allclose(grid, np.round(grid / 0.01) * 0.01, atol=1e-12)


def test_stats_report_cvodes_totals_and_time(monkeypatch):
    """Result.stats sums CVODES' counters over every call and times the calls: each total
    equals the sum of the counters CVODES itself reports after each integrator call
    (read here independently, by wrapping the call), error-test failures included (the
    paper's run has some: a bounce makes CVODES reject steps), Newton iterations cover
    every step attempt, the time inside CVODES is part of the wall time, and a longer run
    takes more steps. Catches: a counter not summed, read from the wrong key, or counted
    twice."""
    from apfc import cvodes

    seen, call = [], cvodes.Buffered.__call__

    def counted(self):
        try:
            call(self)
        finally:
            st = self.buffer.stats()
            if "netfails" in st:  # an integrator call, not a plain function's
                seen.append(st)

    monkeypatch.setattr(cvodes.Buffered, "__call__", counted)
    runs = []
    for duration in (3.0, 10.0):
        seen.clear()
        s = Simulator("single_link", "adaptive").run(duration).stats
        runs.append(s)
        assert s["cvodes_calls"] == len(seen) >= 2 * s["events"] >= 2
        for key, name in (("nsteps", "steps"), ("nfevals", "rhs_evals"), ("netfails", "error_test_failures"),
                          ("nniters", "nonlinear_iterations"), ("nncfails", "convergence_failures")):
            assert s[f"cvodes_{name}"] == sum(int(st[key]) for st in seen), name
        assert s["cvodes_error_test_failures"] > 0 and s["cvodes_rhs_evals"] >= s["cvodes_steps"] > 0
        attempts = s["cvodes_steps"] + s["cvodes_error_test_failures"] + s["cvodes_convergence_failures"]
        assert s["cvodes_nonlinear_iterations"] >= attempts
        assert s["cvodes_jacobian_evals"] > 0 and 0 < s["cvodes_time"] < s["wall_time"]
    assert runs[1]["cvodes_steps"] > runs[0]["cvodes_steps"]


def test_a_freeze_the_state_does_not_confirm_is_integrated_again_then_reported():
    """If a call froze (w > 0) but its frozen state is on the mode's side of every guard (a
    Newton iterate past a guard, or a grazing touch), the rows before the freeze stand and
    the integration is done again from the last of them; if that freezes at the same time
    again, the run stops with a message naming the switch: never continues as if nothing
    happened."""
    from apfc.result import Rows
    from apfc.simulate import SimulationError

    sim = Simulator("single_link", "adaptive")
    sim.hybrid.retried = None
    p = sim.model.params()
    X = np.zeros(sim.loop.nx)  # x = 0: far on the free side of the guard
    mode = np.zeros(1)
    P = np.concatenate([p, mode, [2.0]])
    rows = Rows(0.0, X, mode)
    t, X1, _, P1, passed = sim.hybrid.event(0.0, X, np.array([1.0]), X[None, :], 0.5, p, 2.0, mode, rows, [])
    assert (t, passed) == (0.0, 0) and np.array_equal(X1, X) and np.array_equal(P1, P)
    with pytest.raises(SimulationError, match=r"unresolved switch at t=0\.5 s.*'delta'"):
        sim.hybrid.event(0.0, X, np.array([1.0]), X[None, :], 0.5, p, 2.0, mode, rows, [])


def test_a_run_can_stop_where_q_leaves_the_operating_range():
    """With stop_outside_range the paper's PI run, which turns the link over, stops where q
    reaches the end of single_link's q_range (1.5 rad, at 2.256 s) with an error naming
    the range, the rows up to there kept; the default integrates on (the paper's figure
    needs it), and the adaptive run, which stays inside, is unchanged by the option."""
    from apfc.simulate import SimulationError

    with pytest.raises(SimulationError, match=r"operating range \[-1.5, 1.5\]") as err:
        Simulator("single_link", "pi", stop_outside_range=True).run(10.0)
    assert err.value.t == pytest.approx(2.2559, abs=1e-3) and err.value.state["q"] == pytest.approx(1.5, abs=1e-6)
    assert np.max(np.abs(err.value.result.q)) <= 1.5
    assert np.max(np.abs(Simulator("single_link", "pi").run(10.0).q)) > 1.5
    a = Simulator("single_link", "adaptive", stop_outside_range=True).run(25.0)
    b = Simulator("single_link", "adaptive").run(25.0)
    assert np.array_equal(a.q, b.q) and [e.t for e in a.events] == [e.t for e in b.events]
