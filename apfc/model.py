"""Load a generated mechanism module and expose its CasADi functions.

A model is either a built-in name (a module in ``generated/``) or the path of a
generated ``.py`` file. Loading never imports SymPy.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path
from types import ModuleType
from typing import Any, cast

import casadi as ca
import numpy as np

from apfc.joint_space import JointSpaceFunction

__all__ = ["Model", "load", "builtin_models"]

Arg = Any
"""An input of a model's CasADi functions: SX or DM, a numpy array, a number, or a list of them."""


def builtin_models() -> list[str]:
    """Names of the mechanisms generated into ``generated/``."""
    import generated

    folder = Path(generated.__file__).parent
    return sorted(p.stem for p in folder.glob("*.py") if not p.stem.startswith("_"))


class Model:
    """A generated mechanism: names, defaults and its CasADi functions.

    Attributes
    ----------
    name : str
    parameters, known, unknown, switches : tuple of str
    theta_names, theta_ids : tuple of str
        The regressor parameter groups, as expressions and as identifiers.
    theta_switched : tuple of bool
        Whether each group depends on a contact switch (jumps at contact).
    q_range : (float, float) or None
        The operating range of q the mechanism file gives (J != 0, x(q) monotonic there).
    joint : str
        ``"revolute"`` (q in rad, tau in N m) or ``"prismatic"`` (q in m, tau in N); for an
        n-joint model a tuple, one per joint.
    n : int
        The number of joints (and of force components). ``coordinates`` names the joint
        coordinates, ``endpoint`` the passive mechanism's; ``q_ranges`` gives an interval
        per joint (or None).
    """

    def __init__(self, module: ModuleType) -> None:
        self.module = module
        self.name = module.NAME
        self.parameters = tuple(module.PARAMETERS)
        self.known = tuple(module.KNOWN)
        self.unknown = tuple(module.UNKNOWN)
        self.defaults = dict(module.DEFAULTS)
        self.switches = tuple(module.SWITCHES)
        self.guards_text = dict(module.GUARDS)
        self.theta_names = tuple(module.THETA)
        self.theta_ids = tuple(module.THETA_IDS)
        self.theta_switched = tuple(module.THETA_SWITCHED)
        self.known_switches = tuple(module.KNOWN_SWITCHES)
        self.gamma = dict(module.GAMMA)
        self.positive = tuple(getattr(module, "POSITIVE", ()))
        self.n = int(getattr(module, "JOINTS", 1))
        self.multi = hasattr(module, "JOINTS")  # written for n joints (vectors, an n x m Phi)
        self.coordinates = tuple(getattr(module, "COORDINATES", ("q",)))
        self.endpoint = tuple(getattr(module, "ENDPOINT", ("x",)))
        q_range = getattr(module, "Q_RANGE", None)
        self.joint: str | tuple[str, ...]  # one kind, or one a joint (an n-joint module)
        self.q_range: tuple[float, float] | tuple[tuple[float, float], ...] | None
        if self.multi:
            self.joint = tuple(module.JOINT)
            self.q_range = None if q_range is None else tuple((float(a), float(b)) for a, b in q_range)
        else:
            self.joint = getattr(module, "JOINT", "revolute")
            self.q_range = None if q_range is None else (float(q_range[0]), float(q_range[1]))
        self.start = dict(getattr(module, "START", {}))  # the file's default q0, qdot0, F_d
        # units the file declares (modules generated before units existed have none)
        self.x_units = tuple(getattr(module, "X_UNITS", ("",) * self.n))
        self.parameter_units = dict(getattr(module, "PARAMETER_UNITS", {}))
        self.source = getattr(module, "__file__", self.name)

    def __repr__(self) -> str:
        return f"Model({self.name!r}, {len(self.theta_names)} regressor columns)"

    # The CasADi functions, built once on first use.
    @cached_property
    def joint_space(self) -> JointSpaceFunction:
        """(q, qdot, p, s), or a law's ``sig`` -> :class:`~apfc.joint_space.JointSpace`: x, xdot,
        J, Jdot, H, C, G, Hp, Cp, Gp by name (``model.joint_space(sig).G``, the robot's
        gravity), still a tuple for the index form."""
        return JointSpaceFunction(self.module.joint_space())

    @cached_property
    def plant(self) -> ca.Function:
        return self.module.plant()

    @cached_property
    def regressor(self) -> ca.Function:
        return self.module.regressor()

    @cached_property
    def psi(self) -> ca.Function:
        return self.module.psi()

    @cached_property
    def theta(self) -> ca.Function:
        return self.module.theta()

    @cached_property
    def guards(self) -> ca.Function:
        return self.module.guards()

    @cached_property
    def passive(self) -> ca.Function:
        """(x, xdot, p, s) -> H_p*, C_p*, G_p*, guards and guard rates in x (a compliant sensor's)."""
        if not hasattr(self.module, "passive"):
            raise ValueError(f"the model {self.name} was generated by an older apfc without the passive "
                             f"mechanism in its own coordinates (a compliant sensor needs it); regenerate it "
                             f"with the command in its header")
        return self.module.passive()

    @property
    def q_ranges(self) -> tuple[tuple[float, float], ...] | None:
        """An operating interval per joint, or None (``q_range`` is one pair for one joint)."""
        if self.q_range is None:
            return None
        if self.multi:  # a pair a joint
            return cast("tuple[tuple[float, float], ...]", self.q_range)
        return (cast("tuple[float, float]", self.q_range),)

    def Phi(self, q: Arg, qdot: Arg, F: Arg, known: Arg, s: Arg) -> Any:
        """The regressor as an n x m matrix (a one-joint module's column, transposed)."""
        out = self.regressor(q, qdot, F, known, s)
        return out if self.multi else out.T

    @cached_property
    def _known_torque(self) -> ca.Function | None:
        make = getattr(self.module, "known_torque", None)
        return make() if make is not None else None

    def known_torque(self, q: Arg, qdot: Arg, F: Arg, known: Arg, s: Arg) -> Any | None:
        """The part of (3.7) without unknown parameters (a URDF robot's known dynamics),
        which a model-based law adds to Phi theta; None for a model without one (every
        model whose robot is unknown, as the paper's)."""
        f = self._known_torque
        return None if f is None else f(q, qdot, F, known, s)

    def Psi(self, q: Arg, qdot: Arg, F: Arg, known: Arg, s: Arg) -> Any:
        """Psi = J^-T Phi as an n x m matrix."""
        out = self.psi(q, qdot, F, known, s)
        return out if self.multi else out.T

    def state_labels(self) -> tuple[list[str], list[str]]:
        """Names of the joint coordinates and of their rates (``q``, ``qdot`` for one joint)."""
        return list(self.coordinates), [c + "dot" for c in self.coordinates]

    def component_names(self, base: str) -> list[str]:
        """``base`` for one joint, else ``base1`` ... ``basen`` (F1, F_d2, int_F_err1, tau2)."""
        return [base] if self.n == 1 else [f"{base}{i + 1}" for i in range(self.n)]

    def params(self, values: dict[str, float] | None = None) -> np.ndarray:
        """Parameter vector in ``parameters`` order: defaults overridden by ``values``.

        Raises ``ValueError`` for an unknown name or a non-finite value.
        """
        values = dict(values or {})
        unknown = set(values) - set(self.parameters)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)} for model {self.name}; "
                             f"expected some of {list(self.parameters)}")
        merged = {**self.defaults, **values}
        p = np.array([float(merged[n]) for n in self.parameters])
        if not np.all(np.isfinite(p)):
            bad = [n for n, v in zip(self.parameters, p, strict=True) if not np.isfinite(v)]
            raise ValueError(f"parameter(s) {', '.join(bad)} are not finite")
        bad = [f"{n} = {merged[n]:g}" for n in self.positive if not merged[n] > 0]
        if bad:
            raise ValueError(f"{', '.join(bad)}: declared positive by {self.name}'s file ([parameters])")
        return p

    def known_values(self, p: np.ndarray | Sequence[Any]) -> list[Any]:
        """The entries of ``p`` (numeric or CasADi) that the controller knows."""
        return [p[self.parameters.index(n)] for n in self.known]

    def group(self, name: str) -> str:
        """The model's own name (its THETA entry) of the parameter group ``name`` spells
        (``theta_index``); KeyError naming the groups otherwise."""
        return self.theta_names[self.theta_index(name)]

    def spelled(self, option: str, given: dict[str, object]) -> list[tuple[int, str, object]]:
        """``given`` {spelling of a group: value} as (group index, spelling, value), in its
        order: a spelling of no group, or two spellings of one group (one would silently
        win), is a ValueError of one line naming ``option``."""
        out: dict[int, tuple[int, str, object]] = {}
        for name, value in given.items():
            try:
                i = self.theta_index(name)
            except KeyError as err:
                raise ValueError(f"{option}: {err.args[0]}") from None
            if i in out:
                raise ValueError(f"{option}: {out[i][1]!r} and {name!r} name the same parameter group "
                                 f"{self.theta_names[i]!r}; give it once")
            out[i] = (i, name, value)
        return list(out.values())

    def theta_index(self, name: str) -> int:
        """Index of a regressor parameter group, by name, identifier or any spelling of
        the same expression (``d*k*delta/m`` for ``d*delta*k/m``: compared at random
        parameter values, ``apfc.expr.equivalent``)."""
        for names in (self.theta_names, self.theta_ids):
            if name in names:
                return names.index(name)
        from apfc import expr

        robot = getattr(self.module, "UNKNOWN_ROBOT", None)  # its entries name the robot's own parameters too
        symbols = list(self.parameters) + list(self.switches) + list(robot.symbols if robot else ())
        try:
            expr.function(name, symbols, "group")
        except expr.ExpressionError:
            pass
        else:
            for i, group in enumerate(self.theta_names):
                if expr.equivalent(name, group, symbols, "group"):
                    return i
        import difflib

        near = difflib.get_close_matches(name, self.theta_names, n=1)
        hint = f"did you mean {near[0]!r}? " if near else ""
        raise KeyError(f"{short(name)} is not a parameter group of {self.name}; {hint}"
                       f"groups are {', '.join(self.theta_names)}")


