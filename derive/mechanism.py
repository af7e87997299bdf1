"""The symbolic description of a mechanism: a robot rigidly attached to a passive mechanism.

A :class:`Mechanism` holds SymPy expressions only. Everything the controller and the
simulator need is *derived* from it (see :mod:`derive.joint_space` and
:mod:`derive.regressor`); nothing here is typed in twice.

Conventions (the paper's section 2):

* robot (2.1): ``H q'' + C(q, q') + G(q) + J(q) F = tau`` with ``J = dx/dq``;
* passive mechanism (2.2): ``H_p* x'' + C_p*(x, x') + G_p*(x) = F``;
* kinematics (2.3): ``x = x(q)``;
* contact switches: each switch symbol ``delta`` is 1 where its guard is positive and 0
  elsewhere (``delta = 1 if guard > 0 else 0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import sympy as sp

# The coordinates every mechanism shares. ``q``/``qdot`` are the robot joint and its rate,
# ``x``/``xdot`` the passive mechanism's coordinate and rate, ``F`` the measured force.
q, qdot = sp.symbols("q qdot", real=True)
x, xdot = sp.symbols("x xdot", real=True)
F = sp.Symbol("F", real=True)
STATE_SYMBOLS = (q, qdot)
# Stand-ins for J(q) = dx/dq and J' = dJ/dt in derived expressions. They are known
# functions; keeping them opaque keeps the algebra rational and small, and the generated
# code computes them once, by these names.
J_SYM, JDOT_SYM = sp.Symbol("J", real=True), sp.Symbol("Jdot", real=True)
# Names the generated code uses for its own variables; no parameter or switch may take one.
RESERVED = frozenset({
    "q", "qdot", "F", "x", "xdot", "p", "s", "known", "ca", "tau0", "tau_F", "J", "Jdot",
    "H", "C", "G", "Hp", "Cp", "Gp", "qddot", "den", "den_scale", "regressor", "psi",
    "theta", "guard", "guard_rate", "Hp_star", "Cp_star", "Gp_star",
})


# Mechanism attributes and the file fields they come from, for error messages (the
# reader names an energy instead where the file gives energies).
FIELDS = {"x_of_q": "kinematics.x", "Hp_star": "passive.H", "Cp_star": "passive.C",
          "Gp_star": "passive.G", "H": "robot.H", "C": "robot.C", "G": "robot.G"}


@dataclass(frozen=True)
class Switch:
    """A contact switch ``symbol`` that is 1 where ``guard(x) > 0`` and 0 elsewhere."""

    symbol: sp.Symbol
    guard: sp.Expr  # in x (and parameters)
    description: str = ""
    known: bool = False  # known to the controller (measured): then it enters Phi, not theta*


class _Declared:
    """What both kinds of mechanism derive from their declarations."""

    # declared by both (their dataclass fields; annotations here, on a plain class, are no fields)
    name: str
    known: tuple[sp.Symbol, ...]
    unknown: tuple[sp.Symbol, ...]
    x_of_q: sp.Expr  # a Matrix for a MultiMechanism
    switches: tuple[Switch, ...]
    defaults: dict[str, float]

    @property
    def parameters(self) -> tuple[sp.Symbol, ...]:
        """All parameters, known first, in declaration order."""
        return self.known + self.unknown

    @property
    def switch_symbols(self) -> tuple[sp.Symbol, ...]:
        return tuple(s.symbol for s in self.switches)

    @property
    def unknown_switches(self) -> tuple[sp.Symbol, ...]:
        """Switches the controller does not measure: part of theta*."""
        return tuple(s.symbol for s in self.switches if not s.known)

    def _check_symbols(self, allowed: dict, guard_coords: set, q_coords: set) -> None:
        """Every field uses only its coordinates (``allowed``: field -> coordinates),
        parameters and switches; guards only ``guard_coords`` and parameters; every
        parameter has a default; x(q) only ``q_coords`` and known parameters."""
        params, switch_syms = set(self.parameters), set(self.switch_symbols)
        for fname, coords in allowed.items():
            extra = getattr(self, fname).free_symbols - coords - params - switch_syms
            if extra:
                names = ", ".join(sorted(str(s) for s in extra))
                raise ValueError(f"{self.name}: field {fname} uses undeclared symbol(s) {names}")
        for s in self.switches:
            extra = s.guard.free_symbols - guard_coords - params
            if extra:
                names = ", ".join(sorted(str(e) for e in extra))
                raise ValueError(f"{self.name}: guard of {s.symbol} uses undeclared symbol(s) {names}")
        missing = [str(p) for p in self.parameters if str(p) not in self.defaults]
        if missing:
            raise ValueError(f"{self.name}: no default value for {', '.join(missing)}")
        unknown_in_x = self.x_of_q.free_symbols - q_coords - set(self.known)
        if unknown_in_x:
            names = ", ".join(sorted(str(s) for s in unknown_in_x))
            raise ValueError(f"{self.name}: field x_of_q: uses {names}, which the controller does not "
                             "know; the adaptive law needs J = dx/dq")


@dataclass(frozen=True)
class Mechanism(_Declared):
    """A one-degree-of-freedom robot attached to a passive mechanism.

    Parameters
    ----------
    name
        Python identifier; the generated module is ``generated/<name>.py``.
    known, unknown
        Parameter symbols known to the controller and unknown to it.
    H, C, G
        Robot inertia, friction and gravity terms in ``(q, qdot)``.
    x_of_q
        Kinematics ``x(q)``.
    Hp_star, Cp_star, Gp_star
        Passive inertia, friction and gravity terms in ``(x, xdot)``.
    switches
        Contact switches; their symbols may appear in the passive terms.
    defaults
        Numeric value of every parameter, for simulation.
    q_range
        Operating range of q (checked: J must not vanish and x(q) must be monotonic).
    joint
        ``"revolute"`` (q in rad, torque in N m) or ``"prismatic"`` (q in m, force in N).
    gamma
        Default adaptation gain per parameter group, by group name.
    source
        Path of the file that defines the mechanism (recorded in the generated header).
    fields
        For messages: the file field each of H, C, G, x_of_q, Hp_star, ... comes from.
    """

    name: str
    known: tuple[sp.Symbol, ...]
    unknown: tuple[sp.Symbol, ...]
    H: sp.Expr
    C: sp.Expr
    G: sp.Expr
    x_of_q: sp.Expr
    Hp_star: sp.Expr
    Cp_star: sp.Expr
    Gp_star: sp.Expr
    switches: tuple[Switch, ...] = ()
    defaults: dict[str, float] = field(default_factory=dict)
    description: str = ""
    q_range: tuple[float, float] | None = None
    joint: str = "revolute"  # or "prismatic": the unit of q (rad or m) in outputs
    gamma: dict[str, float] = field(default_factory=dict)
    source: str = ""
    source_sha256: str = ""
    fields: dict[str, str] = field(default_factory=lambda: dict(FIELDS))
    x_units: tuple[str, ...] = ()  # the passive coordinate's unit ("": none declared)
    parameter_units: dict[str, str] = field(default_factory=dict)  # declared units of parameters

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field when the description is inconsistent."""
        if not self.name.isidentifier():
            raise ValueError(f"mechanism name {self.name!r} is not a Python identifier")
        params = set(self.parameters)
        for sym in self.parameters + self.switch_symbols:
            if str(sym) in RESERVED or not str(sym).isidentifier():
                raise ValueError(f"{self.name}: field parameters: the name {str(sym)!r} is reserved or not an "
                                 "identifier")
        for sym in self.switch_symbols:
            if str(sym) in column_names(1) or is_column_prefix(str(sym)):
                raise ValueError(f"{self.name}: field parameters: the switch name {str(sym)!r} is a column of "
                                 "the results (t, tau, V, ...); choose another")
        if len(params) != len(self.parameters):
            raise ValueError(f"{self.name}: a parameter is declared twice")
        self._check_symbols({"H": {q, qdot}, "C": {q, qdot}, "G": {q, qdot}, "x_of_q": {q},
                             "Hp_star": {x, xdot}, "Cp_star": {x, xdot}, "Gp_star": {x, xdot}}, {x}, {q})
        if sp.diff(self.x_of_q, q) == 0:
            raise ValueError(f"{self.name}: field x_of_q: J = dx/dq is identically zero")


