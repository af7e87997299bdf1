"""Mechanism files with n joints: the ``[coordinates]`` form of :mod:`derive.mechfile`.

A file with a ``[coordinates]`` table names its joint coordinates (``q = ["q1", "q2"]``,
rates ``q1dot``, ...) and the passive ones (``x = ["x1", "x2"]``); every field of
``[robot]``, ``[kinematics]`` and ``[passive]`` then holds a list (a vector, one entry per
coordinate) or a list of rows (a matrix), energies stay scalars, and ``[start]`` gives the
default scenario. The fields are those of ``derive.mechfile_schema.SCHEMA`` (with their n-joint
forms); ``derive/mechanisms/planar_two_link.toml`` is a worked example. Entries are named
by 1-based indices in messages: ``robot.H[1,2]``, ``passive.G[2]``. Everything else
(parameters, switches, defaults, gamma) is read as for one joint.
"""

from __future__ import annotations

import itertools

import numpy as np
import sympy as sp
from sympy.simplify.fu import TR10i

from derive.mechanism import MAX_JOINTS, MultiMechanism, column_names, is_column_prefix, is_finite_number, reserved_for
from derive.zero import is_zero

__all__ = ["read"]


def read(r) -> MultiMechanism:
    """The n-joint mechanism of the reader ``r`` (a ``mechfile._Reader``)."""
    q_names = r.names("coordinates", "q")
    name, known, unknown, positive, sym, switches_raw, sw_syms = r.declarations(len(q_names))
    x_names = r.names("coordinates", "x")
    n = len(q_names)
    if not 1 <= n <= MAX_JOINTS:
        r.fail("coordinates.q", f"{n} joint coordinates; 1 to {MAX_JOINTS} are supported")
    if len(x_names) != n:
        r.fail("coordinates.x", f"{len(x_names)} passive coordinates for {n} joints: J = dx/dq must be "
                                f"square ({n} x {n}); give {n}")
    reserved = reserved_for(n) | column_names(n)
    everything = q_names + x_names + known + unknown + list(sw_syms)
    for field, names in (("coordinates.q", q_names), ("coordinates.x", x_names)):
        twice = sorted({nm for nm in names if everything.count(nm) > 1})
        if twice:
            r.fail(field, f"{', '.join(twice)} declared twice (as a coordinate, parameter or switch)")
        for nm in names:
            r.name(field, nm + "dot")  # the rate's name is a name too (length, keywords)
            for used in (nm, nm + "dot"):
                if used in reserved or is_column_prefix(used):
                    r.fail(field, f"{used!r} is a name apfc uses itself (in generated code or as a result column); "
                                  "choose another")
    qs = tuple(sp.Symbol(nm, real=True) for nm in q_names)
    qds = tuple(sp.Symbol(nm + "dot", real=True) for nm in q_names)
    xs = tuple(sp.Symbol(nm, real=True) for nm in x_names)
    xds = tuple(sp.Symbol(nm + "dot", real=True) for nm in x_names)
    robot_syms = {**sym, **sw_syms, **{str(s): s for s in qs + qds}}
    passive_syms = {**sym, **sw_syms, **{str(s): s for s in xs + xds}}
    H, C, G = _dynamics(r, "robot", qs, qds, robot_syms)
    x_of_q = _vector(r, "kinematics", "x", n, {**sym, **{str(s): s for s in qs}})
    q_range = _ranges(r, n)
    kinematics = r.doc.get("kinematics")
    joint = kinematics.get("joint", "revolute") if isinstance(kinematics, dict) else "revolute"
    joints = [joint] * n if isinstance(joint, str) else joint
    if not isinstance(joints, list) or len(joints) != n or any(j not in ("revolute", "prismatic") for j in joints):
        r.fail("kinematics.joint", f"expected \"revolute\" or \"prismatic\", or a list of {n} of them, got {joint!r}")
    Hp, Cp, Gp = _dynamics(r, "passive", xs, xds, passive_syms)
    switches = r.switches(switches_raw, sym, sw_syms, {str(s): s for s in xs})
    defaults, gamma = r.defaults(known + unknown, positive), r.gamma()
    fields = {"x_of_q": "kinematics.x", "Hp_star": r.fields["passive.H"], "Cp_star": r.fields["passive.C"],
              "Gp_star": r.fields["passive.G"], "H": r.fields["robot.H"], "C": r.fields["robot.C"],
              "G": r.fields["robot.G"]}
    mech = MultiMechanism(
        name=name, description=r.text("mechanism.description", r.get("mechanism", "description", default="")),
        known=tuple(sym[nm] for nm in known), unknown=tuple(sym[nm] for nm in unknown),
        q=qs, qdot=qds, x=xs, xdot=xds, H=H, C=C, G=G, x_of_q=x_of_q, Hp_star=Hp, Cp_star=Cp,
        Gp_star=Gp, switches=tuple(switches), defaults=defaults, q_range=q_range, joint=tuple(joints),
        gamma=gamma, source=r.where, fields=fields, start=_start(r, n))
    return r.validated(mech, lambda m: check_numbers(r, m))


