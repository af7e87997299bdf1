"""Stopping a run cleanly: Ctrl-C, SIGTERM and a wall-time budget.

CasADi checks Python's signals at every function evaluation, and an exception a handler
raises there becomes a solver failure, which the simulator would retry: a Ctrl-C used to
be swallowed ("rhs failed: KeyboardInterrupt") and the run went on. So while a run lasts,
the handlers here record why it must stop and raise KeyboardInterrupt; the simulator asks
``reason`` before retrying anything and stops with the rows it has. CasADi's own report of
the interrupted evaluation is dropped from stderr once a stop is pending.
"""

from __future__ import annotations

import signal
import sys
import threading

__all__ = ["Stops"]

NAMES = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}
EXIT = {"SIGINT": 130, "SIGTERM": 143}  # 128 + the signal number, as shells report it


class _Filtered:
    """sys.stderr without CasADi's '... failed: KeyboardInterrupt' lines while stopping
    (CasADi writes such a line in pieces: they are held until the line is complete)."""

    def __init__(self, stream, stops):
        self._stream, self._stops, self._held = stream, stops, ""

    def write(self, text):
        if not (self._stops.reason or self._held):
            return self._stream.write(text)
        self._held += text
        *lines, self._held = self._held.split("\n")
        for line in lines:
            if not ("failed:" in line and ("KeyboardInterrupt" in line or line.rstrip().endswith("failed:"))):
                self._stream.write(line + "\n")
        return len(text)

    def __getattr__(self, name):
        return getattr(self._stream, name)


class Stops:
    """A context in which SIGINT, SIGTERM and (with ``max_seconds``) SIGALRM stop a run.

    Handlers are installed in the main thread only (elsewhere Python cannot); there the
    wall-time budget is still checked between solver calls by the simulator.
    """

    def __init__(self, max_seconds: float | None = None):
        self.max_seconds, self.reason = max_seconds, None
        self.armed = False  # inside a solver call: only there does a signal raise
        self._saved: dict = {}

    def _handler(self, signum, frame):
        if self.reason:  # the first stop wins; later signals must not break its clean-up
            return
        self.reason = NAMES.get(signum, "time budget")
        if self.armed:  # abort the CVODES call; elsewhere the simulator sees the reason
            raise KeyboardInterrupt  # between two of its steps, with its state consistent

    def __enter__(self) -> Stops:
        self.reason = None
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._saved[sig] = signal.signal(sig, self._handler)
            if self.max_seconds and hasattr(signal, "setitimer"):
                self._saved[signal.SIGALRM] = signal.signal(signal.SIGALRM, self._handler)
                signal.setitimer(signal.ITIMER_REAL, self.max_seconds)
        self._stderr, sys.stderr = sys.stderr, _Filtered(sys.stderr, self)
        return self

    def __exit__(self, *exc) -> None:
        held = sys.stderr._held if isinstance(sys.stderr, _Filtered) else ""
        if held and not ("failed:" in held or "KeyboardInterrupt" in held):
            self._stderr.write(held)
        if signal.SIGALRM in self._saved:
            signal.setitimer(signal.ITIMER_REAL, 0)
        for sig, old in self._saved.items():
            signal.signal(sig, old)
        self._saved.clear()
        sys.stderr = self._stderr
        reported = getattr(exc[1], "reason", None) == self.reason  # a stop the run raised for it
        if self.reason in ("SIGINT", "SIGTERM") and not reported:
            # the signal came after the run's last look at ``reason`` (the run ended, or
            # failed for another cause): deliver it again to the handler now in place, so
            # that the caller (a study's loop) is not left unaware of it
            signal.raise_signal(signal.SIGINT if self.reason == "SIGINT" else signal.SIGTERM)

    @property
    def exit_code(self) -> int:
        """The exit status a command should end with for this stop."""
        return EXIT.get(self.reason, 1)
