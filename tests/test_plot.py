"""Figures show what happened: units by joint type, shading per switch with a legend,
estimates on their own scale; `apfc plot` draws them from a run's files alone, refuses a
bad file in one line, and reads and draws a long run in memory of its size."""

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from apfc import Simulator, plot
from apfc.cli import main as apfc

ROOT = Path(__file__).resolve().parent.parent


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
    for xs, t0, t1 in zip(boxes, contacts, releases, strict=True):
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
    assert lo <= est.min() and est.max() <= hi < 0.5 * np.max(r.theta_star[:, i])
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


# -- apfc plot: the figures from the files alone ------------------------------------------------


def run(capsys, *args):
    """``apfc ARGS`` in this process: (exit status, stdout, stderr)."""
    status = apfc([str(a) for a in args])
    out, err = capsys.readouterr()
    return status, out, err


def figures(folder, stem="run"):
    return sorted(p.name for p in Path(folder).glob(f"{stem}.*.png"))


def forbid_building(monkeypatch):
    """From here on no Simulator may be built and no law or model module loaded: what
    `apfc plot` draws comes from the files."""
    import importlib

    def refuse(*a, **k):
        raise AssertionError("apfc plot built a Simulator or loaded a module")

    monkeypatch.setattr(importlib.import_module("apfc.simulate").Simulator, "__init__", refuse)
    monkeypatch.setattr(importlib.import_module("apfc.model"), "_module", refuse)
    monkeypatch.setattr(importlib.import_module("apfc.model"), "load", refuse)
    monkeypatch.setattr(importlib.import_module("apfc.controllers"), "make", refuse)


def test_apfc_plot_draws_an_own_laws_run_from_its_files(tmp_path, capsys, monkeypatch):
    """A run of a law of one's own with a state of its own (MODULE:CLASS): the record names
    the module, and plot draws the four figures from the files alone, its own state in the
    parameters figure, with the module gone and nothing built or imported. Catches: plot
    refused the record ('names a module to import'), and the law's own state crashed the
    CSV writer and the parameters figure (IndexError)."""
    from test_result import OWN_STATES

    from apfc import Result

    (tmp_path / "ownstates.py").write_text(OWN_STATES)
    monkeypatch.chdir(tmp_path)
    status, _, err = run(capsys, "simulate", "--controller", "ownstates:Filtered", "--duration", "2",
                         "--out", tmp_path / "run.csv")
    sys.modules.pop("ownstates", None)
    assert status == 0, err
    (tmp_path / "ownstates.py").unlink()
    forbid_building(monkeypatch)
    status, _, err = run(capsys, "plot", tmp_path / "run.csv", "--out", tmp_path / "figs")
    assert status == 0, err
    assert figures(tmp_path / "figs") == [f"run.{k}.png" for k in ("force", "motion", "parameters", "torque")]
    assert "ownstates" not in sys.modules
    back = Result.from_csv(tmp_path / "run.csv")
    assert back.controller == "filtered" and back.status == "ok"  # the run's Result.controller, the law's name
    assert "F_filt" in [ax.get_title() for ax in plot.parameters_figure(back, "").axes]


def test_apfc_plot_of_a_users_mechanism_needs_no_model_flag(tmp_path, capsys, monkeypatch):
    """A run of a mechanism of one's own (a generated module named by --model): with its
    record beside the CSV, plot needs no --model, and loads no module (the record's text
    runs no code; here the module is gone): the units come from the record (a prismatic
    joint's q in m). Catches plot refusing the record ('a file may name only a built-in
    model') and the joint's units taken from a default instead of the run."""
    from apfc import Result

    own = tmp_path / "mine.py"
    shutil.copy(ROOT / "generated" / "prismatic_hunt_crossley.py", own)
    status, _, err = run(capsys, "simulate", "--model", own, "--controller", "adaptive", "--duration", "1",
                         "--out", tmp_path / "run.csv")
    assert status == 0, err
    own.unlink()
    forbid_building(monkeypatch)
    status, _, err = run(capsys, "plot", tmp_path / "run.csv", "--out", tmp_path / "figs")
    assert status == 0, err
    assert figures(tmp_path / "figs") == [f"run.{k}.png" for k in ("force", "motion", "parameters", "torque")]
    back = Result.from_csv(tmp_path / "run.csv")
    assert back.model == "prismatic_hunt_crossley" and back.joint == "prismatic"
    assert plot.motion_figure(back, "").axes[0].get_ylabel() == "q [m]"
    assert back.theta_names[0] == json.loads((tmp_path / "run.json").read_text())["record"]["theta_names"][0]


