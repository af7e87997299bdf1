"""The numbers of a one-joint mechanism file checked on its operating range, at the
defaults: x(q) and J defined, x(q) monotonic, the inertias positive, no fractional power of
a negative number. Each failure is one line naming the file's field, through the reader's
``fail`` (``r``, a ``derive.mechfile._Reader``); the n-joint form's checks are
``derive.multifile.check_numbers``.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from derive.mechanism import Mechanism, q, qdot, x, xdot


def check_numbers(r, mech: Mechanism) -> None:
    """J != 0, x(q) monotonic and inertias > 0 on the operating range, and no fractional
    power of a negative number, at the defaults."""
    lo, hi = mech.q_range or (-np.pi, np.pi)
    qs = np.linspace(lo, hi, 2001)
    subs = {p: mech.defaults[str(p)] for p in mech.parameters}
    check_powers(r, mech, qs, subs)
    with np.errstate(all="ignore"):
        xs = np.broadcast_to(sp.lambdify(q, mech.x_of_q.subs(subs), "numpy")(qs), qs.shape)
        J = np.broadcast_to(sp.lambdify(q, sp.diff(mech.x_of_q, q).subs(subs), "numpy")(qs), qs.shape)
    for name, vals in (("x(q)", xs), ("J = dx/dq", J)):
        bad = ~np.isfinite(vals)  # NaN would pass every check below vacuously
        if np.any(bad):
            r.fail("kinematics.x", f"{name} is not defined at q = {qs[np.argmax(bad)]:.4g}, inside the "
                                   f"operating range {[float(lo), float(hi)]} (at the defaults)")
    if mech.q_range is not None:
        sign = np.sign(J)
        if np.any(sign != sign[0]) and sign[0] != 0 and np.any(sign * sign[0] < 0):
            i = int(np.nonzero(sign * sign[0] < 0)[0][0])
            r.fail("kinematics.x", f"x(q) is not monotonic on q_range {list(mech.q_range)}: "
                                   f"J = dx/dq changes sign near q = {qs[i]:.4g}")
        small = np.abs(J) <= 1e-9 * max(1.0, float(np.max(np.abs(J))))
        if np.any(small):
            r.fail("kinematics.x", f"J = dx/dq vanishes inside q_range {list(mech.q_range)}, "
                                   f"near q = {qs[int(np.nonzero(small)[0][0])]:.4g}")
    for field, expr, coord, rate, pts in ((mech.fields["H"], mech.H, q, qdot, qs),
                                          (mech.fields["Hp_star"], mech.Hp_star, x, xdot, xs)):
        f = sp.lambdify((coord, rate) + mech.switch_symbols, expr.subs(subs), "numpy")
        for modes in ([0.0] * len(mech.switches), [1.0] * len(mech.switches)):
            vals = np.broadcast_to(f(pts, 0.0, *modes), pts.shape)
            if not np.all(vals > 0):
                i = int(np.nonzero(~(vals > 0))[0][0])
                r.fail(field, f"inertia must be positive: {expr} = {vals[i]:.4g} at {coord} = {pts[i]:.4g}")


def check_powers(r, mech: Mechanism, qs, subs) -> None:
    """A fractional power (or sqrt) of a base that is negative somewhere on the
    operating range, at the defaults and rates in [-2, 2], is refused by field: it has
    no real value there (a spring written (x - L)**1.5 where max(x - L, 0)**1.5 is meant)."""
    x_q = mech.x_of_q.subs(subs)
    rates = np.linspace(-2.0, 2.0, 5)
    for attr, field in mech.fields.items():
        expr = getattr(mech, attr).xreplace({xdot: sp.Symbol("_v")})
        for pw in sp.preorder_traversal(expr):
            if not (isinstance(pw, sp.Pow) and not pw.exp.is_integer and pw.base.free_symbols):
                continue
            if pw.base.is_nonnegative:
                continue
            base = pw.base.subs(subs).xreplace({x: x_q})
            syms = (q, qdot, sp.Symbol("_v")) + mech.switch_symbols
            f = sp.lambdify(syms, base, "numpy")
            for v in rates:
                for mode in (0.0, 1.0):
                    with np.errstate(all="ignore"):
                        vals = np.broadcast_to(f(qs, v, v, *([mode] * len(mech.switches))), qs.shape)
                    if np.any(vals < 0):
                        shown = r.short(str(pw.base).replace("_v", "xdot"), 60)
                        exp = f"{float(pw.exp):g}" if pw.exp.is_number else f"({pw.exp})"
                        r.fail(field, f"{r.short(str(pw).replace('_v', 'xdot'), 60)} takes a fractional "
                                      f"power of {shown}, negative on the operating range (at q = "
                                      f"{qs[np.argmax(vals < 0)]:.4g}, at the defaults); write "
                                      f"max({shown}, 0)**{exp} if that is meant")
