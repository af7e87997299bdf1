"""What every force controller provides to the closed loop.

All controllers here integrate the force error, ``z = int_0^t F~``, with
``F~ = F_d - F``; adaptive ones carry more states. A controller's torque must be affine
in the measured force F (the closed loop solves the force/torque loop exactly).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from apfc.model import Model

Gain = float | tuple[float, ...]
"""A gain as a law holds it: a number, or (n joints) the diagonal, one number a component."""
GainLike = float | Sequence[float]
"""A gain as a law's constructor takes it: a number, or n of them (the diagonal)."""


@dataclass
class Signals:
    """The symbols a control law reads (CasADi SX; q, qdot, F and F_d have n entries).

    ``Controller.law(model, sig)`` returns its torque and its states' rates as expressions
    of these::

        def law(self, model, sig):                       # examples/own_law.py's explicit force law
            G = model.joint_space(sig).G                 # the robot's gravity, by name
            F_err = sig.F_d - sig.F
            push = sig.F + 3.0 * F_err + 2.0 * integral(model, sig)
            tau = G + ca.mtimes(jacobian_transpose(model, sig), push) - 150.0 * sig.qdot
            return tau, F_err                            # the rate of int F~ is F~
    """

    t: ca.SX
    """Time (a law may read it; F_d may depend on it)."""
    q: ca.SX
    """The joint coordinates (n)."""
    qdot: ca.SX
    """The joint rates (n)."""
    F: ca.SX
    """The measured force (n): the torque must be affine in it (``apfc.controllers.checked``)."""
    F_d: ca.SX
    """The desired force (n)."""
    xc: ca.SX
    """The law's states: the first n are z = int F~ (:func:`integral`), then the law's own."""
    p: ca.SX | ca.DM
    """The true plant parameters, in ``model.parameters`` order (only a benchmark law such as
    the non-adaptive one should read them: a law for hardware does not know them); numbers
    (a DM) in a control step, whose parameters are fixed."""
    s: ca.SX
    """The contact switches (1 where a guard holds; a benchmark law's, as ``p``)."""
    gains: dict[str, ca.SX] | None = None
    """{name: SX}: the gains the closed loop made parameters (``Controller.tunable``), else None."""


class Controller:
    """Base class: subclasses define ``name``, ``law`` and optionally more states."""

    name = "controller"

    def state_names(self, model: Model) -> list[str]:
        """Names of the controller states; the first n are always int F~ (one per force
        component: ``int_F_err`` for one joint, ``int_F_err1``, ... for n)."""
        return model.component_names("int_F_err")

    def initial_state(self, model: Model, int_F_err0: float | Sequence[float] = 0.0) -> np.ndarray:
        """Initial controller states (``int_F_err0``: a number, or n of them)."""
        x0 = np.zeros(len(self.state_names(model)))
        x0[:model.n] = int_F_err0
        return x0

    def law(self, model: Model, sig: Signals) -> tuple[ca.SX, ca.SX]:
        """Return (tau, d(xc)/dt) as CasADi expressions."""
        raise NotImplementedError

    def advance(self, model: Model, xc: ca.SX, xc_dot: ca.SX, h: ca.SX) -> ca.SX:
        """The discrete update of the law's states over a sample time h (forward Euler)."""
        return xc + h * xc_dot

    def lyapunov(self, model: Model, sig: Signals) -> ca.SX | None:
        """The controller's Lyapunov function V, or None where it has none."""
        return None

    def held_states(self, model: Model) -> int:
        """States of the closed loop before the law's own (a sampled law's held torque)."""
        return 0

    def singularities(self, model: Model, sig: Signals) -> list[tuple[str, ca.SX, ca.SX]]:
        """(description, value, scale): the law is undefined where value/scale -> 0."""
        return []

    def describe(self) -> str:
        """One line naming the law and its gains."""
        return self.name

    def tunable(self, model: Model) -> dict[str, np.ndarray]:
        """The gains a Simulator built with ``tunable=True`` makes parameters of its
        compiled functions, so that ``Simulator.run(gains=...)`` changes them without a
        rebuild: {name: values now} (a law of your own: none, unless it says so here and
        reads each through ``gain``)."""
        return {}

    def gain(self, model: Model, sig: Signals, name: str, value: Gain) -> float | ca.SX | ca.DM:
        """The gain ``name`` as the law reads it: the closed loop's parameter where it made
        one (``sig.gains``), else ``value`` (a number, or a diagonal as n numbers)."""
        if sig.gains and name in sig.gains:
            return sig.gains[name]
        return gain_of(model, name, value)


def gain_of(model: Model, name: str, value: Gain) -> float | ca.DM:
    """``value`` for the closed loop: the number, or the diagonal as a column of n."""
    if not isinstance(value, tuple):
        return value
    if len(value) != model.n:
        raise ValueError(f"{name} has {len(value)} entries for the {model.n} force components of {model.name}")
    return ca.DM(value)


def integral(model: Model, sig: Signals) -> ca.SX:
    """z = int_0^t F~, the first n entries of the law's states ``sig.xc`` (F~ = F_d - F).

    Example: a PI force law's torque, ``tau = ca.mtimes(jacobian_transpose(model, sig),
    sig.F_d + K_p * (sig.F_d - sig.F) + K_i * integral(model, sig))``.
    """
    return sig.xc[:model.n]


