"""The desired force of a run: a number or an expression of t per force component.

An expression such as ``"2 + 0.5*sin(2*t)"`` is parsed safely (``apfc.expr``: data, never
run) and refused when the Simulator is built, naming its component; an F_d(t) is also
checked finite at every output time before a run (``log(t)`` at 0, ``1/(t - 1)``).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from apfc import expr

__all__ = ["DesiredForce", "finite", "resolve"]


def finite(name, value) -> float:
    """``value`` as a finite float, or a ValueError naming ``name``."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def default_F_d(model):
    """The desired force a scenario that gives none has: the mechanism file's [start]
    F_d, else 2 N (on every component)."""
    return model.start.get("F_d", 2.0 if model.n == 1 else [2.0] * model.n)


def resolve(model, F_d):
    """(F_d as kept, desired(t) or None): a number or an expression of t for one joint;
    n of them (a list) for n joints. Expressions are refused now, by name."""
    n = model.n
    if n == 1 and not isinstance(F_d, (list, tuple)):
        F_d = [F_d]
    if not isinstance(F_d, (list, tuple)) or len(F_d) != n:
        hint = ("; separate them with ';' (F1;F2): ',' separates numbers only"
                if isinstance(F_d, str) and "," in F_d else "")
        raise ValueError(f"F_d must give {n} component{'s' if n > 1 else ''} for the {n}-joint model {model.name} "
                         f"({', '.join(model.component_names('F_d'))}), got {F_d!r}{hint}")
    names = model.component_names("F_d")
    values: list[str | float] = []  # an expression's text, or a number
    for name, v in zip(names, F_d, strict=True):
        if isinstance(v, str):
            expr.function(v, ["t"], name)
            values.append(v)
        else:
            values.append(finite(name, v))
    kept = values[0] if n == 1 else tuple(values)
    if not any(isinstance(v, str) for v in values):
        return kept, None

    def desired(t):
        return ca.vertcat(*[expr.parse(v, {"t": t}, nm) if isinstance(v, str) else v
                            for nm, v in zip(names, values, strict=True)])
    return kept, desired


class DesiredForce:
    """F_d of ``model`` as given (``kept``: a number, or a tuple for n joints, of numbers and
    expressions) and, where it has expressions, ``expression(t)`` for the closed loop."""

    def __init__(self, model, F_d):
        self.model = model
        self.kept, self.expression = resolve(model, F_d)
        if self.expression is not None:  # F_d(t) at given times, to refuse a non-finite one up front
            t_sym = ca.SX.sym("t")
            self._of_t = ca.Function("F_d_of_t", [t_sym], [self.expression(t_sym)])

    @property
    def tracks(self) -> bool:
        """Whether F_d is a function of time (some component an expression)."""
        return self.expression is not None

    def check(self, times) -> None:
        """Refuse an F_d(t) that is not finite at some of ``times``."""
        values = np.array(self._of_t.map(len(times))(times)).reshape(self.model.n, -1)
        bad = ~np.isfinite(values)
        if np.any(bad):
            i, k = (int(v[0]) for v in np.nonzero(bad))
            names = self.model.component_names("F_d")
            given = self.kept if isinstance(self.kept, tuple) else (self.kept,)
            raise ValueError(f"F_d: {names[i]} = {given[i]} is not finite at t = {times[k]:g} s "
                             f"({values[i, k]})")
