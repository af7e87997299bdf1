"""One sample of a controller, for a fixed-rate loop: a CasADi Function and its C code.

A control step maps what a controller reads at a sample to the torque it holds until the
next one and its own next state::

    (q, qdot, F, F_d, xc, h, s)  ->  (tau, xc_next),   xc_next = xc + h xc'

xc are the law's states (int F~ per force component, then theta_hat for the adaptive
law), h the sample time, s the contact switches (read by the non-adaptive law, which
uses theta* of the current mode, and, when the model declares them known, by the
adaptive law; otherwise ignored). tau is the continuous law evaluated at the sample;
the states advance by one forward-Euler step of their continuous law (the discrete
update the C code uses; an adaptive law with projection then clips its estimates to
their bounds). The model's parameters and the law's gains are constants of
the step, fixed when it is built.

``generate`` writes the step as self-contained C (CasADi's code generator: no dynamic
allocation, the caller owns every array) with a header that records where it came
from and the work sizes.
"""

from __future__ import annotations

import errno
import hashlib
import importlib.metadata
import os
import tempfile
from pathlib import Path

import casadi as ca

from apfc.controllers import Adaptive, Controller, make
from apfc.controllers.base import Signals, call_law
from apfc.files import atomic, check_writable, reap
from apfc.model import Model, load

__all__ = ["control_step", "generate", "INPUTS", "OUTPUTS"]

INPUTS = ("q", "qdot", "F", "F_d", "xc", "h", "s")
OUTPUTS = ("tau", "xc_next")


def _controller(model: Model, controller) -> Controller:
    ctrl = make(controller) if isinstance(controller, str) else controller
    if isinstance(ctrl, Adaptive):
        ctrl = ctrl.for_model(model)  # the model's group names: what the header records
    missing = ctrl.missing_gains(model) if isinstance(ctrl, Adaptive) else []
    if missing:
        raise ValueError(f"the adaptive law has no adaptation gain for {', '.join(missing)} on {model.name}: "
                         "give them (gamma), or pass apfc.simulate.with_default_gains(model, law, params), "
                         "which fills them by the default rule as a Simulator does")
    return ctrl


def control_step(model: str | Model, controller: str | Controller = "adaptive",
                 params: dict | None = None, name: str | None = None) -> ca.Function:
    """The control step of ``controller`` on ``model`` with parameters ``params`` (the
    model's defaults by default) as a CasADi Function named ``name`` (default
    ``<model>_<controller>_step``). An adaptive law must give every group a gain (its
    own or the model's table): ``apfc.simulate.with_default_gains`` fills the missing
    ones by the default rule, as ``apfc codegen`` does."""
    model = load(model)
    ctrl = _controller(model, controller)
    n = model.n
    q, qdot, F, F_d = (ca.SX.sym(nm, n) for nm in ("q", "qdot", "F", "F_d"))
    xc = ca.SX.sym("xc", len(ctrl.state_names(model)))
    h = ca.SX.sym("h")
    s = ca.SX.sym("s", len(model.switches))
    p = ca.DM(model.params(params))
    sig = Signals(t=ca.SX(0), q=q, qdot=qdot, F=F, F_d=F_d, xc=xc, p=p, s=s)
    tau, xc_dot = call_law(ctrl, model, sig)
    name = name or f"{model.name}_{ctrl.name}_step"
    if not (isinstance(name, str) and name.isascii() and name.isidentifier()):
        raise ValueError(f"the control step's name must be a C identifier (letters, digits, _), got {name!r}")
    f = ca.Function(name, [q, qdot, F, F_d, xc, h, s], [tau, ctrl.advance(model, xc, xc_dot, h)],
                    list(INPUTS), list(OUTPUTS))
    if f.has_free():
        raise ValueError(f"controller {ctrl.name!r} reads a signal the control step has not: {f.get_free()}")
    f.controller = ctrl  # type: ignore[attr-defined]  # the law it runs, for generate's header: gains in effect
    return f


def _sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _version() -> str:
    try:
        return importlib.metadata.version("apfc")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _comment(text) -> str:
    """``text`` as it may stand inside a C block comment: printable ASCII only (anything
    else escaped as Python escapes it), no comment delimiter. A path or a user's
    spelling can then never end the comment and put code into the header."""
    out = "".join(c if " " <= c <= "~" else c.encode("unicode_escape").decode("ascii") for c in str(text))
    return out.replace("*/", "*\\/").replace("/*", "/\\*")


def _units(model) -> str:
    kinds = model.joint if isinstance(model.joint, tuple) else (model.joint,)
    return ", ".join("rad" if k == "revolute" else "m" for k in kinds)


