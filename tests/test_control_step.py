"""The control step for a fixed-rate loop: the continuous law at a sample, and its C code
compiled with the system compiler against the Python-side step."""

import ctypes
import hashlib
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from apfc import Simulator, load
from apfc.closed_loop import build
from apfc.controllers import Adaptive
from apfc.simulate import with_default_gains
from apfc.step import control_step, generate

REPO = Path(__file__).resolve().parent.parent
CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
ROBUST = Adaptive(sigma=0.5, bounds={"d/m": (0.5, 3.0), "m_r": (-0.2, None)}, dead_zone=0.3)
CASES = [("single_link", "adaptive"), ("single_link", "pi"), ("planar_two_link", "adaptive"),
         ("cartesian_hertz", "nonadaptive"), pytest.param("single_link", ROBUST, id="single_link-robust"),
         ("arm_press", "adaptive")]  # a URDF robot's law: its known torque and solves in the step


def _random_inputs(model, f, rng):
    n = model.n
    lo, hi = (np.array(model.q_ranges).T if model.q_ranges else (-np.ones(n), np.ones(n)))
    q = rng.uniform(lo, hi)
    return [q, rng.uniform(-1, 1, n), rng.uniform(-5, 5, n), rng.uniform(1, 10, n),
            rng.uniform(-0.5, 0.5, f.numel_in(4)), rng.uniform(1e-4, 1e-2), rng.integers(0, 2, f.numel_in(6))]


@pytest.mark.parametrize("name,controller", CASES)
def test_step_is_the_continuous_law_at_the_sample(name, controller):
    """At random states the step's tau is the simulated closed loop's torque (given the
    force the plant produces there) and xc_next = xc + h xc' with the closed loop's own
    xc' (for projection, clipped to the bounds): the C code runs the same law the
    simulations check, robust modifications included."""
    sim = Simulator(name, controller)
    model, ctrl = sim.model, sim.controller
    f = control_step(model, ctrl)
    lp = build(model, ctrl)
    names = lp.output_names
    rng = np.random.default_rng(5)
    p = model.params()
    clipped = 0
    for _ in range(30):
        q, qd, _, F_d, xc, h, s = _random_inputs(model, f, rng)
        X = np.concatenate([q, qd, xc])
        out = lp.outputs(0.0, X, np.concatenate([p, s, F_d]))
        F, tau, rhs = (np.array(out[names.index(k)]).ravel() for k in ("F", "tau", "rhs"))
        tau_step, xc_next = (np.array(v).ravel() for v in f(q, qd, F, F_d, xc, h, s))
        assert np.allclose(tau_step, tau, rtol=1e-12, atol=1e-12 * max(1.0, np.max(np.abs(tau))))
        want = xc + h * rhs[2 * model.n:]
        if getattr(ctrl, "bounds", None):  # projection: the estimates clipped to their bounds
            lo, hi = ctrl.bound_vectors(model)
            want[model.n:] = np.clip(want[model.n:], lo, hi)
            euler = xc[model.n:] + h * rhs[3 * model.n:]
            clipped += int(np.any((euler < lo) | (euler > hi)))
        assert np.allclose(xc_next, want, rtol=1e-12, atol=1e-14)
    assert clipped > 5 or not getattr(ctrl, "bounds", None)  # the clip was exercised


def _hand_phi(q, qdot, F, p):
    """The paper's regressor (paper note 2, docs/explanation/paper.md) by hand, numerically, keyed by group name."""
    x, J = p["r"] * np.sin(q), p["r"] * np.cos(q)
    return {"d/m": F / J, "b*d*delta/m": -qdot, "d*delta*k/m": -x / J, "d": np.tan(q) * qdot**2,
            "m_r": -0.5 * p["g"] * p["r"] * np.sin(q), "d*delta*k*(L_m - L_r)/m": -1 / J}


def _hand_theta(p, delta):
    d, m, b, k = p["d"], p["m"], p["b"], p["k"]
    return {"d/m": d / m, "b*d*delta/m": d * b * delta / m, "d*delta*k/m": d * k * delta / m, "d": d,
            "m_r": p["m_r"], "d*delta*k*(L_m - L_r)/m": d * k * delta * (p["L_m"] - p["L_r"]) / m}