def _start(r, n) -> dict:
    """[start]: the default scenario, q0, qdot0 and F_d as n finite numbers each (q0
    inside q_range is checked when a run starts)."""
    tab = r.doc.get("start")
    if tab is None:
        return {}
    if not isinstance(tab, dict):
        r.fail("start", "expected a table")
    out = {}
    for key in ("q0", "qdot0", "F_d"):
        if key not in tab:
            continue
        v = tab[key]
        ok = isinstance(v, list) and len(v) == n and all(map(is_finite_number, v))
        if not ok:
            r.fail(f"start.{key}", f"expected {n} finite numbers (one per coordinate), got {v!r}")
        out[key] = [float(e) for e in v]
    return out


def _vector(r, table, key, n, symbols, doc=None) -> sp.Matrix:
    value = r.get(table, key, list, doc=doc)
    if len(value) != n:
        r.fail(f"{table}.{key}", f"has {len(value)} {'entry' if len(value) == 1 else 'entries'}, expected {n} "
                                 "(one per coordinate)")
    return sp.Matrix([r.expr(f"{table}.{key}[{i + 1}]", v, symbols) for i, v in enumerate(value)])


def _matrix(r, table, key, n, symbols) -> sp.Matrix:
    rows = r.get(table, key, list)
    if len(rows) != n or not all(isinstance(row, list) and len(row) == n for row in rows):
        shape = f"{len(rows)} rows" if len(rows) != n else "rows that are not lists of n entries"
        r.fail(f"{table}.{key}", f"expected {n} rows of {n} entries (a {n} x {n} matrix), got {shape}")
    return sp.Matrix([[r.expr(f"{table}.{key}[{i + 1},{j + 1}]", v, symbols) for j, v in enumerate(row)]
                      for i, row in enumerate(rows)])


def _ranges(r, n):
    value = r.get("kinematics", "q_range", list, default=None)
    if value is None:
        return None
    ok = len(value) == n and all(
        isinstance(pair, list) and len(pair) == 2
        and all(map(is_finite_number, pair))
        and pair[0] < pair[1] for pair in value)
    if not ok:
        r.fail("kinematics.q_range", f"expected {n} intervals [low, high] (one per joint), finite, low < high")
    return tuple((float(lo), float(hi)) for lo, hi in value)


def _dynamics(r, table, coords, rates, symbols):
    """(H, C, G) of one side, given directly (matrix and vectors) or as energies."""
    n = len(coords)
    energies = r.energies(table, symbols)
    if energies is None:
        return (_matrix(r, table, "H", n, symbols), _vector(r, table, "C", n, symbols),
                _vector(r, table, "G", n, symbols))
    T, U, D = energies
    v = sp.Matrix(rates)
    H = sp.hessian(T, rates).applyfunc(_trig_folded)
    # the residual of the quadratic form: zero as a function (decided as derive decides its
    # identities; written the usual way, sum m |v|^2 / 2, it holds sin^2 + cos^2 - 1 terms)
    residual = T - (v.T * H * v)[0] / 2 - T.xreplace(dict.fromkeys(rates, 0))
    if H.has(*rates) or not is_zero(residual):
        r.fail(f"{table}.kinetic", f"kinetic energy must be (1/2) {rates_text(rates)}' H {rates_text(rates)}, "
                                   "quadratic in the rates")
    # Lagrange: d/dt dT/dv - dT/dc + dD/dv = ..., with d/dt dT/dv = H v' + (dH/dc . v) v
    C = sp.Matrix([sum(sp.diff(T, rates[i], coords[j]) * rates[j] for j in range(n))
                   - sp.diff(T, coords[i]) + sp.diff(D, rates[i]) for i in range(n)]).applyfunc(sp.expand)
    G = sp.Matrix([sp.expand(sp.diff(U, c)) for c in coords])
    return H, C, G


def _trig_folded(e):
    """``e`` expanded, with sin a sin b + cos a cos b folded into cos(a - b) (and its
    sin/cos kin) until nothing folds, and sin^2 written as 1 - cos^2: what simplify()
    makes of an inertia entry written the usual way, sum m |v|^2 / 2, in a second for
    four links where simplify() takes over ten minutes."""
    e, prev = sp.expand(e), None
    while e != prev:
        prev, e = e, sp.expand(TR10i(e))
    return sp.expand(e.replace(lambda a: a.is_Pow and a.exp == 2 and isinstance(a.base, sp.sin),
                               lambda a: 1 - sp.cos(a.base.args[0]) ** 2))


