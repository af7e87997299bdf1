"""What a figure can show of a long line: its bins' extremes, in time order."""

from __future__ import annotations

import numpy as np

__all__ = ["BINS", "thin"]

BINS = 2000  # a long line is drawn by its min and max in each of this many runs of rows (840 pixels wide)


def thin(t, y, bins: int = BINS):
    """(t, y) as a figure can show them: a line of more than 4 ``bins`` rows by the rows
    of the min and the max of each of ``bins`` runs of consecutive rows, in time order
    (a one-row spike stays), and its first and last rows: at most 2 ``bins`` + 4 points
    (a 1e6-row run drawn whole took minutes and gigabytes). A shorter line as it is."""
    t, y = np.asarray(t), np.asarray(y)
    n = len(t)
    if n <= 4 * bins:
        return t, y
    k = -(-n // bins)
    m = n // k * k
    blocks = y[:m].reshape(-1, k)
    base = np.arange(0, m, k)
    keep = [base + np.argmin(blocks, axis=1), base + np.argmax(blocks, axis=1), [0, n - 1]]
    if m < n:
        keep.append(m + np.array([np.argmin(y[m:]), np.argmax(y[m:])]))
    rows = np.unique(np.concatenate(keep))
    return t[rows], y[rows]