HEADER_PREFIX = "# Generated by `apfc derive`"
BODY_PREFIX = "# body sha256: "
MAX_MODULE = 16_000_000  # bytes
REQUIRED = ("NAME", "KNOWN", "UNKNOWN", "PARAMETERS", "DEFAULTS", "SWITCHES", "KNOWN_SWITCHES", "GUARDS",
            "THETA", "THETA_IDS", "THETA_SWITCHED", "GAMMA", "joint_space", "plant", "regressor", "psi",
            "theta", "guards")


def short(value: object, n: int = 80) -> str:
    """repr(value) cut to ``n`` characters: an error line never echoes a whole input."""
    text = repr(value)
    return text if len(text) <= n else text[:n - 3] + "..."


def shown(path: str | Path, n: int = 160) -> str:
    """A path as an error line shows it: printable (repr otherwise), and at most ``n``
    characters, its middle elided (the end names the file)."""
    text = str(path) if str(path).isprintable() else repr(str(path))
    return text if len(text) <= n else text[:n // 2 - 2] + "..." + text[-(n // 2 - 1):]


def is_sha256(value: object) -> bool:
    """Whether ``value`` is a SHA-256 as hexdigest() writes it."""
    return isinstance(value, str) and re.fullmatch(r"[0-9a-f]{64}", value) is not None


def is_path(model: str | Path) -> bool:
    """Whether ``model`` names a module by its path (else: a built-in, by name)."""
    text = str(model)
    return text.endswith(".py") or "/" in text or "\\" in text or bool(Path(text).suffix)


def verified_source(path: Path, sha256: str | None = None) -> str:
    """The text of a generated module, once it is shown to be one: a regular file of at
    most 16 MB, with apfc's header and a body whose SHA-256 is the one the header records
    (a hand edit or a truncated file fails) and, if ``sha256`` is given (a run's record),
    whose bytes have that SHA-256. The header's hash detects edits; it is not a
    signature: a generated module is Python code, load only those you generated."""
    where = shown(path)
    if path.suffix != ".py":
        hint = f"; derive it first: apfc derive {where} --out DIR" if path.suffix == ".toml" else ""
        raise ValueError(f"{where}: not a generated model (a .py file written by apfc derive){hint}")
    try:
        regular, exists = path.is_file(), path.exists()
    except OSError as err:  # a name too long for the system, a loop of links
        raise ValueError(f"{where}: cannot read: {err.strerror}") from None
    if not regular:
        if exists:  # a folder, a FIFO, a device: reading it could block or take a folder for a file
            kind = "a folder" if path.is_dir() else "not a regular file"
            raise ValueError(f"{where}: is {kind}, not a generated model (a .py file written by apfc derive)")
        raise ValueError(f"{where}: no such file (a generated model; derive one with apfc derive FILE.toml --out DIR)")
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_MODULE + 1)
    except OSError as err:
        raise ValueError(f"{where}: cannot read: {err.strerror}") from None
    if len(raw) > MAX_MODULE:
        raise ValueError(f"{where}: over {MAX_MODULE} bytes, not a generated model")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{where}: not a generated model (not UTF-8 text)") from None
    lines = text.splitlines(True)
    if not lines or not lines[0].startswith(HEADER_PREFIX):
        raise ValueError(f"{where}: not a generated model (no 'apfc derive' header); only modules "
                         "written by apfc derive are loaded")
    n = next((i for i, line in enumerate(lines[:12]) if line.startswith(BODY_PREFIX)), None)
    regen = next((line.split(": ", 1)[1].strip() for line in lines[:12] if line.startswith("# Regenerate with:")),
                 "apfc derive")
    if n is None:
        raise ValueError(f"{where}: written by an older apfc derive (no body hash); regenerate it with: {regen}")
    body = "".join(lines[n + 1:])
    if hashlib.sha256(body.encode()).hexdigest() != lines[n][len(BODY_PREFIX):].strip():
        raise ValueError(f"{where}: modified since apfc derive wrote it (its body hash does not match); "
                         f"regenerate it with: {regen}")
    if sha256 is not None and hashlib.sha256(raw).hexdigest() != sha256:
        raise ValueError(f"the model changed since this run was recorded (SHA-256 "
                         f"{hashlib.sha256(raw).hexdigest()[:12]}..., recorded {sha256[:12]}...)")
    return text


