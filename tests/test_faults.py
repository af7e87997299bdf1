"""The fault matrix: every command of ``apfc``, enumerated from its parser, against every
class of fault: SIGINT and SIGTERM at several moments (import time included), a full disk,
a missing, truncated or foreign input file, and a law of one's own whose method fails.
Each cell asserts the exit status, one line on stderr, no traceback and no partial or
hidden temporary file left behind.

A command added to the parser fails ``test_every_command_is_in_the_matrix`` until it has
a row in each table below, so a new surface is covered the day it is added. Each table
says, per command, why a cell does not apply (a command with no input file, or no
--controller for a law of one's own).

Signals and the full disk run the real command in a child process (``python -m
apfc.cli``); input files and laws run in this process through the same door
(``apfc.cli.main``, the door), which is faster and sees the same code.
"""

import argparse
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from apfc.cli import main as cli

ROOT = Path(__file__).resolve().parent.parent
SIGNALS = {"SIGINT": (signal.SIGINT, 130, "interrupted (SIGINT)"),
           "SIGTERM": (signal.SIGTERM, 143, "terminated (SIGTERM)")}


def commands() -> list[str]:
    """The sub-commands of ``apfc``, as its parser has them."""
    from apfc.cli.commands import parser

    sub = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sorted(sub.choices)


# -- the tables ------------------------------------------------------------------------------------
# WORK: arguments of an invocation that works for a while (OUT: a folder for its outputs),
# and whether it lasts long enough (over 5 s here) for a signal to land in its work, not
# only in its imports and set-up.
WORK = {
    "derive": (["derive", "tests/data/four_link.toml", "--out", "OUT"], True),  # a four-link arm: about 50 s
    # (two two-joint mechanisms took 5 s here and under 4 s in CI: they raced the 4 s moment)
    "simulate": (["simulate", "--controller", "adaptive", "--rate", "10000", "--no-batches", "--out", "OUT/r.csv"],
                 True),
    "analyze": (["analyze", "--controller", "adaptive", "--json", "OUT/a.json"], False),  # about a second
    "sweep": (["sweep", "--controller", "nonadaptive", "--rate", "10000", "--no-batches", "--duration", "8",
               "--grid", "K_i=1,2", "--workers", "1", "--out", "OUT/s.csv"], True),
    "gains": (["gains", "--controller", "adaptive"], False),  # under a second
    "reproduce": (["reproduce", "--out", "OUT"], True),
    "bench": (["bench", "--control-step", "--runs", "10"], True),
    "codegen": (["codegen", "--controller", "adaptive", "--out", "OUT"], False),  # under a second
    "plot": (["plot", "RUN", "--out", "OUT"], False),  # a few seconds for a short run's figures
    "identify": (["identify", "RUN", "--json", "OUT/i.json"], False),  # under a second
}
# SMALL: an invocation that writes files (the full-disk cell), stdout to a file too.
SMALL = {
    "derive": ["derive", "derive/mechanisms/single_link.toml", "--out", "OUT"],
    "simulate": ["simulate", "--controller", "pi", "--duration", "1", "--out", "OUT/r.csv"],
    "analyze": ["analyze", "--controller", "adaptive", "--no-margins", "--json", "OUT/a.json"],
    "sweep": ["sweep", "--controller", "pi", "--duration", "0.5", "--grid", "K_i=1,2", "--workers", "1",
              "--out", "OUT/s.csv"],
    "gains": ["gains", "--controller", "adaptive"],  # writes only its table, to stdout
    "reproduce": ["reproduce", "--duration", "1", "--out", "OUT"],
    "bench": ["bench", "--control-step", "--runs", "1"],  # writes only its report, to stdout
    "codegen": ["codegen", "--controller", "pi", "--out", "OUT"],
    "plot": ["plot", "RUN", "--out", "OUT"],
    "identify": ["identify", "RUN", "--json", "OUT/i.json"],
}
# INPUTS: the input files a command reads, as (flag, kind): the cell gives each one missing,
# truncated and foreign. reproduce reads none.
INPUTS = {
    "derive": [(None, "toml")],
    "simulate": [("--scenario", "scenario"), ("--model", "module")],
    "analyze": [("--scenario", "scenario"), ("--model", "module")],
    "sweep": [("--scenario", "scenario")],
    "gains": [("--scenario", "scenario"), ("--model", "module")],
    "reproduce": [],
    "bench": [("--model", "module")],
    "codegen": [("--model", "module")],
    "plot": [(None, "csv")],
    "identify": [(None, "csv"), ("--model", "module")],
}
# LAWS: how a command takes a law of one's own (its arguments with LAW); None: it takes none
# (derive, reproduce, plot, identify: no law; bench: its --controller is one of the three built-ins).
LAWS = {
    "derive": None,
    "simulate": ["simulate", "--controller", "LAW", "--duration", "0.2", "--out", "OUT/r.csv"],
    "analyze": ["analyze", "--controller", "LAW", "--no-margins"],
    "sweep": ["sweep", "--controller", "LAW", "--duration", "0.2", "--grid", "q0=0,0.1", "--workers", "1",
              "--out", "OUT/s.csv"],
    "gains": ["gains", "--controller", "LAW"],
    "reproduce": None,
    "bench": None,
    "codegen": ["codegen", "--controller", "LAW", "--out", "OUT"],
    "plot": None,
    "identify": None,
}


