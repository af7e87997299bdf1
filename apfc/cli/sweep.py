"""``apfc sweep``: a study (``apfc.study``) from the command line."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from apfc.cli.options import scenario
from apfc.stops import Interrupted

__all__ = ["sweep"]


def sweep(args) -> int:
    from apfc import study
    from apfc.files import check_writable

    try:
        if not args.out.strip():
            raise ValueError("--out: empty path")
        out = Path(args.out)
        check_writable(out, *([out.with_suffix(".png")] if args.plot else []))
        axes = [study.parse_grid(g) for g in args.grid] + [study.parse_random(r) for r in args.random]
        if args.random and not args.samples >= 1:
            raise ValueError(f"--samples must be >= 1, got {args.samples}")
        if args.max_events < 1 or not (args.max_seconds > 0 and math.isfinite(args.max_seconds)):
            raise ValueError("--max-events must be >= 1 and --max-seconds positive and finite")
        sc = scenario(args, seed_flag="--noise-seed")
        workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
        rows = study.run(sc, axes, out, samples=args.samples, seed=args.seed, workers=workers,
                         scheduler=args.scheduler, progress=True if args.progress else None,
                         max_events=args.max_events, max_seconds=args.max_seconds, identify=args.identify)
    except study.StudyInterrupted as stop:  # the door says it, with where the rows are
        import signal

        raise Interrupted("SIGTERM" if stop.signum == signal.SIGTERM else "SIGINT", str(stop)) from None
    except ValueError as err:
        print(f"apfc sweep: error: {err}", file=sys.stderr)
        return 2
    except study.StudyFailed as err:
        print(f"apfc sweep: error: {err}", file=sys.stderr)
        return 1
    failed = sum(r["status"] != "ok" for r in rows)
    print(f"{len(rows)} runs ({failed} failed); wrote {out}")
    if args.plot:
        from apfc.model import load
        from apfc.plot import save, study_figure

        units = load(sc.get("model") or "single_link").parameter_units  # the axes' units, where the file declares them
        fig = study_figure([study.typed(r) for r in rows], axes, sc.get("controller"), units)
        print(f"wrote {save(fig, out.with_suffix('.png'))}")
    return 0
