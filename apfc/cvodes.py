"""CVODES integration of one contact mode, with the guards checked at every internal step.

The switches are held (they are parameters) and CVODES integrates the closed loop X with
one more state w:

    X' = f(t, X, P),  w' = 0   while every guard is on the side of its switch and the law
                               is regular,
    X' = 0,           w' = 1   ("frozen") where a guard is on the other side, or the law
                               is singular.

The freezing test is part of the right-hand side, so it is evaluated at every step CVODES
takes, and w stays exactly zero until a step ends on the other side of a guard: the guards
are checked at every internal step, as SUNDIALS' own root finding checks them, and the
mode's dynamics are never integrated past its guards (where they may be singular). The
jump of the dynamics to zero is a discontinuity that CVODES' error control on X resolves:
a step across the guard is accepted only once freezing changes X by less than the
tolerances, so the solver closes in on the crossing by itself and the frozen state is its
own state just past it. w and X are advanced by the same BDF formula, so the elapsed
unfrozen time ``t_end - w`` and the frozen state are a consistent pair (to first order in
the last step): the crossing is one Newton step back from there (see ``simulate.py``). An
extra state costs less than a quadrature (measured: +10 % per step against +50 %).

w itself is kept out of CVODES' error test and Newton convergence test: it is integrated
scaled by ``W_SCALE`` x atol, so its weight in both is a thousandth of an output interval.
Where w was error-controlled, a state that comes to rest on a guard (a mass settling at
the threshold of a second spring) froze and thawed by round-off from step to step, and
every step that froze failed the error test on w's kink: CVODES took 100000 steps per
output interval and never passed the guard. Freezing a state at rest changes X by nothing,
so X's own error test accepts it and the call goes on.

A guard may depend on t itself: the saturation's, the law's torque against its bound, reads
F_d(t) (a contact's guard reads q only). Frozen, X stays where it crossed while t moves on,
and such a guard read at (t, X) could swing back and thaw the state within the call: the
crossing was lost, and the frozen rows kept with the law's torque past its bound and the
switch off (issue 32). So a freezing test that depends on t reads it at ``t - w``, the time
the freeze began: that is t itself until a step ends past a guard (w is exactly zero), and
while frozen it stays where the freeze was counted, as X does, so the test holds what it
read and the event is located at the point it read (``t_end - w``, X). A test without t in
it (every run of constant F_d, the paper's) is built as before, bit for bit.

A freeze that holds (``hold``: frozen wherever w > 0, once counted) is the hybrid
integrator's remedy for a slide along a guard (``apfc.slides``), never its integrator for
the rows of a normal run: w's column in the Jacobian changes CVODES' linear algebra, hence
every run's round-off. A step that crosses a guard counts w at its Newton iterates, past
the guard, and may accept a state a rounding error short of it; a state moving into the
guard then thaws and freezes within every later step's Newton iteration, and CVODES accepts
only steps over which the mode's motion is below its Newton tolerance: 1.4e6 steps per
simulated second (the adaptive run at K_i = 500 from 18.45 s). Held, the state stays where
the freeze was counted, as it does while sliding (``apfc.slides``), in a few steps.

Times are mapped: the integrator's variable s runs over [0, n] and interval k (s in
[k-1, k]) covers real time t = a_k + b_k s, with (a_k, b_k) passed as CasADi's piecewise
constant input ``u``. One integrator per grid length n serves every duration; n is a power
of two, and a call takes the largest one that fits (``fit``), so a grid is never padded:
CasADi does not restart CVODES where ``u`` changes, and a padding at speed zero would be a
discontinuity CVODES may fail on. A change of speed inside a call is such a discontinuity
too (a last, shorter interval at the end of a regular grid ended such calls with
CV_ERR_FAILURE), so the intervals of a call after its first are regular, and the
simulator gives a shorter last interval a call of its own. Calls go through ``Function.buffer()``: numpy arrays in
and out, no conversions. A failed call keeps the output times it completed
(``CallFailed``): the caller goes on from the last of them instead of integrating them
again.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from apfc import jit as _jit

if TYPE_CHECKING:
    from apfc.stops import Stops

__all__ = ["Buffered", "CallFailed", "ModeIntegrator", "SINGULAR", "MAX_POINTS", "frozen_expression"]

SINGULAR = 1e-9     # |value|/scale at or below which a law is singular
MAX_POINTS = 4096   # output times per CVODES call (longer runs take several calls)
W_SCALE = 1e-3      # w is integrated as w * W_SCALE * atol: out of CVODES' error control
AUTO_JIT_SIZE = 80_000  # operations (ModeIntegrator.size) past which a second run is not compiled unasked
# CVODES counters (reset by every call's CVodeReInit) summed into the totals.
_COUNTERS = {"nsteps": "steps", "nfevals": "rhs_evals", "netfails": "error_test_failures",
             "nniters": "nonlinear_iterations", "nncfails": "convergence_failures"}


class Buffered:
    """A CasADi Function evaluated through preallocated numpy arrays (no conversions).

    ``args[i]`` and ``res[i]`` are Fortran-ordered arrays of the input and output shapes;
    fill the inputs, call, read the outputs (overwritten by the next call).
    """

    def __init__(self, f: ca.Function):
        self.function = f
        self.buffer, self._eval = f.buffer()
        self.args = [np.zeros(f.size_in(i), order="F") for i in range(f.n_in())]
        self.res = [np.zeros(f.size_out(i), order="F") for i in range(f.n_out())]
        # CasADi's stubs list the buffer's size too, which its binding takes from the memoryview
        for i, a in enumerate(self.args):
            self.buffer.set_arg(i, a.reshape(-1, order="F").data)  # type: ignore[call-arg]
        for i, r in enumerate(self.res):
            self.buffer.set_res(i, r.reshape(-1, order="F").data)  # type: ignore[call-arg]

    def __call__(self) -> None:
        self._eval()


def regular(step: float, h: float, t: float) -> bool:
    """Whether an output interval ``step`` ending at time ``t`` is the regular ``h``, to
    1e-9 h and the round-off of times near t."""
    return abs(step - h) <= 1e-9 * h + 4e-16 * abs(t)


class CallFailed(RuntimeError):
    """A CVODES call failed after completing ``len(Xs)`` of its output times: ``Xs`` and
    ``w`` hold those (shapes (k, nx) and (k,), possibly k = 0)."""

    def __init__(self, message: str, Xs: np.ndarray, w: np.ndarray):
        super().__init__(message)
        self.Xs, self.w = Xs, w


def _wrong_side(guard, switch):
    """1 where the guard disagrees with its switch (switch 1 <=> guard > 0)."""
    return ca.if_else(switch > 0.5, guard <= 0, guard > 0)


def frozen_expression(loop) -> ca.SX:
    """1 where a guard of ``loop`` is on the other side of its switch or a law is singular
    (a NaN ratio counts as singular), else 0: an SX expression of (t, X, P)."""
    out = loop.expressions()
    wrong = [_wrong_side(out["guard"][j], loop.S[j]) for j in range(loop.S.numel())]
    regular = [out["singularity"][i] > SINGULAR for i in range(out["singularity"].numel())]
    singular = 1 - ca.mmin(ca.vertcat(*regular))
    return ca.mmax(ca.vertcat(*wrong, singular))


class ModeIntegrator:
    """CVODES over one contact mode of a closed loop, frozen at the first step past a guard.

    Parameters
    ----------
    loop : ClosedLoop
    rtol, atol : float
        CVODES tolerances.
    max_step : float or None
        Longest internal step, in output intervals (None: unbounded). CVODES integrates
        in the mapped variable s, one unit per output interval: a bound of h seconds with
        output interval dt is max_step = h / dt (stricter on the shorter first interval
        after an event).
    max_num_steps : int
        CVODES step limit per output interval.
    jit : bool
        Compile the functions CVODES calls to C (``apfc.jit``; falls back with a note).
    watch : bool
        Freeze also where a state's magnitude passes its limit, given after P (nx more
        parameters; inf: not watched). The freezing test then depends on every state, so the
        Jacobian's sparsity, the Newton matrix and its round-off are not the plain
        integrator's: the simulator uses such an integrator only to tell a blow-up from a
        hard interval after a failure, never for the rows of a run.
    hold : bool
        A freeze holds once counted (frozen wherever w > 0): see above. Likewise not the
        plain integrator's round-off: used only where a slide was detected.

    ``advance`` returns the states and the frozen time w at the requested times;
    ``totals`` accumulates CVODES' counters and the wall time spent inside CVODES.
    """

    def __init__(self, loop, rtol: float, atol: float, max_step: float | None = None,
                 max_num_steps: int = 100000, jit: bool = False, watch: bool = False,
                 hold: bool = False):
        self.loop = lp = loop
        self.rtol, self.atol, self.max_step, self.max_num_steps = rtol, atol, max_step, int(max_num_steps)
        frozen = frozen_expression(lp)
        P = lp.P
        if watch:  # also frozen where a state is past its limit, nx more parameters after P
            limit = ca.SX.sym("limit", lp.nx)
            frozen, P = ca.fmax(frozen, ca.mmax(ca.fabs(lp.X) > limit)), ca.vertcat(P, limit)
        s, u, w = ca.SX.sym("s"), ca.SX.sym("u", 2), ca.SX.sym("w")
        t = u[0] + u[1] * s
        self._w_scale = W_SCALE * atol
        if ca.depends_on(frozen, lp.t):  # a guard of t (F_d(t) in the saturation's): read at the freeze's time
            frozen = ca.substitute(frozen, lp.t, lp.t - w / self._w_scale)
        if hold:  # a freeze once counted holds
            frozen = ca.fmax(frozen, w > 0)
        ode = ca.vertcat(ca.if_else(frozen, ca.DM.zeros(lp.nx), lp.rhs), frozen * self._w_scale)
        self._dae = {"x": ca.vertcat(lp.X, w), "p": P, "u": u, "t": s,
                     "ode": u[1] * ca.substitute(ode, lp.t, t)}
        self._opts = {"abstol": atol, "reltol": rtol, "max_num_steps": int(max_num_steps),
                      "disable_internal_warnings": True, "show_eval_warnings": False}
        if max_step is not None:
            self._opts["max_step_size"] = float(max_step)
        self._jit = None
        if jit:
            self._jit = _jit.options("apfc_mode")
            if self._jit is None:
                _jit.warn("no C compiler found: set CC or install cc, gcc or clang")
        # by output times, or (output times, step budget) where a budget is not the default's
        self._cache: dict[int | tuple[int, int], Buffered] = {}
        self._jac_calls: dict[int | tuple[int, int], int] = {}
        self.stops: Stops | None = None  # while a run lasts
        self.reset_totals()

    def size(self, *others: ca.Function) -> int:
        """The operations of the largest function to compile: the right-hand side's Jacobian
        (the largest CVODES calls) or one of ``others``. A compilation's cost grows with it,
        faster than in proportion (gcc -O2 here: 58742 operations 8 s, 114543 44 s)."""
        d = self._dae
        jac = ca.Function("size", [d["x"], d["p"], d["u"], d["t"]], [ca.jacobian(d["ode"], d["x"])])
        return max(f.n_instructions() for f in (jac, *others))

    def compile(self, *others: ca.Function) -> bool:
        """Build the integrators compiled from now on (``apfc.jit``), where a C compiler
        exists and they and ``others`` have at most AUTO_JIT_SIZE operations (``size``: past
        it a compilation outlasts the 30 s a compiler call has); those built so far are
        dropped. Compiled or not, they compute the same bits. Returns whether they will be
        compiled."""
        if not self._jit and self.size(*others) > AUTO_JIT_SIZE:
            return False
        if not self._jit:
            self._jit = _jit.options("apfc_mode")
            if not self._jit:
                return False
            self._cache.clear()
            self._jac_calls.clear()
        return True

    def jit_options(self, name: str) -> dict | None:
        """CasADi options compiling a Function named ``name`` the way these integrators
        are compiled, or None when they are not."""
        return _jit.options(name) if self._jit else None

    def reset_totals(self) -> None:
        """Zero the accumulated CVODES statistics."""
        self.totals = {"calls": 0, **dict.fromkeys(_COUNTERS.values(), 0), "jacobian_evals": 0, "time": 0.0}

    def _integrator(self, n: int, steps: int | None = None) -> Buffered:
        """The integrator of ``n`` output times (``steps``: its step budget, if not the
        default's)."""
        key = n if steps is None else (n, steps)
        if key not in self._cache:
            grid = [float(i) for i in range(1, n + 1)]
            opts = self._opts if steps is None else {**self._opts, "max_num_steps": int(steps)}
            if self._jit:
                try:
                    with _jit.building():
                        f = ca.integrator(f"mode_{n}", "cvodes", self._dae, 0.0, grid, {**opts, **self._jit})
                except RuntimeError as err:
                    _jit.warn(f"compilation failed: {str(err).strip().splitlines()[-1][:100]}")
                    self._jit = None
            if not self._jit:
                f = ca.integrator(f"mode_{n}", "cvodes", self._dae, 0.0, grid, opts)
            self._cache[key] = Buffered(f)
            self._jac_calls[key] = 0
        return self._cache[key]

    @staticmethod
    def fit(m: int) -> int:
        """How many of m requested output times one call takes: a power of two <= m."""
        return 1 << (min(m, MAX_POINTS).bit_length() - 1)

    def advance(self, X, P, t: float, times: np.ndarray, steps: int | None = None):
        """Integrate from (t, X) with parameters P to ``times`` (increasing, > t, regular
        after the first; ``len(times)`` a value of ``fit``). Returns copies (Xs, w) of
        shapes (m, nx) and (m,): w > 0 where the mode froze that long before. Raises
        ``CallFailed`` (with the output times completed before the failure) when CVODES
        fails."""
        m = n = len(times)
        if n != self.fit(n):
            raise ValueError(f"advance takes a power of two of output times, not {n}")
        B = self._integrator(n, steps)
        x0, _, p, u = B.args[:4]
        x0[:-1, 0], x0[-1, 0], p[:, 0] = X, 0.0, P
        a, b = u[0], u[1]
        b[0], a[0] = times[0] - t, t
        if m > 1:
            # identical (a, b) on the regular intervals, else CasADi stops at each one
            h = times[1] - times[0]
            if m > 2 and not regular(times[-1] - times[-2], h, times[-1]):
                raise ValueError("advance takes regular output times after the first")
            b[1:], a[1:] = h, times[0] - h
        out = B.res[0]
        out[:] = np.nan  # CasADi writes each output time as CVODES reaches it
        start = time.perf_counter()
        stops = self.stops
        try:
            if stops is not None:
                stops.armed = True  # a signal may abort this call, and only this
            B()
        except RuntimeError as err:
            done = int(np.argmin(np.isfinite(out).all(axis=0))) if not np.isfinite(out).all() else m
            raise CallFailed(str(err), out[:-1, :done].T.copy(), out[-1, :done] / self._w_scale) from None
        finally:
            if stops is not None:
                stops.armed = False
            self._count(n if steps is None else (n, steps), B, time.perf_counter() - start)
        return out[:-1].T.copy(), out[-1] / self._w_scale

    def _count(self, n, B, seconds):
        tot = self.totals
        tot["calls"] += 1
        tot["time"] += seconds
        try:
            st = B.buffer.stats()
        except RuntimeError:  # no statistics after some failures
            return
        for key, name in _COUNTERS.items():
            tot[name] += int(st.get(key, 0))
        jac = int(st.get("n_call_jacF", 0))  # cumulative per integrator
        tot["jacobian_evals"] += jac - self._jac_calls[n]
        self._jac_calls[n] = jac
