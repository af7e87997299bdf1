"""Load a generated mechanism module and expose its CasADi functions.

A model is either a built-in name (a module in ``generated/``) or the path of a
generated ``.py`` file. Loading never imports SymPy.
"""

from __future__ import annotations

import importlib
import importlib.util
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
        ``"revolute"`` (q in rad, tau in N m) or ``"prismatic"`` (q in m, tau in N).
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
        self.joint = getattr(module, "JOINT", "revolute")
        q_range = getattr(module, "Q_RANGE", None)
        self.q_range = None if q_range is None else (float(q_range[0]), float(q_range[1]))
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
            raise ValueError(f"parameter(s) {bad} are not finite")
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
        raise KeyError(f"{name!r} is not a parameter group of {self.name}; "
                       f"groups are {list(self.theta_names)}")


def load(model: str | Path | Model = "single_link") -> Model:
    """Load a built-in model by name, or a generated module by file path."""
    if isinstance(model, Model):
        return model
    text = str(model)
    if text.endswith(".py") or "/" in text or "\\" in text:
        path = Path(text)
        if not path.is_file():
            raise FileNotFoundError(f"no generated model at {path}")
        spec = importlib.util.spec_from_file_location(f"apfc_model_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return Model(module)
    if text not in builtin_models():
        raise ValueError(f"unknown model {text!r}; built-in models: {builtin_models()}")
    return Model(importlib.import_module(f"generated.{text}"))
