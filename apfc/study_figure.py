"""A study's figure: its runs' outcomes against the study's axes (``apfc sweep --plot``;
re-exported by :mod:`apfc.plot`, where the API reference lists it)."""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from apfc.canvas import figure as _figure, legend as _legend

__all__ = ["study_figure"]

_AXIS_UNITS = {"K_i": "1/s", "F_d": "N", "duration": "s", "q0": "rad or m", "qdot0": "rad/s or m/s"}


def _axis_label(name: str, units: dict | None = None) -> str:
    """An axis's name with its unit: the study's own (K_i, F_d, ...) or, for set.PARAM,
    the one the mechanism file declares for PARAM (``units``: {PARAM: unit})."""
    if name.startswith("set."):
        unit = (units or {}).get(name.removeprefix("set."))
    else:
        unit = _AXIS_UNITS.get(name.split(".", maxsplit=1)[0])  # K_i.1: a component of K_i
    return f"{name} [{unit}]" if unit else name


def _geometric(values) -> bool:
    v = np.array(sorted(values), dtype=float)
    return bool(len(v) > 2 and np.all(v > 0) and np.allclose(v[1:] / v[:-1], v[1] / v[0], rtol=1e-6)
                and v[1] / v[0] > 1.5)


def _column(rows: list[dict], name: str) -> np.ndarray:
    return np.array([np.nan if r.get(name) is None else r[name] for r in rows], float)


