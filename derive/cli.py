"""The derive step's command line, also reached as ``apfc derive``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from derive.codegen import GENERATED, check, write
from derive.mechanisms import builtin


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="apfc derive",
                                 description="Derive regressors and write generated/ modules.")
    ap.add_argument("--check", action="store_true",
                    help="regenerate into a temporary folder and fail if generated/ is stale")
    ap.add_argument("--out", type=Path, default=GENERATED, help="output folder (default: generated/)")
    args = ap.parse_args(argv)
    mechs = list(builtin().values())
    start = time.perf_counter()
    if args.check:
        diff = check(mechs, args.out)
        if diff:
            sys.stdout.write(diff)
            print(f"\ngenerated/ is stale. Update it with: apfc derive", file=sys.stderr)
            return 1
        print(f"generated/ is fresh ({len(mechs)} mechanism(s), {time.perf_counter() - start:.2f} s)")
        return 0
    for path in write(mechs, args.out):
        print(f"wrote {path}")
    print(f"derived {len(mechs)} mechanism(s) in {time.perf_counter() - start:.2f} s")
    return 0
