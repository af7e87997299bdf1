"""The derive step's command line, also reached as ``apfc derive``."""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from derive import progress
from derive.codegen import GENERATED, check, write
from derive.mechanisms import FOLDER, builtin
from derive.mechfile import MechanismFileError, load
from derive.regressor import NotLinearInParameters
from derive.safe_expr import ExpressionError

ERRORS = (MechanismFileError, ExpressionError, NotLinearInParameters, ValueError)


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _writable_folder(out: Path) -> str | None:
    """Why ``out`` cannot receive the generated modules, or None: checked before the
    derivation (which can take a minute), not after it."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as err:
        return f"--out {out}: cannot write there: {err.strerror or err}"
    return None


def main(argv=None) -> int:
    """``apfc derive``: exit status."""
    return run(argv)[0]


def run(argv=None) -> tuple[int, list[Path]]:
    """``apfc derive``: (exit status, the modules written for the files given)."""
    args = parser().parse_args(argv)
    start = time.perf_counter()
    progress.on = args.progress or sys.stderr.isatty()  # a derivation of several joints takes a while
    failed = 0
    if not args.check:
        problem = _writable_folder(args.out or (Path(".") if args.files else GENERATED))
        if problem:
            print(f"apfc derive: error: {problem}", file=sys.stderr)
            return 2, []
    else:  # the folder to check must be one: a missing one is not "stale", a file under it not either
        folder = args.out or (Path(".") if args.files else GENERATED)
        if not folder.is_dir():
            what = "is not a folder" if folder.exists() else "does not exist"
            print(f"apfc derive: error: --out {folder}: {what}; --check compares the modules in a folder with "
                  "what apfc derive writes", file=sys.stderr)
            return 2, []
    if args.files:
        out = args.out or Path(".")
        jobs: list[tuple[Callable[..., list], str, str]] = []  # (loader, regenerate command, name in messages)
        for f in args.files:
            cmd = f"apfc derive {shlex.quote(str(f))}" + (f" --out {shlex.quote(str(args.out))}" if args.out else "")
            jobs.append((lambda f=f: [load(f)], cmd, str(f)))
    else:
        out = args.out or GENERATED
        jobs = [(lambda: list(builtin().values()), "apfc derive", "the built-in mechanisms")]
    stale, done, written, names = [], 0, [], dict[str, str]()
    for loader, cmd, label in jobs:
        try:
            mechs = loader()
            for m in mechs:
                if m.name in names:
                    raise ValueError(f"{m.source}: mechanism.name: {m.name!r} is also the name of "
                                     f"{names[m.name]}'s mechanism; its module would replace that one")
                names[m.name] = m.source
            commands = {m.name: cmd for m in mechs}
            if args.check:
                diff = check(mechs, out, commands)
                if diff:
                    sys.stdout.write(diff)
                    stale.append(cmd)
            else:
                for path in write(mechs, out, commands):
                    print(f"wrote {path}")
                    written.append(path)
            done += len(mechs)
        except ERRORS as err:
            print(f"apfc derive: error: {err}", file=sys.stderr)
            failed += 1
        except RecursionError:
            print("apfc derive: error: an expression is nested too deeply to derive", file=sys.stderr)
            failed += 1
        except OverflowError:  # a constant the derivation multiplied out, (1e15*x)**64: 1e960
            print(f"apfc derive: error: {label}: a constant of the derivation grew "
                  "beyond float range; write the mechanism's constants in a smaller form", file=sys.stderr)
            failed += 1
    elapsed = time.perf_counter() - start
    if not done and not failed:  # a check that checked nothing, or a derivation of nothing, is no success
        where = "the files given" if args.files else f"{FOLDER} (the built-in mechanism files)"
        print(f"apfc derive: error: no mechanism found in {where}; nothing was "
              f"{'checked' if args.check else 'derived'}", file=sys.stderr)
        return 2, []
    if args.check:
        for cmd in stale:
            print(f"\n{out} is stale. Update it with: {cmd}", file=sys.stderr)
        if not stale and not failed:
            print(f"{out} is fresh ({done} mechanism(s), {elapsed:.2f} s)")
        return (2 if failed else (1 if stale else 0)), []
    if done:
        print(f"derived {done} mechanism(s) in {elapsed:.2f} s")
    user = written if args.files else []
    if failed:
        if len(jobs) > 1:
            print(f"apfc derive: {failed} of {len(jobs)} files failed", file=sys.stderr)
        return 2, user
    return 0, user


def parser() -> argparse.ArgumentParser:
    """``apfc derive``'s parser (the docs' command-line reference is generated from it)."""
    ap = _Parser(
        prog="apfc derive",
        description="Derive regressors and write one generated module per mechanism. Without "
                    "files: the built-in mechanisms into generated/. With files: those "
                    "mechanisms into --out (default: the current folder); a bad file is "
                    "reported and the others are still derived.")
    ap.add_argument("files", nargs="*", type=Path, help="mechanism TOML files")
    ap.add_argument("--check", action="store_true",
                    help="regenerate into a temporary folder and fail if the output folder is stale")
    ap.add_argument("--out", type=Path, default=None, help="output folder")
    ap.add_argument("--progress", action="store_true",
                    help="name each step of each derivation on stderr (kinematics, passive model, regressor, "
                         "identity check, printing) with the seconds so far (default: on a terminal)")
    return ap
