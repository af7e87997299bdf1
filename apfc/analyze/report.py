"""The report: ``Analysis``, what ``analyze`` found, its table and its JSON.

The table says each margin (``margin_lines``): the interval of K_i around the law's, the
h_max of a sampled law beside ``apfc simulate``'s rough note (h K_i > 2: forward Euler
on int F~ alone), b_s_min, and what they are (local: the linear model at this operating
point, the others held). ``--json`` and ``--plot`` naming one file, and a figure's suffix
no format of matplotlib's, are refused before any work (``check_outputs``); the figure
is written in the format its suffix names.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np

from apfc.analyze.margins import LIMITS

if TYPE_CHECKING:
    from pathlib import Path

    import control

__all__ = ["Analysis", "check_outputs", "margin_lines"]

# The linear model's inputs and outputs: (B, C, D, input names, output names, dt: 0 continuous)
IO = tuple[np.ndarray, np.ndarray, np.ndarray, list[str], list[str], float]


@dataclass
class Analysis:
    """What ``analyze`` found: ``operating_point`` (states, F, tau, mode), ``modes`` (one
    entry per contact mode the point lies in: eigenvalues, verdict, slowest and least
    damped mode, marginal directions) and ``margins``; ``A`` the linear model's matrix over
    ``states``."""

    model: str
    controller: str
    # operating_point and each of modes: JSON documents, by key text, numbers or {name: value} tables (Any)
    operating_point: dict[str, Any]
    modes: list[dict[str, Any]]
    margins: dict[str, float]
    A: np.ndarray = field(repr=False)
    states: list[str] = field(default_factory=list)
    io: IO | tuple[()] = field(default=(), repr=False)  # () where not given
    sweep: dict[str, Any] | None = field(default=None, repr=False)  # the margin's sweep, for the figure (sweep=True)
    at: dict[str, float | bool] = field(default_factory=dict, repr=False)  # the law's K_i, stable there, h

    def to_json(self) -> dict[str, Any]:
        """The JSON document: a margin no value up to the search's limit reaches is null."""
        margins = {k: (v if math.isfinite(v) else None) for k, v in self.margins.items()}
        return {"model": self.model, "controller": self.controller, "operating_point": self.operating_point,
                "modes": self.modes, "margins": margins, "margin_limit": {k: LIMITS[k] for k in margins}}

    def write_json(self, path: str | Path) -> None:
        from apfc.files import atomic

        with atomic(path) as fh:
            json.dump(self.to_json(), fh, indent=1, allow_nan=False, default=_finite)

    def table(self) -> str:
        """The readable report ``apfc analyze`` prints."""
        op = self.operating_point
        lines = [f"{self.model}, {self.controller}",
                 f"operating point ({op['how']}):",
                 "  " + ", ".join(f"{k} = {v:.6g}" for k, v in op["state"].items()),
                 "  " + ", ".join(f"{k} = {v:.6g}" for k, v in {**op["F"], **op["tau"]}.items())
                 + f"; mode {', '.join(f'{k} = {v:g}' for k, v in op['mode'].items()) or '(no switches)'}"]
        for m in self.modes:
            if "spectral_radius" in m:
                off = (f"; {m['radius_off_circle']:.9g} off the marginal ones" if m["verdict"] == "marginal" else "")
                lines.append(f"the one-sample map (h = {m['sample_time']:.6g} s) in that mode: {m['verdict']} "
                             f"(spectral radius {m['spectral_radius']:.9g}{off})")
            else:
                off = (f"; {m['max_real_off_axis']:.6g} off the axis" if m["verdict"] == "marginal" else "")
                lines.append(f"linearised in that mode: {m['verdict']} (max Re = {m['max_real']:.6g} 1/s{off})")
            for re_, im in m["eigenvalues"]:
                mag = f"   |{abs(complex(re_, im)):.9g}|" if "spectral_radius" in m else ""
                lines.append(f"  {re_:14.6g} {'+' if im >= 0 else '-'} {abs(im):.6g}j{mag}")
            if m.get("slowest"):
                s = m["slowest"]
                lines.append(f"  slowest: {s['eigenvalue'][0]:.6g} (time constant {s['time_constant']:.6g} s)")
            if m.get("least_damped"):
                s = m["least_damped"]
                lines.append(f"  least damped: {s['eigenvalue'][0]:.6g} +- {abs(s['eigenvalue'][1]):.6g}j "
                             f"(damping ratio {s['damping_ratio']:.3g})")
            lines.extend("  marginal direction: " + ", ".join(f"{k} {v:+.3g}" for k, v in d.items())
                         for d in m.get("marginal_directions", []))
        lines += margin_lines(self.margins, LIMITS, self.at)
        return "\n".join(lines)

    def statespace(self) -> control.StateSpace:
        """The linear model as a ``control.StateSpace`` (python-control, the ``analysis``
        extra): states as ``states``, inputs a disturbance torque at the joints (``d_tau``)
        and the desired force (``F_d``), outputs the force (``F``) and the joint
        coordinates (``q``). Continuous; a sampled law's is discrete with dt = 1/rate (the
        one-sample map, d_tau held over the sample, F and q at the sample before its control
        step). Its poles are ``eigenvalues()``."""
        from apfc.analyze.export import statespace

        return statespace(self)

    def eigenvalues(self) -> np.ndarray:
        """The first mode's eigenvalues as complex numbers."""
        return np.array([complex(a, b) for a, b in self.modes[0]["eigenvalues"]])


