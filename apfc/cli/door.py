"""The one door of every ``apfc`` command.

Every sub-command, those to come included, runs through ``main`` here, which owns what no
command should handle on its own:

- SIGINT and SIGTERM at any moment, from the first line of the command on (the imports of
  NumPy and CasADi included): one line, exit status 130 or 143. A signal that code under
  the door swallowed (CasADi and NumPy turn one that lands inside them into a RuntimeError
  or a SystemError) is still the command's end: the command's record of signals
  (``apfc.stops.pending``) is read when it returns, and whatever it raised after a signal
  is reported as the signal. After a signal, nothing else reaches stderr but that line.
- A wall-time budget (``DEFAULT_SECONDS``) on every simulation a command starts that sets
  none itself (``apfc.stops.budget``): a nominal run behind default gains, a held run of
  ``apfc analyze``, a study's runs.
- A full disk or a file-size limit: one line naming the file, exit 1.
- Out of memory, an expression nested too deeply: one line.
- Python warnings: one line each (``apfc CMD: warning: ...``), never a source line.
- Anything else that escapes a command (a bug of apfc): one line saying so, exit 1;
  ``APFC_TRACEBACK=1`` shows the traceback.

A command reports a stop by raising ``apfc.stops.Interrupted`` (with what it saved, as
its message) or by returning 130 or 143 after its own line; a command's own refusals
(exit 2) and failures (exit 1) are its own lines. This module imports only the standard
library at its top, so that the door is shut before anything heavy loads.
"""

from __future__ import annotations

import errno
import os
import signal
import sys
import threading

__all__ = ["DEFAULT_SECONDS", "main"]

DEFAULT_SECONDS = 600.0  # wall time of one simulation a command starts, unless it says otherwise
_FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


def main(argv: list[str] | None = None) -> int:
    """The ``apfc`` command (``argv``: its arguments; default ``sys.argv[1:]``): the exit status."""
    from apfc import stops  # standard library only (apfc's own __init__ loads nothing)

    args = list(sys.argv[1:] if argv is None else argv)
    name = _command(args)
    with stops.recording(), _OneLine(name) as out, stops.budget(DEFAULT_SECONDS):
        handlers = _Handlers()
        try:
            try:  # the handlers go in inside it: a signal from their first moment on lands in here
                handlers.install()
                from apfc.cli.commands import dispatch

                code = dispatch(args)
                if stops.pending() and code not in (130, 143):  # a signal the command swallowed
                    stops.check()
                sys.stdout.flush()  # a full disk under stdout is the command's failure, not Python's at exit
                return code
            except SystemExit as err:  # argparse: --help, or its one-line usage error (printed)
                if stops.pending():
                    return out.interrupted(None)
                return err.code if isinstance(err.code, int) else (0 if err.code is None else 1)
            except KeyboardInterrupt as err:
                return out.interrupted(err)
            except BaseException as err:  # noqa: BLE001 - the one net under every command
                if stops.pending():  # a signal that landed inside CasADi or NumPy
                    return out.interrupted(None)
                return out.failed(err)
        except KeyboardInterrupt as err:  # a signal while the door was saying another outcome
            return out.interrupted(err)
        finally:
            if argv is None and hasattr(signal, "pthread_sigmask"):
                # the command is done (its outputs whole, its status decided): a signal from now
                # on stays pending, as Python shuts down (which resets the handlers) it would kill
                # the process with no line
                signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
            handlers.restore()


def _command(args: list[str]) -> str:
    """The sub-command's name for messages ('apfc simulate: ...'), or '' before one."""
    for a in args:
        if not a.startswith("-"):
            return a if a.isidentifier() and len(a) <= 20 else ""
    return ""


class _Handlers:
    """SIGINT and SIGTERM raise ``Interrupted`` (the first one; later ones only wait for its
    clean-up), recorded for the command (main thread only: elsewhere Python cannot)."""

    def __init__(self):
        self._saved: dict = {}

    def install(self) -> None:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._saved[sig] = signal.signal(sig, self._raise)

    @staticmethod
    def _raise(signum, frame):
        from apfc import stops

        first = stops.pending() is None
        reason = stops.record(signum)
        if first:
            raise stops.Interrupted(reason)

    def restore(self) -> None:
        for sig, old in self._saved.items():
            signal.signal(sig, old)
        self._saved.clear()


