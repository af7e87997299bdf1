"""The figure of an analysis: its eigenvalues and the margin's sweep (``apfc analyze --plot``)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from apfc.canvas import figure as _figure, legend as _legend

__all__ = ["analysis_figure"]


def analysis_figure(a) -> Figure:
    """An ``apfc.analyze`` result: its eigenvalues (continuous: the s-plane with the
    imaginary axis; sampled: the unit circle), marginal ones hollow, and, where it has a
    sweep (``analyze(..., sweep=True)``), the stability measure against the margin's
    quantity with the bound, the margin's edges (K_i_min and K_i_max, or h_max, as the
    table gives them: local, the others held) and the law's own value marked."""
    m = a.modes[0]
    sampled = "spectral_radius" in m
    fig, (ax, bx) = _figure(2, 3.4)
    lam = np.array([complex(re_, im) for re_, im in m["eigenvalues"]])
    on = np.array(m["marginal"], dtype=bool)  # as the analysis decided it
    if sampled:
        th = np.linspace(0, 2 * np.pi, 400)
        ax.plot(np.cos(th), np.sin(th), color="0.6", lw=0.8, label="unit circle")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("Re mu")
        ax.set_ylabel("Im mu")
    else:
        ax.axvline(0.0, color="0.6", lw=0.8, label="imaginary axis")
        if np.max(np.abs(lam.real)) > 100 * np.median(np.abs(lam.real)) + 1:
            ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xlabel("Re lambda [1/s]")
        ax.set_ylabel("Im lambda [1/s]")
    ax.plot(lam.real[~on], lam.imag[~on], "x", color="C0", ms=7, label="eigenvalues")
    if np.any(on):
        ax.plot(lam.real[on], lam.imag[on], "o", mfc="none", color="C3", ms=7,
                label=f"marginal ({np.count_nonzero(on)})")
    law = a.controller if len(a.controller) <= 70 else a.controller[:67] + "..."
    ax.set_title(f"{a.model}: {m['verdict']}\n{law}", fontsize=10)
    ax.grid(alpha=0.3)
    _legend(ax, fontsize=8)
    sw = a.sweep
    if sw and sw["values"]:
        bx.plot(sw["values"], sw["metric"], color="C0", lw=1.2, label=sw["metric_name"])
        bx.axhline(sw["bound"], color="0.4", lw=0.8, ls="--", label=f"stability bound ({sw['bound']:g})")
        bx.axvline(sw["at"], color="C2", lw=1.0, label=f"{sw['name']} of the law ({sw['at']:g} {sw['unit']})")
        edges = sw.get("edges", [("margin", sw["margin"])] if sw["margin"] and np.isfinite(sw["margin"]) else [])
        # the margin's edges (one or two), as the table gives them
        for (name, value), style in zip(edges, (":", "-."), strict=False):
            bx.axvline(value, color="C3", lw=1.0, ls=style, label=f"{name} {value:.4g} {sw['unit']}")
        bx.set_xscale("log")
        bx.set_xlabel(f"{sw['name']} [{sw['unit']}] (at this operating point, the others held)")
        bx.set_ylabel(sw["metric_name"].split(" [")[0])
        bx.grid(alpha=0.3)
        _legend(bx, fontsize=8)
    else:
        bx.set_axis_off()
        bx.text(0.5, 0.5, "no margin swept", ha="center", va="center", transform=bx.transAxes)
    return fig
