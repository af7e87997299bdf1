"""Optional JIT compilation: the same results, compiled once per machine, clean fallbacks."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from apfc import Simulator, jit

needs_cc = pytest.mark.skipif(jit.compiler() is None, reason="no C compiler on this machine")

RUN = """
import sys
from apfc import Simulator
r = Simulator("single_link", "adaptive", jit=True).run(3.0)
print(" ".join(repr(e.t) for e in r.events), repr(float(r.q[-1])))
"""


def _virtual_machine_run() -> str:
    """What RUN prints for the run on CasADi's virtual machine (no JIT), computed here."""
    r = Simulator("single_link", "adaptive").run(3.0)
    return " ".join(repr(e.t) for e in r.events) + " " + repr(float(r.q[-1])) + "\n"


def run_python(code, env):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)


@needs_cc
def test_jit_gives_the_run_of_the_virtual_machine():
    """Compiled functions compute what CasADi's virtual machine computes: the paper's
    adaptive run over its first two bounces has the same events to 1e-9 s and the same
    states to 1e-9."""
    a = Simulator("single_link", "adaptive").run(6.0)
    b = Simulator("single_link", "adaptive", jit=True).run(6.0)
    assert len(a.events) == len(b.events) == 4
    assert max(abs(x.t - y.t) for x, y in zip(a.events, b.events, strict=True)) < 1e-9
    assert len(a.t) == len(b.t) and np.allclose(a.q, b.q, rtol=0, atol=1e-9)
    assert np.allclose(a.F, b.F, rtol=1e-9, atol=1e-9)


@needs_cc
def test_compiled_objects_are_cached_across_processes(tmp_path):
    """The first process compiles (the compiler is called), a second one with the same
    cache compiles nothing and gets the same run."""
    log = tmp_path / "cc.log"
    cc = tmp_path / "cc.sh"
    cc.write_text(f'#!/bin/sh\necho "$@" >> "{log}"\nexec "{jit.compiler()}" "$@"\n')
    cc.chmod(0o755)
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache"), "CC": str(cc)}
    first = run_python(RUN, env)
    assert first.returncode == 0, first.stderr
    calls = log.read_text().splitlines()
    assert any(" -c " in f" {c} " for c in calls)  # compiled
    log.write_text("")
    second = run_python(RUN, env)
    assert second.returncode == 0, second.stderr
    assert log.read_text() == ""  # every object and library came from the cache
    assert second.stdout == first.stdout and "JIT compilation not used" not in second.stderr


def test_jit_falls_back_without_a_compiler(tmp_path):
    """No C compiler on PATH: one line says so, and the run is the virtual machine's (its
    events and final angle, bit for bit)."""
    env = {**os.environ, "PATH": str(tmp_path), "XDG_CACHE_HOME": str(tmp_path)}
    env.pop("CC", None)
    res = run_python(RUN, env)
    assert res.returncode == 0, res.stderr
    assert res.stderr.count("JIT compilation not used (no C compiler found") == 1
    assert res.stdout == _virtual_machine_run()


def test_jit_falls_back_when_compilation_fails(tmp_path):
    """A compiler that fails: one line says so (the compiler's own messages go to the
    cache's compiler.log: they printed 2-4 lines), no traceback, and the run completes with
    the virtual machine's values (events and final angle, bit for bit)."""
    cc = tmp_path / "broken-cc"
    cc.write_text("#!/bin/sh\necho 'broken compiler' >&2\nexit 1\n")
    cc.chmod(0o755)
    env = {**os.environ, "CC": str(cc), "XDG_CACHE_HOME": str(tmp_path / "cache")}
    res = run_python(RUN, env)
    assert res.returncode == 0, res.stderr
    assert res.stderr.count("JIT compilation not used (compilation failed") == 1
    assert res.stderr.count("\n") == 1 and "broken compiler" not in res.stderr, res.stderr  # the one line
    assert "broken compiler" in (tmp_path / "cache" / "apfc" / "jit" / "compiler.log").read_text()
    assert "Traceback" not in res.stderr
    assert res.stdout == _virtual_machine_run()  # its two events and final angle, bit for bit
    assert shutil.which("sh")


