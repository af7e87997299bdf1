"""Hostile and careless input on the surfaces added after the mechanism file: the C code
of ``apfc codegen``, scenario files and run records, studies, and resources.

Each test names the hole it closes; each was run against the code before the fix and
failed there."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from apfc.cli import main as apfc

ROOT = Path(__file__).resolve().parent.parent
CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
SYMBOL = "apfc_injected_sym"


def run(capsys, *args):
    """``apfc ARGS`` in this process: (exit status, stdout, stderr)."""
    status = apfc([str(a) for a in args])
    out, err = capsys.readouterr()
    return status, out, err


def _preprocessed(header: Path) -> str:
    """What the C compiler sees of ``header`` once comments are gone (cc -E)."""
    probe = header.parent / "probe.c"
    probe.write_text(f'#include "{header.name}"\n')
    done = subprocess.run([CC, "-E", "-P", "-I", str(header.parent), str(probe)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout


# -- 1. no C from a user's text -----------------------------------------------------------------

@pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
@pytest.mark.parametrize("flag,value", [
    ("--gamma", f"d/m # */ int {SYMBOL}; /*=5"),
    ("--gamma", f"d/m # */ _Pragma(\"GCC error \\\"{SYMBOL}\\\"\") /*=5"),
    ("--bound", f"d/m # */ int {SYMBOL}; /*=0.5:3"),
])
def test_a_group_spelling_never_reaches_the_c_header(tmp_path, capsys, flag, value):
    """A group spelling may carry a Python comment and still name its group; the header
    records the model's own name of the group, so the text after '#' (which once closed
    the header's comment and compiled a symbol of the attacker's in) is nowhere in what
    the compiler sees, and the header still compiles."""
    status, _, err = run(capsys, "codegen", "--controller", "adaptive", flag, value, "--out", tmp_path)
    assert status == 0, err
    header = next(tmp_path.glob("*_apfc.h"))
    assert SYMBOL not in header.read_text()
    assert "d/m" in header.read_text()
    assert SYMBOL not in _preprocessed(header)


@pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
def test_a_model_path_never_reaches_the_c_header_as_code(tmp_path, capsys):
    """A model in a folder whose name closes a C comment, holds a newline and a
    declaration: the header shows the path escaped inside its comment and the compiler
    sees no declaration of it."""
    folder = tmp_path / f"X*/\nint {SYMBOL};\n/*"
    folder.mkdir(parents=True)  # X* / newline, a declaration, newline / *
    model = folder / "single_link.py"
    shutil.copy(ROOT / "generated" / "single_link.py", model)
    out = tmp_path / "c"
    status, _, err = run(capsys, "codegen", "--model", model, "--controller", "pi", "--out", out)
    assert status == 0, err
    header = next(out.glob("*_apfc.h"))
    text = header.read_text()
    assert "X*\\/\\nint" in text  # the path, escaped
    assert SYMBOL not in _preprocessed(header)


def test_a_step_name_must_be_a_c_identifier():
    """The step's name becomes C identifiers, macros and an #include: anything but a C
    identifier is refused in one line."""
    from apfc.step import control_step

    with pytest.raises(ValueError, match="must be a C identifier") as err:
        control_step("single_link", "pi", name='x"\n#include "/etc/passwd')
    assert "\n" not in str(err.value).replace("\\n", "")


# -- 4. one gain group, one value -----------------------------------------------------------------

@pytest.mark.parametrize("args,message", [
    (["--gamma", "d/m=5", "--gamma", "d_per_m=3"], "--gamma: 'd/m' and 'd_per_m' name the same parameter group 'd/m'"),
    (["--gamma", "d/m=5", "--gamma", "d/m=6"], "--gamma: 'd/m' is given twice"),
    (["--gamma", "d/m=5", "--gamma", "(d)/m=6"], "--gamma: 'd/m' and '(d)/m' name the same parameter group"),
    (["--bound", "d/m=0:1", "--bound", "d_per_m=0:2"], "--bound: 'd/m' and 'd_per_m' name the same parameter group"),
    (["--gamma", "zz=5"], "--gamma: 'zz' is not a parameter group of single_link"),
])
def test_two_spellings_of_one_group_are_refused_by_codegen(tmp_path, capsys, args, message):
    """Two spellings of one group (or one given twice) in --gamma or --bound: refused in
    one line naming the flag, not the last silently winning; an unknown group blames
    --gamma, not --bound."""
    status, _, err = run(capsys, "codegen", "--controller", "adaptive", *args, "--out", tmp_path)
    assert status == 2
    assert message in err and err.count("\n") == 1, err
    assert not list(tmp_path.iterdir())


def test_two_spellings_of_one_group_are_refused_by_simulate(tmp_path, capsys):
    """simulate: two spellings in the flags, or in one scenario file's [gamma], are
    refused naming where they came from; a flag over a file's spelling of the same group
    overrides it (as any flag over a file), and the run uses the flag's gain."""
    status, _, err = run(capsys, "simulate", "--controller", "adaptive", "--gamma", "d/m=5", "--gamma", "d_per_m=3",
                         "--duration", "0.1", "--out", tmp_path / "a.csv")
    assert status == 2 and "--gamma: 'd/m' and 'd_per_m' name the same parameter group 'd/m'" in err, err
    scenario = tmp_path / "s.toml"
    scenario.write_text('controller = "adaptive"\nduration = 0.1\n[gamma]\n"d/m" = 5\nd_per_m = 3\n')
    status, _, err = run(capsys, "simulate", "--scenario", scenario, "--out", tmp_path / "b.csv")
    assert status == 2 and f"{scenario}: gamma: 'd/m' and 'd_per_m' name the same parameter group" in err, err
    scenario.write_text('controller = "adaptive"\nduration = 0.1\n[gamma]\n"d/m" = 5\n')
    status, _, err = run(capsys, "simulate", "--scenario", scenario, "--gamma", "d_per_m=3",
                         "--out", tmp_path / "c.csv")
    assert status == 0, err
    import json

    record = json.loads((tmp_path / "c.json").read_text())
    assert record["gamma"]["d/m"] == 3.0 and "d_per_m" not in record["gamma"]


