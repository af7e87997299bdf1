"""The benchmark's pieces that need no peer installed: the hand-written closed loop the
peers integrate, the accuracy measures and the equal-accuracy interpolation."""

import math

import numpy as np

from apfc import Simulator, peers
from apfc.bench import work_precision


def test_hand_written_closed_loop_is_apfc_closed_loop():
    """The peers integrate the same physics: the hand-written adaptive closed loop equals
    apfc's generated one at 200 random states, in and out of contact, to 1e-12 relative
    (a sign or a group misplaced in the hand form would make every ratio meaningless)."""
    sc = peers.Scenario()
    sim = Simulator("single_link", "adaptive")
    p = sim.model.params()
    rng = np.random.default_rng(3)
    out = np.empty_like(sc.X0)
    for _ in range(200):
        X = np.concatenate([[rng.uniform(-1.3, 1.3), rng.uniform(-2, 2), rng.uniform(-0.1, 0.1)],
                            rng.uniform(-50, 50, len(sc.X0) - 3)])
        X[3 + sim.model.theta_index("d/m")] = rng.uniform(-5, 3)  # a well-posed force loop
        delta = float(rng.integers(0, 2))
        peers.closed_loop(0.0, X, delta, sc.c, sc.order, out)
        want = np.array(sim.loop.ode(0.0, X, np.concatenate([p, [delta], [2.0]]))).ravel()
        assert np.allclose(out, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))
        assert math.isclose(peers.guard(X, sc.c), float(sim.model.guards(X[0], X[1], p)[0]), abs_tol=1e-15)


def test_errors_compare_events_and_the_grid_away_from_events():
    """Event-time error is the largest shift; a different event sequence is infinitely
    wrong; the state error is read on grid rows 2 dt or more from any event."""
    dt = 0.1
    t = np.array([0.0, 0.1, 0.2, 0.25, 0.25, 0.3, 0.4, 0.5, 0.6])
    X = np.column_stack([t, np.zeros_like(t)])
    ref = (t, X, [(0.25, "contact")])
    shifted = X.copy()
    shifted[[2, 6, 7], 0] += [5.0, 0.5, 1e-3]  # row 2 and 6 are within 2 dt of the event
    e_t, e_q = work_precision.errors((t, shifted, [(0.25 + 3e-4, "contact")]), ref, dt)
    assert math.isclose(e_t, 3e-4) and math.isclose(e_q, 1e-3)
    assert work_precision.errors((t, X, [(0.25, "release")]), ref, dt) == (math.inf, math.inf)


def test_interpolation_at_equal_accuracy_is_log_log():
    """Time at a target error is read off the curve between the two bracketing points,
    linearly in log-log; a curve that does not reach the target gives None."""
    curve = [(1e-4, 10.0), (1e-6, 100.0), (math.inf, 1.0)]
    assert math.isclose(work_precision.interpolate(curve, 1e-5), math.sqrt(10.0 * 100.0))
    assert work_precision.interpolate(curve, 1e-8) is None


