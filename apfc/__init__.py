"""apfc: adaptive pure force control, from symbols to simulation (run time: CasADi + numpy)."""

from apfc.analyze import analyze
from apfc.closed_loop import Sensor
from apfc.controllers import PI, Adaptive, Controller, NonAdaptive, Signals, make
from apfc.model import Model, builtin_models, load
from apfc.result import Event, Result
from apfc.simulate import SimulationError, Simulator, simulate
from apfc.study import sweep

__all__ = ["PI", "Adaptive", "NonAdaptive", "Controller", "Signals", "make", "Sensor", "Model", "load", "builtin_models",
           "Event", "Result", "SimulationError", "Simulator", "simulate", "sweep", "analyze"]
__version__ = "0.1.0"
