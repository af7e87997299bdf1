"""Studies of identification (``apfc sweep --identify``): each run's own log identified as
``apfc identify`` would, after the noise the ``identify.KEY`` axes add, scored against that
run's true theta*; a study over the noise's seed is a Monte Carlo of the estimator, a study
over ``duration`` one of the log's length."""

import csv
import re
import subprocess
import sys

import numpy as np
import pytest

from apfc import study
from apfc.study import SweepError

APFC = [sys.executable, "-m", "apfc.cli"]
BASE = {"controller": "nonadaptive", "F_d": "2 + 1.5*sin(3*t)", "duration": 5.0, "dt": 0.001}


def test_each_run_is_scored_against_its_own_theta_star(tmp_path):
    """Catches: the truth (or the known parameters of the fit) taken at the model's defaults
    rather than the run's, and a run's log reused for a run of other settings: the spring
    swept over 2000 and 8000 N/m, noise-free, every entry of both logs within 1e-8 of the
    theta* of its own run (measured: 3e-13), all 9 identified."""
    rows = study.sweep(BASE, grid=["set.k=2000,8000"], out=tmp_path / "k.csv", identify=True, workers=1,
                       progress=False)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    for r in rows:
        assert r["ident_identified"] == r["ident_entries"] == r["ident_rank"] == 9
        assert r["ident_max_rel_err"] < 1e-8, r
        assert r["ident_covered"] is None  # no noise added: nothing for an interval to cover


def test_a_monte_carlo_over_the_noise_seed_gives_calibrated_intervals(tmp_path, capsys):
    """Catches: the seed not reaching the noise (every row the same), the interval's width
    (1.96 standard errors) or the error's scale wrong: 40 seeded logs of one 5 s run with
    noise 0.05 N m on tau; the 95 % intervals cover the truth for 90-99 % of the 360 entries
    (measured and printed), and the run is simulated once (its rows' F errors identical)."""
    rows = study.sweep(BASE, grid=["identify.noise_tau=0.05", "identify.seed=0:39:40"], out=tmp_path / "mc.csv",
                       workers=1, progress=False)
    assert len({r["ident_max_rel_err"] for r in rows}) == 40  # each seed its own noise
    assert len({r["final_F_err"] for r in rows}) == 1
    covered = float(np.mean([r["ident_covered"] for r in rows]))
    with capsys.disabled():
        print(f"\n  95 % intervals cover the truth for {covered:.1%} of 360 entries")
    assert 0.90 <= covered <= 0.99


def test_a_longer_log_identifies_more_and_better(tmp_path):
    """Catches: the run's duration not reaching the identification: at a fixed noise, a 1 s
    log (before the first contact) has 6 entries (the contact mode never held: the three
    switched groups once), the longer ones all 9, and from 2 to 5 to 10 s the worst standard
    error falls (measured: 1.4e-3, 1.6e-4, 8.1e-5 of |theta*|)."""
    rows = study.sweep(BASE, grid=["duration=1,2,5,10", "identify.noise_tau=0.05"], out=tmp_path / "T.csv",
                       workers=1, progress=False)
    first, *rest = rows
    assert first["contacts"] == 0 and first["ident_entries"] == 6
    assert all(r["ident_identified"] == r["ident_entries"] == 9 for r in rest)
    se = [r["ident_max_rel_se"] for r in rest]
    assert se[0] > 5 * se[1] > 5 * se[2] / 2, se


@pytest.mark.parametrize("axis, message", [
    ("identify.nois_tau=0,1", "unknown axis 'identify.nois_tau'; did you mean 'identify.noise_tau'?"),
    ("identify.noise_F=-1,1", "axis identify.noise_F: -1 must be a finite number, 0 or more"),
    ("identify.seed=0.5", "axis identify.seed: a seed is a whole number up to 2^53, got 0.5"),
])
def test_bad_identify_axes_are_one_line_before_any_run(tmp_path, axis, message):
    """Catches: an axis the identification would silently ignore (a misspelt key), or
    take wrongly (a negative noise, a seed numpy would truncate), run instead of refused."""
    with pytest.raises(SweepError, match=re.escape(message)):
        study.sweep(BASE, grid=[axis], out=tmp_path / "x.csv", workers=1, progress=False)
    assert not (tmp_path / "x.csv").exists()