LONG_SAMPLED = """
import apfc.sampling
from apfc import Simulator
from apfc.controllers import Sampled, make
apfc.sampling.COMPILE_SAMPLES = 1  # so that every batch body of this run compiles by default
s = Simulator("single_link", Sampled(make("adaptive"), 10000.0))
r = s.run(5.0)
print(s.sampler._compiled, " ".join(repr(e.t) for e in r.events), repr(float(r.q[-1])), repr(float(r.F[-1])))
"""


def test_the_default_compiles_a_batch_body_where_a_first_compilation_pays_back():
    """apfc.sampling.compile_pays, the default's criterion: a batch body is compiled where
    at least COMPILE_SAMPLES (1e6) samples of the run are left to use it (a first
    compilation paid back after 0.23-1.1 million samples on every model measured by apfc
    bench --batches; docs/benchmarks.md). Catches the old default, every run of 50000
    samples compiled: 200 s at 2 kHz (400000 samples) then took longer compiled than
    uncompiled on every model measured (single_link 1.6 s against 1.0 s, a three-link arm
    32 s against 22 s)."""
    from apfc.sampling import COMPILE_SAMPLES, compile_pays

    assert COMPILE_SAMPLES == 1_000_000
    assert compile_pays(1_000_000) and not compile_pays(400_000) and not compile_pays(50_000)


@needs_cc
def test_a_sampled_run_compiles_its_batches_by_default_where_it_pays_with_the_same_bits(monkeypatch):
    """By default (jit None) the paper's law at 10 kHz for 5 s (50000 samples) runs
    uncompiled; with COMPILE_SAMPLES lowered to 50000 the same run compiles its batches
    and a 1 s run (10000 samples) still does not (nor, in the 5 s run, the body of
    single samples its last 8 samples use: a body is decided on the samples left to use
    it); jit=False compiles nothing; compiled or not, the run is the same to the bit
    (every row's q, F and tau, every event). Catches the default compiling where a first
    compilation does not pay back, or compiled batches that compute other values."""
    import apfc.sampling
    from apfc.controllers import Sampled, make

    s = Simulator("single_link", Sampled(make("adaptive"), 10000.0))
    s.run(5.0)
    assert s.sampler._compiled is False
    monkeypatch.setattr(apfc.sampling, "COMPILE_SAMPLES", 50_000)
    runs = {}
    for jit_ in (None, False):
        s = Simulator("single_link", Sampled(make("adaptive"), 10000.0), jit=jit_)
        runs[jit_] = s.run(5.0)
        assert s.sampler._compiled is (jit_ is None)
        if jit_ is None:  # decided on the samples left to use each body: a batch of 1 comes in the last 8
            assert s.sampler._decided == {(1, 4): True, (1, 1): False}
        s.run(1.0)
        assert s.sampler._compiled is False  # 10000 samples
    a, b = runs[None], runs[False]
    assert a.stats["batch_samples"] > 49000
    assert np.array_equal(a.q, b.q) and np.array_equal(a.F, b.F) and np.array_equal(a.tau, b.tau)
    assert [e.t for e in a.events] == [e.t for e in b.events] and len(a.events) >= 1


def test_without_a_compiler_a_long_sampled_run_says_nothing_and_runs_uncompiled(tmp_path):
    """No C compiler on PATH and no jit asked for: a long sampled run prints nothing about
    compilation (none was asked for) and gives the uncompiled run's events and final state
    (the run without a compiler is computed here with jit=False)."""
    from apfc.controllers import Sampled, make

    env = {**os.environ, "PATH": str(tmp_path), "XDG_CACHE_HOME": str(tmp_path)}
    env.pop("CC", None)
    res = run_python(LONG_SAMPLED, env)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    r = Simulator("single_link", Sampled(make("adaptive"), 10000.0), jit=False).run(5.0)
    expected = " ".join(repr(e.t) for e in r.events) + " " + repr(float(r.q[-1])) + " " + repr(float(r.F[-1]))
    assert res.stdout == f"False {expected}\n"


