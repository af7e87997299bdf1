"""``apfc identify``: theta* from a log (``apfc.identify`` over ``apfc.logs``), printed as a
table and written as JSON for ``apfc simulate --theta0 @FILE``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from apfc.cli.options import flagged, pairs

__all__ = ["add_parser", "identify"]


def add_parser(sub) -> None:
    """The ``identify`` sub-command's flags on the ``apfc`` parser's ``sub``."""
    ident = sub.add_parser(
        "identify", help="estimate theta* from a log of t, q, q', F, tau by least squares (no simulation)",
        description="Stack tau - J^T F = Phi(q, q', F) theta* over the log's rows (per contact mode for a "
                    "switched group) and solve it by least squares: theta_hat per group with a standard error, "
                    "the rank and condition number, the residual's RMS per joint, and the groups the log does not "
                    "excite. The log is a CSV: apfc's own run CSV, or a user's with --columns. Nothing in it is "
                    "run; a --model PATH.py is a generated module, which is imported (use only modules you "
                    "generated).")
    ident.add_argument("log", help="the log (CSV with a header: t, the joint coordinates, their rates, F, tau)")
    ident.add_argument("--model", default="single_link", help="built-in name or path of a generated .py "
                                                              "(default single_link)")
    ident.add_argument("--columns", metavar="SIGNAL=NAME,...",
                       help="the log's names of t, q, qdot, F, tau: q=joint_pos reads joint_pos1 ... joint_posn "
                            "(joint_pos for one joint); default apfc's names (q1, q1dot, F1, tau1, or q, qdot, F, "
                            "tau)")
    ident.add_argument("--set", action="append", metavar="NAME=VALUE", help="a known parameter (repeatable)")
    ident.add_argument("--filter-hz", dest="filter_hz", type=float, metavar="HZ",
                       help="zero-phase low-pass (4th-order Butterworth, forwards and backwards) of q' and F at "
                            "this cut-off before stacking (needs scipy)")
    ident.add_argument("--guard", type=float, default=0.0, metavar="S",
                       help="drop the rows within S seconds of a contact event (default 0)")
    ident.add_argument("--weights", metavar="W1,...",
                       help="one positive weight per joint: its equations count so much (default all 1)")
    ident.add_argument("--json", metavar="FILE", help="also write the identification as JSON (for --theta0 @FILE)")


def identify(args) -> int:
    """``apfc identify``: read, prepare, solve, print (and write)."""
    from apfc.files import atomic, check_writable
    from apfc.logs import columns_map, identify_log, read_log
    from apfc.model import load

    try:
        if args.json is not None:
            if not str(args.json).strip():
                raise ValueError("--json: empty path")
            if Path(args.json).resolve() == Path(args.log).resolve():
                raise ValueError(f"--json {args.json}: that is the log itself (it would be overwritten)")
            check_writable(args.json)
        if not (args.guard >= 0 and np.isfinite(args.guard)):
            raise ValueError(f"--guard: {float(args.guard):g} must be a finite number of seconds, 0 or more")
        columns = columns_map(args.columns)
        model = load(args.model)
        params = pairs("--set", args.set)
        model.params(params)
        weights = None
        if args.weights is not None:
            try:
                weights = [float(v) for v in args.weights.split(",")]
            except ValueError:
                raise ValueError(f"--weights: {args.weights!r} is not numbers separated by commas") from None
        log = read_log(args.log, model, columns)
        result, dropped = identify_log(model, log, params, args.filter_hz, args.guard, weights)
    except (ValueError, KeyError) as err:
        print(f"apfc identify: error: {flagged(err)}", file=sys.stderr)
        return 2
    _print(model, args, result, dropped)
    if args.json is not None:
        doc = {"model": model.name, "model_sha256": _sha(model), "log": str(args.log), "filter_hz": args.filter_hz,
               "guard": args.guard, "rows_dropped": dropped, **result.as_dict()}
        try:
            with atomic(args.json) as fh:
                json.dump(doc, fh, indent=1, allow_nan=False)
                fh.write("\n")
        except OSError as err:
            print(f"apfc identify: error: --json {args.json}: cannot write there: {err.strerror or err}",
                  file=sys.stderr)
            return 1
        print(f"wrote {args.json} (start the adaptive law from it: apfc simulate --theta0 @{args.json} ...)")
    return 0


def _sha(model) -> str:
    import hashlib
    from pathlib import Path

    return hashlib.sha256(Path(model.source).read_bytes()).hexdigest()


def _print(model, args, r, dropped: int) -> None:
    n_unknown = len(r.names)
    dropped_text = f" ({dropped} dropped: --guard, or on a guard)" if dropped else ""
    print(f"{model.name}: {r.rows} rows of {args.log}{dropped_text}; rank {r.rank} of {n_unknown}, "
          f"condition number {r.condition:.3g}")
    width = max(len(s) for s in r.names) + 2
    print(f"  {'group':<{width}}{'theta_hat':>16}{'std. error':>12}")
    for name, v, e in zip(r.names, r.theta, r.stderr, strict=True):
        text = f"{v:>16.8g}{e:>12.2g}" if np.isfinite(v) else f"{'not identified':>16}"
        print(f"  {name:<{width}}{text}")
    print("residual RMS per joint: " + ", ".join(f"{v:.3g}" for v in r.residual_rms))
    for note in r.unexcited:
        print(f"not identified: {note}")
