"""Parse expression strings from mechanism files without executing anything.

Mechanism files are shared between colleagues, so their text is data, never code. A
string is parsed by Python's ``ast`` (which only builds a tree; nothing runs) and the
tree is accepted only if every node is on a whitelist: numbers, declared symbols, the
operators + - * / **, unary minus, calls of a named set of functions with positional
arguments, and (in guards and ``ifelse``) one comparison. The SymPy expression is then
built from the tree by hand; ``eval``, ``sympify`` and ``parse_expr`` are never called
on the text.
"""

from __future__ import annotations

import ast
from typing import NoReturn

import sympy as sp

MAX_LENGTH = 10_000   # characters in one expression
MAX_NODES = 2_000     # syntax-tree nodes in one expression
MAX_EXPONENT = 64     # |n| for a numeric exponent
MAX_NUMBER = 1e15     # |value| of a numeric literal
MAX_CALL_DEPTH = 12   # calls nested in calls: sin(sin(...)) grows every derivative

FUNCTIONS = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "asin": sp.asin, "acos": sp.acos,
    "atan": sp.atan, "atan2": sp.atan2, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh,
    "exp": sp.exp, "log": sp.log, "sqrt": sp.sqrt, "abs": sp.Abs, "sign": sp.sign,
    "max": sp.Max, "min": sp.Min,
}
ARITY = {"atan2": 2, "max": 2, "min": 2, "ifelse": 3}
CONSTANTS = {"pi": sp.pi}
COMPARE = {ast.Gt: sp.StrictGreaterThan, ast.GtE: sp.GreaterThan,
           ast.Lt: sp.StrictLessThan, ast.LtE: sp.LessThan}
BINARY = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
          ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b}


class ExpressionError(ValueError):
    """An expression string was refused; the message names the field and column."""


def parse(text, symbols: dict[str, sp.Symbol], where: str, comparison: bool = False):
    """SymPy expression for ``text``; ``symbols`` are the names it may use.

    ``where`` names the field for error messages (e.g. ``"mech.toml: passive.C"``).
    With ``comparison=True`` the whole expression must be one comparison (a guard),
    returned as a SymPy relational.
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        text = repr(text)
    if not isinstance(text, str):
        raise ExpressionError(f"{where}: expected an expression string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"{where}: column {MAX_LENGTH + 1}: expression is {len(text)} characters "
                              f"long (limit {MAX_LENGTH})")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as err:
        raise ExpressionError(f"{where}: column {err.offset or 0}: syntax error: {err.msg}") from None
    except (RecursionError, MemoryError, ValueError):
        raise ExpressionError(f"{where}: expression is nested too deeply") from None
    count = sum(1 for _ in ast.walk(tree))
    if count > MAX_NODES:
        raise ExpressionError(f"{where}: expression has {count} syntax nodes (limit {MAX_NODES})")
    depth = _call_depth(tree.body)
    if depth > MAX_CALL_DEPTH:
        raise ExpressionError(f"{where}: function calls are nested {depth} deep (limit {MAX_CALL_DEPTH})")
    body = tree.body
    if comparison and not isinstance(body, ast.Compare):
        raise ExpressionError(f"{where}: a guard must be one comparison such as 'x > L_r - L_m'")
    try:
        return _Builder(symbols, where).build(body, top_compare=comparison)
    except RecursionError:
        raise ExpressionError(f"{where}: expression is nested too deeply") from None


def _call_depth(node) -> int:
    """How deeply function calls nest in a syntax tree (iteratively: no recursion limit)."""
    deepest, stack = 0, [(node, 0)]
    while stack:
        n, d = stack.pop()
        d += isinstance(n, ast.Call)
        deepest = max(deepest, d)
        stack.extend((c, d) for c in ast.iter_child_nodes(n))
    return deepest


class _Builder:
    def __init__(self, symbols, where):
        self.symbols, self.where = symbols, where

    def fail(self, node: ast.AST, message: str) -> NoReturn:
        col = getattr(node, "col_offset", -1) + 1
        raise ExpressionError(f"{self.where}: column {col}: {message}")

    def build(self, node, top_compare=False):  # noqa: RET503 - each path returns or calls fail, which raises
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                self.fail(node, f"only numbers are allowed as literals, not {v!r}")
            if abs(v) > MAX_NUMBER:
                self.fail(node, f"number {v!r} is too large (limit {MAX_NUMBER:g})")
            return sp.Integer(v) if isinstance(v, int) else sp.Rational(repr(v))
        if isinstance(node, ast.Name):
            if node.id in self.symbols:
                return self.symbols[node.id]
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            self.fail(node, f"name {node.id!r} is not a declared symbol")
        if isinstance(node, ast.BinOp):
            a, b = self.build(node.left), self.build(node.right)
            if isinstance(node.op, ast.Pow):
                if b.is_number and (not b.is_real or abs(float(b)) > MAX_EXPONENT):
                    self.fail(node, f"exponent {b} is out of range (|n| <= {MAX_EXPONENT})")
                if a.is_number and b.is_number and a != 0 and abs(float(b) * float(sp.log(abs(a), 10).evalf())) > 300:
                    self.fail(node, "numeric power is too large")
                return a ** b
            if type(node.op) in BINARY:
                return BINARY[type(node.op)](a, b)
            self.fail(node, f"operator {type(node.op).__name__} is not allowed")
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return -self.build(node.operand)
            if isinstance(node.op, ast.UAdd):
                return self.build(node.operand)
            self.fail(node, f"operator {type(node.op).__name__} is not allowed")
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name):
                self.fail(node, "only calls of named functions are allowed")
            name = node.func.id
            if node.keywords:
                self.fail(node, f"{name}(): keyword arguments are not allowed")
            if name != "ifelse" and name not in FUNCTIONS:
                self.fail(node, f"function {name!r} is not allowed; allowed: "
                                f"{', '.join(sorted(FUNCTIONS) + ['ifelse'])}")
            want = ARITY.get(name, 1)
            if len(node.args) != want:
                self.fail(node, f"{name}() takes {want} argument(s), got {len(node.args)}")
            if name == "ifelse":  # ifelse(condition, value_if_true, value_otherwise)
                cond = self.compare(node.args[0])
                return sp.Piecewise((self.build(node.args[1]), cond), (self.build(node.args[2]), True))
            return FUNCTIONS[name](*(self.build(a) for a in node.args))
        if isinstance(node, ast.Compare) and top_compare:
            return self.compare(node)
        self.fail(node, f"{type(node).__name__} is not allowed in an expression")

    def compare(self, node):
        if not isinstance(node, ast.Compare) or len(node.ops) != 1 or type(node.ops[0]) not in COMPARE:
            self.fail(node, "expected one comparison with >, >=, < or <=")
        return COMPARE[type(node.ops[0])](self.build(node.left), self.build(node.comparators[0]))
