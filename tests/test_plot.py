"""Figures show what happened: units by joint type, shading per switch with a legend,
estimates on their own scale."""

import numpy as np

from apfc import Simulator, plot


def test_units_follow_the_joint_type():
    """A prismatic joint's q is in m and its input in N; a revolute one's in rad and N m."""
    pri = Simulator("prismatic_hunt_crossley", "nonadaptive").run(2.0)
    rev = Simulator("single_link", "nonadaptive").run(2.0)
    assert plot.motion_figure(pri, "").axes[0].get_ylabel() == "q [m]"
    assert plot.torque_figure(pri, "").axes[0].get_ylabel() == "tau [N]"
    assert plot.angle_figure(rev, "").axes[0].get_ylabel() == "q [rad]"
    assert plot.torque_figure(rev, "").axes[0].get_ylabel() == "tau [N m]"


def test_each_contact_interval_is_shaded_and_named_in_the_legend():
    """One shaded box per interval where the switch is 1 (one per contact: the first 6 s
    of the paper's adaptive run hold two bounces), from its contact to its release, all in
    one collection labelled once for the legend (one collection: the PI run's 5292 boxes
    took 19 s as one patch each)."""
    from matplotlib.collections import PolyCollection

    r = Simulator("single_link", "adaptive").run(6.0)
    contacts = [e.t for e in r.events if e.kind == "contact"]
    releases = [e.t for e in r.events if e.kind == "release"]
    ax = plot.motion_figure(r, "").axes[0]
    shaded = [c for c in ax.collections if isinstance(c, PolyCollection) and c.get_label() == "delta = 1"]
    assert len(shaded) == 1
    boxes = [p.vertices[:, 0] for p in shaded[0].get_paths()]
    assert len(boxes) == len(contacts) >= 2
    for xs, t0, t1 in zip(boxes, contacts, releases):
        assert xs.min() == t0 and xs.max() == t1
    assert "delta = 1" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_estimates_are_drawn_on_their_own_scale():
    """theta* of a contact group jumps 0 -> 4000 at every contact while its estimate stays
    below a few hundred: the panel is scaled to the estimate and says the truth is off it."""
    r = Simulator("single_link", "adaptive").run(6.0)
    fig = plot.parameters_figure(r, "")
    i = r.theta_names.index("d*delta*k/m")
    ax = fig.axes[i]
    est = r.theta_hat[:, i]
    lo, hi = ax.get_ylim()
    assert lo <= est.min() and est.max() <= hi and hi < 0.5 * np.max(r.theta_star[:, i])
    assert "off scale" in ax.get_title()
