"""Scenarios from the command line: flags and files, a run record that reproduces the
run, force trajectories, gains by any spelling, default gains, one-line errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from apfc import Simulator
from apfc.scenario import Scenario, ScenarioError

ROOT = Path(__file__).resolve().parent.parent


def apfc(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "apfc.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env={**os.environ, "MPLBACKEND": "Agg"}, timeout=600)


def test_flags_override_the_file_and_the_record_reruns_the_run(tmp_path):
    """A scenario file with flags over it; the run's JSON holds every setting in effect
    (all parameters, all six gains, the initial estimates) and --scenario run.json gives
    the same CSV, byte for byte."""
    (tmp_path / "s.toml").write_text('controller = "adaptive"\nduration = 2.0\nK_i = 500\n'
                                     '[set]\nk = 1200\n[gamma]\n"d*k*delta/m" = 400\n')
    res = apfc("simulate", "--scenario", tmp_path / "s.toml", "--duration", 3, "--set", "m=4.5",
               "--theta0", "d/m=1.5", "--out", tmp_path / "a.csv")
    assert res.returncode == 0, res.stderr
    rec = json.loads((tmp_path / "a.json").read_text())
    assert rec["duration"] == 3.0 and rec["K_i"] == 500.0  # the flag won, the file's K_i stayed
    assert rec["set"]["k"] == 1200.0 and rec["set"]["m"] == 4.5 and len(rec["set"]) == 9
    assert rec["gamma"]["d*delta*k/m"] == 400.0 and rec["gamma"]["d/m"] == 10.0 and len(rec["gamma"]) == 6
    assert rec["theta0"]["d/m"] == 1.5 and rec["record"]["status"] == "ok"
    assert len(rec["record"]["model_sha256"]) == 64 and rec["record"]["versions"]["casadi"]
    again = apfc("simulate", "--scenario", tmp_path / "a.json", "--out", tmp_path / "b.csv")
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert (tmp_path / "a.events.csv").read_bytes() == (tmp_path / "b.events.csv").read_bytes()


def test_a_force_trajectory_is_tracked():
    """F_d(t) = 2 + 0.5 sin(2 t): under the non-adaptive law F follows it exactly (1e-8 N,
    through contacts); under the adaptive law the error falls below 1e-3 N late in the run."""
    ex = Simulator("single_link", "nonadaptive", F_d="2 + 0.5*sin(2*t)").run(8.0)
    assert len(ex.events) >= 2 and np.allclose(ex.F_d, 2 + 0.5 * np.sin(2 * ex.t), atol=1e-12)
    assert np.max(np.abs(ex.F - ex.F_d)) < 1e-8
    ad = Simulator("single_link", "adaptive", F_d="2 + 0.5*sin(2*t)").run(40.0)
    assert np.max(np.abs(ad.F - ad.F_d)[ad.t > 35]) < 1e-3
    with pytest.raises(ValueError, match="tracks F_d"):
        Simulator("single_link", "nonadaptive", F_d="2 + t").run(1.0, F_d=3.0)


def test_gains_and_estimates_are_matched_by_symbolic_equality():
    """'d*k*delta/m' and 'delta*d*k/m' are the group printed 'd*delta*k/m'; a group that
    is not one (d*k/m: delta missing) is refused naming the groups."""
    sc = Scenario()
    sc.update({"controller": "adaptive", "gamma": {"d*k*delta/m": 123.0}, "theta0": {"delta*d*k/m": 7.0}},
              lambda k: f"--{k}")
    sim, _ = sc.simulator()
    assert sim.controller.gains(sim.model)["d*delta*k/m"] == 123.0
    assert sim.controller.initial_state(sim.model)[1 + sim.model.theta_index("d*delta*k/m")] == 7.0
    sc.update({"gamma": {"d*k/m": 1.0}}, lambda k: f"--{k}")
    with pytest.raises(ScenarioError,
                       match=r"--gamma: 'd\*k/m' is not a parameter group of single_link; .*groups are d/m, d, "):
        sc.simulator()


def test_default_gains_are_used_printed_and_recorded(tmp_path):
    """A mechanism without [gamma]: the run uses apfc.gains' defaults, prints them in one
    line and records them; with the paper's mechanism stripped of its table the rule
    gives the two contact groups 1927 and 1550 (the paper: 1000, 1000) and converges."""
    from derive.codegen import write
    from derive.mechanisms import FOLDER
    from derive.mechfile import load

    text = (FOLDER / "single_link.toml").read_text()
    f = tmp_path / "bare.toml"
    f.write_text(text[:text.index("[gamma]")].replace('name = "single_link"', 'name = "bare_link"'))
    (path,) = write([load(f)], tmp_path)
    res = apfc("simulate", "--model", path, "--controller", "adaptive", "--out", tmp_path / "r.csv")
    assert res.returncode == 0, res.stderr
    line = [s for s in res.stdout.splitlines() if s.startswith("default adaptation gains")]
    assert len(line) == 1 and "d*delta*k/m = 1927" in line[0] and "d*delta*k*(L_m - L_r)/m = 1550" in line[0]
    rec = json.loads((tmp_path / "r.json").read_text())
    assert set(rec["record"]["default_gains"]) == set(rec["gamma"]) and len(rec["gamma"]) == 6
    assert abs(rec["record"]["summary"]["final_F_minus_F_d"]) < 1e-6


@pytest.mark.parametrize("args, message", [
    (["--controller", "adaptive", "--set", "mass=3"], "--set: 'mass' is not a parameter of single_link"),
    (["--controller", "adaptive", "--set", "k"], "--set: expected NAME=NUMBER, got 'k'"),
    (["--controller", "adaptive", "--K-p", "2"], "--K-p: applies to the pi law only, not adaptive"),
    (["--controller", "pi", "--gamma", "d/m=3"], "--gamma: applies to the adaptive law only"),
    (["--controller", "pi", "--F-d", "2 + foo(t)"], "--F-d: column 5: function 'foo' is not allowed"),
    (["--controller", "pi", "--F-d", "2 + x"], "--F-d: column 5: name 'x' is not known here (names: t)"),
    (["--controller", "pi", "--K-i", "-3"], "--K-i: K_i must be positive"),
    (["--controller", "adaptive", "--gamma", "d/m=0"], "--gamma: gamma[d/m] must be positive"),
    (["--model", "nosuch", "--controller", "pi"], "--model: unknown model 'nosuch'"),
    ([], "--controller: required"),
])
def test_bad_settings_are_one_line_naming_the_flag(tmp_path, args, message):
    """Each bad flag: exit 2, one line naming the flag, nothing written."""
    res = apfc("simulate", *args, "--out", tmp_path / "x.csv")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert message in res.stderr and not (tmp_path / "x.csv").exists()


def test_bad_scenario_files_name_the_field(tmp_path):
    """A typo is an unknown setting with the nearest valid one; a wrong type is named;
    a record whose model changed since is refused."""
    cases = {'controler = "pi"\n': "s.toml: controler: unknown setting; did you mean 'controller'?",
             'controller = "pi"\nduration = "long"\n': "s.toml: duration: expected float, got str 'long'",
             'controller = "pi"\n[set]\nk = "stiff"\n': "s.toml: set: k: expected a finite number"}
    for text, message in cases.items():
        (tmp_path / "s.toml").write_text(text)
        res = apfc("simulate", "--scenario", tmp_path / "s.toml", "--out", tmp_path / "x.csv")
        assert res.returncode == 2 and message in res.stderr, res.stderr
    model = tmp_path / "m.py"
    model.write_text((ROOT / "generated" / "single_link.py").read_text())
    assert apfc("simulate", "--model", model, "--controller", "pi", "--duration", 1, "--out",
                tmp_path / "a.csv").returncode == 0
    text = model.read_text()
    model.write_text(text + "\n# edited\n")  # a hand edit: refused when loaded
    res = apfc("simulate", "--scenario", tmp_path / "a.json", "--model", model, "--out", tmp_path / "b.csv")
    assert res.returncode == 2 and "modified since apfc derive wrote it" in res.stderr
    model.write_text((ROOT / "generated" / "cubic_spring.py").read_text())  # a valid module, another one
    res = apfc("simulate", "--scenario", tmp_path / "a.json", "--model", model, "--out", tmp_path / "b.csv")
    assert res.returncode == 2 and "the model changed since this run was recorded" in res.stderr


def test_a_solver_stop_writes_partial_results_and_a_failed_record(tmp_path):
    """theta_hat_(d/m)(0) = (d + m)/m = 5 makes the force loop singular at t = 0: one
    error line, exit 1, and the CSV, events and a record with status 'failed' written."""
    res = apfc("simulate", "--controller", "adaptive", "--theta0", "d/m=5", "--out", tmp_path / "bad.csv")
    assert res.returncode == 1
    errors = [line for line in res.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and "ill-posed at t=0 s" in errors[0] and "Traceback" not in res.stderr
    assert (tmp_path / "bad.csv").is_file() and (tmp_path / "bad.events.csv").is_file()
    assert json.loads((tmp_path / "bad.json").read_text())["record"]["status"] == "failed"


@pytest.mark.parametrize("args", [
    ["--controller", "adaptive", "--sensor-stiffness", "1e6", "--sensor-damping", "1000", "--duration", 2],
    ["--controller", "nonadaptive", "--K-i", 50, "--rate", 1000, "--noise-F", 0.01, "--noise-q", 1e-4,
     "--seed", 3, "--tau-max", 500, "--duration", 2],
    ["--model", "planar_two_link", "--controller", "adaptive", "--duration", 1],
    ["--controller", "adaptive", "--rate", 1000, "--noise-F", 0.01, "--record-every", 7, "--no-batches", "--no-jit",
     "--duration", 1],
], ids=["sensed", "sampled", "n-joint-start", "sampled-thinned-cvodes"])
def test_the_record_of_every_kind_of_run_reruns_it_byte_for_byte(tmp_path, args):
    """A compliant sensor's run, a sampled run with noise, saturation and a seed, and an
    n-joint run of its mechanism file's [start] (F_d = 10 N, 10 N; q0 = 0, 1.5 rad): each
    run's record holds what made it (the sensor's damping, the noise seed, the F_d in
    effect) and --scenario run.json gives the same CSV and events, byte for byte.
    A thinned sampled run through CVODES keeps record_every, batches and jit in its record.
    Catches: a record that drops a setting (a sensed run re-run undamped, a noisy run with
    seed 0, F_d re-run at the default 2 N, a thinned run re-run whole), or refuses its own
    rate and dt."""
    res = apfc("simulate", *args, "--out", tmp_path / "a.csv")
    assert res.returncode == 0, res.stderr
    rec = json.loads((tmp_path / "a.json").read_text())
    again = apfc("simulate", "--scenario", tmp_path / "a.json", "--out", tmp_path / "b.csv")
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert (tmp_path / "a.events.csv").read_bytes() == (tmp_path / "b.events.csv").read_bytes()
    if "--sensor-damping" in args:
        assert (rec["sensor_stiffness"], rec["sensor_damping"]) == (1e6, 1000.0)
    if "--tau-max" in args:
        assert (rec["rate"], rec["seed"], rec["noise_F"], rec["tau_max"], rec["dt"]) == (1000.0, 3, 0.01, 500.0, 0.001)
    if "--record-every" in args:
        assert (rec["record_every"], rec["batches"], rec["jit"]) == (7, False, False)
    if "planar_two_link" in args:
        assert rec["F_d"] == [10.0, 10.0] and rec["q0"] == [0.0, 1.5]


def test_a_scenario_file_names_its_model_relative_to_itself_and_flags_beat_start(tmp_path):
    """model = "m.py" in a scenario file is the file beside it, whatever the working folder:
    the refusal to load a module a file names (it is code) gives that path to pass as
    --model; and a flag overrides the mechanism file's [start] (planar_two_link: q0 = 0,
    1.5 rad). Catches: the model path read from the working folder; [start] overriding flags."""
    folder = tmp_path / "study"
    folder.mkdir()
    (folder / "m.py").write_text((ROOT / "generated" / "planar_two_link.py").read_text())
    (folder / "s.toml").write_text('model = "m.py"\ncontroller = "nonadaptive"\nduration = 0.5\n')
    res = apfc("simulate", "--scenario", folder / "s.toml", "--out", tmp_path / "a.csv", cwd=tmp_path)
    assert res.returncode == 2 and f"give --model {folder / 'm.py'}" in res.stderr, res.stderr
    res = apfc("simulate", "--scenario", folder / "s.toml", "--model", folder / "m.py", "--q0", "0.1,1.2",
               "--out", tmp_path / "a.csv", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    rec = json.loads((tmp_path / "a.json").read_text())
    assert Path(rec["model"]) == (folder / "m.py").resolve() and rec["q0"] == [0.1, 1.2]
    assert rec["F_d"] == [10.0, 10.0]  # [start] fills what no flag gives
