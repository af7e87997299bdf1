"""The divergence watch's scales: which states a run watches, and the size of each.

A run stops as diverged where a watched state grows a millionfold past its scale
(``apfc.simulate.GROWTH``). The scales come from the model, so that the same mechanism
written in other units gets the same verdict:

- a joint's rate: the decade of half the width of the joint's operating range (q_range),
  per second: 1 rad/s or m/s for every built-in (ranges of 0.4-1.5), 1e6 um/s for a file
  in micrometres (q_range [-2e6, 2e6]); 1 where the file gives no q_range. The decade and
  not the width itself: the watch is an order of magnitude, a unit's power of ten is kept
  exactly (metres and micrometres then watch the same physical rate), and every built-in
  keeps the watch its runs were measured with;
- a compliant sensor's rate (x_m'): likewise, the decade of half the extent of x over the
  q_range box at the run's parameters;
- the integral of F~: max(1, |F_d|) N s; an estimate: max(1, |theta*|) of its group, every
  switch on or off (forces are in N whatever the length unit).

Positions may wind up (a spinning link) and held torques follow the law: not watched.
None depends on the run's duration: a run is the same as a longer one up to its end.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

__all__ = ["rate_scales", "scales"]


def _decade(size: float) -> float:
    """10^round(log10(size)); 1 for a size that is not positive and finite."""
    if not (math.isfinite(size) and size > 0):
        return 1.0
    return 10.0 ** round(math.log10(size))


def rate_scales(model) -> list[float]:
    """The watch's scale of each joint rate (unit of q per second): the decade of half its
    q_range's width, 1 where the model gives none."""
    ranges = model.q_ranges
    if ranges is None:
        return [1.0] * model.n
    return [_decade((hi - lo) / 2) for lo, hi in ranges]


def sensor_rate_scales(model, p) -> list[float]:
    """The watch's scale of each passive coordinate's rate (a compliant sensor's x_m'):
    the decade of half the extent of x over the corners and centre of the q_range box at
    parameters ``p``, 1 where the model gives no q_range."""
    ranges = model.q_ranges
    if ranges is None:
        return [1.0] * model.n
    points = list(itertools.product(*ranges)) + [tuple((lo + hi) / 2 for lo, hi in ranges)]
    s, zero = np.zeros(len(model.switches)), np.zeros(model.n)
    with np.errstate(all="ignore"):
        xs = np.array([np.array(model.joint_space(np.array(q), zero, p, s).x).ravel() for q in points])
    return [_decade(float(np.ptp(xs[:, i])) / 2) for i in range(model.n)]


def scales(loop, model, sensor: bool, X0, p, F_d) -> tuple[np.ndarray, np.ndarray]:
    """(indices, scales) of the states of ``loop`` watched for divergence (module
    docstring), each scale at least the state's size at the start ``X0``."""
    names, n = loop.state_names, model.n
    rates = dict(zip(model.state_labels()[1], rate_scales(model), strict=True))
    if sensor:
        rates.update(zip(names[3 * n:4 * n], sensor_rate_scales(model, p), strict=True))
    integral = set(model.component_names("int_F_err"))
    k = len(model.switches)  # the contact switches (not a saturation's)
    theta = np.fmax(*(np.abs(np.array(model.theta(p, s)).ravel()) for s in (np.zeros(k), np.ones(k))))
    theta = dict(zip((f"theta_hat_{i}" for i in model.theta_ids), np.nan_to_num(theta, nan=1.0, posinf=1.0),
                     strict=True))
    watched, scale = [], []
    for i, name in enumerate(names):
        if name in integral:
            least = max(1.0, float(np.max(np.abs(F_d))))
        elif name in theta:
            least = max(1.0, float(theta[name]))
        elif name in rates:
            least = rates[name]
        else:
            continue
        watched.append(i)
        scale.append(max(least, abs(float(X0[i]))))
    return np.array(watched, dtype=int), np.array(scale)
