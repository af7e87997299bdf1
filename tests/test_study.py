"""Studies (apfc sweep): axes, the run plan, rows against single runs, resume after a
kill, local processes against a dask.distributed cluster, failed runs, plots."""

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import apfc
from apfc.study import SweepError, parse_grid, parse_random, plan

REPO = Path(__file__).resolve().parent.parent
APFC = [sys.executable, "-m", "apfc.cli"]
OUTCOME = ("status", "message", "final_F_err", "settling_time", "contacts", "max_F_err_after_contact",
           "settings_digest")


def _table(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_grid_axes_parse_lists_linear_and_log_ranges():
    """V1,V2,... as given; A:B:N linearly spaced including both ends; log:A:B:N geometric."""
    assert parse_grid("K_i=400,800").values == (400.0, 800.0)
    assert parse_grid("set.m=1:3:5").values == pytest.approx((1.0, 1.5, 2.0, 2.5, 3.0))
    assert parse_grid("gamma.d/m=log:1:100:3").values == pytest.approx((1.0, 10.0, 100.0))
    assert parse_grid("duration=5:5:1").values == (5.0,)
    assert parse_random("set.k=loguniform(100,1e4)").dist == ("loguniform", 100.0, 1e4)


@pytest.mark.parametrize("flag, text, message", [
    ("grid", "mass=1,2", "unknown axis 'mass'"), ("grid", "K_I=1,2", "did you mean 'K_i'"),
    ("grid", "K_i", "expected NAME=VALUES"), ("grid", "K_i=", "expected NAME=VALUES"),
    ("grid", "K_i=1:1:3", "empty range"), ("grid", "K_i=1:2:0", "count must be"),
    ("grid", "K_i=log:-1:1:3", "positive ends"), ("grid", "K_i=1,x", "not a number"),
    ("grid", "K_i=1,nan", "not finite"), ("grid", "K_i=1:2", "expected V1,V2"),
    ("grid", "K_i=1,1", "repeated"), ("grid", "set.=1,2", "unknown axis"),
    ("random", "set.m=gauss(1,2)", "unknown distribution"), ("random", "set.m=uniform(2,1)", "A < B"),
    ("random", "set.m=normal(1,-1)", "SIGMA > 0"), ("random", "set.m=loguniform(0,1)", "A > 0"),
    ("random", "set.m=uniform(1,2", "expected uniform"),
])
def test_bad_axes_are_refused_in_one_line(flag, text, message):
    """Each malformed axis: a SweepError (a ValueError) of one line naming the flag."""
    parse = parse_grid if flag == "grid" else parse_random
    with pytest.raises(SweepError, match=message) as err:
        parse(text)
    assert "\n" not in str(err.value) and f"--{flag}" in str(err.value)


def test_the_plan_crosses_grids_and_repeats_the_same_draws_at_every_grid_point():
    """2 x 3 grid points times 4 draws = 24 runs; draw j is the same at every grid point and
    depends on the seed only; another seed gives other draws."""
    axes = [parse_grid("K_i=1,2"), parse_grid("F_d=1,2,3"), parse_random("set.m=uniform(3,7)")]
    runs = plan(axes, samples=4, seed=7)
    assert len(runs) == 24 and len({(r["K_i"], r["F_d"]) for r in runs}) == 6
    by_point = {}
    for r in runs:
        by_point.setdefault((r["K_i"], r["F_d"]), []).append(r["set.m"])
    assert len({tuple(v) for v in by_point.values()}) == 1
    assert plan(axes, 4, 7) == runs and plan(axes, 4, 8) != runs
    assert all(3 <= r["set.m"] <= 7 for r in runs)
    with pytest.raises(SweepError, match="given twice"):
        plan([parse_grid("K_i=1,2"), parse_grid("K_i=3,4")])


def test_rows_equal_individual_apfc_simulate_runs(tmp_path):
    """A 2 x 2 study (K_i x a drawn mass) of the paper's adaptive law, 8 s: each row's
    final |F - F_d|, settling time and contact count are those of `apfc simulate` with the
    same flags and the row's axis values (bit for bit), and max |F - F_d| after the first
    contact is that run's CSV's."""
    out = tmp_path / "study.csv"
    base = ["--controller", "adaptive", "--duration", "8"]
    res = subprocess.run(APFC + ["sweep", *base, "--grid", "K_i=400,800", "--random", "set.m=uniform(3.5,6.5)",
                                 "--samples", "2", "--seed", "3", "--workers", "1", "--out", str(out)],
                         capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 0, res.stderr
    rows = _table(out)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    for i, row in enumerate(rows[::3]):
        run = tmp_path / f"single{i}.csv"
        res = subprocess.run(APFC + ["simulate", *base, "--K-i", row["K_i"], "--set", f"m={row['set.m']}",
                                     "--out", str(run)], capture_output=True, text=True, cwd=REPO)
        assert res.returncode == 0, res.stderr
        summary = json.loads(run.with_suffix(".json").read_text())["record"]["summary"]
        assert float(row["final_F_err"]) == abs(summary["final_F_minus_F_d"])
        assert (float(row["settling_time"]) if row["settling_time"] else None) == summary["settling_time"]
        assert int(row["contacts"]) == summary["contacts"]
        single = _table(run)
        first = float(_table(run.with_name(run.stem + ".events.csv"))[0]["t"])
        after = [abs(float(r["F"]) - float(r["F_d"])) for r in single if float(r["t"]) >= first]
        assert float(row["max_F_err_after_contact"]) == max(after)


def _sweep_cmd(out, workers=1, extra=(), duration=3):
    # a sampled law through CVODES: each run takes about half a second, long enough to be killed mid-study
    return APFC + ["sweep", "--controller", "nonadaptive", "--K-i", "50", "--rate", "1000", "--no-batches",
                   "--duration", str(duration),
                   "--grid", "F_d=1:3:5", "--grid", "q0=0,0.2", "--workers", str(workers), "--out", str(out),
                   *extra]


def test_a_killed_study_resumes_without_losing_or_repeating_a_run(tmp_path):
    """The study is killed (SIGKILL: no clean-up at all) once three rows are on disk; the
    same command again runs only the missing runs: every key once, and the table equals
    that of an uninterrupted study (every column but wall time)."""
    out = tmp_path / "killed.csv"
    proc = subprocess.Popen(_sweep_cmd(out), cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:
        if out.exists() and len(out.read_text().splitlines()) >= 4:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = _table(out)
    assert 3 <= len(before) < 10, len(before)  # killed mid-study
    res = subprocess.run(_sweep_cmd(out), cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    after = _table(out)
    keys = [r["settings_digest"] for r in after]
    assert len(keys) == len(set(keys)) == 10
    walls = [{r["settings_digest"]: r["wall_s"] for r in rows} for rows in (before, after)]
    assert walls[0].items() <= walls[1].items()
    clean = tmp_path / "clean.csv"
    assert subprocess.run(_sweep_cmd(clean), cwd=REPO, capture_output=True).returncode == 0
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert strip(after) == strip(_table(clean))


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_study_says_so_and_resumes(tmp_path, signum, code):
    """Ctrl-C (SIGINT) or SIGTERM mid-study: exit 130 or 143, one line naming how many runs
    are in the table; no row is written for the run the signal cut short (it would be
    skipped on resume); the same command again completes the table."""
    out = tmp_path / "interrupted.csv"
    proc = subprocess.Popen(_sweep_cmd(out), cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (out.exists() and len(out.read_text().splitlines()) >= 3):
        time.sleep(0.02)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code and "run the same command again to resume" in err, (proc.returncode, err)
    rows = _table(out)
    assert all(r["status"] == "ok" for r in rows) and len(rows) < 10
    assert subprocess.run(_sweep_cmd(out), cwd=REPO, capture_output=True).returncode == 0
    assert len({r["settings_digest"] for r in _table(out)}) == 10


def test_local_processes_and_a_dask_cluster_give_the_same_table(tmp_path):
    """The same study on two local worker processes and on a dask.distributed LocalCluster
    (a scheduler and two worker processes on 127.0.0.1, started here): identical tables
    but for wall time, and identical to one process."""
    distributed = pytest.importorskip("dask.distributed", reason="dask.distributed is not installed (apfc[studies])")
    local, remote, single = tmp_path / "local.csv", tmp_path / "dask.csv", tmp_path / "single.csv"
    base = ["sweep", "--controller", "adaptive", "--duration", "6", "--grid", "K_i=400,800",
            "--random", "set.m=uniform(3.5,6.5)", "--samples", "3"]
    assert subprocess.run(APFC + base + ["--workers", "2", "--out", str(local)], cwd=REPO).returncode == 0
    assert subprocess.run(APFC + base + ["--workers", "1", "--out", str(single)], cwd=REPO).returncode == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1") as cluster:
        res = subprocess.run(APFC + base + ["--scheduler", cluster.scheduler_address, "--out", str(remote)],
                             cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    strip = lambda p: [{k: v for k, v in r.items() if k != "wall_s"} for r in _table(p)]  # noqa: E731
    assert len(strip(local)) == 6 and strip(local) == strip(remote) == strip(single)


def test_an_unreachable_scheduler_is_one_line(tmp_path):
    """--scheduler at a port nobody listens on: exit 2 and one line naming it."""
    pytest.importorskip("dask.distributed", reason="dask.distributed is not installed (apfc[studies])")
    res = subprocess.run(APFC + ["sweep", "--controller", "adaptive", "--grid", "K_i=1,2", "--scheduler",
                                 "tcp://127.0.0.1:9", "--out", str(tmp_path / "x.csv")],
                         capture_output=True, text=True, cwd=REPO, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "cannot reach" in res.stderr, res.stderr


def test_a_scheduler_killed_mid_study_is_one_line_and_the_study_resumes(tmp_path):
    """The dask scheduler is killed (SIGKILL) while a study runs on it: the sweep ended in
    dask's FutureCancelledError and its reconnect tracebacks. Now one line, exit 1, with how
    many runs the table holds; the same study on local processes resumes from exactly those."""
    import socket

    distributed = pytest.importorskip("dask.distributed", reason="dask.distributed is not installed (apfc[studies])")
    with socket.socket() as s:  # a free port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    spawn = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                  "--port", str(port), "--no-dashboard"], **spawn)
    worker = None
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # the scheduler listening
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "1",
                                   "--nthreads", "1", "--no-dashboard"], **spawn)
        with distributed.Client(address, timeout=30) as client:
            client.wait_for_workers(1, timeout=60)
        out = tmp_path / "t.csv"
        cmd = ["sweep", "--controller", "nonadaptive", "--rate", "2000", "--no-batches", "--duration", "1", "--grid",
               "K_i=1:100:30"]
        study = subprocess.Popen(APFC + cmd + ["--scheduler", address, "--out", str(out)], cwd=REPO,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        while time.monotonic() < deadline and (not out.exists() or len(out.read_text().splitlines()) < 3):
            time.sleep(0.05)  # two runs recorded
        os.kill(scheduler.pid, signal.SIGKILL)
        _, err = study.communicate(timeout=120)
    finally:
        for proc in (scheduler, worker):
            if proc is not None:
                os.killpg(proc.pid, signal.SIGKILL)
    assert study.returncode == 1 and err.count("\n") == 1 and "Traceback" not in err, err
    done = int(re.search(r"lost the scheduler at .* (\d+) of 30 runs are in", err).group(1))
    assert 2 <= done < 30, err
    res = subprocess.run(APFC + cmd + ["--workers", "1", "--out", str(out)], cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 0 and f"resuming: {done} of 30 runs are already in" in res.stderr, res.stderr


def test_a_failed_run_is_a_row_and_the_study_goes_on(tmp_path):
    """q0 = 2 rad lies outside single_link's operating range: that run's row is failed with
    the reason; the runs on either side of it are ok."""
    rows = apfc.sweep({"controller": "adaptive", "duration": 2.0}, grid=["q0=0,2,0.1"], out=tmp_path / "f.csv")
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert "outside the operating range" in rows[1]["message"] and rows[1]["final_F_err"] is None


def test_the_api_returns_typed_rows_in_plan_order(tmp_path):
    """apfc.sweep returns one dict per run in plan order, numbers as numbers (None where a
    run did not settle), the axis values under their names; each row is the run of its own
    F_d and K_i (PI, whose final error depends on both), bit for bit. Catches: a cached
    Simulator reused for another F_d or K_i."""
    from apfc import Simulator
    from apfc.controllers import PI

    rows = apfc.sweep({"controller": "pi", "duration": 1.0}, grid=["F_d=1,2", "K_i=5,10"],
                      out=tmp_path / "t.csv")
    assert [(r["F_d"], r["K_i"]) for r in rows] == [(1.0, 5.0), (1.0, 10.0), (2.0, 5.0), (2.0, 10.0)]
    assert all(isinstance(r["final_F_err"], float) and isinstance(r["contacts"], int) for r in rows)
    for r in rows:
        single = Simulator("single_link", PI(K_i=r["K_i"]), F_d=r["F_d"]).run(1.0)
        assert r["final_F_err"] == abs(float(single.F_err[-1]))
    assert len({r["final_F_err"] for r in rows}) == 4


@pytest.mark.parametrize("axes", [["K_i=200,400,800"], ["K_i=200,800", "F_d=1,2"]], ids=["one", "two"])
def test_plots_for_one_and_two_grid_axes_and_for_random_axes(tmp_path, axes):
    """--plot writes <stem>.png: for one grid axis two panels against it, for two a heat map
    (with a colour bar), for random axes histograms and scatters; titles count runs and
    failures."""
    from apfc.plot import study_figure

    rows = apfc.sweep({"controller": "nonadaptive", "duration": 1.0}, grid=axes, out=tmp_path / "p.csv")
    parsed = [parse_grid(a) for a in axes]
    fig = study_figure(rows, parsed, "nonadaptive")
    titles = " ".join(ax.get_title() for ax in fig.axes)
    assert f"{len(rows)} runs, 0 failed" in titles
    assert len(fig.axes) == 2  # two panels, or a heat map and its colour bar
    rand = apfc.sweep({"controller": "nonadaptive", "duration": 1.0}, random=["F_d=uniform(1,3)"], samples=5,
                      out=tmp_path / "r.csv")
    fig = study_figure(rand, [parse_random("F_d=uniform(1,3)")], "nonadaptive")
    assert "5 runs" in fig._suptitle.get_text() and sum(ax.get_visible() for ax in fig.axes) == 3
    grids = [w for a in axes for w in ("--grid", a)]
    res = subprocess.run([*APFC, "sweep", "--controller", "nonadaptive", "--duration", "1", *grids,
                          "--out", str(tmp_path / "cli.csv"), "--plot"], capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 0 and (tmp_path / "cli.png").stat().st_size > 10_000, res.stderr


def test_local_workers_exit_when_the_study_is_killed(tmp_path):
    """SIGKILL to a study with two local workers, in runs of several seconds each: the
    workers notice their parent is gone and exit within 2.5 s (they would otherwise finish
    their run and the next one queued for them, which no one records)."""
    out = tmp_path / "orphans.csv"
    proc = subprocess.Popen(_sweep_cmd(out, workers=2, duration=40), cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    time.sleep(4.0)  # the workers have started and are inside their first runs
    children = [int(p) for p in Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()]
    assert len(children) >= 2
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 2.5
    alive = children
    while alive and time.time() < deadline:
        time.sleep(0.1)
        alive = [c for c in children if Path(f"/proc/{c}").exists() and "spawn" in _cmdline(c)]
    assert not alive, alive


def _cmdline(pid):
    try:
        return Path(f"/proc/{pid}/cmdline").read_text()
    except OSError:
        return ""


def test_progress_lines_report_rate_and_eta_off_a_terminal(tmp_path):
    """--progress without a terminal: plain lines with runs done, failures, runs/min and
    the ETA (at least the final one)."""
    res = subprocess.run(APFC + ["sweep", "--controller", "nonadaptive", "--duration", "1", "--grid", "K_i=100,200",
                                 "--workers", "1", "--progress", "--out", str(tmp_path / "p.csv")],
                         capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 0, res.stderr
    assert "2/2 runs (0 failed)" in res.stderr and "runs/min, ETA 0.0 min" in res.stderr, res.stderr


def test_the_table_is_also_written_as_parquet_when_pyarrow_is_installed(tmp_path):
    """With pyarrow, <stem>.parquet holds the same rows and columns as the CSV."""
    pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow is not installed (the Parquet copy is optional)")
    rows = apfc.sweep({"controller": "nonadaptive", "duration": 1.0}, grid=["K_i=100,200"], out=tmp_path / "t.csv")
    table = pq.read_table(tmp_path / "t.parquet").to_pylist()
    csv_rows = _table(tmp_path / "t.csv")
    assert ([r["settings_digest"] for r in table] == [r["settings_digest"] for r in csv_rows]
            == [r["settings_digest"] for r in rows])
    assert list(table[0]) == list(csv_rows[0])


def _paper_monte_carlo(samples, out):
    from apfc.model import load

    d = load("single_link").defaults
    random = [f"set.{p}=uniform({0.7 * d[p]:.6g},{1.3 * d[p]:.6g})" for p in ("d", "m_r", "m", "b", "k", "L_m", "L_r")]
    return apfc.sweep({"controller": "adaptive", "duration": 40.0, "stop_outside_range": True}, random=random,
                      samples=samples, seed=1, out=out, workers=1)


def test_the_readme_studies_hold_their_numbers(tmp_path):
    """Three cells of the docs' Gamma x K_i map: settles at 20.66 s at the paper's
    gains, not at gamma 100 with K_i 800, at 37.8 s at gamma 100 with K_i 1600."""
    rows = apfc.sweep({"controller": "adaptive", "duration": 40.0, "stop_outside_range": True},
                      grid=["gamma.d*delta*k/m=100,1000", "K_i=800,1600"], out=tmp_path / "map.csv")
    cell = {(r["gamma.d*delta*k/m"], r["K_i"]): r["settling_time"] for r in rows}
    assert cell[1000.0, 800.0] == pytest.approx(20.66, abs=0.01) and cell[100.0, 800.0] is None
    assert cell[100.0, 1600.0] == pytest.approx(37.81, abs=0.05)


def test_the_readme_monte_carlo_in_full(tmp_path):
    """All 200 draws: 102 failed (69 leaving the range, 33 a singular force loop), 40
    settled; 98 of the 100 draws with L_r above 1.12 m failed (all 91 above 1.17 m), 4 of
    the 100 below."""
    mc = _paper_monte_carlo(200, tmp_path / "mc.csv")
    failed = [r for r in mc if r["status"] == "failed"]
    assert len(failed) == 102 and sum("operating range" in r["message"] for r in failed) == 69
    assert sum("force loop determinant" in r["message"] for r in failed) == 33
    assert sum(r["settling_time"] is not None for r in mc) == 40
    far, near = [r for r in mc if r["set.L_r"] > 1.12], [r for r in mc if r["set.L_r"] <= 1.12]
    assert (len(far), sum(r["status"] == "failed" for r in far)) == (100, 98)
    assert all(r["status"] == "failed" for r in mc if r["set.L_r"] > 1.17)
    assert sum(r["status"] == "failed" for r in near) == 4


def test_component_axes_of_an_n_joint_model(tmp_path):
    """planar_two_link: q0.1 moves joint 1 only (joint 2 keeps its [start] 1.5 rad) and
    F_d.2 the second force component only; a row equals the Simulator's run with that
    q0 and F_d. q0.3 and, on a one-joint model, q0.1 are refused by name."""
    from apfc import Simulator

    rows = apfc.sweep({"model": "planar_two_link", "controller": "nonadaptive", "duration": 1.0},
                      grid=["q0.1=0,0.1", "F_d.2=5,10"], out=tmp_path / "n.csv")
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    r = rows[2]  # q0.1 = 0.1, F_d.2 = 5
    sim = Simulator("planar_two_link", "nonadaptive", F_d=[10.0, 5.0])
    res = sim.run(1.0, q0=[0.1, 1.5])
    assert r["final_F_err"] == float(np.linalg.norm(res.F[-1] - res.F_d[-1]))
    for model, axis, message in (("planar_two_link", "q0.3=0,1", "the axes are q0.1 ... q0.2"),
                                 ("single_link", "q0.1=0,1", "has one joint: use q0")):
        with pytest.raises(SweepError, match=message):
            apfc.sweep({"model": model, "controller": "adaptive", "duration": 1.0}, grid=[axis], out=tmp_path / "x.csv")


def test_a_table_of_another_study_is_refused_and_edited_rows_run_again(tmp_path, capsys):
    """The same axes over another base scenario (a longer duration) must not mix into one
    table: refused, naming the foreign rows. A row whose axis cell was edited no longer
    matches its key: it is run again (said on stderr) and the table is right again."""
    out = tmp_path / "t.csv"
    base = {"controller": "nonadaptive", "duration": 1.0}
    first = apfc.sweep(base, grid=["K_i=100,200"], out=out)
    with pytest.raises(SweepError, match="holds 2 run\\(s\\) of another study"):
        apfc.sweep({**base, "duration": 2.0}, grid=["K_i=100,200"], out=out)
    text = out.read_text().replace("\n100.0,", "\n5555.0,", 1)
    out.write_text(text)
    again = apfc.sweep(base, grid=["K_i=100,200"], out=out)
    assert "contradict their key" in capsys.readouterr().err
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert strip(again) == strip(first) and "5555" not in out.read_text()


def test_log_grid_values_are_round_numbers():
    """log:100:1600:5 gives 100, 200, 400, 800, 1600 exactly (a row then reruns with
    --K-i 800), and 0:1:11 gives 0.1 steps as typed."""
    assert parse_grid("K_i=log:100:1600:5").values == (100.0, 200.0, 400.0, 800.0, 1600.0)
    assert parse_grid("F_d=0:1:11").values[3] == 0.3


def test_a_port_that_is_no_scheduler_is_one_line_in_bounded_time(tmp_path):
    """A TCP server that is not a dask scheduler (dask itself can wait forever there):
    SweepError naming the address after the connection's time limit (2 s here)."""
    pytest.importorskip("dask.distributed", reason="dask.distributed is not installed (apfc[studies])")
    import socket
    import threading

    from dask.distributed import Client

    from apfc.study.executors import _connect

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    threading.Thread(target=lambda: [server.accept() for _ in range(5)], daemon=True).start()
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
    t0 = time.time()
    with pytest.raises(SweepError, match="cannot reach " + address):
        _connect(Client, address, seconds=2.0)
    assert time.time() - t0 < 15
    server.close()


def test_samples_without_a_random_axis_run_each_grid_point_once():
    """--samples multiplies the draws of random axes only: on grid axes alone, each point is
    one run (before: five identical runs of every point). Catches: samples applied to grids."""
    runs = plan([parse_grid("K_i=1,2,3"), parse_grid("F_d=1,2")], samples=5, seed=0)
    assert len(runs) == 6 and len({tuple(r.values()) for r in runs}) == 6


def test_loguniform_draws_are_uniform_in_the_logarithm():
    """loguniform(1, 1e4): 400 draws inside [1, 1e4], about a quarter in each decade (a
    uniform draw would put 0.1 % below 10). Catches: loguniform drawn uniformly."""
    draws = np.array([r["set.k"] for r in plan([parse_random("set.k=loguniform(1,1e4)")], samples=400, seed=2)])
    assert draws.min() >= 1.0 and draws.max() <= 1e4
    per_decade = np.histogram(np.log10(draws), bins=[0, 1, 2, 3, 4])[0] / len(draws)
    assert np.all(np.abs(per_decade - 0.25) < 0.07), per_decade


def test_a_table_with_other_axes_is_refused_and_left_as_it_was(tmp_path):
    """A table written by a study over K_i, then a study over F_d on the same --out (as
    many columns, other names): refused naming the table's columns, the file untouched.
    Catches: the header compared by its length only."""
    out = tmp_path / "t.csv"
    base = {"controller": "nonadaptive", "duration": 0.5}
    apfc.sweep(base, grid=["K_i=100,200"], out=out)
    before = out.read_bytes()
    with pytest.raises(SweepError, match=r"holds another study \(its columns are K_i, status, "):
        apfc.sweep(base, grid=["F_d=1,2"], out=out)
    assert out.read_bytes() == before


def test_each_row_is_on_disk_before_the_next_run(tmp_path, monkeypatch):
    """Every row is written, flushed and fsynced as its run finishes: at each fsync of the
    table the file already holds that row (1, 2, 3 rows), so a crash of the machine loses at
    most the run under way. Catches: rows buffered, or not fsynced."""
    from apfc.study import table

    out = tmp_path / "t.csv"
    seen, real = [], os.fsync

    def fsync(fd):
        real(fd)
        if os.path.samefile(f"/proc/self/fd/{fd}", out):
            seen.append(len(_table(out)))

    monkeypatch.setattr(table.os, "fsync", fsync)
    apfc.sweep({"controller": "nonadaptive", "duration": 0.5}, grid=["K_i=100,200,300"], out=out)
    assert seen == [1, 2, 3]


def test_a_row_cut_off_mid_write_is_dropped_and_run_again(tmp_path, capsys):
    """A table whose last row was cut off part way (a kill or a full disk during the
    append): the partial row is dropped, its run done again (the resumed study says 2 of
    3 runs were there), and the table equals the uncut one but for wall time. Catches: a
    partial row kept (it then reads as a run of another study, or a wrong result)."""
    out = tmp_path / "t.csv"
    base, grid = {"controller": "nonadaptive", "duration": 0.5}, ["K_i=100,200,300"]
    first = apfc.sweep(base, grid=grid, out=out)
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:-1]) + lines[-1][:len(lines[-1]) // 3])
    capsys.readouterr()
    again = apfc.sweep(base, grid=grid, out=out)
    assert f"resuming: 2 of 3 runs are already in {out}; running the other 1" in capsys.readouterr().err
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert strip(again) == strip(first) and len(_table(out)) == 3


def test_a_run_a_signal_cuts_short_is_not_a_row(tmp_path, monkeypatch):
    """SIGTERM while the second of two runs is under way (in this process): the study stops
    with StudyInterrupted naming SIGTERM, the table holds the first run only (the cut run
    is not recorded, so a resume runs it), and the same study again completes the table."""
    import threading

    from apfc.study import StudyInterrupted, executors

    out = tmp_path / "t.csv"
    real, calls = executors.run_one, []

    def run_one(doc, options=None):
        calls.append(doc)
        if len(calls) == 2:
            threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGTERM)).start()
        return real(doc, options)

    monkeypatch.setattr(executors, "run_one", run_one)
    settings = {"controller": "nonadaptive", "K_i": 50.0, "rate": 1000.0, "duration": 20.0, "batches": False}
    with pytest.raises(StudyInterrupted) as exc:
        apfc.sweep(settings, grid=["F_d=1,2"], out=out)
    assert exc.value.signum == signal.SIGTERM and "1 of 2 runs are in" in str(exc.value)
    rows = _table(out)
    assert [(r["F_d"], r["status"]) for r in rows] == [("1.0", "ok")]
    monkeypatch.setattr(executors, "run_one", real)
    assert [r["status"] for r in apfc.sweep(settings, grid=["F_d=1,2"], out=out)] == ["ok", "ok"]


def test_a_run_a_worker_reports_interrupted_stops_the_study_unrecorded(tmp_path, monkeypatch):
    """A worker process whose run a signal cut short returns status 'interrupted' (the
    study's own process saw no signal): the study stops as if it had been signalled, with
    the signal the row names (SIGTERM here, exit 143 from the CLI), and records neither
    that row nor later ones. Catches: an interrupted row recorded; SIGTERM reported as SIGINT."""
    from apfc.study import StudyInterrupted, runner

    def execute(docs, options, workers, scheduler):
        done = {"status": "ok", "message": "", "final_F_err": 0.5, "settling_time": "", "contacts": 0,
                "max_F_err_after_contact": "", "wall_s": 0.1}
        yield 0, done
        yield 1, {**done, "status": "interrupted", "message": "stopped: terminated (SIGTERM) at t=0.3 s"}
        yield 2, done

    monkeypatch.setattr(runner, "execute", execute)
    with pytest.raises(StudyInterrupted) as exc:
        apfc.sweep({"controller": "nonadaptive", "duration": 1.0}, grid=["K_i=1,2,3"], out=tmp_path / "t.csv")
    assert exc.value.signum == signal.SIGTERM
    assert [(r["K_i"], r["status"]) for r in _table(tmp_path / "t.csv")] == [("1.0", "ok")]


def test_max_error_after_contact_counts_the_contact_rows(tmp_path):
    """PI from q0 = -0.3 rad hits the wall hard: the largest |F - F_d| after the first
    contact is at the contact itself (its right-limit row, 200 N), and the row's
    max_F_err_after_contact is that value, bit for bit the run's own. Catches: the rows at
    the contact time left out (the largest then is 164 N)."""
    from apfc import Simulator

    (row,) = apfc.sweep({"controller": "pi", "duration": 3.0, "q0": -0.3}, grid=["K_i=10"], out=tmp_path / "t.csv")
    r = Simulator("single_link", "pi").run(3.0, q0=-0.3)
    first = next(e.t for e in r.events if e.kind == "contact")
    err = np.abs(r.F_err)
    assert row["max_F_err_after_contact"] == float(err[r.t >= first].max()) == float(err[r.t == first].max())
    assert row["max_F_err_after_contact"] > 1.2 * err[r.t > first].max()


def test_a_failed_run_keeps_the_contacts_it_made(tmp_path):
    """A run stopped by its event budget (max_events = 3: contact, release, contact) is a
    failed row that still counts its 2 contacts, as the stopped run's own partial result
    does. Catches: a failed row's contacts dropped."""
    from apfc import SimulationError, Simulator

    (row,) = apfc.sweep({"controller": "adaptive", "duration": 40.0}, grid=["K_i=800"], out=tmp_path / "t.csv",
                        max_events=3)
    with pytest.raises(SimulationError) as exc:
        Simulator("single_link", "adaptive", max_events=3).run(40.0)
    contacts = sum(e.kind == "contact" for e in exc.value.result.events)
    assert row["status"] == "failed" and "event budget" in row["message"]
    assert row["contacts"] == contacts == 2


def test_gain_axes_reuse_one_simulator_and_give_its_bits(tmp_path, monkeypatch):
    """A Gamma x K_i study of the adaptive law (2 x 2, 3 s) builds one Simulator (its gains
    are parameters, ``tunable``), where a grid point per Simulator was built before, and
    each row is bit for bit the row of a study with a Simulator per point. Catches a reused
    Simulator that runs the first point's gains for every point, and a study that builds a
    Simulator per gain value again."""
    from apfc.study import runs

    built = []
    real = runs._simulator

    def counting(doc):
        before = len(runs._SIMULATORS)
        out = real(doc)
        built.extend([doc] * (len(runs._SIMULATORS) - before))
        return out

    runs._SIMULATORS.clear()
    monkeypatch.setattr(runs, "_simulator", counting)
    tables = {}
    for name, per_run in (("reused", runs._per_run), ("rebuilt", lambda doc: {})):
        monkeypatch.setattr(runs, "_per_run", per_run)
        runs._SIMULATORS.clear()
        built.clear()
        rows = apfc.sweep({"controller": "adaptive", "duration": 3.0}, grid=["gamma.d/m=5,20", "K_i=400,1200"],
                          out=tmp_path / f"{name}.csv")
        tables[name] = [{k: r[k] for k in ("final_F_err", "settling_time", "contacts", "max_F_err_after_contact")}
                        for r in rows]
        assert len(built) == (1 if name == "reused" else 4), name
    assert len(tables["reused"]) == 4 and tables["reused"] == tables["rebuilt"]
    assert len({r["final_F_err"] for r in tables["reused"]}) == 4  # the gains differ run to run


def test_a_parameter_axis_shows_the_unit_its_mechanism_file_declares(tmp_path):
    """A sweep over set.m of the paper's model labels its axis 'set.m [kg]' (the file's
    [parameters].units; a new user saw a bare 'set.m'); an axis of a parameter without a
    declared unit stays bare, and the study's own axes keep theirs (K_i [1/s])."""
    from apfc import load
    from apfc.plot import study_figure

    rows = apfc.sweep({"controller": "nonadaptive", "duration": 0.5}, grid=["set.m=4,6", "K_i=400,800"],
                      out=tmp_path / "m.csv")
    units = load("single_link").parameter_units
    fig = study_figure(rows, [parse_grid("set.m=4,6"), parse_grid("K_i=400,800")], "nonadaptive", units)
    assert fig.axes[0].get_xlabel() == "set.m [kg]" and fig.axes[0].get_ylabel() == "K_i [1/s]"
    fig = study_figure(rows, [parse_grid("set.m=4,6"), parse_grid("K_i=400,800")], "nonadaptive", {})
    assert fig.axes[0].get_xlabel() == "set.m"


def test_the_run_key_column_says_what_it_is_and_old_tables_still_resume(tmp_path, capsys):
    """The table's last column is `settings_digest`, the first 20 hex digits of the SHA-256
    of the run's settings and model file (it was `key`, which the docs called a SHA-256
    though it holds 20 digits). A table an earlier version wrote, its last column `key`,
    resumes as the same study (nothing run again) and is rewritten with the new name.
    Catches the rename refusing old tables, and a digest of another length."""
    out = tmp_path / "s.csv"
    apfc.sweep({"controller": "nonadaptive", "duration": 0.3}, grid=["K_i=400,800"], out=out)
    header = out.read_text().splitlines()[0].split(",")
    rows = _table(out)
    assert header[-1] == "settings_digest" and all(len(r["settings_digest"]) == 20 for r in rows)
    out.write_text(out.read_text().replace(",settings_digest\n", ",key\n", 1))  # as an earlier version wrote it
    capsys.readouterr()
    again = apfc.sweep({"controller": "nonadaptive", "duration": 0.3}, grid=["K_i=400,800"], out=out)
    assert "resuming: 2 of 2 runs are already in" in capsys.readouterr().err
    assert [r["wall_s"] for r in again] == [float(r["wall_s"]) for r in rows]  # read back, not run again
    assert out.read_text().splitlines()[0].split(",")[-1] == "settings_digest"
