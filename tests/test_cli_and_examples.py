"""The command line and the examples, as a user runs them (subprocesses, headless)."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "MPLBACKEND": "Agg"}


def run(*args, cwd=ROOT, timeout=600):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd,
                          env=ENV, timeout=timeout)


def read_csv(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def test_simulate_writes_the_documented_columns(tmp_path):
    """`apfc simulate` writes run.csv with the documented columns (one theta_hat_* per
    parameter group, named after it) and run.events.csv with t,kind,switch."""
    out = tmp_path / "run.csv"
    res = run("-m", "apfc.cli", "simulate", "--controller", "adaptive", "--duration", "3", "--out", str(out))
    assert res.returncode == 0, res.stderr
    header, rows = read_csv(out)
    for col in ["t", "q", "qdot", "x", "F", "F_d", "int_F_err", "delta"]:
        assert col in header
    from apfc import load

    thetas = [c for c in header if c.startswith("theta_hat_")]
    assert thetas == ["theta_hat_" + i for i in load("single_link").theta_ids]  # THETA order
    assert set(thetas) == {"theta_hat_" + i for i in ("d_per_m", "d", "b_d_delta_per_m", "d_delta_k_per_m",
                                                       "d_delta_k_L_m_minus_L_r_per_m", "m_r")}
    assert float(rows[-1][0]) == 3.0 and len(rows) == 301 + 2 * 2  # grid + 2 rows per event
    eh, events = read_csv(tmp_path / "run.events.csv")
    assert eh == ["t", "kind", "switch"] and [e[1:] for e in events] == [["contact", "delta"], ["release", "delta"]]


def test_simulate_pi_has_no_theta_columns(tmp_path):
    """PI estimates nothing: its CSV has no theta_hat_* columns."""
    out = tmp_path / "pi.csv"
    assert run("-m", "apfc.cli", "simulate", "--controller", "pi", "--duration", "1", "--out", str(out)).returncode == 0
    header, _ = read_csv(out)
    assert not [c for c in header if c.startswith("theta_hat_")]


@pytest.mark.parametrize("args, message", [
    (["--controller", "pid"], "--controller: unknown controller 'pid'; choose one of adaptive, nonadaptive, pi"),
    (["--controller", "pi", "--duration", "-1"], "duration must be positive"),
    (["--controller", "pi", "--rtol", "0"], "rtol must be positive"),
    (["--controller", "pi", "--atol", "-1"], "atol must be positive"),
    (["--controller", "pi", "--model", "nosuch"], "unknown model 'nosuch'"),
])
def test_simulate_bad_input_is_one_line(tmp_path, args, message):
    """Bad input: a non-zero exit and a message, no Python or C++ traceback."""
    res = run("-m", "apfc.cli", "simulate", *args, "--out", str(tmp_path / "x.csv"))
    assert res.returncode != 0
    assert message in res.stderr
    assert "Traceback" not in res.stderr and "casadi" not in res.stderr.lower()


def test_simulate_initial_angle_outside_range_is_one_line(tmp_path):
    """q0 outside the mechanism's q_range: exit 2, one line naming the range."""
    res = run("-m", "apfc.cli", "simulate", "--controller", "adaptive", "--q0", "1.5707963267948966",
              "--out", str(tmp_path / "bad.csv"))
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "q_range = [-1.5, 1.5]" in res.stderr


def test_example_call_generated_functions():
    """The example that calls the generated functions runs and prints (3.7)'s value."""
    res = run("examples/call_generated_functions.py")
    assert res.returncode == 0, res.stderr
    assert "Phi . theta*" in res.stdout and "dPhi/d(q, qdot, F)" in res.stdout


def test_example_reproduce_figures(tmp_path):
    """The figures example writes fig3..fig6 headless (short horizon to stay quick)."""
    res = run("examples/reproduce_figures.py", str(tmp_path), "4")
    assert res.returncode == 0, res.stderr
    for n in range(3, 7):
        assert (tmp_path / f"fig{n}.png").stat().st_size > 10_000


def test_example_new_mechanism(tmp_path):
    """The new-user example writes a mechanism file, derives it, simulates the adaptive
    law on it and plots; the force converges."""
    res = run("examples/new_mechanism.py", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "pressing_link.py").is_file() and (tmp_path / "force.png").stat().st_size > 10_000
    final = float(res.stdout.split("final F - F_d = ")[1].split()[0])
    assert abs(final) < 1e-4


def test_reproduce_command(tmp_path):
    """`apfc reproduce` writes figures 3-6, prints a summary line per controller and writes
    the same summary to summary.txt (before: printed only)."""
    res = run("-m", "apfc.cli", "reproduce", "--out", str(tmp_path), "--duration", "6")
    assert res.returncode == 0, res.stderr
    for name in ["fig3_pi_force", "fig4_pi_angle", "fig5_adaptive_force", "fig6_adaptive_angle"]:
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    assert "pi " in res.stdout and "adaptive" in res.stdout and "settling" in res.stdout
    summary = (tmp_path / "summary.txt").read_text().splitlines()
    assert len(summary) == 3 and summary[0].startswith("controller") and all(line in res.stdout for line in summary)


