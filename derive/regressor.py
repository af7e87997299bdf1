"""The force-control regressor of (3.7), extracted automatically.

Find Phi(q, q', F) (known functions) and theta*(p) (functions of the unknown parameters
and the contact switches) with

    Phi . theta*  ==  H H_p^-1 [F - C_p - G_p] + C + G                      (3.7)

Algorithm, the same for every mechanism:

1. expand the right-hand side into a sum of products;
2. split each product into a part free of the unknowns (a regressor factor, which may
   hold q, q', F and known parameters) and a part made only of unknowns and switches;
   a product whose unknown part also holds a state is not linear in any function of
   the parameters, and is refused by name;
3. group products with the same parameter part; then merge columns that are constant
   multiples of one another (their parameter parts add up);
4. normalise signs (parameter parts with a positive leading coefficient, READING.md
   item 4), check the identity symbolically and numerically, and name every entry after
   its parameter expression.
"""

from __future__ import annotations

import itertools
import random
from dataclasses import dataclass, replace

import numpy as np
import sympy as sp

from derive.joint_space import JointSpace
from derive.zero import is_zero
from derive.mechanism import JDOT_SYM, J_SYM, F, Mechanism, q, qdot, x, xdot


class NotLinearInParameters(ValueError):
    """(3.7) cannot be written as Phi . theta* for this mechanism."""


@dataclass(frozen=True)
class Regressor:
    """Phi (list of expressions in q, q', F, known) and theta* (in unknowns, switches)."""

    Phi: tuple[sp.Expr, ...]
    theta: tuple[sp.Expr, ...]
    Phi_opaque: tuple[sp.Expr, ...]  # the same columns written with the symbols J, Jdot
    names: tuple[str, ...]        # str(theta_i): how users refer to a parameter group
    identifiers: tuple[str, ...]  # the same, as Python identifiers (CSV columns, kwargs)
    switched: tuple[bool, ...]    # theta_i depends on a contact switch
    target: sp.Expr               # the right-hand side of (3.7)
    target_opaque: sp.Expr = sp.Integer(0)  # the same with J, J' as the symbols of Phi_opaque
    back: tuple = ()              # ((J symbol, J(q)), (J' symbol, J'(q, q'))): undoes the opaque form


def target_37(js: JointSpace) -> tuple[sp.Expr, ...]:
    """The right-hand side of (3.7), as its five parts in the order the paper writes them."""
    gain = js.H / js.Hp
    return (gain * F, -gain * js.Cp, -gain * js.Gp, js.C, js.G)


_J, _Jdot = J_SYM, JDOT_SYM


def opaque(mech: Mechanism, js: JointSpace) -> JointSpace:
    """The joint-space model with J and J' as the opaque symbols J_SYM, JDOT_SYM."""
    to_joint = {x: mech.x_of_q, xdot: _J * qdot}
    Hp_star = mech.Hp_star.xreplace(to_joint)
    return replace(js, J=_J, Jdot=_Jdot, Hp=Hp_star * _J,
                   Cp=mech.Cp_star.xreplace(to_joint) + Hp_star * _Jdot * qdot,
                   Gp=mech.Gp_star.xreplace(to_joint))


def identifier(name: str) -> str:
    """A readable Python identifier for a parameter-group name such as ``d*k/m``."""
    out = name
    for old, new in ((" ", ""), ("**", "_pow_"), ("*", "_"), ("/", "_per_"), ("-", "_minus_"),
                     ("+", "_plus_"), ("(", ""), (")", ""), (".", "p")):
        out = out.replace(old, new)
    return out if out.isidentifier() else "p_" + out


def _split(term: sp.Expr, unknown: set) -> tuple[sp.Expr, sp.Expr]:
    """term = column * parameter, the parameter part holding every unknown."""
    col, par = term.as_independent(*sorted(unknown, key=str), as_Add=False)
    if par.free_symbols & {q, qdot, F}:
        raise NotLinearInParameters(
            f"the term {term} of (3.7) is not linear in any function of the unknown "
            f"parameters: its factor {par} mixes unknowns with the state")
    return col, par


def _split_part(part: sp.Expr, unknown: set) -> list:
    """[(term, column, parameter)] for the products of one part of (3.7). The part is
    expanded; where an expanded denominator mixes unknowns with the state (an inertia
    I + M J(q)^2 over m J gives m (l^2 - a^2 cos^2 q) J), the part is expanded again over
    its factored common denominator, which splits."""
    def split(terms):
        return [(t, *_split(t, unknown)) for t in sorted(terms, key=sp.default_sort_key) if t != 0]

    try:
        return split(sp.Add.make_args(sp.expand(part)))
    except NotLinearInParameters as first:
        num, den = sp.fraction(sp.together(part))
        den = sp.factor(den)
        try:
            return split([t / den for t in sp.Add.make_args(sp.expand(num))])
        except NotLinearInParameters:
            raise first from None


