"""Sampled-data control: a law at a fixed rate with a zero-order hold on tau, measurement
noise and saturation; the plant integrated by CVODES between samples."""

import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from apfc import Simulator
from apfc.controllers import Sampled, make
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
    trajectories to 1e-9 (the C code is what hardware would run)."""
    def sim():
        return Simulator("single_link", Sampled(make("adaptive"), 1000.0, noise_F=0.01, seed=2))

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
    """The README's 1 kHz row: the paper's adaptive run sampled at 1 kHz without noise
    converges (|F - F_d| < 1e-9 N at 40 s; measured 2.1e-12), settles at 19.22 s after
    12 contacts."""
    r = Simulator("single_link", Sampled(make("adaptive"), 1000.0)).run(40.0)
    assert abs(r.F[-1] - r.F_d[-1]) < 1e-9
    assert abs(r.settling_time() - 19.22) < 0.05 and r.summary()["contacts"] == 12


def test_at_100_hz_the_papers_gains_diverge_at_once():
    """The README's 100 Hz row: h K_i = 8 > 2, forward Euler on int F~ is unstable and the
    run diverges within 0.3 s (here stopped by a small event budget once the link spins)."""
    from apfc.simulate import SimulationError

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
