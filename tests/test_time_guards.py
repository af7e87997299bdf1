"""Guards that depend on t: a continuous torque saturation under a desired force F_d(t).

The saturation's guards are the law's torque against the bound, and the law reads F_d(t),
so they depend on t explicitly, where a contact's depend on q alone. A freeze of the mode
(``apfc.cvodes``) holds X still past a crossing; a guard read at (t, X) could swing back as
t moves on and thaw the state: the crossing was lost, the frozen rows kept with the law's
torque past the bound and every switch off (issue 32: ``apfc simulate --controller pi
--tau-max 20 --F-d '2 + 30*sin(20*t)' --duration 4`` exited 0 with |tau| = 35.9 N m at
t = 3.53 s). The evidence here does not trust the integrator's freezes: the law's torque is
computed again at every row from its state (``law_guard``), and the switches must agree
with its side of the bound.
"""

import dataclasses
import re
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings, strategies as st

from apfc import Result, SimulationError, Simulator
from apfc.controllers import PI, Sampled
from apfc.cvodes import frozen_expression
from apfc.model import builtin_models

REPRO_F_D, REPRO_TAU_MAX = "2 + 30*sin(20*t)", 20.0


def at_rows(sim, r) -> list[tuple]:
    """The loop's (guard, guard rate, ...) at every row of ``r``, from the row's state and
    switches, evaluated afresh (the loop's own expressions at one point, not the
    integrator's freezes)."""
    cols = {"q": r.q, "qdot": r.qdot, "int_F_err": r.int_F_err}
    assert sim.loop.state_names == ["q", "qdot", "int_F_err"], sim.loop.state_names
    X = np.column_stack([cols[n] for n in sim.loop.state_names])
    p, zero = sim.model.params(), np.zeros(sim.model.n)
    return [sim.hybrid.point(t, x, np.concatenate([p, s, zero, sim.hybrid.gains]))
            for t, x, s in zip(r.t, X, r.switches, strict=True)]


def law_guard(sim, r) -> np.ndarray:
    """The saturation guards (tau_law - tau_max, -tau_max - tau_law per component) at every
    row of ``r``."""
    ns = len(sim.model.switches)
    return np.array([out[0][ns:] for out in at_rows(sim, r)])


def landing(sim, r) -> np.ndarray:
    """At every row of ``r``: how far past the bound a located saturation event may land, the
    largest saturation guard rate there times ``apfc.hybrid``'s widest landing step in time,
    1e-12 (1 + t) s (its eta, 1e-15 |rate| (1 + t), grown tenfold up to three times)."""
    ns = len(sim.model.switches)
    rate = np.array([np.max(np.abs(out[1][ns:])) for out in at_rows(sim, r)])
    return rate * 1e-12 * (1.0 + np.abs(r.t))


def left_limits(r) -> np.ndarray:
    """Where ``r``'s rows are an event's left limit (the first of its two rows)."""
    left = np.zeros(len(r.t), bool)
    for e in r.events:
        left[int(np.flatnonzero(r.t == e.t)[0])] = True
    return left


def disagreements(sim, r, tol=1e-9):
    """Rows (not an event's left-limit row, whose switch is the old mode's at the bound)
    where a saturation switch is not on the side of the bound the law's torque is on, by
    more than ``tol`` N m."""
    g = law_guard(sim, r)
    on = r.switches[:, len(sim.model.switches):] > 0.5
    left = left_limits(r)
    bad = ((g > tol) & ~on) | ((g < -tol) & on)
    bad[left] = False
    return np.flatnonzero(bad.any(axis=1))


def before(r, t):
    """``r``'s rows and events before time ``t`` (a refused run's, before the point it
    refused: its last row is that point, where the law may not be defined)."""
    k = int(np.searchsorted(r.t, t))
    arrays = {f: getattr(r, f)[:k] for f in ("t", "q", "qdot", "x", "F", "F_d", "int_F_err", "tau", "switches")}
    return dataclasses.replace(r, **arrays, events=[e for e in r.events if e.t < t])


def milli(lo, hi):
    """Numbers in [lo, hi] to three decimals (no 1e-74: a desired force that small is another
    matter, docs/open-work.md)."""
    return st.floats(lo, hi).map(lambda x: round(x, 3))


