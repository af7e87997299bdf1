"""What the fourth attack found on the door's side (issue 32): laws of one's own whose torque
switches on F, refusals that were failed rows or blamed the wrong flag, long or odd paths,
and what killed processes leave behind. Each test names the hole it closes and was run
against the code before its fix, where it failed."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from apfc import Controller, Simulator, load
from apfc.cli import main as cli
from apfc.closed_loop import build

ROOT = Path(__file__).resolve().parent.parent


class _Law(Controller):
    """A law whose torque is ``torque(sig)`` and whose only state is int F~."""

    name = "piecewise"

    def __init__(self, torque):
        self.torque = torque

    def law(self, model, sig):
        return self.torque(sig), sig.F_d - sig.F


PIECEWISE = {
    "if_else": lambda s: ca.if_else(s.F < s.F_d, 3.0, 1.0),
    "sign": lambda s: ca.sign(s.F_d - s.F),
    "floor": lambda s: ca.floor(s.F / 0.5) * 0.5,
    "fmax": lambda s: ca.fmax(s.F, 1.0) + 2.0 * s.F,
    "a branch affine in F": lambda s: ca.if_else(s.F > 1.0, 2.0 * s.F + 1.0, 2.0 * s.F),
}


@pytest.mark.parametrize("kind", sorted(PIECEWISE))
def test_a_torque_that_switches_on_F_is_refused(kind):
    """A torque piecewise constant or piecewise affine in F passed the affinity check (its
    Jacobian in F is zero or constant), and the plant was then solved with the torque of
    one branch while the CSV showed another's (3.0 drove the run where the CSV said 1.0).
    It is refused, naming the operation, for the rigid loop."""
    with pytest.raises(ValueError, match="the torque switches on the measured force F"):
        build(load("single_link"), _Law(PIECEWISE[kind]))


def test_a_torque_switching_on_states_or_F_d_is_accepted_and_on_F_with_a_sensor():
    """What is not refused: a switch on a state, on t or on F_d (the loop stays affine in F),
    and any switch on F with a compliant sensor, where F is a function of the states.
    Catches a check that refuses every if_else."""
    model = load("single_link")
    build(model, _Law(lambda s: ca.if_else(s.q[0] > 0.5, 2.0, 1.0) * s.F + ca.if_else(s.t > 1, s.F_d, 0)))
    build(model, _Law(lambda s: ca.if_else(s.q[0] > 0.5, s.F, 2.0 * s.F)))  # branches affine in F, switched on q
    from apfc.closed_loop import Sensor

    build(model, _Law(PIECEWISE["if_else"]), sensor=Sensor(1e5, 100.0))


def _terms():
    """Random torque laws: sums of terms affine in F, or switching on F, or on a state."""
    F_free = st.sampled_from(["K*F", "K*F_d", "K*z", "K", "K*q"])
    switching = st.sampled_from(["if_else(F < F_d, K, 1)", "sign(F_d - F)*K", "floor(F/K)",
                                 "fmin(F, K)", "if_else(F > K, F, 2*F)", "fabs(F - F_d)*K"])
    on_state = st.sampled_from(["if_else(q > K, F, 2*F)", "sign(z)*K", "fmax(q, K)*F"])
    return st.lists(st.tuples(st.one_of(F_free, switching, on_state), st.floats(0.1, 5.0)), min_size=1, max_size=4)


def _torque(terms):
    def torque(s):
        env = {"F": s.F, "F_d": s.F_d, "z": s.xc[0], "q": s.q[0], "if_else": ca.if_else, "sign": ca.sign,
               "floor": ca.floor, "fmin": ca.fmin, "fmax": ca.fmax, "fabs": ca.fabs}
        total = 0
        for text, k in terms:
            total = total + eval(text, {"__builtins__": {}}, {**env, "K": k})  # noqa: S307 - the test's own text
        return total
    return torque


@settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(terms=_terms())
def test_a_random_law_is_refused_or_the_run_is_driven_by_the_torque_it_reports(terms):
    """Random laws of one's own, sums of terms affine in F, switching on F, or switching on a
    state: either the loop is refused, or the plant is driven by the very torque the run
    reports: the force the plant gives for the reported torque at each row is the reported
    force (to 1e-6 relative). Catches any torque the affinity checks let through whose
    value at the solved F is not the one the plant was solved with (the piecewise laws of
    round 4 fail it at a quarter to a half of their rows)."""
    model = load("single_link")
    try:
        sim = Simulator(model, _Law(_torque(terms)), F_d=2.0)
    except ValueError as err:
        assert "switches on the measured force" in str(err) or "not affine" in str(err), err  # noqa: PT017 - refused is one right outcome
        return
    from apfc.simulate import SimulationError

    try:
        r = sim.run(5.0)  # long enough to press on the spring: F crosses F_d, where the switches act
    except SimulationError as err:
        r = err.result
    p = model.params()
    for i in range(0, len(r.t), 3):
        s = r.switches[i][:len(model.switches)]
        _, F, _, _ = (np.array(v).ravel() for v in model.plant(r.q[i], r.qdot[i], p, s, r.tau[i], 0.0))
        assert abs(F[0] - r.F[i]) <= 1e-6 * max(1.0, abs(r.F[i])), (terms, r.t[i], F[0], r.F[i])


def test_a_law_with_rate_and_no_K_i_runs(tmp_path, capsys, monkeypatch):
    """--rate with a law of one's own that has no K_i attribute: AttributeError ("no
    attribute 'K_i'") from the note about h K_i. Now the run completes."""
    (tmp_path / "nokilaw.py").write_text("from apfc import Controller\n\nclass Law(Controller):\n    name = 'noki'\n\n"
                                         "    def law(self, model, sig):\n        return sig.F_d + 0 * sig.F, "
                                         "sig.F_d - sig.F\n")
    monkeypatch.chdir(tmp_path)
    status = cli(["simulate", "--controller", "nokilaw:Law", "--rate", "1000", "--duration", "0.2",
                  "--out", str(tmp_path / "r.csv")])
    sys.modules.pop("nokilaw", None)
    assert status == 0, capsys.readouterr().err