def _module(name: str, path: Path, sha256: str | None = None) -> ModuleType:
    """Run the verified text of a generated module (what was checked is what runs)."""
    text = verified_source(path, sha256)
    module = ModuleType(name)
    module.__file__ = str(path)
    try:
        exec(compile(text, str(path), "exec"), module.__dict__)  # noqa: S102 - verified above
    except Exception as err:  # noqa: BLE001 - a generated module that does not run: one line
        raise ValueError(f"{shown(path)}: a generated model that does not load ({type(err).__name__}: "
                         f"{str(err)[:200]})") from None
    missing = [a for a in REQUIRED if not hasattr(module, a)]
    if missing:
        raise ValueError(f"{shown(path)}: not a complete generated model (missing {', '.join(missing)})")
    return module


def load(model: str | Path | Model = "single_link", sha256: str | None = None) -> Model:
    """Load a built-in model by name, or a generated module by file path; both are
    verified first (``verified_source``; with ``sha256``, a run record's hash of the
    module's bytes, checked before anything of it runs)."""
    if isinstance(model, Model):
        return model
    text = str(model)
    if sha256 is not None and not is_sha256(sha256):
        raise ValueError(f"model_sha256: expected 64 hexadecimal digits, got {short(sha256)}")
    if is_path(text):
        path = Path(text)
        return Model(_module(f"apfc_model_{path.stem}", path, sha256))
    if text not in builtin_models():
        raise ValueError(f"unknown model {short(text)}; built-in models: {', '.join(builtin_models())}")
    import generated

    return Model(_module(f"generated.{text}", Path(generated.__file__).parent / f"{text}.py", sha256))


def file_may_name(model: str | Path, where: str) -> None:
    """Refuse a model path that a file's text names (a scenario file, a run record): a
    generated module is Python code that runs when loaded, so only a path the user gives
    (--model on the command line, or in Python) is loaded; a file may name a built-in."""
    if is_path(model):
        shown = str(model) if str(model).isprintable() else repr(str(model))
        raise ValueError(f"{where}: {shown[:300]} is a generated module (Python code, run when loaded); a file may "
                         f"name only a built-in model: give --model {shown[:300]} (or model= in Python) to load it")