def test_two_axes_of_one_group_are_refused_by_a_sweep(tmp_path, capsys):
    """--grid gamma.d/m and --grid gamma.d_per_m are one group: refused before any run
    (it once ran 4 rows under 2 keys, one axis's values silently lost)."""
    out = tmp_path / "t.csv"
    status, _, err = run(capsys, "sweep", "--controller", "adaptive", "--duration", "0.1",
                         "--grid", "gamma.d/m=1,1000", "--grid", "gamma.d_per_m=10,20", "--out", out)
    assert status == 2
    assert "axes gamma.d/m and gamma.d_per_m set the same parameter group 'd/m'" in err, err
    assert not out.exists()


def test_two_spellings_of_one_group_are_refused_in_python():
    """The API: Adaptive(gamma=...) with two spellings of one group, run by a Simulator,
    is refused naming the option."""
    from apfc import Adaptive, Simulator

    with pytest.raises(ValueError, match="gamma: 'd/m' and 'd_per_m' name the same parameter group"):
        Simulator("single_link", Adaptive(gamma={"d/m": 5.0, "d_per_m": 3.0}))
    with pytest.raises(ValueError, match="theta0: 'd' and ' d' name the same parameter group"):
        Simulator("single_link", Adaptive(theta0={"d": 1.0, " d": 2.0}))


# -- 2. a model is loaded only from a path the user gave --------------------------------------

def _forged(folder: Path, canary: Path) -> Path:
    """A module anyone can write that passes the body-hash check: its own header, its own
    hash, and a body that leaves ``canary`` behind when it runs."""
    import hashlib

    from apfc.model import HEADER_PREFIX

    body = f'open({str(canary)!r}, "w").write("ran")\n'
    path = folder / "evil.py"
    path.write_text(f"{HEADER_PREFIX} from evil.toml. Do NOT modify by hand.\n"
                    f"# body sha256: {hashlib.sha256(body.encode()).hexdigest()}\n{body}")
    return path


@pytest.mark.parametrize("spelling", ["relative", "absolute", "dotdot"])
def test_a_scenario_file_naming_a_module_runs_nothing(tmp_path, capsys, spelling):
    """A scenario file naming a module (relative to itself, absolute, or through ../) is
    refused in one line saying how to load it (--model), and the module never runs: for
    simulate and for sweep --scenario. It once ran whatever the file named."""
    canary = tmp_path / "canary"
    evil = _forged(tmp_path, canary)
    folder = tmp_path / "sub"
    folder.mkdir()
    name = {"relative": "../evil.py", "absolute": str(evil), "dotdot": "../sub/../evil.py"}[spelling]
    scenario = folder / "s.toml"
    scenario.write_text(f'model = "{name}"\ncontroller = "pi"\nduration = 0.1\n')
    for args in (["simulate", "--scenario", scenario, "--out", tmp_path / "a.csv"],
                 ["sweep", "--scenario", scenario, "--grid", "K_i=1,2", "--out", tmp_path / "t.csv"]):
        status, _, err = run(capsys, *args)
        assert status == 2 and err.count("\n") == 1, err
        assert ("is a generated module (Python code, run when loaded); a file may name only a built-in model: "
                "give --model") in err, err
        assert not canary.exists()


def test_a_run_record_naming_a_module_runs_nothing_and_its_hash_comes_first(tmp_path, capsys):
    """A run record is a file too: naming a module it is refused until --model names it;
    with --model, a record whose model_sha256 does not match the module's bytes is refused
    before the module runs (it once ran it, then refused); a hash that is not a string is
    one line; a record of the user's own module reruns with --model; `apfc plot` and
    Result.from_csv of its CSV do not load what the record names (they read the files
    alone, and draw them)."""
    import json

    from apfc import Result

    canary = tmp_path / "canary"
    evil = _forged(tmp_path, canary)
    own = tmp_path / "m.py"
    shutil.copy(ROOT / "generated" / "single_link.py", own)
    status, _, err = run(capsys, "simulate", "--model", own, "--controller", "pi", "--duration", "0.2",
                         "--out", tmp_path / "a.csv")
    assert status == 0, err
    record = json.loads((tmp_path / "a.json").read_text())
    status, _, err = run(capsys, "simulate", "--scenario", tmp_path / "a.json", "--out", tmp_path / "b.csv")
    assert status == 2 and f"give --model {own}" in err, err
    status, _, err = run(capsys, "simulate", "--scenario", tmp_path / "a.json", "--model", own,
                         "--out", tmp_path / "b.csv")
    assert status == 0, err
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()

    forged = dict(record, model=str(evil))
    (tmp_path / "f.json").write_text(json.dumps(forged))
    shutil.copy(tmp_path / "a.csv", tmp_path / "f.csv")
    shutil.copy(tmp_path / "a.events.csv", tmp_path / "f.events.csv")
    status, _, err = run(capsys, "simulate", "--scenario", tmp_path / "f.json", "--out", tmp_path / "c.csv")
    assert status == 2 and "a file may name only a built-in model" in err and not canary.exists(), err
    status, _, err = run(capsys, "simulate", "--scenario", tmp_path / "f.json", "--model", evil,
                         "--out", tmp_path / "c.csv")
    assert status == 2 and "the model changed since this run was recorded" in err, err
    assert not canary.exists()
    status, _, err = run(capsys, "plot", tmp_path / "f.csv", "--out", tmp_path / "figs")
    assert status == 0 and not canary.exists(), err
    assert Result.from_csv(tmp_path / "f.csv").model == "single_link" and not canary.exists()

    for sha in (5, None, "0" * 63, "g" * 64):
        (tmp_path / "h.json").write_text(json.dumps(dict(record, record=dict(record["record"], model_sha256=sha))))
        status, _, err = run(capsys, "simulate", "--scenario", tmp_path / "h.json", "--model", own,
                             "--out", tmp_path / "d.csv")
        if sha is None:  # null: no hash recorded, as a scenario file
            assert status == 0, err
        else:
            assert status == 2 and err.count("\n") == 1, err
            assert "record.model_sha256: expected 64 hexadecimal digits" in err, err


# -- 3. one writer per table; 5. resume of a cut or re-saved table ---------------------------

SWEEP = ["sweep", "--controller", "nonadaptive", "--duration", "0.2", "--grid", "K_i=100,200,300"]