def test_apfc_derive_check_via_the_apfc_command():
    """`apfc derive --check` (through apfc's own entry point) passes on this checkout."""
    res = run("-m", "apfc.cli", "derive", "--check")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "fresh" in res.stdout


def test_every_public_function_is_documented():
    """Each name in apfc.__all__, and each public method of the result and simulator
    classes, has a docstring."""
    import inspect

    import apfc

    missing = []
    for name in apfc.__all__:
        obj = getattr(apfc, name)
        if not inspect.getdoc(obj):
            missing.append(name)
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if not attr.startswith("_") and callable(member) and not inspect.getdoc(member):
                    missing.append(f"{name}.{attr}")
    assert not missing, missing


def test_example_paper_studies_quick(tmp_path):
    """The studies example (--quick: a 2 x 2 Gamma x K_i map and four Monte Carlo draws,
    10 s each) writes both tables and figures and prints a summary line for each."""
    res = run("examples/paper_studies.py", str(tmp_path), "--quick")
    assert res.returncode == 0, res.stderr
    for name in ("map", "monte_carlo"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
        header, rows = read_csv(tmp_path / f"{name}.csv")
        assert len(rows) == 4 and header[-1] == "settings_digest"
    assert res.stdout.count(" runs in ") == 2


def test_example_own_law(tmp_path):
    """examples/own_law.py, a law the project does not ship (explicit force control with
    force feed-forward): it runs on the paper's mechanism and settles in one contact
    (docs/tutorials/own-law.md: 1.5e-10 N, 16.66 s), draws its figures, runs sampled at
    1 kHz with noise, and writes its C step."""
    res = run("examples/own_law.py", str(tmp_path))
    assert res.returncode == 0, res.stderr
    row = next(line.split() for line in res.stdout.splitlines() if line.startswith("explicit "))
    assert abs(float(row[1])) < 1e-8 and row[2:] == ["16.66", "s", "1"], row
    assert (tmp_path / "explicit.force.png").stat().st_size > 10_000 and (tmp_path / "explicit.csv").is_file()
    sampled = float(res.stdout.split("0.01 N noise: final F - F_d = ")[1].split()[0])
    assert abs(sampled) < 0.05
    header = (tmp_path / "c" / "single_link_explicit_step_apfc.h").read_text()
    assert "Controller: explicit force control, K_p = 3, K_i = 2, K_v = 150." in header


CANARY_LAW = '''
from pathlib import Path
Path(__file__).with_name("imported").write_text("yes")  # importing this module runs this line

from apfc import Controller
from apfc.controllers.base import integral


class Pushy(Controller):
    name = "pushy"

    def __init__(self, K_i=5.0):
        self.K_i = float(K_i)

    def law(self, model, sig):
        return sig.F_d + self.K_i * integral(model, sig), sig.F_d - sig.F
'''


def test_a_law_of_your_own_from_the_command_line(tmp_path):
    """--controller MODULE:CLASS imports MODULE from the working folder (examples/:
    own_law:ExplicitForce) and runs the law as the Python API does (its final error, bit
    for bit), recording MODULE:CLASS; a scenario file or record naming one is refused in
    one line and its module is not imported (a file's text never runs code: the canary
    module writes a file when imported), while the flag over that record reruns it byte
    for byte; bad names are one line each. Catches: a file's controller imported."""
    from apfc import Simulator

    sys.path.insert(0, str(ROOT / "examples"))
    try:
        from own_law import ExplicitForce
    finally:
        sys.path.remove(str(ROOT / "examples"))
    res = run("-m", "apfc.cli", "simulate", "--controller", "own_law:ExplicitForce", "--duration", "3",
              "--out", str(tmp_path / "a.csv"), cwd=ROOT / "examples")
    assert res.returncode == 0, res.stderr
    import json

    rec = json.loads((tmp_path / "a.json").read_text())
    assert rec["controller"] == "own_law:ExplicitForce" and rec["K_i"] == 2.0
    want = Simulator("single_link", ExplicitForce()).run(3.0).summary()["final_F_minus_F_d"]
    assert rec["record"]["summary"]["final_F_minus_F_d"] == want
    again = run("-m", "apfc.cli", "simulate", "--scenario", str(tmp_path / "a.json"), "--out", str(tmp_path / "b.csv"),
                cwd=ROOT / "examples")
    assert again.returncode == 2 and again.stderr.count("\n") == 1, again.stderr
    assert "only --controller on the command line may" in again.stderr
    again = run("-m", "apfc.cli", "simulate", "--scenario", str(tmp_path / "a.json"), "--controller",
                "own_law:ExplicitForce", "--out", str(tmp_path / "b.csv"), cwd=ROOT / "examples")
    assert again.returncode == 0 and (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    (tmp_path / "canary.py").write_text(CANARY_LAW)
    (tmp_path / "s.toml").write_text('controller = "canary:Pushy"\nduration = 0.5\n')
    res = run("-m", "apfc.cli", "simulate", "--scenario", "s.toml", "--out", "c.csv", cwd=tmp_path)
    assert res.returncode == 2 and "names a module to import" in res.stderr and not (tmp_path / "imported").exists()
    res = run("-m", "apfc.cli", "simulate", "--controller", "canary:Pushy", "--duration", "0.5", "--out", "c.csv",
              cwd=tmp_path)
    assert res.returncode == 0 and (tmp_path / "imported").read_text() == "yes", res.stderr
    for spec, message in (("nosuch:Law", "no module named 'nosuch'"), ("canary:Nope", "canary has no 'Nope'"),
                          ("os:path", "os.path is not a subclass of apfc.Controller"),
                          ("canary:", "expected pi, nonadaptive, adaptive or MODULE:CLASS")):
        res = run("-m", "apfc.cli", "simulate", "--controller", spec, "--out", "d.csv", cwd=tmp_path)
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and message in res.stderr, (spec, res.stderr)


def test_a_run_still_bouncing_at_its_end_says_what_is_likely(tmp_path):
    """An adaptive run on a lightly damped spring (b = 0.2 N s/m: nine contacts in 40 s,
    the last at 38.2 s, 0.009 N off, not settled) gave a summary and no hint; now a note
    names the likely cause and what may settle it. The paper's run (settled at 20.66 s
    after 13 contacts) gets none. Catches the note missing, and a note on a settled run."""
    bouncy = run("-m", "apfc.cli", "simulate", "--controller", "adaptive", "--set", "b=0.2",
                 "--out", str(tmp_path / "b.csv"))
    assert bouncy.returncode == 0, bouncy.stderr
    assert "not settled after 9 contacts, the last in the run's final 10 %" in bouncy.stderr
    assert "lightly damped contact" in bouncy.stderr and "--theta0" in bouncy.stderr
    paper = run("-m", "apfc.cli", "simulate", "--controller", "adaptive", "--out", str(tmp_path / "p.csv"))
    assert paper.returncode == 0 and "note:" not in paper.stderr, paper.stderr


def test_apfc_gains_prints_the_gains_of_the_scenario_at_hand(tmp_path):
    """The rule's gains depend on the scenario (its nominal run): `apfc derive` printed a
    [gamma] table for the model's default scenario only, and pasting it fixed gains for a
    scenario the user never ran. `apfc gains` prints them for the flags given, its header
    and table comment naming the scenario; a doubled F_d gives other rule gains, a
    --gamma is marked given, and the table is valid TOML to paste. Catches a table of the
    default scenario printed whatever the flags, and a given gain replaced by the rule's."""
    import tomllib

    default = run("-m", "apfc.cli", "gains", "--model", "cartesian_hertz")
    other = run("-m", "apfc.cli", "gains", "--model", "cartesian_hertz", "--F-d", "4;-40", "--gamma", "b2=7")
    assert default.returncode == 0 and other.returncode == 0, (default.stderr, other.stderr)
    assert "F_d = 2, -20 N" in default.stdout.splitlines()[0] and "F_d = 4, -40 N" in other.stdout.splitlines()[0]

    def table(out):
        return tomllib.loads(out[out.index("[gamma]"):])["gamma"]

    a, b = table(default.stdout), table(other.stdout)
    from apfc import load

    assert set(a) == set(b) == set(load("cartesian_hertz").theta_names)
    assert b["b2"] == 7.0 and "b2" in other.stdout and "(given)" in other.stdout
    assert all(a[k] != b[k] for k in a if k != "b2")  # the rule ran over the other scenario
    res = run("-m", "apfc.cli", "gains", "--controller", "pi")
    assert res.returncode == 2 and "only the adaptive law has adaptation gains" in res.stderr


def test_a_bouncing_run_whose_force_settles_is_not_called_settled(tmp_path):
    """The non-adaptive law on a lightly damped wall (b = 1 N s/m) holds F = F_d from
    t = 0 while the mass makes ten contacts, the last at 38.2 s: the summary line said
    'settles at 0 s'. It says what settled (the force) and that the contacts go on. The
    paper's adaptive run (its last contact before F settles) says the force settled and
    nothing of contacts after it. Catches 'settles' said of a run whose mass still bounces."""
    bouncy = run("-m", "apfc.cli", "simulate", "--controller", "nonadaptive", "--set", "b=1",
                 "--out", str(tmp_path / "b.csv"))
    assert bouncy.returncode == 0, bouncy.stderr
    assert "settles at" not in bouncy.stdout
    assert ("F within 2 % of F_d from 0 s on, but the contacts go on: 10 after that, the last at 38.22 s, "
            "in the run's final 10 %") in bouncy.stdout
    paper = run("-m", "apfc.cli", "simulate", "--controller", "adaptive", "--out", str(tmp_path / "p.csv"))
    assert "13 contact(s)" in paper.stdout and "F within 2 % of F_d from 20.66 s on;" in paper.stdout