def test_an_initial_state_of_the_wrong_size_is_one_line(tmp_path, capsys, monkeypatch):
    """initial_state returning 3 values for the law's 1 state: numpy's 'could not
    broadcast' traceback; now one line naming the class, the method and the sizes."""
    (tmp_path / "sizelaw.py").write_text(
        "from apfc import Controller\n\nclass Law(Controller):\n    name = 'size'\n\n"
        "    def initial_state(self, model, int_F_err0=0.0):\n        return [0.0, 0.0, 0.0]\n\n"
        "    def law(self, model, sig):\n        return sig.F_d + 0 * sig.F, sig.F_d - sig.F\n")
    monkeypatch.chdir(tmp_path)
    status = cli(["simulate", "--controller", "sizelaw:Law", "--duration", "0.2", "--out", str(tmp_path / "r.csv")])
    sys.modules.pop("sizelaw", None)
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1, err
    assert "sizelaw:Law: its initial_state(...) returned shape (3,)" in err, err


def test_a_duration_that_is_not_positive_is_refused_before_any_run(tmp_path, capsys):
    """sweep --duration -1 ran its rows, each failed; simulate --duration -1 with a model of
    one's own blamed --controller. Both are one line naming --duration, exit 2, and the
    sweep writes no table."""
    cli(["derive", str(ROOT / "derive" / "mechanisms" / "single_link.toml"), "--out", str(tmp_path)])
    capsys.readouterr()
    for args in (["sweep", "--controller", "pi", "--duration", "-1", "--grid", "K_i=1,2", "--workers", "1",
                  "--out", str(tmp_path / "s.csv")],
                 ["simulate", "--model", str(tmp_path / "single_link.py"), "--controller", "pi", "--duration", "-1",
                  "--out", str(tmp_path / "r.csv")],
                 ["sweep", "--controller", "pi", "--grid", "duration=1,-2", "--workers", "1",
                  "--out", str(tmp_path / "s.csv")]):
        status = cli(args)
        err = capsys.readouterr().err
        assert status == 2 and err.count("\n") == 1 and "duration must be positive" in err, err
    assert not (tmp_path / "s.csv").exists()


def test_a_gain_axis_a_law_of_ones_own_does_not_take_is_refused(tmp_path, capsys, monkeypatch):
    """sweep --grid K_i=... with a law whose constructor takes no K_i ran failed rows; the
    axis is refused before any run, naming it."""
    (tmp_path / "fixedlaw.py").write_text("from apfc import Controller\n\nclass Law(Controller):\n"
                                          "    name = 'fixed'\n\n"
                                          "    def law(self, model, sig):\n        return sig.F_d + 0 * sig.F, "
                                          "sig.F_d - sig.F\n")
    monkeypatch.chdir(tmp_path)
    status = cli(["sweep", "--controller", "fixedlaw:Law", "--grid", "K_i=1,2", "--duration", "0.2", "--workers", "1",
                  "--out", str(tmp_path / "s.csv")])
    sys.modules.pop("fixedlaw", None)
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "axis K_i: the law fixedlaw:Law does not take K_i" in err, err
    assert not (tmp_path / "s.csv").exists()


def test_a_model_path_that_is_long_a_folder_or_a_fifo_is_one_short_line(tmp_path, capsys):
    """A --model path of 60 kB printed a 60 kB line; a folder or a FIFO named .py was 'no
    such file'. Now: the path elided to 160 characters, and 'is a folder' or 'is not a
    regular file'."""
    folder = tmp_path / "dir.py"
    folder.mkdir()
    fifo = tmp_path / "fifo.py"
    os.mkfifo(fifo)
    long = str(tmp_path) + "/" + "a/" * 30000 + "x.py"
    for model, text in ((folder, "is a folder"), (fifo, "is not a regular file"), (long, "File name too long")):
        status = cli(["simulate", "--model", str(model), "--controller", "pi", "--out", str(tmp_path / "r.csv")])
        err = capsys.readouterr().err
        assert status == 2 and err.count("\n") == 1 and text in err and len(err) < 400, err