def extract(mech: Mechanism, js: JointSpace) -> Regressor:
    """Derive (Phi, theta*) for ``mech``, with (3.7) proved in the opaque form (J, J' as
    symbols); ``verify`` checks the result once more (``codegen.derive`` calls it)."""
    unknown = set(mech.unknown) | set(mech.unknown_switches)
    target = sp.Add(*target_37(js))
    parts = target_37(opaque(mech, js))
    back = {_J: js.J, _Jdot: js.Jdot}
    # 1-3: group products by their parameter part, in order of first appearance.
    groups: dict[sp.Expr, sp.Expr] = {}
    f = mech.fields
    origin = (f"{f['H']} and {f['Hp_star']}", f"{f['Cp_star']} (or {f['Hp_star']})", f["Gp_star"], f["C"], f["G"])
    for part, field in zip(parts, origin):
        where = f"{mech.source or mech.name}: {field}"
        try:
            split = _split_part(part, unknown)
        except NotLinearInParameters as err:
            raise NotLinearInParameters(f"{where}: {err}") from None
        for term, col, par in split:
            if not par.free_symbols & unknown:
                raise NotLinearInParameters(
                    f"{where}: the term {term} of (3.7) holds no unknown parameter; it belongs to "
                    f"no parameter group (is a known quantity declared unknown?)")
            groups[par] = groups.get(par, 0) + col
    # Columns stay in the opaque form (J, J' as symbols) until the end: the algebra is
    # rational there, and an identity that holds for a free J holds for every J(q).
    # Known switches vary with the state like q does: a column is never "a constant
    # multiple" of another through a switch (that would divide theta* by it).
    varying = {q, qdot, F, _J, _Jdot} | (set(mech.switch_symbols) - set(mech.unknown_switches))
    merged: list[tuple[sp.Expr, sp.Expr]] = []  # (column, parameter)
    for par, col in groups.items():
        col = sp.cancel(col)
        for i, (mcol, mpar) in enumerate(merged):
            ratio = sp.cancel(col / mcol)
            if not ratio.free_symbols & varying:
                merged[i] = (mcol, sp.factor(mpar + ratio * par))
                break
        else:
            merged.append((col, par))
    merged = _merge_dependent(mech, merged, back)
    # 4: signs and names.
    opaque_cols, theta = [], []
    for col, par in merged:
        if par == 0:
            continue
        coeff, rest = sp.factor(par).as_coeff_Mul()
        # Numeric factors move into the column so that theta is a plain parameter product.
        opaque_cols.append(sp.cancel(col * coeff))
        theta.append(rest)
    resid = sp.Add(*(c * t for c, t in zip(opaque_cols, theta))) - sp.Add(*parts)
    if not _zero_for_the_jacobian(resid, back):
        raise RuntimeError(f"{mech.name}: Phi . theta* differs from (3.7) by {resid}")
    reg = Regressor(
        Phi=tuple(sp.cancel(c.xreplace(back)) for c in opaque_cols), theta=tuple(theta),
        Phi_opaque=tuple(opaque_cols),
        names=tuple(str(t) for t in theta),
        identifiers=tuple(identifier(str(t)) for t in theta),
        switched=tuple(bool(t.free_symbols & set(mech.unknown_switches)) for t in theta),
        target=target, target_opaque=sp.Add(*parts), back=tuple(back.items()),
    )
    return reg


def _column_values(mech, cols, points=40, seed=1):
    """Columns evaluated at random states, known parameters and known switch values."""
    known_sw = [sw for sw in mech.switch_symbols if sw not in mech.unknown_switches]
    syms = [q, qdot, F, *mech.known, *known_sw]
    rng = random.Random(seed)
    rows = []
    for _ in range(points):
        vals = {q: rng.uniform(-1.2, 1.2), qdot: rng.uniform(-2, 2), F: rng.uniform(-5, 5)}
        for p in mech.known:
            vals[p] = float(mech.defaults[str(p)]) * rng.uniform(0.7, 1.3)
        for sw in known_sw:
            vals[sw] = float(rng.randint(0, 1))
        rows.append([complex(sp.N(c.xreplace(vals))) for c in cols])
    return syms, rows


def _merge_dependent(mech, merged, back):
    """Merge a column that is a constant linear combination of earlier ones.

    Found by least squares on the columns evaluated at random points, the coefficients
    rationalised and the combination then proved symbolically; theta_i of the earlier
    columns absorb c_i theta_j. Refuses a dependency it cannot prove.
    """
    if len(merged) < 2:
        return merged
    _, rows = _column_values(mech, [c.xreplace(back) for c, _ in merged])
    A = np.array(rows)
    if not np.all(np.isfinite(A)):
        return merged
    kept: list[int] = []
    out = list(merged)
    for j in range(len(merged)):
        tiny = np.linalg.norm(A[:, j]) <= 1e-12 * max(1.0, float(np.max(np.linalg.norm(A, axis=0))))
        if tiny and is_zero(out[j][0].xreplace(back)):
            # e.g. J' q'^2/J where J is constant, or M J J' q' from H/H_p C_p cancelling
            # the M J J_q q'^2 of C (a configuration-dependent inertia)
            out[j] = (out[j][0], sp.Integer(0))
            continue
        if kept:
            B = A[:, kept]
            coef, *_ = np.linalg.lstsq(B, A[:, j], rcond=None)
            resid = np.linalg.norm(B @ coef - A[:, j])
            if resid <= 1e-9 * max(1.0, np.linalg.norm(A[:, j])):
                c = [sp.nsimplify(round(float(v.real), 12), rational=True) for v in coef]
                combo = sum(ci * out[i][0] for ci, i in zip(c, kept))
                if not is_zero((out[j][0] - combo).xreplace(back)):
                    raise NotLinearInParameters(
                        f"regressor column {out[j][0]} is numerically a combination of others "
                        "but the combination could not be proved; refusing to guess")
                for ci, i in zip(c, kept):
                    out[i] = (out[i][0], sp.factor(out[i][1] + ci * out[j][1]))
                out[j] = (out[j][0], sp.Integer(0))
                continue
        kept.append(j)
    return [(c, p) for c, p in out if p != 0]


