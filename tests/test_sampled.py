"""Sampled-data control: a law at a fixed rate with a zero-order hold on tau, measurement
noise and saturation; the plant integrated by CVODES between samples."""

import ctypes
import math
import shutil
import subprocess

import numpy as np
import pytest

from apfc import Simulator
from apfc.controllers import Sampled, make
from apfc.hybrid import SimulationError
from apfc.step import generate

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


def _run(rate, duration=3.0, **kw):
    return Simulator("single_link", Sampled(make("nonadaptive", K_i=10.0), rate, **kw)).run(duration)


def test_sampled_runs_converge_to_the_continuous_one_as_the_rate_grows():
    """Before the first contact (t < 2 s) the sampled non-adaptive run approaches the
    continuous one at first order in the sample time: max |q - q_continuous| shrinks
    about tenfold from 1 kHz to 10 kHz (measured 9.1e-4 and 9.1e-5 rad), and the first
    contact moves towards the continuous 2.1213 s (2.1221 s, 2.1214 s)."""
    c = Simulator("single_link", make("nonadaptive", K_i=10.0)).run(3.0)
    errors, contacts = [], []
    for rate in (1000.0, 10000.0):
        r = _run(rate)
        sel = r.t < 2.0
        errors.append(np.max(np.abs(r.q[sel] - np.interp(r.t[sel], c.t, c.q))))
        contacts.append(r.events[0].t)
    assert 5.0 < errors[0] / errors[1] < 20.0 and errors[1] < 2e-4, errors
    assert abs(contacts[1] - c.events[0].t) < abs(contacts[0] - c.events[0].t) < 2e-3, contacts


def test_the_torque_is_held_between_samples_and_events_are_still_located():
    """tau changes only at sample times (zero-order hold: every row inside a sample
    interval has the torque set at its start), while contacts are located inside the
    intervals (not on the sample grid)."""
    rate = 1000.0
    r = _run(rate)
    k = np.floor(r.t * rate + 1e-9).astype(int)
    inside = np.abs(r.t * rate - np.round(r.t * rate)) > 1e-6  # rows strictly inside an interval
    for i in np.nonzero(inside)[0]:
        j = np.nonzero((k == k[i]) & ~inside)[0]
        assert len(j) and r.tau[i] == r.tau[j[-1]], r.t[i]
    assert any(abs(e.t * rate - round(e.t * rate)) > 1e-6 for e in r.events)


def test_saturation_bounds_the_torque():
    """With tau_max the held torque never leaves [-tau_max, tau_max] and reaches the bound
    (the unsaturated run exceeds it)."""
    free = _run(1000.0, duration=1.0)
    bound = 0.5 * float(np.max(np.abs(free.tau)))
    r = _run(1000.0, duration=1.0, tau_max=bound)
    assert np.max(np.abs(r.tau)) <= bound and np.isclose(np.max(np.abs(r.tau)), bound)


def test_noise_is_seeded():
    """The same seed gives the same run, bit for bit; another seed, or no noise, another
    run."""
    a = _run(1000.0, duration=0.5, noise_F=0.05, seed=4)
    b = _run(1000.0, duration=0.5, noise_F=0.05, seed=4)
    c = _run(1000.0, duration=0.5, noise_F=0.05, seed=5)
    quiet = _run(1000.0, duration=0.5)
    assert np.array_equal(a.tau, b.tau) and np.array_equal(a.q, b.q)
    assert not np.array_equal(a.tau, c.tau) and not np.array_equal(a.tau, quiet.tau)


