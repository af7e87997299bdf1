"""theta* identified from a log (issue 35, first step: the Python function ``apfc.identify``).

tau - J^T F = Phi(q, q', F) theta* holds at every state of the true plant, with no
acceleration in it; these tests identify theta* from apfc's own runs, whose tau, F and state
are consistent to round-off, so a noise-free log gives theta* to round-off wherever it excites
the groups, and names what it does not.
"""

import numpy as np
import pytest

from apfc import Simulator, load
from apfc.identify import identify, identify_result

VARYING = "2 + 0.5*sin(2*t)"  # a desired force that moves: F varies, and so does every column


def truth(r, name):
    """(theta* of an identified entry in its mode, the group's size: its largest |theta*| over
    both switch values, the scale an error is measured against)."""
    group, _, mode = name.partition(" [")
    m = load(r.model)
    j = list(m.theta_names).index(group)
    values = [float(np.array(m.theta(m.params(), [s])).ravel()[j]) for s in (0.0, 1.0)]
    return values[1 if mode.startswith("delta = 1") else 0], max(map(abs, values))


def test_a_noise_free_paper_log_gives_theta_star_to_round_off():
    """Catches: a row's regressor stacked against another row's torque, J^T F left out, a
    switched group fitted as one number across contact and release: from a 40 s non-adaptive
    log of the paper's link with a moving F_d (27 contacts and releases), every group, and each
    switched group in each mode, to 1e-8 of its size (measured: 7e-13), rank full."""
    r = Simulator("single_link", "nonadaptive", F_d=VARYING).run(40.0)
    found = identify_result(r)
    assert found.rank == len(found.names) == 9 and not found.unexcited  # 3 switched groups, twice
    for k, name in enumerate(found.names):
        want, size = truth(r, name)
        assert abs(found.theta[k] - want) <= 1e-8 * size, (name, found.theta[k], want)
    assert found.residual_rms.max() < 1e-9


def test_a_two_link_log_names_what_it_cannot_tell_apart():
    """Catches: a rank-deficient problem returned as numbers: on planar_two_link (whose
    regressor keeps one column more than the minimal, docs/open-work.md) the log identifies
    every group but the robot's own inertial ones to 1e-8 of their size, and names those in
    the combinations it cannot see, with no number for them."""
    r = Simulator("planar_two_link", "nonadaptive", F_d=["10 + 2*sin(2*t)", "10 + 3*cos(3*t)"]).run(40.0)
    found = identify_result(r)
    blind = {"I1 + c1**2*m1", "I2 + c2**2*m2", "m2", "c2*m2", "c1*m1"}
    named = {nm for line in found.unexcited for nm in line.split(": ")[0].split("; ")}
    assert found.rank == len(found.names) - 2 and named == blind
    for k, name in enumerate(found.names):
        if name in blind:
            assert np.isnan(found.theta[k]) and np.isnan(found.stderr[k])
            continue
        want, size = truth(r, name)
        assert abs(found.theta[k] - want) <= 1e-8 * size, (name, found.theta[k], want)


def test_no_entry_an_unseen_direction_moves_is_given_a_number():
    """Catches an entry reported as identified although a direction the log cannot see moves
    it (the minimum-norm solution's value, a confident wrong number): a 2 s log of the
    two-link arm leaves 17 of its 36 entries unseen; before, an entry was named only where it
    was a tenth of its direction's largest, and `delta*k_w*x_w*(...)/m [delta = 0]` came back
    as -307 +- 1.6e-7 for a true 0. Every entry given a number is within 1e-7 of its size."""
    r = Simulator("planar_two_link", "nonadaptive", dt=0.001).run(2.0)
    found = identify_result(r)
    given = [k for k, v in enumerate(found.theta) if np.isfinite(v)]
    assert len(given) == 19 and found.rank == 31
    for k in given:
        want, size = truth(r, found.names[k])
        assert abs(found.theta[k] - want) <= 1e-7 * size, (found.names[k], found.theta[k], want)
    named = {nm for line in found.unexcited for nm in line.split(": ")[0].split("; ")}
    assert named == {found.names[k] for k in range(len(found.names)) if k not in given}


