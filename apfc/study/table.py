"""The table a study writes: a CSV read on start (resume), appended and fsynced run by run,
rewritten whole in plan order at the end (and copied to Parquet where pyarrow is)."""

from __future__ import annotations

import csv
import os
from pathlib import Path

from apfc.study.axes import SweepError

__all__ = ["Table", "parquet", "typed"]


def _cell(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v)


class Table:
    """The CSV a study writes: read on start (resume), appended run by run, flushed."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = Path(path), columns
        self.rows: dict[str, dict] = {}
        if self.path.exists():
            self._read()
        self._rewrite()  # whole rows only: a run cut off while being written is dropped
        self._fh = open(self.path, "a", newline="")
        self._writer = csv.writer(self._fh)

    def _read(self) -> None:
        try:
            with open(self.path, newline="") as fh:
                reader = csv.reader(fh)
                header = next(reader, None)
                if header is None:
                    return
                if header != self.columns:
                    raise SweepError(f"--out: {self.path} holds another study (its columns are "
                                     f"{', '.join(header)}); give another --out")
                for cells in reader:
                    if len(cells) == len(self.columns) and cells[-1] and cells[-1] not in self.rows:
                        self.rows[cells[-1]] = dict(zip(self.columns, cells))
        except (OSError, UnicodeDecodeError, csv.Error) as err:
            raise SweepError(f"--out: cannot read {self.path}: {err}") from None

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
        self._fh = open(self.path, "a", newline="")
        self._writer = csv.writer(self._fh)

    def add(self, row: dict) -> None:
        cells = {c: _cell(row.get(c, "")) for c in self.columns}
        self._writer.writerow([cells[c] for c in self.columns])
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.rows[cells["key"]] = cells

    def close(self, order: list[str]) -> None:
        self._fh.close()
        self._rewrite(order)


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
        if k in ("status", "message", "key"):
            out[k] = v
        elif v == "" or v is None:
            out[k] = None
        elif k == "contacts":
            out[k] = int(v)
        else:
            out[k] = float(v)
    return out