def test_apfc_plot_titles_are_simulates_from_the_record(tmp_path, capsys, monkeypatch):
    """The figures' titles name the sampling, noise, bound and sensor as `apfc simulate
    --plot` titled them, taken from the record's data: no Simulator is built (it was,
    just for the titles: an own law's module imported, a nominal run for default gains).
    Catches a title fact lost or plot building a Simulator."""
    import apfc.plot

    titles = []
    save = apfc.plot.save

    def keep(fig, path, dpi=120):
        titles.append((Path(path).name, fig.axes[0].get_title(), fig._suptitle and fig._suptitle.get_text()))
        return save(fig, path, dpi)

    monkeypatch.setattr(apfc.plot, "save", keep)
    status, _, err = run(capsys, "simulate", "--controller", "adaptive", "--rate", "1000", "--noise-F", "0.01",
                         "--tau-max", "50", "--sensor-stiffness", "1e6", "--sensor-damping", "1000",
                         "--sigma", "0.1", "--duration", "0.5", "--out", tmp_path / "run.csv", "--plot")
    assert status == 0, err
    drawn, titles[:] = list(titles), []
    forbid_building(monkeypatch)
    status, _, err = run(capsys, "plot", tmp_path / "run.csv", "--out", tmp_path / "figs")
    assert status == 0, err
    assert titles == drawn and len(drawn) == 4
    assert "1000 Hz" in drawn[0][1] and "noise F 0.01 N" in drawn[0][1] and "sensor 1e+06 N/m" in drawn[0][1]


@pytest.fixture(scope="module")
def a_run(tmp_path_factory):
    """The files of a short adaptive run: run.csv, run.events.csv and run.json."""
    folder = tmp_path_factory.mktemp("a_run")
    assert apfc(["simulate", "--controller", "adaptive", "--duration", "3", "--out", str(folder / "run.csv")]) == 0
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def _cells(text, edit):
    """The CSV text with ``edit(rows)`` applied to its rows (lists of cells)."""
    rows = [line.split(",") for line in text.splitlines()]
    edit(rows)
    return "\r\n".join(",".join(r) for r in rows) + "\r\n"


def _set(rows, line, column, value):
    rows[line - 1][rows[0].index(column)] = value


def _cell(line, column, value):
    """An edit of the CSV text: the cell of ``column`` on file line ``line`` made ``value``."""
    return lambda text: _cells(text, lambda rows: _set(rows, line, column, value))


def _drop(rows, column):
    j = rows[0].index(column)
    for r in rows:
        del r[j]


THETA = "theta_hat_d_per_m"
BAD = {  # case: (file, its new text (a function of the old), words the one line must hold)
    "model": ("run.csv", None, ["run.csv", "not a run of planar_two_link"]),
    "missing column": ("run.csv", lambda s: _cells(s, lambda r: _drop(r, "tau")), ["run.csv", "'tau'"]),
    "header only": ("run.csv", lambda s: s.splitlines()[0] + "\r\n", ["run.csv", "no rows"]),
    "empty": ("run.csv", lambda s: "", ["run.csv", "empty"]),
    "NaN estimate": ("run.csv", _cell(40, THETA, "nan"), ["run.csv", "line 40", THETA, "nan"]),
    "inf force": ("run.csv", _cell(7, "F", "-inf"), ["run.csv", "line 7", "'F'"]),
    "200k cell": ("run.csv", _cell(3, "q", "1" * 200_000), ["run.csv", "line 3", "'q'"]),
    "200k line": ("run.csv", lambda s: s + "1" * 200_000, ["run.csv", "line"]),
    "200k name": ("run.csv", _cell(1, "V", "V" * 200_000), ["run.csv", "column 10"]),
    "not a number": ("run.csv", _cell(5, "tau", "x1"), ["run.csv", "line 5", "'tau'"]),
    "short row": ("run.csv", lambda s: _cells(s, lambda r: r[8].pop()), ["run.csv", "line 9", "cells"]),
    "blank line": ("run.csv", lambda s: s.replace("\r\n", "\r\n\r\n", 3), ["run.csv", "line 2"]),
    "time backwards": ("run.csv", _cell(20, "t", "0.05"), ["run.csv", "line 20", "'t'"]),
    "not UTF-8": ("run.csv", lambda s: "t,q\r\n\xff\xfe\r\n", ["run.csv"]),
    "record 5": ("run.json", lambda s: "5", ["run.json", "int"]),
    "record null": ("run.json", lambda s: "null", ["run.json", "None"]),
    "record list": ("run.json", lambda s: "[1, 2]", ["run.json", "list"]),
    "record nested": ("run.json", lambda s: "[" * 100_000 + "]" * 100_000, ["run.json", "deep"]),
    "record nested table": ("run.json", lambda s: '{"a": ' * 100_000 + "1" + "}" * 100_000, ["run.json", "deep"]),
    "record not JSON": ("run.json", lambda s: s[:-20], ["run.json", "JSON"]),
    "record table 5": ("run.json", lambda s: json.dumps({**json.loads(s), "record": 5}), ["run.json", "record"]),
    "record status": ("run.json", lambda s: json.dumps({**json.loads(s), "record": {"status": 5}}),
                      ["run.json", "record.status"]),
    "record units": ("run.json", lambda s: json.dumps({**json.loads(s), "record": {"units": [1]}}),
                     ["run.json", "record.units"]),
    "record names": ("run.json", lambda s: json.dumps({**json.loads(s), "record": {"theta_names": ["a"]}}),
                     ["run.json", "record.theta_names"]),
    "record rate": ("run.json", lambda s: json.dumps({**json.loads(s), "rate": "fast"}), ["run.json", "rate"]),
    "record noise": ("run.json", lambda s: s.replace('"K_i": 800.0', '"K_i": 800.0, "rate": 1e3, "noise_F": NaN'),
                     ["run.json", "noise_F"]),
    "record controller": ("run.json", lambda s: json.dumps({**json.loads(s), "controller": [5]}),
                          ["run.json", "controller"]),
    "events kind": ("run.events.csv", lambda s: s.replace("contact", "boom", 1), ["run.events.csv", "line 2", "boom"]),
    "events time": ("run.events.csv", lambda s: s.replace(s.splitlines()[1].split(",")[0], "soon", 1),
                    ["run.events.csv", "line 2", "soon"]),
    "events switch": ("run.events.csv", lambda s: s.replace(",delta", ",gamma", 1), ["run.events.csv", "gamma"]),
    "events header": ("run.events.csv", lambda s: "when,what\r\n", ["run.events.csv", "t,kind,switch"]),
}


