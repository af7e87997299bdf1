"""Print SymPy expressions as Python source that builds CasADi SX expressions.

Only what is listed here is printed; anything else is refused with the offending
sub-expression, so a mechanism never produces code that fails at import time.
"""

from __future__ import annotations

import sympy as sp
from sympy.printing.precedence import PRECEDENCE, precedence
from sympy.printing.str import StrPrinter

# SymPy function -> CasADi function.
FUNCTIONS = {
    "sin": "ca.sin", "cos": "ca.cos", "tan": "ca.tan", "asin": "ca.asin", "acos": "ca.acos",
    "atan": "ca.atan", "sinh": "ca.sinh", "cosh": "ca.cosh", "tanh": "ca.tanh",
    "exp": "ca.exp", "log": "ca.log", "Abs": "ca.fabs", "sign": "ca.sign",
    "atan2": "ca.atan2", "Max": "ca.fmax", "Min": "ca.fmin",
}


class CasadiPrinter(StrPrinter):
    """StrPrinter whose output is valid Python over ``casadi as ca`` SX symbols."""

    printmethod = "_casadi"

    def _print_Function(self, expr):
        name = type(expr).__name__
        if name not in FUNCTIONS:
            raise ValueError(f"cannot print {expr}: function {name} has no CasADi counterpart")
        args = [self._print(a) for a in expr.args]
        if name in ("Max", "Min") and len(args) > 2:  # fold n-ary into binary calls
            out = args[0]
            for a in args[1:]:
                out = f"{FUNCTIONS[name]}({out}, {a})"
            return out
        return f"{FUNCTIONS[name]}({', '.join(args)})"

    _print_Abs = _print_Function
    _print_sign = _print_Function
    _print_Max = _print_Function
    _print_Min = _print_Function
    _print_exp = _print_Function

    def _print_Pow(self, expr, rational=False):
        base, exp = expr.as_base_exp()
        if exp == sp.S.Half:
            return f"ca.sqrt({self._print(base)})"
        if exp == -sp.S.Half:
            return f"1/ca.sqrt({self._print(base)})"
        prec = PRECEDENCE["Pow"]
        if exp == -1:
            return f"1/{self.parenthesize(base, prec, strict=False)}"
        return f"{self.parenthesize(base, prec, strict=False)}**{self.parenthesize(exp, prec, strict=False)}"

    def _print_Rational(self, expr):
        return f"{expr.p}/{expr.q}"

    def _print_Half(self, expr):
        return "1/2"

    def _print_Float(self, expr):
        return repr(float(expr))

    def _print_Exp1(self, expr):
        return "ca.exp(1)"

    def _print_Pi(self, expr):
        return "ca.pi"

    def _print_Relational(self, expr):
        ops = {">": ">", "<": "<", ">=": ">=", "<=": "<="}
        if expr.rel_op not in ops:
            raise ValueError(f"cannot print relation {expr}")
        return (f"({self._print(expr.lhs)} {ops[expr.rel_op]} {self._print(expr.rhs)})")

    def _print_And(self, expr):
        out = self._print(expr.args[0])
        for a in expr.args[1:]:
            out = f"ca.logic_and({out}, {self._print(a)})"
        return out

    def _print_Or(self, expr):
        out = self._print(expr.args[0])
        for a in expr.args[1:]:
            out = f"ca.logic_or({out}, {self._print(a)})"
        return out

    def _print_Not(self, expr):
        return f"ca.logic_not({self._print(expr.args[0])})"

    def _print_BooleanTrue(self, expr):
        return "1"

    def _print_BooleanFalse(self, expr):
        return "0"

    def _print_Piecewise(self, expr):
        # Piecewise((a, c1), (b, c2), (e, True)) -> if_else(c1, a, if_else(c2, b, e))
        pieces = list(expr.args)
        if pieces[-1].cond != sp.true:
            raise ValueError(f"cannot print {expr}: a Piecewise needs a final 'otherwise' piece")
        out = self._print(pieces[-1].expr)
        for piece in reversed(pieces[:-1]):
            out = f"ca.if_else({self._print(piece.cond)}, {self._print(piece.expr)}, {out})"
        return out

    def _print_Heaviside(self, expr):
        arg = self._print(expr.args[0])
        return f"ca.if_else({arg} > 0, 1, 0)"

    def _print_MatrixBase(self, expr):
        if expr.rows == 0:
            return "ca.SX(0, 1)"
        if expr.cols != 1:
            raise ValueError("only column vectors are printed")
        items = "".join(f"\n        {self._print(e)}," for e in expr)
        return f"ca.vertcat({items}\n    )"

    _print_ImmutableDenseMatrix = _print_MatrixBase
    _print_MutableDenseMatrix = _print_MatrixBase

    def emptyPrinter(self, expr):
        raise ValueError(f"cannot print {expr!r} ({type(expr).__name__}) as CasADi")


