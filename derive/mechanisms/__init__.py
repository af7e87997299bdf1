"""Built-in mechanisms: every module here defines ``MECHANISM``; they are found by glob."""

from __future__ import annotations

import importlib
import pkgutil

from derive.mechanism import Mechanism


def builtin() -> dict[str, Mechanism]:
    """All built-in mechanisms by name, in sorted order."""
    found = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        mech = importlib.import_module(f"{__name__}.{info.name}").MECHANISM
        found[mech.name] = mech
    return found
