"""Built-in mechanisms: every ``*.toml`` file in this folder, found by glob."""

from __future__ import annotations

from pathlib import Path

from derive.mechanism import Mechanism, MultiMechanism
from derive.mechfile import load
from derive.robotfile import RobotMechanism

FOLDER = Path(__file__).resolve().parent


def files() -> list[Path]:
    """The built-in mechanism files, sorted by name."""
    return sorted(FOLDER.glob("*.toml"))


def builtin() -> dict[str, Mechanism | MultiMechanism | RobotMechanism]:
    """All built-in mechanisms by name, in sorted file order."""
    found: dict[str, Mechanism | MultiMechanism | RobotMechanism] = {}
    for path in files():
        mech = load(path, source=f"derive/mechanisms/{path.name}")
        if mech.name in found:
            raise ValueError(f"{path.name}: mechanism name {mech.name!r} is used twice")
        found[mech.name] = mech
    return found