_PRINTER = CasadiPrinter({"order": "lex"})


def casadi_code(expr: sp.Expr) -> str:
    """Python source for ``expr``; symbols print as their names."""
    return _PRINTER.doprint(sp.sympify(expr))


__all__ = ["casadi_code", "CasadiPrinter", "precedence"]


# -- pieces of the generated modules' source, shared by the one-joint and n-joint writers --

PASSIVE_DOC = ("The passive mechanism in its own coordinates x (for a compliant sensor): H_p* x'' + C_p* + G_p*\n"
               "    = F; its contact guards and their rates.")


def printable(text: str) -> str:
    """``text`` as it may stand in a generated comment or docstring (else its repr)."""
    return text if text.isprintable() else repr(text)


class Writer:
    """Lines of generated source, each at its indent (``w(line, indent)``)."""

    def __init__(self, lines: list[str] | None = None) -> None:
        self.lines: list[str] = [] if lines is None else lines

    def __call__(self, line: str = "", indent: int = 0) -> None:
        self.lines.append(("    " * indent + line) if line else "")

    def head(self, name: str, doc: str, inputs, unpacks) -> None:
        """``def name():``, its docstring, its inputs' constructors, its unpacked vectors."""
        self(f"def {name}():")
        self(f'"""{doc}"""', 1)
        for iname, ctor in inputs:
            self(f"{iname} = {ctor}", 1)
        for names, vector in unpacks:
            unpack(self, names, vector)


def unpack(w, names, vector: str) -> None:
    """Emit ``a, b = ca.vertsplit(vector)`` through the writer ``w`` (nothing for no names)."""
    if names:
        lhs = ", ".join(names) + ("," if len(names) == 1 else "")
        w(f"{lhs} = ca.vertsplit({vector})", 1)


def group_constants(w, mech, reg) -> None:
    """Emit, through the writer ``w``, the constants every generated module ends its header
    with: units, switches and their guards, the parameter groups and the file's gains
    (``reg``: what has the groups' ``names``, ``identifiers`` and ``switched``)."""
    w(f"X_UNITS = {tuple(mech.x_units)!r}  # the passive coordinates' units (\"\": none declared)")
    w(f"PARAMETER_UNITS = {dict(mech.parameter_units)!r}  # the units the file declares for parameters")
    w(f"SWITCHES = {tuple(str(s) for s in mech.switch_symbols)!r}")
    w(f"KNOWN_SWITCHES = {tuple(str(sw.symbol) for sw in mech.switches if sw.known)!r}")
    w("# Each switch is 1 where its guard is > 0, else 0.")
    w("GUARDS = {")
    for s in mech.switches:
        w(f"{str(s.symbol)!r}: {str(s.guard) + ' > 0'!r},", 1)
    w("}")
    w("# Regressor parameter groups theta* (3.7): name, identifier, depends on a switch.")
    w("THETA = (")
    for n in reg.names:
        w(f"{n!r},", 1)
    w(")")
    w(f"THETA_IDS = {reg.identifiers!r}")
    w(f"THETA_SWITCHED = {reg.switched!r}")
    w("# Default adaptation gains by parameter-group name (from the mechanism file).")
    w("GAMMA = {")
    for n, v in mech.gamma.items():
        w(f"{n!r}: {v!r},", 1)
    w("}")