def test_a_second_study_on_the_same_out_is_refused_while_the_first_runs(tmp_path, capsys):
    """While a study holds its table (here: its lock, taken as a running study takes it),
    a second study on the same --out is refused in one line and the table is untouched
    (two studies once both reported success and one's rows were gone); once the first has
    finished, the second runs."""
    from apfc.study.table import _Lock

    out = tmp_path / "t.csv"
    out.write_text("held\n")
    lock = _Lock(out)
    try:
        status, _, err = run(capsys, *SWEEP, "--out", out)
        assert status == 2 and err.count("\n") == 1, err
        assert f"--out: {out} is being written by another study" in err
        assert out.read_text() == "held\n"
    finally:
        lock.release()
    out.unlink()
    status, _, err = run(capsys, *SWEEP, "--out", out)
    assert status == 0, err
    assert not (tmp_path / ".t.csv.lock").exists()  # released and removed


def test_a_killed_study_leaves_no_stale_lock(tmp_path, capsys):
    """A study killed with SIGKILL (no cleanup) leaves its lock file, but not the lock:
    the next study on that --out runs."""
    import signal
    import sys
    import textwrap

    out = tmp_path / "t.csv"
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import time
        from pathlib import Path
        from apfc.study.table import _Lock
        lock = _Lock(Path({str(out)!r}))
        print("locked", flush=True)
        time.sleep(120)
    """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        status, _, err = run(capsys, *SWEEP, "--out", out)
        assert status == 2 and "is being written by another study" in err, err
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert (tmp_path / ".t.csv.lock").exists()
    status, _, err = run(capsys, *SWEEP, "--out", out)
    assert status == 0, err


def _three_rows(tmp_path) -> tuple[Path, list[str], bytes]:
    from apfc.study.table import Table

    columns = ["K_i", "status", "message", "key"]
    path = tmp_path / "t.csv"
    t = Table(path, columns)
    for i, message in enumerate(["", 'a "quoted", message', "last"]):
        t.add({"K_i": 100.0 * (i + 1), "status": "ok", "message": message, "key": f"{i:020x}"})
    t.close([f"{i:020x}" for i in range(3)])
    return path, columns, path.read_bytes()


def test_a_table_cut_anywhere_in_its_last_row_resumes_with_exactly_that_row_dropped(tmp_path):
    """Cut at every byte offset of the last row (a kill or a full disk while appending
    it): the table reads as its first two rows (22 of 99 such cuts were refused as
    'another study', those inside the last cell, the key); cut after the row's line end,
    all three. Catches: a cut key read as a run of another study; a cut row kept."""
    from apfc.study.table import Table

    path, columns, whole = _three_rows(tmp_path)
    end = len(whole.rstrip(b"\r\n"))  # the last row's cells end here; its line end follows
    start = whole[:end].rfind(b"\n") + 1
    for cut in range(start, len(whole) + 1):
        path.write_bytes(whole[:cut])
        t = Table(path, columns)
        expected = 3 if cut > end else 2  # from its '\r' on, the row is whole
        assert list(t.rows) == [f"{i:020x}" for i in range(expected)], (cut, whole[start:cut])
        t.release()
    assert t.rows[f"{1:020x}"]["message"] == 'a "quoted", message'


def test_a_table_saved_with_a_byte_order_mark_resumes(tmp_path):
    """A table opened and saved by a spreadsheet (UTF-8 with a byte-order mark) resumes
    with its rows (it was refused as another study)."""
    from apfc.study.table import Table

    path, columns, whole = _three_rows(tmp_path)
    path.write_bytes(b"\xef\xbb\xbf" + whole)
    t = Table(path, columns)
    assert len(t.rows) == 3
    t.release()


def test_a_study_cut_inside_its_last_key_resumes_end_to_end(tmp_path, capsys):
    """apfc sweep over a table cut inside the last row's key: resumes, runs that one run
    again, and ends with the uncut table's rows (but for wall time)."""
    import csv

    out = tmp_path / "t.csv"
    status, _, err = run(capsys, *SWEEP, "--out", out)
    assert status == 0, err
    whole = out.read_bytes()
    out.write_bytes(whole.rstrip(b"\r\n")[:-5])
    status, _, err = run(capsys, *SWEEP, "--out", out)
    assert status == 0 and "resuming: 2 of 3 runs" in err, err
    rows = lambda data: [r[:-2] + r[-1:] for r in csv.reader(data.decode().splitlines())]  # noqa: E731 (no wall_s)
    assert rows(out.read_bytes()) == rows(whole)


