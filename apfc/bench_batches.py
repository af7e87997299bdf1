"""A sampled run's batches compiled to C or run on CasADi's virtual machine, side by side.

``apfc bench --batches [MODEL ...]`` runs the adaptive law sampled at ``--rate`` Hz
(default 2000) for ``--duration`` s on each model (default: every built-in; a path of a
generated module adds a mechanism of one's own), every sample vouched for by a batch
where it can be (``apfc.sampling``), three ways:

- ``uncompiled``: ``jit=False``, the virtual machine;
- ``compiled``: every batch body compiled (``Simulator(jit=True)`` compiles the functions
  CVODES calls too, so the sampler is asked directly), its objects loaded from the disk
  cache of an earlier run;
- ``default``: what a run does by default (``jit=None``: ``apfc.sampling`` decides).

Each timed run is a new Simulator, built and run (as a new ``apfc simulate`` would: the
batch bodies are built, compiled or loaded inside it), ``runs`` interleaved repetitions;
medians, and the speed-up of each against the uncompiled median. Before them one run,
compiled into a private cache that starts empty, gives ``first``: the run with a first
compilation, paid once per machine and source (a new rate, gain or parameter is a new
source). Also per model: the operations of the largest body (as CasADi counts them),
the substeps the run reached, and whether a compilation failed (the wrapper stops one at
30 s). ``apfc.sampling.compile_pays`` is chosen from these numbers (docs/benchmarks.md,
"Compiled batches").
"""

from __future__ import annotations

import atexit
import os
import shutil
import statistics
import tempfile
import time
from typing import TYPE_CHECKING, cast

if TYPE_CHECKING:
    from apfc.model import Model
    from apfc.sampling import SampledLoop
    from apfc.simulate import Simulator

__all__ = ["batches_benchmark", "header", "row"]

WAYS = ("uncompiled", "compiled", "default")


def _run(model: Model, rate: float, duration: float, way: str) -> tuple[float, Simulator]:
    """(wall seconds, Simulator) of one run built and run ``way``; a run that stops is a
    ValueError naming the model (its time would say nothing)."""
    from apfc.controllers import Sampled, make
    from apfc.simulate import SimulationError, Simulator

    t0 = time.perf_counter()
    sim = Simulator(model, Sampled(make("adaptive"), rate), jit=False if way == "uncompiled" else None)
    if way == "compiled" and sim.sampler is not None:  # (a sampled law: it has one)
        sim.sampler._always = True  # every body compiled, and nothing else
    try:
        sim.run(duration, progress=False)
    except SimulationError as err:
        raise ValueError(f"{sim.model.name} at {rate:g} Hz: {str(err).split(';')[0]}") from None
    return time.perf_counter() - t0, sim


def batches_benchmark(models=None, rate: float = 2000.0, duration: float = 30.0, runs: int = 3,
                      report=None) -> dict:
    """{model name: {'ops', 'substeps', 'first', 'compiled_ok', 'median_s': {way: s},
    'ratio': {way: x}}} for each of ``models`` (names or paths; default every built-in),
    as the module docstring says; a model whose run stops is {'stopped': message}.
    ``report(name, entry)`` is called as each model is done. Sets a private compiler cache
    (XDG_CACHE_HOME) for this process, so that ``first`` is a compilation from nothing; it
    must run before anything else in the process compiles."""
    from apfc import jit
    from apfc.model import builtin_models, load

    if jit.compiler() is None:
        raise ValueError("apfc bench --batches needs a C compiler (cc, gcc or clang on PATH, or $CC)")
    if "dir" in jit._state:
        raise ValueError("batches_benchmark: this process has compiled already; run it in a process of its own")
    cache = tempfile.mkdtemp(prefix="apfc-bench-batches-")
    atexit.register(shutil.rmtree, cache, True)
    os.environ["XDG_CACHE_HOME"] = cache
    jit._state["warned"] = True  # a failed compilation is a column here, not a line
    out: dict[str, dict] = {}
    for model in models or builtin_models():
        m = load(model)
        try:
            _run(m, rate, duration, "uncompiled")  # a run that stops, stops here, before any compilation
            first, sim = _run(m, rate, duration, "compiled")  # the bodies compiled from nothing
            sampler = cast("SampledLoop", sim.sampler)  # (a sampled law's)
            ok = sampler._options is not None  # None: a compilation failed (or ran past the wrapper's timeout)
            ops = max(f.n_instructions() for f in sampler._bodies.values())
            times: dict[str, list[float]] = {w: [] for w in WAYS}
            for _ in range(runs):
                for w in WAYS:
                    times[w].append(_run(m, rate, duration, w)[0])
        except ValueError as err:
            out[m.name] = {"stopped": str(err)}
        else:
            med = {w: statistics.median(v) for w, v in times.items()}
            out[m.name] = {"ops": ops, "substeps": sampler.substeps, "first": first, "compiled_ok": ok,
                           "median_s": med, "ratio": {w: med["uncompiled"] / med[w] for w in WAYS}}
        if report:
            report(m.name, out[m.name])
    return out


def header(rate: float, duration: float, runs: int) -> str:
    return (f"adaptive law sampled at {rate:g} Hz for {duration:g} s, median of {runs} interleaved runs (each "
            f"built and run anew), speed-up against uncompiled:\n"
            f"  {'model':<24}{'ops':>7}{'subst':>6}{'first':>9}{'uncompiled':>12}{'compiled':>16}{'default':>16}")


def row(name: str, r: dict) -> str:
    """One model's line of the table ``apfc bench --batches`` prints."""
    if "stopped" in r:
        return f"  {name:<24}not timed: {r['stopped']}"
    med, ratio = r["median_s"], r["ratio"]
    failed = "" if r["compiled_ok"] else "  (a compilation failed or timed out)"
    return (f"  {name:<24}{r['ops']:>7}{r['substeps']:>6}{r['first']:>8.2f}s{med['uncompiled']:>11.3f}s"
            f"{med['compiled']:>9.3f}s {ratio['compiled']:>4.2f}x"
            f"{med['default']:>9.3f}s {ratio['default']:>4.2f}x{failed}")