def jacobian_transpose(model: Model, sig: Signals) -> ca.SX:
    """J^T (J for one joint): it maps a force at the passive mechanism to joint torques.

    Example: the torque that presses with the desired force, ``ca.mtimes(jacobian_transpose(
    model, sig), sig.F_d)`` (``model.joint_space(sig).J.T`` for n joints, the same).
    """
    return model.joint_space(sig).J.T


def jacobian_singularity(model: Model, sig: Signals) -> list[tuple[str, ca.SX, ca.SX]]:
    """Phi and Psi divide by J (by det J for n joints): the law is undefined where J is
    singular. For n joints |det J| is judged against the product of J's row norms (an
    upper bound, Hadamard's), so the ratio is 1 for orthogonal rows and 0 at a
    singularity (an outstretched arm)."""
    J = model.joint_space(sig).J
    if model.n == 1:
        J_q = ca.jacobian(J, sig.q)
        return [("the Jacobian J (Phi and Psi divide by it)", J, ca.sqrt(J**2 + J_q**2))]
    rows = [ca.norm_2(J[i, :]) for i in range(model.n)]
    scale = rows[0]
    for r in rows[1:]:
        scale = scale * r
    return [("the Jacobian J (det J = 0: a singular configuration; Phi and Psi divide by det J)",
             ca.det(J), scale)]


def import_law(spec: str) -> type[Controller]:
    """The Controller subclass named ``MODULE:CLASS`` (``mylaws:Impedance``): MODULE is
    imported, which runs its code, from the working folder or the Python path. For the
    command line's ``--controller``; unlike a mechanism file, this is code you chose to run.
    Every failure is a ValueError of one line naming the spec; the class returned is the
    law ``checked`` (``apfc.controllers.checked``): every failure of its methods, its
    constructor included, is one line naming it and the method."""
    import importlib
    import os
    import sys

    module, sep, name = spec.partition(":")
    if not (sep and name.isidentifier() and all(part.isidentifier() for part in module.split("."))):
        raise ValueError(f"controller {spec!r}: expected pi, nonadaptive, adaptive or MODULE:CLASS "
                         "(a Controller subclass in an importable module)")
    cwd = os.getcwd()
    added = cwd not in sys.path
    if added:
        sys.path.insert(0, cwd)
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as err:
        raise ValueError(f"controller {spec!r}: no module named {err.name!r} (in the working folder or on the "
                         "Python path)") from None
    except (Exception, SystemExit) as err:  # noqa: BLE001 - the module's own failure, in one line
        raise ValueError(f"controller {spec!r}: importing {module} failed: {type(err).__name__}: {err}") from None
    finally:
        if added:
            sys.path.remove(cwd)
    cls = getattr(mod, name, None)
    if cls is None:
        raise ValueError(f"controller {spec!r}: {module} has no {name!r}")
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ValueError(f"controller {spec!r}: {module}.{name} is not a subclass of apfc.Controller")
    from apfc.controllers.checked import checked

    return checked(cls)


def call_law(controller: Controller, model: Model, sig: Signals) -> tuple[ca.SX, ca.SX]:
    """``controller.law(model, sig)`` as the closed loop and the control step call it:
    (tau, the rates of the law's states), checked to be a pair of the right sizes. A law
    of one's own that raises, or returns something else, is a ValueError of one line
    naming the law (the traceback is the law's to see, by calling it in Python); a
    ValueError a law raises itself (its settings refused: K_i of the wrong size) passes
    as it is."""
    name = getattr(controller, "name", type(controller).__name__)
    try:
        out: object = controller.law(model, sig)  # a law of one's own may return anything
    except ValueError:  # a law's own refusal of its settings (K_i of the wrong size): its message as it is
        raise
    except Exception as err:  # noqa: BLE001 - the law's own failure, in one line
        text = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise ValueError(f"controller {name!r}: its law(model, sig) raised {type(err).__name__}"
                         + (f": {text[:200]}" if text else "")) from None
    if not (isinstance(out, (tuple, list)) and len(out) == 2):
        raise ValueError(f"controller {name!r}: law(model, sig) must return (tau, rates of its states), "
                         f"got {type(out).__name__}")
    tau, rates = out
    n, k = model.n, len(controller.state_names(model))
    try:
        tau, rates = (ca.vertcat(*v) if isinstance(v, (list, tuple)) else v for v in (tau, rates))
        tau, rates = ca.SX(tau), ca.SX(rates) if k else ca.SX(0, 1)
    except (NotImplementedError, TypeError, RuntimeError):
        raise ValueError(f"controller {name!r}: law(model, sig) must return CasADi expressions (or numbers) "
                         "of the signals") from None
    if tau.numel() != n or rates.numel() != k:
        raise ValueError(f"controller {name!r}: law(model, sig) returned a torque of {tau.numel()} and rates of "
                         f"{rates.numel()} entries; {model.name} needs {n} and the law's states "
                         f"({', '.join(controller.state_names(model))}) {k}")
    from apfc.controllers.checked import free_symbols

    foreign = free_symbols(ca.vertcat(tau, rates), sig)
    if foreign:
        raise ValueError(f"controller {name!r}: law(model, sig) returned an expression of the symbol {foreign[0]!r}, "
                         "which is none of the signals (t, q, qdot, F, F_d, xc, p, s, gains): a constant is a number, "
                         "not a symbol")
    return tau, rates
