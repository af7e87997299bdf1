"""The control-step benchmark: nanoseconds per control step, the generated C timed in C
against CasADi's two ways of calling it (``apfc bench --control-step``; no extra needed)."""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

from apfc.simulate import with_default_gains


def step_benchmark(model: str = "single_link", controller: str = "adaptive", calls: int = 1_000_000,
                   repeats: int = 5) -> dict:
    """Nanoseconds per control step, median of ``repeats``, three ways in one process:
    the generated C compiled with -O2 and timed in C over ``calls`` steps; the CasADi
    Function through its buffer interface (preallocated arrays, no conversions); a plain
    call with numpy arguments. None for the C timing where no C compiler is found."""
    import re
    import subprocess
    import tempfile

    from apfc import jit
    from apfc.cvodes import Buffered
    from apfc.model import load
    from apfc.step import control_step, generate

    m = load(model)
    f = control_step(m, with_default_gains(m, controller))
    ctrl = f.controller  # type: ignore[attr-defined]  # the law control_step ran, its gains in effect
    inputs = [np.full(f.numel_in(i), 0.1) for i in range(f.n_in())]
    inputs[3][:] = 2.0  # F_d
    inputs[5][:] = 1e-3  # h
    out = {"model": m.name, "controller": ctrl.name, "c_ns": None}
    cc = jit.compiler()
    if cc:
        with tempfile.TemporaryDirectory() as tmp:
            paths = generate(m, ctrl, tmp)
            exe = Path(tmp) / "loop"
            subprocess.run([cc, "-O2", str(paths[3]), str(paths[0]), "-lm", "-o", str(exe)], check=True,
                           capture_output=True)
            runs = []
            for _ in range(repeats):
                text = subprocess.run([str(exe), str(calls)], capture_output=True, text=True, check=True).stdout
                found = re.search(r"([0-9.]+) ns CPU per step", text)
                if found is None:
                    raise RuntimeError(f"the C loop printed no time per step: {text[:200]!r}")
                runs.append(float(found.group(1)))
            out["c_ns"] = statistics.median(runs)
    B = Buffered(f)
    for a, v in zip(B.args, inputs, strict=True):
        a[:] = v.reshape(a.shape)
    n_buf, n_plain = max(1000, calls // 10), max(100, calls // 100)
    buf, plain = [], []
    for _ in range(repeats):  # interleaved
        t0 = time.perf_counter()
        for _ in range(n_buf):
            B()
        buf.append((time.perf_counter() - t0) / n_buf * 1e9)
        t0 = time.perf_counter()
        for _ in range(n_plain):
            f(*inputs)
        plain.append((time.perf_counter() - t0) / n_plain * 1e9)
    out["buffer_ns"], out["plain_ns"] = statistics.median(buf), statistics.median(plain)
    return out


def print_step_benchmark(results: dict) -> None:
    """The table ``apfc bench --control-step`` prints."""
    c = results["c_ns"]
    print(f"control step of {results['controller']} on {results['model']} (median ns per step):")
    rows = [("compiled C (timed in C)", c), ("CasADi, buffer interface", results["buffer_ns"]),
            ("CasADi, plain call", results["plain_ns"])]
    for label, v in rows:
        if v is None:
            print(f"  {label:<28}  no C compiler found")
            continue
        ratio = f"  {v / c:8.1f}x the C step" if c else ""
        print(f"  {label:<28}{v:10.1f} ns{ratio}")