def _finite(value: object) -> NoReturn:
    raise TypeError(f"not JSON: {value!r}")


def margin_lines(margins: dict[str, float], limits: dict[str, float], at: dict[str, float | bool]) -> list[str]:
    """The table's lines of ``margins`` (``limits``: each search's limit; ``at``: the
    law's ``K_i``, whether the loop is ``stable`` there off its marginal modes, a sampled
    law's ``h``), and one saying what they are."""
    lines: list[str] = []
    K0 = at.get("K_i")  # None for a law without one
    if "K_i_max" in margins:  # searched for a law with a K_i
        K0 = float(at["K_i"])
        hi, lo, top, bottom = margins["K_i_max"], margins.get("K_i_min"), limits["K_i_max"], K0 * 1e-6
        if at.get("stable"):
            a = f"every value tried down to {bottom:g}" if lo == 0 else f"K_i_min = {lo:.6g} (unstable just below)"
            b = f"every value tried up to {top:g}" if math.isinf(hi) else f"K_i_max = {hi:.6g} (unstable just above)"
            lines.append(f"margin: K_i stable from {a} to {b}, the law's {K0:g} between")
        else:
            a = (f"stable below K_i_max = {hi:.6g}" if hi > 0 else f"unstable at every value tried down to {bottom:g}")
            b = (f"stable again from K_i_min = {lo:.6g}" if lo is not None and math.isfinite(lo)
                 else f"unstable at every value tried up to {top:g}")
            lines.append(f"margin: K_i unstable at the law's {K0:g}: {a}; {b}")
    if "h_max" in margins:  # searched for a sampled law
        h, h0 = margins["h_max"], float(at["h"])
        if h == 0:
            lines.append(f"margin: h_max: unstable at every sample period tried, from the law's {h0:.6g} s "
                         f"down to 1e-07 s" if h0 > 1e-7 else f"margin: h_max: unstable at the law's {h0:.6g} s "
                         "(periods below 1e-07 s are not searched)")
        elif math.isinf(h):
            lines.append(f"margin: h_max: stable at every sample period tried up to {limits['h_max']:g} s")
        else:
            lines.append(f"margin: h_max = {h:.6g} s ({1 / h:.6g} Hz): the longest sample period with the "
                         "one-sample map stable here")
        if K0:
            lines.append(f"  (h K_i = {h0 * K0:.3g} at the law's rate; apfc simulate's note fires beyond h K_i = 2, "
                         f"{K0 / 2:g} Hz here: forward Euler on int F~ alone, a rough test, not this margin)")
    if "b_s_min" in margins:
        b_s = margins["b_s_min"]
        lines.append(f"margin: b_s_min = {b_s:.6g} N s/m" if math.isfinite(b_s) else
                     f"margin: b_s_min: stable for no value up to {limits['b_s_min']:g}")
    if lines:
        lines.append("  margins are local: the linear model at this operating point, each with the others held "
                     "(an adaptive law's estimates where its run ends); a run from q0 passes through other states, "
                     "which can need more (a faster rate, a smaller K_i)")
    return lines


def check_outputs(json_path: str | Path | None, plot_path: str | Path | None) -> str | None:
    """The figure format of ``plot_path`` (its suffix: png, pdf, svg, ...; None without a
    figure), both outputs checked before any work: ValueError (one line naming the flags)
    where they are one file, or the suffix names no format matplotlib writes here."""
    import os
    from pathlib import Path

    if json_path is not None and plot_path is not None:
        a, b = Path(json_path), Path(plot_path)
        if a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b)):
            raise ValueError(f"--json {json_path} and --plot {plot_path}: one file for both (the figure would replace "
                             "the JSON); give each its own")
    if plot_path is None:
        return None
    from matplotlib.backend_bases import FigureCanvasBase

    kinds = sorted(k for k in FigureCanvasBase.get_supported_filetypes() if k != "pgf")  # pgf needs LaTeX
    suffix = Path(plot_path).suffix.lower().removeprefix(".")
    if suffix not in kinds:
        what = f"'.{suffix}' is not a figure format" if suffix else "no suffix to name the figure's format"
        raise ValueError(f"--plot {plot_path}: {what} (give one of .{', .'.join(kinds)})")
    return suffix
