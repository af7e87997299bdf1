"""Figures, drawn headless (matplotlib's Agg canvas, no pyplot state, ``apfc.canvas``): a
run's (force, angle, motion, torque, parameters) and ``save``; a study's figure is drawn by
``apfc.study_figure`` and re-exported here (an analysis's: ``apfc.analyze.figure``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from apfc.canvas import figure as _figure, legend as _legend
from apfc.files import atomic
from apfc.lines import thin as _thin
from apfc.result import Result
from apfc.study_figure import study_figure
from apfc.ticks import decades, readable, readable_span

__all__ = ["force_figure", "angle_figure", "motion_figure", "torque_figure", "parameters_figure", "study_figure",
           "save"]

_SHADES = ("0.88", "#cfe3f5", "#f7dcc6", "#d8efd2", "#eadcf2")
_HATCHES = (None, "//", "\\\\", "..", "xx")


def _contacts(ax, r: Result, legend: bool = False):
    """Shade the intervals where each switch is 1, one colour per switch (labelled for
    the legend with the switch's name when ``legend``). One collection per switch: the
    paper's PI run has 5292 contact intervals, which took 19 s as one patch each. With
    several switches each is translucent and hatched its own way, so where two are 1 at
    once both show (an opaque second shade hid the first)."""
    several = len(r.switch_names) > 1
    for j, name in enumerate(r.switch_names):
        on = r.switches[:, j] > 0.5
        edges = np.flatnonzero(np.diff(on.astype(int)))
        starts = list(r.t[edges[~on[edges]] + 1]) if len(edges) else []
        ends = list(r.t[edges[on[edges]] + 1]) if len(edges) else []
        if on[0]:
            starts.insert(0, r.t[0])
        if on[-1]:
            ends.append(r.t[-1])
        if starts:
            boxes = [((t0, 0.0), (t0, 1.0), (t1, 1.0), (t1, 0.0)) for t0, t1 in zip(starts, ends, strict=True)]
            ax.add_collection(PolyCollection(
                boxes, transform=ax.get_xaxis_transform(), facecolor=_SHADES[j % len(_SHADES)],
                alpha=0.6 if several else 1.0, hatch=_HATCHES[j % len(_HATCHES)] if several else None,
                edgecolor="0.6" if several else "none", lw=0, zorder=0, label=f"{name} = 1" if legend else None),
                autolim=False)


def force_figure(r: Result, title: str, zoom: float | None = None) -> Figure:
    """Applied force F and desired force F_d against time (grey: in contact).

    When F leaves [-10|F_d|, 10|F_d|] (a diverging run) a second, symmetric-log panel
    shows the whole range, and the first panel is limited to t <= ``zoom``.
    """
    if r.n > 1:
        labels = [f"F{i + 1}, along {e} [N]" for i, e in enumerate(r.endpoint)]
        return _components_figure(r, title, [("F", "applied force F", "-"), ("F_d", "desired force $F_d$", "--")],
                                  "force [N]", labels)
    diverges = np.nanmax(np.abs(r.F)) > 10 * np.nanmax(np.abs(r.F_d))
    fig, axes = _figure(2 if diverges else 1)
    spans = [(axes[0], zoom if diverges and zoom else None, "linear")]
    if diverges:
        spans.append((axes[1], None, "symlog"))
    for k, (ax, tmax, scale) in enumerate(spans):
        sel = r.t <= tmax if tmax else slice(None)
        _contacts(ax, r, legend=k == 0)
        ax.plot(*_thin(r.t[sel], r.F[sel]), lw=1.0, label="applied force F")
        ax.plot(*_thin(r.t[sel], r.F_d[sel]), "--", lw=1.2, label="desired force $F_d$")
        readable(ax, np.nanmax(np.abs(r.F_d))) if scale == "linear" else ax.set_yscale(scale)
        if tmax:
            ax.set_xlim(r.t[0], tmax)
            ax.set_title(f"first {tmax:g} s", fontsize=9, loc="right")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("force [N]" + (" (symlog)" if scale == "symlog" else ""))
        ax.grid(alpha=0.3)
    _legend(axes[0])
    axes[0].set_title(title)
    return fig


def _components_figure(r: Result, title: str, series, unit: str, labels=None) -> Figure:
    """One panel per component of an n-joint result: ``series`` are (array name, label,
    line style) drawn in each; panel i is labelled ``labels[i]`` (default: component i+1)."""
    fig, axes = _figure(r.n, height=2.4)
    scale = max(np.nanmax(np.abs(getattr(r, name))) for name, _, _ in series)  # a component at 0 beside others
    for i, ax in enumerate(axes):
        _contacts(readable(ax, scale), r, legend=i == 0)
        for name, label, style in series:
            y = r.component(name, i)
            ax.plot(*_thin(r.t, y), style, lw=1.0, label=label)
            decades(ax, y)
        ax.set_ylabel(labels[i] if labels else f"component {i + 1}\n{unit}")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    _legend(axes[0], fontsize=8)
    axes[0].set_title(title)
    return fig


def angle_figure(r: Result, title: str, q_ref: float | None = None, zoom: float | None = None) -> Figure:
    """Joint position q against time, with the steady contact position when given. When
    the link turns over (|q| beyond 2 pi: the paper's PI run spins to 3e4 rad) a first
    panel shows t <= ``zoom``, where the contacts are, and a second the whole run."""
    turns = zoom is not None and np.nanmax(np.abs(r.q)) > 2 * np.pi
    fig, axes = _figure(2 if turns else 1)
    for k, ax in enumerate(axes):
        tmax = zoom if turns and k == 0 else None
        sel = r.t <= tmax if tmax else slice(None)
        _contacts(ax, r, legend=k == 0)
        ax.plot(*_thin(r.t[sel], r.q[sel]), lw=1.0, label="q")
        if q_ref is not None:
            ax.axhline(q_ref, ls="--", color="k", lw=0.8, label=f"steady contact, q = {q_ref:.4f}")
        if tmax:
            ax.set_xlim(r.t[0], tmax)
            ax.set_title(f"first {tmax:g} s", fontsize=9, loc="right")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"q [{r.units['q']}]")
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    _legend(axes[0])
    return fig


def motion_figure(r: Result, title: str) -> Figure:
    """The joint q and the passive mechanism's coordinate x against time, with the
    intervals where each switch is 1 shaded."""
    panels = [(r.component("q", i), f"{c} [{r.joint_units(i)['q']}]") for i, c in enumerate(r.coordinates)]
    def passive(i, c):  # the unit the mechanism file declares, if any
        unit = r.joint_units(i)["x"]
        return (f"{c} [{unit}]" if unit else c) + (" (passive)" if r.n > 1 else " (passive mechanism)")

    panels += [(r.component("x", i), passive(i, c)) for i, c in enumerate(r.endpoint)]
    fig, axes = _figure(len(panels), height=2.6 if r.n == 1 else 2.0)
    for ax, (y, label) in zip(axes, panels, strict=True):
        _contacts(ax, r, legend=ax is axes[0])
        end_effector = r.x_m is not None and "(passive" in label
        ax.plot(*_thin(r.t, y), lw=1.0, label="end-effector x(q)" if end_effector else None)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if r.x_m is not None:  # a compliant sensor: the mass is where x_m is, not at x(q)
        for i, ax in enumerate(axes[r.n:]):
            ax.plot(*_thin(r.t, r.component("x_m", i)), lw=1.0, ls="--", label="mass x_m (guards act on it)")
            _legend(ax, fontsize=8)
    axes[-1].set_xlabel("t [s]")
    if r.switch_names:
        _legend(axes[0], fontsize=8)
    axes[0].set_title(title)
    return fig


def torque_figure(r: Result, title: str) -> Figure:
    """The control input tau against time (symmetric-log when it spans decades); one panel
    per joint for n joints."""
    if r.n > 1:
        labels = [f"tau{i + 1} [{r.joint_units(i)['tau']}]" for i in range(r.n)]
        return _components_figure(r, title, [("tau", "tau", "-")], "", labels)
    fig, (ax,) = _figure()
    _contacts(ax, r, legend=True)
    ax.plot(*_thin(r.t, r.tau), lw=1.0, label="tau")
    decades(ax, r.tau)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"tau [{r.units['tau']}]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    _legend(ax, fontsize=8)
    return fig


def parameters_figure(r: Result, title: str) -> Figure:
    """Estimated parameter groups against the true ones of the current mode (the true ones
    alone for a law without estimates, unless it has states of its own), a law's own
    states (``Result.states``, one panel each), V and |F - F_d|."""
    groups = list(r.theta_names) if r.theta_hat is not None or not r.states else []
    n = len(groups) + len(r.states)
    fig = Figure(figsize=(9.0, 1.8 * ((n + 1) // 2) + 2.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots((n + 1) // 2 + 1, 2, squeeze=False)
    for ax in axes.flat:
        readable(ax)
    for j, (name, y) in enumerate(r.states.items(), start=len(groups)):
        ax = axes[j // 2, j % 2]
        ax.plot(*_thin(r.t, y), lw=1.0, label="the law's own state")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    for i, name in enumerate(groups):
        ax = axes[i // 2, i % 2]
        title = name
        star = r.theta_star[:, i]
        ax.plot(*_thin(r.t, star), "--", lw=0.8, label="true (current mode)")
        if r.theta_hat is not None:
            est = r.theta_hat[:, i]
            ax.plot(*_thin(r.t, est), lw=1.0, label="estimate")
            # scale to the estimate: a jumping theta* (0 to 4000 at each contact) must
            # not flatten it; what is off the axis is said in the title
            lo, hi = readable_span(float(np.min(est)), float(np.max(est)), float(np.max(np.abs(star))))
            pad = 0.1 * max(hi - lo, 1e-9 * max(abs(lo), abs(hi), 1.0))
            lo, hi = lo - pad, hi + pad
            inside = star[(star >= lo) & (star <= hi)]
            lo, hi = min([lo, *inside[:1]]), max([hi, *inside[:1]])
            ax.set_ylim(lo, hi)
            out = [v for v in np.unique(star) if v < lo or v > hi]
            if out:  # say where the true value is: the axis is the estimate's
                where = ", ".join(f"{v:.3g} {'above' if v > hi else 'below'}" for v in out[:2])
                up = out[-1] > hi
                ax.annotate("", xy=(0.985, 1.0 if up else 0.0), xytext=(0.985, 0.75 if up else 0.25),
                            xycoords="axes fraction", arrowprops={"arrowstyle": "->", "color": "C0", "lw": 1.0})
                note = f"(true {where} this axis)"
                title = name + (f"\n{note}" if len(name) + len(note) > 48 else f"  {note}")  # a long group: two lines
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    _legend(axes[0, 0], fontsize=8)
    ax = axes[-1, 0]
    if r.V is not None:
        ax.semilogy(*_thin(r.t, np.maximum(r.V, 1e-300)), lw=1.0)
    ax.set_title("Lyapunov function V (3.13)" if r.V is not None else
                 "Lyapunov function V: none (a sampled law, or one without V)", fontsize=9)
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    ax = axes[-1, 1]
    err = np.abs(r.F_err) if r.n == 1 else np.linalg.norm(r.F_err, axis=1)
    ax.semilogy(*_thin(r.t, np.maximum(err, 1e-16)), lw=1.0)
    ax.set_title("|F - F_d|", fontsize=9)
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    for j in range(n, 2 * ((n + 1) // 2)):
        axes[j // 2, j % 2].set_visible(False)
    fig.suptitle(title)
    return fig


def save(fig: Figure, path: str | Path, dpi: int = 120, format: str = "png") -> Path:  # noqa: A002 (savefig's name)
    """Write ``fig`` to ``path`` (whole or not at all) as ``format`` (png, pdf, svg, ...)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic(path, "wb") as fh:
        fig.savefig(fh, dpi=dpi, format=format)
    return path


    return fig
