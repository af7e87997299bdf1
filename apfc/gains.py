"""Default adaptation gains: a normalisation rule, for groups the mechanism file gives none.

    Gamma_i = K_i |theta*_i| / (T_a rms(Psi_i) F_d,rms),   T_a = 200 s

- |theta*_i| is the group's true value at the defaults, the largest over the switch values
  (a contact group is zero out of contact): the estimate must be able to travel that far;
- rms(Psi_i) is the size of its column of Psi = Phi/J (J^-T Phi for n joints: the column's
  Euclidean norm) along a nominal run: the non-adaptive law (exact theta*) over the same
  scenario, which follows F_d exactly;
- F_d,rms / K_i is the scale of int F~, the signal that drives the adaptation.

With these, theta_hat_i' = Gamma_i Psi_i int F~ moves every estimate by about its own size
in a common time, whatever the units of its group.

A group the nominal run does not excite (its share of the law's force, |theta*_i| rms(Psi_i),
below 1e-4 F_d,rms: a direction F_d leaves at zero, such as a six-joint arm's torques about a
held part) would get an unbounded gain from the rule (1.7e12 on a UR5's 1/I_p). It is given the
gain it would have were its share the force itself, Gamma_i = K_i theta*_i^2 / (T_a F_d,rms^2).
Every built-in mechanism's smallest share is 2.9e-3 F_d,rms or more, so none of them is touched.
A group whose true value is 0 (a URDF robot's first moment along a symmetry axis, when the
robot's parameters are unknowns) has no size for the rule to use; it gets Gamma_i = 0 (its
estimate stays at theta_hat_i(0)), and a gain of one's own adapts it.

T_a = 200 s was chosen by measurement (docs/tutorials/own-mechanism.md, "Gains without
guesswork"): the adaptive law converges with it on every built-in mechanism and on two new
ones; on the paper's run it gives the two contact groups 1927 and 1550 (the paper: 1000
each) and the small groups 0.9-113 (the paper: 10). T_a = 800 s fails on the paper's run
(F - F_d = 0.5 N at 40 s); 100-400 s converge everywhere.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

__all__ = ["T_A", "UNEXCITED", "fill", "rule"]

T_A = 200.0  # s
UNEXCITED = 1e-4  # a share below this fraction of F_d,rms: not excited by the nominal run


def rule(model, run_nominal, K_i: float | Sequence[float] = 800.0, params: dict | None = None) -> dict[str, float]:
    """Gamma per parameter group (by name) by the rule above, for ``model`` under the
    adaptive law with gain ``K_i`` (a number or a diagonal) at parameters ``params``.
    ``run_nominal(controller)`` runs the scenario under the given controller (here the
    non-adaptive law with the same K_i) and returns its ``apfc.result.Result``; the
    caller owns the scenario (``apfc.simulate.nominal_run`` runs it on a Simulator),
    so this module needs no simulator."""
    from apfc.controllers import NonAdaptive

    r = run_nominal(NonAdaptive(K_i=K_i))
    m = model
    p = m.params(params)
    known = np.array(m.known_values(p))
    n = len(r.t)
    rows = lambda a: a.reshape(len(r.t), -1).T  # noqa: E731  (N,) or (N, n) -> n x N
    Psi = np.array(m.psi.map(n)(rows(r.q), rows(r.qdot), rows(r.F), np.tile(known, (n, 1)).T, r.switches.T))
    if m.multi:  # n x (N m): Psi at each point, side by side; a column's size is its norm
        Psi = np.sqrt(np.sum(Psi.reshape(m.n, n, -1) ** 2, axis=0)).T
    rms_psi = np.sqrt(np.mean(Psi**2, axis=1))
    rms_F = float(np.sqrt(np.mean(np.sum(rows(r.F_d) ** 2, axis=0))))
    combos = itertools.product((0.0, 1.0), repeat=len(m.switches))
    theta = np.max([np.abs(np.array(m.theta(p, list(c))).ravel()) for c in combos], axis=0)
    k = float(np.exp(np.mean(np.log(K_i))))  # a diagonal K_i: its geometric mean
    gains = {}
    for name, th, ps in zip(m.theta_names, theta, rms_psi, strict=True):
        if th == 0 and rms_F > 0:  # its true value is 0: not adapted (the estimate stays at theta_hat(0))
            gains[name] = 0.0
            continue
        if not (th > 0 and rms_F > 0):
            raise ValueError(f"default adaptation gains: group {name} has |theta*| = {th:.3g} and "
                             f"rms(F_d) = {rms_F:.3g} on the nominal run; give its gain")
        size = rms_F / th if th * ps < UNEXCITED * rms_F else ps  # not excited: its share taken as F_d's
        gains[name] = float(k * th / (T_A * size * rms_F))
    return gains


def fill(model, ctrl, rule_for) -> tuple:
    """(``ctrl`` with a gain for every parameter group, the gains the rule gave it): an
    adaptive law, sampled or not, gets ``rule_for(K_i)``'s gains (the rule's {group: gain}
    at the law's K_i, over the caller's nominal run: ``apfc.simulate.resolve_gains``) for
    the groups neither it nor the model's table gives, every other option kept; the rule
    runs only when a group lacks a gain. Any other law is returned as it is."""
    from apfc.controllers import Adaptive, Sampled

    law = ctrl.inner if isinstance(ctrl, Sampled) else ctrl
    if not isinstance(law, Adaptive):
        return ctrl, {}
    out = law.for_model(model)  # groups as the model names them; two spellings of one refused
    missing = out.missing_gains(model)
    filled = {}
    if missing:
        rule = rule_for(law.K_i)
        filled = {n: rule[n] for n in missing}
        out.gamma = {**out.gains(model), **filled}  # every other option (theta0, robust modifications) kept
    if isinstance(ctrl, Sampled):
        return Sampled(out, ctrl.rate, ctrl.noise_F, ctrl.noise_q, ctrl.tau_max, ctrl.seed), filled
    return out, filled
