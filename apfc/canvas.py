"""A figure's canvas, shared by every figure apfc draws: a headless matplotlib Figure of
stacked panels (the Agg canvas, no pyplot state; no axis scaled to round-off, ``apfc.ticks``)
and a legend placed where it hides the least."""

from __future__ import annotations

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from apfc.ticks import readable


def figure(rows=1, height=3.2):
    fig = Figure(figsize=(7.0, height * rows), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, [readable(ax) for ax in fig.subplots(rows, 1, squeeze=False)[:, 0]]  # no axis at round-off scale


def legend(ax, **kw):
    """The legend where it hides the least ("best"), unless the axes hold more than 100
    shaded intervals: matplotlib then weighs every box (13.8 of the 18 s the paper's PI
    figures took), and the upper right corner is used instead."""
    if not ax.get_legend_handles_labels()[0]:  # nothing labelled (a switch never on): no empty legend
        return None
    boxes = sum(len(c.get_paths()) for c in ax.collections if isinstance(c, PolyCollection))
    return ax.legend(loc="upper right" if boxes > 100 else "best", **kw)
