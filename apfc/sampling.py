"""The sampled loop: the samples of a fixed-rate law around the hybrid integrator.

At each sample time the law reads q (with its seeded noise), q' and F (noise), runs its
control step (``apfc.step``: the function its C code runs), saturates the torque and
holds it; the held torque and the law's states are states of the closed loop with zero
derivative, reset here.

Two paths, one result:

- **Batches** (the fast path): one CasADi call runs many samples (``mapaccum``, ``BLOCK``
  samples per call of its body): each the control step, then the plant over the sample
  interval by ``substeps`` Dormand-Prince 5(4) steps (``apfc.dopri``), no Python between
  samples. A sample is kept only if it can be vouched for: the freezing test of the CVODES
  path (every guard on its switch's side, no law singular) held at every stage point, and
  the local error estimate is within CVODES' tolerances (rtol, atol: the same scale). Too
  large an error doubles the substeps (up to ``MAX_SUBSTEPS``) and the batch is run again
  from that sample.
- **One sample through CVODES** (``sample``, then the hybrid integrator's step) for a
  sample the batch did not vouch for: the contact or release inside it is located as
  ever, a singularity or blow-up reported with its message.

So events are located by the CVODES path only, and every guard is checked at every
internal step of either path. Both draw the noise from one stream in sample order
(``noise``), so a run's draws do not depend on which path took which sample.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from apfc import dopri, jit
from apfc.cvodes import Buffered, frozen_expression
from apfc.hybrid import SimulationError
from apfc.step import control_step

__all__ = ["SampledLoop", "MAX_SUBSTEPS", "MAX_BATCH", "compile_pays"]

MAX_SUBSTEPS = 32   # Dormand-Prince steps per sample interval, at most (then CVODES)
MAX_BATCH = 4096    # samples per batch call, at most
MIN_BATCH = 8
BLOCK = 4  # samples a call of the batch's mapped function (a batch of fewer: one)
# by default a batch body is compiled where this many samples of the run are left to use it:
# where a first compilation paid back (apfc bench --batches, docs/benchmarks.md)
COMPILE_SAMPLES = 1_000_000
CSE = {"cse": True}  # the stages share the guards' and the force's subexpressions: a fifth fewer operations
NOISE_BLOCK = 4096  # noise rows drawn at a time (the stream is the same in any blocks)


def compile_pays(samples: int) -> bool:
    """Whether compiling a batch body pays over ``samples`` samples: at least
    COMPILE_SAMPLES. Measured (``apfc bench --batches``, 400000 samples at 2 kHz, every
    built-in and a three-link arm): a first compilation costs 0.7-20 s and a compiled
    body saves 1.1-23 us a sample, both growing with the body, so that it paid back after
    0.23-1.1 million samples (0.5-2.6 million on a busier machine) whatever the model; a
    run of fewer is faster uncompiled. (A compiled object already in the cache would pay
    sooner: it is not looked for.)"""
    return samples >= COMPILE_SAMPLES


class SampledLoop:
    """The samples of ``controller`` (an ``apfc.controllers.Sampled``) on ``model``'s closed
    loop ``loop``; ``plant_states`` is the number of states before the controller's (the
    held torque, then the law's own); ``hybrid`` (the loop's ``HybridIntegrator``) names
    states in messages; ``rtol``/``atol`` are the run's tolerances, which the batches'
    error estimates are held to; ``options`` compile the batch's sample function
    (``apfc.jit``; None: CasADi's virtual machine): every body where ``always``, else a
    body where it pays (``compile_pays``); compiled or not, the results are the same to
    the bit.

    ``fast = False`` takes every sample through CVODES (the tests compare the two paths).
    """

    def __init__(self, model, controller, loop, plant_states: int, hybrid, rtol: float = 1e-10,
                 atol: float = 1e-11, options: dict | None = None, always: bool = False):
        self.n, self.controller, self._np, self._hybrid = model.n, controller, plant_states, hybrid
        self.loop, self.rtol, self.atol, self._options, self._always = loop, rtol, atol, options, always
        self.model = model
        self._params: tuple | None = None  # the parameters the control step was built with
        self._step_for(None)
        out = loop.expressions()
        self._measure = Buffered(ca.Function("measure", [loop.t, loop.X, loop.P], [out["F"], out["F_d"]]))
        self._nq = self.n if controller.noise_q else 0
        self._nz = self._nq + (self.n if controller.noise_F else 0)
        self._i_s = len(model.parameters)  # P = [p, s, F_d]
        self.fast = True
        self.reset({})

    def _step_for(self, params: dict | None) -> None:
        """The control step with the run's parameters as its constants (what the law
        knows, and for the non-adaptive law theta*): built again, and the batches with it,
        when a run's parameters differ from the last run's (a step built once with the
        model's defaults ran a --set run's law with the defaults: it diverged at k = 2000)."""
        key = tuple(self.model.params(params))
        if key == self._params:
            return
        self._params = key
        self.step_function = control_step(self.model, self.controller.inner, params)
        self.control = Buffered(self.step_function)
        self._bodies: dict[tuple, ca.Function] = {}
        self._batches: dict[tuple, Buffered] = {}
        self._graphs: dict[tuple, tuple] = {}

    def reset(self, stats: dict, samples: int = 0, params: dict | None = None) -> None:
        """Before a run of ``samples`` samples at parameters ``params``: the control step
        for them, the noise from the law's seed; samples counted in ``stats``."""
        self._step_for(params)
        self.stats, self._rng = stats, np.random.default_rng(self.controller.seed)
        self._compiled = False  # whether a body of this run runs compiled
        self._decided: dict = {}  # (substeps, block) -> compiled, for this run
        self._z, self._z0 = np.zeros((0, self._nz)), 0
        self.index = 0  # samples taken
        self.substeps, self.size = 1, 64

    def noise(self, i: int, count: int = 1) -> np.ndarray:
        """The standard normal draws of samples i .. i+count-1, shape (count, nz): per sample
        n for q (if noise_q), then n for F (if noise_F), in sample order."""
        end = i + count
        if end > self._z0 + len(self._z):
            more = self._rng.standard_normal((max(NOISE_BLOCK, end - self._z0 - len(self._z)), self._nz))
            self._z, self._z0 = np.concatenate([self._z[i - self._z0:], more]), i
        return self._z[i - self._z0:end - self._z0]

    def sample(self, t, X, P, mode):
        """A sample at t: measure (with noise), run the control step, hold its torque
        (saturated) and keep the law's next state. Returns the state after the update."""
        n, ctrl = self.n, self.controller
        M = self._measure
        M.args[0][0, 0], M.args[1][:, 0], M.args[2][:, 0] = t, X, P
        M()
        F, F_d = M.res[0][:, 0].copy(), M.res[1][:, 0].copy()
        q, qdot, xc = X[:n].copy(), X[n:2 * n], X[self._np + n:]
        z = self.noise(self.index)[0]
        if ctrl.noise_q:
            q = q + ctrl.noise_q * z[:n]
        if ctrl.noise_F:
            F = F + ctrl.noise_F * z[self._nq:self._nq + n]
        S = self.control
        for arg, value in zip(S.args, (q, qdot, F, F_d, xc, 1.0 / ctrl.rate, mode), strict=True):
            arg.reshape(-1, order="F")[:] = value
        S()
        tau, xc_next = S.res[0][:, 0], S.res[1][:, 0]
        if ctrl.tau_max is not None:
            clipped = np.clip(tau, -ctrl.tau_max, ctrl.tau_max)
            if np.any(clipped != tau):
                self.stats["saturated_samples"] = self.stats.get("saturated_samples", 0) + 1
            tau = clipped
        self.stats["samples"] = self.stats.get("samples", 0) + 1
        self.index += 1
        out = X.copy()
        out[self._np:self._np + n], out[self._np + n:] = tau, xc_next
        if not np.all(np.isfinite(out)):
            raise SimulationError(f"the control step gave a non-finite torque or state at t={t:.6g} s; "
                                  f"state {self._hybrid.state_text(X)}", t, self._hybrid.state(X))
        return out

    # -- the fast path ----------------------------------------------------------------------
    def _sample(self, substeps: int) -> ca.Function:
        """One sample as a Function (X, P, t0, t1, z) -> (X at t1, X after the sample, code,
        saturated): code 0 vouched for, 1 error estimate above the tolerances, 2 a check
        fired (a guard crossed, a law singular, not finite)."""
        lp, n, ctrl = self.loop, self.n, self.controller
        X, P = ca.SX.sym("X", lp.nx), ca.SX.sym("P", lp.P.numel())
        t0, t1, z = ca.SX.sym("t0"), ca.SX.sym("t1"), ca.SX.sym("z", max(self._nz, 1))
        F, F_d = self._measure.function(t0, X, P)
        q, qdot, xc = X[:n], X[n:2 * n], X[self._np + n:]
        if ctrl.noise_q:
            q = q + ctrl.noise_q * z[:n]
        if ctrl.noise_F:
            F = F + ctrl.noise_F * z[self._nq:self._nq + n]
        mode = P[self._i_s:self._i_s + lp.S.numel()]
        tau, xc_next = self.step_function(q, qdot, F, F_d, xc, 1.0 / ctrl.rate, mode)
        saturated = ca.SX(0.0)
        if ctrl.tau_max is not None:
            held = ca.fmin(ca.fmax(tau, -ctrl.tau_max), ctrl.tau_max)
            saturated = ca.mmax(ca.fabs(held - tau) > 0)
            tau = held
        Xs = ca.vertcat(X[:self._np], tau, xc_next)
        ode = ca.Function("ode", [lp.t, lp.X, lp.P], [lp.rhs])
        frozen = ca.Function("frozen", [lp.t, lp.X, lp.P], [frozen_expression(lp)])
        Xe, error, bad = dopri.steps(lambda tt, y: ode(tt, y, P), lambda tt, y: frozen(tt, y, P),
                                     t0, t1, Xs, substeps, self.rtol, self.atol)
        code = ca.if_else(bad > 0, 2, ca.if_else(error > 1, 1, 0))
        return ca.Function("sample", [X, P, t0, t1, z], [Xe, Xs, code, saturated])

    def _body(self, substeps: int, compiled: bool, block: int) -> ca.Function:
        """``block`` samples in a row as one Function (X, P, t0, t1, z) -> (X after the
        last, X at each t1, X after each sample, codes, saturated), one column per sample
        (``_sample``). A call of a mapped function costs about a sixth of a sample: BLOCK
        samples a call."""
        key = (substeps, compiled, block)
        if key in self._bodies:
            return self._bodies[key]
        if (substeps, block) not in self._graphs:  # built once, for the plain and the compiled body
            one = self._sample(substeps)
            X, P = ca.SX.sym("X", one.size1_in(0)), ca.SX.sym("P", one.size1_in(1))
            t0, t1 = ca.SX.sym("t0", 1, block), ca.SX.sym("t1", 1, block)
            z = ca.SX.sym("z", one.size1_in(4), block)
            x, cols = X, []
            for j in range(block):
                cols.append(one(x, P, t0[j], t1[j], z[:, j]))
                x = cols[-1][0]
            self._graphs[(substeps, block)] = [X, P, t0, t1, z], [x] + [ca.horzcat(*[c[i] for c in cols])
                                                                     for i in range(4)]
        args, outs = self._graphs[(substeps, block)]
        name, f = f"sample_{substeps}_{block}", None
        if compiled:
            try:
                with jit.building():
                    f = ca.Function(f"apfc_{name}", args, outs, {**(self._options or {}), **CSE})
            except RuntimeError as err:  # compiled or not, the same function
                jit.warn(f"compilation failed: {str(err).strip().splitlines()[-1][:100]}")
                self._options = None  # no more attempts (a batch of another size: uncompiled)
        self._bodies[key] = f or self._bodies.get((substeps, False, block)) or ca.Function(name, args, outs, CSE)
        return self._bodies[key]

    def _compiles(self, substeps: int, block: int, left: int) -> bool:
        """Whether the body of (substeps, block) runs compiled for the rest of this run,
        ``left`` samples: every body where ``always`` (jit=True), else where it pays
        (``compile_pays``); never without options (no compiler, jit=False, or a compilation
        of this Simulator failed). Decided once per body and run."""
        key = (substeps, block)
        if key not in self._decided:
            self._decided[key] = self._always or compile_pays(left)
        return self._decided[key] and bool(self._options)

    def _batch(self, substeps: int, size: int, left: int) -> Buffered:
        """``size`` samples as one call: BLOCK at a time (one at a time for fewer), of a
        run with ``left`` samples to go."""
        block = BLOCK if size % BLOCK == 0 else 1
        compiled = self._compiles(substeps, block, left)
        key = (substeps, compiled, size)
        if key not in self._batches:
            body = self._body(substeps, compiled, block)
            compiled = compiled and bool(self._options)  # (a failed compilation: the uncompiled body)
            key = (substeps, compiled, size)
            self._batches[key] = Buffered(body.mapaccum(f"batch_{size}", size // block, [0], [0]))
        self._compiled |= compiled
        return self._batches[key]

    def batch(self, t, X, k, P, mode, grid, rows):
        """From the sample time t = grid[k-1] (0 for k = 0): as many samples as one batch
        vouches for, their rows added (at each sample: the state after it, then the state
        at the next sample time). Returns (t, X, k, samples done); 0 done: the next sample
        must go through CVODES."""
        while True:
            left = len(grid) - k
            size = 1 << (min(self.size, left, MAX_BATCH).bit_length() - 1)
            B = self._batch(self.substeps, size, left)
            x0, p, t0, t1, z = B.args
            x0[:, 0], p[:, :] = X, P[:, None]
            t1[0, :] = grid[k:k + size]
            t0[0, 0], t0[0, 1:] = t, grid[k:k + size - 1]
            if self._nz:
                z[:, :] = self.noise(self.index, size).T
            B()
            Xe, Xs, code, sat = B.res[1:]
            bad = np.nonzero(code[0] != 0)[0]
            done = int(bad[0]) if len(bad) else size
            if done:
                rows.add_pairs(t0[0, :done], Xs[:, :done], t1[0, :done], Xe[:, :done], mode)
                st = self.stats
                st["samples"] = st.get("samples", 0) + done
                st["batch_samples"] = st.get("batch_samples", 0) + done
                n_sat = int(np.count_nonzero(sat[0, :done]))
                if n_sat:
                    st["saturated_samples"] = st.get("saturated_samples", 0) + n_sat
                self.index += done
                t, X, k = float(t1[0, done - 1]), Xe[:, done - 1].copy(), k + done
            self.size = min(2 * size, MAX_BATCH) if done == size else max(MIN_BATCH, size // 2)
            if done == size or k == len(grid):
                return t, X, k, done
            if code[0, done] == 1 and self.substeps < MAX_SUBSTEPS:
                self.substeps *= 2  # not accurate enough: more steps, from that sample on
                self.stats["batch_substeps"] = self.substeps
                if not done:
                    continue
            return t, X, k, done