def test_every_command_is_in_the_matrix():
    """Every sub-command the parser has is a row of every table (and no table names one the
    parser lacks). Catches: a new command added without its faults tried."""
    names = set(commands())
    assert len(names) >= 9
    for table in (WORK, SMALL, INPUTS, LAWS):
        assert set(table) == names, set(table) ^ names


# -- the door's own nets (in this process: fast, first) ----------------------------------------------

def test_a_bug_escaping_a_command_is_one_line_and_the_traceback_on_request(tmp_path, capsys, monkeypatch):
    """An exception no command expects (a bug of apfc) is one line naming it, exit 1;
    APFC_TRACEBACK=1 prints the traceback too. Catches the door letting a traceback out."""
    from apfc.cli import runs

    monkeypatch.setattr(runs, "reproduce", lambda args: {}["missing"])
    status = cli(["reproduce", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert status == 1 and _one_line(err) and "internal error: KeyError" in err, err
    monkeypatch.setenv("APFC_TRACEBACK", "1")
    assert cli(["reproduce", "--out", str(tmp_path)]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_a_python_warning_is_one_line_without_source(tmp_path, capsys, monkeypatch):
    """A Python warning raised under a command prints as 'apfc CMD: warning: ...', once,
    with no file name or source line. Catches warnings printed as Python prints them."""
    import warnings

    from apfc.cli import runs

    def warn(args):
        for _ in range(3):
            warnings.warn("something odd\nsecond line", RuntimeWarning, stacklevel=1)
        return 0

    monkeypatch.setattr(runs, "reproduce", warn)
    assert cli(["reproduce", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert err == "apfc reproduce: warning: something odd\n", err


def test_every_simulation_a_command_starts_has_a_budget(tmp_path, capsys, monkeypatch):
    """Every Simulator a command runs with no max_seconds of its own runs under the door's
    budget (600 s); a command's --max-seconds replaces it, 0 lifting it. Catches a run
    (analyze's held run, a nominal run) with no budget at all."""
    from apfc import stops
    from apfc.cli.door import DEFAULT_SECONDS
    from apfc.simulate import Simulator

    seen = []
    original = Simulator.run

    def run(self, *args, **kw):
        seen.append(self.max_seconds if self.max_seconds is not None else stops.budget.default())
        return original(self, *args, **kw)

    monkeypatch.setattr(Simulator, "run", run)
    assert cli(["analyze", "--controller", "adaptive", "--no-margins"]) == 0
    assert cli(["gains", "--controller", "adaptive"]) == 0
    assert seen and all(s == DEFAULT_SECONDS for s in seen), seen
    seen.clear()
    assert cli(["simulate", "--controller", "pi", "--duration", "0.5", "--max-seconds", "0",
                 "--out", str(tmp_path / "r.csv")]) == 0
    assert seen == [None]
    capsys.readouterr()


@pytest.mark.parametrize("raised", [SystemError("<built-in function x> returned a result with an exception set"),
                                    RuntimeError("Error in Function::call for 'ode' [SXFunction]: KeyboardInterrupt")])
def test_what_a_signal_inside_casadi_or_numpy_turns_into_is_the_signal(tmp_path, capsys, monkeypatch, raised):
    """A signal that lands inside a CasADi or NumPy call comes out of it as a SystemError
    ('returned a result with an exception set') or a RuntimeError; round 4 saw the first as
    a traceback. Once a signal is recorded, whatever the command raises is that signal: exit
    130, one line, never 'internal error'. Catches the door reporting the exception instead."""
    from apfc import stops
    from apfc.cli import runs

    def landed(args):
        stops.record(signal.SIGINT)  # what the door's handler records as the signal arrives
        raise raised

    monkeypatch.setattr(runs, "reproduce", landed)
    status = cli(["reproduce", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert status == 130 and err == "apfc reproduce: interrupted (SIGINT)\n", err


def test_a_signal_a_command_swallowed_is_still_its_end_and_its_line_the_only_one(tmp_path, capsys, monkeypatch):
    """A command that caught the exception a signal raised (a fallback) and went on to
    print a line of its own and return 0: the door reads the command's record of signals,
    says the signal and exits 130; the command's own line after the signal is dropped.
    Catches a result computed from a fallback after a signal reported as a success."""
    from apfc import stops
    from apfc.cli import runs

    def swallowed(args):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        except KeyboardInterrupt:
            pass  # a fallback that swallowed it
        print("apfc reproduce: error: something the fallback thought", file=sys.stderr)
        return 0

    monkeypatch.setattr(runs, "reproduce", swallowed)
    status = cli(["reproduce", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert status == 130 and err == "apfc reproduce: interrupted (SIGINT)\n", err
    assert stops.pending() is None  # the record is the command's: none outside it


def test_a_run_a_signal_stopped_says_where_its_rows_went(tmp_path, capsys, monkeypatch):
    """A run that SIGINT stopped after some rows: apfc simulate writes them, exits 130, and
    its one line says where they are. Catches the command reading the except clause's
    variable after the clause (Python unbinds it there): an UnboundLocalError, 'internal
    error' and exit 1, or after a real signal the door's bare 'interrupted (SIGINT)' with
    not a word of the rows (ruff's F821 found it)."""
    from apfc.simulate import SimulationStopped, Simulator

    original = Simulator.run

    def stopped(self, duration, **kw):
        result = original(self, 0.2)  # the rows before the signal
        err = SimulationStopped(f"interrupted (SIGINT) at t={result.t[-1]:.6g} s", result.t[-1], {}, "SIGINT", 130,
                                result=result)
        err.result.status = err.status = "interrupted"
        raise err

    monkeypatch.setattr(Simulator, "run", stopped)
    out = tmp_path / "r.csv"
    status = cli(["simulate", "--controller", "pi", "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 130, err
    assert err == (f"apfc simulate: interrupted (SIGINT): at t=0.2 s; wrote the rows up to t=0.2 s to {out}, "
                   f"{out.with_name('r.events.csv')} and {out.with_name('r.json')}\n"), err
    assert out.exists() and len(out.read_text().splitlines()) > 1


def test_a_run_started_after_a_signal_stops_at_once_and_none_is_recorded_outside_a_command():
    """Inside a command, a run that starts after a signal was received (and swallowed
    during the set-up) stops at t = 0 instead of running; outside a command (the library in
    a notebook) nothing is recorded, so an old Ctrl-C never stops the next run. Catches
    the record not consulted by a new run, or kept outside a command."""
    from apfc import stops
    from apfc.simulate import SimulationStopped, Simulator

    sim = Simulator("single_link", "pi")
    stops.record(signal.SIGINT)
    assert stops.pending() is None
    sim.run(0.5)  # outside a command: runs
    with stops.recording():
        stops.record(signal.SIGINT)
        with pytest.raises(SimulationStopped) as err:
            sim.run(0.5)
    assert err.value.reason == "SIGINT" and err.value.t == 0.0


def test_a_run_with_no_budget_of_its_own_takes_the_commands():
    """A Simulator with max_seconds None runs under the budget its command sets
    (apfc.stops.budget): a 0.2 s budget stops a long sampled run. Catches the Simulator
    ignoring the command's budget (a held run or a nominal run running for ever)."""
    from apfc import stops
    from apfc.controllers import NonAdaptive, Sampled
    from apfc.simulate import SimulationStopped, Simulator

    sim = Simulator("single_link", Sampled(NonAdaptive(), 10000.0), batches=False)
    with stops.budget(0.2), pytest.raises(SimulationStopped) as err:
        sim.run(40.0)
    assert err.value.reason == "time budget" and "max_seconds = 0.2 s" in str(err.value)


def test_a_study_starts_no_run_after_a_signal_its_set_up_swallowed(tmp_path, capsys, monkeypatch):
    """SIGINT while a 1-worker sweep prepared (inside CasADi, which swallowed it): the sweep
    ran all its rows and exited 0 (10 of 28 tries in round 4). Now no run starts after the
    signal: exit 130, one line, an empty table."""
    from apfc import stops
    from apfc.study import runner

    original = runner.prepare

    def prepare(*args, **kw):
        study = original(*args, **kw)
        stops.record(signal.SIGINT)  # the signal, swallowed where it landed
        return study

    from apfc.study import executors

    started = []
    monkeypatch.setattr(runner, "prepare", prepare)
    monkeypatch.setattr(executors, "run_one", lambda doc, options: started.append(doc) or {})
    status = cli(["sweep", "--controller", "pi", "--duration", "0.5", "--grid", "K_i=1,2,3", "--workers", "1",
                  "--out", str(tmp_path / "s.csv")])
    err = capsys.readouterr().err
    assert status == 130 and _one_line(err) and "0 of 3 runs are in" in err, err
    assert started == []  # not one run began


# -- helpers ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def run_csv(tmp_path_factory):
    """A short run's files (CSV, events, record) for ``apfc plot`` to read."""
    folder = tmp_path_factory.mktemp("run")
    assert cli(["simulate", "--controller", "adaptive", "--duration", "2", "--out", str(folder / "run.csv")]) == 0
    return folder / "run.csv"


@pytest.fixture(scope="module")
def mpl_config(tmp_path_factory):
    """A matplotlib configuration folder with its font cache built (a child under a file
    limit cannot build one, and would say so in a warning of its own)."""
    folder = tmp_path_factory.mktemp("mpl")
    subprocess.run([sys.executable, "-c", "import matplotlib.font_manager"], check=True,
                   env={**os.environ, "MPLCONFIGDIR": str(folder)})
    return folder


def _args(template, out: Path, run: Path | None = None, law: str | None = None) -> list[str]:
    subst = {"OUT": str(out), "RUN": str(run), "LAW": law}
    return [re.sub(r"^(OUT|RUN|LAW)", lambda m: subst[m.group(1)], a) for a in template]


def _env(tmp: Path, mpl: Path | None = None) -> dict:
    env = {**os.environ, "MPLBACKEND": "Agg", "TMPDIR": str(tmp), "PYTHONPATH": str(ROOT)}
    if mpl is not None:
        env["MPLCONFIGDIR"] = str(mpl)
    return env


def _handler_installed(pid: int) -> bool:
    """Whether the process catches SIGTERM (only the door's handler does: Python's own
    start-up catches SIGINT alone)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(re.search(r"^SigCgt:\s*([0-9a-f]+)", status, re.MULTILINE).group(1), 16)
    return bool(caught >> (signal.SIGTERM - 1) & 1)


def _left_behind(*folders: Path) -> list[str]:
    """Hidden or temporary files, and apfc's build folders, left in ``folders``."""
    out = []
    for folder in folders:
        out.extend(str(path.relative_to(folder)) for path in folder.rglob("*")
                   if path.name.startswith(".") or path.name.endswith(".tmp") or path.name.startswith("apfc-jit-"))
    return out


def _one_line(err: str) -> bool:
    """Exactly one line on stderr besides a long run's progress lines ('  t = ...', written
    before the fault), and no traceback."""
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("  t = ")]
    return len(lines) == 1 and "Traceback" not in err


# -- signals ----------------------------------------------------------------------------------------

def _signal_cells():
    for name in commands():
        long = WORK.get(name, ([], False))[1]
        yield name, "SIGINT", "import"
        yield name, "SIGTERM", "import"
        yield name, "SIGINT", "set-up"
        if long:
            yield name, "SIGTERM", "work"


MOMENTS = {"import": 0.0, "set-up": 0.0, "work": 3.0}  # s after the moment's mark (below)


def _casadi_loaded(pid: int) -> bool:
    """Whether the process has loaded CasADi's library: its imports are done, its set-up begins."""
    try:
        return "libcasadi" in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads a process's handlers from /proc")
@pytest.mark.parametrize("command,sig,moment", list(_signal_cells()))
def test_a_signal_at_any_moment_is_one_line_and_its_exit_status(tmp_path, run_csv, command, sig, moment):
    """SIGINT or SIGTERM at import time (the moment the door's handler is in place, while
    NumPy, CasADi and the command's modules are still loading), during the set-up (the
    moment CasADi's library is loaded, or 1 s on), and 3 s into the work of a long
    invocation: exit 130 or 143, exactly one line on stderr saying so, no traceback, no
    hidden or temporary file left, no build folder in the temp folder.
    Catches: a KeyboardInterrupt traceback from an import (16 of 40 moments), a SystemError
    from a signal inside CasADi, a command that goes on after a signal CasADi swallowed."""
    number, code, words = SIGNALS[sig]
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    out.mkdir()
    tmp.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "apfc.cli", *_args(WORK[command][0], out, run_csv)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=_env(tmp))
    try:
        deadline = time.monotonic() + 30
        while not _handler_installed(proc.pid) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        assert proc.poll() is None, "the command ended before its handler was seen"
        mark = time.monotonic() + 1.0  # derive loads no CasADi: its imports are done within a second
        while moment != "import" and not _casadi_loaded(proc.pid) and proc.poll() is None and time.monotonic() < mark:
            time.sleep(0.002)  # set-up and work: from the end of the imports
        time.sleep(MOMENTS[moment])
        assert proc.poll() is None, f"the command ended before the {moment} moment; give it longer work"
        proc.send_signal(number)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code and _one_line(err) and words in err, (proc.returncode, err)
    assert _left_behind(out, tmp) == []


def test_a_signal_while_the_csv_is_written_leaves_no_partial_file(tmp_path, capsys, monkeypatch):
    """SIGINT while simulate writes its CSV (a completed run): exit 130, one line, and no
    CSV, events or record at all (each file is written whole or not at all: a CSV cut
    short would read as a shorter run), no hidden temporary file. Catches: the run's
    result written after the signal as if the command had completed."""
    from apfc.result import Result

    original = Result.to_csv

    def interrupted(self, path, **kw):
        os.kill(os.getpid(), signal.SIGINT)  # lands while the first file is being written
        return original(self, path, **kw)

    monkeypatch.setattr(Result, "to_csv", interrupted)
    status = cli(["simulate", "--controller", "pi", "--duration", "1", "--out", str(tmp_path / "r.csv")])
    err = capsys.readouterr().err
    assert status == 130 and _one_line(err) and "interrupted (SIGINT)" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("where", ["nominal", "analyze_held"])
def test_a_signal_inside_a_run_behind_the_command_ends_the_command(tmp_path, capsys, monkeypatch, where):
    """SIGINT inside the nominal run that sets default gains (simulate) or inside the run
    analyze holds its estimates from: exit 130 and one line, never an error line of the
    command (the nominal run's stop was read as 'default adaptation gains: ... stopped',
    exit 2) and never a result computed from what was left. Catches a signal-stopped run
    converted into a refusal or a fallback."""
    from apfc.simulate import Simulator

    original = Simulator.run
    calls = []

    def run(self, *args, **kw):
        calls.append(1)
        os.kill(os.getpid(), signal.SIGINT)
        return original(self, *args, **kw)

    monkeypatch.setattr(Simulator, "run", run)
    if where == "nominal":
        args = ["simulate", "--controller", "adaptive", "--duration", "1", "--out", str(tmp_path / "r.csv")]
    else:
        args = ["analyze", "--controller", "adaptive", "--json", str(tmp_path / "a.json")]
    status = cli(args)
    out, err = capsys.readouterr()
    assert calls and status == 130 and _one_line(err) and "interrupted (SIGINT)" in err, err
    assert "stable" not in out and not list(tmp_path.iterdir())


# -- a full disk ------------------------------------------------------------------------------------

@pytest.mark.parametrize("command", commands())
def test_a_full_disk_is_one_line_and_leaves_no_partial_file(tmp_path, run_csv, mpl_config, command):
    """Every file the command writes, stdout included, cannot grow past 400 bytes
    (RLIMIT_FSIZE, SIGXFSZ ignored: a write fails as on a full disk): exit 1, one line on
    stderr saying it cannot write, no traceback, no hidden or temporary file, and no file
    cut at the limit (each output is whole or absent). Catches: an OSError traceback, a
    partial file, 'Exception ignored' at exit for a stdout that could not be flushed."""
    limit = 400
    out, tmp, std = tmp_path / "out", tmp_path / "tmp", tmp_path / "stdout"
    for folder in (out, tmp, std):
        folder.mkdir()

    def limited():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    with open(std / "out.txt", "w") as stdout:
        done = subprocess.run([sys.executable, "-m", "apfc.cli", *_args(SMALL[command], out, run_csv)],
                              stdout=stdout, stderr=subprocess.PIPE, text=True, cwd=ROOT, preexec_fn=limited,
                              timeout=300, env=_env(tmp, mpl_config))
    err = done.stderr
    assert done.returncode == 1 and _one_line(err) and "cannot write" in err, (done.returncode, err)
    assert _left_behind(out, tmp) == []
    cut = [p.name for p in out.rglob("*") if p.is_file() and p.stat().st_size >= limit]
    assert cut == [], cut


# -- input files ------------------------------------------------------------------------------------

def _input(tmp_path: Path, kind: str, fault: str, run_csv: Path) -> Path:
    """An input file of ``kind`` (toml, scenario, module, csv) that is missing, truncated
    (a good one cut in the middle of a line) or foreign (a PNG's bytes)."""
    good = {"toml": ROOT / "derive" / "mechanisms" / "single_link.toml",
            "module": ROOT / "generated" / "single_link.py", "csv": run_csv}.get(kind)
    if kind == "scenario":
        good = tmp_path / "good.toml"
        good.write_text('controller = "adaptive"\nduration = 0.5\nq0 = 0.1\n[set]\nk = 900.0\n')
    path = tmp_path / f"input.{ {'scenario': 'toml', 'module': 'py'}.get(kind, kind) }"
    if fault == "missing":
        return path
    if fault == "truncated":
        data = good.read_bytes()
        path.write_bytes(data[:len(data) // 2 - 3])
    else:
        path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(range(256)) * 4)
    if kind == "csv":  # the run's events and record beside it, as they were
        for suffix in (".events.csv", ".json"):
            shutil.copy(run_csv.with_name(run_csv.stem + suffix), path.with_name(path.stem + suffix))
    return path


def _input_cells():
    for name in commands():
        for flag, kind in INPUTS.get(name, []):
            for fault in ("missing", "truncated", "foreign"):
                yield name, flag, kind, fault


@pytest.mark.parametrize("command,flag,kind,fault", list(_input_cells()))
def test_a_bad_input_file_is_one_line(tmp_path, capsys, run_csv, command, flag, kind, fault):
    """Each input file a command reads, missing, truncated or foreign: exit 2, one line on
    stderr naming the file, no traceback, nothing written. Catches a UnicodeDecodeError,
    a SyntaxError, a csv or TOML parser's traceback, a foreign file read as empty."""
    path = _input(tmp_path, kind, fault, run_csv)
    out = tmp_path / "out"
    out.mkdir()
    base = {"derive": ["derive", "--out", str(out)], "simulate": ["simulate", "--controller", "adaptive",
            "--duration", "0.2", "--out", str(out / "r.csv")], "analyze": ["analyze", "--controller", "adaptive"],
            "sweep": ["sweep", "--controller", "adaptive", "--grid", "K_i=700,800", "--duration", "0.2",
                      "--workers", "1", "--out", str(out / "s.csv")],
            "gains": ["gains", "--controller", "adaptive"], "bench": ["bench", "--control-step", "--runs", "1"],
            "codegen": ["codegen", "--controller", "pi", "--out", str(out)], "plot": ["plot", "--out", str(out)],
            "identify": ["identify", "--json", str(out / "i.json")] + ([] if flag is None else [str(run_csv)])}
    args = base[command] + ([str(path)] if flag is None else [flag, str(path)])
    if flag == "--scenario":  # the scenario gives the law
        args = [a for i, a in enumerate(args) if a != "--controller" and (i == 0 or args[i - 1] != "--controller")]
    status = cli(args)
    err = capsys.readouterr().err
    assert status == 2 and _one_line(err) and path.name in err, (status, err)
    assert [p.name for p in out.iterdir()] == []


# -- a law of one's own ----------------------------------------------------------------------------

BEHAVIOURS = {
    "raises": "raise RuntimeError('boom')",
    "exits": "import sys; sys.exit(3)",
    "wrong": "return object()",
}
LAW_MODULE = '''
import casadi as ca
import numpy as np
from apfc import Controller


class Law(Controller):
    """A PI-like law of its own with one state more than int F~, whose {method} fails."""

    name = "own"

    def __init__(self, **options):
        {init}

    def state_names(self, model):
        {state_names}
        return model.component_names("int_F_err") + ["extra"]

    def initial_state(self, model, int_F_err0=0.0):
        {initial_state}
        return [float(v) for v in np.atleast_1d(int_F_err0)] + [0.0]

    def law(self, model, sig):
        {law}
        return sig.F_d + 5.0 * sig.xc[0], ca.vertcat(sig.F_d - sig.F, -sig.xc[1])

    def lyapunov(self, model, sig):
        {lyapunov}
        return None

    def tunable(self, model):
        {tunable}
        return {{}}

    def advance(self, model, xc, xc_dot, h):
        {advance}
        return xc + h * xc_dot

    def singularities(self, model, sig):
        {singularities}
        return []

    def describe(self):
        {describe}
        return "own"
'''
METHODS = ("__init__", "state_names", "initial_state", "law", "lyapunov", "tunable", "advance", "singularities",
           "describe")


def _law_module(tmp_path: Path, method: str, behaviour: str, index: int) -> str:
    """A module (its name) holding ``Law``, whose ``method`` does ``behaviour``."""
    name = f"fault_law_{index}"
    body = {m.strip("_") if m == "__init__" else m: "pass" for m in METHODS}
    key = "init" if method == "__init__" else method
    body[key] = BEHAVIOURS[behaviour] if not (behaviour == "wrong" and method == "__init__") else "self.name = 5"
    if behaviour == "wrong" and method == "advance":  # the wrong shape, not only the wrong type
        body[key] = "return ca.vertcat(xc, xc)"
    (tmp_path / f"{name}.py").write_text(LAW_MODULE.format(method=method, **body))
    return name


_index = [0]


def _run_law(tmp_path, capsys, monkeypatch, template, method, behaviour):
    _index[0] += 1
    monkeypatch.chdir(tmp_path)
    module = _law_module(tmp_path, method, behaviour, _index[0])
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    try:
        status = cli(_args(template, out, law=f"{module}:Law"))
    finally:
        sys.modules.pop(module, None)
    _, err = capsys.readouterr()
    return status, err, module


@pytest.mark.parametrize("behaviour", sorted(BEHAVIOURS))
@pytest.mark.parametrize("method", METHODS)
def test_every_method_of_a_law_failing_is_one_line_naming_it(tmp_path, capsys, monkeypatch, method, behaviour):
    """simulate calls every method of a law of one's own (the constructor, law,
    state_names, initial_state, lyapunov, tunable, singularities; advance with --rate;
    describe is codegen's): each one raising, calling sys.exit or returning the wrong type
    or shape is exit 2 and one line naming the class and the method, never a traceback or
    an exit of the law's choosing. Catches: sys.exit(3) ending apfc with status 3, 'could
    not broadcast', an IndexError from the CSV writer."""
    template = ["simulate", "--controller", "LAW", "--duration", "0.2", "--out", "OUT/r.csv"]
    if method == "advance":  # the sampled law's update of its states
        template[3:3] = ["--rate", "1000"]
    if method == "describe":  # the C code's header describes the law
        template = ["codegen", "--controller", "LAW", "--out", "OUT"]
    status, err, module = _run_law(tmp_path, capsys, monkeypatch, template, method, behaviour)
    named = "its __init__" if method == "__init__" else f"its {method}(...)"
    assert status == 2 and _one_line(err) and f"{module}:Law: {named}" in err, (status, err)


def _law_cells():
    for name in commands():
        if LAWS.get(name) is not None:
            for method in METHODS:
                yield name, method


@pytest.mark.parametrize("command,method", list(_law_cells()))
def test_every_command_taking_a_law_reports_its_failure_in_one_line(tmp_path, capsys, monkeypatch, command, method):
    """Every command that takes --controller MODULE:CLASS, with a law whose method raises:
    the command's own outcome (exit 0), or exit 2 and one line: the failure, naming the
    class and the method, or the command's refusal of such a law (analyze, gains). Never
    a traceback or another status. Catches the law called unchecked by one command
    (analyze, gains, codegen, sweep) but not another."""
    status, err, module = _run_law(tmp_path, capsys, monkeypatch, LAWS[command], method, "raises")
    assert status in (0, 2) and "Traceback" not in err, (status, err)
    if status:
        assert _one_line(err), err
    if "boom" in err:
        named = "its __init__" if method == "__init__" else f"its {method}(...)"
        assert f"{module}:Law: {named} raised RuntimeError: boom" in err, err
