"""The paper's force controllers, one module each."""

from apfc.controllers.adaptive import Adaptive
from apfc.controllers.base import Controller, Signals
from apfc.controllers.nonadaptive import NonAdaptive
from apfc.controllers.pi import PI
from apfc.controllers.sampled import Sampled

CONTROLLERS = {"pi": PI, "nonadaptive": NonAdaptive, "adaptive": Adaptive}


def make(name: str, **options) -> Controller:
    """A controller by name ('pi', 'nonadaptive', 'adaptive') with its paper defaults."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose one of {sorted(CONTROLLERS)}")
    return CONTROLLERS[name](**options)


__all__ = ["Controller", "Signals", "PI", "NonAdaptive", "Adaptive", "Sampled", "CONTROLLERS", "make"]
