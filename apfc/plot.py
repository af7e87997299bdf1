"""Figures, drawn headless (matplotlib's Agg canvas, no pyplot state)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from apfc.result import Result

__all__ = ["force_figure", "angle_figure", "parameters_figure", "save"]


def _figure(rows=1, height=3.2):
    fig = Figure(figsize=(7.0, height * rows), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, 1, squeeze=False)[:, 0]


def _contacts(ax, r: Result):
    """Shade the intervals in contact (first switch = 1)."""
    if r.switches.shape[1] == 0:
        return
    on = None
    for t, d in zip(r.t, r.delta):
        if d and on is None:
            on = t
        elif not d and on is not None:
            ax.axvspan(on, t, color="0.9", lw=0, zorder=0)
            on = None
    if on is not None:
        ax.axvspan(on, r.t[-1], color="0.9", lw=0, zorder=0)


def force_figure(r: Result, title: str, zoom: float | None = None) -> Figure:
    """Applied force F and desired force F_d against time (grey: in contact).

    When F leaves [-10|F_d|, 10|F_d|] (a diverging run) a second, symmetric-log panel
    shows the whole range, and the first panel is limited to t <= ``zoom``.
    """
    diverges = np.nanmax(np.abs(r.F)) > 10 * np.nanmax(np.abs(r.F_d))
    fig, axes = _figure(2 if diverges else 1)
    spans = [(axes[0], zoom if diverges and zoom else None, "linear")]
    if diverges:
        spans.append((axes[1], None, "symlog"))
    for ax, tmax, scale in spans:
        sel = r.t <= tmax if tmax else slice(None)
        _contacts(ax, r)
        ax.plot(r.t[sel], r.F[sel], lw=1.0, label="applied force F")
        ax.plot(r.t[sel], r.F_d[sel], "--", lw=1.2, label="desired force $F_d$")
        ax.set_yscale(scale)
        if tmax:
            ax.set_xlim(r.t[0], tmax)
            ax.set_title(f"first {tmax:g} s", fontsize=9, loc="right")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("force [N]" + (" (symlog)" if scale == "symlog" else ""))
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[0].set_title(title)
    return fig


def angle_figure(r: Result, title: str, q_ref: float | None = None) -> Figure:
    """Joint angle q against time, with the steady contact angle when given."""
    fig, (ax,) = _figure()
    _contacts(ax, r)
    ax.plot(r.t, r.q, lw=1.0, label="q")
    if q_ref is not None:
        ax.axhline(q_ref, ls="--", color="k", lw=0.8, label=f"steady contact, q = {q_ref:.4f}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("q [rad]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    return fig


def parameters_figure(r: Result, title: str) -> Figure:
    """Estimated parameter groups against the true ones of the current mode, and V."""
    n = len(r.theta_names)
    fig = Figure(figsize=(9.0, 1.8 * ((n + 1) // 2) + 2.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots((n + 1) // 2 + 1, 2, squeeze=False)
    for i, name in enumerate(r.theta_names):
        ax = axes[i // 2, i % 2]
        if r.theta_hat is not None:
            ax.plot(r.t, r.theta_hat[:, i], lw=1.0, label="estimate")
        ax.plot(r.t, r.theta_star[:, i], "--", lw=0.8, label="true (current mode)")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    ax = axes[-1, 0]
    if r.V is not None:
        ax.semilogy(r.t, np.maximum(r.V, 1e-300), lw=1.0)
    ax.set_title("Lyapunov function V (3.13)", fontsize=9)
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    ax = axes[-1, 1]
    ax.semilogy(r.t, np.maximum(np.abs(r.F_err), 1e-16), lw=1.0)
    ax.set_title("|F - F_d|", fontsize=9)
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    for j in range(n, 2 * ((n + 1) // 2)):
        axes[j // 2, j % 2].set_visible(False)
    fig.suptitle(title)
    return fig


def save(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path