def test_bench_without_its_peers_says_what_to_install(monkeypatch, capsys):
    """Without scipy, numba or scikit-sundae the command exits 2 with the install line."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "numba" else real(name, *a))
    assert work_precision.main(runs=1) == 2
    assert "pip install -e '.[bench]'" in capsys.readouterr().err


def test_the_sampled_benchmark_times_each_rate_against_the_continuous_run(capsys):
    """`apfc bench --sampled` prints, per rate, the median wall time and its ratio to the
    continuous run of the same scenario (1.0x for the continuous run itself), each ratio
    the row's time over the continuous run's, to the printed digits. (Which rate is faster
    is a timing, for the benchmark to measure, not for a test on a shared machine: one run
    of 0.3 s printed 0.2x for both rates.) Catches: a ratio taken the wrong way round, a
    rate missing from the table."""
    from apfc.cli import main

    assert main(["bench", "--sampled", "--duration", "0.3", "--runs", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "adaptive on single_link, 0.3 s, median of 1 interleaved runs:"
    rows = {line.split()[0]: (float(line.split()[-6]), float(line.split()[-4].rstrip("x"))) for line in lines[1:]}
    assert list(rows) == ["continuous", "1000", "10000"] and rows["continuous"][1] == 1.0
    t_cont = rows["continuous"][0]
    for t, ratio in rows.values():  # printed to 1 ms and 0.1x: the ratio within their rounding
        assert abs(ratio - t / t_cont) <= 0.05 + 0.0005 * (1 + t / t_cont) / t_cont + 1e-9, (t, ratio, t_cont)


def test_the_reproduce_benchmark_times_each_part_of_the_main_job(capsys):
    """`apfc bench --reproduce` prints the main job by part: each paper run's wall time,
    CVODES steps, Jacobian evaluations and time per step against the adaptive run's (1.00x
    for itself), the figures' time and the total, the sum of the parts. Catches a part
    left out of the total, a ratio taken the wrong way round, a run's statistics missing."""
    from apfc.cli import main

    assert main(["bench", "--reproduce", "--duration", "3", "--runs", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "apfc reproduce, by part (3 s runs, median of 1):"
    rows = {line.split()[0]: line.split()[1:] for line in lines[2:]}
    assert list(rows) == ["pi", "adaptive", "figures", "total"]
    assert rows["adaptive"][4] == "1.00x" and int(rows["pi"][1]) > 0 and int(rows["pi"][2]) > 0
    ratio = float(rows["pi"][3]) / float(rows["adaptive"][3])
    assert abs(float(rows["pi"][4].rstrip("x")) - ratio) < 0.01 + 0.01 * ratio
    parts = sum(float(rows[k][0].rstrip("s")) for k in ("pi", "adaptive", "figures"))
    assert abs(float(rows["total"][0].rstrip("s")) - parts) < 0.03


def test_the_gains_benchmark_sets_a_grid_of_laws_against_one_of_parameters(tmp_path, capsys):
    """`apfc bench --sweep --gains` (here 2 x 2 grids of 0.5 s runs, one worker): a row per
    grid and worker count with runs per minute, its runs all done, and the gains grid's
    throughput as a ratio of the parameter grid's. Catches a grid that runs other runs
    than it says or a ratio taken against the wrong row."""
    from apfc.bench import gains

    res = gains.gains_benchmark(0.5, workers=(1,), out=tmp_path, n=2)
    gains.print_gains_benchmark(res)
    lines = capsys.readouterr().out.splitlines()
    g = res["grids"]
    assert list(g) == [("Gamma x K_i", 1), ("m x d", 1)] and all(r["runs"] == 4 and not r["failed"]
                                                                       for r in g.values())
    ratio = g["Gamma x K_i", 1]["runs_per_min"] / g["m x d", 1]["runs_per_min"]
    assert lines[1].split()[:3] == ["Gamma", "x", "K_i"] and f"{ratio:.2f}x the m x d grid" in lines[1]


def test_the_batches_benchmark_times_three_ways_side_by_side(tmp_path):
    """`apfc bench --batches MODEL ...` prints one row per model (its body's size, the run
    with a first compilation, the medians of the uncompiled, compiled and default runs
    and their speed-ups against uncompiled); a model whose run stops is named with its
    reason, not timed; a bad --rate is one line, exit 2. Each speed-up is the uncompiled
    median over the way's (checked against the printed medians, to their rounding). Catches a speed-up taken the wrong
    way round, a model dropped, a stopped run timed."""
    import os
    import subprocess
    import sys

    from apfc import jit

    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    cmd = [sys.executable, "-m", "apfc.cli", "bench", "--batches"]
    res = subprocess.run(cmd + ["--rate", "0"], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "--rate positive" in res.stderr, res.stderr
    if jit.compiler() is None:
        return
    res = subprocess.run(cmd + ["single_link", "cubic_spring", "--duration", "0.4", "--runs", "1"],
                         capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("adaptive law sampled at 2000 Hz for 0.4 s, median of 1") and len(lines) == 4
    assert lines[2].split()[:3] == ["single_link", "2512", "1"] and lines[2].count("x") == 2
    assert lines[3].startswith("  cubic_spring            not timed: cubic_spring at 2000 Hz: diverged at t=")
    cells = lines[2].split()
    u, c, d = (float(cells[i].rstrip("s")) for i in (4, 5, 7))  # medians, to 1 ms
    for median, speedup in ((c, cells[6]), (d, cells[8])):
        low, high = (u - 5e-4) / (median + 5e-4), (u + 5e-4) / (median - 5e-4)
        assert low - 0.005 <= float(speedup.rstrip("x")) <= high + 0.005, (u, median, speedup)
