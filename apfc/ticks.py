"""Axes that show the data, not its round-off.

A quantity held constant up to round-off (the non-adaptive law's F = F_d to 1e-11 N) was
autoscaled to that noise: an offset such as '1e-11+2' over ticks a reader takes for
newtons of chatter. An axis whose data span is below ``NOISE`` of its magnitude (the
larger of the data's and the axis's own scale, e.g. max |F_d| for a force) is round-off,
not data: it is shown ``SHOWN`` of that magnitude wide, centred on the data, which leaves
matplotlib no offset to print. A span above that keeps matplotlib's limits.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.ticker import AutoLocator

__all__ = ["NOISE", "SHOWN", "decades", "readable", "readable_span"]

NOISE = 1e-6  # a span below this fraction of the axis's magnitude is round-off
SHOWN = 0.1   # the span such an axis shows, as a fraction of its magnitude


def readable_span(lo: float, hi: float, scale: float = 0.0) -> tuple[float, float]:
    """(lo, hi), or where hi - lo is below ``NOISE`` of the magnitude max(|lo|, |hi|,
    ``scale``) (``scale`` in the axis's unit: a floor for data at zero), a span of
    ``SHOWN`` of that magnitude centred on (lo + hi) / 2. Non-finite or all-zero limits are
    returned as given (matplotlib's own handling)."""
    magnitude = max(abs(lo), abs(hi), abs(scale)) if math.isfinite(lo) and math.isfinite(hi) else 0.0
    if not magnitude or hi - lo >= NOISE * magnitude:
        return lo, hi
    mid = 0.5 * (lo + hi)
    return mid - 0.5 * SHOWN * magnitude, mid + 0.5 * SHOWN * magnitude


class _Locator(AutoLocator):
    """matplotlib's default tick locator, whose autoscaling widens a round-off span
    (``nonsingular`` gets the data limits before the margins are added)."""

    def __init__(self, scale: float = 0.0):
        super().__init__()
        self.scale = scale

    def nonsingular(self, v0, v1):
        return super().nonsingular(*readable_span(min(v0, v1), max(v0, v1), self.scale))


def readable(ax, scale: float = 0.0):
    """Give ``ax``'s linear y axis the widening locator (``scale``: the axis's magnitude in
    its unit, e.g. max |F_d|; a later ``set_yscale`` replaces it, as a log axis should);
    return ``ax``."""
    ax.yaxis.set_major_locator(_Locator(float(scale) if math.isfinite(scale) else 0.0))
    return ax


def decades(ax, y) -> None:
    """A symmetric-log y axis for ``ax`` where |y| spans decades (its largest finite value
    above 1e3 times its median: a torque's spikes at each contact), linear within the
    median."""
    finite = np.abs(np.asarray(y)[np.isfinite(y)])
    if len(finite) and finite.max() > 1e3 * max(np.median(finite), 1e-12):
        ax.set_yscale("symlog", linthresh=max(np.median(finite), 1e-12))
