"""The simulator's layers, each used and checked alone, without a Simulator: the hybrid
integrator (apfc.hybrid) against closed-form event times, and the sampled loop
(apfc.sampling) against the control step it wraps."""

import numpy as np
import pytest

from apfc import load
from apfc.closed_loop import build
from apfc.controllers import NonAdaptive, Sampled
from apfc.hybrid import HybridIntegrator
from apfc.result import Rows
from apfc.sampling import SampledLoop
from apfc.step import control_step

from test_events import F_D, TEMPLATE, L, exact, member


@pytest.fixture(scope="module")
def wall(tmp_path_factory):
    """The prismatic member of test_events' family: a mass pressed onto a spring-damper."""
    from derive.codegen import write
    from derive.mechfile import load as load_file

    folder = tmp_path_factory.mktemp("wall")
    path = folder / "wall.toml"
    path.write_text(TEMPLATE.format(name="layer_wall", joint="prismatic", x="r*q"))
    (module,) = write([load_file(path)], folder)
    return load(str(module))


@pytest.mark.parametrize("contact, zeta", [(3e-2, 0.05), (3e-4, 0.3)])
def test_the_hybrid_integrator_alone_locates_the_closed_form_events(wall, contact, zeta):
    """The closed loop of the non-adaptive law (F = F_d exactly) driven call by call by
    HybridIntegrator.step over a 0.01 s grid, as a caller of the layer would: the same
    contacts and releases as the closed-form bounce, times to 1e-6 s; two rows at each
    event (old mode, then new) with one state, whose guard x - L is on the new side at
    round-off (1e-12 m); the step passes every output time once. Catches, in the layer
    itself rather than through a Simulator: an event located a Newton step forward
    instead of back (1e-7 m past the wall), its two rows swapped."""
    params = member(contact, zeta)
    ex, end = exact(params)
    lp = build(wall, NonAdaptive())
    hybrid = HybridIntegrator(lp, wall, 1e-10, 1e-11, None, 100_000, False, 0.01)
    stats = {}
    hybrid.reset(stats)
    p, F_d = wall.params(params), np.array([F_D])
    params_r = wall.defaults["r"]
    X = np.concatenate([[0.0, 0.0], NonAdaptive().initial_state(wall)])
    mode = (hybrid.point(0.0, X, np.concatenate([p, [0.0], F_d]))[0] > 0).astype(float)
    P = np.concatenate([p, mode, F_d])
    grid = np.arange(1, int(np.floor(end / 0.01 + 1e-9)) + 1) * 0.01  # multiples of dt, and the end
    grid = np.append(grid, end) if end - grid[-1] > 1e-9 * end else np.append(grid[:-1], end)
    rows, events, t, k = Rows(0.0, X, mode), [], 0.0, 0
    while k < len(grid):
        t, X, k, mode, P = hybrid.step(t, X, k, mode, P, p, F_d, grid, rows, events)
    assert [e.kind for e in events] == [kind for _, kind in ex] and len(ex) >= 3
    assert max(abs(e.t - t_ex) for e, (t_ex, _) in zip(events, ex, strict=True)) < 1e-6
    ts, Xs, S = rows.arrays()
    for e in events:
        i = np.nonzero(ts == e.t)[0]
        assert len(i) == 2 and S[i[0], 0] != S[i[1], 0] and np.array_equal(Xs[i[0]], Xs[i[1]])
        assert S[i[1], 0] == (1.0 if e.kind == "contact" else 0.0)
        g = params_r * Xs[i[0], 0] - L  # the guard x - L by hand (x = r q): on the new side, at round-off
        assert (g > 0) == (e.kind == "contact") and abs(g) < 1e-12, (e, g)
    on_grid = np.setdiff1d(ts[1:], [e.t for e in events])
    assert np.array_equal(on_grid, grid) and stats["solver_failures"] == 0 and t == end


def test_the_hybrid_integrator_alone_counts_a_failed_call(wall, monkeypatch):
    """A CVODES call that fails in a HybridIntegrator used alone, reset without a run's
    stops (as the test above uses it): the failure is counted and raised as CallFailed,
    for the caller to retry. Catches the layer reading the stop reason of the stops it was
    not given: an AttributeError on None instead (mypy found it)."""
    from apfc.cvodes import CallFailed

    hybrid = HybridIntegrator(build(wall, NonAdaptive()), wall, 1e-10, 1e-11, None, 100_000, False, 0.01)
    stats = {}
    hybrid.reset(stats)

    def failing(*args, **kw):
        raise CallFailed("the CVODES call failed", np.zeros((0, 3)), np.zeros(0))

    monkeypatch.setattr(hybrid.mode, "advance", failing)
    X = np.concatenate([[0.0, 0.0], NonAdaptive().initial_state(wall)])
    P = np.concatenate([wall.params(), [0.0], [F_D]])
    with pytest.raises(CallFailed, match="the CVODES call failed"):
        hybrid._call(X, P, 0.0, np.array([0.01]), None)
    assert stats["solver_failures"] == 1


def test_the_sampled_loop_alone_holds_the_saturated_step_with_seeded_noise():
    """SampledLoop.sample at a state: the torque held is the control step's at the
    measured force plus the law's seeded noise (the first draw of default_rng(seed)),
    saturated to +-tau_max; the law's next state is the step's; the plant states are
    untouched; samples and saturated samples are counted; for a torque of either sign.
    Catches, in the layer itself: the noise of q applied to F, a saturation from above
    only, a wrong hold index."""
    model = load("single_link")
    p, s, F_d = model.params(), np.array([0.0]), np.array([2.0])
    for z in (-2.0, 2.0):  # a negative and a positive torque (about -98 and 102 N m)
        for tau_max, saturated in ((1e6, False), (5.0, True)):
            law = Sampled(NonAdaptive(K_i=50.0), 1000.0, noise_F=0.1, tau_max=tau_max, seed=4)
            lp = build(model, law)
            hybrid = HybridIntegrator(lp, model, 1e-10, 1e-11, None, 100_000, False, 1e-3, one_interval=True)
            loop = SampledLoop(model, law, lp, lp.plant_states, hybrid)
            stats = {}
            loop.reset(stats)
            X = np.array([0.0, 0.0, 0.0, z])  # q, q', the held torque, int F~
            P = np.concatenate([p, s, F_d])
            out = dict(zip(lp.output_names, lp.outputs(0.0, X, P), strict=True))
            F = float(out["F"]) + np.random.default_rng(4).normal(0.0, 0.1, 1)[0]
            tau, xc_next = (float(v) for v in control_step(model, law.inner)(X[0], X[1], F, F_d, X[3:], 1e-3, s))
            assert abs(tau) > 50.0 and np.sign(tau) == np.sign(z)
            got = loop.sample(0.0, X, P, s)
            assert got[2] == (np.sign(tau) * tau_max if saturated else tau) and got[3] == xc_next
            assert np.array_equal(got[:2], X[:2])
            assert stats == ({"saturated_samples": 1, "samples": 1} if saturated else {"samples": 1})
