"""The derivation's progress on stderr: which step of which mechanism is under way.

A mechanism of several joints takes seconds to a minute to derive; ``step`` names each
long step (kinematics, passive model, regressor, identity check, printing) with the
seconds since that mechanism's derivation began, while ``on`` (``apfc derive`` sets it on
a terminal, or with --progress). The lines go to stderr only: nothing derived or written
depends on them.
"""

from __future__ import annotations

import sys
import time

__all__ = ["on", "step"]

on = False  # print the steps (apfc derive sets it)
_began: dict[str, float] = {}  # mechanism name: when its first step began


def step(mechanism: str, what: str, first: bool = False) -> None:
    """Say that ``mechanism``'s step ``what`` begins ('apfc derive: planar_two_link:
    regressor (2.1 s)'); ``first``: the first step of its derivation (its clock starts)."""
    if not on:
        return
    now = time.perf_counter()
    if first or mechanism not in _began:
        _began[mechanism] = now
    print(f"apfc derive: {mechanism}: {what} ({now - _began[mechanism]:.1f} s)", file=sys.stderr, flush=True)
