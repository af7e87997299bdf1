"""Read a file as every reader of derive/ does: a regular file only (not /dev/zero, a
FIFO, a folder), opened without blocking, and no more than a limit of bytes; any failure
is one line, raised as the caller's error class."""

from __future__ import annotations

import os
import stat
from pathlib import Path


def read_bounded(path: str | Path, where: str, limit: int, error: type[Exception]) -> bytes:
    """The bytes of ``path`` (at most ``limit``), or ``error("<where>: ...")``."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise error(f"{where}: not a regular file")
            with os.fdopen(fd, "rb", closefd=False) as fh:
                raw = fh.read(limit + 1)
        finally:
            os.close(fd)
    except OSError as err:
        raise error(f"{where}: cannot read: {err.strerror}") from None
    if len(raw) > limit:
        raise error(f"{where}: file is over {limit} bytes (the limit)")
    return raw
