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

import random
from dataclasses import dataclass, replace

import numpy as np
import sympy as sp

from derive.joint_space import JointSpace
from derive.mechanism import J_SYM, JDOT_SYM, MAX_PRODUCTS, MAX_TERMS, F, Mechanism, expanded_terms, q, qdot, x, xdot
from derive.zero import is_zero


class NotLinearInParameters(ValueError):
    """(3.7) cannot be written as Phi . theta* for this mechanism."""


class TooLarge(ValueError):
    """(3.7) for this mechanism would take too long to derive; the message names the limit."""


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


STATE = (q, qdot, F)


def _split(term: sp.Expr, unknown: set, state=STATE) -> tuple[sp.Expr, sp.Expr]:
    """term = column * parameter, the parameter part holding every unknown."""
    col, par = term.as_independent(*sorted(unknown, key=str), as_Add=False)
    if par.free_symbols & set(state):
        raise NotLinearInParameters(
            f"the term {term} of (3.7) is not linear in any function of the unknown "
            f"parameters: its factor {par} mixes unknowns with the state")
    return col, par


def _split_part(part: sp.Expr, unknown: set, state=STATE) -> list:
    """[(term, column, parameter)] for the products of one part of (3.7). The part is
    expanded; where an expanded denominator mixes unknowns with the state (an inertia
    I + M J(q)^2 over m J gives m (l^2 - a^2 cos^2 q) J), the part is expanded again over
    its factored common denominator, which splits."""
    def split(terms):
        return [(t, *_split(t, unknown, state)) for t in sorted(terms, key=sp.default_sort_key) if t != 0]

    def expand(e):  # measured before it is expanded: the expansion is what takes minutes
        if expanded_terms(e) > MAX_TERMS:
            raise TooLarge(f"expands in joint space into more than {MAX_TERMS} products (the limit); "
                           "write it in a simpler form")
        return sp.expand(e)

    try:
        return split(sp.Add.make_args(expand(part)))
    except NotLinearInParameters as first:
        num, den = sp.fraction(sp.together(part))
        den = sp.factor(den)
        try:
            return split([t / den for t in sp.Add.make_args(expand(num))])
        except NotLinearInParameters:
            raise first from None


@dataclass(frozen=True)
class Space:
    """What a regressor's columns depend on, for the extraction: the state symbols with
    the ranges random points are drawn from, the opaque symbols that vary with the state
    (J, J') and how to put them back, the known parameters and switches."""

    states: tuple          # ((symbol, low, high), ...), drawn in this order
    opaque: tuple          # symbols standing for functions of the state
    back: dict             # opaque symbol -> its expression in the state
    known: tuple           # known parameters
    known_switches: tuple  # switches the controller measures
    defaults: dict         # parameter name -> value

    @property
    def varying(self) -> set:
        """Symbols that vary along a trajectory: a column is never "a constant multiple"
        of another through them (a known switch included: that would divide theta* by it)."""
        return {s for s, _, _ in self.states} | set(self.opaque) | set(self.known_switches)


def group_columns(parts, origin, unknown: set, space: Space, where: str) -> list:
    """Steps 1-3 and 4's signs for (3.7) written per component: ``parts`` are tuples of
    the n components of each part of the right-hand side, ``origin`` the file field each
    comes from. Returns [(column (tuple of n), parameter group)] with constant numeric
    factors moved into the columns."""
    n = len(parts[0])
    state = tuple(s for s, _, _ in space.states) + tuple(space.opaque)
    groups: dict[sp.Expr, list] = {}
    for part, field in zip(parts, origin, strict=True):
        for i, component in enumerate(part):
            here = f"{where}: {field}" + (f" (component {i + 1})" if n > 1 else "")
            try:
                split = _split_part(component, unknown, state)
            except (NotLinearInParameters, TooLarge) as err:
                raise type(err)(f"{here}: {err}") from None
            for term, col, par in split:
                if not par.free_symbols & unknown:
                    raise NotLinearInParameters(
                        f"{here}: the term {term} of (3.7) holds no unknown parameter; it belongs to "
                        f"no parameter group (is a known quantity declared unknown?)")
                groups.setdefault(par, [sp.Integer(0)] * n)[i] += col
            if len(groups) > MAX_PRODUCTS:  # each is factored below, and each would be an estimate
                raise TooLarge(f"{here}: (3.7) holds more than {MAX_PRODUCTS} distinct products of unknown "
                               "parameters (the limit); write the mechanism in a simpler form")
    # Columns stay in the opaque form (J, J' as symbols) until the end: the algebra is
    # rational there, and an identity that holds for a free J holds for every J(q).
    varying = space.varying
    merged: list[tuple[tuple, sp.Expr]] = []  # (column, parameter)
    probe = _Probe(groups.values(), varying)
    for par, given in groups.items():
        col = tuple(sp.cancel(c) for c in given)
        for i, (mcol, mpar) in enumerate(merged):
            if not probe.maybe_proportional(col, mcol):
                continue
            ratio = _ratio(col, mcol)
            if ratio is not None and not ratio.free_symbols & varying:
                merged[i] = (mcol, mpar + ratio * par)  # factored once, below: each merge factoring was quadratic
                break
        else:
            merged.append((col, par))
    merged = _merge_dependent(space, merged)
    out = []
    for col, unfactored in merged:
        par = sp.factor(unfactored)
        if par == 0:
            continue
        coeff, rest = par.as_coeff_Mul()
        # Numeric factors move into the column so that theta is a plain parameter product.
        out.append((tuple(sp.cancel(c * coeff) for c in col), rest))
    return out