class _CStep:
    """The compiled C step in place of the CasADi one: the Simulator's buffer interface
    (args, res, call) backed by the shared library apfc codegen's source compiles to."""

    def __init__(self, function, lib):
        dbl = ctypes.POINTER(ctypes.c_double)
        self.fn = getattr(lib, function.name())
        self.fn.argtypes = [ctypes.POINTER(dbl), ctypes.POINTER(dbl), ctypes.POINTER(ctypes.c_longlong), dbl,
                            ctypes.c_int]
        self.args = [np.zeros(function.size_in(i), order="F") for i in range(function.n_in())]
        self.res = [np.zeros(function.size_out(i), order="F") for i in range(function.n_out())]
        self.arg = (dbl * max(1, function.sz_arg()))(*[a.ctypes.data_as(dbl) for a in self.args])
        self.out = (dbl * max(1, function.sz_res()))(*[r.ctypes.data_as(dbl) for r in self.res])
        self.iw = (ctypes.c_longlong * max(1, function.sz_iw()))()
        self.w = (ctypes.c_double * max(1, function.sz_w()))()

    def __call__(self):
        assert self.fn(self.arg, self.out, self.iw, self.w, 0) == 0


@pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
def test_a_sampled_run_through_the_compiled_c_step_equals_the_python_one(tmp_path):
    """A whole sampled-data adaptive run (1 kHz, noise on F, 5 s, contacts) driven through
    the compiled C step gives the run driven by the CasADi step: the same events and
    trajectories to 1e-9 (the C code is what hardware would run). Both take every sample
    through CVODES (``fast = False``): the batches inline the step's expression instead."""
    def sim():
        s = Simulator("single_link", Sampled(make("adaptive"), 1000.0, noise_F=0.01, seed=2))
        s.sampler.fast = False
        return s

    python = sim().run(5.0)
    s = sim()
    paths = generate(s.model, s.controller.inner, tmp_path)
    lib = tmp_path / "step.so"
    subprocess.run([CC, "-O2", "-shared", "-fPIC", str(paths[0]), "-o", str(lib), "-lm"], check=True,
                   capture_output=True)
    s.sampler.control = _CStep(s.sampler.control.function, ctypes.CDLL(str(lib)))
    c = s.run(5.0)
    assert [(e.kind, round(e.t, 9)) for e in c.events] == [(e.kind, round(e.t, 9)) for e in python.events]
    assert len(c.t) == len(python.t) and np.allclose(c.F, python.F, atol=1e-9) and np.allclose(c.q, python.q, atol=1e-9)


def test_the_papers_adaptive_run_at_1_khz_is_pinned_to_the_readme():
    """The docs' 1 kHz row: the paper's adaptive run sampled at 1 kHz without noise
    converges (|F - F_d| < 1e-9 N at 40 s; measured 2.1e-12), settles at 19.22 s after
    12 contacts."""
    r = Simulator("single_link", Sampled(make("adaptive"), 1000.0)).run(40.0)
    assert abs(r.F[-1] - r.F_d[-1]) < 1e-9
    assert abs(r.settling_time() - 19.22) < 0.05 and r.summary()["contacts"] == 12


def test_at_100_hz_the_papers_gains_diverge_at_once():
    """The docs' 100 Hz row: h K_i = 8 > 2, forward Euler on int F~ is unstable and the
    run diverges within 0.3 s (here stopped by a small event budget once the link spins)."""
    sim = Simulator("single_link", Sampled(make("adaptive"), 100.0), max_events=200)
    with pytest.raises(SimulationError) as info:
        sim.run(40.0)
    assert info.value.t < 0.3 and abs(info.value.state["q"]) > 10.0


def test_the_command_line_says_what_a_sampled_run_cannot_vouch_for(tmp_path):
    """`apfc simulate --rate`: a rate at which forward Euler on int F~ is unstable
    (h K_i > 2) and a torque saturated at most samples are said in one line each; --dt
    beside --rate (ignored before) is refused, naming the flag."""
    import sys

    base = [sys.executable, "-m", "apfc.cli", "simulate", "--controller", "adaptive", "--duration", "1"]
    res = subprocess.run(base + ["--rate", "3", "--out", str(tmp_path / "a.csv")], capture_output=True, text=True)
    assert "h K_i = 267 > 2" in res.stderr, res.stderr
    res = subprocess.run(base + ["--rate", "1000", "--tau-max", "5", "--out", str(tmp_path / "b.csv")],
                         capture_output=True, text=True)
    assert res.returncode == 0 and "the torque was saturated (--tau-max) at" in res.stderr, res.stderr
    res = subprocess.run(base + ["--rate", "1000", "--dt", "0.01", "--out", str(tmp_path / "c.csv")],
                         capture_output=True, text=True)
    assert res.returncode == 2 and res.stderr.startswith("apfc simulate: error: --dt: with a rate"), res.stderr


