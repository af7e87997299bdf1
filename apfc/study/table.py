"""The table a study writes: a CSV read on start (resume), appended and fsynced run by run,
rewritten whole in plan order at the end (and copied to Parquet where pyarrow is)."""

from __future__ import annotations

import contextlib
import csv
import os
from pathlib import Path

from apfc.study.axes import SweepError
from apfc.study.runs import KEY, LEGACY_KEY

__all__ = ["Table", "parquet", "typed"]


def _cell(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v)


MAX_TABLE = 1 << 30  # bytes: a study's table is read whole on resume


class _Lock:
    """One writer per table: an exclusive ``flock`` on ``.<name>.lock`` beside it, held
    while the study runs (the kernel releases it if the process dies, so a killed study
    leaves no stale lock), the file removed when released."""

    def __init__(self, table: Path):
        self.path = table.with_name(f".{table.name}.lock")
        self.fd = None
        try:
            import fcntl
        except ImportError:  # no flock on this system: one writer is not enforced
            return
        table.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise SweepError(f"--out: {table} is being written by another study (it holds {self.path}); "
                                 "wait for it to finish, or give another --out") from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:  # not a lock file its previous holder removed meanwhile
                self.fd = fd
                return
            os.close(fd)

    def release(self) -> None:
        if self.fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.path)
            os.close(self.fd)
            self.fd = None


class Table:
    """The CSV a study writes: read on start (resume), appended run by run, flushed. It is
    locked against a second study from construction to ``close`` (or ``release``)."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = Path(path), columns
        self.rows: dict[str, dict] = {}
        self._lock = _Lock(self.path)
        try:
            if self.path.exists():
                self._read()
            self._rewrite()  # whole rows only: a run cut off while being written is dropped
            self._fh = open(self.path, "a", newline="")  # noqa: SIM115 - the table's, open until close()
        except BaseException:
            self._lock.release()
            raise
        self._writer = csv.writer(self._fh)

    def _read(self) -> None:
        """The rows of a table written before. A last line without its line end (the
        study was killed, or the disk filled, while appending it) is a cut-off row and is
        dropped, whatever it still holds; a byte-order mark (a spreadsheet's save) is
        skipped."""
        try:
            if not self.path.is_file():
                raise SweepError(f"--out: {self.path} is not a regular file")
            if self.path.stat().st_size > MAX_TABLE:
                raise SweepError(f"--out: {self.path} is over {MAX_TABLE} bytes, not a table this study wrote")
            text = self.path.read_bytes().decode("utf-8-sig")
        except (OSError, UnicodeDecodeError) as err:
            raise SweepError(f"--out: cannot read {self.path}: {getattr(err, 'strerror', None) or err}") from None
        lines = text.splitlines(keepends=True)
        if lines and not lines[-1].endswith(("\n", "\r")):
            lines.pop()  # cut off while being written
        try:
            reader = csv.reader(lines)
            header = next(reader, None)
            if header is None:
                return
            if header[-1:] == [LEGACY_KEY] and self.columns[-1:] == [KEY] and header[:-1] == self.columns[:-1]:
                header = list(self.columns)  # a table of an earlier version: its key, renamed on rewrite
            if header != self.columns:
                shown = ", ".join(header)
                raise SweepError(f"--out: {self.path} holds another study (its columns are "
                                 f"{shown if len(shown) <= 300 else shown[:297] + '...'}); give another --out")
            for cells in reader:
                if len(cells) == len(self.columns) and cells[-1] and cells[-1] not in self.rows:
                    self.rows[cells[-1]] = dict(zip(self.columns, cells, strict=True))
        except csv.Error as err:
            raise SweepError(f"--out: cannot read {self.path}: {err}") from None

    def release(self) -> None:
        """Close the table without rewriting it, and let another study have it."""
        self._fh.close()
        self._lock.release()

    def _rewrite(self, order: list[str] | None = None) -> None:
        from apfc.files import atomic

        keys = list(self.rows)
        if order is not None:
            known = [k for k in order if k in self.rows]
            keys = known + [k for k in keys if k not in set(known)]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic(self.path, newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for k in keys:
                w.writerow([self.rows[k][c] for c in self.columns])

    def drop(self, keys) -> None:
        """Forget rows (already removed from ``rows``): the file is rewritten without them."""
        self._fh.close()
        self._rewrite()
        self._fh = open(self.path, "a", newline="")  # noqa: SIM115 - the table's, open until close()
        self._writer = csv.writer(self._fh)

    def add(self, row: dict) -> None:
        cells = {c: _cell(row.get(c, "")) for c in self.columns}
        self._writer.writerow([cells[c] for c in self.columns])
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.rows[cells[self.columns[-1]]] = cells

    def close(self, order: list[str]) -> None:
        """Rewrite the table in ``order`` (atomically) and let another study have it. An
        OSError (a full disk) leaves the appended file as it is, its last row perhaps cut
        (a resume drops that row), and is raised."""
        try:
            with contextlib.suppress(OSError):  # bytes of a failed append: the rewrite has every row
                self._fh.close()
            self._rewrite(order)
        finally:
            self._lock.release()


def parquet(path: Path, table: list[dict], columns: list[str]) -> Path | None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    out = path.with_suffix(".parquet")
    data = {c: [row[c] for row in table] for c in columns}
    pq.write_table(pa.table(data), out)
    return out


def typed(row: dict) -> dict:
    """A table row with numbers as numbers and empty cells as None."""
    out = {}
    for k, v in row.items():
        if k in ("status", "message", KEY, LEGACY_KEY):
            out[k] = v
        elif v == "" or v is None:
            out[k] = None
        elif k == "contacts":
            out[k] = int(v)
        else:
            out[k] = float(v)
    return out
