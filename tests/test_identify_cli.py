"""``apfc identify``: theta* from a log on the command line (issue 35), its column map, its
filter and guard band, its JSON, ``apfc simulate --theta0 @FILE``, and a bad log in one line.

The logs are apfc's own run CSVs (and copies renamed as a user's would be): a non-adaptive run
whose desired force moves, so that every group is excited (tests/test_identify.py holds the
least squares itself to the plant's theta*).
"""

import csv
import json

import numpy as np
import pytest
from test_identify import VARYING, truth

from apfc import Result, Simulator
from apfc.cli import main as cli


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """A 10 s non-adaptive paper run with a moving F_d: its CSV (and events and record)."""
    folder = tmp_path_factory.mktemp("log")
    path = folder / "run.csv"
    assert cli(["simulate", "--controller", "nonadaptive", "--F-d", VARYING, "--duration", "10",
                "--out", str(path)]) == 0
    return path


def _rename(src, dst, names: dict) -> None:
    """``src`` rewritten to ``dst`` with its header's columns renamed (a user's log)."""
    rows = list(csv.reader(src.open()))
    rows[0] = [names.get(c, c) for c in rows[0]]
    with dst.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)


def test_identify_recovers_the_papers_theta_and_writes_its_json(log, tmp_path, capsys):
    """Catches: the command solving another problem than apfc.identify's (J^T F, the modes, the
    switches read from the log), or its JSON missing what --theta0 reads: every group to 1e-8
    of its true value, the in-contact ones as theta0."""
    out = tmp_path / "id.json"
    assert cli(["identify", str(log), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "rank 9 of 9" in text and "not identified" not in text
    doc = json.loads(out.read_text())
    r = Result.from_csv(log)
    for name, value in doc["theta"].items():
        want = truth(r, name)[0]
        assert abs(value - want) <= 1e-8 * max(abs(want), 1.0), (name, value, want)
    assert doc["theta0"]["d*delta*k/m"] == pytest.approx(doc["theta"]["d*delta*k/m [delta = 1]"], rel=1e-15)
    assert set(doc["theta0"]) == set(r.theta_names) and doc["rows"] == len(r.t)


def test_a_users_log_is_read_through_its_column_map(log, tmp_path, capsys):
    """Catches: a column map that renames nothing, or maps a signal to another's columns: the
    paper's log with the user's names gives the same estimates as apfc's own."""
    user = tmp_path / "arm_log.csv"
    _rename(log, user, {"t": "time", "q": "pos", "qdot": "vel", "F": "force", "tau": "effort"})
    assert cli(["identify", str(log), "--json", str(tmp_path / "a.json")]) == 0
    assert cli(["identify", str(user), "--columns", "t=time,q=pos,qdot=vel,F=force,tau=effort",
                "--json", str(tmp_path / "b.json")]) == 0
    a, b = (json.loads((tmp_path / f).read_text())["theta"] for f in ("a.json", "b.json"))
    assert a == b
    assert cli(["identify", str(user)]) == 2  # without the map: the missing column named
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no column 't'" in err and "--columns t=NAME" in err


def test_a_two_joint_log_maps_each_component(tmp_path):
    """Catches: a prefix not numbered per joint for n joints (q=pos reads pos1, pos2)."""
    path = tmp_path / "two.csv"
    Simulator("planar_two_link", "nonadaptive").run(2.0).to_csv(path)
    user = tmp_path / "user.csv"
    _rename(path, user, {"q1": "pos1", "q2": "pos2", "q1dot": "vel1", "q2dot": "vel2"})
    assert cli(["identify", str(user), "--model", "planar_two_link", "--columns", "q=pos,qdot=vel",
                "--json", str(tmp_path / "u.json")]) == 0
    assert cli(["identify", str(path), "--model", "planar_two_link", "--json", str(tmp_path / "o.json")]) == 0
    assert json.loads((tmp_path / "u.json").read_text())["theta"] == json.loads((tmp_path / "o.json").read_text())[
        "theta"]


def test_a_log_without_contact_names_the_springs_groups_and_exits_0(tmp_path, capsys):
    """Catches: an unexcited group returned as a number, or the command failing on a partly
    identifiable log: a run that never reaches the spring (0.5 s) identifies the rest and
    names every contact group as not held by the log."""
    path = tmp_path / "free.csv"
    assert cli(["simulate", "--controller", "nonadaptive", "--F-d", VARYING, "--duration", "0.5",
                "--out", str(path)]) == 0
    assert not Result.from_csv(path).switches.any()
    capsys.readouterr()
    assert cli(["identify", str(path), "--json", str(tmp_path / "f.json")]) == 0
    text = capsys.readouterr().out
    for group in ("b*d*delta/m [delta = 1]", "d*delta*k/m [delta = 1]"):
        assert f"not identified: {group}: the log never holds that switch combination" in text
    doc = json.loads((tmp_path / "f.json").read_text())
    assert doc["theta"]["d"] == pytest.approx(20.0, rel=1e-8) and "d*delta*k/m" not in doc["theta0"]


@pytest.mark.parametrize("edit,needle", [
    (lambda rows: rows[:3], "equations for"),                                     # too short
    (lambda rows: rows[:5] + [[rows[5][0]] + ["nan"] * (len(rows[5]) - 1)] + rows[6:], "finite numbers only"),
    (lambda rows: rows[:5] + [rows[9]] + rows[6:9] + [rows[5]] + rows[10:], "time never decreases"),
    (lambda rows: [[c.replace("tau", "torque") for c in rows[0]]] + rows[1:], "no column 'tau'"),
])
def test_a_bad_log_is_one_line(log, tmp_path, capsys, edit, needle):
    """Catches a traceback or a silent NaN from a short log, a NaN row, a time that goes
    back, a missing column: exit 2, one line naming the problem."""
    rows = list(csv.reader(log.open()))
    bad = tmp_path / "bad.csv"
    with bad.open("w", newline="") as fh:
        csv.writer(fh).writerows(edit(rows))
    assert cli(["identify", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err, err


def test_a_log_of_more_joints_or_of_carriage_returns_is_one_line(log, tmp_path, capsys):
    """Catches: a one-joint model mapped onto joint 1 of a two-joint log (--columns q=q1,...)
    identified as if the log were its own, and a file whose lines end in a carriage return
    alone read as "no rows" (one line of text): each one line saying what it is."""
    two = tmp_path / "two.csv"
    assert cli(["simulate", "--model", "planar_two_link", "--controller", "nonadaptive", "--duration", "0.5",
                "--out", str(two)]) == 0
    capsys.readouterr()
    assert cli(["identify", str(two), "--columns", "q=q1,qdot=q1dot,F=F1,tau=tau1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "column 'q2' is beyond the 1 joint(s) of single_link" in err, err
    lf = log.read_bytes().replace(b"\r\n", b"\n")
    cr = tmp_path / "cr.csv"
    cr.write_bytes(lf.replace(b"\n", b"\r"))
    assert cli(["identify", str(cr)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "end in a carriage return alone" in err, err
    crlf = tmp_path / "crlf.csv"
    crlf.write_bytes(lf.replace(b"\n", b"\r\n"))
    assert cli(["identify", str(crlf)]) == 0
    assert lf.count(b"\n") > 1000  # lines of LF alone, CRLF and CR alone: three files of the same log


@pytest.mark.parametrize("column,value,needle", [
    ("tau", "1e300", "overflow on the log's numbers"),   # two numpy warnings and theta 1e297 before
    ("F", "1e300", "overflow on the log's numbers"),
    ("q", "1e200", "far outside the model's range"),      # a confident table from sin(1e200) before
])
def test_numbers_that_overflow_or_are_not_the_models_are_one_line(log, tmp_path, capsys, column, value, needle):
    """Catches: an overflow in the least squares printed as numpy's warnings and written as an
    Infinity into the JSON, or a log of other units identified with confidence."""
    rows = list(csv.reader(log.open()))
    j = rows[0].index(column)
    for r in rows[1:]:
        r[j] = value
    bad = tmp_path / "bad.csv"
    with bad.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    assert cli(["identify", str(bad), "--json", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "x.json").exists()


def test_json_onto_the_log_is_refused_and_the_log_kept(log, tmp_path, capsys):
    """Catches --json overwriting its own input (the log replaced by the JSON)."""
    copy = tmp_path / "log.csv"
    copy.write_bytes(log.read_bytes())
    assert cli(["identify", str(copy), "--json", str(copy)]) == 2
    assert "that is the log itself" in capsys.readouterr().err and copy.read_bytes() == log.read_bytes()


def test_nothing_excited_is_one_line():
    """Catches an IndexError on a problem with no column at all (every one zero)."""
    from apfc.identify import _solve

    with pytest.raises(ValueError, match="nothing in the log excites any group"):
        _solve(np.zeros((6, 2)), np.ones(6), ("a", "b"), 6, 1, [])


def test_a_10_gb_log_is_refused_before_it_is_read(tmp_path, capsys):
    """Catches an unbounded read: a 10 GB (sparse) file is one line at once, its size named."""
    big = tmp_path / "big.csv"
    with big.open("wb") as fh:
        fh.write(b"t,q,qdot,F,tau\n")
        fh.truncate(10 * 10**9)
    assert cli(["identify", str(big)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "10 GB, over the 4 GB a log may have" in err, err


@pytest.mark.parametrize("flags,needle", [
    (["--model", "planar_two_link"], "no column 'q1'"),            # a log of another model
    (["--columns", "x=pos"], "is not a signal of a log"),
    (["--filter-hz", "80"], "Nyquist frequency 50 Hz"),
    (["--weights", "1,2"], "weights must be 1 positive numbers"),
    (["--guard", "-1"], "--guard"),
    (["--json", ""], "--json: empty path"),
    (["--columns", "q=F"], "F and q both read column 'F'"),                  # two signals, one column
    (["--filter-hz", "1e-10"], "below one cycle over the log's 10 s"),       # scipy's LinAlgError before
])
def test_bad_flags_are_one_line(log, capsys, flags, needle):
    """Catches a flag's bad value reaching numpy or scipy (a traceback) or being ignored."""
    assert cli(["identify", str(log), *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err


def filter_errors(folder) -> dict:
    """On a 1 kHz log (10 s) with noise of 1 % of their range on q' and F (seed 7): the worst
    group's and the spring's relative error, raw and with --filter-hz 20 --guard 0.02, and the
    rows the band dropped (docs/how-to.md quotes them)."""
    log = folder / "fine.csv"
    assert cli(["simulate", "--controller", "nonadaptive", "--F-d", VARYING, "--duration", "10", "--dt", "0.001",
                "--out", str(log)]) == 0
    rows = list(csv.reader(log.open()))
    head = rows[0]
    data = np.array(rows[1:], dtype=float)
    rng = np.random.default_rng(7)
    for name in ("qdot", "F"):
        j = head.index(name)
        data[:, j] += 0.01 * np.ptp(data[:, j]) * rng.standard_normal(len(data))
    noisy = folder / "noisy.csv"
    with noisy.open("w", newline="") as fh:
        csv.writer(fh).writerows([head, *([repr(float(v)) for v in r] for r in data)])
    r = Result.from_csv(log)
    out = {}
    for name, flags in (("raw", []), ("filtered", ["--filter-hz", "20", "--guard", "0.02"])):
        path = folder / f"{name}.json"
        assert cli(["identify", str(noisy), *flags, "--json", str(path)]) == 0
        doc = json.loads(path.read_text())
        err = {k: abs(v / truth(r, k)[0] - 1) for k, v in doc["theta"].items() if "delta = 0" not in k}
        out[name] = {"worst": max(err.values()), "spring": err["d*delta*k/m [delta = 1]"],
                     "dropped": doc["rows_dropped"]}
    return out


def test_a_filter_on_a_noisy_log_brings_the_worst_estimate_nearer(tmp_path, capsys):
    """Catches --filter-hz doing nothing or filtering the wrong signals, and --guard dropping
    nothing: on a 1 kHz log with noise of 1 % of their range on q' and F, the zero-phase
    low-pass at 20 Hz with a 20 ms band about each contact event brings the worst group's
    relative error down by more than half (0.0096 to 0.0035 measured; the spring's own error
    grows, 0.0008 to 0.0023: the filter smears the contact's discontinuity, docs/how-to.md)."""
    e = filter_errors(tmp_path)
    assert e["filtered"]["dropped"] > 0 and e["raw"]["dropped"] == 0
    assert "dropped: --guard" in capsys.readouterr().out
    assert e["filtered"]["worst"] < e["raw"]["worst"] / 2, e


def test_identify_without_switches_takes_them_from_the_guards(log):
    """Catches the guards' path (no switch columns) broken or reading other rows, and a run's
    rows at its events (on the guard, their mode ambiguous: 6 of them here) taken in the wrong
    mode (the spring's estimate was 4076 for 4000): the same estimates as with the run's own
    switches."""
    from apfc.identify import identify

    r = Result.from_csv(log)
    a = identify("single_link", r.q, r.qdot, r.F, r.tau, switches=r.switches)
    b = identify("single_link", r.q, r.qdot, r.F, r.tau)
    assert a.names == b.names and np.allclose(a.theta, b.theta, rtol=1e-9, atol=1e-9)


def test_simulate_starts_the_adaptive_law_from_an_identification(log, tmp_path, capsys):
    """Catches --theta0 @FILE read wrongly or ignored: the run's record holds the file's
    theta0 (a pair after it overrides one group), and a file that is not an identification
    is one line."""
    ident = tmp_path / "id.json"
    assert cli(["identify", str(log), "--json", str(ident)]) == 0
    run = tmp_path / "ad.csv"
    assert cli(["simulate", "--controller", "adaptive", "--q0", "1.1", "--duration", "1", "--theta0", f"@{ident}",
                "--theta0", "d=19", "--out", str(run)]) == 0
    theta0 = json.loads(run.with_suffix(".json").read_text())["theta0"]
    want = {**json.loads(ident.read_text())["theta0"], "d": 19.0}
    assert theta0 == pytest.approx(want, rel=1e-15)
    capsys.readouterr()
    assert cli(["simulate", "--controller", "adaptive", "--theta0", f"@{log}", "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not JSON" in err and "--theta0 @" in err
    for text, needle in (('{"theta0": {"d": 1' + "0" * 400 + "}}", "finite numbers"),  # an internal error before
                         ('{"theta0": {"d": 1' + "0" * 5000 + "}}", "too long to read"),
                         ('{"theta0": {"d": 1e300}}', "finite numbers")):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        out = str(tmp_path / "x.csv")
        assert cli(["simulate", "--controller", "adaptive", "--theta0", f"@{bad}", "--out", out]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err, err


def test_an_identification_of_another_model_or_version_is_refused(log, tmp_path, capsys):
    """Catches --theta0 @FILE starting a run from estimates of another mechanism (groups of
    the same names would be taken silently), of another version of the run's model file, or
    from a file whose key is given twice (JSON takes the last, silently): one line each; a
    table written by hand (no model in it) is taken, its groups checked as pairs are."""
    ident = tmp_path / "id.json"
    assert cli(["identify", str(log), "--json", str(ident)]) == 0
    doc = json.loads(ident.read_text())
    out = str(tmp_path / "x.csv")
    cases = [({**doc, "model": "planar_two_link"}, ("an identification of the model 'planar_two_link', not of "
                                                    "single_link (this run's)")),
             ({**doc, "model_sha256": "0" * 64}, "an identification of another version of single_link"),
             (None, "the key 'd' is given twice")]
    for changed, needle in cases:
        bad = tmp_path / "other.json"
        text = json.dumps(changed) if changed else ident.read_text().replace('"theta0": {', '"theta0": {"d": 1, ', 1)
        bad.write_text(text)
        capsys.readouterr()
        assert cli(["simulate", "--controller", "adaptive", "--duration", "0.1", "--theta0", f"@{bad}",
                    "--out", out]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err, err
    hand = tmp_path / "hand.json"
    hand.write_text(json.dumps({"theta0": {"d": 19.0}}))
    assert cli(["simulate", "--controller", "adaptive", "--duration", "0.1", "--theta0", f"@{hand}", "--out", out]) == 0


def test_weights_count_a_noisy_joint_less(tmp_path):
    """Catches --weights ignored, or applied to the wrong rows: with noise on the two-link
    arm's second torque (0.05 N m against 0.0005 on the first), weighting that joint 0.01
    cuts the median error over the groups twentyfold (0.066 to 0.0032 measured); weights
    that are all alike change nothing; the command's --weights is the same solve."""
    from apfc import load
    from apfc.identify import identify

    arm = load("planar_two_link")
    r = Simulator(arm, "nonadaptive", F_d=["2 + 0.5*sin(2*t)", "1 + 0.3*sin(3*t)"], dt=0.001).run(10.0)
    rng = np.random.default_rng(3)
    r.tau[:, 1] += 0.05 * rng.standard_normal(len(r.t))
    r.tau[:, 0] += 0.0005 * rng.standard_normal(len(r.t))
    exact = Simulator(arm, "nonadaptive", F_d=["2 + 0.5*sin(2*t)", "1 + 0.3*sin(3*t)"], dt=0.001).run(10.0)
    truth_hat = identify(arm, exact.q, exact.qdot, exact.F, exact.tau, exact.switches).theta

    def median_error(weights):
        f = identify(arm, r.q, r.qdot, r.F, r.tau, r.switches, weights=weights)
        ok = np.isfinite(truth_hat)
        return f, float(np.median(np.abs(f.theta[ok] - truth_hat[ok]) / np.abs(truth_hat[ok])))

    plain, e_plain = median_error(None)
    same, _ = median_error((2.0, 2.0))
    weighted, e_weighted = median_error((1.0, 0.01))
    assert np.array_equal(np.isnan(plain.theta), np.isnan(same.theta))
    assert np.allclose(plain.theta, same.theta, rtol=1e-9, equal_nan=True)
    assert e_weighted < e_plain / 10, (e_plain, e_weighted)
    path = tmp_path / "noisy.csv"
    r.to_csv(path)
    assert cli(["identify", str(path), "--model", "planar_two_link", "--weights", "1,0.01",
                "--json", str(tmp_path / "w.json")]) == 0
    got = json.loads((tmp_path / "w.json").read_text())["theta"]
    want = dict(zip(weighted.names, weighted.theta, strict=True))
    for k, v in got.items():
        assert (v is None and not np.isfinite(want[k])) or v == pytest.approx(want[k], rel=1e-9, abs=1e-12), k