def test_the_batches_give_the_cvodes_paths_run_with_the_same_noise_and_closer_to_a_reference():
    """The docs' 1 kHz noisy row (0.01 N, seed 1), first 6 s (two contacts and their
    releases), through the batches (Dormand-Prince inside one CasADi call) and with every
    sample through CVODES, against a reference (the CVODES path at rtol 1e-13): the same
    events, the same noise draws (F at every row within 1e-4 N of the reference's; another
    draw differs by about 0.01 N), and the batches closer: events to 1e-7 s (measured
    1.3e-8 s; the CVODES path, restarted at every sample, 1.9e-6 s) and q closer. Most
    samples are the batches' (all but the intervals with an event). Catches a batch that
    takes the wrong noise row, time or held torque, or misses a crossing."""
    def run(fast, rtol=1e-10):
        s = Simulator("single_link", Sampled(make("adaptive"), 1000.0, noise_F=0.01, seed=1), rtol=rtol,
                      atol=rtol / 10)
        s.sampler.fast = fast
        return s.run(6.0)

    fast, slow, ref = run(True), run(False), run(False, 1e-13)
    assert [e.kind for e in fast.events] == [e.kind for e in slow.events] == [e.kind for e in ref.events]
    assert len(fast.events) == 4 and len(fast.t) == len(slow.t) == len(ref.t)
    assert max(abs(a.t - b.t) for a, b in zip(fast.events, ref.events, strict=True)) < 1e-7
    assert max(abs(a.t - b.t) for a, b in zip(fast.events, slow.events, strict=True)) < 5e-6
    assert np.max(np.abs(fast.F - ref.F)) < 1e-4 and np.max(np.abs(slow.F - ref.F)) < 1e-2
    assert np.max(np.abs(fast.q - ref.q)) < np.max(np.abs(slow.q - ref.q))
    assert fast.stats["samples"] == slow.stats["samples"] == 6000
    assert fast.stats["batch_samples"] >= 6000 - 2 * len(fast.events)


def test_every_interval_with_an_event_goes_through_cvodes():
    """The batches never decide an event: every sample interval that holds one is
    integrated by CVODES (which locates it), every other by a batch: the samples not
    batched are exactly the intervals with events (3 s, non-adaptive, two contacts and a
    release at 1 kHz). Catches a batch that ignores its checks (it integrates across the
    contacts in the wrong mode and the run loses them) and one that gives up on samples it
    could take (every such sample pays a CVODES call). A batch that checks only at the
    start of each sample finds a crossing one sample late: the test above catches that."""
    r = _run(1000.0)
    intervals = {math.floor(e.t * 1000.0) for e in r.events}
    assert len(r.events) >= 2
    assert r.stats["samples"] - r.stats["batch_samples"] == len(intervals), (r.stats, intervals)


def test_a_batch_too_coarse_for_the_tolerances_takes_more_substeps():
    """With a stiff compliant sensor (k_s = 1e6 N/m, b_s = 1000 N s/m) one Dormand-Prince
    step per 1 ms sample is not accurate to rtol 1e-10: the error estimate doubles the
    substeps (8 here) until it is, and the run is then closer to a tight reference (the
    CVODES path at rtol 1e-13) than the CVODES path at the same tolerances is: events to
    1e-7 s (measured 4e-9 s; CVODES path 3.3e-6 s), F closer (1.3e-4 N against 0.044 N).
    Catches an error estimate that is ignored or in the wrong scale (one substep: events
    off by 1e-5 s)."""
    def run(fast, rtol=1e-10):
        s = Simulator("single_link", Sampled(make("nonadaptive", K_i=10.0), 1000.0), sensor=(1e6, 1000.0),
                      rtol=rtol, atol=rtol / 10)
        s.sampler.fast = fast
        return s.run(3.0)

    fast, slow, ref = run(True), run(False), run(False, 1e-13)
    assert fast.stats["batch_substeps"] >= 4 and fast.stats["batch_samples"] > 0.9 * fast.stats["samples"]
    assert [e.kind for e in fast.events] == [e.kind for e in ref.events] == ["contact", "release"]
    assert max(abs(a.t - b.t) for a, b in zip(fast.events, ref.events, strict=True)) < 1e-7
    assert np.max(np.abs(fast.F - ref.F)) < np.max(np.abs(slow.F - ref.F))


