"""A run's Result assembled from its rows: one CasADi function gives the outputs (x, F,
F_d, tau, V, theta*) of a block of rows, mapped over the run a chunk at a time and written
in place (compiled when the integrators are), and the Result built from them and the states."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from apfc import jit as _jit
from apfc.result import Result, law_states

__all__ = ["Assembler", "NAMES", "RESULT_CHUNK", "RESULT_UNROLL"]

RESULT_CHUNK = 65_536  # rows the result function's map evaluates per call, at most
RESULT_UNROLL = 16  # rows the result function evaluates at a time
NAMES = ("x", "F", "F_d", "tau", "V", "theta_star")  # the result function's outputs


class Assembler:
    """The outputs and the Result of a Simulator's runs: ``model`` under ``controller`` in
    the closed ``loop``, integrated by ``mode`` (the mode integrator, whose compile
    options and totals it shares), with a compliant ``sensor`` or None."""

    def __init__(self, model, controller, loop, mode, sensor):
        self.model, self.controller, self.loop, self.mode, self.sensor = model, controller, loop, mode, sensor
        self.rebuild()

    def rebuild(self) -> None:
        """The result function (again: compiled if the integrators now are), no maps yet."""
        self.function = self._result_function()
        self._maps: dict[int, tuple] = {}  # block count: (buffer, its call)

    def _result_function(self) -> ca.Function:
        """The outputs of ``RESULT_UNROLL`` rows from (rows, p, [F_d, gains]): rows as ``Rows`` holds
        them, [t, X, switches] side by side (so a block of rows is the input as it lies in
        memory), each output one column per row; compiled when the integrators are. A call
        costs about as much as two rows' work: so many rows a call."""
        lp, K = self.loop, RESULT_UNROLL
        nx, ns, n_p = lp.nx, lp.S.numel(), len(self.model.parameters)
        rows, p = ca.SX.sym("rows", 1 + nx + ns, K), ca.SX.sym("p", n_p)
        tail = ca.SX.sym("F_d_gains", lp.P.numel() - n_p - ns)  # P after the switches: F_d, the gains
        cols = [dict(zip(lp.outputs.name_out(), lp.outputs(r[0], r[1:1 + nx], ca.vertcat(p, r[1 + nx:], tail)),
                         strict=True))
                for r in (rows[:, j] for j in range(K))]
        outs = [ca.horzcat(*[c[k] for c in cols]) for k in NAMES]
        return self._function("apfc_result", [rows, p, tail], outs)

    def _function(self, name, args, outs) -> ca.Function:
        """A CasADi Function, compiled when the integrators are (``jit``)."""
        opts = self.mode.jit_options(name)
        if opts:
            try:
                with _jit.building():
                    return ca.Function(name, args, outs, opts)
            except RuntimeError as err:
                _jit.warn(f"compilation failed: {str(err).strip().splitlines()[-1][:100]}")
        return ca.Function(name, args, outs)

    def memory(self, n_rows: float) -> float:
        """Bytes a run of ``n_rows`` output rows holds at its peak: the rows (t, state,
        switches), the result function's outputs (written in place: no buffers) and the
        result's own copies of the joint columns. Checked against the peak of Python's and
        numpy's allocations by tests/test_core.py."""
        f, k = self.function, self.model.n
        outputs = sum(f.size1_out(i) for i in range(f.n_out()))  # per row
        per_row = 1 + self.loop.nx + self.loop.S.numel() + outputs + 7 * k + 2
        return 8.0 * n_rows * per_row

    def _evaluate(self, count: int, args: list, outs: list) -> None:
        """The result function over ``count`` blocks of rows: C-ordered arrays in and out."""
        if count not in self._maps:  # a map per block count (repeated runs repeat them)
            if len(self._maps) > 3:
                self._maps = {}
            self._maps[count] = self.function.map("result", "serial", count, [1, 2], []).buffer()
        buf, call = self._maps[count]
        for i, v in enumerate(args):
            buf.set_arg(i, memoryview(v.reshape(-1)))
        for i, v in enumerate(outs):
            buf.set_res(i, memoryview(v.reshape(-1)))
        call()

    def _outputs(self, rows, p, tail) -> dict:
        """{output: its values, one column per row} of every row of ``rows``."""
        whole = rows.whole()
        n, K = rows.n, RESULT_UNROLL
        # C-ordered (n, size): a block of rows of it is the column-major (size, rows) CasADi writes
        o = {name: np.empty((n, self.function.size1_out(i))) for i, name in enumerate(NAMES)}
        args = [np.ascontiguousarray(v, dtype=float) for v in (p, tail)]
        full = n // K * K
        m = max(K, min(full, RESULT_CHUNK) // K * K)  # rows a call of the map: its work space is bounded
        for a in range(0, full, m):  # views in and out, no copies
            c = min(m, full - a)
            self._evaluate(c // K, [whole[a:a + c]] + args, [o[k][a:a + c] for k in NAMES])
        if full < n:  # the last n % K rows, through a block of K padded with the last row
            block = np.empty((K, whole.shape[1]))
            block[:n - full], block[n - full:] = whole[full:], whole[-1]
            outs = [np.empty((K, o[k].shape[1])) for k in NAMES]
            self._evaluate(1, [block] + args, outs)
            for k, out in zip(NAMES, outs, strict=True):
                o[k][full:] = out[:n - full]
        return {k: v.T for k, v in o.items()}

    def result(self, rows, p, tail, events, stats, start, status="ok", message="") -> Result:
        """The Result of a run: its ``rows`` at parameters ``p`` and [F_d, gains] ``tail``,
        its ``events``, its ``stats`` (with the integrator's totals and the wall time
        since ``start``), its status and message."""
        t, X, S = rows.arrays()
        o = self._outputs(rows, p, tail)
        V = o["V"].ravel()
        stats = dict(stats)
        stats.update({f"cvodes_{k}": v for k, v in self.mode.totals.items()})
        stats.update(wall_time=time.perf_counter() - start, events=len(events))
        m, k = self.model, self.model.n
        vec = (lambda a: a.ravel()) if k == 1 else (lambda a: a.T.copy())
        ctrl = X[:, self.loop.plant_states + self.controller.held_states(m):]
        theta_hat, own = law_states(m, self.loop.state_names[X.shape[1] - ctrl.shape[1]:], ctrl)
        return Result(
            model=m.name, controller=self.controller.name, t=t, q=vec(X[:, :k].T), qdot=vec(X[:, k:2 * k].T),
            x=vec(o["x"]), F=vec(o["F"]), F_d=vec(o["F_d"]), int_F_err=vec(ctrl[:, :k].T),
            tau=vec(o["tau"]), V=None if np.all(np.isnan(V)) else V, switches=S,
            switch_names=tuple(self.loop.switch_names),
            theta_hat=theta_hat, theta_star=o["theta_star"].T, theta_names=m.theta_names, theta_ids=m.theta_ids,
            events=events, stats=stats, status=status, message=message, joint=m.joint, x_units=m.x_units, states=own,
            coordinates=m.coordinates, endpoint=m.endpoint,
            x_m=vec(X[:, 2 * k:3 * k].T) if self.sensor else None)