def column_names(n: int) -> frozenset:
    """Names of the result's own CSV columns for n joints: a switch or coordinate (each a
    column too) may not take one."""
    names = {"t", "V", "tau", "F_d", "int_F_err", "F"}
    names |= {f"{b}{i + 1}" for b in ("tau", "F_d", "int_F_err", "F") for i in range(n)}
    return frozenset(names)


def is_column_prefix(name: str) -> bool:
    return name.startswith(("theta_hat_", "theta_star_"))


def is_finite_number(v) -> bool:
    """Whether a TOML value is a finite number (an integer of any size is read by TOML:
    one beyond float range is not, and is never passed to float())."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    return abs(v) < 1e300 if isinstance(v, int) else math.isfinite(v)


MAX_JOINTS = 4  # the force loop is solved by Cramer's rule, printed entry by entry
MAX_SWITCHES = 8     # the identity (3.7) is proved for each of the 2**n switch combinations
MAX_TERMS = 20_000   # products an expression may expand into (the derivation expands them)
MAX_PRODUCTS = 400   # distinct parameter products in (3.7) before grouping (three links: 94)


def expanded_terms(expr: sp.Expr, limit: int = MAX_TERMS) -> int:
    """An upper bound (capped at ``limit + 1``) on the number of products ``expr``
    expands into: sums add, products multiply, integer powers of sums grow as their
    multinomials; function calls count as one (their arguments are not expanded out)."""
    if isinstance(expr, sp.Add):
        return min(limit + 1, sum(expanded_terms(a, limit) for a in expr.args))
    if isinstance(expr, sp.Mul):
        n = 1
        for a in expr.args:
            n = min(limit + 1, n * expanded_terms(a, limit))
        return n
    if isinstance(expr, sp.Pow) and expr.exp.is_Integer and expr.exp > 1:
        k, e = expanded_terms(expr.base, limit), int(expr.exp)
        return min(limit + 1, math.comb(e + k - 1, k - 1) if k < 1000 else limit + 1)
    return 1


def force_symbols(n: int) -> tuple[sp.Symbol, ...]:
    """The measured force's components F1 ... Fn of an n-joint mechanism."""
    return tuple(sp.Symbol(f"F{i + 1}", real=True) for i in range(n))


