"""The result object: settling time as documented, on synthetic runs; a run read back from its files."""

import numpy as np
import pytest

from apfc.result import Result


def synthetic(F, t=None, F_d=2.0):
    """A Result with only t, F and F_d meaningful."""
    F = np.asarray(F, float)
    t = np.arange(len(F), dtype=float) if t is None else np.asarray(t, float)
    n, z = len(F), np.zeros(len(F))
    return Result(model="m", controller="c", t=t, q=z, qdot=z, x=z, F=F, F_d=np.full(n, F_d),
                  int_F_err=z, tau=z, V=None, switches=np.zeros((n, 0)), switch_names=(),
                  theta_hat=None, theta_star=np.zeros((n, 0)), theta_names=(), theta_ids=())


IN, OUT = 2.01, 2.1  # inside and outside the 2 % band around F_d = 2


@pytest.mark.parametrize("F, want", [
    ([OUT, OUT, OUT, IN] + [IN] * 96, 3.0),                      # enters at t = 3 and stays
    ([OUT] * 3 + [IN] * 3 + [OUT] + [IN] * 93, 7.0),             # leaves at 6: the last entry counts
    ([IN] * 100, 0.0),                                           # never outside
    ([OUT] * 3 + [IN] * 96 + [OUT], None),                       # ends outside
    ([OUT] * 3 + [IN] * 93 + [OUT] + [IN] * 3, None),            # leaves in the final 5 %
    ([OUT] * 3 + [IN] * 90 + [OUT] + [IN] * 6, 94.0),            # leaves just before the final 5 %
])
def test_settling_time_is_the_last_entry_into_the_band(F, want):
    """Settling time: the last entry into |F - F_d| <= 2 % |F_d| with no exit after it;
    None when the run ends outside or leaves the band in its final 5 %."""
    assert synthetic(F).settling_time() == want


def test_a_settling_time_on_the_output_grid_prints_as_typed():
    """On a 0.01 s grid the row at 18.4 s has t = 1840 * 0.01 = 18.400000000000002: the
    settling time is 18.4 (its repr too), within 1e-12 s of the row's time; an entry off
    the grid (an event time) keeps its digits to 1e-12. Before: the sweep table, records
    and the API printed 18.400000000000002."""
    t = np.arange(0, 4001) * 0.01
    assert repr(float(t[1840])) == "18.400000000000002"
    F = np.where(t < 18.4 - 1e-9, OUT, IN)
    settle = synthetic(F, t=t).settling_time()
    assert repr(settle) == "18.4" and abs(settle - t[1840]) < 1e-12
    t2 = t.copy()
    t2[1840] = 18.395123456789  # an event time inside the last interval
    assert synthetic(F, t=t2).settling_time() == pytest.approx(18.395123456789, abs=1e-12)


def test_summary_reports_F_minus_F_d_with_its_sign():
    """summary() gives the final F - F_d (not F_d - F) and 'not settled' as None."""
    s = synthetic([OUT] * 10).summary()
    assert s["final_F_minus_F_d"] == pytest.approx(0.1) and s["settling_time"] is None


FIELDS = ("t", "q", "qdot", "x", "x_m", "F", "F_d", "int_F_err", "tau", "V", "switches", "theta_hat", "theta_star")


def _same(a, b):
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))


@pytest.mark.parametrize("model,law,options", [
    ("single_link", "adaptive", {}),
    ("planar_two_link", "adaptive", {}),
    ("single_link", "nonadaptive5", {"sensor": (1e6, 1000.0)}),
    ("single_link", "sampled", {}),
    ("planar_two_link", "adaptive", {"tau_max": 40.0}),
], ids=["paper", "two_joints", "sensor", "sampled", "two_joints_saturated"])
def test_a_run_read_back_from_its_csv_is_the_run(model, law, options, tmp_path):
    """Result.from_csv gives back every array of a run bit for bit (floats are written
    with repr), its events, and its names (n joints, a sensed mass's position, no theta_hat
    for a law without one, an n-joint saturation's switches tau_high1, ...). Catches: a
    column read into the wrong field, a lossy format, a component order swapped for n
    joints, a switch column dropped."""
    from apfc import NonAdaptive, Simulator
    from apfc.controllers import Adaptive, Sampled

    ctrl = {"nonadaptive5": NonAdaptive(K_i=5.0), "sampled": Sampled(Adaptive(), 1000.0, noise_F=0.01)}.get(law, law)
    r = Simulator(model, ctrl, **options).run(3.0)
    csv, _ = r.to_csv(tmp_path / "run.csv")
    back = Result.from_csv(csv, model=model)
    for name in FIELDS:
        assert _same(getattr(r, name), getattr(back, name)), name
    assert back.events == r.events and back.theta_names == r.theta_names and back.coordinates == r.coordinates
    assert back.switch_names == r.switch_names and back.joint == r.joint and back.x_units == r.x_units
    # no record: neither the law nor how the run ended is in the CSV
    assert back.summary() == {**r.summary(), "controller": "unknown", "status": "unknown"}