def test_a_modes_round_off_at_its_event_is_no_excitation():
    """Catches a switched group's column in one mode that is round-off alone (1e-22, the
    free-motion row just before the contact, where the contact law's penetration power is
    not quite 0) scaled to unit norm and identified: the Hunt-Crossley wall's two contact
    groups came back as -4.3e9 and 5.5e9 out of contact, for 0. They are named; the rest is
    within 1e-8 of its size."""
    r = Simulator("prismatic_hunt_crossley", "nonadaptive", F_d=2.0, dt=0.001).run(2.0)
    found = identify_result(r)
    blind = {"M*b*delta/m [delta = 0]", "M*delta*k/m [delta = 0]"}
    assert {line.split(":")[0] for line in found.unexcited} == blind
    for k, name in enumerate(found.names):
        if name in blind:
            assert np.isnan(found.theta[k])
            continue
        want, size = truth(r, name)
        assert abs(found.theta[k] - want) <= 1e-8 * size, (name, found.theta[k], want)


def test_a_log_without_contact_names_the_contact_mode_and_identifies_the_rest():
    """Catches: a mode the log never holds given a number (the spring's groups in contact):
    the first 1.5 s of the paper's run never touch the spring; the contact values are named
    as never held, the rest identified to 1e-8."""
    r = Simulator("single_link", "nonadaptive", F_d=VARYING).run(1.5)
    assert not r.events
    found = identify_result(r)
    never = [line for line in found.unexcited if "never holds" in line]
    assert len(never) == 3 and all("[delta = 1]" in line for line in never)
    for k, name in enumerate(found.names):
        assert "[delta = 1]" not in name
        if np.isfinite(found.theta[k]):
            want, size = truth(r, name)
            assert abs(found.theta[k] - want) <= 1e-8 * size, (name, found.theta[k], want)


def test_the_standard_errors_cover_the_truth_at_their_rate():
    """Catches: standard errors off by a factor (the residual's sum of squares taken for its
    variance, a column's scale not undone): 200 logs of one 10 s run with seeded Gaussian noise on the
    measured torque (0.05 N m), 9 entries each: the 95 % intervals (1.96 standard errors) hold
    the true entry 90-99 % of the time (the count is printed)."""
    r = Simulator("single_link", "nonadaptive", F_d=VARYING).run(10.0)
    clean = identify_result(r)
    assert clean.rank == len(clean.names)
    truths = np.array([truth(r, name)[0] for name in clean.names])
    rng = np.random.default_rng(35)
    hits = total = 0
    for _ in range(200):
        noisy = identify("single_link", r.q, r.qdot, r.F, r.tau + rng.normal(0.0, 0.05, r.tau.shape),
                         switches=r.switches)
        hits += int(np.sum(np.abs(noisy.theta - truths) <= 1.96 * noisy.stderr))
        total += len(truths)
    print(f"95 % intervals held the truth {hits} of {total} times ({100 * hits / total:.1f} %)")
    assert 0.90 * total <= hits <= 0.99 * total


@pytest.mark.parametrize("bad,says", [
    ("nan", "tau holds a NaN or an infinity (row 3)"),
    ("shape", "q has shape (20, 2); the 1-joint model single_link needs (20, 1)"),
])
def test_a_bad_log_is_one_line(bad, says):
    """Catches: a NaN row reaching the solve (a NaN estimate), a log of another model."""
    r = Simulator("single_link", "nonadaptive").run(0.2)
    q, qd, F, tau = r.q[:20], r.qdot[:20], r.F[:20], r.tau[:20].copy()
    if bad == "nan":
        tau[3] = np.nan
    else:
        q = np.column_stack([q, q])
    with pytest.raises(ValueError, match=r"^identify: ") as err:
        identify(load("single_link"), q, qd, F, tau)
    assert str(err.value) == f"identify: {says}"