def reserved_for(n: int) -> frozenset:
    """Names an n-joint mechanism's generated code uses for its own variables."""
    own = {f"F{i + 1}" for i in range(n)} | {"detJ", "Mq", "rq", "passive", "Hp_star", "Cp_star", "Gp_star"}
    own |= {f"{base}{i + 1}{j + 1}" for base in ("J", "Jdot", "Mq") for i in range(n) for j in range(n)}
    own |= {f"rq{i + 1}" for i in range(n)}
    return RESERVED | own


@dataclass(frozen=True)
class MultiMechanism(_Declared):
    """An n-joint robot attached to an n-dimensional passive mechanism (n >= 1).

    The matrix form of :class:`Mechanism`: ``q``, ``qdot`` (the joint coordinates and
    rates, named by the file), ``x``, ``xdot`` (the passive mechanism's), ``F`` (the
    measured force's components); ``H`` (n x n), ``C``, ``G`` (n x 1) in the joint
    coordinates; ``x_of_q`` (n x 1); ``Hp_star`` (n x n), ``Cp_star``, ``Gp_star`` in x.
    ``q_range`` gives an operating interval per joint, ``joint`` a kind per joint.
    """

    name: str
    known: tuple[sp.Symbol, ...]
    unknown: tuple[sp.Symbol, ...]
    q: tuple[sp.Symbol, ...]
    qdot: tuple[sp.Symbol, ...]
    x: tuple[sp.Symbol, ...]
    xdot: tuple[sp.Symbol, ...]
    H: sp.Matrix
    C: sp.Matrix
    G: sp.Matrix
    x_of_q: sp.Matrix
    Hp_star: sp.Matrix
    Cp_star: sp.Matrix
    Gp_star: sp.Matrix
    switches: tuple[Switch, ...] = ()
    defaults: dict[str, float] = field(default_factory=dict)
    description: str = ""
    q_range: tuple | None = None
    joint: tuple[str, ...] = ()
    gamma: dict[str, float] = field(default_factory=dict)
    source: str = ""
    source_sha256: str = ""
    fields: dict[str, str] = field(default_factory=lambda: dict(FIELDS))
    start: dict = field(default_factory=dict)  # default scenario: q0, qdot0, F_d (lists of n)
    x_units: tuple[str, ...] = ()  # the passive coordinates' units ("": none declared)
    parameter_units: dict[str, str] = field(default_factory=dict)  # declared units of parameters

    @property
    def n(self) -> int:
        return len(self.q)

    @property
    def F(self) -> tuple[sp.Symbol, ...]:
        return force_symbols(self.n)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field when the description is inconsistent."""
        n = self.n
        if not self.name.isidentifier():
            raise ValueError(f"mechanism name {self.name!r} is not a Python identifier")
        if not 1 <= n <= MAX_JOINTS:
            raise ValueError(f"{self.name}: field coordinates.q: {n} joints (1 to {MAX_JOINTS} are supported)")
        reserved = reserved_for(n)
        names = [str(s) for s in self.parameters + self.switch_symbols + self.q + self.qdot + self.x + self.xdot]
        for nm in names:
            if nm in reserved or not nm.isidentifier():
                raise ValueError(f"{self.name}: field parameters: the name {nm!r} is reserved or not an identifier")
        columns = [str(s) for s in self.switch_symbols + self.q + self.qdot + self.x]
        for nm in columns:
            if nm in column_names(n) or is_column_prefix(nm):
                raise ValueError(f"{self.name}: field parameters: the name {nm!r} (a switch or coordinate, so a "
                                 "column of the results) is one of the results' own columns; choose another")
        if len(set(names)) != len(names):
            twice = sorted({nm for nm in names if names.count(nm) > 1})
            raise ValueError(f"{self.name}: field parameters: {', '.join(twice)} declared twice "
                             "(a parameter, switch or coordinate name)")
        shapes = {"H": (n, n), "C": (n, 1), "G": (n, 1), "x_of_q": (n, 1),
                  "Hp_star": (n, n), "Cp_star": (n, 1), "Gp_star": (n, 1)}
        for fname, shape in shapes.items():
            got = getattr(self, fname).shape
            if got != shape:
                raise ValueError(f"{self.name}: field {fname}: is {got[0]} x {got[1]}, expected "
                                 f"{shape[0]} x {shape[1]} for {n} joints")
        robot, passive = set(self.q) | set(self.qdot), set(self.x) | set(self.xdot)
        self._check_symbols({"H": robot, "C": robot, "G": robot, "x_of_q": set(self.q),
                             "Hp_star": passive, "Cp_star": passive, "Gp_star": passive}, set(self.x), set(self.q))
