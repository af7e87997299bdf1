"""The analysis's refusals, one line each: no operating point, a scenario the analysis does
not cover, a held run that does not reach its end."""

from __future__ import annotations

__all__ = ["AnalysisError", "HeldRunError"]


class AnalysisError(ValueError):
    """No operating point, or a scenario the analysis does not cover: one line."""


class HeldRunError(AnalysisError):
    """The held run did not reach its end: it diverged or failed (``exit_code`` 1) or was
    stopped (by its budget, 1, or a signal, 130 or 143)."""

    def __init__(self, message: str, exit_code: int, stopped: bool):
        super().__init__(message)
        self.exit_code, self.stopped = exit_code, stopped
