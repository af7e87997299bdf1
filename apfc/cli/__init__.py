"""The ``apfc`` command line; ``main`` is its one door (``apfc.cli.door``), which loads
nothing heavy before its signal handlers are in place; ``python -m apfc.cli`` runs it."""

from apfc.cli.door import main

__all__ = ["main"]
