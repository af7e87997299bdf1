"""Speed benchmark: apfc against scipy's Radau on the 40 s adaptive run, side by side.

Both integrate the same closed loop (the paper's adaptive run) at the same rtol/atol and
locate the same contact events: apfc with generated CasADi functions and CVODES, the
baseline with a hand-written numpy right-hand side in ``scipy.integrate.solve_ivp``
(method "Radau", terminal events, restart per contact mode). The two runs must agree
before any time is printed. Times are medians over ``runs`` runs in this process; the
ratio is baseline/apfc. The derive step is timed too (in process, median of 3).

Run: ``apfc bench`` (needs the ``bench`` extra: ``pip install -e .[bench]``).
"""

from __future__ import annotations

import importlib.util
import statistics
import time

import numpy as np

from apfc.model import load
from apfc.simulate import Simulator

RTOL, ATOL, DT, K_I, F_D = 1e-8, 1e-10, 0.01, 800.0, 2.0


def scipy_adaptive(duration: float, rtol=RTOL, atol=ATOL, dt=DT):
    """The adaptive closed loop written by hand in numpy, integrated by Radau.

    Returns (t, X, events) on the output grid; events is a list of (t, kind).
    """
    from scipy.integrate import solve_ivp

    model = load("single_link")
    P = model.defaults
    r, g, d, m_r, m, b, k, L_m, L_r = (P[n] for n in ("r", "g", "d", "m_r", "m", "b", "k", "L_m", "L_r"))
    names = model.theta_names
    gamma = np.array([model.gamma[n] for n in names])

    def phi(q, qd, F):
        J = r * np.cos(q)
        col = {"d/m": F / J, "d": (r * np.sin(q) / J) * qd**2, "b*d*delta/m": -qd,
               "d*delta*k/m": -r * np.sin(q) / J, "d*delta*k*(L_m - L_r)/m": -1.0 / J,
               "m_r": -0.5 * g * r * np.sin(q)}
        return np.array([col[n] for n in names]), J

    i_dm = names.index("d/m")

    def rhs(t, X, delta):
        q, qd, z, th = X[0], X[1], X[2], X[3:]
        phi0, J = phi(q, qd, 0.0)
        tau0 = phi0 @ th + J * (F_D + K_I * z)
        tau_F = th[i_dm] / J
        x = r * np.sin(q)
        G = -0.5 * m_r * g * r * np.sin(q)
        rest = -m * r * np.sin(q) * qd**2 + b * delta * J * qd + k * delta * (x + L_m - L_r)
        qdd = (tau0 - G - (J - tau_F) * rest) / (d + (J - tau_F) * m * J)
        F = m * J * qdd + rest
        Phi, _ = phi(q, qd, F)
        return np.concatenate([[qd, qdd, F_D - F], gamma * Phi / J * z])

    def guard(t, X, delta):
        return r * np.sin(X[0]) - (L_r - L_m)

    guard.terminal = True
    t_out = np.round(np.arange(0.0, duration + 0.5 * dt, dt), 12)
    t0, X, delta = 0.0, np.zeros(3 + len(names)), 0.0
    ts, Xs, events = [t0], [X], []
    while t0 < duration:
        guard.direction = 1.0 if delta == 0 else -1.0
        t_eval = t_out[(t_out > t0) & (t_out <= duration)]
        sol = solve_ivp(rhs, (t0, duration), X, method="Radau", t_eval=t_eval, events=guard,
                        args=(delta,), rtol=rtol, atol=atol)
        ts.extend(sol.t); Xs.extend(sol.y.T)
        if sol.status == 1 and len(sol.t_events[0]):
            t0, X = float(sol.t_events[0][0]), sol.y_events[0][0]
            delta = 1.0 - delta
            events.append((t0, "contact" if delta else "release"))
        elif sol.status != 0:
            raise RuntimeError(f"scipy baseline failed: {sol.message}")
        else:
            break
    return np.array(ts), np.array(Xs), events


def _median_time(fn, runs):
    times, out = [], None
    for _ in range(runs):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times, out


def main(runs: int = 5, duration: float = 40.0) -> int:
    if importlib.util.find_spec("scipy") is None:
        print("apfc bench needs scipy for its baseline: pip install -e '.[bench]'")
        return 2
    print(f"adaptive run, {duration:g} s, rtol={RTOL:g}, atol={ATOL:g}, dt={DT:g}; medians of {runs} runs")
    start = time.perf_counter()
    sim = Simulator("single_link", "adaptive", rtol=RTOL, atol=ATOL, dt=DT)
    sim.run(duration)
    first_time = time.perf_counter() - start
    t_apfc, _, res = _median_time(lambda: sim.run(duration), runs)
    t_base, _, (tb, Xb, ev_b) = _median_time(lambda: scipy_adaptive(duration), runs)
    # Agreement before any claim: same events, same final state.
    ev_a = [(e.t, e.kind) for e in res.events]
    if [k for _, k in ev_a] != [k for _, k in ev_b]:
        print(f"DISAGREE: apfc found {len(ev_a)} events, scipy {len(ev_b)}")
        return 1
    dt_ev = max((abs(a[0] - b[0]) for a, b in zip(ev_a, ev_b)), default=0.0)
    dX = np.max(np.abs(res.q[-1] - Xb[-1, 0]))
    dz = abs(res.int_F_err[-1] - Xb[-1, 2])
    print(f"agreement: {len(ev_a)} events, max event-time difference {dt_ev:.2e} s, "
          f"final |dq| = {dX:.2e}, final |d int F~| = {dz:.2e}")
    if dt_ev > 1e-4 or dX > 1e-5:
        print("DISAGREE beyond tolerance; no timing reported")
        return 1
    print(f"apfc (CasADi + CVODES): {1e3 * t_apfc:9.1f} ms   (first run incl. build: {1e3 * first_time:.1f} ms)")
    print(f"scipy Radau (numpy):    {1e3 * t_base:9.1f} ms")
    print(f"ratio scipy/apfc:       {t_base / t_apfc:9.1f}x")
    from derive.codegen import derive, render
    from derive.mechanisms import builtin

    mech = builtin()["single_link"]
    t_derive, _, _ = _median_time(lambda: render(derive(mech)), 3)
    print(f"derive + render single_link: {t_derive:.2f} s (median of 3, in process)")
    return 0