def generate(model: str | Model, controller: str | Controller, out: str | Path,
             params: dict | None = None) -> list[Path]:
    """Write ``out/<name>.c`` and ``out/<name>.h`` (CasADi's code) and ``out/<name>_apfc.h``
    (provenance, sizes, a call with static work arrays) and ``out/<name>_main.c`` (an
    example fixed-rate loop that also times the step); return the paths."""
    model = load(model)
    f = control_step(model, controller, params)
    ctrl, name = f.controller, f.name()  # type: ignore[attr-defined]  # (control_step's)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:  # under /proc, a file's path: input, not a failure while writing
        raise ValueError(f"--out {out}: cannot write there: {err.strerror or err}") from None
    check_writable(*(out / f"{name}{end}" for end in (".c", ".h", "_apfc.h", "_main.c")))  # before CasADi writes
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": True, "casadi_int": "long long int"})
    cg.add(f)
    reap(tempfile.gettempdir(), "apfc-codegen-")  # what a killed process left
    with tempfile.TemporaryDirectory(prefix=f"apfc-codegen-{os.getpid()}-") as tmp:  # CasADi writes in place: not out/
        cg.generate(tmp + "/")
        for end in (".c", ".h"):
            text = (Path(tmp) / f"{name}{end}").read_text()
            if not text.endswith("#endif\n"):  # both end so; CasADi does not say when a write failed
                raise OSError(errno.EIO, f"CasADi's {name}{end} was cut short (a full disk?)")
            with atomic(out / f"{name}{end}") as fh:  # whole or absent, as every output
                fh.write(text)
    sizes = {"ARG": f.sz_arg(), "RES": f.sz_res(), "IW": f.sz_iw(), "W": f.sz_w()}
    dims = {nm: f.numel_in(i) for i, nm in enumerate(INPUTS)} | {nm: f.numel_out(i) for i, nm in enumerate(OUTPUTS)}
    p = model.params(params)
    up = name.upper()
    notes = [  # the header's comment, a line each; every line escaped for it below
        f"{name}_apfc.h: written by apfc {_version()} (apfc codegen); do not edit, regenerate.",
        f"Model: {model.name} ({model.source}), SHA-256 {_sha256(model.source)}.",
        f"Controller: {ctrl.describe()}.",
        *(["Gamma in effect: " + ", ".join(f"{k}: {v:.17g}" for k, v in ctrl.gains(model).items()) + "."]
          if isinstance(ctrl, Adaptive) else []),
        "Parameters (constants of the step): "
        + ", ".join(f"{k} = {v:.17g}" for k, v in zip(model.parameters, p, strict=True)) + ".",
        "",
        "One sample: (q, qdot, F, F_d, xc, h, s) -> (tau, xc_next), xc_next = xc + h xc' (forward Euler)"
        + ("; then the bounded estimates are clipped to their bounds." if getattr(ctrl, "bounds", None) else "."),
        f"q, qdot: joint coordinates {', '.join(model.coordinates)} ({_units(model)}) and their rates"
        + (f"; operating range {list(model.q_ranges)}" if model.q_ranges else "") + ".",
        f"F, F_d: measured and desired force, one component per passive coordinate ({', '.join(model.endpoint)}).",
        f"xc: {', '.join(ctrl.state_names(model))}; start from "
        + ("the law's initial state: " + ", ".join(f"{v:.17g}" for v in ctrl.initial_state(model))
           + " (theta_hat(0) clipped into its bounds; the sigma leak pulls towards it)"
           if getattr(ctrl, "bounds", None) else "zeros (theta_hat(0) = 0) unless you know better") + ".",
        "h: the sample time in seconds (the input; not a model parameter of the same name).",
        f"s: the contact switches {', '.join(model.switches) or '(none)'} (1 where the guard holds); "
        + ("read by this law." if ctrl.name == "nonadaptive" or (ctrl.name == "adaptive" and model.known_switches)
           else "not read by this law (pass zeros)."),
        "The step does not check its inputs: a NaN in, or q outside the range, gives a meaningless tau;",
        "check the inputs, and that tau is finite, in the loop. Return value: 0 (CasADi's convention).",
        "No dynamic allocation: the work arrays below are static, sized by the macros.",
    ]
    lines = [
        "/* " + _comment(notes[0]),
        *(f" * {_comment(n)}".rstrip() for n in notes[1:]),
        " */",
        f"#ifndef {up}_APFC_H",
        f"#define {up}_APFC_H",
        f'#include "{name}.h"',
        "",
        *[f"#define {up}_N_{k.upper()} {v}" for k, v in dims.items()],
        *[f"#define {up}_SZ_{k} {max(v, 1)}" for k, v in sizes.items()],
        "",
        "/* One control step; returns 0 on success. Not reentrant (one set of static work arrays). */",
        f"static inline int {name}_apfc(const double* q, const double* qdot, const double* F, const double* F_d,",
        "                                const double* xc, double h, const double* s, double* tau, double* xc_next) {",
        f"    static const casadi_real* arg[{up}_SZ_ARG];",
        f"    static casadi_real* res[{up}_SZ_RES];",
        f"    static casadi_int iw[{up}_SZ_IW];",
        f"    static casadi_real w[{up}_SZ_W];",
        "    arg[0] = q; arg[1] = qdot; arg[2] = F; arg[3] = F_d; arg[4] = xc; arg[5] = &h; arg[6] = s;",
        "    res[0] = tau; res[1] = xc_next;",
        f"    return {name}(arg, res, iw, w, 0);",
        "}",
        "",
        "#endif",
        "",
    ]
    header = out / f"{name}_apfc.h"
    with atomic(header) as fh:
        fh.write("\n".join(lines))
    main = out / f"{name}_main.c"
    with atomic(main) as fh:
        fh.write(_MAIN.replace("NAME", name).replace("UP", up))
    return [out / f"{name}.c", out / f"{name}.h", header, main]