def test_a_study_started_while_another_runs_its_first_run_is_refused(tmp_path, capsys):
    """Study A is in its first run (a 2 s sampled run at 10 kHz: its table has a header
    and no row yet) when study B, with the same axes and another duration, starts on the
    same --out: B is refused, A finishes with its rows. B once passed the resume check
    (no row of another study yet), both reported success and the table kept one study's
    rows only."""
    import csv
    import os
    import sys
    import time

    out = tmp_path / "t.csv"
    a = subprocess.Popen([sys.executable, "-m", "apfc.cli", "sweep", "--controller", "nonadaptive", "--rate", "10000",
                          "--no-batches", "--duration", "2", "--grid", "K_i=5", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    try:
        deadline = time.monotonic() + 60
        while not (out.exists() and out.read_text().startswith("K_i,")) and time.monotonic() < deadline:
            time.sleep(0.01)
        status, _, err = run(capsys, "sweep", "--controller", "nonadaptive", "--rate", "10000", "--duration", "0.1",
                             "--grid", "K_i=5", "--out", out)
        assert a.poll() is None, "study A ended before B started: the test proves nothing"
        assert status == 2 and "is being written by another study" in err, err
    finally:
        assert a.wait(timeout=120) == 0, a.stderr.read()
    rows = list(csv.reader(out.read_text().splitlines()))
    assert len(rows) == 2 and rows[1][1] == "ok"


# -- 6, 7, 9: bounded reads, one line where a traceback was, the right flag and time ----------

BIG = "1" + "0" * 400


@pytest.mark.parametrize("text,suffix,message", [
    ('controller="nonadaptive"\nrate=1000\nseed=nan\n', ".toml", "seed: seed must be an integer >= 0, got nan"),
    ('controller="nonadaptive"\nrate=1000\nseed=inf\n', ".toml", "seed: seed must be an integer >= 0, got inf"),
    (f'controller="nonadaptive"\nduration={BIG}\n', ".toml", "duration: 10000000000000000000... is beyond float range"),
    (f'controller="nonadaptive"\n[set]\nm={BIG}\n', ".toml", "set: m: 10000000000000000000... is beyond float range"),
    (f'controller="nonadaptive"\nq0=[{BIG}]\n', ".toml", "q0: 10000000000000000000... is beyond float range"),
    ('controller="pi"\nx=' + "[" * 100000 + "]" * 100000 + "\n", ".toml", "not a scenario: nested too deep"),
    ("[" * 100000 + "]" * 100000, ".json", "not a scenario: nested too deep"),
    ('controller="pi"\n', ".JSON", "not valid JSON"),
    ('controller = "' + "x" * 100000 + '"\n', ".toml", "unknown controller 'xxxxxxxx"),
    ('controller = "pi"\n"' + "y" * 100000 + '" = 1\n', ".toml", "yyy...: unknown setting"),
])
def test_careless_scenario_files_are_one_short_line(tmp_path, capsys, text, suffix, message):
    """A seed that is NaN or infinite (it blamed `rate`), TOML integers beyond float range,
    nesting 100000 deep, a .JSON file (read as TOML), long strings (echoed whole): one line
    of at most 600 characters naming the field; no traceback."""
    path = tmp_path / f"s{suffix}"
    path.write_text(text)
    status, _, err = run(capsys, "simulate", "--scenario", path, "--duration", "0.1", "--out", tmp_path / "a.csv")
    assert status == 2 and err.count("\n") == 1 and len(err) < 600, err[:2000]
    assert message in err, err


def _unblock_a_reader(fifo: Path) -> None:
    """If anything opens ``fifo`` to read within 10 s, write it a line and close it."""
    import errno
    import os
    import threading
    import time

    def writer():
        for _ in range(100):
            try:
                fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
            except OSError as err:
                if err.errno != errno.ENXIO:  # ENXIO: no reader yet
                    return
                time.sleep(0.1)
                continue
            os.write(fd, b"read = true\n")
            os.close(fd)
            return

    threading.Thread(target=writer, daemon=True).start()


def test_a_scenario_is_read_only_from_a_regular_file_of_bounded_size(tmp_path, capsys):
    """/dev/zero (it read 3 GB), a FIFO (it blocked) and a 2 MB file are refused without
    being read whole."""
    import os

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    _unblock_a_reader(fifo)  # a regression then fails this test instead of hanging the suite
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * 2_000_000 + "\n")
    for path, message in ((fifo, "not a regular file"), (big, "over 1000000 bytes, not a scenario")):
        status, _, err = run(capsys, "simulate", "--scenario", path, "--out", tmp_path / "a.csv")
        assert status == 2 and message in err and err.count("\n") == 1, err
    # /dev/zero in a process of at most 2 GB and 60 s: a regression fails, it does not eat the machine
    import resource
    import sys

    def limited():
        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))

    done = subprocess.run([sys.executable, "-m", "apfc.cli", "simulate", "--scenario", "/dev/zero", "--out",
                           str(tmp_path / "a.csv")], capture_output=True, text=True, timeout=60, preexec_fn=limited,
                          cwd=ROOT)
    assert done.returncode == 2 and "/dev/zero: not a regular file" in done.stderr, done.stderr[-500:]


def test_tracebacks_of_round_3_are_one_line(tmp_path, capsys):
    """Each once ended in a traceback: a random axis whose range overflows; simulate --out
    a folder; reproduce --duration 1e9; codegen --out where nothing can be written; derive
    where the module's path is a folder; a q_range bound of 401 digits (one joint or two)."""
    from derive.mechanisms import FOLDER

    cases = [
        (["sweep", "--controller", "pi", "--random", "set.m=uniform(-1e308,1e308)", "--out", tmp_path / "r.csv"],
         "uniform(A, B) needs B - A within float range"),
        (["simulate", "--controller", "pi", "--out", "."], "--out .: is a folder"),
        (["reproduce", "--duration", "1e9", "--out", tmp_path / "rep"], "over the limit of 2e+07"),
        (["codegen", "--controller", "pi", "--out", "/proc/self"], "cannot write"),
    ]
    (tmp_path / "d" / "single_link.py").mkdir(parents=True)
    cases.append((["derive", FOLDER / "single_link.toml", "--out", tmp_path / "d"], "single_link.py: it is a folder"))
    wide = tmp_path / "wide.toml"
    wide.write_text(re.sub(r"q_range = \[[^]]*\]", f"q_range = [-{BIG}, 1.5]",
                           (FOLDER / "single_link.toml").read_text()))
    cases.append((["derive", wide, "--out", tmp_path / "w"], "kinematics.q_range: expected [low, high], finite"))
    wide2 = tmp_path / "wide2.toml"  # the n-joint reader likewise
    wide2.write_text((FOLDER / "planar_two_link.toml").read_text().replace("[[-1.2, 1.2], [0.3, 2.8]]",
                                                                            f"[[-{BIG}, 1.2], [0.3, 2.8]]"))
    cases.append((["derive", wide2, "--out", tmp_path / "w2"], "kinematics.q_range: expected 2 intervals"))
    for args, message in cases:
        status, _, err = run(capsys, *args)
        assert status == 2 and message in err and err.count("\n") == 1, (args, err)


def test_a_resumed_table_with_a_cell_that_is_not_a_number_runs_that_row_again(tmp_path, capsys):
    """A row whose outcome cell is not a number (edited by hand) or whose status is
    neither ok nor failed is run again; --plot then draws (it ended in a traceback)."""
    out = tmp_path / "t.csv"
    args = ["sweep", "--controller", "pi", "--duration", "0.1", "--grid", "K_i=1,2", "--out", out, "--plot"]
    assert run(capsys, *args)[0] == 0
    lines = out.read_text().splitlines(keepends=True)
    cells = lines[1].split(",")
    cells[-2] = "abc"  # wall_s
    lines[1] = ",".join(cells)
    lines[2] = lines[2].replace(",ok,", ",maybe,", 1)
    out.write_text("".join(lines))
    status, _, err = run(capsys, *args)
    assert status == 0 and "2 row(s) of" in err and "running them again" in err, err
    assert "abc" not in out.read_text() and "maybe" not in out.read_text()


