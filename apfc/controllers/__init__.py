"""The paper's force controllers, one module each."""

from apfc.controllers.adaptive import Adaptive
from apfc.controllers.base import Controller, Signals, import_law
from apfc.controllers.nonadaptive import NonAdaptive
from apfc.controllers.pi import PI
from apfc.controllers.sampled import Sampled

CONTROLLERS = {"pi": PI, "nonadaptive": NonAdaptive, "adaptive": Adaptive}


def make(name: str, **options: object) -> Controller:
    """A controller by name ('pi', 'nonadaptive', 'adaptive') with its paper defaults, or
    a law of your own named 'MODULE:CLASS' (``import_law``: imports, that is runs, MODULE)."""
    if ":" in name:
        return import_law(name)(**options)  # its failures are one line naming it (``checked``)
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose one of {sorted(CONTROLLERS)} or MODULE:CLASS")
    return CONTROLLERS[name](**options)


__all__ = ["Controller", "Signals", "PI", "NonAdaptive", "Adaptive", "Sampled", "CONTROLLERS", "import_law", "make"]
