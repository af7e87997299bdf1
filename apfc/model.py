"""Load a generated mechanism module and expose its CasADi functions.

A model is either a built-in name (a module in ``generated/``) or the path of a
generated ``.py`` file. Loading never imports SymPy.
"""

from __future__ import annotations

import hashlib
from functools import cached_property
from pathlib import Path
from types import ModuleType

import numpy as np

__all__ = ["Model", "load", "builtin_models"]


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

    def __init__(self, module: ModuleType):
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
        if self.multi:
            self.joint = tuple(module.JOINT)
            self.q_range = None if q_range is None else tuple((float(a), float(b)) for a, b in q_range)
        else:
            self.joint = getattr(module, "JOINT", "revolute")
            self.q_range = None if q_range is None else (float(q_range[0]), float(q_range[1]))
        self.start = dict(getattr(module, "START", {}))  # the file's default q0, qdot0, F_d
        self.source = getattr(module, "__file__", self.name)

    def __repr__(self) -> str:
        return f"Model({self.name!r}, {len(self.theta_names)} regressor columns)"

    # The CasADi functions, built once on first use.
    @cached_property
    def joint_space(self):
        return self.module.joint_space()

    @cached_property
    def plant(self):
        return self.module.plant()

    @cached_property
    def regressor(self):
        return self.module.regressor()

    @cached_property
    def psi(self):
        return self.module.psi()

    @cached_property
    def theta(self):
        return self.module.theta()

    @cached_property
    def guards(self):
        return self.module.guards()

    @property
    def q_ranges(self):
        """An operating interval per joint, or None (``q_range`` is one pair for one joint)."""
        if self.q_range is None:
            return None
        return self.q_range if self.multi else (self.q_range,)

    def Phi(self, q, qdot, F, known, s):
        """The regressor as an n x m matrix (a one-joint module's column, transposed)."""
        out = self.regressor(q, qdot, F, known, s)
        return out if self.multi else out.T

    def Psi(self, q, qdot, F, known, s):
        """Psi = J^-T Phi as an n x m matrix."""
        out = self.psi(q, qdot, F, known, s)
        return out if self.multi else out.T

    def state_labels(self) -> tuple[list[str], list[str]]:
        """Names of the joint coordinates and of their rates (``q``, ``qdot`` for one joint)."""
        return list(self.coordinates), [c + "dot" for c in self.coordinates]

    def component_names(self, base: str) -> list[str]:
        """``base`` for one joint, else ``base1`` ... ``basen`` (F1, F_d2, int_F_err1, tau2)."""
        return [base] if self.n == 1 else [f"{base}{i + 1}" for i in range(self.n)]

    def params(self, values: dict | None = None) -> np.ndarray:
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
            bad = [n for n, v in zip(self.parameters, p) if not np.isfinite(v)]
            raise ValueError(f"parameter(s) {', '.join(bad)} are not finite")
        bad = [f"{n} = {merged[n]:g}" for n in self.positive if not merged[n] > 0]
        if bad:
            raise ValueError(f"{', '.join(bad)}: declared positive by {self.name}'s file ([parameters])")
        return p

    def known_values(self, p: np.ndarray):
        """The entries of ``p`` (numeric or CasADi) that the controller knows."""
        return [p[self.parameters.index(n)] for n in self.known]

    def theta_index(self, name: str) -> int:
        """Index of a regressor parameter group, by name, identifier or any spelling of
        the same expression (``d*k*delta/m`` for ``d*delta*k/m``: compared at random
        parameter values, ``apfc.expr.equivalent``)."""
        for names in (self.theta_names, self.theta_ids):
            if name in names:
                return names.index(name)
        from apfc import expr

        symbols = list(self.parameters) + list(self.switches)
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
        raise KeyError(f"{name!r} is not a parameter group of {self.name}; {hint}"
                       f"groups are {', '.join(self.theta_names)}")


HEADER_PREFIX = "# Generated by `apfc derive`"
BODY_PREFIX = "# body sha256: "
MAX_MODULE = 16_000_000  # bytes
REQUIRED = ("NAME", "KNOWN", "UNKNOWN", "PARAMETERS", "DEFAULTS", "SWITCHES", "KNOWN_SWITCHES", "GUARDS",
            "THETA", "THETA_IDS", "THETA_SWITCHED", "GAMMA", "joint_space", "plant", "regressor", "psi",
            "theta", "guards")


def verified_source(path: Path) -> str:
    """The text of a generated module, once it is shown to be one: a regular file of at
    most 16 MB, with apfc's header and a body whose SHA-256 is the one the header records
    (a hand edit or a truncated file fails). The hash detects edits; it is not a
    signature: a generated module is Python code, load only those you generated."""
    where = path if str(path).isprintable() else repr(str(path))
    if path.suffix != ".py":
        hint = f"; derive it first: apfc derive {where} --out DIR" if path.suffix == ".toml" else ""
        raise ValueError(f"{where}: not a generated model (a .py file written by apfc derive){hint}")
    if not path.is_file():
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
    return text


def _module(name: str, path: Path) -> ModuleType:
    """Run the verified text of a generated module (what was checked is what runs)."""
    text = verified_source(path)
    module = ModuleType(name)
    module.__file__ = str(path)
    try:
        exec(compile(text, str(path), "exec"), module.__dict__)  # noqa: S102 - verified above
    except Exception as err:  # a generated module that does not run: one line
        raise ValueError(f"{path}: a generated model that does not load ({type(err).__name__}: {err})") from None
    missing = [a for a in REQUIRED if not hasattr(module, a)]
    if missing:
        raise ValueError(f"{path}: not a complete generated model (missing {', '.join(missing)})")
    return module


def load(model: str | Path | Model = "single_link") -> Model:
    """Load a built-in model by name, or a generated module by file path; both are
    verified first (``verified_source``)."""
    if isinstance(model, Model):
        return model
    text = str(model)
    if text.endswith(".py") or "/" in text or "\\" in text or Path(text).suffix:
        path = Path(text)
        return Model(_module(f"apfc_model_{path.stem}", path))
    if text not in builtin_models():
        raise ValueError(f"unknown model {text!r}; built-in models: {', '.join(builtin_models())}")
    import generated

    return Model(_module(f"generated.{text}", Path(generated.__file__).parent / f"{text}.py"))