def rates_text(rates) -> str:
    return "(" + ", ".join(str(s) for s in rates) + ")"


def _grid(ranges, n, total=4000):
    """Points of the operating box (or [-pi, pi] per joint), about ``total`` of them."""
    per = max(3, round(total ** (1.0 / n)))
    axes = [np.linspace(lo, hi, per) for lo, hi in (ranges or [(-np.pi, np.pi)] * n)]
    return np.array(list(itertools.product(*axes))).T  # n x N


def _values(expr: sp.Matrix, args, arrays) -> np.ndarray:
    """``expr`` (a matrix) at N points: an array rows x cols x N."""
    N = arrays[0].shape[0]
    out = np.empty(expr.shape + (N,))
    with np.errstate(all="ignore"):
        for (i, j) in itertools.product(range(expr.rows), range(expr.cols)):
            f = sp.lambdify(args, expr[i, j], "numpy")
            out[i, j] = np.broadcast_to(np.asarray(f(*arrays), dtype=float), (N,))
    return out


def check_numbers(r, mech: MultiMechanism) -> None:
    """On the operating box at the defaults: x(q) and J finite, J nonsingular (where a
    q_range is given), H and H_p* symmetric and positive definite (rates 0, every switch
    0 and every switch 1)."""
    from derive.zero import is_zero

    n = mech.n
    subs = {p: mech.defaults[str(p)] for p in mech.parameters}
    pts = _grid(mech.q_range, n)
    where = lambda k: "(" + ", ".join(f"{s} = {v:.4g}" for s, v in zip(mech.q, pts[:, k], strict=True)) + ")"  # noqa: E731
    J = mech.x_of_q.jacobian(sp.Matrix(mech.q))
    xs = _values(mech.x_of_q.subs(subs), mech.q, list(pts))[:, 0, :]
    Js = _values(J.subs(subs), mech.q, list(pts))
    for name, vals in (("x(q)", xs), ("J = dx/dq", Js)):
        bad = ~np.all(np.isfinite(vals.reshape(-1, vals.shape[-1])), axis=0)
        if np.any(bad):
            r.fail("kinematics.x", f"{name} is not defined at {where(int(np.argmax(bad)))}, inside the operating "
                                   "range (at the defaults)")
    if mech.q_range is not None:
        M = np.moveaxis(Js, -1, 0)
        det = np.abs(np.linalg.det(M))
        scale = np.prod(np.linalg.norm(M, axis=2), axis=1)  # Hadamard: |det J| <= this
        small = ~(det > 1e-9 * scale)
        # det J changing sign between neighbouring points: singular in between
        signed = np.sign(np.linalg.det(M)).reshape([len(np.unique(pts[i])) for i in range(n)])
        for axis in range(n):
            flips = np.diff(signed, axis=axis) != 0
            if np.any(flips):  # mark the point before each flip
                small |= np.pad(flips, [(0, 1) if a == axis else (0, 0) for a in range(n)]).reshape(-1)
        if np.any(small):
            k = int(np.argmax(small))
            r.fail("kinematics.x", f"J = dx/dq is singular inside q_range near {where(k)} "
                                   f"(|det J| = {det[k]:.3g}); narrow the range")
    zero_rates = dict.fromkeys(mech.qdot + mech.xdot, 0)
    for attr, coords, points in (("H", mech.q, pts), ("Hp_star", mech.x, xs)):
        field, Hm = mech.fields[attr], getattr(mech, attr)
        for i, j in itertools.combinations(range(n), 2):
            if not is_zero(Hm[i, j] - Hm[j, i]):
                r.fail(field, f"inertia must be symmetric: entry [{i + 1},{j + 1}] is {Hm[i, j]}, "
                              f"[{j + 1},{i + 1}] is {Hm[j, i]}")
        for mode in (0, 1):
            modes = dict.fromkeys(mech.switch_symbols, mode)
            vals = _values(Hm.subs(subs).xreplace({**zero_rates, **modes}), coords, list(points))
            eig = np.linalg.eigvalsh(np.moveaxis(vals, -1, 0))[:, 0]
            bad = ~(eig > 0)
            if np.any(bad):
                k = int(np.argmax(bad))
                r.fail(field, f"inertia must be positive definite: its smallest eigenvalue is {eig[k]:.4g} "
                              f"at {where(k)} (switches = {mode})")
