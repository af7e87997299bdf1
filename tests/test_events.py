"""The Hermite tools that locate crossings between solver outputs."""

import numpy as np

from apfc import events as ev


def test_suspect_is_exact_superset_of_dense_sampling():
    """The analytic check (ends and derivative roots of the cubic) flags every interval
    whose interpolant a 2001-point sampling finds on the other side: it cannot miss a
    crossing-and-return that sampling would see."""
    rng = np.random.default_rng(0)
    u = np.linspace(0, 1, 2001)[:, None, None]
    for _ in range(2000):
        g, r = rng.normal(size=(1, 6)), 3 * rng.normal(size=(1, 6))
        h, mode = np.full(5, 0.7), np.array([float(rng.integers(0, 2))])
        analytic = ev.suspect_intervals(g, r, h, mode)
        p = ev.hermite(u, g[:, :-1], g[:, 1:], r[:, :-1], r[:, 1:], h)
        dense = np.any(ev.on_new_side(p, mode[:, None]), axis=(0, 1))
        assert np.all(analytic[dense])


def test_crossing_and_return_is_suspected():
    """g = -1 at both ends but rising then falling through 0 inside: suspected; the
    same ends with rates that keep it below 0 are not."""
    g = np.array([[-0.1, -0.1]])
    assert ev.suspect_intervals(g, np.array([[2.0, -2.0]]), np.array([1.0]), np.array([0.0]))[0]
    assert not ev.suspect_intervals(g, np.array([[0.0, 0.0]]), np.array([1.0]), np.array([0.0]))[0]


def test_first_crossing_of_a_cubic_is_its_root():
    """For g(t) = t^3 - 0.125 on [0, 1] the Hermite interpolant is exact; the crossing
    is at u = 0.5 to round-off."""
    g0, g1, r0, r1 = -0.125, 0.875, 0.0, 3.0
    u = ev.first_crossing(g0, g1, r0, r1, 1.0, 0.0)
    assert abs(u - 0.5) < 1e-12
    assert ev.first_crossing(-1.0, -1.0, 0.0, 0.0, 1.0, 0.0) is None
