"""What a law of one's own is held to: every method's failure one line, and a torque that
the closed loop can solve exactly.

A Controller subclass of a user's (``--controller MODULE:CLASS``) runs inside apfc at
many places: its constructor, ``law``, ``state_names``, ``initial_state``, ``lyapunov``,
``tunable``, ``advance``, ``singularities``, ``describe``. ``checked(cls)`` is a subclass
of it whose every such method, raising (``sys.exit`` included), returning the wrong type
or shape or an expression of a symbol that is none of the signals, is a ``LawError`` of
one line naming the class and the method. ``switches_on`` finds the operations of a
torque expression that switch on the measured force F: the closed loop (``apfc.
closed_loop``) refuses such a torque, whose Jacobian in F is zero almost everywhere and
which an affinity test of the Jacobian alone would pass.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from apfc.model import Model

# What the checks below are handed: the law's own return values, anything at all (``out``),
# and the arguments apfc called the method with. ``sig`` is an apfc.controllers.Signals,
# written Any here: the module that defines it imports this one.
Law = Any

__all__ = ["LawError", "METHODS", "checked", "free_symbols", "switches_on"]

METHODS = ("law", "state_names", "initial_state", "lyapunov", "tunable", "advance", "singularities", "describe")
NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.]{0,99}")  # a state's name: a CSV column of its own


class LawError(ValueError):
    """A law of one's own failed or returned what apfc cannot use (one line)."""


def _text(err: BaseException) -> str:
    if isinstance(err, SystemExit):
        return f"SystemExit({err.code!r}): a law may not end the program"
    lines = str(err).strip().splitlines()
    return f"{type(err).__name__}: {lines[0][:200]}" if lines else type(err).__name__


def checked(cls: type[Law]) -> type[Law]:
    """A subclass of the law ``cls`` whose methods' failures are one line (``LawError``)."""
    if cls.__dict__.get("_apfc_checked"):
        return cls
    label = f"controller {cls.__module__}:{cls.__qualname__}"

    def init(self: Law, *args: Any, **kwargs: Any) -> None:
        try:
            cls.__init__(self, *args, **kwargs)
        except LawError:
            raise
        except (Exception, SystemExit) as err:  # noqa: BLE001 - the law's own failure, in one line
            raise LawError(f"{label}: its __init__ raised {_text(err)}") from None
        if not isinstance(getattr(self, "name", None), str) or not self.name.strip():
            raise LawError(f"{label}: its __init__ left name = {getattr(self, 'name', None)!r}; a law's name is a "
                           "non-empty string")

    namespace = {"_apfc_checked": True, "__init__": init, "__module__": cls.__module__,
                 "__qualname__": cls.__qualname__, "__doc__": cls.__doc__}
    for method in METHODS:
        namespace[method] = _method(cls, method, label)
    return type(cls.__name__, (cls,), namespace)


def _method(cls: type[Law], method: str, label: str) -> Callable[..., Any]:
    inner = getattr(cls, method)
    check = _CHECKS[method]

    @functools.wraps(inner)
    def call(self: Law, *args: Any, **kwargs: Any) -> Any:
        try:
            out = inner(self, *args, **kwargs)
        except LawError:
            raise
        except (Exception, SystemExit) as err:  # noqa: BLE001 - the law's own failure, in one line
            raise LawError(f"{label}: its {method}(...) raised {_text(err)}") from None
        problem = check(self, out, *args)
        if problem:
            raise LawError(f"{label}: its {method}(...) {problem}")
        return out

    return call


# -- what each method must return (None: it does; else what is wrong, in words) -----------------

def _law(self: Law, out: object, model: Model | None = None, sig: Any = None) -> str | None:
    if not (isinstance(out, (tuple, list)) and len(out) == 2):
        return f"must return (tau, rates of its states), got {type(out).__name__}"
    return None  # sizes and symbols: apfc.controllers.base.call_law, which sees the signals


def _state_names(self: Law, out: object, model: Model | None = None) -> str | None:
    if not isinstance(out, (list, tuple)) or not all(isinstance(n, str) for n in out):
        return f"must return a list of names (strings), got {_short(out)}"
    bad = [n for n in out if not NAME.fullmatch(n)]
    if bad:
        return f"returned the name {bad[0][:40]!r}: a state's name is letters, digits, '_' or '.' (a CSV column)"
    if len(set(out)) != len(out):
        return f"returned a name twice: {min(n for n in set(out) if list(out).count(n) > 1)!r}"
    if model is not None:
        if len(out) < model.n:
            return (f"returned {len(out)} names; the first {model.n} are int F~'s "
                    f"({', '.join(model.component_names('int_F_err'))})")
        taken = {name for labels in model.state_labels() for name in labels}
        clash = [n for n in out if n in taken]
        if clash:
            return f"returned {clash[0]!r}, the name of a state of {model.name}"
    return None


def _initial_state(self: Law, out: object, model: Model | None = None, *args: Any) -> str | None:
    try:
        values = np.asarray(out, dtype=float)
    except (TypeError, ValueError):
        return f"must return numbers, got {_short(out)}"
    if model is not None:
        size = len(self.state_names(model))
        if values.shape not in ((size,), (size, 1)):
            return f"returned shape {values.shape}; the law's {size} states need {size} numbers"
    if not np.all(np.isfinite(values)):
        return "returned a value that is not finite"
    return None


def _lyapunov(self: Law, out: object, model: Model | None = None, sig: Any = None) -> str | None:
    if out is None:
        return None
    if isinstance(out, (int, float)) and not isinstance(out, bool):
        return None
    if not isinstance(out, (ca.SX, ca.DM)) or out.numel() != 1:
        return f"must return None or one CasADi expression (a scalar), got {_short(out)}"
    return _foreign(out, sig)