def saturation_events(r):
    return [e for e in r.events if e.kind in ("saturate", "desaturate")]


def test_the_reported_run_holds_its_bound_and_locates_every_crossing(tmp_path):
    """The reproduction of issue 32's report, from the command line: exit 0, |tau| <= 20 N m
    at every row (to 1e-9), each saturation switch on exactly where the law's torque,
    computed afresh from the row's state, is past the bound, and the same saturate and
    desaturate events, in order, as a run at rtol 1e-12 on a 1 ms grid (itself checked so),
    times within 1e-6 s (a crossing of the law's torque between two rows is a switch flip,
    which only a located event makes). Catches a crossing of a guard that depends on t lost
    by a freeze that thawed as t moved on (before the fix: |tau| = 35.9 N m at t = 3.53 s,
    97 rows past the bound, 107 with tau_high on that the torque does not justify)."""
    out = tmp_path / "x.csv"
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "simulate", "--controller", "pi", "--tau-max", "20",
                          "--F-d", REPRO_F_D, "--duration", "4", "--out", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    r = Result.from_csv(out)
    assert r.switch_names == ("delta", "tau_high", "tau_low")
    assert np.max(np.abs(r.tau)) <= REPRO_TAU_MAX + 1e-9, (r.t[np.argmax(np.abs(r.tau))], np.max(np.abs(r.tau)))
    sim = Simulator("single_link", "pi", F_d=REPRO_F_D, tau_max=REPRO_TAU_MAX)
    assert list(disagreements(sim, r)) == []
    fine_sim = Simulator("single_link", "pi", F_d=REPRO_F_D, tau_max=REPRO_TAU_MAX, rtol=1e-12, atol=1e-13, dt=1e-3)
    fine = fine_sim.run(4.0)
    assert list(disagreements(fine_sim, fine)) == []
    got, ref = saturation_events(r), saturation_events(fine)
    assert len(ref) >= 20 and {e.switch for e in ref} == {"tau_high", "tau_low"}
    assert [(e.kind, e.switch) for e in got] == [(e.kind, e.switch) for e in ref]
    assert max(abs(a.t - b.t) for a, b in zip(got, ref, strict=True)) < 1e-6


@settings(max_examples=100, deadline=None, derandomize=True, database=None, phases=[Phase.generate],
          suppress_health_check=[HealthCheck.too_slow])
@given(law=st.sampled_from(["pi", "nonadaptive"]), a=milli(-5.0, 10.0), b=milli(0.0, 40.0), w=milli(1.0, 40.0),
       tau_max=milli(5.0, 40.0))
def test_a_saturation_under_a_sine_F_d_holds_its_bound_with_switches_on_the_torques_side(law, a, b, w, tau_max):
    """Random F_d(t) = a + b sin(w t) and bounds (to three decimals), the PI and non-adaptive laws, 2 s: every
    row's torque is within +-tau_max to 1e-9 N m, but an event's left-limit row, where the
    law's own torque lands just past the guard by at most its rate times 1e-12 (1 + t) s
    (``apfc.hybrid``'s landing; 2.3e-7 N m where the torque swings by 2.6e6 N m/s near the
    singular pose, one draw of a = 5.191, b = 33.553, w = 19.593, tau_max = 23.289), and every
    row's switches agree with the side of the bound that the law's own torque, computed
    afresh from the row's state, is on. A run the simulator refuses (the non-adaptive law
    under a pulling F_d swings the link to its singular pose q = pi/2 in some draws) is held
    to the same on the rows it kept. Catches a crossing of the saturation's guard, which
    depends on t through F_d(t), lost by a freeze that thawed as t moved on (before the fix
    the frozen rows were kept with the law's torque past the bound, the switch off)."""
    F_d = f"{a!r} + {b!r}*sin({w!r}*t)"
    sim = Simulator("single_link", law, F_d=F_d, tau_max=tau_max)
    try:
        r = sim.run(2.0)
    except SimulationError as err:
        assert re.match(r"(ill-posed|unresolved switch) at t=", str(err)), str(err)  # noqa: PT017 - may be refused
        r = before(err.result, err.t)
    left = left_limits(r)
    assert np.max(np.abs(r.tau[~left]), initial=0.0) <= tau_max + 1e-9
    excess = np.abs(r.tau[left]) - tau_max
    allowed = landing(sim, r)[left] + 1e-9
    assert np.all(excess <= allowed), (r.t[left][excess > allowed], excess[excess > allowed], allowed[excess > allowed])
    bad = disagreements(sim, r)
    assert len(bad) == 0, (len(bad), r.t[bad[:5]])


