"""apfc: adaptive pure force control, from symbols to simulation (run time: CasADi + numpy).

The names below load on first use (PEP 562), so that ``import apfc.cli`` loads neither
NumPy nor CasADi before the command's signal handlers are in place (``apfc.cli.door``).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING

__all__ = ["PI", "Adaptive", "NonAdaptive", "Controller", "Signals", "make", "Sensor", "Model", "load",
           "builtin_models", "Event", "Result", "SimulationError", "Simulator", "simulate", "sweep", "analyze"]
__version__ = "0.1.0"

_HOME = {"analyze": "apfc.analyze", "Sensor": "apfc.closed_loop", "PI": "apfc.controllers",
         "Adaptive": "apfc.controllers", "Controller": "apfc.controllers", "NonAdaptive": "apfc.controllers",
         "Signals": "apfc.controllers", "make": "apfc.controllers", "Model": "apfc.model",
         "builtin_models": "apfc.model", "load": "apfc.model", "Event": "apfc.result", "Result": "apfc.result",
         "SimulationError": "apfc.simulate", "Simulator": "apfc.simulate", "simulate": "apfc.simulate",
         "sweep": "apfc.study"}

if TYPE_CHECKING:
    from apfc.analyze import analyze
    from apfc.closed_loop import Sensor
    from apfc.controllers import PI, Adaptive, Controller, NonAdaptive, Signals, make
    from apfc.model import Model, builtin_models, load
    from apfc.result import Event, Result
    from apfc.simulate import SimulationError, Simulator, simulate
    from apfc.study import sweep


def __getattr__(name: str) -> object:
    if name in _HOME:
        value = getattr(importlib.import_module(_HOME[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'apfc' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def _function(name: str) -> property:
    """``apfc.NAME`` is the function even once the submodule of that name is loaded (which
    would otherwise bind the module there), as with the eager import this replaces."""
    return property(lambda self: getattr(importlib.import_module(_HOME[name]), name), lambda self, value: None)


class _Package(types.ModuleType):
    simulate = _function("simulate")
    analyze = _function("analyze")


sys.modules[__name__].__class__ = _Package
