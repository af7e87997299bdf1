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
    # where the true value is, in words and by an arrow at the axis's edge (it said "off
    # scale", leaving the reader to guess which way)
    assert "(true 4e+03 above this axis)" in ax.get_title() and ax.texts
    j = r.theta_names.index("d*delta*k*(L_m - L_r)/m")
    assert "(true -3.6e+03 below this axis)" in fig.axes[j].get_title()


def test_the_passive_coordinate_has_its_declared_unit():
    """x is labelled with the unit the mechanism file declares ([kinematics].x_unit: m for
    the paper's x = r sin q), or the one q's joint gives where x = +-q + const (J = I: the
    Cartesian robot's x1, x2 in m), and none where neither says (a new user saw 'x
    (passive mechanism)' for a position in metres). Catches a unit dropped between the
    file, the generated module and the figure."""
    r = Simulator("single_link", "nonadaptive").run(1.0)
    assert plot.motion_figure(r, "").axes[1].get_ylabel() == "x [m] (passive mechanism)"
    c = Simulator("cartesian_hertz", "nonadaptive").run(0.2)
    assert [a.get_ylabel() for a in plot.motion_figure(c, "").axes[2:]] == ["x1 [m] (passive)", "x2 [m] (passive)"]
    assert r.column_units()["x"] == "m" and r.column_units()["int_F_err"] == "N s"


def test_two_switches_on_at_once_both_show():
    """With a torque bound the saturation switches shade beside the contact: each is
    translucent and hatched its own way (an opaque second shade hid the first where both
    were 1). One switch alone keeps its plain opaque grey."""
    from matplotlib.collections import PolyCollection

    r = Simulator("single_link", "pi", tau_max=100.0).run(4.0)
    shades = [c for c in plot.motion_figure(r, "").axes[0].collections if isinstance(c, PolyCollection)]
    assert len(shades) >= 2 and all(c.get_alpha() < 1 for c in shades)
    assert len({c.get_hatch() for c in shades}) == len(shades)
    alone = Simulator("single_link", "adaptive").run(3.0)
    (one,) = [c for c in plot.motion_figure(alone, "").axes[0].collections if isinstance(c, PolyCollection)]
    assert one.get_alpha() in (None, 1.0) and one.get_hatch() is None


def test_a_link_that_turns_over_gets_an_early_time_panel():
    """Figure 4 (the PI run's angle) spins to thousands of rad, which flattens the contacts
    of the first seconds: as figure 3 does, a first panel shows t <= zoom. A run that does
    not turn over keeps one panel."""
    pi = Simulator("single_link", "pi").run(6.0)
    fig = plot.angle_figure(pi, "", zoom=3.5)
    assert len(fig.axes) == 2 and fig.axes[0].get_xlim()[1] == 3.5 and fig.axes[1].get_xlim()[1] >= 6.0
    calm = Simulator("single_link", "adaptive").run(3.0)
    assert len(plot.angle_figure(calm, "", zoom=3.5).axes) == 1