def test_apfc_plot_redraws_a_runs_figures_from_its_files(tmp_path):
    """`apfc simulate --plot` then `apfc plot` on its CSV: the record names model and law,
    and every figure drawn from the files has the data of the one drawn from the run (each
    line of each panel, point by point); the PNGs are written. A file that is not a run's
    CSV, or a missing one, is one line and exit 2."""
    import subprocess
    import sys

    from apfc import Simulator, plot

    csv = tmp_path / "run.csv"
    cmd = [sys.executable, "-m", "apfc.cli"]
    done = subprocess.run(cmd + ["simulate", "--controller", "adaptive", "--duration", "4", "--out", str(csv)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    done = subprocess.run(cmd + ["plot", str(csv), "--out", str(tmp_path / "figs")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == [
        f"run.{k}.png" for k in ("force", "motion", "parameters", "torque")]
    back = Result.from_csv(csv)
    assert back.controller == "adaptive" and back.status == "ok"
    run = Simulator("single_link", "adaptive").run(4.0)
    for draw in (plot.force_figure, plot.motion_figure, plot.torque_figure, plot.parameters_figure):
        a, b = draw(run, "x"), draw(back, "x")
        lines = [(la.get_xydata(), lb.get_xydata()) for xa, xb in zip(a.axes, b.axes, strict=True)
                 for la, lb in zip(xa.get_lines(), xb.get_lines(), strict=True)]
        assert len(a.axes) == len(b.axes) and lines
        assert all(np.array_equal(p, q) for p, q in lines), draw.__name__
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    for args in (["plot", str(tmp_path / "bad.csv"), "--model", "single_link"], ["plot", str(tmp_path / "none.csv")]):
        bad = subprocess.run(cmd + args, capture_output=True, text=True)
        assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "Traceback" not in bad.stderr


OWN_STATES = '''
import casadi as ca
from apfc import Controller
from apfc.controllers.base import integral, jacobian_transpose


class Filtered(Controller):
    """Explicit force control with one state of its own beyond int F~: a filtered force."""

    name = "filtered"

    def __init__(self, K_i=2.0):
        self.K_p, self.K_i, self.K_v = 3.0, float(K_i), 150.0

    def state_names(self, model):
        return super().state_names(model) + ["F_filt"]

    def law(self, model, sig):
        G = model.joint_space(sig).G
        push = sig.F + self.K_p * (sig.F_d - sig.F) + self.K_i * integral(model, sig)
        tau = G + ca.mtimes(jacobian_transpose(model, sig), push) - self.K_v * sig.qdot
        return tau, ca.vertcat(sig.F_d - sig.F, 10.0 * (sig.F - sig.xc[1]))


class Many(Filtered):
    """Ten states of its own: more than the model has parameter groups."""

    name = "many"

    def state_names(self, model):
        return model.component_names("int_F_err") + [f"s{i}" for i in range(10)]

    def law(self, model, sig):
        tau, _ = super().law(model, sig)
        return tau, ca.vertcat(sig.F_d - sig.F, -sig.xc[1:] + 1.0)
'''


def own_laws():
    """The classes of OWN_STATES, as a module of one's own would give them."""
    space = {}
    exec(compile(OWN_STATES, "own_states", "exec"), space)  # noqa: S102 - the test's own module text
    return space["Filtered"], space["Many"]


@pytest.mark.parametrize("law", ["Filtered", "Many"])
def test_a_laws_own_states_are_written_as_its_own_and_read_back(law, tmp_path):
    """A law of one's own with states beyond int F~ (one, or ten: more than the model's
    nine parameter groups) is not an adaptive law: its states are columns xc_<name>, not
    theta_hat_<group>, and come back bit for bit; it has no estimates. Catches the states
    taken for estimates: one state crashed the CSV writer (IndexError), ten were written
    as nine theta_hat columns (a silently wrong file); its parameters figure crashed too."""
    from apfc import Simulator

    ctrl = dict(zip(("Filtered", "Many"), own_laws(), strict=True))[law]()
    r = Simulator("single_link", ctrl).run(1.0)
    names = ["F_filt"] if law == "Filtered" else [f"s{i}" for i in range(10)]
    assert r.theta_hat is None and list(r.states) == names
    csv, _ = r.to_csv(tmp_path / "run.csv")
    header = csv.read_text().splitlines()[0].split(",")
    assert not any(c.startswith("theta_hat_") for c in header)
    assert header[-len(names):] == [f"xc_{nm}" for nm in names]
    back = Result.from_csv(csv, model="single_link")
    assert back.theta_hat is None and list(back.states) == names
    assert all(np.array_equal(back.states[nm], r.states[nm]) for nm in names)
    from apfc import plot  # its figure: a panel for each state of its own (it crashed: IndexError)

    titles = [ax.get_title() for ax in plot.parameters_figure(back, "").axes]
    assert all(nm in titles for nm in names)


def test_a_law_naming_its_states_in_a_tuple_runs():
    """A law of one's own whose state_names returns a tuple (which the check of a law's
    methods accepts, as it says: a list or a tuple of names) runs, rigid or with a
    compliant sensor, its states named as it says. Catches the closed loop adding the
    model's list of names to the law's ('can only concatenate list (not "tuple") to
    list': an internal error; found by ruff's RUF017 on that line)."""
    from apfc import Sensor, Simulator

    class Tupled(own_laws()[0]):
        def state_names(self, model):
            return tuple(super().state_names(model))

    for sensor in (None, Sensor(1e6, 50.0)):
        r = Simulator("single_link", Tupled(), sensor=sensor).run(0.2)
        assert r.status == "ok" and list(r.states) == ["F_filt"], r.message


def test_without_a_record_the_status_and_the_law_are_unknown(tmp_path):
    """The CSV and its events do not say how a run ended or which law ran (they are the
    paper's stored bytes: nothing can be added to them): read without the record beside
    them, a run that stopped is not reported 'ok' with an empty law, but 'unknown', with a
    message saying why. With the record, its status and law. Catches a stopped run read
    back as a healthy one."""
    import json

    from apfc import Simulator
    from apfc.simulate import SimulationError

    sim = Simulator("single_link", "adaptive")
    sim.max_events = 3
    with pytest.raises(SimulationError) as stop:
        sim.run(10.0)
    r = stop.value.result
    assert r.status == "stopped"
    csv, _ = r.to_csv(tmp_path / "run.csv")
    back = Result.from_csv(csv, model="single_link")
    assert back.status == "unknown" and back.controller == "unknown"
    assert "no record" in back.message and back.summary()["status"] == "unknown"
    (tmp_path / "run.json").write_text(json.dumps({"model": "single_link", "controller": "adaptive", "record": {
        "status": r.status, "message": r.message, "units": r.column_units()}}))
    back = Result.from_csv(csv)
    assert back.status == "stopped" and back.controller == "adaptive" and back.message == r.message


def _with_contacts(F, times):
    """``synthetic(F)`` with a contact (and its release 0.5 s later) at each of ``times``."""
    from apfc.result import Event

    r = synthetic(F)
    r.events = [e for t in times for e in (Event(t, "contact", "delta"), Event(t + 0.5, "release", "delta"))]
    return r


@pytest.mark.parametrize("times, after, words", [
    ([], 0, "F within 2 % of F_d from 0 s on"),
    ([10.0, 20.0, 50.0], 3, ("F within 2 % of F_d from 0 s on; the mass still made 3 contacts after that, "
                             "the last at 50 s")),
    ([10.0, 20.0, 95.0], 3, ("F within 2 % of F_d from 0 s on, but the contacts go on: 3 after that, "
                             "the last at 95 s, in the run's final 10 %")),
])
def test_the_summary_says_the_force_settled_and_whether_the_contacts_go_on(times, after, words):
    """The non-adaptive law holds F = F_d from t = 0 while the mass bounces on (28 contacts,
    'settles at 0 s'): settling_time is the force's, and summary() counts the contacts
    after it and gives the last one's time; the words say what settled and, where contacts
    follow, that they do (and that they go on to the end when the last is in the final
    10 %). Catches a bouncing run called settled without a word of its contacts."""
    r = _with_contacts([IN] * 100, times)
    s = r.summary()
    assert s["settling_time"] == 0.0 and s["contacts_after_settling"] == after
    assert s["last_contact"] == (max(times) if times else None)
    assert r.settling_words() == words
    late = _with_contacts([OUT] * 30 + [IN] * 70, [10.0, 20.0])  # contacts before the force settled
    assert late.summary()["contacts_after_settling"] == 0
    assert late.settling_words() == "F within 2 % of F_d from 30 s on"
    never = _with_contacts([OUT] * 100, [10.0])
    assert never.summary()["contacts_after_settling"] is None and never.settling_words() == "F not settled"