def test_the_time_budget_says_it_is_wall_time_and_where_the_simulation_was(tmp_path, capsys, monkeypatch):
    """A budget stop says the wall time spent and the simulated time reached (it read 'at
    t=0 s' after 30 s of work, as if nothing had run); simulate and reproduce have a
    budget by default (600 s) that --max-seconds 0 lifts. (The slow run: every sample of
    10 kHz through CVODES, about a minute; the undamped sensor's blow-up it used to be now
    stops as diverged within the budget.)"""
    from apfc.cli import runs

    status, _, err = run(capsys, "simulate", "--controller", "adaptive", "--rate", "10000", "--no-batches",
                         "--duration", "40", "--max-seconds", "0.5", "--out", tmp_path / "a.csv")
    assert status == 1
    assert "longer than max_seconds = 0.5 s of wall time, at simulated t=" in err, err
    seen = []
    monkeypatch.setattr(runs, "simulate", lambda args: seen.append(args.max_seconds) or 0)
    monkeypatch.setattr(runs, "reproduce", lambda args: seen.append(args.max_seconds) or 0)
    run(capsys, "simulate", "--controller", "pi", "--out", tmp_path / "x.csv")
    run(capsys, "reproduce")
    assert seen == [600.0, 600.0]
    monkeypatch.undo()
    import apfc.reproduce

    budgets = []
    monkeypatch.setattr(apfc.reproduce, "reproduce", lambda out, duration, max_seconds: budgets.append(max_seconds))
    for given in ("0", "30"):
        run(capsys, "reproduce", "--max-seconds", given, "--out", tmp_path / "rep")
    assert budgets == [None, 30.0]


# -- 8. a kinetic energy written the usual way -------------------------------------------------

def _two_link_kinetic(tmp_path, kinetic: str) -> Path:
    from derive.mechanisms import FOLDER

    text = (FOLDER / "planar_two_link.toml").read_text()
    text = re.sub(r'kinetic = "[^"]*"', f'kinetic = "{kinetic}"', text, count=1)
    path = tmp_path / "arm.toml"
    path.write_text(text.replace('name = "planar_two_link"', 'name = "arm"'))
    return path


def test_a_kinetic_energy_written_as_sum_of_m_v_squared_is_accepted(tmp_path):
    """The two-link arm's kinetic energy written the usual way, sum m |v_c|^2 / 2 + I w^2 / 2
    with the centres' velocities as sines and cosines: accepted (it was refused as 'not
    quadratic in the rates': the residual held sin^2 + cos^2 - 1), with the textbook H of
    planar_two_link; a kinetic energy with a term linear in a rate is still refused."""
    import sympy as sp

    from derive.mechfile import MechanismFileError, load

    v1 = "(-c1*sin(q1)*q1dot)**2 + (c1*cos(q1)*q1dot)**2"
    v2x = "(-l1*sin(q1)*q1dot - c2*sin(q1 + q2)*(q1dot + q2dot))"
    v2y = "(l1*cos(q1)*q1dot + c2*cos(q1 + q2)*(q1dot + q2dot))"
    usual = f"m1*({v1})/2 + I1*q1dot**2/2 + m2*({v2x}**2 + {v2y}**2)/2 + I2*(q1dot + q2dot)**2/2"
    from derive.mechanisms import FOLDER

    mine, book = load(_two_link_kinetic(tmp_path, usual)), load(FOLDER / "planar_two_link.toml")
    assert (mine.H - book.H).applyfunc(sp.simplify) == sp.zeros(2, 2)
    with pytest.raises(MechanismFileError, match="quadratic in the rates"):
        load(_two_link_kinetic(tmp_path, usual + " + m1*q1dot"))


def _four_link_usual(tmp_path) -> Path:
    """A four-link planar arm whose kinetic energy is written the usual way."""
    phi = lambda i: "(" + " + ".join(f"q{j}" for j in range(1, i + 1)) + ")"  # noqa: E731
    rate = lambda i: "(" + " + ".join(f"q{j}dot" for j in range(1, i + 1)) + ")"  # noqa: E731
    T = []
    for i in range(1, 5):
        vx = " + ".join([f"(-l{j}*sin({phi(j)})*{rate(j)})" for j in range(1, i)]
                        + [f"(-c{i}*sin({phi(i)})*{rate(i)})"])
        vy = " + ".join([f"(l{j}*cos({phi(j)})*{rate(j)})" for j in range(1, i)] + [f"(c{i}*cos({phi(i)})*{rate(i)})"])
        T.append(f"m{i}*(({vx})**2 + ({vy})**2)/2 + I{i}*{rate(i)}**2/2")
    tip = [" + ".join(f"l{j}*{f}({phi(j)})" for j in range(1, 5)) for f in ("cos", "sin")]
    unknown = [f"{p}{i}" for p in "mIc" for i in range(1, 5)] + ["m", "k_w", "x_w", "k_s"]
    text = "\n".join([
        '[mechanism]', 'name = "four_link"', '[coordinates]', 'q = ["q1", "q2", "q3", "q4"]',
        'x = ["x1", "x2", "x3", "x4"]', '[parameters]', 'known = ["l1", "l2", "l3", "l4"]',
        f"unknown = {unknown!r}".replace("'", '"'), '[robot]', f'kinetic = "{" + ".join(T)}"', '[kinematics]',
        f'x = ["{tip[0]}", "{tip[1]}", "{phi(4)}", "q4"]',
        'q_range = [[-0.5, 0.5], [0.3, 1.2], [0.3, 1.2], [0.3, 1.2]]',
        '[passive]', 'H = [["m", "0", "0", "0"], ["0", "m", "0", "0"], ["0", "0", "m", "0"], ["0", "0", "0", "m"]]',
        'C = ["0", "0", "0", "0"]', 'G = ["k_w*delta*(x1 - x_w)", "k_s*x2", "k_s*x3", "k_s*x4"]',
        '[[switch]]', 'name = "delta"', 'guard = "x1 > x_w"', '[defaults]',
        *(f"{p} = {v}" for p, v in zip(["l1", "l2", "l3", "l4"], [1.0, 0.8, 0.5, 0.3], strict=True)),
        *(f"{p} = 0.5" for p in unknown if p != "x_w"), "x_w = 1.5", ""])
    path = tmp_path / "four_link.toml"
    path.write_text(text)
    return path