@pytest.mark.parametrize("law", ["pi", "nonadaptive", "adaptive"])
def test_the_single_link_step_is_the_papers_law_written_by_hand(law):
    """At 50 random samples the step of the paper's mechanism equals the paper's laws typed
    in by hand from the formulas, not built from the code's own law: PI (4.1)
    tau = K_p F~ + K_i z; non-adaptive (3.1) tau = Phi theta*(delta) + J (F_d + K_i z);
    adaptive (4.2)-(4.3) tau = Phi theta_hat + J (F_d + K_i z) and theta_hat_next =
    theta_hat + h Gamma (Phi/J) z; z_next = z + h F~ with F~ = F_d - F. Catches a law
    wrong in the same way in the step and in the closed loop it is compared with above."""
    from conftest import PAPER

    model = load("single_link")
    ctrl = Simulator(model, law).controller
    f = control_step(model, ctrl)
    rng = np.random.default_rng(17)
    for _ in range(50):
        q, qd, F, F_d = rng.uniform(-1.2, 1.2), rng.uniform(-2, 2), rng.uniform(-20, 20), rng.uniform(1, 10)
        h, s = rng.uniform(1e-4, 1e-2), float(rng.integers(0, 2))
        names = model.theta_names
        xc = rng.uniform(-0.5, 0.5, f.numel_in(4))
        tau, xc_next = (np.array(v).ravel() for v in f(q, qd, F, F_d, xc, h, s))
        z, J, phi = xc[0], PAPER["r"] * np.cos(q), _hand_phi(q, qd, F, PAPER)
        if law == "pi":
            want = ctrl.K_p * (F_d - F) + ctrl.K_i * z
        else:
            est = _hand_theta(PAPER, s) if law == "nonadaptive" else {n: xc[1 + model.theta_index(n)] for n in phi}
            want = sum(phi[n] * est[n] for n in phi) + J * (F_d + ctrl.K_i * z)
        assert tau[0] == pytest.approx(want, rel=1e-11, abs=1e-9)
        assert xc_next[0] == pytest.approx(z + h * (F_d - F), rel=1e-13, abs=1e-15)
        if law == "adaptive":
            gains = ctrl.gains(model)
            for n in phi:
                i = model.theta_index(n)
                assert xc_next[1 + i] == pytest.approx(xc[1 + i] + h * gains[names[i]] * phi[n] / J * z, rel=1e-11,
                                                       abs=1e-13)


def _compile(tmp_path, name, controller):
    paths = generate(name, controller, tmp_path)
    lib = tmp_path / "step.so"
    subprocess.run([CC, "-O2", "-shared", "-fPIC", str(paths[0]), "-o", str(lib), "-lm"], check=True,
                   capture_output=True)
    return paths, ctypes.CDLL(str(lib))


@pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
@pytest.mark.parametrize("name,controller", CASES)
def test_compiled_c_step_matches_the_python_step(tmp_path, name, controller):
    """The C source apfc codegen writes, compiled with the system compiler and called
    through its CasADi calling convention at 200 seeded random points, gives the Python
    step's tau and next state to 1e-12 relative."""
    model = load(name)
    controller = with_default_gains(model, controller)
    f = control_step(model, controller)
    _, lib = _compile(tmp_path, name, controller)
    rng = np.random.default_rng(11)
    c_matches_python(lib, f, [_random_inputs(model, f, rng) for _ in range(200)])


def c_matches_python(lib, f, points) -> None:
    """The compiled step (``lib``, CasADi's calling convention) gives ``f``'s outputs at
    each point (a list of its inputs) to 1e-12 relative."""
    fn = getattr(lib, f.name())
    dbl = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [ctypes.POINTER(dbl), ctypes.POINTER(dbl), ctypes.POINTER(ctypes.c_longlong), dbl, ctypes.c_int]
    iw = (ctypes.c_longlong * max(1, f.sz_iw()))()
    w = (ctypes.c_double * max(1, f.sz_w()))()
    for point in points:
        inputs = [np.ascontiguousarray(np.atleast_1d(v), dtype=float) for v in point]
        outs = [np.zeros(f.numel_out(i)) for i in range(f.n_out())]
        arg = (dbl * max(1, f.sz_arg()))(*[a.ctypes.data_as(dbl) for a in inputs])
        res = (dbl * max(1, f.sz_res()))(*[o.ctypes.data_as(dbl) for o in outs])
        assert fn(arg, res, iw, w, 0) == 0
        want = [np.array(v).ravel() for v in f(*inputs)]
        for got, ref in zip(outs, want, strict=True):
            assert np.all(np.isfinite(ref)) and np.all(np.abs(got - ref) <= 1e-12 * np.maximum(1.0, np.abs(ref))), \
                (got, ref)


@pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
def test_generated_c_allocates_nothing_and_names_its_model(tmp_path):
    """The generated C calls no allocator; its header records the model's SHA-256, the
    law and its gains, and the work sizes as macros; the example fixed-rate loop compiles
    and runs with a bounded torque, printing the CPU time per step."""
    paths = generate("planar_two_link", with_default_gains("planar_two_link", "adaptive"), tmp_path)
    source = paths[0].read_text()
    assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", source)
    header = paths[2].read_text()
    sha = hashlib.sha256(Path(load("planar_two_link").source).read_bytes()).hexdigest()
    assert sha in header and "adaptive (4.2)-(4.3), K_i = 800" in header
    assert "Gamma in effect: " in header and "joint coordinates q1, q2 (rad, rad)" in header
    assert "not read by this law" in header and "does not check its inputs" in header
    assert "#define PLANAR_TWO_LINK_ADAPTIVE_STEP_SZ_W" in header
    exe = tmp_path / "loop"
    subprocess.run([CC, "-O2", str(paths[3]), str(paths[0]), "-lm", "-o", str(exe)], check=True, capture_output=True)
    peaks = []
    for steps in ("10000", "100000"):  # 10 s and 100 s of samples at 1 kHz
        out = subprocess.run([str(exe), steps, "1000"], capture_output=True, text=True, check=True).stdout
        m = re.match(steps + r" steps, [0-9.]+ ns CPU per step \([0-9.]+ ns wall, loop included\); "
                     r"max \|tau\| = (\S+), ", out)
        assert m, out
        peaks.append(float(m.group(1)))
    # a force oscillating about F_d keeps int F~, the estimates and tau bounded: the largest
    # |tau| of 100 s is that of the first 10 s (the old loop's fixed F = 1 N wound tau up to
    # 3e12 N m; F sampled at the sample instants, with a mean in its Euler sum, drifts too)
    assert math.isfinite(peaks[0]) and peaks[1] == pytest.approx(peaks[0], rel=1e-9), peaks


def test_a_step_without_every_gain_is_refused_and_with_default_gains_fills_them():
    """planar_two_link's file gives no adaptation gains: its adaptive step is refused in one
    line that names the groups and the remedy; with_default_gains gives it the rule's
    gains for the model's default scenario, exactly the Simulator's, and the step builds.
    Catches: a step built with gains missing."""
    model = load("planar_two_link")
    with pytest.raises(ValueError, match="no adaptation gain for") as exc:
        control_step(model, "adaptive")
    assert "with_default_gains" in str(exc.value)
    assert "\n" not in str(exc.value)
    law = with_default_gains(model, "adaptive")
    assert law.gains(model) == Simulator(model, "adaptive").controller.gains(model)
    assert len(law.gains(model)) == len(model.theta_names)
    assert control_step(model, law).numel_out(1) == model.n + len(model.theta_names)
    from apfc.controllers import PI

    pi = PI(K_i=7.0)
    assert with_default_gains(model, pi) is pi  # any other law as it is


def test_codegen_command_refuses_bad_input_in_one_line(tmp_path):
    """`apfc codegen` with an option of another law, an unknown parameter, an unwritable or
    empty --out, or an infinite gain (which reached the C code as inf): exit 2 and one
    line."""
    base = [sys.executable, "-m", "apfc.cli", "codegen"]
    for args, message in ((["--controller", "nonadaptive", "--K-p", "3", "--out", tmp_path], "--K-p: applies to"),
                          (["--controller", "pi", "--set", "zz=1", "--out", tmp_path], "unknown parameter"),
                          (["--controller", "pi", "--out", "/proc/apfc_nope"], "cannot write there"),
                          (["--controller", "adaptive", "--K-i", "inf", "--out", tmp_path], "positive and finite"),
                          (["--controller", "pi", "--out", ""], "--out: empty path")):
        res = subprocess.run(base + [str(a) for a in args], capture_output=True, text=True, cwd=REPO)
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and message in res.stderr, res.stderr


def test_bench_prints_the_step_three_ways():
    """`apfc bench --control-step` prints ns per step of the compiled C (timed in C), the
    buffer interface and a plain call, with ratios to the C step (no bench extra needed)."""
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "bench", "--control-step", "--runs", "1"],
                         capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 0, res.stderr
    for label in ("CasADi, buffer interface", "CasADi, plain call"):
        assert re.search(label + r"\s+[0-9.]+ ns", res.stdout), res.stdout
    if CC:
        assert re.search(r"compiled C \(timed in C\)\s+[0-9.]+ ns\s+1\.0x", res.stdout), res.stdout