def _tunable(self: Law, out: object, model: Model | None = None) -> str | None:
    if not isinstance(out, dict):
        return f"must return a dict {{name: values}}, got {_short(out)}"
    for name, value in out.items():
        if not isinstance(name, str):
            return f"returned the key {name!r}; gains are named by strings"
        try:
            values = np.atleast_1d(np.asarray(value, dtype=float))
        except (TypeError, ValueError):
            return f"returned {name!r}: {_short(value)}, not numbers"
        if values.ndim != 1 or not np.all(np.isfinite(values)):
            return f"returned {name!r}: not a finite number or vector"
    return None


def _advance(self: Law, out: Any, model: Model | None = None, xc: Any = None, xc_dot: Any = None,
             h: Any = None) -> str | None:
    try:
        size = ca.SX(out).numel() if not isinstance(out, np.ndarray) else out.size
    except (NotImplementedError, TypeError, RuntimeError):
        return f"must return the states after the sample (CasADi expressions), got {_short(out)}"
    want = xc.numel() if hasattr(xc, "numel") else np.size(xc)
    if size != want:
        return f"returned {size} values for the law's {want} states"
    return None


def _singularities(self: Law, out: object, model: Model | None = None, sig: Any = None) -> str | None:
    if not isinstance(out, (list, tuple)):
        return f"must return a list of (description, value, scale), got {_short(out)}"
    for item in out:
        if not (isinstance(item, (list, tuple)) and len(item) == 3 and isinstance(item[0], str)):
            return f"must return (description, value, scale) triples, got {_short(item)}"
        for part in item[1:]:
            try:
                expr = ca.SX(part)
            except (NotImplementedError, TypeError, RuntimeError):
                return f"returned {_short(part)} in {item[0][:40]!r}: not a CasADi expression"
            if expr.numel() != 1:
                return f"returned a value or scale of {expr.numel()} entries in {item[0][:40]!r}: one each"
            foreign = _foreign(expr, sig)
            if foreign:
                return foreign
    return None


def _describe(self: Law, out: object) -> str | None:
    if not isinstance(out, str):
        return f"must return a string, got {_short(out)}"
    return None


_CHECKS: dict[str, Callable[..., str | None]] = {
    "law": _law, "state_names": _state_names, "initial_state": _initial_state, "lyapunov": _lyapunov,
    "tunable": _tunable, "advance": _advance, "singularities": _singularities, "describe": _describe}


def _short(value: object) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text[:60]}" + ("..." if len(text) > 60 else "")


def free_symbols(expr: ca.SX | ca.DM | float, sig: Any) -> list[str]:
    """Names of the symbols of ``expr`` that are none of ``sig``'s (a ``Signals``)."""
    if sig is None:
        return []
    known = set()
    for value in (sig.t, sig.q, sig.qdot, sig.F, sig.F_d, sig.xc, sig.p, sig.s, *(sig.gains or {}).values()):
        if isinstance(value, ca.SX):
            known |= {v.name() for v in ca.symvar(value)}
    return sorted({v.name() for v in ca.symvar(ca.SX(expr))} - known)


def _foreign(expr: ca.SX | ca.DM, sig: Any) -> str | None:
    names = free_symbols(expr, sig)
    if names:
        return (f"returned an expression of the symbol {names[0]!r}, which is none of the signals (t, q, qdot, F, "
                "F_d, xc, p, s, gains): a constant is a number, not a symbol")
    return None


# -- a torque that switches on F -----------------------------------------------------------------

_SWITCH = {ca.OP_IF_ELSE_ZERO: "if_else", ca.OP_SIGN: "sign", ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil",
           ca.OP_FABS: "fabs", ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax", ca.OP_LT: "<", ca.OP_LE: "<=",
           ca.OP_EQ: "==", ca.OP_NE: "!=", ca.OP_NOT: "not", ca.OP_AND: "and", ca.OP_OR: "or",
           ca.OP_FMOD: "fmod", ca.OP_REMAINDER: "remainder", ca.OP_COPYSIGN: "copysign", ca.OP_CALL: "a call"}


def switches_on(expr: ca.SX, F: ca.SX) -> list[str]:
    """The operations of ``expr`` (SX) that switch on ``F``: comparisons, if_else, sign,
    floor, ceil, fabs, fmin, fmax, fmod, ... whose switching argument depends on F (an
    if_else's condition; any argument of the others). Empty: none does. Such an expression
    is piecewise in F: its Jacobian in F can vanish (sign, floor, a branch of constants)
    while its value jumps with F."""
    others = [v for v in ca.symvar(expr) if not ca.depends_on(v, F)]
    f = ca.Function("switches_on", [F, ca.vertcat(*others) if others else ca.SX(0, 1)], [expr])
    on_F: dict[int, bool] = {}  # work element -> its value now depends on F (elements are reused)
    found: list[str] = []
    for k in range(f.n_instructions()):
        op, ins, outs = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            on_F[outs[0]] = ins[0] == 0
            continue
        if op in (ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER):
            if op != ca.OP_OUTPUT:
                on_F[outs[0]] = False
            continue
        args = [on_F.get(i, False) for i in ins if i >= 0]
        depends = any(args)
        if op in _SWITCH and (args[:1] == [True] if op == ca.OP_IF_ELSE_ZERO else depends):
            name = _SWITCH[op]
            if name not in found:
                found.append(name)
        for o in outs:
            if o >= 0:
                on_F[o] = depends
    return found

