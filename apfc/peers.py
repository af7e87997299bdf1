"""The benchmark's peers: the paper's adaptive run written by hand, integrated by others.

What a user would write instead of apfc: the closed loop of section 4 under the adaptive
law (4.2)-(4.3) as one plain Python function (``closed_loop``), run as it is or compiled by
numba, integrated by ``scipy.integrate.solve_ivp`` (Radau, BDF, LSODA, DOP853) or by
SUNDIALS CVODE through scikit-sundae with its own root finding, restarting at each
contact and release (a terminal event in the direction of the next switch). Every peer
returns the same thing: the states on the output grid with the event rows, and the
events. Needs the ``bench`` extra (scipy, numba, scikit-sundae); apfc itself never
imports any of them.
"""

from __future__ import annotations

import math

import numpy as np

from apfc.model import load

__all__ = ["Scenario", "closed_loop", "guard", "run_scipy", "run_sundae", "PEERS"]

# The paper's columns, in a fixed order the hand-written law uses; mapped to the
# model's THETA order by name.
PAPER_GROUPS = ("d/m", "d", "b*d*delta/m", "d*delta*k/m", "d*delta*k*(L_m - L_r)/m", "m_r")


def closed_loop(t, X, delta, c, order, out):
    """The adaptive closed loop, written by hand: out = dX/dt for mode ``delta``.

    ``c`` = [r, g, d, m_r, m, b, k, L_m, L_r, F_d, K_i, gamma (model THETA order)...],
    ``order[i]`` the model index of paper column i. The force loop is solved exactly: the
    torque is tau0 + (theta_hat_(d/m)/J) F and the mass equation gives F.
    """
    r, g, d, m_r, m, b, k, L_m, L_r, F_d, K_i = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10]
    q, qd, z = X[0], X[1], X[2]
    s, co = math.sin(q), math.cos(q)
    J = r * co
    th0, th1, th2 = X[3 + order[0]], X[3 + order[1]], X[3 + order[2]]
    th3, th4, th5 = X[3 + order[3]], X[3 + order[4]], X[3 + order[5]]
    # Phi at F = 0, paper order: [F/J, (r s/J) qd^2, -qd, -r s/J, -1/J, -g r s/2]
    p1, p2, p3, p4, p5 = (r * s / J) * qd * qd, -qd, -r * s / J, -1.0 / J, -0.5 * g * r * s
    tau0 = p1 * th1 + p2 * th2 + p3 * th3 + p4 * th4 + p5 * th5 + J * (F_d + K_i * z)
    tau_F = th0 / J
    G = -0.5 * m_r * g * r * s
    rest = -m * r * s * qd * qd + b * delta * J * qd + k * delta * (r * s + L_m - L_r)
    qdd = (tau0 - G - (J - tau_F) * rest) / (d + (J - tau_F) * m * J)
    F = m * J * qdd + rest
    out[0], out[1], out[2] = qd, qdd, F_d - F
    gz = z / J
    out[3 + order[0]] = c[11 + order[0]] * (F / J) * gz
    out[3 + order[1]] = c[11 + order[1]] * p1 * gz
    out[3 + order[2]] = c[11 + order[2]] * p2 * gz
    out[3 + order[3]] = c[11 + order[3]] * p3 * gz
    out[3 + order[4]] = c[11 + order[4]] * p4 * gz
    out[3 + order[5]] = c[11 + order[5]] * p5 * gz


def guard(X, c):
    """x - (L_r - L_m): the mass touches the spring where it is > 0."""
    return c[0] * math.sin(X[0]) - (c[8] - c[7])


class Scenario:
    """The paper's adaptive run: constants, initial state, output grid, compiled functions."""

    def __init__(self, duration: float = 40.0, dt: float = 0.01, F_d: float = 2.0, K_i: float = 800.0):
        model = load("single_link")
        p = model.defaults
        self.duration, self.dt = duration, dt
        self.order = np.array([model.theta_names.index(n) for n in PAPER_GROUPS], dtype=np.int64)
        gamma = [model.gamma[n] for n in model.theta_names]
        self.c = np.array([p[n] for n in ("r", "g", "d", "m_r", "m", "b", "k", "L_m", "L_r")] + [F_d, K_i] + gamma)
        self.X0 = np.zeros(3 + len(gamma))
        n = round(duration / dt)
        self.grid = np.arange(n + 1) * dt
        self.grid[-1] = duration
        self._numba: tuple | None = None  # (closed_loop, guard) compiled, on first use

    def functions(self, engine: str):
        """(rhs(t, X, delta, out), guard(X)) run by plain Python or compiled by numba."""
        f, g = closed_loop, guard
        if engine == "numba":
            if self._numba is None:
                import numba

                self._numba = (numba.njit(cache=False)(closed_loop), numba.njit(cache=False)(guard))
                out = np.empty_like(self.X0)
                self._numba[0](0.0, self.X0, 0.0, self.c, self.order, out)  # compile now
                self._numba[1](self.X0, self.c)
            f, g = self._numba
        c, order = self.c, self.order
        return (lambda t, X, delta, out: f(t, X, delta, c, order, out)), (lambda X: g(X, c))


