"""Sampled-data control: any law run at a fixed rate with a zero-order hold on tau.

At each sample t_k = k h the controller reads q (with optional seeded Gaussian noise of
standard deviation ``noise_q``), q' and F (noise ``noise_F``), computes tau_k and its next
state with the control step of ``apfc.step`` (the step its C code runs), saturates tau_k
to [-tau_max, tau_max], and holds tau_k until t_{k+1}; CVODES integrates the plant in
between, locating contact events as ever. In the closed loop the held torque and the
law's states are states with zero derivative, reset at each sample (two rows at t_k:
before and after the update).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from apfc.controllers.base import Controller, Gain, Signals
from apfc.controllers.pi import _nonnegative

if TYPE_CHECKING:
    from apfc.model import Model

__all__ = ["Sampled"]


class Sampled(Controller):
    """``inner`` at ``rate`` Hz with a zero-order hold, measurement noise and saturation.

    Parameters
    ----------
    inner : Controller
        The law (PI, non-adaptive or adaptive) run at each sample.
    rate : float
        Samples per second (the sample time h = 1/rate is also the output interval).
    noise_F, noise_q : float
        Standard deviations of the Gaussian noise added to the measured F and q (default 0).
    tau_max : float or None
        Saturation of every torque component (default None: none).
    seed : int
        Seed of the noise; a run's noise depends on it only.
    """

    def __init__(self, inner: Controller, rate: float, noise_F: float = 0.0, noise_q: float = 0.0,
                 tau_max: float | None = None, seed: int = 0) -> None:
        if isinstance(inner, Sampled):
            raise ValueError("a sampled controller cannot be sampled again")
        self.inner = inner
        rate = float(rate)
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate must be positive and finite (Hz), got {rate}")
        self.rate = rate
        self.noise_F, self.noise_q = _nonnegative("noise_F", noise_F), _nonnegative("noise_q", noise_q)
        if tau_max is not None:
            tau_max = float(tau_max)
            if not (math.isfinite(tau_max) and tau_max > 0):
                raise ValueError(f"tau_max must be positive and finite, got {tau_max}")
        self.tau_max = tau_max
        if (isinstance(seed, bool) or not isinstance(seed, (int, float)) or (isinstance(seed, float)
                and not math.isfinite(seed)) or int(seed) != seed or seed < 0):
            raise ValueError(f"seed must be an integer >= 0, got {seed}")
        self.seed = int(seed)

    @property
    def name(self) -> str:  # type: ignore[override]  # read-only: the inner law's name
        return self.inner.name

    @property
    def K_i(self) -> Gain:
        """The inner law's integral gain (an AttributeError where a law of one's own has none)."""
        return self.inner.K_i  # type: ignore[attr-defined]  # PI, NonAdaptive and Adaptive have one

    def held_states(self, model: Model) -> int:
        """The held torque: n states before the law's own."""
        return model.n

    def state_names(self, model: Model) -> list[str]:
        return model.component_names("tau_held") + self.inner.state_names(model)

    def initial_state(self, model: Model, int_F_err0: float | Sequence[float] = 0.0) -> np.ndarray:
        return np.concatenate([np.zeros(model.n), self.inner.initial_state(model, int_F_err0)])

    def law(self, model: Model, sig: Signals) -> tuple[ca.SX, ca.SX]:
        """Between samples: the held torque, and nothing moves in the controller."""
        return sig.xc[:model.n], ca.SX.zeros(sig.xc.numel())

    def singularities(self, model: Model, sig: Signals) -> list[tuple[str, ca.SX, ca.SX]]:
        inner = Signals(t=sig.t, q=sig.q, qdot=sig.qdot, F=sig.F, F_d=sig.F_d, xc=sig.xc[model.n:], p=sig.p, s=sig.s)
        return self.inner.singularities(model, inner)

    def describe(self) -> str:
        extra = [f"noise F {self.noise_F:g} N" if self.noise_F else "",
                 f"noise q {self.noise_q:g}" if self.noise_q else "",
                 f"|tau| <= {self.tau_max:g}" if self.tau_max else ""]
        options = ", ".join(e for e in extra if e)
        return (f"{self.inner.describe()}, sampled at {self.rate:g} Hz (zero-order hold"
                f"{', ' + options if options else ''})")