_MAIN = r"""/* NAME_main.c: an example fixed-rate loop around the control step (apfc codegen).
 * A real loop reads q, qdot, F (and the switches) from the robot at each sample and
 * writes tau to it. Here q and qdot stay put and the measured force oscillates about F_d
 * (F = F_d + 0.1 cos(2 pi t) N at mid-sample, t = (k + 1/2) h, so that the step's forward
 * Euler sum of F~ has no mean; one period tabulated before the clock starts): int F~,
 * the estimates and tau stay bounded, as around a steady contact (fixed inputs would
 * integrate F~ for ever and wind tau up). The loop times the step in CPU time (a busy
 * machine's wall clock counts the other processes too) and prints the largest |tau|.
 * Build: cc -O2 NAME_main.c NAME.c -lm -o NAME_loop;  run: ./NAME_loop [steps] [rate_hz]
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "NAME_apfc.h"

static double seconds(clockid_t clock) {
    struct timespec t;
    clock_gettime(clock, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char** argv) {
    long steps = argc > 1 ? atol(argv[1]) : 1000000;
    double rate = argc > 2 ? atof(argv[2]) : 1000.0, h = 1.0 / rate, tau_max = 0.0;
    if (steps < 1 || !(rate > 0)) { fprintf(stderr, "usage: %s [steps >= 1] [rate_hz > 0]\n", argv[0]); return 2; }
    static double q[UP_N_Q], qdot[UP_N_QDOT], F[UP_N_F], F_d[UP_N_F_D], s[UP_N_S + 1];
    static double xc[UP_N_XC + 1], xc_next[UP_N_XC + 1], tau[UP_N_TAU];
    for (int i = 0; i < UP_N_Q; i++) { q[i] = 0.1 * (i + 1); qdot[i] = 0.0; }
    for (int i = 0; i < UP_N_F_D; i++) F_d[i] = 2.0;
    long period = rate < 2.0 ? 2 : (rate > 1e6 ? 1000000 : (long) (rate + 0.5));  /* samples in about 1 s */
    double* wave = malloc(period * sizeof(double));
    if (!wave) { fprintf(stderr, "out of memory\n"); return 1; }
    for (long j = 0; j < period; j++) wave[j] = 0.1 * cos(6.283185307179586 * (j + 0.5) / period);
    double cpu0 = seconds(CLOCK_PROCESS_CPUTIME_ID), wall0 = seconds(CLOCK_MONOTONIC);
    for (long k = 0; k < steps; k++) {
        /* a hardware loop: read q, qdot, F here; wait for the next sample */
        for (int i = 0; i < UP_N_F; i++) F[i] = F_d[i] + wave[k % period];
        if (NAME_apfc(q, qdot, F, F_d, xc, h, s, tau, xc_next)) { fprintf(stderr, "step failed\n"); return 1; }
        for (int i = 0; i < UP_N_XC; i++) xc[i] = xc_next[i];
        for (int i = 0; i < UP_N_TAU; i++) if (fabs(tau[i]) > tau_max) tau_max = fabs(tau[i]);
        /* ... and write tau here */
    }
    double cpu = (seconds(CLOCK_PROCESS_CPUTIME_ID) - cpu0) * 1e9 / steps;
    double wall = (seconds(CLOCK_MONOTONIC) - wall0) * 1e9 / steps;
    printf("%ld steps, %.1f ns CPU per step (%.1f ns wall, loop included); max |tau| = %.6g, tau[0] = %.17g\n",
           steps, cpu, wall, tau_max, tau[0]);
    free(wave);
    return 0;
}
"""