def _collect(ts, Xs, t, X):
    ts.append(np.atleast_1d(t))
    Xs.append(np.atleast_2d(X))


def run_scipy(sc: Scenario, method: str, rtol: float, atol: float, engine: str = "python"):
    """solve_ivp over each contact mode with a terminal guard event. Returns (t, X, events)."""
    from scipy.integrate import solve_ivp

    rhs, g = sc.functions(engine)
    n = len(sc.X0)

    def fun(t, X, delta):
        out = np.empty(n)
        rhs(t, X, delta, out)
        return out

    def event(t, X, delta):
        return g(X)

    event.terminal = True  # type: ignore[attr-defined]  # solve_ivp reads an event's terminal, direction
    t0, X, delta = 0.0, sc.X0.copy(), 0.0
    ts, Xs, events = [np.array([0.0])], [X[None, :]], []
    while True:
        event.direction = 1.0 if delta == 0 else -1.0  # type: ignore[attr-defined]
        t_eval = sc.grid[sc.grid > t0]
        sol = solve_ivp(fun, (t0, sc.duration), X, method=method, t_eval=t_eval, events=event,
                        args=(delta,), rtol=rtol, atol=atol)
        if sol.status == -1:
            raise RuntimeError(f"scipy {method} failed at t={sol.t[-1] if len(sol.t) else t0}: {sol.message}")
        # no output time left in the interval: solve_ivp gives y as an empty list
        _collect(ts, Xs, sol.t, np.asarray(sol.y, dtype=float).reshape(n, -1).T)
        if sol.status != 1:
            break
        t0, X = float(sol.t_events[0][0]), sol.y_events[0][0]
        _collect(ts, Xs, [t0, t0], [X, X])
        delta = 1.0 - delta
        events.append((t0, "contact" if delta else "release"))
    return np.concatenate(ts), np.vstack(Xs), events


def run_sundae(sc: Scenario, rtol: float, atol: float, engine: str = "numba"):
    """SUNDIALS CVODE (BDF) through scikit-sundae, its own root finding, one solve per mode."""
    from sksundae.cvode import CVODE

    rhs, g = sc.functions(engine)

    def rhsfn(t, y, yp, delta):
        rhs(t, y, delta[0], yp)

    solvers = {}
    for delta, direction in ((0.0, 1), (1.0, -1)):
        def eventsfn(t, y, ev, data):
            ev[0] = g(y)

        eventsfn.terminal, eventsfn.direction = [True], [direction]  # type: ignore[attr-defined]  # CVODE reads them
        solvers[delta] = CVODE(rhsfn, userdata=np.array([delta]), eventsfn=eventsfn, num_events=1,
                               rtol=rtol, atol=atol, max_num_steps=100000)
    t0, X, delta = 0.0, sc.X0.copy(), 0.0
    ts, Xs, events = [np.array([0.0])], [X[None, :]], []
    while True:
        tspan = np.concatenate([[t0], sc.grid[sc.grid > t0]])
        sol = solvers[delta].solve(tspan, X)
        if not sol.success:
            raise RuntimeError(f"scikit-sundae failed at t={sol.t[-1]}: {sol.message}")
        if sol.status != 2:  # 2: a terminal event (appended as the last output)
            _collect(ts, Xs, sol.t[1:], sol.y[1:])
            break
        t0, X = float(sol.t[-1]), sol.y[-1]
        _collect(ts, Xs, sol.t[1:-1], sol.y[1:-1])
        _collect(ts, Xs, [t0, t0], [X, X])
        delta = 1.0 - delta
        events.append((t0, "contact" if delta else "release"))
    return np.concatenate(ts), np.vstack(Xs), events


# name -> runner(scenario, rtol, atol)
PEERS = {
    "scipy Radau, Python RHS": lambda sc, rt, at: run_scipy(sc, "Radau", rt, at),
    "scipy BDF, Python RHS": lambda sc, rt, at: run_scipy(sc, "BDF", rt, at),
    "scipy LSODA, Python RHS": lambda sc, rt, at: run_scipy(sc, "LSODA", rt, at),
    "scipy LSODA, numba RHS": lambda sc, rt, at: run_scipy(sc, "LSODA", rt, at, "numba"),
    "SUNDIALS CVODE (scikit-sundae), numba RHS": run_sundae,
}