def test_derive_check_of_a_folder_that_is_not_one_is_refused(tmp_path, capsys):
    """derive --check --out afile/x said the folder was stale (and printed every module as
    a diff from nothing); a missing folder likewise. Now one line, exit 2."""
    (tmp_path / "afile").write_text("")
    for out in (tmp_path / "afile" / "x", tmp_path / "missing"):
        status = cli(["derive", "--check", "--out", str(out)])
        captured = capsys.readouterr()
        assert status == 2 and captured.err.count("\n") == 1 and "does not exist" in captured.err, captured.err
        assert captured.out == ""


def test_run_gains_must_be_a_table_naming_each_group_once():
    """run(gains=[1, 2]) was an AttributeError; run(gains={"gamma": {"d/m": 5, "1/m*d": 7}})
    set one group twice, the second spelling silently winning."""
    sim = Simulator("single_link", "adaptive", tunable=True)
    with pytest.raises(ValueError, match=re.escape("gains: expected {name: value}")):
        sim.run(0.1, gains=[1, 2])
    with pytest.raises(ValueError, match="'d/m' and '1/m\\*d' name the same parameter group 'd/m'"):
        sim.run(0.1, gains={"gamma": {"d/m": 5, "1/m*d": 7}})


def test_what_a_killed_process_left_is_removed_by_the_next(tmp_path):
    """A run killed while writing (SIGKILL: no clean-up) left its hidden temporary file (one
    of 3.76 GB was found), and killed processes left apfc-jit-* build folders in the temp
    folder (over a hundred in ten minutes). The next write of that file, and the next
    build, remove them; a live process's are kept."""
    code = ("import sys, time\nfrom apfc.files import atomic\nfrom apfc import jit\n"
            "jit._workdir()\nwith atomic(sys.argv[1]) as fh:\n    fh.write('x' * 1000); fh.flush(); time.sleep(60)\n")
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    target = tmp_path / "out.csv"
    proc = subprocess.Popen([sys.executable, "-c", code, str(target)], env=env)
    deadline = time.monotonic() + 30
    while not list(tmp_path.glob(".out.csv.*.tmp")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(tmp_path.glob(".out.csv.*.tmp")) and list(tmp_path.glob("apfc-jit-*"))
    live = subprocess.Popen([sys.executable, "-c", "import time\nfrom apfc import jit\njit._workdir()\ntime.sleep(60)"],
                            env=env)
    try:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        while len(list(tmp_path.glob("apfc-jit-*"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        subprocess.run([sys.executable, "-c", ("from apfc.files import atomic\nfrom apfc import jit\n"
                                               f"jit._workdir()\nwith atomic({str(target)!r}) as fh:\n"
                                               "    fh.write('y')\n")], env=env, check=True)
        assert not list(tmp_path.glob(".out.csv.*.tmp")) and target.read_text() == "y"
        left = sorted(p.name for p in tmp_path.glob("apfc-jit-*"))
        assert left == [p for p in left if p.startswith(f"apfc-jit-{live.pid}-")] and len(left) == 1, left
    finally:
        live.kill()
        live.wait()


def test_a_check_that_finds_no_mechanism_fails(tmp_path, capsys, monkeypatch):
    """Installed from a wheel without the built-in mechanism files, `apfc derive --check`
    said "generated is fresh (0 mechanism(s))": a check that checked nothing. Now it fails,
    exit 2, saying it found none (and the wheel ships them: .ci/run installs one)."""
    import derive.mechanisms

    monkeypatch.setattr(derive.mechanisms, "files", list)
    for args in (["derive", "--check"], ["derive", "--out", str(tmp_path)]):
        status = cli(args)
        captured = capsys.readouterr()
        assert status == 2 and "no mechanism found" in captured.err and "fresh" not in captured.out, captured


def test_apfc_version(capsys):
    """`apfc --version` was an error ('the following arguments are required: command')."""
    from apfc import __version__

    assert cli(["--version"]) == 0 and capsys.readouterr().out == f"apfc {__version__}\n"


def test_a_law_of_an_expression_of_a_free_symbol_is_one_line(tmp_path, capsys, monkeypatch):
    """A law whose torque holds a symbol that is none of the signals (ca.SX.sym('k') where a
    number was meant) failed deep in CasADi ('... free variables ...'); now one line naming
    the law and the symbol."""
    (tmp_path / "freelaw.py").write_text(
        "import casadi as ca\nfrom apfc import Controller\n\nclass Law(Controller):\n    name = 'free'\n\n"
        "    def law(self, model, sig):\n        return ca.SX.sym('k') * (sig.F_d - sig.F), sig.F_d - sig.F\n")
    monkeypatch.chdir(tmp_path)
    status = cli(["simulate", "--controller", "freelaw:Law", "--duration", "0.2", "--out", str(tmp_path / "r.csv")])
    sys.modules.pop("freelaw", None)
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "an expression of the symbol 'k'" in err, err