@pytest.mark.parametrize("case", list(BAD))
def test_apfc_plot_of_a_bad_file_is_one_line_naming_it(case, a_run, tmp_path, capsys):
    """Every file plot reads, broken one way at a time (a mismatched --model, a missing
    column, a header only, a NaN estimate, a 200k-character cell, a record that is 5, null,
    a list or nested 1e5 deep, a field of the wrong type, a broken events file): one line
    naming the file and the column, line or field, exit 2, no figure written. Catches the
    tracebacks each of these gave (csv's field limit, RecursionError, ValueError of NaN
    axis limits, AttributeError of a record that is not a table)."""
    for name, data in a_run.items():
        (tmp_path / name).write_bytes(data)
    name, edit, words = BAD[case]
    if edit is not None:
        old = (tmp_path / name).read_bytes().decode("utf-8")
        new = edit(old)
        (tmp_path / name).write_bytes(new.encode("utf-8", "surrogateescape") if "\xff" not in new
                                      else new.encode("latin-1"))
    extra = ["--model", "planar_two_link"] if case == "model" else []
    status, _, err = run(capsys, "plot", tmp_path / "run.csv", "--out", tmp_path / "figs", *extra)
    assert status == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert len(err) < 600 and all(w in err for w in words), err
    assert not figures(tmp_path / "figs")


@pytest.fixture(scope="module")
def long_csv(tmp_path_factory):
    """The CSV of a 2000 s adaptive run: 200051 rows of 22 columns (35 MB as floats)."""
    from apfc import Simulator

    path = tmp_path_factory.mktemp("long") / "long.csv"
    Simulator("single_link", "adaptive").run(2000.0).to_csv(path)
    return path


def test_a_long_run_is_read_and_drawn_in_memory_of_its_size(long_csv):
    """Reading a long run's CSV and drawing its four figures holds the floats once and
    little else: the peak of traced allocations (numpy's arrays are traced) is above the
    data's own size (so the measure sees them) and below 1.5 times it plus 25 MB. The old
    reader held every cell as a Python string first (8x the data: a 1e6-row CSV took 2.2
    GB and died under a 1.5 GB limit). It can fail where a figure keeps a copy of a whole
    column, or the reader a list of rows; where numpy stops tracing its allocations the
    first bound fails, not silently the second."""
    import tracemalloc

    from apfc import Result

    rows, cols = 200051, 22
    data = rows * cols * 8
    tracemalloc.start()
    try:
        back = Result.from_csv(long_csv, model="single_link")
        assert back.t.shape == (rows,)
        for draw in (plot.force_figure, plot.motion_figure, plot.torque_figure, plot.parameters_figure):
            fig = draw(back, "x")
            fig.canvas.draw()
            del fig
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert data < peak < 1.5 * data + 25e6, f"peak {peak / 1e6:.0f} MB for {data / 1e6:.0f} MB of floats"


