"""theta* from a log: the regressor of (3.7) as an identification model.

For the true plant, (2.1), (2.6) and (3.7) together give at every instant

    tau - J(q)^T F = Phi(q, q', F) theta* (+ the known torque w of a URDF robot),

with no acceleration in it. A log of q, q', F and tau (a run of apfc's, or a real arm's)
stacks this over its samples into one linear least-squares problem. A group that depends on
an unknown contact switch (theta* jumps at a contact: the paper's d b delta/m) gets one
unknown per switch combination the log holds, the others one for the whole log. The columns
are scaled to unit norm before the solve (numpy's SVD-based ``lstsq``), so the condition
number is that of the scaled problem; standard errors come from the residual's variance
(ordinary least squares: noise in tau, independent between samples; noise in q, q' or F
enters both sides and biases the estimate, which they do not account for). What the log
leaves unidentified (a switch combination it never holds, a column it never excites, a
combination of columns it cannot tell apart) is named, never returned as a number: a
singular value of the scaled problem below RANK_TOL of the largest is a direction the log
does not see, and every entry such a direction moves (by over ESTIMABLE) is unidentified, as
its least-squares value is not unique; a switched group's column in one mode that is
round-off alone (ROUND_OFF of its whole: the row before an event) is a zero column. An entry
that is identified but poorly (a large condition number) carries the log's own errors
amplified, which the standard errors see only where those are independent noise in tau: on
a noise-free log of the unknown-robot arm some are off by many standard errors.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from apfc.model import Model, load

__all__ = ["Identification", "identify", "identify_result", "modes", "theta0_from"]

RANK_TOL = 1e-10  # singular values of the scaled problem below this times the largest: not identified
ESTIMABLE = 1e-6  # an entry some unseen direction moves by more (of the scaled problem): not identified
ROUND_OFF = 1e-9  # a switched group's column in one mode below this of its whole: that mode's round-off


@dataclass(frozen=True)
class Identification:
    """What a log identifies: ``theta`` with ``stderr`` per estimated entry (``names``: a
    group, or ``group [delta = 1]`` for one switch combination of a switched group),
    the scaled problem's ``rank`` and ``condition``, the residual's RMS per joint, and
    ``unexcited``: one line per entry or combination the log does not identify."""

    names: tuple[str, ...]
    theta: np.ndarray
    stderr: np.ndarray
    rank: int
    condition: float
    residual_rms: np.ndarray
    rows: int
    unexcited: tuple[str, ...] = field(default=())

    def value(self, name: str) -> float:
        """The estimate named ``name`` (as in ``names``)."""
        return float(self.theta[self.names.index(name)])

    def theta0(self) -> dict[str, float]:
        """Initial estimates for the adaptive law ({group: value}, ``Adaptive(theta0=...)``):
        each identified group's estimate, a switched group's in contact (its entry with every
        switch at 1: the law's estimate of a contact group is its in-contact value). Groups
        without one are left out (they start at 0)."""
        out: dict[str, float] = {}
        for name, value in zip(self.names, self.theta, strict=True):
            group, _, mode = name.partition(" [")
            if np.isfinite(value) and (not mode or "= 0" not in mode):
                out[group] = float(value)
        return out

    def as_dict(self) -> dict:
        """The identification as JSON's data (None for an unidentified entry)."""
        num = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
        return {"rows": self.rows, "rank": self.rank, "condition": num(self.condition),
                "residual_rms": [num(v) for v in self.residual_rms],
                "theta": {k: num(v) for k, v in zip(self.names, self.theta, strict=True)},
                "stderr": {k: num(v) for k, v in zip(self.names, self.stderr, strict=True)},
                "unexcited": list(self.unexcited), "theta0": self.theta0()}


class _Twice(ValueError):
    """A JSON object with a key twice (json takes the last, silently)."""


def theta0_from(path, model: str | Model | None = None) -> dict[str, float]:
    """The initial estimates of an identification's JSON (``apfc identify --json``): its
    ``theta0`` table, checked; one line for a file that is not one, or (``model``: the run's
    model) one of another model or of another version of its file."""
    import json
    from pathlib import Path

    from apfc.readback import _text

    text = _text(Path(path), 1_000_000, "an identification's JSON (apfc identify --json)")

    def unique(pairs):
        keys = [k for k, _ in pairs]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise _Twice(f"{path}: the key {twice[0]!r} is given twice (which one holds?), not an identification "
                         "as apfc identify --json writes it")
        return dict(pairs)

    try:
        doc = json.loads(text, object_pairs_hook=unique)
    except _Twice:
        raise
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON (line {err.lineno}: {err.msg}), not an identification") from None
    except ValueError:  # an integer of thousands of digits
        raise ValueError(f"{path}: a number too long to read, not an identification") from None
    table = doc.get("theta0") if isinstance(doc, dict) else None
    def number(v):
        try:
            return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None
        except OverflowError:
            return None

    if not isinstance(table, dict) or not all(isinstance(k, str) and number(v) is not None and
                                              abs(number(v)) <= 1e15 for k, v in table.items()):
        raise ValueError(f"{path}: no theta0 table of finite numbers (|value| <= 1e15) by group, not an "
                         "identification (apfc identify --json)")
    if model is not None:
        _same_model(path, doc, load(model))
    return {k: float(v) for k, v in table.items()}


def _same_model(path, doc: dict, m: Model) -> None:
    import hashlib
    from pathlib import Path

    name, sha = doc.get("model"), doc.get("model_sha256")
    if name is None and sha is None:
        return  # a table written by hand: its group names are checked against the model
    if name != m.name:
        raise ValueError(f"{path}: an identification of the model {str(name)[:80]!r}, not of {m.name} (this run's)")
    if sha != hashlib.sha256(Path(m.source).read_bytes()).hexdigest():
        raise ValueError(f"{path}: an identification of another version of {m.name} (its file has changed since: "
                         "identify again, or give the values as GROUP=VALUE pairs)")


def identify_result(result, model: str | Model | None = None, params: dict[str, float] | None = None
                    ) -> Identification:
    """:func:`identify` on an ``apfc.result.Result`` (its contact switches as the log's
    modes; ``model`` the run's, needed where it is not a built-in)."""
    from apfc.model import builtin_models

    if model is None and result.model not in builtin_models():
        raise ValueError(f"identify_result: the run's model {result.model!r} is not a built-in: pass it, "
                         "identify_result(result, model)")
    m = load(model or result.model)
    return identify(m, result.q, result.qdot, result.F, result.tau,
                    switches=np.asarray(result.switches)[:, :len(m.switches)], params=params)  # not tau_max's


def modes(model: str | Model, q, qdot, params: dict[str, float] | None = None) -> np.ndarray:
    """The contact switches (N, number of switches) at each row of q, q' by the model's
    guards; NaN at a row on a guard (its value within 1e-9 of its largest over the log: a
    run's row at an event, whose mode the guard cannot tell)."""
    m = load(model)
    q, qdot = (np.asarray(a, dtype=float).reshape(len(a), -1) for a in (q, qdot))
    N, ns, p = q.shape[0], len(m.switches), m.params(params)
    guard = np.array(m.guards.map(N)(q.T, qdot.T, np.tile(p, (N, 1)).T)[0]).T.reshape(N, ns)
    out = (guard > 0).astype(float)
    if N:
        out[np.abs(guard) <= 1e-9 * np.abs(guard).max(axis=0)] = np.nan
    return out


def identify(model: str | Model, q, qdot, F, tau, switches=None, params: dict[str, float] | None = None,
             weights=None) -> Identification:
    """Least squares of tau - J^T F (- w) = Phi theta over the rows of a log (arrays of
    shape (N,) or (N, n)); ``switches`` (N, number of switches) the contact switches per
    row, else each row's from the model's guards; ``params`` the known parameters' values
    (default the model's); ``weights`` one positive weight per joint (its equations'
    rows multiplied by it: a joint whose torque is noisier counts less)."""
    m = load(model)
    n = m.n
    q, qdot, F, tau = (np.asarray(a, dtype=float).reshape(len(a), -1) for a in (q, qdot, F, tau))
    N = q.shape[0]
    for name, a in (("q", q), ("qdot", qdot), ("F", F), ("tau", tau)):
        if a.shape != (N, n):
            raise ValueError(f"identify: {name} has shape {a.shape}; the {n}-joint model {m.name} needs ({N}, {n})")
        if not np.all(np.isfinite(a)):
            row = int(np.argmax(~np.isfinite(a).all(1)))
            raise ValueError(f"identify: {name} holds a NaN or an infinity (row {row})")
    if m.q_ranges:
        lo, hi = np.array(m.q_ranges, dtype=float).T
        out = ~((q >= 2 * lo - hi) & (q <= 2 * hi - lo))  # beyond the range by more than its width
        if out.any():
            row, j = (int(v) for v in np.argwhere(out)[0])
            raise ValueError(f"identify: q (row {row}, joint {j + 1}) = {q[row, j]:g} is far outside the model's "
                             f"range [{lo[j]:g}, {hi[j]:g}] (a log of another mechanism, or of other units?)")
    p = m.params(params)
    ns = len(m.switches)
    switches = modes(m, q, qdot, params) if switches is None else np.asarray(switches, dtype=float).reshape(N, ns)
    on_guard = np.isnan(switches).any(axis=1)
    if on_guard.any():  # rows whose mode the guards cannot tell: left out
        q, qdot, F, tau, switches = (a[~on_guard] for a in (q, qdot, F, tau, switches))
        N = q.shape[0]
    Phi, y = _stack(m, q, qdot, F, tau, switches, p)
    if weights is not None:
        w = np.asarray(weights, dtype=float).ravel()
        if w.shape != (n,) or not np.all(np.isfinite(w) & (w > 0)):
            raise ValueError(f"identify: weights must be {n} positive numbers (one per joint), got "
                             f"{', '.join(f'{v:g}' for v in w)}")
        w = w / w.max()
        if w.min() < 1e-6:
            raise ValueError(f"identify: weights span more than 1e6 (the smallest is {w.min():.3g} of the largest): "
                             "a joint weighted so little is better left out of the log")
        Phi, y = Phi * np.tile(w, N)[:, None], y * np.tile(w, N)
    bad = ~(np.isfinite(Phi).all(axis=1) & np.isfinite(y))
    if bad.any():
        row = int(np.flatnonzero(bad)[0]) // n
        raise ValueError(f"identify: the log's row {row} gives a regressor or torque that is not finite (an overflow "
                         "of its numbers: check its units)")
    unknown_sw = [i for i, s in enumerate(m.switches) if s not in m.known_switches]
    row_modes = [tuple(row) for row in switches[:, unknown_sw]] if unknown_sw else [()] * N
    present = sorted(set(row_modes))
    columns, names = [], []
    for j, group in enumerate(m.theta_names):
        if m.theta_switched[j] and unknown_sw:
            whole = np.linalg.norm(Phi[:, j])
            for mode in present:
                mask = np.repeat(np.array([md == mode for md in row_modes]), n)
                column = np.where(mask, Phi[:, j], 0.0)
                if np.linalg.norm(column) <= ROUND_OFF * whole:  # a mode's round-off (a row at its event): zero
                    column = np.zeros_like(column)
                columns.append(column)
                names.append(f"{group} [{_mode_text(m, unknown_sw, mode)}]")
        else:
            columns.append(Phi[:, j])
            names.append(group)
    A = np.column_stack(columns)
    if A.shape[0] <= A.shape[1]:
        raise ValueError(f"identify: the log's {N} row{'s' * (N != 1)} give {A.shape[0]} equations for "
                         f"{A.shape[1]} unknowns ({', '.join(names)}); a longer log is needed")
    notes = [f"{m.theta_names[j]} [{_mode_text(m, unknown_sw, mode)}]: the log never holds that switch combination"
             for j in range(len(m.theta_names)) if m.theta_switched[j] and unknown_sw
             for mode in itertools.product((0.0, 1.0), repeat=len(unknown_sw)) if mode not in present]
    with np.errstate(all="ignore"):  # an overflow is found by what it leaves: one line, no warning
        return _solve(A, y, names, N, n, notes)


def _mode_text(m: Model, unknown_sw: list[int], mode: tuple) -> str:
    return ", ".join(f"{m.switches[i]} = {int(v)}" for i, v in zip(unknown_sw, mode, strict=True))


def _stack(m: Model, q, qdot, F, tau, switches, p) -> tuple[np.ndarray, np.ndarray]:
    """Phi (N n x groups) and y = tau - J^T F - w (N n), by one CasADi map over the rows."""
    n, N = m.n, q.shape[0]
    sq, sqd, sF, st = (ca.SX.sym(nm, n) for nm in ("q", "qdot", "F", "tau"))
    sp, ss = ca.SX.sym("p", len(p)), ca.SX.sym("s", len(m.switches))
    known = ca.vertcat(*m.known_values(ca.vertsplit(sp)))
    Phi = m.Phi(sq, sqd, sF, known, ss)
    J = m.joint_space(sq, sqd, sp, ss).J
    rhs = st - ca.mtimes(ca.reshape(J, n, n).T, sF)
    w = m.known_torque(sq, sqd, sF, known, ss)
    if w is not None:
        rhs = rhs - w
    f = ca.Function("identify_rows", [sq, sqd, sF, st, sp, ss], [ca.reshape(Phi, n, -1), rhs])
    out_Phi, out_y = f.map(N)(q.T, qdot.T, F.T, tau.T, np.tile(p, (N, 1)).T, switches.T)
    width = len(m.theta_names)
    Phi_rows = np.array(out_Phi).reshape(n, N, width).transpose(1, 0, 2).reshape(N * n, width)  # row by row
    return Phi_rows, np.array(out_y).T.reshape(N * n)


def _solve(A, y, names, N, n, notes) -> Identification:
    norms = np.linalg.norm(A, axis=0)
    used = np.flatnonzero(norms > 0)
    unknown: set[int] = {int(k) for k in np.flatnonzero(norms == 0)}  # entries given no number
    notes = list(notes) + [f"{names[k]}: its regressor column is zero on the log (nothing in it excites it)"
                           for k in sorted(unknown)]
    if len(used) == 0:
        raise ValueError("identify: nothing in the log excites any group (every regressor column is zero on it)")
    return _solved(A, y, names, N, n, notes, used, unknown)


def _blind(null: np.ndarray) -> list[list[int]]:
    """The entries not identified, in groups: an entry is identified only where no direction
    the log cannot see moves it (its row of the null space's basis ``null``, r x p, has a norm
    below ESTIMABLE: its estimate is then the same for every least-squares solution); those
    moved by a common direction form a group, each group in column order."""
    if not null.size:
        return []
    moved = np.abs(null) > ESTIMABLE / np.sqrt(null.shape[0])
    blind = [int(k) for k in np.flatnonzero(np.linalg.norm(null, axis=0) > ESTIMABLE)]
    groups: list[set[int]] = []
    for k in blind:
        joined = {k} | {j for j in blind for r in np.flatnonzero(moved[:, k]) if moved[r, j]}
        for g in [g for g in groups if g & joined]:
            joined |= g
            groups.remove(g)
        groups.append(joined)
    return sorted(sorted(g) for g in groups)


def _solved(A, y, names, N, n, notes, used, unknown) -> Identification:
    norms = np.linalg.norm(A, axis=0)
    As = A[:, used] / norms[used]
    try:
        if not np.isfinite(As).all():
            raise np.linalg.LinAlgError
        U, s, Vt = np.linalg.svd(As, full_matrices=False)
    except np.linalg.LinAlgError:
        raise ValueError("identify: the least squares failed on the log's numbers (an overflow: check its "
                         "units)") from None
    keep = s > RANK_TOL * s[0]
    sol = Vt[keep].T @ ((U[:, keep].T @ y) / s[keep])  # the minimum-norm least-squares solution
    resid = y - As @ sol
    rank = int(np.count_nonzero(keep))
    sigma2 = float(resid @ resid) / max(As.shape[0] - rank, 1)
    cov = (Vt[keep].T / s[keep] ** 2) @ Vt[keep] * sigma2
    for group in _blind(Vt[~keep]):  # the entries the directions the log cannot see move
        big = [int(used[i]) for i in group]
        unknown.update(big)
        notes.append(f"{names[big[0]]}: not excited by the log" if len(big) == 1 else
                     f"{'; '.join(names[k] for k in big)}: the log cannot tell these apart (a combination of "
                     "them is not excited)")
    theta = np.full(len(names), np.nan)
    stderr = np.full(len(names), np.nan)
    theta[used] = sol / norms[used]
    stderr[used] = np.sqrt(np.maximum(np.diag(cov), 0.0)) / norms[used]
    theta[list(unknown)] = stderr[list(unknown)] = np.nan  # an unidentified entry is no number
    condition = float(s[0] / s[keep][-1]) if np.any(keep) else float("inf")
    rms = np.sqrt(np.mean(resid.reshape(N, n) ** 2, axis=0))
    if not (np.isfinite(rms).all() and np.isfinite(stderr[np.isfinite(theta)]).all()):
        raise ValueError("identify: the estimates or their errors overflow on the log's numbers (check its units)")
    return Identification(tuple(names), theta, stderr, rank, condition, rms, N, tuple(notes))
