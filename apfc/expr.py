"""Expressions from the command line and scenario files, parsed safely into CasADi.

A desired force such as ``"2 + 0.5*sin(2*t)"`` or a parameter-group name such as
``"d*k*delta/m"`` is data: Python's ``ast`` builds its tree (nothing runs) and the tree is
accepted only if every node is on a whitelist (numbers, the given names, ``+ - * / **``,
unary minus, calls of named functions with positional arguments). The CasADi expression
is then built by hand. It is the run-time twin of ``derive/safe_expr.py`` (which builds
SymPy; apfc never imports SymPy) with the same functions and limits.
"""

from __future__ import annotations

import ast
from collections.abc import Callable
from typing import Any, NoReturn

import casadi as ca
import numpy as np

__all__ = ["ExpressionError", "parse", "function", "equivalent"]

MAX_LENGTH = 2_000
MAX_NODES = 500
MAX_EXPONENT = 64
MAX_NUMBER = 1e15

FUNCTIONS: dict[str, Callable[..., Any]] = {
    "sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "asin": ca.asin, "acos": ca.acos,
    "atan": ca.atan, "atan2": ca.atan2, "sinh": ca.sinh, "cosh": ca.cosh, "tanh": ca.tanh,
    "exp": ca.exp, "log": ca.log, "sqrt": ca.sqrt, "abs": ca.fabs, "sign": ca.sign,
    "max": ca.fmax, "min": ca.fmin,
}
ARITY = {"atan2": 2, "max": 2, "min": 2}
CONSTANTS = {"pi": np.pi}
BINARY = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
          ast.Div: lambda a, b: a / b}


class ExpressionError(ValueError):
    """An expression was refused; the message names where it came from and the column."""


def parse(text, symbols: dict, where: str):
    """CasADi expression for ``text`` over ``symbols`` (name -> SX); ``where`` names the
    flag or field for messages."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        text = repr(float(text))
    if not isinstance(text, str):
        raise ExpressionError(f"{where}: expected a number or an expression, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"{where}: expression is {len(text)} characters long (limit {MAX_LENGTH})")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as err:
        raise ExpressionError(f"{where}: column {err.offset or 0}: syntax error: {err.msg}") from None
    except (RecursionError, MemoryError, ValueError):
        raise ExpressionError(f"{where}: expression is nested too deeply") from None
    count = sum(1 for _ in ast.walk(tree))
    if count > MAX_NODES:
        raise ExpressionError(f"{where}: expression has {count} syntax nodes (limit {MAX_NODES})")
    if isinstance(tree.body, ast.Tuple):  # "8,-5": components of an n-joint F_d are split by ';'
        raise ExpressionError(f"{where}: {len(tree.body.elts)} values separated by ',' where one is expected; "
                              "the components of a force are separated by ';' (F1;F2)")
    try:
        return _Builder(symbols, where).build(tree.body)
    except RecursionError:
        raise ExpressionError(f"{where}: expression is nested too deeply") from None


def function(text, names, where: str) -> ca.Function:
    """A CasADi Function of the scalar inputs ``names`` evaluating ``text``."""
    syms = {n: ca.SX.sym(n) for n in names}
    return ca.Function("expr", [syms[n] for n in names], [ca.SX(parse(text, syms, where))])


def equivalent(a: str, b: str, names, where: str, points: int = 4, seed: int = 0) -> bool:
    """Whether two expressions in ``names`` are the same function: equal to 1e-10 at
    random points in [0.5, 2] for every name (rational expressions that agree at several
    random points are the same; used to match parameter-group names however spelled)."""
    fa, fb = function(a, names, where), function(b, names, where)
    rng = np.random.default_rng(seed)
    for _ in range(points):
        v = rng.uniform(0.5, 2.0, len(names))
        x, y = float(fa(*v)), float(fb(*v))
        if not (np.isfinite(x) and np.isfinite(y)) or abs(x - y) > 1e-10 * max(1.0, abs(x)):
            return False
    return True


class _Builder:
    def __init__(self, symbols, where):
        self.symbols, self.where = symbols, where

    def fail(self, node: ast.AST, message: str) -> NoReturn:
        raise ExpressionError(f"{self.where}: column {getattr(node, 'col_offset', -1) + 1}: {message}")

    def build(self, node):  # noqa: RET503 - each path returns or calls fail, which raises (NoReturn)
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                self.fail(node, f"only numbers are allowed as literals, not {v!r}")
            if not abs(v) <= MAX_NUMBER:
                self.fail(node, f"number {v!r} is out of range (limit {MAX_NUMBER:g})")
            return float(v)
        if isinstance(node, ast.Name):
            if node.id in self.symbols:
                return self.symbols[node.id]
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            allowed = ", ".join(sorted(self.symbols)) or "none"
            self.fail(node, f"name {node.id!r} is not known here (names: {allowed})")
        if isinstance(node, ast.BinOp):
            a, b = self.build(node.left), self.build(node.right)
            if isinstance(node.op, ast.Pow):
                if isinstance(b, float) and abs(b) > MAX_EXPONENT:
                    self.fail(node, f"exponent {b:g} is out of range (|n| <= {MAX_EXPONENT})")
                try:
                    return a ** b
                except (ZeroDivisionError, OverflowError) as err:
                    self.fail(node, f"{a!r} ** {b!r} has no finite value ({type(err).__name__})")
            if type(node.op) in BINARY:
                try:
                    return BINARY[type(node.op)](a, b)
                except ZeroDivisionError:
                    self.fail(node, "division by zero")
            self.fail(node, f"operator {type(node.op).__name__} is not allowed")
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            v = self.build(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name):
                self.fail(node, "only calls of named functions are allowed")
            name = node.func.id
            if node.keywords:
                self.fail(node, f"{name}(): keyword arguments are not allowed")
            if name not in FUNCTIONS:
                self.fail(node, f"function {name!r} is not allowed; allowed: {', '.join(sorted(FUNCTIONS))}")
            want = ARITY.get(name, 1)
            if len(node.args) != want:
                self.fail(node, f"{name}() takes {want} argument(s), got {len(node.args)}")
            return FUNCTIONS[name](*(self.build(a) for a in node.args))
        self.fail(node, f"{type(node).__name__} is not allowed in an expression")