def test_a_figure_draws_at_most_what_it_can_show_and_keeps_spikes(long_csv):
    """A 200051-row run is drawn with at most 4002 points a line (two per bin of 2000
    bins: each bin's min and max, in time order), and a one-row spike of F anywhere stays
    in the line drawn, as do the first and last rows. Catches a line of every row (1e6
    rows: minutes of drawing) and a decimation by striding that drops a spike."""
    from apfc import Result

    r = Result.from_csv(long_csv, model="single_link")
    spike = 123456
    r.F = r.F.copy()
    r.F[spike] = 50.0
    for draw in (plot.force_figure, plot.motion_figure, plot.torque_figure, plot.parameters_figure):
        lines = [line for ax in draw(r, "x").axes for line in ax.get_lines() if len(line.get_xdata()) > 2]
        assert lines and all(len(line.get_xdata()) <= 4002 for line in lines), draw.__name__
    (F, *_) = plot.force_figure(r, "x").axes[0].get_lines()
    x, y = F.get_xdata(), F.get_ydata()
    assert y.max() == 50.0 and x[np.argmax(y)] == r.t[spike]
    assert x[0] == r.t[0] and x[-1] == r.t[-1] and np.all(np.diff(x) >= 0)


def test_a_csv_larger_than_the_memory_available_is_refused_before_it_is_read(a_run, tmp_path, capsys,
                                                                              monkeypatch):
    """The rows are counted and their floats' size compared with the memory available
    before the array is allocated: more than 80 % of it is one line, exit 2, saying how
    much is needed (an allocation that fails would be a MemoryError). Catches the check
    skipped or made after the reading."""
    import apfc.readback

    for name, data in a_run.items():
        (tmp_path / name).write_bytes(data)
    monkeypatch.setattr(apfc.readback, "memory_available", lambda: 1e-5)  # 10 kB
    status, _, err = run(capsys, "plot", tmp_path / "run.csv", "--out", tmp_path / "figs")
    assert status == 2 and err.count("\n") == 1 and "rows of 22 numbers" in err, err
    assert "GB of memory available" in err and not figures(tmp_path / "figs")


def _drawn_y(ax):
    """(lo, hi, offset text) of an axis as a reader sees it, after the figure is drawn."""
    ax.figure.canvas.draw()
    lo, hi = ax.get_ylim()
    return lo, hi, ax.yaxis.get_offset_text().get_text()


@pytest.mark.parametrize("model, panel", [("single_link", 0), ("cartesian_hertz", 0), ("cartesian_hertz", 1)])
def test_a_force_held_to_round_off_is_not_drawn_at_round_off_scale(model, panel):
    """The non-adaptive law holds F = F_d to round-off: its force figure was scaled to that
    noise (single_link: offset '1e-11+2'; cartesian_hertz's F2 = -20 N: '1e-11-2e1', with
    ticks a reader took for +-2 N of chatter). An axis whose data span is below 1e-6 of its
    magnitude (of the figure's largest force: cartesian_hertz's F1 = 2 N panel is 2 N wide
    beside F2 = -20 N) shows a span of 10 % of it, centred on the data, with no offset
    text. Catches the axis autoscaled to round-off again."""
    r = Simulator(model, "nonadaptive").run(2.0)
    F, F_d = r.component("F", panel), r.component("F_d", panel)[-1]
    assert np.ptp(F) < 1e-9 * abs(F_d)  # the run is what the test is about: F = F_d to round-off
    lo, hi, offset = _drawn_y(plot.force_figure(r, "", zoom=5.0).axes[panel])
    scale = np.max(np.abs(r.F_d))
    assert offset == "" and lo < F_d < hi
    assert 0.1 * scale <= hi - lo <= 0.12 * scale  # 10 %, and matplotlib's 5 % margins


def test_a_component_held_at_zero_to_round_off_is_not_drawn_at_round_off_scale():
    """A component that is zero up to round-off (a force or torque component of 1e-15 N
    beside a F_d of newtons) is drawn on the scale of the figure's force, not of its noise:
    the floor is the axis's unit scale (max |F_d| for forces). Catches a component panel
    autoscaled to 1e-15."""
    from apfc.ticks import readable_span

    lo, hi = readable_span(-3e-15, 2e-15, scale=4.0)
    assert lo == pytest.approx(-0.2) and hi == pytest.approx(0.2)


def test_data_that_varies_keeps_its_own_scale():
    """The widening touches only round-off: the adaptive run's force (0 to a few N) and a
    real ripple of 1e-5 on 2 (above 1e-6 of its magnitude) keep the limits matplotlib
    gives them. Catches a widening that hides real data."""
    from apfc.ticks import readable_span

    assert readable_span(2.0, 2.0 + 1e-5) == (2.0, 2.0 + 1e-5)
    r = Simulator("single_link", "adaptive").run(3.0)
    lo, hi, _ = _drawn_y(plot.force_figure(r, "").axes[0])
    span = np.ptp(r.F)
    assert lo <= r.F.min() and hi >= r.F.max() and hi - lo < 1.2 * span
