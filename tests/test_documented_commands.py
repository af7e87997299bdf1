"""The commands the docs show, run as a new user runs them: in a clone, from its root.

Every line of a shell block (```sh) of the README and docs/ is a documented command; each
is classified below (run in the default suite, run among the slow tests, or not run here
and why), and a test fails on a documented command that is not, so a command added to
the docs is covered the day it is. The runnable ones run in order, in a copy of the
repository made a git repository of its own, and must exit 0 and leave `git status
--porcelain` empty: a documented command writes only into out/ (git-ignored at any depth)
or a file the user named. The examples likewise: each parses its arguments (--help prints
its usage and writes nothing) and writes into out/ by default.
"""

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
NAME = "my_mechanism"  # the mechanism of the user's my.toml, for the docs' <name>

RUN, SLOW = "run", "slow"
NOT_RUN = {  # a documented command not run here: why
    "python -m pip install -e .": "the install itself (this suite runs in it)",
    'python -m pip install -e ".[test]"': "the install itself (this suite runs in it)",
    "python -m pytest": "the suite itself",
    'python -m pip install -e ".[docs]"': "an install (CI builds the docs site after it)",
    "mkdocs build --strict": "CI builds the site (.ci/run); site/ is git-ignored",
    "apfc derive": "rewrites the installed package's generated/ (tests/test_derive.py holds it fresh)",
    "apfc derive --check": "tests/test_derive.py runs it",
    "apfc bench": "minutes, and its peers need the bench extra (docs/benchmarks.md re-measures it)",
}
SLOW_COMMANDS = {  # the long ones (and those that need them), outside the default suite
    "apfc reproduce --out out",
    "apfc simulate --model out/gen/<name>.py --controller adaptive --out out/my.csv --plot",
    "apfc simulate --model out/gen/<name>.py --controller adaptive --out out/run.csv --plot",
    "apfc plot out/run.csv --out out/figures",
    "apfc simulate --model out/gen/ur5_press.py --controller adaptive --duration 80 --out out/ur5.csv --plot",
    "apfc codegen --model out/gen/ur5_press.py --controller adaptive --out out/c",
    "apfc simulate --controller own_law:ExplicitForce --duration 20 --out out/run.csv --plot",
    "apfc simulate --scenario out/run.json --controller own_law:ExplicitForce --out out/again.csv",
    "apfc sweep --controller own_law:ExplicitForce --grid F_d=1,2,4 --out out/study.csv",
    "apfc simulate --controller adaptive --rate 10000 --record-every 100 --out out/thin.csv",
    ("apfc sweep --controller adaptive --grid 'gamma.d/m=log:1:100:5' --grid K_i=200:1000:5 --out out/gains_map.csv "
     "--plot"),
    ("apfc sweep --controller adaptive --random 'set.m=uniform(3.5,6.5)' --samples 100 --seed 1 --workers 2 "
     "--out out/mc.csv --plot"),
    ("apfc sweep --controller adaptive --stop-outside-range --grid 'gamma.d*delta*k/m=log:100:10000:5' "
     "--grid 'K_i=log:100:1600:5' --out out/map.csv --plot"),
}


def documented() -> list[tuple[str, str, str]]:
    """(page, folder, command) of every command line of the shell blocks of the README and
    docs/, in page order: continuation lines joined, comments dropped, a line of `&&`
    split, `cd DIR` kept as the folder of the block's later lines (the repository root,
    '.', otherwise). Each command in shlex's quoting (one spelling however written)."""
    pages = [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
    found = []
    for page in pages:
        for block in re.findall(r"```sh\n(.*?)```", page.read_text(), flags=re.DOTALL):
            folder = "."
            for line in block.replace("\\\n", " ").splitlines():
                for part in line.split("&&"):
                    words = shlex.split(part, comments=True)
                    if not words:
                        continue
                    if words[0] == "cd":
                        folder = words[1]
                        continue
                    found.append((str(page.relative_to(ROOT)), folder, shlex.join(words)))
    return found


def _spelt(command: str) -> str:
    """``command`` in shlex's quoting, as ``documented`` gives it."""
    return shlex.join(shlex.split(command))


NOT_RUN = {_spelt(c): why for c, why in NOT_RUN.items()}
SLOW_COMMANDS = {_spelt(c) for c in SLOW_COMMANDS}


def how(command: str) -> str:
    """RUN, SLOW or the reason the command is not run here."""
    if command in NOT_RUN:
        return NOT_RUN[command]
    return SLOW if command in SLOW_COMMANDS else RUN


def test_every_documented_command_is_classified():
    """Every classification names a command the docs still show (a stale entry would keep
    a command out of the run that the docs no longer hold), and the documented commands
    are many: the extraction still reads the blocks. Catches a renamed command left in
    NOT_RUN or SLOW_COMMANDS, and an extraction that finds nothing."""
    commands = {c for _, _, c in documented()}
    assert len(commands) > 30
    assert set(NOT_RUN) <= commands and SLOW_COMMANDS <= commands, (set(NOT_RUN) | SLOW_COMMANDS) - commands


@pytest.fixture
def clone(tmp_path):
    """A copy of the repository's tracked files (as they are in the work tree), made a git
    repository of its own with one commit, and the user's own mechanism file my.toml (the
    paper's, named my_mechanism) committed beside them, and the URDF tutorial's ur5_press.toml
    with the UR5's URDF copied beside it: what a new user has."""
    tracked = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    copy = tmp_path / "apfc"
    for name in tracked.decode().split("\0"):
        if name and (ROOT / name).is_file():
            (copy / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, copy / name)
    text = (ROOT / "derive/mechanisms/single_link.toml").read_text()
    (copy / "my.toml").write_text(re.sub(r'(?m)^name = "single_link"', f'name = "{NAME}"', text, count=1))
    from test_robots_pinocchio import robot_file  # the URDF tutorial's UR5: its file, its URDF copied beside it
    from test_urdf_ur5 import tutorial_text

    shutil.copy(robot_file("ur_description/urdf/ur5_robot.urdf"), copy / "ur5_robot.urdf")
    (copy / "ur5_press.toml").write_text(tutorial_text())
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-c", "commit.gpgsign=false"]
    subprocess.run(["git", "init", "-q"], cwd=copy, check=True)
    subprocess.run(["git", "add", "-A"], cwd=copy, check=True)
    subprocess.run([*git, "commit", "-qm", "clone"], cwd=copy, check=True)
    return copy


def status(copy: Path) -> str:
    return subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=copy,
                          capture_output=True, text=True, check=True).stdout


