"""PI force control (4.1): tau = K_p F~ + K_i int F~. Uses no model at all (for n joints:
tau = J^T (K_p F~ + K_i int F~), the kinematics only)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from apfc.controllers.base import Controller, Gain, GainLike, Signals, gain_of, integral, jacobian_transpose

if TYPE_CHECKING:
    from apfc.model import Model


class PI(Controller):
    """Proportional-integral force feedback; the paper's gains are K_p = 1, K_i = 10."""

    name = "pi"

    def __init__(self, K_p: GainLike = 1.0, K_i: GainLike = 10.0) -> None:
        self.K_p, self.K_i = _gain(K_p=K_p), _gain(K_i=K_i)

    def law(self, model: Model, sig: Signals) -> tuple[ca.SX, ca.SX]:
        F_err = sig.F_d - sig.F
        z = integral(model, sig)
        K_p, K_i = self.gain(model, sig, "K_p", self.K_p), self.gain(model, sig, "K_i", self.K_i)
        if model.n == 1:  # the paper's (4.1): the force error is the torque's
            return K_p * F_err + K_i * z, F_err
        # n joints: a force error in the passive coordinates is mapped to joint torques by
        # J^T (Jacobian-transpose force control); for one joint the paper uses gain 1
        return ca.mtimes(jacobian_transpose(model, sig), K_p * F_err + K_i * z), F_err

    def describe(self) -> str:
        """One line naming the law and its gains."""
        return f"PI (4.1), K_p = {shown(self.K_p)}, K_i = {shown(self.K_i)}"

    def tunable(self, model: Model) -> dict[str, np.ndarray]:
        return {"K_p": _values(model, "K_p", self.K_p), "K_i": _values(model, "K_i", self.K_i)}


def _positive(**kw: Any) -> float:
    (name, value), = kw.items()
    value = float(value)
    if not (value > 0 and math.isfinite(value)):
        raise ValueError(f"{name} must be positive and finite, got {value}")
    return value


def _nonnegative(name: str, value: Any) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be >= 0 and finite, got {value}")
    return value


def _gain(**kw: Any) -> Gain:
    """A positive gain, or (for n joints) a diagonal one: a tuple of positive gains."""
    (name, value), = kw.items()
    if isinstance(value, (list, tuple)):
        if not value:
            raise ValueError(f"{name} must be positive, got {value}")
        return tuple(_positive(**{f"{name}[{i + 1}]": v}) for i, v in enumerate(value))
    return _positive(**kw)


def _values(model: Model, name: str, value: Gain) -> np.ndarray:
    """A gain as the closed loop's parameter holds it: n numbers (the diagonal; a number on
    each), so that a run may give either."""
    values = np.atleast_1d(np.array(gain_of(model, name, value), dtype=float)).ravel()
    return np.repeat(values, model.n) if len(values) == 1 else values


def shown(value: Gain) -> str:
    return f"{value:g}" if not isinstance(value, tuple) else "diag(" + ", ".join(f"{v:g}" for v in value) + ")"
