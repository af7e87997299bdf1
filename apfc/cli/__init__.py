"""The ``apfc`` command line (``apfc.cli.main``); ``python -m apfc.cli`` runs it."""

from apfc.cli.main import main

__all__ = ["main"]