def study_figure(rows: list[dict], axes, controller: str | None = None, units: dict | None = None) -> Figure:
    """A study's outcomes: for one grid axis, settling time and final |F - F_d| against
    it; for two, a heat map of the settling time; with random axes, histograms and the
    final |F - F_d| against each random input. An identifying study's (``--identify``): the
    worst relative error of theta_hat (and standard error) against one grid axis, its log10
    as the heat map of two. Failed runs are marked (red x), runs that did not settle drawn at
    the top (grey); titles give the counts."""
    settle = np.array([np.nan if r["settling_time"] is None else r["settling_time"] for r in rows], float)
    final = np.array([np.nan if r["final_F_err"] is None else r["final_F_err"] for r in rows], float)
    failed = np.array([r["status"] != "ok" for r in rows])
    unsettled = ~failed & np.isnan(settle)
    what = f"{controller or 'study'}: {len(rows)} runs, {int(failed.sum())} failed, {int(unsettled.sum())} not settled"
    grid = [a for a in axes if not a.random]
    rand = [a for a in axes if a.random]
    top = np.nanmax(settle) * 1.08 if np.any(np.isfinite(settle)) else 1.0
    ident = _column(rows, "ident_max_rel_err")  # an identifying study's (apfc sweep --identify)
    if not rand and len(grid) == 2:
        a, b = grid
        fig, (ax,) = _figure(1, height=4.6)
        M = np.full((len(b.values), len(a.values)), np.nan)
        shown = np.log10(np.where(ident > 0, ident, np.nan)) if np.isfinite(ident).any() else settle
        for r, s in zip(rows, shown, strict=True):
            M[b.values.index(r[b.name]), a.values.index(r[a.name])] = s
        mesh = ax.imshow(M, origin="lower", aspect="auto", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="settling time [s] (2 % band)" if shown is settle else
                     "log10 worst relative error of theta_hat")
        for r, f, u in zip(rows, failed, unsettled, strict=True):
            i, j = b.values.index(r[b.name]), a.values.index(r[a.name])
            if f:
                ax.plot(j, i, "x", color="red", ms=10, mew=2)
            elif u:
                ax.text(j, i, "n.s.", ha="center", va="center", fontsize=7, color="0.3")
            elif np.isfinite(M[i, j]) and len(a.values) * len(b.values) <= 100:
                ax.text(j, i, f"{M[i, j]:.3g}", ha="center", va="center", fontsize=7, color="white")
        ax.set_xticks(range(len(a.values)), [f"{v:.3g}" for v in a.values])
        ax.set_yticks(range(len(b.values)), [f"{v:.3g}" for v in b.values])
        ax.set_xlabel(_axis_label(a.name, units))
        ax.set_ylabel(_axis_label(b.name, units))
        ax.set_title(f"{what}\n(x: failed, n.s.: not settled)", fontsize=10)
        return fig
    if not rand and len(grid) == 1:
        a = grid[0]
        x = np.array([r[a.name] for r in rows], float)
        fig, axs = _figure(3 if np.isfinite(ident).any() else 2, height=2.8)
        ok = ~failed & ~unsettled
        axs[0].plot(x[ok], settle[ok], "o-", ms=4, lw=1, label="settled")
        axs[0].plot(x[unsettled], np.full(unsettled.sum(), top), "o", color="0.6", ms=5, label="not settled")
        axs[0].plot(x[failed], np.full(failed.sum(), top), "x", color="red", ms=8, mew=2, label="failed")
        axs[0].set_ylabel("settling time [s]")
        _legend(axs[0], fontsize=8)
        good = ~failed & (final > 0)
        axs[1].semilogy(x[good], final[good], "o-", ms=4, lw=1)
        axs[1].set_ylabel("final |F - F_d| [N]")
        if len(axs) == 3:
            se = _column(rows, "ident_max_rel_se")
            for values, label, style in ((ident, "worst |theta_hat - theta*| / |theta*|", "o-"),
                                         (se, "worst standard error / |theta*|", "s--")):
                good = values > 0
                axs[2].semilogy(x[good], values[good], style, ms=4, lw=1, label=label)
            axs[2].set_ylabel("identification")
            _legend(axs[2], fontsize=8)
        for ax in axs:
            ax.grid(alpha=0.3)
            if _geometric(a.values):
                ax.set_xscale("log")
        axs[-1].set_xlabel(_axis_label(a.name, units))
        axs[0].set_title(what, fontsize=10)
        return fig
    inputs = rand or grid
    n_rows = 1 + (len(inputs) + 1) // 2
    fig = Figure(figsize=(7.0, 2.3 * n_rows + 0.4), layout="constrained")
    FigureCanvasAgg(fig)
    ax_grid = fig.subplots(n_rows, 2, squeeze=False)
    ok = np.isfinite(settle)
    if ok.any():
        ax_grid[0, 0].hist(settle[ok], bins=min(30, max(5, int(ok.sum() ** 0.5) + 1)), color="C0")
    else:
        ax_grid[0, 0].text(0.5, 0.5, "no run settled", ha="center", va="center", transform=ax_grid[0, 0].transAxes)
    ax_grid[0, 0].set_xlabel("settling time [s] (2 % band)")
    ax_grid[0, 0].set_ylabel("runs")
    good = ~failed & (final > 0)
    if good.any():
        ax_grid[0, 1].hist(np.log10(final[good]), bins=min(30, max(5, int(good.sum() ** 0.5) + 1)), color="C1")
    ax_grid[0, 1].set_xlabel("log10 final |F - F_d| [N]")
    ceiling = np.nanmax(final[good]) * 10 if good.any() else 1.0
    for k, a in enumerate(inputs):
        ax = ax_grid[1 + k // 2, k % 2]
        x = np.array([r[a.name] for r in rows], float)
        ax.semilogy(x[good & ok], final[good & ok], "o", ms=3, alpha=0.7, label="settled")
        ax.semilogy(x[good & ~ok], final[good & ~ok], "o", color="0.6", ms=3, label="not settled")
        ax.semilogy(x[failed], np.full(failed.sum(), ceiling), "x", color="red", ms=6, label="failed")
        ax.set_xlabel(_axis_label(a.name, units))
        ax.set_ylabel("final |F - F_d| [N]")
        ax.grid(alpha=0.3)
        if k == 0:
            _legend(ax, fontsize=7)
    for k in range(len(inputs), 2 * (n_rows - 1)):
        ax_grid[1 + k // 2, k % 2].set_visible(False)
    fig.suptitle(what + ("\n(failed runs drawn at the top)" if failed.any() else ""), fontsize=10)
    return fig