def test_a_log_that_cannot_be_identified_is_a_failed_row_naming_why(tmp_path):
    """Catches: an identification's refusal (a filter above the log's Nyquist frequency)
    ending the study or written as numbers: the row fails with the identify message, and
    keeps the run's own outcomes."""
    rows = study.sweep(BASE, grid=["identify.filter_hz=20,800"], out=tmp_path / "f.csv", workers=1, progress=False)
    assert rows[0]["status"] == "ok" and rows[0]["ident_identified"] == 9
    assert rows[1]["status"] == "failed" and rows[1]["ident_identified"] is None
    assert rows[1]["message"].startswith("identify: identify.filter_hz: 800 Hz must be above 0 and below the log's "
                                         "Nyquist")
    assert rows[1]["final_F_err"] == rows[0]["final_F_err"]


def test_a_study_that_does_not_identify_keeps_its_columns(tmp_path):
    """Catches: the identification's columns (or its settings, in the run's key) leaking into
    every study, which would refuse to resume every table written before."""
    study.sweep(BASE, grid=["K_i=400"], out=tmp_path / "plain.csv", workers=1, progress=False)
    with open(tmp_path / "plain.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert header == ["K_i", *study.COLUMNS, "settings_digest"]


def test_the_command_line_study_writes_its_columns_and_its_figure(tmp_path):
    """Catches: --identify not reaching the study, or the figure not drawing an identifying
    study's outcome (a duration by noise map); the same command again runs nothing."""
    cmd = [*APFC, "sweep", "--controller", "nonadaptive", "--F-d", "2 + 1.5*sin(3*t)", "--dt", "0.001", "--identify",
           "--grid", "duration=2,5", "--grid", "identify.noise_tau=0.01,0.1", "--out", str(tmp_path / "i.csv"),
           "--plot", "--workers", "1"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    with open(tmp_path / "i.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and all(float(r["ident_max_rel_err"]) > 0 for r in rows)
    assert (tmp_path / "i.png").stat().st_size > 10_000
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "4 of 4 runs are already in" in again.stderr


def test_runs_of_saturation_sampling_or_a_compliant_sensor(tmp_path):
    """Catches: a saturated run's switches (tau_max's, after the contacts') taken as contact
    modes (every row failed: a reshape error), a sampled run's two rows a sample refused by
    the filter (every interval 'uneven'), a compliant sensor's run scored as if its F were the
    rigid contact's (a zero-noise error of 0.24, status ok): the first two identify (the
    filtered one too), the third is refused before any run, in one line."""
    saturated = study.sweep({**BASE, "duration": 2.0, "tau_max": 3.0}, grid=["identify.noise_tau=0.01"],
                            out=tmp_path / "sat.csv", workers=1, progress=False)
    assert saturated[0]["status"] == "ok" and saturated[0]["ident_identified"] > 0
    sampled = study.sweep({**{k: v for k, v in BASE.items() if k != "dt"}, "duration": 2.0, "rate": 1000.0},
                          grid=["identify.filter_hz=0,20"],
                          out=tmp_path / "rate.csv", workers=1, progress=False)
    assert [r["status"] for r in sampled] == ["ok", "ok"], [r["message"] for r in sampled]
    with pytest.raises(SweepError, match="--identify: a run with a compliant sensor is not the plant"):
        study.sweep({**BASE, "sensor_stiffness": 1e5}, grid=["identify.noise_tau=0.01"], out=tmp_path / "s.csv",
                    workers=1, progress=False)


def test_the_python_api_checks_what_the_command_line_does(tmp_path):
    """Catches an Axis object of a misspelt identify key (or of a value that is no number)
    run and ignored where the command line refuses its text, and identify='no' taken as
    true."""
    from apfc.study import Axis

    for axis, needle in ((Axis("identify.bogus", (1.0,)), "not an identification setting"),
                         (Axis("identify.seed", (True,)), "is not a number"),
                         (Axis("identify.seed", (2.0**60,)), "up to 2\\^53")):
        with pytest.raises(SweepError, match=needle):
            study.sweep(BASE, grid=[axis], out=tmp_path / "x.csv", workers=1, progress=False)
    with pytest.raises(SweepError, match="identify: True or False"):
        study.sweep(BASE, grid=["K_i=400"], out=tmp_path / "x.csv", identify="no", workers=1, progress=False)
