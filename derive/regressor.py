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
from dataclasses import dataclass

import sympy as sp

from derive.joint_space import JointSpace
from derive.mechanism import F, Mechanism, q, qdot


class NotLinearInParameters(ValueError):
    """(3.7) cannot be written as Phi . theta* for this mechanism."""


@dataclass(frozen=True)
class Regressor:
    """Phi (list of expressions in q, q', F, known) and theta* (in unknowns, switches)."""

    Phi: tuple[sp.Expr, ...]
    theta: tuple[sp.Expr, ...]
    names: tuple[str, ...]        # str(theta_i): how users refer to a parameter group
    identifiers: tuple[str, ...]  # the same, as Python identifiers (CSV columns, kwargs)
    switched: tuple[bool, ...]    # theta_i depends on a contact switch
    target: sp.Expr               # the right-hand side of (3.7)


def target_37(js: JointSpace) -> tuple[sp.Expr, ...]:
    """The right-hand side of (3.7), as its five parts in the order the paper writes them."""
    gain = js.H / js.Hp
    return (gain * F, -gain * js.Cp, -gain * js.Gp, js.C, js.G)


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


def extract(mech: Mechanism, js: JointSpace) -> Regressor:
    """Derive (Phi, theta*) for ``mech`` and prove the identity (3.7)."""
    unknown = set(mech.unknown) | set(mech.unknown_switches)
    parts = target_37(js)
    target = sp.Add(*parts)
    # 1-3: group products by their parameter part, in order of first appearance.
    groups: dict[sp.Expr, sp.Expr] = {}
    for part in parts:
        terms = sp.Add.make_args(sp.expand(part))
        for term in sorted(terms, key=sp.default_sort_key):
            if term == 0:
                continue
            col, par = _split(term, unknown)
            if not par.free_symbols & unknown:
                raise NotLinearInParameters(
                    f"the term {term} of (3.7) holds no unknown parameter; it belongs to "
                    f"no parameter group (is a known quantity declared unknown?)")
            groups[par] = groups.get(par, 0) + col
    cols = [(sp.cancel(c), p) for p, c in groups.items()]
    merged: list[tuple[sp.Expr, sp.Expr]] = []  # (column, parameter)
    for col, par in cols:
        for i, (mcol, mpar) in enumerate(merged):
            ratio = sp.cancel(col / mcol)
            if not ratio.free_symbols & {q, qdot, F}:
                merged[i] = (mcol, sp.factor(mpar + ratio * par))
                break
        else:
            merged.append((col, par))
    # 4: signs and names.
    Phi, theta = [], []
    for col, par in merged:
        if par == 0:
            continue
        coeff, rest = sp.factor(par).as_coeff_Mul()
        # Numeric factors move into the column so that theta is a plain parameter product.
        Phi.append(sp.cancel(col * coeff))
        theta.append(rest)
    reg = Regressor(
        Phi=tuple(Phi), theta=tuple(theta),
        names=tuple(str(t) for t in theta),
        identifiers=tuple(identifier(str(t)) for t in theta),
        switched=tuple(bool(t.free_symbols & set(mech.unknown_switches)) for t in theta),
        target=target,
    )
    verify(mech, reg)
    return reg


def verify(mech: Mechanism, reg: Regressor, points: int = 20, seed: int = 0) -> None:
    """Refuse a regressor that does not satisfy (3.7), symbolically and at random points."""
    if len(set(reg.names)) != len(reg.names):
        raise RuntimeError(f"{mech.name}: two parameter groups share a name")
    allowed = {q, qdot, F} | set(mech.known) | (set(mech.switch_symbols) - set(mech.unknown_switches))
    for name, col in zip(reg.names, reg.Phi):
        leak = col.free_symbols - allowed
        if leak:
            raise RuntimeError(f"{mech.name}: the column of {name} uses {leak}, unknown to the controller")
    resid = sp.Add(*(c * t for c, t in zip(reg.Phi, reg.theta))) - reg.target
    if sp.simplify(sp.expand(resid)) != 0:
        raise RuntimeError(f"{mech.name}: Phi . theta* differs from (3.7) by {resid}")
    rng = random.Random(seed)
    symbols = sorted(resid.free_symbols | reg.target.free_symbols, key=str)
    for _ in range(points):
        vals = {s: rng.uniform(0.3, 1.2) for s in symbols}
        lhs = sum(complex(c.evalf(subs=vals)) * complex(t.evalf(subs=vals))
                  for c, t in zip(reg.Phi, reg.theta))
        rhs = complex(reg.target.evalf(subs=vals))
        if abs(lhs - rhs) > 1e-10 * max(1.0, abs(rhs)):
            raise RuntimeError(f"{mech.name}: (3.7) fails numerically at {vals}")