def shell(command: str, cwd: Path, timeout=900) -> subprocess.CompletedProcess:
    """``command`` in bash in ``cwd``, with this venv's python and apfc first on PATH."""
    env = {**os.environ, "MPLBACKEND": "Agg", "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
    command = command.replace("<name>", NAME)
    return subprocess.run(["bash", "-c", command], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def _run_documented(clone, kinds):
    """Run each documented command of ``kinds`` once (its first page: the README and
    docs/index.md show the same ones), in page order; return how many ran of each kind."""
    ran, seen = dict.fromkeys(kinds, 0), set()
    for page, folder, command in documented():
        if how(command) not in kinds or (folder, command) in seen:
            continue
        seen.add((folder, command))
        if command.startswith(("cc ", "out/loop")) and shutil.which("cc") is None:
            continue  # no C compiler here: the C loop is not built
        res = shell(command, clone / folder)
        assert res.returncode == 0, f"{page}: {command} (in {folder}): {res.stderr[-2000:]}"
        assert status(clone) == "", f"{page}: {command} (in {folder}) left: {status(clone)}"
        ran[how(command)] += 1
    return ran


def test_the_documented_commands_run_and_leave_the_clone_clean(clone):
    """Every fast documented command, in the docs' order, from the clone's root (or the
    folder its block cd's into), exits 0 and leaves git status empty. Before: the README's
    `--out run.csv` left run.json untracked, and own-law.md's block (run in examples/)
    examples/run.json. Catches a documented command that fails, or writes where git sees
    it."""
    assert _run_documented(clone, [RUN])[RUN] > 20


@pytest.mark.slow
def test_the_long_documented_commands_run_and_leave_the_clone_clean(clone):
    """The long documented commands (reproduce, the sweeps, a 10 kHz run, a law of one's
    own), among the others in the docs' order (a later command reads an earlier one's
    files), likewise."""
    assert _run_documented(clone, [RUN, SLOW])[SLOW] == len(SLOW_COMMANDS)


EXAMPLES = sorted(p.name for p in (ROOT / "examples").glob("*.py"))


def test_every_example_parses_its_arguments_and_help_writes_nothing(clone):
    """`python examples/X.py --help` prints its usage and writes nothing (paper_studies.py
    took '--help' for its output folder and made a folder of that name); a stray argument
    is refused by argparse (exit 2). Catches an example that reads sys.argv by hand."""
    for name in EXAMPLES:
        res = shell(f"python examples/{name} --help", clone)
        assert res.returncode == 0 and res.stdout.startswith(f"usage: {name}"), (name, res.stderr)
        assert status(clone) == "", (name, status(clone))
        res = shell(f"python examples/{name} a b c d --nosuch", clone)
        assert res.returncode == 2 and "error:" in res.stderr and status(clone) == "", (name, res.stderr)


@pytest.mark.parametrize("name", ["call_generated_functions.py", "new_mechanism.py"])
def test_an_example_writes_into_out_by_default(clone, name):
    """An example run with no arguments from the clone's root exits 0 and leaves git
    status empty (it writes into out/, git-ignored). Catches a default output folder that
    git sees (paper_studies.py's was studies/)."""
    res = shell(f"python examples/{name}", clone)
    assert res.returncode == 0, res.stderr
    assert status(clone) == ""


@pytest.mark.slow
@pytest.mark.parametrize("name", ["own_law.py", "paper_studies.py", "reproduce_figures.py"])
def test_a_long_example_writes_into_out_by_default(clone, name):
    """The long examples likewise (own_law.py also from examples/, where its tutorial runs
    it)."""
    res = shell(f"python examples/{name}", clone)
    assert res.returncode == 0, res.stderr
    assert status(clone) == "" and (clone / "out").is_dir()