@pytest.mark.skipif(shutil.which("sh") is None, reason="the compiler stand-in is a shell script")
def test_a_long_sampled_run_whose_compiler_fails_runs_uncompiled_with_one_line(tmp_path):
    """A sampled run whose batch bodies are all compiled by default (COMPILE_SAMPLES
    lowered to 1) with a C compiler that fails: one line says compilation is not used, no traceback, and the run is the
    uncompiled one (its events and final state, bit for bit). Catches the batch of a second
    size or substep count built with the options the first failure had cleared: 'TypeError:
    'NoneType' object is not a mapping' (the docs promise it continues uncompiled)."""
    from apfc.controllers import Sampled, make

    cc = tmp_path / "broken-cc"
    cc.write_text("#!/bin/sh\necho 'broken compiler' >&2\nexit 1\n")
    cc.chmod(0o755)
    env = {**os.environ, "CC": str(cc), "XDG_CACHE_HOME": str(tmp_path / "cache")}
    res = run_python(LONG_SAMPLED, env)
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("apfc: JIT compilation not used (compilation failed")
    r = Simulator("single_link", Sampled(make("adaptive"), 10000.0), jit=False).run(5.0)
    expected = " ".join(repr(e.t) for e in r.events) + " " + repr(float(r.q[-1])) + " " + repr(float(r.F[-1]))
    assert res.stdout == f"False {expected}\n"


@needs_cc
def test_a_simulator_run_again_compiles_and_gives_the_same_bits():
    """By default a Simulator's first run is uncompiled and its second compiles the
    functions CVODES calls and the result function (a Simulator run again, as a study or a
    script does, pays one compilation); both runs are the same to the bit (every row's q,
    F and V, every event time); jit=False never compiles. Catches a default that never
    compiles, compiles a single run, or compiled functions that compute other values."""
    s = Simulator("single_link", "adaptive")
    first = s.run(6.0)
    assert not s.hybrid.mode._jit
    again = s.run(6.0)
    assert s.hybrid.mode._jit
    for a in ("q", "F", "V", "tau"):
        assert np.array_equal(getattr(first, a), getattr(again, a)), a
    assert [e.t for e in first.events] == [e.t for e in again.events] and len(first.events) == 4
    off = Simulator("single_link", "adaptive", jit=False)
    off.run(1.0), off.run(1.0)
    assert not off.hybrid.mode._jit


@needs_cc
def test_the_main_jobs_pi_run_is_compiled_with_the_same_bits():
    """``apfc reproduce`` compiles its PI run (3.7 million steps: a fifth less time) where a
    C compiler exists, and the compiled run is the uncompiled one bit for bit (6 s, its
    first contacts and releases). Catches the main job's PI run left on the virtual
    machine, and a compiled path that changes a bit."""
    from apfc import reproduce

    sim = reproduce.paper_simulator("pi")
    assert sim.hybrid.mode.jit_options("x") is not None
    a, b = sim.run(6.0), Simulator("single_link", "pi", jit=False).run(6.0)
    assert len(a.events) == len(b.events) >= 8
    for k in ("t", "q", "qdot", "F", "tau", "int_F_err"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert reproduce.paper_simulator("adaptive").hybrid.mode.jit_options("x") is None  # 0.2 s: not worth it


def test_a_build_with_no_compiler_left_is_a_failed_compilation(monkeypatch):
    """A build folder asked for where no C compiler is found (options() found one, and it
    is gone, or building() without options()): a RuntimeError saying so, which the callers
    take for a failed compilation and run uncompiled. Catches the wrapper written with the
    path of no compiler: an AttributeError on None, an internal error (mypy found it)."""
    monkeypatch.setattr(jit, "_state", {})
    monkeypatch.setattr(jit, "compiler", lambda: None)
    with pytest.raises(RuntimeError, match="no C compiler found"), jit.building():
        pass
