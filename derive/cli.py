"""The derive step's command line, also reached as ``apfc derive``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from derive.codegen import GENERATED, check, write
from derive.mechanisms import builtin
from derive.mechfile import MechanismFileError, load
from derive.regressor import NotLinearInParameters
from derive.safe_expr import ExpressionError


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="apfc derive",
        description="Derive regressors and write one generated module per mechanism. Without "
                    "files: the built-in mechanisms into generated/. With files: those "
                    "mechanisms into --out (default: the current folder).")
    ap.add_argument("files", nargs="*", type=Path, help="mechanism TOML files")
    ap.add_argument("--check", action="store_true",
                    help="regenerate into a temporary folder and fail if the output folder is stale")
    ap.add_argument("--out", type=Path, default=None, help="output folder")
    args = ap.parse_args(argv)
    start = time.perf_counter()
    try:
        if args.files:
            mechs = [load(f) for f in args.files]
            out = args.out or Path(".")
        else:
            mechs = list(builtin().values())
            out = args.out or GENERATED
        if args.check:
            diff = check(mechs, out)
            if diff:
                sys.stdout.write(diff)
                fix = "apfc derive" + "".join(f" {f}" for f in args.files) + (f" --out {args.out}" if args.out else "")
                print(f"\n{out} is stale. Update it with: {fix}", file=sys.stderr)
                return 1
            print(f"{out} is fresh ({len(mechs)} mechanism(s), {time.perf_counter() - start:.2f} s)")
            return 0
        for path in write(mechs, out):
            print(f"wrote {path}")
    except (MechanismFileError, ExpressionError, NotLinearInParameters, ValueError) as err:
        print(f"apfc derive: error: {err}", file=sys.stderr)
        return 2
    print(f"derived {len(mechs)} mechanism(s) in {time.perf_counter() - start:.2f} s")
    return 0