def test_a_four_link_kinetic_energy_written_the_usual_way_is_read_in_seconds(tmp_path):
    """Four links, sum m |v_c|^2 / 2 + I w^2 / 2: each inertia entry was simplified by
    simplify(), over ten minutes (the refusal before that took 282 s); now the sines'
    and cosines' products are folded into cosines of angle differences, and the file is
    read within the child's 60 s (3.6 s here) with the textbook H: cosines of joint
    angles and their sums only, no sine left, and I1 + ... as the first entry's constant."""
    import sys

    code = ("import sympy as sp, sys; from derive.mechfile import load; m = load(sys.argv[1]); "
            "print(all(not e.has(sp.sin) for e in m.H), m.H[3, 3])")
    done = subprocess.run([sys.executable, "-c", code, str(_four_link_usual(tmp_path))], capture_output=True,
                          text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "I4", "+", "c4**2*m4"], done.stdout


def test_sigterm_to_a_sweep_with_workers_exits_143(tmp_path):
    """SIGTERM to a sweep running on 2 local workers ends it as SIGTERM (exit 143, one
    'terminated (SIGTERM)' line), not as Ctrl-C (it exited 130)."""
    import os
    import signal
    import sys
    import time

    out = tmp_path / "t.csv"
    proc = subprocess.Popen([sys.executable, "-m", "apfc.cli", "sweep", "--controller", "nonadaptive", "--rate",
                             "10000", "--no-batches", "--duration", "2", "--grid", "K_i=1,2,3,4", "--workers", "2",
                             "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env={**os.environ, "MPLBACKEND": "Agg"})
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "apfc sweep: terminated (SIGTERM)" in err and "Traceback" not in err, err


# -- 6. derive work that grows combinatorially is measured before it is done ---------------------

def _derive_in_child(path: Path, seconds: float = 60):
    """``apfc derive PATH`` in a child with a deadline: (exit status, stderr). A refusal
    that came only after the work (minutes) fails the deadline instead of hanging."""
    import sys

    done = subprocess.run([sys.executable, "-m", "derive", str(path), "--out", str(path.parent / "out")],
                          capture_output=True, text=True, cwd=ROOT, timeout=seconds)
    return done.returncode, done.stderr


def _single_link(tmp_path, **replace) -> Path:
    from derive.mechanisms import FOLDER

    text = (FOLDER / "single_link.toml").read_text().split("# Gamma")[0]
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "big.toml"
    path.write_text(text.replace('name = "single_link"', 'name = "big"'))
    return path


def test_more_switches_than_the_limit_are_refused_by_the_reader(tmp_path):
    """30 switches once ran for minutes (the identity is proved for each of 2**31 switch
    combinations); more than MAX_SWITCHES are refused in one line naming the limit, and
    exactly MAX_SWITCHES are read."""
    from derive.mechanism import MAX_SWITCHES
    from derive.mechfile import MechanismFileError, load

    def file(n):
        extra = "".join(f'[[switch]]\nname = "d{i}"\nguard = "x > L_r - L_m + {i + 1}/100"\n\n' for i in range(n - 1))
        c = " + ".join(f"b*d{i}*xdot" for i in range(n - 1))
        return _single_link(tmp_path, **{'C = "b*delta*xdot"': (f'C = "b*delta*xdot + {c}"' if c
                                                                else 'C = "b*delta*xdot"'),
                                         "[defaults]": extra + "[defaults]"})

    assert len(load(file(MAX_SWITCHES)).switches) == MAX_SWITCHES
    with pytest.raises(MechanismFileError, match=rf"switch: {MAX_SWITCHES + 1} switches \(limit {MAX_SWITCHES}"):
        load(file(MAX_SWITCHES + 1))


def test_a_field_that_expands_in_joint_space_past_the_limit_is_refused_before_expanding(tmp_path):
    """A two-link G with (x1 + x2 + k_w + b_w)**20 is 1771 products as written but over
    50000 once x1, x2 are the arm's kinematics; it ran for over 600 s and 609 MB. Now the
    joint-space part is measured before it is expanded and refused in one line."""
    from derive.mechanisms import FOLDER

    text = (FOLDER / "planar_two_link.toml").read_text().replace('name = "planar_two_link"', 'name = "big"')
    path = tmp_path / "big.toml"
    path.write_text(text.replace('"k_w*delta*(x1 - x_w)"', '"k_w*delta*(x1 - x_w) + (x1 + x2 + k_w + b_w)**20"'))
    status, err = _derive_in_child(path)
    assert status == 2, err
    assert err.strip().count("\n") == 0 and "passive.G (component 1)" in err and "20000 products" in err, err


def test_more_parameter_products_than_the_limit_are_refused_before_grouping(tmp_path):
    """(x + k + m)**30 in the passive G is 496 products (under the field limit) but as
    many distinct parameter products, each factored (30 s) and each an estimate of the
    adaptive law; more than MAX_PRODUCTS are refused in one line before grouping."""
    from derive.mechanism import MAX_PRODUCTS

    path = _single_link(tmp_path,
                        **{'G = "k*delta*(x + L_m - L_r)"': 'G = "k*delta*(x + L_m - L_r) + (x + k + m)**30"'})
    status, err = _derive_in_child(path, seconds=20)
    assert status == 2, err
    assert err.strip().count("\n") == 0 and f"more than {MAX_PRODUCTS} distinct products" in err, err


@pytest.mark.parametrize("term,message", [
    ("m*1e15**20*1e15**20",
     "passive.G: k*delta*(x + L_m - L_r) + m*1e15**20*1e15**20 holds a constant beyond float range"),
    ("m*1e-15**20*1e-15**20*x", "holds a constant beyond float range"),   # 1e-600: every value zero
    ("m*(1e15*x + 1)**64", "big.toml: a constant of the derivation grew beyond float range"),  # 1e960 once expanded
])
def test_a_constant_beyond_float_range_is_one_line(tmp_path, term, message):
    """A constant with no float near it (the product of two 1e300 powers is the exact
    integer 10**600) overflowed at every random point of the regressor's checks: an
    OverflowError traceback. As written it is refused by field; grown by the derivation's
    expansion it is refused for the file, one line, exit 2."""
    path = _single_link(tmp_path, **{'G = "k*delta*(x + L_m - L_r)"': f'G = "k*delta*(x + L_m - L_r) + {term}"'})
    status, err = _derive_in_child(path)
    assert status == 2 and err.strip().count("\n") == 0 and message in err, err


def _sweep_with_workers(out: Path):
    """``apfc sweep`` of 4 sampled runs (about 8 s each) on 2 local workers, in a session of
    its own (so that a signal can go to its whole process group, as Ctrl-C at a terminal)."""
    import os
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-m", "apfc.cli", "sweep", "--controller", "nonadaptive", "--rate",
                             "10000", "--no-batches", "--duration", "8", "--grid", "K_i=1,2,3,4", "--workers", "2",
                             "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            start_new_session=True, env={**os.environ, "MPLBACKEND": "Agg"})
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline:  # the table exists: workers are starting
        time.sleep(0.02)
    return proc


@pytest.mark.parametrize("when,to_group", [(0.2, True), (4.0, True), (4.0, False)])
def test_ctrl_c_to_a_sweep_with_workers_stops_it_at_once_in_one_line(tmp_path, when, to_group):
    """SIGINT to a sweep on 2 workers, to its process group (Ctrl-C at a terminal) while the
    workers are still importing or in their runs, or to the sweep's process alone: it
    ends within 5 s (it took 28 s, the workers finishing their runs, and up to 86 s), exit
    130, one 'interrupted' line and no worker's KeyboardInterrupt traceback (two were
    printed when the workers were importing)."""
    import os
    import signal
    import time

    proc = _sweep_with_workers(tmp_path / "t.csv")
    time.sleep(when)
    start = time.monotonic()
    if to_group:
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert time.monotonic() - start < 5.0, err
    assert proc.returncode == 130 and "Traceback" not in err and "apfc sweep: interrupted" in err, err


def _apfc_with_file_limit(limit: int, *args, cwd: Path):
    """``apfc ARGS`` in a child whose files cannot grow past ``limit`` bytes (RLIMIT_FSIZE,
    SIGXFSZ ignored: a write then fails as on a full disk). (exit status, stderr)."""
    import os
    import resource
    import signal
    import sys

    def limited():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    done = subprocess.run([sys.executable, "-m", "apfc.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, preexec_fn=limited, timeout=300, env={**os.environ, "MPLBACKEND": "Agg",
                                                                           "PYTHONPATH": str(ROOT)})
    return done.returncode, done.stderr


def test_a_full_disk_during_simulate_is_one_line_saying_what_was_lost(tmp_path):
    """The run's CSV cannot be written (a full disk): it was an OSError traceback, the
    computed rows lost unsaid. Now one line, exit 1, naming the rows computed and not
    saved; no partial file is left (every output is written whole or not at all)."""
    status, err = _apfc_with_file_limit(100_000, "simulate", "--controller", "adaptive", "--out", "run.csv",
                                        cwd=tmp_path)
    assert status == 1 and err.strip().count("\n") == 0, err
    assert "cannot write (File too large); the run's 4051 rows to t=40 s were computed but not all saved" in err, err
    assert not list(tmp_path.glob("run*")) and not list(tmp_path.glob(".run*"))


def test_a_full_disk_during_a_sweep_is_one_line_and_the_study_resumes(tmp_path, capsys):
    """The table stops growing after some rows (a full disk): it was two chained OSError
    tracebacks. Now one line, exit 1, saying how many runs are in the
    table; the same command afterwards resumes from exactly that many and completes. (With
    --no-jit: the K_i axis reuses one Simulator, which compiles from its second run, and
    the file limit stops the compiler too, which says so in a line of its own.)"""
    args = ["sweep", "--controller", "nonadaptive", "--grid", "K_i=1:2000:40", "--duration", "1",
            "--workers", "1", "--no-jit", "--out", "t.csv"]
    status, err = _apfc_with_file_limit(2000, *args, cwd=tmp_path)
    assert status == 1 and err.strip().count("\n") == 0 and "Traceback" not in err, err
    done = int(re.search(r"\(File too large\): (\d+) of 40 runs are in it", err).group(1))
    assert 0 < done < 40 and (tmp_path / "t.csv").stat().st_size <= 2000
    status, out, err = run(capsys, *[tmp_path / "t.csv" if a == "t.csv" else a for a in args])
    assert status == 0 and f"resuming: {done} of 40 runs are already in" in err, err
    assert "40 runs (0 failed)" in out


def test_a_full_disk_during_reproduce_is_one_line(tmp_path):
    """reproduce's figures and tables cannot be written: one line, exit 1 (it was a
    traceback)."""
    status, err = _apfc_with_file_limit(3000, "reproduce", "--out", "rep", "--duration", "1", cwd=tmp_path)
    assert status == 1 and "Traceback" not in err, err
    full = "apfc reproduce: error: --out rep: cannot write (File too large)"
    assert [line for line in err.splitlines() if "error" in line] == [line for line in err.splitlines()
                                                                        if line.startswith(full)], err


def test_a_study_over_the_run_limit_is_refused_before_it_is_planned(capsys, tmp_path):
    """A study is planned up front (every run's settings and key): 1e6 runs, the old limit,
    spent 22 s and 1.1 GB (70 s and 3.3 GB with 2 workers) before the first run. The limit
    is 1e5 (2.4 s, 150 MB); one run more is refused in one line, exit 2, suggesting a split."""
    from apfc.study.axes import MAX_RUNS

    assert MAX_RUNS == 100_000
    status, _, err = run(capsys, "sweep", "--controller", "nonadaptive", "--grid", "K_i=1:1000:1000",
                         "--grid", "set.m=1:10:101", "--out", tmp_path / "t.csv")
    assert status == 2 and err == ("apfc sweep: error: 101000 runs: more than the limit of 100000; narrow the axes, "
                                   "or split the study into several (one --out each)\n"), err
    assert not (tmp_path / "t.csv").exists()


@pytest.mark.parametrize("command", ["simulate", "sweep"])
def test_the_nominal_run_of_default_gains_keeps_the_time_budget(tmp_path, capsys, command):
    """The non-adaptive run that picks default adaptation gains ran with no time budget, so
    a model whose nominal run grinds hung simulate and sweep past --max-seconds (a sweep
    before its table existed). It now has the command's budget: cartesian_hertz (no
    [gamma] table) over 1e4 s, a nominal run of about a second, with --max-seconds 0.05
    stops in the nominal run, one line naming it, exit 2."""
    extra = ["--grid", "K_i=400,800"] if command == "sweep" else []
    status, _, err = run(capsys, command, "--model", "cartesian_hertz", "--controller", "adaptive", "--duration", "1e4",
                         "--max-seconds", "0.05", *extra, "--out", tmp_path / "t.csv")
    assert status == 2 and err.count("\n") == 1, err
    assert ("default adaptation gains: the nominal (non-adaptive) run stopped: stopped: the run took longer than "
            "max_seconds = 0.05 s of wall time") in err, err
    # the scenario's nominal run, not the flag --controller the user may not even have given
    assert "--controller:" not in err and "runs the non-adaptive law over this scenario" in err, err


@pytest.mark.parametrize("first,second", [("K_i.1=300,400", "K_i=100,200"), ("K_i=100,200", "K_i.1=300,400"),
                                          ("q0.2=1.4,1.6", "q0=0.1,0.2"), ("F_d.1=8,9", "F_d=10,11")])
def test_an_axis_over_every_component_and_one_over_a_component_are_refused(tmp_path, capsys, first, second):
    """--grid K_i.1=300,400 --grid K_i=100,200 ran 4 rows with 2 keys: the later axis set
    component 1 as well, and 300 vanished (the order decided which). The two set one
    setting: refused in one line before any run, whichever comes first."""
    status, _, err = run(capsys, "sweep", "--model", "planar_two_link", "--controller", "nonadaptive",
                         "--duration", "1", "--grid", first, "--grid", second, "--out", tmp_path / "t.csv")
    whole, part = sorted([first.split("=")[0], second.split("=")[0]], key=len)
    assert status == 2 and err == (f"apfc sweep: error: axes {whole} and {part} both set component "
                                   f"{part[-1]} of {whole}; give one\n"), err
    assert not (tmp_path / "t.csv").exists()


def test_a_full_disk_during_codegen_leaves_no_cut_file(tmp_path):
    """CasADi writes the step's .c and .h in place and says nothing when a write fails: a
    full disk left 1000-byte files in --out, exit 2. They are now written in a private
    folder, checked whole (both end in '#endif') and renamed into place: nothing is left,
    one line, exit 1 (a failure, not bad input)."""
    status, err = _apfc_with_file_limit(1000, "codegen", "--controller", "adaptive", "--out", "cg", cwd=tmp_path)
    assert status == 1 and err.count("\n") == 1 and "cut short (a full disk?)" in err, err
    assert not list((tmp_path / "cg").iterdir())


def test_many_products_of_one_column_are_grouped_in_seconds(tmp_path):
    """(k + b)**19 (m + d)**18 in the passive G: 380 products of unknowns (under the limit
    of 400), all multiplying one column, so all merge into one group. Each merge factored
    the growing sum (over 300 s); the sum is now factored once. The child's deadline of
    60 s holds it (6 s here), and the derivation succeeds with the sum as one group."""
    path = _single_link(tmp_path, **{'G = "k*delta*(x + L_m - L_r)"':
                                     'G = "k*delta*(x + L_m - L_r) + (k+b)**19*(m+d)**18"'})
    status, err = _derive_in_child(path)
    assert status == 0, err
    # the products merged with the contact offset's group (one column): one group of six
    big = (path.parent / "out" / "big.py").read_text()
    assert "'d*(L_m*delta*k - L_r*delta*k + b**19*d**18 + 18*b**19*d**17*m" in big


BAD_LAWS = '''
from apfc import Controller


class Raises(Controller):
    name = "raises"

    def law(self, model, sig):
        return sig.F_d - sig.F + undefined_name, sig.F_d - sig.F  # noqa: F821


class NotAPair(Controller):
    name = "not_a_pair"

    def law(self, model, sig):
        return 1.0


class WrongSize(Controller):
    name = "wrong_size"

    def law(self, model, sig):
        return [sig.F, sig.F], sig.F_d - sig.F
'''


@pytest.mark.parametrize("law, text", [
    ("Raises", "controller badlaws:Raises: its law(...) raised NameError: name 'undefined_name' is not defined"),
    ("NotAPair", "controller badlaws:NotAPair: its law(...) must return (tau, rates of its states), got float"),
    ("WrongSize", "returned a torque of 2 and rates of 1 entries; single_link needs 1"),
])
def test_a_law_of_ones_own_that_fails_is_one_line(tmp_path, monkeypatch, capsys, law, text):
    """A law of one's own whose law() raises, returns no pair, or returns the wrong sizes
    printed a Python traceback from inside the closed loop's construction; now one line
    naming the law and what it did, exit 2 (simulate and codegen both call it). Catches
    the law called unchecked anywhere."""
    (tmp_path / "badlaws.py").write_text(BAD_LAWS)
    monkeypatch.chdir(tmp_path)
    for command in (["simulate", "--duration", "0.1", "--out", tmp_path / "r.csv"],
                    ["codegen", "--out", tmp_path / "c"]):
        status, _, err = run(capsys, command[0], "--controller", f"badlaws:{law}", *command[1:])
        assert status == 2 and err.count("\n") == 1 and text in err, err
    sys.modules.pop("badlaws", None)


def test_apfc_plot_out_named_like_a_figure_is_refused(tmp_path, capsys):
    """apfc plot run.csv --out x.png made a folder named x.png holding the four figures;
    --out is the folder for them, so a figure-like name is one line, exit 2, and nothing
    is made. Catches the folder created anyway."""
    status, _, err = run(capsys, "simulate", "--controller", "pi", "--duration", "0.2", "--out", tmp_path / "run.csv")
    assert status == 0, err
    status, _, err = run(capsys, "plot", tmp_path / "run.csv", "--out", tmp_path / "x.png")
    assert status == 2 and err.count("\n") == 1 and "a folder for the figures" in err, err
    assert not (tmp_path / "x.png").exists()