class _Guard:
    """sys.stderr while a command runs: once a signal is pending, what the code under the
    door writes is dropped (CasADi's report of an interrupted evaluation, a line a command
    printed while unwinding): the door's line is the only one."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        from apfc import stops

        if stops.pending():
            return len(text)
        return self._stream.write(text)

    def __getattr__(self, attr):
        return getattr(self._stream, attr)


class _OneLine:
    """stderr guarded, warnings as one line each, and the door's own lines."""

    def __init__(self, name: str):
        self.prefix = f"apfc {name}:" if name else "apfc:"
        self._seen: set = set()

    def __enter__(self):
        import warnings

        self._warnings = warnings.catch_warnings()
        self._warnings.__enter__()
        warnings.showwarning = self._warning  # what Python's filters show, as one line each
        self._stderr, sys.stderr = sys.stderr, _Guard(sys.stderr)
        return self

    def __exit__(self, *exc):
        self._warnings.__exit__(*exc)
        if isinstance(sys.stderr, _Guard):
            sys.stderr = self._stderr

    def _warning(self, message, category, filename, lineno, file=None, line=None):
        from apfc import stops

        text = _first_line(message)
        if stops.pending():  # after a signal: the door's line only (an import cut short leaves files open)
            return
        if text not in self._seen:
            self._seen.add(text)
            self._print(f"{self.prefix} warning: {text}")

    def _print(self, line: str) -> None:
        try:
            self._stderr.write(line + "\n")
            self._stderr.flush()
        except (OSError, ValueError):  # stderr itself is gone: nothing left to tell
            pass

    def interrupted(self, err) -> int:
        """One line for a stop by SIGINT or SIGTERM; 130 or 143."""
        from apfc import stops

        reason = stops.pending() or getattr(err, "reason", None)
        if reason not in stops.EXIT:
            reason = "SIGTERM" if getattr(err, "signum", None) == signal.SIGTERM else "SIGINT"
        detail = _first_line(err) if err is not None and err.args else ""
        words = stops.WORDS[reason]
        if detail.startswith(words):  # the command's message starts with what the door says
            detail = detail[len(words):].lstrip(":; ")
        self._print(f"{self.prefix} {words}" + (f": {detail}" if detail and detail != words else ""))
        return stops.EXIT[reason]

    def failed(self, err: BaseException) -> int:
        """One line for what escaped a command; its exit status."""
        if isinstance(err, BrokenPipeError):  # `apfc ... | head`: the reader left; say nothing
            _quiet_stdout()
            return 141
        if isinstance(err, OSError):
            try:  # what stdout holds, or nothing: never Python's 'Exception ignored' at exit
                sys.stdout.flush()
            except (OSError, ValueError):
                _quiet_stdout()
            where = f" {_shown(err.filename)}" if getattr(err, "filename", None) else ""
            why = err.strerror or _first_line(err)
            if err.errno in _FULL:
                self._print(f"{self.prefix} error: cannot write{where}: {why} (a full disk or a file-size limit); "
                            "the files written so far are whole, the others absent")
            else:
                self._print(f"{self.prefix} error: cannot write or read{where}: {why}")
            return 1
        if isinstance(err, MemoryError):
            self._print(f"{self.prefix} error: out of memory; give a shorter duration, a larger output interval or "
                        "fewer rows")
            return 1
        if isinstance(err, RecursionError):
            self._print(f"{self.prefix} error: an input is nested too deeply to read")
            return 2
        if isinstance(err, ValueError):  # a refusal a command left to the door
            self._print(f"{self.prefix} error: {_first_line(err)}")
            return 2
        if os.environ.get("APFC_TRACEBACK"):
            import traceback

            traceback.print_exception(err, file=self._stderr)
        self._print(f"{self.prefix} internal error: {type(err).__name__}: {_first_line(err)} (a bug of apfc; "
                    "APFC_TRACEBACK=1 shows where)")
        return 1


def _first_line(err) -> str:
    text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
    lines = text.strip().splitlines()
    text = lines[0].strip() if lines else type(err).__name__
    return text if len(text) <= 500 else text[:497] + "..."


def _shown(path, n: int = 160) -> str:
    """A file name as one line shows it: printable, its middle elided past ``n`` characters."""
    text = str(path) if str(path).isprintable() else repr(str(path))
    return text if len(text) <= n else text[:n // 2 - 2] + "..." + text[-(n // 2 - 1):]


def _quiet_stdout() -> None:
    """After a broken pipe: stdout to /dev/null, so that Python's own flush at exit is quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