def test_record_every_thins_the_csv_and_nothing_else(tmp_path):
    """--record-every 10 at 1 kHz (3.005 s, a contact and a release): the CSV holds both
    rows at every 10th sample time, every event's two rows, the first and the last (at
    3.005 s), each bit for bit a row of the whole run's CSV, about a tenth of them; the
    summary line and the record's summary are the whole run's (settling time, final error,
    contacts), whichever path takes the samples. Catches rows of the wrong samples, a lost
    event or last row, and a summary computed from the thinned rows (it moved the
    settling time and flipped 'not settled')."""
    import json
    import sys

    from apfc.result import Result

    base = [sys.executable, "-m", "apfc.cli", "simulate", "--controller", "nonadaptive", "--K-i", "10", "--rate",
            "1000", "--duration", "3.005"]
    outs = {}
    for name, extra in (("whole", []), ("thin", ["--record-every", "10"]), ("thin_cvodes", ["--record-every", "10",
                                                                                           "--no-batches"])):
        res = subprocess.run(base + extra + ["--out", str(tmp_path / f"{name}.csv")], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        outs[name] = (Result.from_csv(tmp_path / f"{name}.csv"), res.stdout,
                      json.loads((tmp_path / f"{name}.json").read_text())["record"]["summary"])
    whole, thin = outs["whole"][0], outs["thin"][0]
    rows = set(zip(whole.t, whole.q, whole.tau, strict=True))
    assert all(row in rows for row in zip(thin.t, thin.q, thin.tau, strict=True))
    k = np.round(thin.t * 1000.0).astype(int)
    on_grid = np.abs(thin.t * 1000.0 - k) < 1e-6
    for tk in range(0, 3000, 10):
        assert np.count_nonzero(on_grid & (k == tk)) == 2, tk  # t = 0: the initial row and the first sample
    assert not np.any(on_grid & (k % 10 != 0) & (k != 3005))
    for e in whole.events:
        assert np.count_nonzero(thin.t == e.t) == 2
    assert thin.t[-1] == 3.005 and thin.q[-1] == whole.q[-1] and len(whole.events) >= 2
    assert 0.09 < len(thin.t) / len(whole.t) < 0.12
    assert outs["thin"][2] == outs["whole"][2] and outs["thin"][1].split(";")[0].split(", ", 1)[1] == \
        outs["whole"][1].split(";")[0].split(", ", 1)[1]
    assert outs["thin_cvodes"][2]["contacts"] == outs["whole"][2]["contacts"]
    assert "in the CSV: every 10th sample" in outs["thin"][1]


def test_a_diverging_run_stops_once_a_rate_or_estimate_grows_a_millionfold():
    """The paper's gains at 100 Hz (h K_i = 8): the run stops with 'diverged' at
    t < 0.3 s, naming the state that grew past 1e6 times its scale, with its rows kept up
    to there, and after few events (it spun on to the event budget, 100000 events and
    over three minutes, before). At 1 Hz likewise (it took four minutes). Catches a
    divergence check that is missing or never fires (here the event budget of 2000 would
    stop the run instead)."""
    for rate, by in ((100.0, 0.3), (1.0, 3.0)):
        with pytest.raises(SimulationError) as info:
            Simulator("single_link", Sampled(make("adaptive"), rate), max_events=2000).run(40.0)
        err = info.value
        assert str(err).startswith(f"diverged at t={err.t:.6g} s: ") and "more than 1e+06 times its scale" in str(err)
        assert err.t < by and err.result.t[-1] == err.t and len(err.result.events) < 2000


def test_a_blow_up_inside_one_solver_call_stops_as_diverged_without_grinding():
    """The adaptive law with an undamped sensor (k_s = 1e6 N/m, b_s = 0: no integral law is
    stable) blows up inside one CVODES call (qdot from 2e2 to 7e7 rad/s within 0.23 ms): the
    call runs into its first step budget, and one integration of the failing interval,
    frozen where a watched state passes its limit, says 'diverged' at t = 0.4002 s naming
    qdot, the rows to 0.4 s kept. Before it, two intervals of the stiff loop (1059 and
    4621 steps, at 0.13 and 0.36 s) pass the first attempt's budget for a slide along a
    guard (apfc.slides; 1000 steps an interval at dt = 0.01 s): each is finished by the
    full budget once and raises that budget fourfold, so that the run's own intervals do
    not fail it at every call (without the raise: 28 failures, 167879 steps). Catches the
    watch missing (the run then spent the full step budget twice and 16 bisection probes,
    3.5 s, and said 'CVODES failed'), and the full budget tried before the watch (over
    180000 steps)."""
    with pytest.raises(SimulationError) as info:
        Simulator("single_link", "adaptive", sensor=(1e6, 0.0)).run(40.0)
    err = info.value
    assert str(err).startswith("diverged at t=0.4002") and ": qdot = " in str(err), str(err)
    assert err.result.t[-1] == pytest.approx(0.4) and err.result.status == "failed"
    assert err.result.stats["cvodes_steps"] < 120_000 and err.result.stats["solver_failures"] == 3


def test_an_interval_past_the_first_step_budget_is_finished_with_the_full_one():
    """With a first budget of 30 steps an interval, the paper's adaptive run (5 s) fails
    its first attempt 50 times; the watching integrator does not call any of those a
    blow-up, and the full budget finishes each: the run succeeds with the reference's rows,
    events to 1e-9 s (measured 2.7e-10 s) and q to 1e-7 (2.8e-9). Catches a watch that
    fires on a hard interval, and a retry that loses or repeats the interval."""
    ref = Simulator("single_link", "adaptive").run(5.0)
    sim = Simulator("single_link", "adaptive")
    sim.hybrid.first_steps = 30
    r = sim.run(5.0)
    assert r.status == "ok" and r.stats["solver_failures"] >= 10 and len(r.t) == len(ref.t)
    assert [e.kind for e in r.events] == [e.kind for e in ref.events] and len(r.events) == 2
    assert max(abs(a.t - b.t) for a, b in zip(r.events, ref.events, strict=True)) < 1e-9
    assert np.max(np.abs(r.q - ref.q)) < 1e-7


def test_the_divergence_scales_are_the_rates_integral_and_estimates_at_their_size():
    """What is watched and at what scale (the paper's adaptive law, F_d = 2 N): the rate
    at 1 rad/s, int F~ at |F_d| = 2 N s (not the duration: a run must be the same as a
    longer one up to its end), each estimate at the size of its true
    group (d k/m: 4000; d/m: 4), the position and nothing else not at all. Catches scales
    that would call a stiff wall's legitimately large estimates a divergence (an estimate
    at scale 1 would stop a run of d k/m = 4e9 at once) or watch the spinning angle."""
    s = Simulator("single_link", "adaptive")
    X0 = np.zeros(s.loop.nx)
    watched, scale = s._scales(X0, s.model.params(None), np.array([2.0]))
    got = dict(zip((s.loop.state_names[i] for i in watched), scale, strict=True))
    assert "q" not in got and got["qdot"] == 1.0 and got["int_F_err"] == 2.0
    assert got["theta_hat_d_delta_k_per_m"] == pytest.approx(4000.0) and got["theta_hat_d_per_m"] == pytest.approx(4.0)
    assert len(got) == s.loop.nx - 1


def test_record_every_keeps_the_rows_of_an_event_next_to_a_sample_time():
    """An event a few hundredths of a sample period from a sample time keeps both its rows
    in a thinned CSV (the 10 kHz paper run, --record-every 100: seven of its 25 events were
    dropped as 'on the grid' by a tolerance of 1e-6 of the sample count). Catches a mask
    that decides by time alone."""
    r = Simulator("single_link", Sampled(make("adaptive"), 10000.0)).run(20.0)
    keep = r.every_nth_sample(100, 10000.0)
    for e in r.events:
        assert np.count_nonzero(keep & (r.t == e.t)) == 2, e
    assert len(r.events) >= 20 and np.count_nonzero(keep) < 0.05 * len(r.t)


def test_a_sampled_run_steps_with_its_own_parameters():
    """The sampled law's control step was built once with the model's default parameters,
    so a run with others (--set k=2000 with --rate) ran the non-adaptive law with the
    default theta* against the stiffer spring, and diverged by 3.6 s. The step now takes
    the run's parameters: that run settles like the continuous one (35 against 37 events
    in 30 s, |F - F_d| 4e-5 N at the end), and the same Simulator's default run afterwards
    is bit for bit a fresh Simulator's. Catches the step left at the defaults, and a
    rebuilt step that is not put back."""
    from apfc.controllers import NonAdaptive, Sampled

    sim = Simulator("single_link", Sampled(NonAdaptive(), 1000.0))
    stiff = sim.run(30.0, params={"k": 2000.0})
    assert stiff.status == "ok" and abs(stiff.F[-1] - 2.0) < 1e-3 and len(stiff.events) > 20
    again = sim.run(5.0)
    fresh = Simulator("single_link", Sampled(NonAdaptive(), 1000.0)).run(5.0)
    assert np.array_equal(again.F, fresh.F) and np.array_equal(again.q, fresh.q)


@pytest.mark.parametrize("batches", [True, False], ids=["batches", "cvodes"])
def test_each_noise_is_its_own_draws_on_either_path(batches):
    """With noise on F only, on q only and on both (the same seed), on the batch path and
    with every sample through CVODES: the torque held at each sample is the control step's
    at the measured q + noise_q z_q and F + noise_F z_F, where z is the law's stream
    (default_rng(seed)) of per-sample rows [z_q (if noise_q), z_F (if noise_F)]: F's noise
    is F's draws, q's is q's, whichever else is on. Catches the two noises swapped, or
    sharing one draw, on either path (no test varied them apart: test_layers checks one
    sample of noise_F alone, the digests noise_F alone)."""
    from apfc.controllers import NonAdaptive
    from apfc.step import control_step

    rate, seed, duration = 1000.0, 6, 0.5
    step = control_step("single_link", NonAdaptive(K_i=10.0))
    for noise_F, noise_q in ((0.5, 0.0), (0.0, 0.02), (0.5, 0.02)):
        sim = Simulator("single_link", Sampled(NonAdaptive(K_i=10.0), rate, noise_F=noise_F, noise_q=noise_q,
                                               seed=seed), batches=batches)
        r = sim.run(duration)
        assert (r.stats.get("batch_samples", 0) > 0.9 * rate * duration) == batches, r.stats
        z = np.random.default_rng(seed).standard_normal((4096, bool(noise_q) + bool(noise_F)))
        z_q = z[:, 0] if noise_q else np.zeros(4096)
        z_F = z[:, -1] if noise_F else np.zeros(4096)
        pre = np.nonzero((r.t[:-1] == r.t[1:]) & np.all(r.switches[:-1] == r.switches[1:], axis=1))[0]
        k = np.rint(r.t[pre] * rate).astype(int)  # the sample index: its draws' row
        assert len(pre) >= rate * duration and np.array_equal(k, np.arange(len(k)))
        want = [float(step(r.q[i] + noise_q * z_q[j], r.qdot[i], r.F[i] + noise_F * z_F[j], r.F_d[i],
                           r.int_F_err[i], 1.0 / rate, r.switches[i])[0]) for i, j in zip(pre, k, strict=True)]
        got = r.tau[pre + 1]  # the row after the sample: the torque it holds
        assert np.max(np.abs(got - want)) < 1e-9 * max(1.0, np.max(np.abs(want))), (noise_F, noise_q)