def verify(mech: Mechanism, reg: Regressor, points: int = 20, seed: int = 0,
           symbolic: bool = True) -> None:
    """Refuse a regressor that does not satisfy (3.7), symbolically (unless the caller
    proved it already) and at random points."""
    if len(set(reg.names)) != len(reg.names):
        raise RuntimeError(f"{mech.name}: two parameter groups share a name")
    allowed = {q, qdot, F} | set(mech.known) | (set(mech.switch_symbols) - set(mech.unknown_switches))
    for name, col in zip(reg.names, reg.Phi):
        leak = col.free_symbols - allowed
        if leak:
            raise RuntimeError(f"{mech.name}: the column of {name} uses {leak}, unknown to the controller")
    resid = sp.Add(*(c * t for c, t in zip(reg.Phi, reg.theta))) - reg.target
    if symbolic and not is_zero(resid):
        raise RuntimeError(f"{mech.name}: Phi . theta* differs from (3.7) by {resid}")
    _check_switch_values(mech, reg)
    rng = random.Random(seed)
    symbols = sorted(resid.free_symbols | reg.target.free_symbols, key=str)
    lhs_f = sp.lambdify(symbols, sp.Add(*(c * t for c, t in zip(reg.Phi, reg.theta))), "math")
    rhs_f = sp.lambdify(symbols, reg.target, "math")
    lo, hi = mech.q_range or (-1.2, 1.2)
    switches = set(mech.switch_symbols)
    checked = 0
    for _ in range(10 * points):
        # near the defaults, on the operating range: where the mechanism is defined
        vals = {s: float(rng.randint(0, 1)) if s in switches else
                mech.defaults[str(s)] * rng.uniform(0.8, 1.2) if str(s) in mech.defaults else
                rng.uniform(lo, hi) if s == q else rng.uniform(-2.0, 2.0) for s in symbols}
        try:
            lhs, rhs = lhs_f(*vals.values()), rhs_f(*vals.values())
        except (ValueError, ZeroDivisionError, OverflowError):
            continue  # outside the domain of some function: another point
        if abs(lhs - rhs) > 1e-10 * max(1.0, abs(rhs)):
            raise RuntimeError(f"{mech.name}: (3.7) fails numerically at {vals}")
        checked += 1
        if checked == points:
            return
    raise RuntimeError(f"{mech.name}: (3.7) could be evaluated at only {checked} of {10 * points} random points")


def _zero_for_the_jacobian(expr: sp.Expr, back: dict) -> bool:
    """Zero in the opaque form (free J, J': then for every J(q)), or with J and J' put back
    (columns merged because of J's own form), or with a vanishing J' set to 0."""
    zeros = {k: v for k, v in back.items() if v == 0}  # e.g. J' = 0 for a constant J
    return is_zero(expr.xreplace(zeros)) or is_zero(expr.xreplace(back))


def _check_switch_values(mech: Mechanism, reg: Regressor) -> None:
    """Every combination of switch values in {0, 1}: each theta* entry and each column is
    finite, and (3.7) holds with the values substituted (a switch divided out of a group
    would pass the symbolic check for a free switch symbol and fail here). The identity is
    checked in the opaque form (J, J' as symbols): it then holds for every J(q)."""
    switches = mech.switch_symbols
    bad = (sp.zoo, sp.oo, -sp.oo, sp.nan)
    for values in itertools.product((0, 1), repeat=len(switches)):
        sub = dict(zip(switches, map(sp.Integer, values)))
        where = ", ".join(f"{k} = {v}" for k, v in sub.items())
        for kind, exprs in (("parameter group", reg.theta), ("regressor column of", reg.Phi)):
            for name, e in zip(reg.names, exprs):
                if sp.cancel(e.xreplace(sub)).has(*bad):
                    raise NotLinearInParameters(
                        f"{mech.source or mech.name}: {kind} {name} is not finite where {where}")
        lhs = sp.Add(*(c.xreplace(sub) * t.xreplace(sub) for c, t in zip(reg.Phi_opaque, reg.theta)))
        if not _zero_for_the_jacobian(lhs - reg.target_opaque.xreplace(sub), dict(reg.back)):
            raise RuntimeError(f"{mech.name}: Phi . theta* differs from (3.7) where {where}")
