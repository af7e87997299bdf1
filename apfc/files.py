"""Output files: checked before any work, written whole or not at all.

Every output (CSV, events, run record, figures) is written to a temporary file in the
same folder and renamed into place, so a reader, or an interrupted run, never sees a
partial file: the old file stays until the new one is complete.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic", "check_writable", "memory_available", "reap"]

STALE = 3600.0  # s: a temporary file of an older apfc (no process id in its name) this old is left over


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True  # another user's process: not ours to judge
    return True


def reap(folder: str | Path, prefix: str, suffix: str = "") -> int:
    """Remove what a killed apfc process left in ``folder``: the files or folders named
    ``PREFIX<pid>-...SUFFIX`` whose process is gone (SIGKILL runs no clean-up), and those of an
    older apfc (no process id) untouched for ``STALE`` seconds. Returns how many."""
    import shutil
    import time

    removed = 0
    try:
        entries = list(Path(folder).glob(f"{prefix}*{suffix}"))
    except OSError:
        return 0
    for entry in entries:
        rest = entry.name[len(prefix):]
        head, dash, _ = rest.partition("-")
        try:
            if dash and head.isdigit():
                if _alive(int(head)):
                    continue
            elif time.time() - entry.lstat().st_mtime < STALE:
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink()
            removed += 1
        except OSError:
            continue
    return removed


@contextlib.contextmanager
def atomic(path: str | Path, mode: str = "w", **open_args):
    """Open a temporary file beside ``path`` (``.NAME.<pid>-XXXX.tmp``: hidden, and named
    after this process, so that the next write of ``path`` removes one a killed process
    left); on success rename it to ``path``."""
    path = Path(path)
    reap(path.parent, f".{path.name}.", ".tmp")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}-", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # as open() would create it, not mkstemp's 0600
        with os.fdopen(fd, mode, **open_args) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_writable(*paths: str | Path) -> None:
    """Raise ValueError (one line) unless each path can be written as a regular file:
    not empty, not a folder or a device, its folder existing and writable (tried with a
    temporary file there: this also refuses /proc and /sys)."""
    for given in paths:
        if not str(given).strip():
            raise ValueError("--out: empty path")
        path = Path(given)
        if path.exists() and not path.is_file():
            kind = "a folder" if path.is_dir() else "not a regular file"
            raise ValueError(f"{path}: is {kind}; give the path of a file to write")
        parent = path.parent
        if not parent.is_dir():
            what = "is not a folder" if parent.exists() else "does not exist"
            raise ValueError(f"{path}: cannot write: {parent} {what}")
        try:
            with tempfile.TemporaryFile(dir=parent):
                pass
        except OSError as err:
            raise ValueError(f"{path}: cannot write in {parent}: {err.strerror}") from None


def memory_available() -> float | None:
    """GB of memory the system can give a process now (Linux's MemAvailable), or None
    where that is not known."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024 / 1e9
    except (OSError, ValueError, IndexError):
        pass
    return None
