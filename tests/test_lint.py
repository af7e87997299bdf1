"""Lint and types hold on every change (issue 33): ``ruff check`` and ``mypy`` pass on the
code as pyproject.toml configures them ([tool.ruff], [tool.mypy]: the rules, the level
each part of the code is held to, and why each rule turned off is off).

Both run as the installed tools (the ``test`` extra pins their lower bounds), from the
repository's root, so CI runs exactly what a developer runs by hand."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_ruff_finds_nothing():
    """Catches: a change that breaks a configured lint rule (an unused import, a zip without
    strict=, a line past 120 characters, a mutable default, ...)."""
    res = _run("ruff", "check", "--no-cache", ".")
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]


def test_mypy_finds_nothing():
    """Catches: a type error anywhere in apfc/ or derive/ (function bodies included), and
    an unannotated or half-annotated function of the public API's modules."""
    res = _run("mypy")
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert "Success: no issues found" in res.stdout