class _Probe:
    """A fast numeric pre-test for "col is a constant multiple of mcol": the columns at
    two points that share every parameter and differ in everything that varies. A pair
    whose ratio differs between the points, or between components, is not proportional;
    any other pair (or one that cannot be evaluated) goes to the exact test."""

    def __init__(self, columns, varying, seed: int = 3):
        symbols = sorted(set().union(*(e.free_symbols for col in columns for e in col)), key=str)
        rng = random.Random(seed)
        fixed = {s: sp.Float(rng.uniform(0.5, 1.5), 20) for s in symbols}
        self.points = [{s: sp.Float(rng.uniform(0.3, 1.7), 20) if s in varying else v for s, v in fixed.items()}
                       for _ in range(2)]
        self.cache: dict = {}

    def values(self, col):
        key = col
        if key not in self.cache:
            try:
                self.cache[key] = np.array([[complex(sp.N(e.xreplace(pt), 20)) for e in col]
                                            for pt in self.points])
            except (TypeError, ValueError, ZeroDivisionError):
                self.cache[key] = None
        return self.cache[key]

    def maybe_proportional(self, col, mcol) -> bool:
        a, b = self.values(col), self.values(mcol)
        if a is None or b is None or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            return True
        nz = np.abs(b) > 1e-12 * max(1.0, float(np.max(np.abs(b))))
        if np.any(np.abs(a[~nz]) > 1e-9 * max(1.0, float(np.max(np.abs(a))))):
            return False  # col is nonzero where mcol vanishes
        if not np.any(nz):
            return True
        r = a[nz] / b[nz]
        return bool(np.all(np.abs(r - r[0]) <= 1e-8 * max(1.0, float(np.max(np.abs(r))))))


def _ratio(col: tuple, mcol: tuple):
    """c with col == c * mcol in every component, or None (c may still depend on the state)."""
    k = next((i for i, c in enumerate(mcol) if c != 0), None)
    if k is None:
        return None
    ratio = sp.cancel(col[k] / mcol[k])
    if any(sp.cancel(a - ratio * b) != 0 for i, (a, b) in enumerate(zip(col, mcol, strict=True)) if i != k):
        return None
    return ratio


def space_of(mech: Mechanism, back: dict) -> Space:
    """The one-joint mechanism's :class:`Space`."""
    known_sw = tuple(sw for sw in mech.switch_symbols if sw not in mech.unknown_switches)
    lo, hi = mech.q_range or (-1.2, 1.2)  # where the mechanism works (its defaults' scale), as multi.derive
    return Space(states=((q, lo, hi), (qdot, -2.0, 2.0), (F, -5.0, 5.0)), opaque=(_J, _Jdot),
                 back=back, known=mech.known, known_switches=known_sw, defaults=mech.defaults)


def extract(mech: Mechanism, js: JointSpace) -> Regressor:
    """Derive (Phi, theta*) for ``mech``, with (3.7) proved in the opaque form (J, J' as
    symbols); ``verify`` checks the result once more (``codegen.derive`` calls it)."""
    unknown = set(mech.unknown) | set(mech.unknown_switches)
    target = sp.Add(*target_37(js))
    parts = target_37(opaque(mech, js))
    back = {_J: js.J, _Jdot: js.Jdot}
    f = mech.fields
    origin = (f"{f['H']} and {f['Hp_star']}", f"{f['Cp_star']} (or {f['Hp_star']})", f["Gp_star"], f["C"], f["G"])
    columns = group_columns([(p,) for p in parts], origin, unknown, space_of(mech, back), mech.source or mech.name)
    opaque_cols = [c for (c,), _ in columns]
    theta = [t for _, t in columns]
    resid = sp.Add(*(c * t for c, t in zip(opaque_cols, theta, strict=True))) - sp.Add(*parts)
    if not zero_for_the_jacobian(resid, back):
        raise RuntimeError(f"{mech.name}: Phi . theta* differs from (3.7) by {resid}")
    return Regressor(
        Phi=tuple(sp.cancel(c.xreplace(back)) for c in opaque_cols), theta=tuple(theta),
        Phi_opaque=tuple(opaque_cols),
        names=tuple(str(t) for t in theta),
        identifiers=tuple(identifier(str(t)) for t in theta),
        switched=tuple(bool(t.free_symbols & set(mech.unknown_switches)) for t in theta),
        target=target, target_opaque=sp.Add(*parts), back=tuple(back.items()),
    )


