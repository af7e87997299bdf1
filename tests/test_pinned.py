"""Behaviour no test pinned (issue 32, 3g): each was changed in a copy and the suite stayed
green. Each test here fails with the change its docstring names (tools/mutate.py holds
each change as a mutant: Q1-Q5)."""

import numpy as np
import pytest

from apfc import Simulator
from apfc.controllers import NonAdaptive, Sampled
from apfc.cvodes import CallFailed
from apfc.hybrid import SimulationError
from apfc.result import Rows


def test_the_saturation_at_t0_is_decided_with_the_force_it_makes():
    """The two-link arm from its start (the mass held against the soft spring) under the
    non-adaptive law with |tau| <= 5 N m: unsaturated, joint 1's law torque is -14.9 N m
    and joint 2's below -5; the force loop couples the joints, so saturating joint 2 moves
    joint 1's torque too, and at t = 0 both are at -5 N m (the switches settled with the
    force the saturated torques make). Every row's torque is within the bound (an event's
    left-limit row to 1e-9) and no switch flips in the first millisecond. Catches (Q1)
    the saturation at t = 0 decided with the unsaturated force only: joint 1 then started
    unsaturated at -14.9 N m and a 'saturate' event followed at t = 1e-6 s."""
    r = Simulator("planar_two_link", "nonadaptive", tau_max=5.0).run(0.1)
    assert r.switch_names[1:] == ("tau_high1", "tau_low1", "tau_high2", "tau_low2")
    assert np.array_equal(r.switches[0, 1:], [0.0, 1.0, 0.0, 1.0]) and np.array_equal(r.tau[0], [-5.0, -5.0])
    assert np.max(np.abs(r.tau)) <= 5.0 * (1 + 1e-9)
    assert r.events and min(e.t for e in r.events) > 1e-3, r.events[:3]


@pytest.mark.parametrize("law, F_d, tau_max", [("pi", "2 + 200*t", 20.0), ("nonadaptive", "2 + 50*t", 40.0)])
def test_a_saturation_driven_by_F_d_of_t_is_located_at_its_bound(law, F_d, tau_max):
    """A continuous law saturating because F_d(t) ramps up (its torque's rate is mostly the
    explicit time derivative of F_d): the run finishes, and at the 'saturate' event the
    law's torque (the event's left-limit row) is at the bound to 1e-10 N m (measured
    3e-13). Catches (Q2) the saturation guard's rate without the explicit derivative in t
    (d tau/dX f only): the Newton step back from the frozen state was then wrong, the
    torque 7e-9 N m past the bound for the PI law, and the non-adaptive run stopped as an
    'unresolved switch ... on neither side within round-off'."""
    r = Simulator("single_link", law, tau_max=tau_max, F_d=F_d).run(0.5)
    sat = [e for e in r.events if e.kind == "saturate"]
    assert r.status == "ok" and sat and sat[0].switch == "tau_high"
    k = int(np.flatnonzero(r.t == sat[0].t)[0])
    assert abs(r.tau[k] - tau_max) < 1e-10 and r.tau[k + 1] == tau_max, r.tau[k] - tau_max


def test_a_failing_interval_is_bisected_to_a_tolerance_relative_to_it(monkeypatch):
    """The mode integrator made to fail past t* = 0.0123456789012 s (any call that
    reaches beyond it raises as CVODES would), output interval 1e-4 s: the run stops with
    'CVODES failed at t=...', at the last time the bisection passed, at most 1e-9 of the
    interval (1e-13 s) before t*. Catches (Q3) the bisection's tolerance made absolute
    (1e-9 s, a hundred thousandth of this interval): the failure was then placed up to
    1e-9 s early."""
    t_star, dt = 0.0123456789012, 1e-4
    sim = Simulator("single_link", NonAdaptive(), dt=dt)
    real = sim.hybrid.mode.advance

    def failing(X, P, t, times, steps=None):
        if times[-1] <= t_star:
            return real(X, P, t, times, steps=steps)
        raise CallFailed('CVODES returned "CV_CONV_FAILURE"', np.zeros((0, len(X))), np.zeros(0))

    monkeypatch.setattr(sim.hybrid.mode, "advance", failing)
    with pytest.raises(SimulationError, match=r"^CVODES failed at t=0\.01234567") as info:
        sim.run(0.02)
    assert 0.0 <= t_star - info.value.t <= 1e-9 * dt, t_star - info.value.t


def test_a_freeze_with_no_guard_fired_takes_the_guard_it_is_on():
    """HybridIntegrator.event on its own: a call froze 1e-13 short of the contact guard
    (the mass moving in, so the guard fired to round-off but not by sign), the paper's PI
    law with |tau| <= 100 N m, so that each saturation guard has a crossing time too, one
    of them negative (ahead) by far more than the round-off horizon: the event is the
    contact, at the freeze to 1e-9 s, its switch on. Catches (Q4) the nearest crossing
    picked without |.|: the guard whose crossing lies furthest ahead was taken, found
    beyond the horizon, and the call integrated again with no event."""
    sim = Simulator("single_link", "pi", tau_max=100.0)
    hyb, model = sim.hybrid, sim.model
    hyb.reset({})
    p, F_d, mode = model.params(), np.array([2.0]), np.zeros(3)
    P = np.concatenate([p, mode, F_d])
    q = np.arcsin(0.9) - 1e-13
    X_f = np.array([q, 0.5, 0.0])  # q, q', int F~: just short of x = L_r - L_m, moving in
    g, rate = hyb.point(1.005, X_f, P)[:2]
    ago = g / rate
    assert g[0] <= 0 and abs(ago[0]) < 1e-12 and np.min(ago[1:]) < -1e-3, (g, rate)  # the case described
    rows, events = Rows(1.0, X_f, mode), []
    t_e, _, new, _, passed = hyb.event(1.0, X_f, np.array([1.01]), np.array([X_f]), 0.005, p, F_d, mode,
                                         rows, events)
    assert [(e.kind, e.switch) for e in events] == [("contact", "delta")] and new[0] == 1.0
    assert abs(t_e - 1.005) < 1e-9 and passed == 0


def test_record_every_keeps_exactly_every_nth_sample():
    """A 3 kHz run of 0.4 s thinned with every_nth_sample(100): the rows kept off the
    events are the two rows of each sample whose index is a multiple of 100 (t = 0, 1/30,
    ..., 11/30: 12 samples) and the last row, none other; every row at an event is kept.
    At 3 kHz most sample times k/rate give t rate just below or above the integer k (at
    1 kHz none of the first 1300 does). Catches (Q5) the sample index taken by floor
    instead of rounding: t rate just below an integer was then read as 'off the grid',
    and those rows were all kept (hundreds more)."""
    rate = 3000.0
    r = Simulator("single_link", Sampled(NonAdaptive(K_i=10.0), rate)).run(0.4)
    keep = r.every_nth_sample(100, rate)
    at_event = np.isin(r.t, [e.t for e in r.events])
    assert np.all(keep[at_event])
    t = r.t[keep & ~at_event]
    assert len(t) == 2 * 12 + 1, len(t)
    assert np.allclose(t[:-1], np.repeat(np.arange(12) / 30, 2), rtol=0, atol=1e-12) and t[-1] == 0.4
