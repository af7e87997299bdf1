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

__all__ = ["Interrupted", "Stops", "budget", "check", "deferred", "pending", "record", "recording"]

NAMES = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}
EXIT = {"SIGINT": 130, "SIGTERM": 143}  # 128 + the signal number, as shells report it
WORDS = {"SIGINT": "interrupted (SIGINT)", "SIGTERM": "terminated (SIGTERM)"}

# The command's record of SIGINT and SIGTERM: while a command runs (``recording``, opened by
# the door of ``apfc.cli``), every apfc handler (the door's, a run's Stops, a study's
# deferral) writes the first signal here, so that code which catches an exception to fall
# back on something (a solver failure read as "unstable", a row marked failed) can ask
# whether a signal caused it, and the door can refuse to report as done a command that a
# signal cut short. Outside a command (the library in a notebook) nothing is recorded: an
# old Ctrl-C must not stop the next run.
_received: list[str] = []
_recording: list[bool] = [False]
_budget: list[float | None] = [None]


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM (``reason``): the command stops with ``exit_code`` (130 or 143)."""

    def __init__(self, reason: str = "SIGINT", message: str = ""):
        super().__init__(message or WORDS.get(reason, reason))
        self.reason = reason
        self.signum = signal.SIGTERM if reason == "SIGTERM" else signal.SIGINT
        self.exit_code = EXIT.get(reason, 130)


def record(signum) -> str:
    """Write ``signum`` into the command's record (the first one stays); its name."""
    name = NAMES.get(signum, "SIGINT")
    if _recording[0] and not _received:
        _received.append(name)
    return name


class recording:
    """The lifetime of a command: signals are recorded (``pending``), from none."""

    def __enter__(self):
        _received.clear()
        self._old, _recording[0] = _recording[0], True
        return self

    def __exit__(self, *exc):
        _recording[0] = self._old
        if not self._old:  # the command is over: its signals with it
            _received.clear()


def pending() -> str | None:
    """'SIGINT' or 'SIGTERM' if this process received one through apfc's handlers."""
    return _received[0] if _received else None


def check() -> None:
    """Raise ``Interrupted`` if a signal was received: call it before falling back on
    anything after a failure a signal may have caused (CasADi and NumPy turn a signal that
    lands inside them into a RuntimeError or a SystemError)."""
    if _received:
        raise Interrupted(_received[0])


class deferred:
    """SIGINT and SIGTERM recorded, not raised, inside this context (main thread only): for
    work that checks ``pending`` at safe points (a study between its runs), since a signal
    raised inside CasADi can be swallowed there. A run's own Stops take over during the run
    and record a signal here too."""

    def __enter__(self):
        self._saved = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._saved[sig] = signal.signal(sig, lambda signum, frame: record(signum))
        return self

    def __exit__(self, *exc):
        for sig, old in self._saved.items():
            signal.signal(sig, old)
        self._saved.clear()


class budget:
    """The wall-time budget, s, of every run that gives none itself (``Simulator.max_seconds``
    None) while this context lasts; ``budget.default()`` reads it (None: no limit). Every
    command sets one (``apfc.cli.door``), so that no simulation a command starts can run
    for ever; the library alone sets none."""

    def __init__(self, seconds: float | None):
        self.seconds = seconds

    @staticmethod
    def default() -> float | None:
        return _budget[0]

    def __enter__(self):
        self._old, _budget[0] = _budget[0], self.seconds
        return self

    def __exit__(self, *exc):
        _budget[0] = self._old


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
        self.max_seconds = max_seconds
        self.reason: str | None = None  # what stopped the run: a signal's name or a budget
        self.armed = False  # inside a solver call: only there does a signal raise
        self._saved: dict = {}

    def _handler(self, signum, frame):
        if self.reason:  # the first stop wins; later signals must not break its clean-up
            return
        self.reason = record(signum) if signum in NAMES else "time budget"
        if self.armed:  # abort the CVODES call; elsewhere the simulator sees the reason
            raise KeyboardInterrupt  # between two of its steps, with its state consistent

    def __enter__(self) -> Stops:
        self.reason = pending()  # a command a signal already cut short starts no run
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
        return EXIT.get(self.reason or "", 1)