def _column_values(space: Space, cols, points=40, seed=1):
    """Rows of the columns' components evaluated at random states, known parameters and
    known switch values (n rows per point for columns of n components)."""
    rng = random.Random(seed)
    draws = []
    for _ in range(points):
        vals = {s: rng.uniform(lo, hi) for s, lo, hi in space.states}
        for p in space.known:
            vals[p] = float(space.defaults[str(p)]) * rng.uniform(0.7, 1.3)
        for sw in space.known_switches:
            vals[sw] = float(rng.randint(0, 1))
        draws.append(vals)
    symbols = list(draws[0])
    # complex arithmetic: a root of a negative number is a value here, not a failure
    args = [np.array([d[s] for d in draws], dtype=complex) for s in symbols]
    n = len(cols[0])
    values = np.empty((points, n, len(cols)), dtype=complex)
    with np.errstate(all="ignore"):
        for j, col in enumerate(cols):
            f = sp.lambdify(symbols, list(col), "numpy")
            try:
                out = f(*args)
            except TypeError:  # a function numpy has for real numbers only (atan2)
                out = [[complex(sp.N(e.xreplace(d))) for d in draws] for e in col]
            for i, v in enumerate(out):
                values[:, i, j] = np.broadcast_to(v, (points,))
    return values.reshape(points * n, len(cols))


def _merge_dependent(space: Space, merged):
    """Merge a column that is a constant linear combination of earlier ones.

    Found by least squares on the columns evaluated at random points, the coefficients
    rationalised and the combination then proved symbolically; theta_i of the earlier
    columns absorb c_i theta_j. Refuses a dependency it cannot prove. Every test is
    relative to the columns' sizes (each column scaled to norm 1 for the least squares):
    the decisions do not depend on the scale of the defaults (a file in micrometres).
    """
    if len(merged) < 2:
        return merged
    back = space.back
    A = np.array(_column_values(space, [tuple(e.xreplace(back) for e in c) for c, _ in merged]))
    if not np.all(np.isfinite(A)):
        return merged
    norms = np.linalg.norm(A, axis=0)
    unit = A / np.where(norms > 0, norms, 1.0)  # each column of norm 1 (or 0)
    kept: list[int] = []
    out = list(merged)
    zero = lambda col: all(is_zero(e.xreplace(back)) for e in col)  # noqa: E731
    for j in range(len(merged)):
        tiny = norms[j] <= 1e-12 * float(np.max(norms))
        if tiny and zero(out[j][0]):
            # e.g. J' q'^2/J where J is constant, or M J J' q' from H/H_p C_p cancelling
            # the M J J_q q'^2 of C (a configuration-dependent inertia)
            out[j] = (out[j][0], sp.Integer(0))
            continue
        if norms[j] == 0:
            q_lo, q_hi = space.states[0][1:]
            raise NotLinearInParameters(
                f"regressor column {_shown(out[j][0])} vanishes at every random point (q in [{q_lo:g}, "
                f"{q_hi:g}], known parameters near their defaults) but not identically; give the range "
                "where the mechanism works as kinematics.q_range (points are drawn there)")
        if kept:
            coef, *_ = np.linalg.lstsq(unit[:, kept], unit[:, j], rcond=None)
            resid = np.linalg.norm(unit[:, kept] @ coef - unit[:, j])
            if resid <= 1e-9:
                coef = coef * norms[j] / norms[kept]  # the combination of the columns themselves
                c = [sp.nsimplify(round(float(v.real), 12), rational=True) for v in coef]
                combo = [sum(ci * out[i][0][k] for ci, i in zip(c, kept, strict=True)) for k in range(len(out[j][0]))]
                if not zero(tuple(a - b for a, b in zip(out[j][0], combo, strict=True))):
                    raise NotLinearInParameters(
                        f"regressor column {_shown(out[j][0])} is numerically a combination of others "
                        "but the combination could not be proved; refusing to guess")
                for ci, i in zip(c, kept, strict=True):
                    out[i] = (out[i][0], sp.factor(out[i][1] + ci * out[j][1]))
                out[j] = (out[j][0], sp.Integer(0))
                continue
        kept.append(j)
    return [(c, p) for c, p in out if p != 0]


def _shown(col: tuple):
    return col[0] if len(col) == 1 else list(col)


def zero_for_the_jacobian(expr: sp.Expr, back: dict) -> bool:
    """Zero in the opaque form (free J, J': then for every J(q)), or with J and J' put back
    (columns merged because of J's own form), or with a vanishing J' set to 0."""
    zeros = {k: v for k, v in back.items() if v == 0}  # e.g. J' = 0 for a constant J
    return is_zero(expr.xreplace(zeros)) or is_zero(expr.xreplace(back))
