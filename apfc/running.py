"""A run under way: its state, its loop of contact modes, events and samples with its
budgets (signals, wall time, events) checked between two solver calls, its progress on
stderr, and the exception of a run stopped."""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from apfc.hybrid import SimulationError
from apfc.result import Event, Rows

__all__ = ["Run", "SimulationStopped", "stopped"]


class SimulationStopped(SimulationError):
    """The run was stopped, not failed: a signal (``reason`` 'SIGINT' or 'SIGTERM') or a
    budget ('time budget', 'event budget'). ``exit_code`` is what a command exits with."""

    def __init__(self, message, t, state, reason: str, exit_code: int, result=None):
        super().__init__(message, t, state, result)
        self.reason, self.exit_code = reason, exit_code
        self.status = "interrupted" if reason in ("SIGINT", "SIGTERM") else "stopped"  # the result's status


@dataclass
class Run:
    """A run under way over its output times ``grid``: time, state, output times passed
    (grid[:k] <= t), contact mode, the closed loop's parameters P = [p, mode, F_d, G] (G:
    the gains) and the result function's [F_d, G] (``tail``), the rows and events so far,
    the next sample time, and the states watched for divergence with their scales."""

    grid: np.ndarray
    t: float
    X: np.ndarray
    k: int
    mode: np.ndarray
    P: np.ndarray
    p: np.ndarray
    F_d: np.ndarray
    G: np.ndarray
    tail: np.ndarray
    rows: Rows
    watched: np.ndarray
    scale: np.ndarray
    t_sample: float = 0.0
    events: list[Event] = field(default_factory=list)

    def integrate(self, hybrid, sampler, check_growth, *, stops, start, limit, max_events, progress) -> None:
        """Step the run to the grid's end: a mode at a time on ``hybrid``
        (``apfc.hybrid.HybridIntegrator``), the samples of ``sampler`` (or None) when due,
        ``check_growth(t, X, watched, scale)`` after each; a signal in ``stops``, the wall
        time since ``start`` past ``limit`` or ``max_events`` events raise KeyboardInterrupt
        with the reason in ``stops``."""
        report = _Progress(self.grid[-1], progress)
        hybrid.check(0.0, self.X, self.P)
        while self.k < len(self.grid):
            report(self.t, len(self.events), _within_budget(stops, start, limit))
            if sampler and self.t >= self.t_sample - 1e-12 * max(1.0, self.t_sample) and self._sample(sampler,
                                                                                                    check_growth):
                continue
            self.t, self.X, self.k, self.mode, self.P = hybrid.step(self.t, self.X, self.k, self.mode, self.P, self.p,
                                                                    self.F_d, self.grid, self.rows, self.events)
            check_growth(self.t, self.X, self.watched, self.scale)
            if len(self.events) >= max_events:
                stops.reason = "event budget"
                raise KeyboardInterrupt

    def _sample(self, sampler, check_growth) -> bool:
        """The sample due at t: as many samples as a batch vouches for (True: the loop goes
        on from where the batch ended), else one sample's update (False: then the plant
        moves on to the next output time)."""
        if sampler.fast:  # as many samples as a batch vouches for
            self.t, self.X, self.k, done = sampler.batch(self.t, self.X, self.k, self.P, self.mode, self.grid,
                                                         self.rows)
            if done:
                check_growth(self.t, self.X, self.watched, self.scale)
                self.t_sample = self.t  # the next sample is due at once
                return True
        self.X = sampler.sample(self.t, self.X, self.P, self.mode)
        self.rows.add([self.t], [self.X], self.mode)
        self.t_sample = self.grid[self.k] if self.k < len(self.grid) else np.inf  # the next output time
        return False


def _within_budget(stops, start, limit) -> float:
    """The wall time since ``start``; a signal received or the time budget ``limit`` spent
    stops the run (KeyboardInterrupt, the reason in ``stops``)."""
    if stops.reason:
        raise KeyboardInterrupt
    elapsed = time.perf_counter() - start
    if limit and elapsed > limit:
        stops.reason = stops.reason or "time budget"
        raise KeyboardInterrupt
    return elapsed


class _Progress:
    """A run's progress on stderr: at each tenth of its duration ``T``, and every 10 s of
    wall time when stuck. ``progress`` True: always; None: on a terminal, for runs longer
    than 2 s; False: never."""

    def __init__(self, T, progress):
        self.T, self.next, self.last = T, 0.1, 0.0
        self.on = (sys.stderr.isatty() and "auto") if progress is None else progress

    def __call__(self, t, n_events, elapsed) -> None:
        due = t >= self.next * self.T or elapsed > self.last + 10.0  # also when stuck
        if self.on and due and (self.on is True or elapsed > 2.0):
            print(f"  t = {t:7.3f} s ({100 * t / self.T:3.0f} %), {n_events} events, {elapsed:.1f} s", file=sys.stderr)
            self.next = (math.floor(10 * t / self.T) + 1) / 10
            self.last = elapsed


def stopped(stops, hybrid, t, X, n_events, limit) -> SimulationStopped:
    """The exception of a run stopped for ``stops.reason`` at (t, X), with its one-line
    message (``hybrid`` gives the state's text)."""
    reason = stops.reason
    why = {"SIGINT": "interrupted (SIGINT)", "SIGTERM": "terminated (SIGTERM)",
           "time budget": f"stopped: the run took longer than max_seconds = {limit:g} s of wall time,"
                          if limit else "stopped: time budget,",
           "event budget": f"stopped: {n_events} events, the event budget (max_events; a chattering "
                           "contact?)"}[reason]
    at = "at simulated t" if reason == "time budget" else "at t"
    return SimulationStopped(f"{why} {at}={t:.6g} s; state {hybrid.state_text(X)}", t, hybrid.state(X),
                             reason, stops.exit_code)