def test_only_the_saturation_guards_depend_on_t_and_a_sampled_law_not_at_all():
    """Under F_d(t), on every built-in and every law: the contact guards do not depend on t
    (they read q only: no freeze of theirs can thaw as t moves on), nor does any law's
    singularity; the continuous saturation's guards do (the freeze test reads them at the
    freeze's time, ``apfc.cvodes``); a sampled law's saturation is a clip at its samples,
    so its freeze test has no t in it. Catches a contact guard or a singularity made to
    depend on t (F_d(t) in a model's guard) without the freeze reading it at the freeze's
    time, and a sampled law given the continuous saturation's switches."""
    for name in builtin_models():
        sim0 = Simulator(name, "pi")
        F_d = "2 + 3*sin(5*t)" if sim0.model.n == 1 else ["2 + 3*sin(5*t)"] + ["1 + cos(3*t)"] * (sim0.model.n - 1)
        for law in ("pi", "nonadaptive", "adaptive"):
            lp = Simulator(name, law, F_d=F_d, tau_max=50.0).loop
            out, ns = lp.expressions(), len(lp.model.switches)
            assert not ca.depends_on(out["guard"][:ns], lp.t), (name, law)
            assert not ca.depends_on(out["singularity"], lp.t), (name, law)
            assert all(ca.depends_on(out["guard"][j], lp.t) for j in range(ns, out["guard"].numel())), (name, law)
        lp = Simulator(name, Sampled(PI(), 1000.0, tau_max=50.0), F_d=F_d).loop
        assert lp.switch_names == list(lp.model.switches)
        assert not ca.depends_on(frozen_expression(lp), lp.t), name


def test_a_sampled_law_under_a_sine_F_d_holds_its_bound_at_every_row():
    """The sampled PI law at 1 kHz with |tau| <= 20 N m under the reported F_d(t): its torque
    is clipped at each sample and held, so every row is within the bound exactly. Catches a
    sampled saturation that lets the held torque past the bound."""
    r = Simulator("single_link", Sampled(PI(), 1000.0, tau_max=REPRO_TAU_MAX), F_d=REPRO_F_D).run(1.0)
    assert r.status == "ok" and np.max(np.abs(r.tau)) <= REPRO_TAU_MAX and np.max(np.abs(r.tau)) == REPRO_TAU_MAX


@pytest.mark.parametrize("law", ["pi", "nonadaptive"])
def test_a_t_dependent_freeze_is_read_at_its_own_time(law):
    """The mode integrator on its own, from the reported run's start (at rest, no switch on):
    the first call's freeze (the law's torque reaching 20 N m within its first 40 ms) holds
    to the end of its 32 output times, w growing by the output interval at every one, and
    the frozen state's guard read at t_end - w, the point the event is located from, is past
    the bound. Catches the freeze test reading the saturation guard at the current t: the
    PI state thawed between 0.11 and 0.12 s once F_d(t) fell back (w stopped at 0.0895 s), and the
    non-adaptive freeze, counted at a later t within its crossing step, was read at
    t_end - w short of the bound (by 3.3e-8 N m)."""
    sim = Simulator("single_link", law, F_d=REPRO_F_D, tau_max=REPRO_TAU_MAX)
    hyb = sim.hybrid
    hyb.reset({})
    p = sim.model.params()
    X0 = np.zeros(3)
    mode = np.zeros(3)
    P = np.concatenate([p, mode, np.zeros(1), hyb.gains])
    times = np.arange(1, 33) * 0.01
    Xs, w = hyb.mode.advance(X0, P, 0.0, times)
    frozen = np.flatnonzero(w > 0)
    assert len(frozen) and frozen[-1] == len(times) - 1
    assert np.allclose(np.diff(w[frozen]), 0.01, rtol=0, atol=1e-9), w[frozen]
    g = hyb.point(times[-1] - w[-1], Xs[-1], P)[0]
    assert g[1] > 0, g
