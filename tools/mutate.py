#!/usr/bin/env python3
"""Mutation check: does the test suite notice plausible bugs in apfc?

A fixed list of hand-written mutants (``MUTANTS`` below: each one plausible bug, an exact
source snippet of one module and its replacement, and the test files that should catch
it) is planted one at a time in a scratch copy of the repository (its tracked files,
``git ls-files``, plus any untracked test files under tests/), and the mutant's test
files are run there with ``python -m pytest -x -q -p no:cacheprovider`` (and ``-n 0``
where pytest-xdist is installed: the mutants run in parallel instead; cwd = the copy,
PYTHONPATH = the copy, so the copy's ``apfc``, ``derive`` and ``generated`` shadow
the editable install). pytest failing kills the mutant; passing, it survives. A mutant
that runs longer than ``--timeout`` counts as killed (reported as "timeout"); pytest exit
4 or 5 (usage error, no tests collected) is an error of this tool, not a kill.

The mutants fall in two areas, each held to the same target: ``core``, the simulator
(apfc/cvodes.py, simulate.py with running.py, assemble.py and inputs.py, stops.py,
closed_loop.py, controllers/), where tests/test_core.py, when it exists, is added to
every mutant's test files; and ``around``, the code around it (the control step, the
default gain rule, studies, scenarios and run records, the guards of expressions and of
output files).

Before anything runs, every mutant's snippet must occur exactly once in its file and its
replacement must change the file (so the list stays honest as the code changes), and the
selected test files must pass on the unmutated copy (the baseline).

Usage (from the repository root, in its venv; standard library only)::

    python tools/mutate.py                    # every mutant, one at a time
    python tools/mutate.py --jobs 2           # two at a time, each in its own copy
    python tools/mutate.py --area around      # one area only (core or around)
    python tools/mutate.py --list             # the mutants, their areas and test files
    python tools/mutate.py --only E1,E2 --report /tmp/mutants.md   # (.md or .csv)
    python tools/mutate.py --timeout 300      # per mutant, seconds (default 600)

It prints one line per mutant as it finishes (id, killed/survived/timeout, seconds,
description) and at the end, per area, "killed K of N (P %)" with the survivors. Exit
status: 0 if at least 90 % are killed in every area run, 1 otherwise, 2 on an error of
the tool (a stale snippet, a failing baseline, a mutant whose tests could not be collected).

How long, with ``--jobs 2`` on a 2-core machine: both areas about 30 minutes (129
mutants then, 83 core and 46 around; measured 29.7 min; 142 now): a baseline of 3-4 minutes, then most
mutants are killed by their first failing test within seconds; a study mutant runs most
of tests/test_study.py, about 80 s, before the test that kills it; a surviving one runs
all its files, up to a minute or two; a mutant that hangs costs its timeout. The core
alone measured 9.3 min (with 89 mutants then). With ``--jobs 1``, about twice that.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import csv
import importlib.util
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE_TEST = "tests/test_core.py"  # added to every core mutant's tests when it exists
# the areas: the simulator's core, and the code around it (the step, the gain rule,
# studies, scenarios and run records, the guards of expressions and output files)
CORE_FILES = ("apfc/cvodes.py", "apfc/hybrid.py", "apfc/slides.py", "apfc/sampling.py", "apfc/simulate.py",
              "apfc/running.py", "apfc/assemble.py", "apfc/inputs.py",
              "apfc/stops.py", "apfc/watch.py", "apfc/closed_loop.py", "apfc/controllers/")
AREAS = ("core", "around")
# pytest-xdist, if installed, runs in-process (-n 0 overrides an addopts "-n 2"): the mutants
# themselves are run in parallel (--jobs), and -x stops at the first failure at once
XDIST_OFF = ["-n", "0"] if importlib.util.find_spec("xdist") else []
KILL_RATE = 0.90


@dataclass(frozen=True)
class Mutant:
    id: str
    file: str          # relative to the repository root
    old: str           # exact snippet; must occur exactly once in the file
    new: str           # its replacement
    description: str   # the bug, in one line
    tests: tuple       # test files to run, relative to the root


def M(ident, file, old, new, description, *tests):
    return Mutant(ident, file, old, new, description, tuple(tests))


# test files, by area
EV, PF, PM, ER = "tests/test_events.py", "tests/test_prefix.py", "tests/test_paper_math.py", "tests/test_errors.py"
SA, SE, RO = "tests/test_sampled.py", "tests/test_sensor.py", "tests/test_robust.py"
HO, JO, CS = "tests/test_hostile.py", "tests/test_joints.py", "tests/test_control_step.py"
SC, CL, ME = "tests/test_scenario.py", "tests/test_cli_and_examples.py", "tests/test_mechanisms.py"

CV, SIM, ST, CLP = "apfc/cvodes.py", "apfc/simulate.py", "apfc/stops.py", "apfc/closed_loop.py"
HYB, SMP, SLI = "apfc/hybrid.py", "apfc/sampling.py", "apfc/slides.py"
RUN, ASM = "apfc/running.py", "apfc/assemble.py"
AD, NA, PIF, SAF, BA = ("apfc/controllers/adaptive.py", "apfc/controllers/nonadaptive.py", "apfc/controllers/pi.py",
                        "apfc/controllers/sampled.py", "apfc/controllers/base.py")
STP, GA = "apfc/step.py", "apfc/gains.py"
SCN, EXP, SEX, FIL = "apfc/scenario.py", "apfc/expr.py", "derive/safe_expr.py", "apfc/files.py"
STA, STR, STT, STE, STN = ("apfc/study/axes.py", "apfc/study/runs.py", "apfc/study/table.py", "apfc/study/executors.py",
                           "apfc/study/runner.py")
STY, MF = "tests/test_study.py", "tests/test_mechfile.py"
FA, R4 = "tests/test_faults.py", "tests/test_round4.py"
DOOR, CHK = "apfc/cli/door.py", "apfc/controllers/checked.py"
PIN, UNI, JOI, RST = "tests/test_pinned.py", "tests/test_units_scale.py", "tests/test_joints.py", "tests/test_result.py"
URD, UCH, RBD, RCG = "derive/urdf.py", "derive/urdf_chain.py", "apfc/rigid_body.py", "derive/robot_codegen.py"
UPIN, URT, UROB = "tests/test_robots_pinocchio.py", "tests/test_urdf.py", "tests/test_urdf_robot.py"
UR5T, IDF, IDT = "tests/test_urdf_ur5.py", "apfc/identify.py", "tests/test_identify.py"
LOGS, IDC, IDCT = "apfc/logs.py", "apfc/cli/ident.py", "tests/test_identify_cli.py"
SIT = "tests/test_study_identify.py"
RUK, RUT = "apfc/robot_unknown.py", "tests/test_urdf_unknown.py"

MUTANTS = [
    # -- cvodes.py: the mode integrator ---------------------------------------------------------
    # (W_SCALE = 1 is no mutant: w is then integrated scaled by atol and stays out of the
    # error test in practice; measured: the same few steps per call on a guard. Unscaled, it
    # is back under error control: a call settling onto a guard fails, as before the fix.)
    M("C1", CV, "self._w_scale = W_SCALE * atol", "self._w_scale = 1.0",
      "w integrated unscaled: back under CVODES' error control (W_SCALE lost)", PF, EV),
    M("C2", CV, "return ca.mmax(ca.vertcat(*wrong, singular))", "return ca.mmax(ca.vertcat(*wrong))",
      "a singular law no longer freezes the mode (only guards do)", ER, EV),
    M("C3", CV, "return ca.if_else(switch > 0.5, guard <= 0, guard > 0)",
      "return ca.if_else(switch > 0.5, guard < 0, guard >= 0)",
      "wrong side of a guard: a state exactly on it no longer counts as crossed", PF, EV),
    M("C4", HYB, "end = len(grid) - int(len(grid) > 1 and not _regular(grid[-1] - grid[-2], self.dt, grid[-1]))",
      "end = len(grid)",
      "the shorter last output interval put back at the end of a regular call", PF, EV, SC),
    M("C12", HYB, "end = len(grid) - int(len(grid) > 1 and not _regular(grid[-1] - grid[-2], self.dt, grid[-1]))",
      "end = len(grid) - int(len(grid) > 1 and grid[-1] - grid[-2] < (1 - 1e-9) * self.dt)",
      "only a shorter last interval gets its own call (a hair longer one is refused by advance)", PF, EV),
    M("C5", CV, "b[0], a[0] = times[0] - t, t", "b[0], a[0] = times[0] - t, times[0]",
      "a call's first (or lone last) interval mapped one interval late (t wrong in F_d(t))", SC, PF, EV),
    M("C6", CV, "b[1:], a[1:] = h, times[0] - h", "b[1:], a[1:] = h, times[0]",
      "regular intervals' time offset one interval late (F_d(t) read h ahead)", SC, PF),
    M("C11", CV, "            if m > 2 and not regular(times[-1] - times[-2], h, times[-1]):\n"
      "                raise ValueError(\"advance takes regular output times after the first\")\n", "",
      "advance no longer refuses irregular output times after the first", PF, EV),
    M("C7", CV, "out[-1, :done] / self._w_scale) from None", "out[-1, :done]) from None",
      "a failed call's w handed back unscaled", PF),
    M("C8", CV, "done = int(np.argmin(np.isfinite(out).all(axis=0)))",
      "done = int(np.argmin(np.isfinite(out).all(axis=0))) - 1",
      "a failed call keeps one completed output time fewer", PF),
    M("C9", CV, "ode = ca.vertcat(ca.if_else(frozen, ca.DM.zeros(lp.nx), lp.rhs), frozen * self._w_scale)",
      "ode = ca.vertcat(ca.if_else(frozen, ca.DM.zeros(lp.nx), lp.rhs), (1 - frozen) * self._w_scale)",
      "w counts the unfrozen time instead of the frozen time", EV, PM),
    M("C10", CV, "SINGULAR = 1e-9 ", "SINGULAR = 1e-3 ",
      "the singularity threshold too coarse (1e-3): a law is declared singular far from where it is", ER, EV),
    # a guard of t (the saturation's, under F_d(t)) read at the freeze's time t - w (issue 32)
    M("C13", CV, "frozen = ca.substitute(frozen, lp.t, lp.t - w / self._w_scale)", "pass",
      "a freezing test of t read at the current t: a frozen state thaws as F_d(t) swings back, its crossing lost",
      "tests/test_time_guards.py"),
    M("C14", CV, "frozen = ca.substitute(frozen, lp.t, lp.t - w / self._w_scale)",
      "frozen = ca.substitute(frozen, lp.t, lp.t + w / self._w_scale)",
      "a freezing test of t read w after the current t instead of w before it (at the freeze)",
      "tests/test_time_guards.py"),

    # -- simulate.py: event location ---------------------------------------------------------------
    M("E1", HYB, "step = float(np.clip(step, -horizon, t_f - t))", "step = -float(np.clip(step, -horizon, t_f - t))",
      "the located event moved one Newton step forward instead of back", PM, EV),
    M("E2", HYB, "rows.add([t_e], [X_e], mode)\n        for i in np.nonzero(new != mode)[0]:\n"
      "            on, off = (\"contact\", \"release\") if i < self._contacts else (\"saturate\", \"desaturate\")\n"
      "            events.append(Event(float(t_e), on if new[i] else off, self.switches[i]))\n"
      "        rows.add([t_e], [X_e], new)",
      "rows.add([t_e], [X_e], new)\n        for i in np.nonzero(new != mode)[0]:\n"
      "            on, off = (\"contact\", \"release\") if i < self._contacts else (\"saturate\", \"desaturate\")\n"
      "            events.append(Event(float(t_e), on if new[i] else off, self.switches[i]))\n"
      "        rows.add([t_e], [X_e], mode)",
      "the left- and right-limit rows at an event swapped (new mode first)", EV),
    M("E3", HYB, "j = int(np.argmax(np.where(fired, tau, -np.inf)))",
      "j = int(np.argmin(np.where(fired, tau, -np.inf)))",
      "with several guards fired, the latest (or an unfired one) taken instead of the earliest", PF, EV),
    M("E4", HYB, "step = (g[j] - (eta if new_positive else -eta)) / rate[j]",
      "step = (g[j] - (-eta if new_positive else eta)) / rate[j]",
      "the landing offset eta on the old side of the guard instead of the new", EV, PM),
    M("E5", HYB, "elif self.retried != t_f:", "elif self.retried is None:",
      "an unconfirmed freeze is retried once per run instead of once per freeze", EV, PF),
    M("E6", SLI, "return 1e-6 * max(1.0, abs(t))", "return 1e-12 * max(1.0, abs(t))",
      "the round-off horizon of a crossing too small (1e-12 instead of 1e-6)", PF, EV),
    M("E7", HYB, "fired = (g > 0) != (mode > 0.5)", "fired = (g > 0) == (mode > 0.5)",
      "a fired guard detected with the comparison inverted", EV),
    M("E8", HYB, "keep = times < t_e\n", "keep = np.ones(len(times), bool)\n",
      "the frozen output rows after the located event kept (and counted as passed)", EV, PM),
    M("E9", HYB, "                rows.add(times[before], Xs[before], mode)  # the rows up to the freeze stand\n", "",
      "a run that turns singular drops the rows it computed before the freeze", ER, EV),

    # -- slides.py, hybrid.py: a slide along a guard held at its freeze ---------------------------
    M("H1", SLI,
      "return bool(np.any((g > 0) != (np.asarray(mode) > 0.5)) or np.min(np.abs(ago(g, rate))) <= horizon(t))",
      "return True", "any held freeze taken for an event (one short of a guard at rest on it too)", PF),
    M("H2", CV, "            frozen = ca.fmax(frozen, w > 0)\n", "            pass\n",
      "the held integrator's freeze does not hold", PF),
    M("H3", HYB, "        if mode is not None:  # a slide along a guard is held",
      "        if False:  # a slide along a guard is held",
      "a slide's interval never integrated with the freeze held", PF),
    M("H4", HYB, "max(SLIDE_FLOOR, math.ceil(SLIDE_RATE * dt))", "max(SLIDE_FLOOR, math.ceil(SLIDE_RATE * 0.02))",
      "the first attempt's budget for a slide not scaled by the output interval (2000 at every dt)", PF),
    M("H5", HYB, "max(SLIDE_FLOOR, math.ceil(SLIDE_RATE * dt))",
      "max(SLIDE_FLOOR // 5, math.ceil(SLIDE_RATE * dt) // 10)",
      "the first attempt's budget a tenth of the slide budget: normal runs fail first attempts (the paper's PI)", PF),
    M("H6", HYB, "self.slide_steps = max(self.slide_steps, SLIDE_MARGIN * (self.mode.totals[\"steps\"] - before))",
      "pass", "the run's own hard intervals do not raise the budget: a stiff loop fails it at every call", SA),

    # -- simulate.py: the run loop, calls, retries ----------------------------------------------
    M("R1", RUN, "    elapsed = time.perf_counter() - start\n"
      "    if limit and elapsed > limit:\n"
      "        stops.reason = stops.reason or \"time budget\"\n"
      "        raise KeyboardInterrupt\n",
      "    elapsed = time.perf_counter() - start\n",
      "the wall-time budget checked only by the alarm, not between solver calls", HO),
    M("R2", HYB, "if self.stops is not None and self.stops.reason:"
      "  # a signal or the time budget, not a solver failure\n"
      "                raise KeyboardInterrupt from None\n",
      "pass\n",
      "a call cut short by a signal retried as if it were a solver failure", HO),
    M("R3", SIM, "n_rows = T / self.dt * (2 if self.sampler else 1)", "n_rows = T / self.dt",
      "the row budget of a sampled run forgets its two rows per sample", HO, SA),
    M("R4", HYB, "            done = len(exc.Xs)\n", "            done = 0\n",
      "the CallFailed salvage dropped: a failed call's completed outputs discarded", PF),
    M("R5", HYB, "many = on_grid and not self.one_interval and t != self.retry_at",
      "many = on_grid and not self.one_interval",
      "the single-interval retry after a failed call dropped", PF),
    M("R6", HYB, "many = on_grid and not self.one_interval and",
      "many = on_grid and",
      "a sampled run integrates many sample intervals per call (torque not updated)", SA),
    M("R7", HYB, "on_grid = t == (grid[k - 1] if k else 0.0)", "on_grid = t == (grid[k] if k else 0.0)",
      "on-grid test off by one: every call integrates a single output interval", PF, EV),
    M("R8", HYB, "return times[-1], Xs[-1], k + len(times), mode, P",
      "return times[-1], Xs[-1], k + len(times) - 1, mode, P",
      "output times passed counted one short", PF, EV),
    M("R9", HYB, "if exc.w[-1] == 0:", "if exc.w[-1] != 0:",
      "after a failed call the retry mark set when the mode froze instead of when it did not", PF),
    M("R10", SIM, "n = math.floor(T / self.dt + 1e-9)", "n = math.ceil(T / self.dt + 1e-9)",
      "the output grid has one interval too many (a duplicate final time)", PF, EV),
    M("R11", HYB, "bad = np.nonzero(~(ratio > SINGULAR))[0]", "bad = np.nonzero(ratio < SINGULAR)[0]",
      "the state check lets a NaN singularity ratio through", ER),
    M("R12", SIM, "X = np.concatenate([q, qdot, self._relaxed_sensor(q, qdot, p),",
      "X = np.concatenate([qdot, q, self._relaxed_sensor(q, qdot, p),",
      "q0 and qdot0 swapped in the initial state", ER, PM),
    M("R13", GA, "filled = {n: rule[n] for n in missing}", "filled = dict(rule)",
      "the default rule overrides the gains the user or the file gave", CORE_TEST, SC, ME),
    M("R14", GA, "rule = rule_for(law.K_i)", "rule = rule_for(800.0)",
      "default gains computed for K_i = 800 whatever the law's K_i", CORE_TEST, SC, ME, SE),

    # -- simulate.py: sampled-data runs and the compliant sensor --------------------------------
    M("S1", SMP, "clipped = np.clip(tau, -ctrl.tau_max, ctrl.tau_max)", "clipped = np.minimum(tau, ctrl.tau_max)",
      "torque saturation applied only from above (no lower bound at -tau_max)", SA),
    M("S2", GA, "Sampled(out, ctrl.rate, ctrl.noise_F, ctrl.noise_q,",
      "Sampled(out, ctrl.rate, ctrl.noise_q, ctrl.noise_F,",
      "a sampled adaptive law given default gains is rebuilt with noise_F and noise_q swapped", CORE_TEST, SA, RO),
    M("S3", SIM, "return np.concatenate([out.x.full().ravel(), out.xdot.full().ravel()])",
      "return np.concatenate([out.x.full().ravel(), np.zeros(self.model.n)])",
      "a compliant sensor starts with x_m' = 0 instead of J q0'", SE),
    M("S4", SIM, "        if sampled:\n"
      "            self.dt = 1.0 / sampled.rate  # the output grid is the sample grid\n", "",
      "the output grid not set to the sample grid (samples only every dt)", SA),
    M("S5", RUN, "if sampler and self.t >= self.t_sample - 1e-12 * max(1.0, self.t_sample)",
      "if sampler and self.t > self.t_sample",
      "sample-time test strict: no sample at t = 0, and samples at events", SA),
    M("S6", SMP, "zip(S.args, (q, qdot, F, F_d, xc, 1.0 / ctrl.rate, mode), strict=True)",
      "zip(S.args, (q, qdot, F_d, F, xc, 1.0 / ctrl.rate, mode), strict=True)",
      "measured and desired force swapped at the control step (a sample through CVODES)", SA),
    M("S7", SMP, "out[self._np:self._np + n], out[self._np + n:] = tau, xc_next",
      "out[2 * n:3 * n], out[3 * n:] = tau, xc_next",
      "the held torque written at the rigid loop's offset (wrong with a compliant sensor)", SE, SA),
    M("S8", RUN, "        self.rows.add([self.t], [self.X], self.mode)\n        self.t_sample", "        self.t_sample",
      "the row after a sample's update not recorded", SA),
    M("S9", ASM, "x_m=vec(X[:, 2 * k:3 * k].T) if self.sensor", "x_m=vec(X[:, 3 * k:4 * k].T) if self.sensor",
      "the result's x_m read from the sensed mass's rate", SE),
    M("S10", SMP, "z = self.noise(self.index)[0]\n        if ctrl.noise_q:\n            q = q + ctrl.noise_q * z[:n]",
      "z = self.noise(self.index)[0]\n        if ctrl.noise_q:\n            q = q + ctrl.noise_F * z[:n]",
      "the noise on q drawn with noise_F's deviation (a sample through CVODES)", SA),

    # -- sampling.py: each noise its own draws, on either path (issue 32, 3f) ----------------------
    M("Z1", SMP, "        if ctrl.noise_F:\n            F = F + ctrl.noise_F * z[self._nq:self._nq + n]\n"
      "        S = self.control",
      "        if ctrl.noise_F:\n            F = F + ctrl.noise_F * z[:n]\n        S = self.control",
      "a sample through CVODES: F's noise from q's draws (one stream shared)", SA),
    M("Z2", SMP, "        if ctrl.noise_F:\n            F = F + ctrl.noise_F * z[self._nq:self._nq + n]\n"
      "        mode = P[", "        if ctrl.noise_F:\n            F = F + ctrl.noise_F * z[:n]\n        mode = P[",
      "the batches: F's noise from q's draws (one stream shared)", SA),
    M("Z3", SMP, "z = self.noise(self.index)[0]\n        if ctrl.noise_q:\n            q = q + ctrl.noise_q * z[:n]\n"
      "        if ctrl.noise_F:\n            F = F + ctrl.noise_F * z[self._nq:self._nq + n]",
      "z = self.noise(self.index)[0]\n        if ctrl.noise_q:\n            q = q + ctrl.noise_q * z[self._nz - n:]\n"
      "        if ctrl.noise_F:\n            F = F + ctrl.noise_F * z[:n]",
      "a sample through CVODES: the draws of q and F swapped", SA),
    M("Z4", SMP, "        if ctrl.noise_q:\n            q = q + ctrl.noise_q * z[:n]\n"
      "        if ctrl.noise_F:\n            F = F + ctrl.noise_F * z[self._nq:self._nq + n]\n        mode = P[",
      "        if ctrl.noise_q:\n            q = q + ctrl.noise_q * z[self._nz - n:self._nz]\n"
      "        if ctrl.noise_F:\n            F = F + ctrl.noise_F * z[:n]\n        mode = P[",
      "the batches: the draws of q and F swapped", SA),
    M("J1", SMP, "return self._decided[key] and bool(self._options)", "return self._decided[key]",
      "after a failed compilation a body of another size compiled again with no options (TypeError)",
      "tests/test_jit.py"),
    M("K1", SMP, "return samples >= COMPILE_SAMPLES", "return samples >= 50_000",
      "the default compiles every run of 50000 samples, paid back or not (the old rule)", "tests/test_jit.py"),
    M("K2", SMP, "self._always or compile_pays(left)", "self._always or compile_pays(self.index + left)",
      "the default decides a body's compilation on the whole run, not the samples left to use it", "tests/test_jit.py"),

    # -- behaviour pinned by tests/test_pinned.py (issue 32, 3g) and the watch's scale (3d) ------
    M("Q1", SIM, "mode = self.hybrid.settle(0.0, X, p, F_d, (self.hybrid.point(0.0, X, P)[0] > 0).astype(float))",
      "mode = (self.hybrid.point(0.0, X, P)[0] > 0).astype(float)",
      "the saturation at t = 0 decided with the unsaturated force only", PIN, EV, JOI),
    M("Q2", CLP, "ca.jtimes(g, X, rhs) + ca.jacobian(g, t))", "ca.jtimes(g, X, rhs))",
      "the saturation guard's rate without the explicit time derivative of an F_d(t)", PIN, EV, SC),
    M("Q3", HYB, "while hi - lo > 1e-9 * (times[0] - t):", "while hi - lo > 1e-9:",
      "a failed call's bisection tolerance absolute instead of relative to the interval", PIN, PF, ER),
    M("Q4", HYB, "j = int(np.argmin(np.abs(ago)))", "j = int(np.argmin(ago))",
      "with no guard fired, the nearest crossing picked without |.| (the furthest ahead)", PIN, EV, PF),
    M("Q5", "apfc/result.py", "near = np.rint(k)", "near = np.floor(k)",
      "--record-every's sample index by floor instead of rounding", PIN, SA, RST),
    M("W1", "apfc/watch.py", "return [_decade((hi - lo) / 2) for lo, hi in ranges]", "return [1.0] * model.n",
      "the divergence watch's rate scale 1 whatever the model's unit (a file in micrometres diverges)", UNI, SA),

    # -- stops.py --------------------------------------------------------------------------------
    M("T1", ST, "        if self.reason:  # the first stop wins; later signals must not break its clean-up\n"
      "            return\n", "",
      "a second signal overrides the first's stop reason", HO),
    M("T2", ST, "            signal.raise_signal(signal.SIGINT if self.reason == \"SIGINT\" else signal.SIGTERM)",
      "            pass",
      "a signal arriving after the run's last look at its stop reason is not handed back", HO),
    M("T8", ST, "if self.reason in (\"SIGINT\", \"SIGTERM\") and not reported:",
      "if self.reason in (\"SIGINT\", \"SIGTERM\") and not reported and exc[0] is None:",
      "a signal followed by a failure of another cause is not handed back", HO),
    M("T3", ST, "EXIT = {\"SIGINT\": 130, \"SIGTERM\": 143}", "EXIT = {\"SIGINT\": 143, \"SIGTERM\": 130}",
      "exit codes of SIGINT and SIGTERM swapped", HO),
    M("T4", ST, "self.reason = record(signum) if signum in NAMES else \"time budget\"",
      "self.reason = record(signum) if signum in NAMES else \"SIGINT\"",
      "the alarm of the time budget reported as SIGINT", HO),
    M("T5", ST, "if not (self._stops.reason or self._held):", "if not self._held:",
      "CasADi's 'failed: KeyboardInterrupt' lines no longer filtered while stopping", HO),
    M("T6", ST, "        if self.armed:  # abort the CVODES call",
      "        if not self.armed:  # abort the CVODES call",
      "a signal raises outside solver calls and not inside them", HO),
    M("T7", ST, "        if signal.SIGALRM in self._saved:\n            signal.setitimer(signal.ITIMER_REAL, 0)\n", "",
      "the budget's alarm timer left running after the run", HO, PF),

    # -- closed_loop.py ----------------------------------------------------------------------------
    M("L1", CLP, "qddot, force, den, den_scale = model.plant(q, qdot, p, s, tau0, tau_F)",
      "qddot, force, den, den_scale = model.plant(q, qdot, p, s, tau_F, tau0)",
      "tau0 and tau_F swapped in the plant call", PM),
    M("L2", CLP, "    if ca.depends_on(tau_F, F):", "    if False and ca.depends_on(tau_F, F):",
      "a torque not affine in F is no longer refused", ER, CS, PM),
    M("L3", CLP, "    sing = [(f\"the force loop determinant {loop}\", den, den_scale)]\n", "    sing = []\n",
      "the force loop determinant dropped from the singularities", ER),
    M("L4", CLP, "ca.fmax(ca.fmin(q[i] - lo, hi - q[i]), 0.0)", "ca.fmin(q[i] - lo, hi - q[i])",
      "the range margin not clipped at 0 (beyond the range counts as regular)", EV),
    M("L5", CLP, "sing_ratio = ca.vertcat(*[ca.fabs(v) / sc for _, v, sc in sing])",
      "sing_ratio = ca.vertcat(*[v / sc for _, v, sc in sing])",
      "the singularity ratio without |.| (a negative determinant counts as singular)", ER, PF, PM),
    M("L6", CLP, "+ sensor.damping * (xdot - xdot_m)", "+ sensor.damping * (xdot_m - xdot)",
      "sensor damping force of the wrong sign", SE),
    M("L7", CLP, "robot = tau - C - G - ca.mtimes(J.T, force)", "robot = tau - C - G + ca.mtimes(J.T, force)",
      "the sensor's reaction on the robot of the wrong sign", SE),
    M("L8", CLP, "    sing = [(\"the robot inertia H\", det_ratio(H)),\n"
      "            (\"the passive inertia H_p* (a sensed mass needs one)\", det_ratio(Hp))]",
      "    sing = [(\"the robot inertia H\", det_ratio(H))]",
      "the guard against a vanishing sensed mass removed", SE),
    M("L9", CLP, "(v <= 0 if low is not None else v < 0)", "(v <= 0)",
      "Sensor refuses zero damping", SE),
    M("L10", CLP, "(v <= 0 if low is not None else v < 0)", "(v < 0)",
      "Sensor accepts zero stiffness", SE),
    M("L11", CLP, "return (4 if self.sensor else 2) * self.model.n", "return (4 if self.sensor else 2)",
      "plant_states without the factor n (wrong for n joints)", PF, JO),

    # -- controllers -------------------------------------------------------------------------------
    M("A1", AD, "rate = rate - self.sigma * (theta_hat - ca.DM(self.initial_state(model)[model.n:]))",
      "rate = rate - self.sigma * theta_hat",
      "the sigma-modification leaks towards 0 instead of towards theta_hat(0)", RO),
    M("A2", AD, "        if self.dead_zone:\n            err = ca.norm_2(K_i * integral(model, sig))\n"
      "            rate = rate * ca.fmin(ca.fmax(err / self.dead_zone - 1.0, 0.0), 1.0)\n"
      "        if self.sigma:\n"
      "            rate = rate - self.sigma * (theta_hat - ca.DM(self.initial_state(model)[model.n:]))\n",
      "        if self.sigma:\n"
      "            rate = rate - self.sigma * (theta_hat - ca.DM(self.initial_state(model)[model.n:]))\n"
      "        if self.dead_zone:\n            err = ca.norm_2(K_i * integral(model, sig))\n"
      "            rate = rate * ca.fmin(ca.fmax(err / self.dead_zone - 1.0, 0.0), 1.0)\n",
      "the dead zone switches the sigma leak off too", RO),
    M("A3", AD, "err / self.dead_zone - 1.0, 0.0), 1.0)", "err / self.dead_zone, 0.0), 1.0)",
      "dead zone off by one: the full update already at |K_i int F~| = D", RO),
    M("A4", AD, "ca.logic_and(theta_hat[i] >= hi[i], r > 0)", "ca.logic_and(theta_hat[i] >= hi[i], r < 0)",
      "projection at the upper bound stops the inward update instead of the outward one", RO),
    M("A5", AD, "ca.fmin(ca.fmax(theta[i], lo[i]), hi[i])", "ca.fmax(ca.fmin(theta[i], lo[i]), hi[i])",
      "the discrete step's clip with min and max swapped", RO, CS),
    M("A6", AD, "            x0[model.n:] = np.clip(x0[model.n:], lo, hi)\n", "",
      "a bounded estimate may start outside its bounds", RO),
    M("A7", AD, "return bool(self.sigma or self.dead_zone or self.bounds)", "return bool(self.sigma or self.dead_zone)",
      "projection alone does not turn the robust update on (continuous projection lost)", RO),
    M("A8", AD, "rate = ca.mtimes(ca.mtimes(ca.diag(gamma), Psi.T), z)",
      "rate = ca.mtimes(ca.mtimes(ca.diag(gamma), Phi.T), z)",
      "the update uses Phi instead of Psi = Phi/J", PM),
    M("A9", AD, "tau = ca.mtimes(Phi, theta_hat) + ca.mtimes(jacobian_transpose(model, sig), sig.F_d + K_i * z)",
      "tau = ca.mtimes(Phi, theta_hat) + ca.mtimes(jacobian_transpose(model, sig), sig.F_d - K_i * z)",
      "the adaptive law's integral term of the wrong sign", PM),
    M("A10", AD, "return 0.5 * ca.sum1(theta_err**2 / gamma) + 0.5 * ca.dot(z, z)",
      "return 0.5 * ca.sum1(theta_err**2 * gamma) + 0.5 * ca.dot(z, z)",
      "V weighs theta~ by Gamma instead of Gamma^-1", PM),
    M("A11", AD, "out[model.group(name)] = float(value)",
      "out.setdefault(model.group(name), float(value))",
      "the model's gains override the controller's instead of the reverse", ER, SC),
    M("A12", AD, "not lo < hi or", "lo > hi or",
      "an empty bound interval lo == hi accepted", RO),
    M("N1", NA, "        return 0.5 * ca.dot(z, z)", "        return ca.dot(z, z)",
      "the non-adaptive law's V = s's instead of s's/2", PM),
    M("N2", NA, "sig.F_d + K_i * z)", "sig.F_d + z)",
      "the non-adaptive law without its gain K_i", PM),
    M("P1", PIF, "return ca.mtimes(jacobian_transpose(model, sig), K_p * F_err + K_i * z), F_err",
      "return K_p * F_err + K_i * z, F_err",
      "the n-joint PI law without J^T (force error used as a joint torque)", PF, JO),
    M("P2", PIF, "return K_p * F_err + K_i * z, F_err", "return K_i * F_err + K_p * z, F_err",
      "PI gains K_p and K_i swapped", PM),
    M("B1", BA, "return [(\"the Jacobian J (Phi and Psi divide by it)\", J, ca.sqrt(J**2 + J_q**2))]",
      "return [(\"the Jacobian J (Phi and Psi divide by it)\", J, ca.fabs(J))]",
      "the Jacobian's singularity judged against |J| itself (ratio always 1)", ER),
    M("B2", SAF, "        return model.n\n", "        return 0\n",
      "a sampled law's held torque not counted before the law's states", SA, RO),

    # -- step.py, gains.py --------------------------------------------------------------------------
    M("G1", SIM, "return resolve_gains(model, controller, None, {\"params\": params or {}})[0]",
      "return resolve_gains(model, controller, None, {})[0]",
      "apfc codegen's default gains computed at the default parameters, not the --set ones", CORE_TEST, CS),
    M("G2", STP, "[tau, ctrl.advance(model, xc, xc_dot, h)]", "[tau, xc + h * xc_dot]",
      "the control step bypasses the law's discrete update (no clip of bounded estimates)", CORE_TEST, CS, RO),
    M("G3", STP, "p = ca.DM(model.params(params))", "p = ca.DM(model.params())",
      "the control step ignores the parameters it is given", CORE_TEST, CS),
    M("G4", GA, "rms_F = float(np.sqrt(np.mean(np.sum(rows(r.F_d) ** 2, axis=0))))",
      "rms_F = float(np.mean(np.sqrt(np.sum(rows(r.F_d) ** 2, axis=0))))",
      "the gain rule uses the mean |F_d| instead of its rms", CORE_TEST, ME, SC),
    M("G5", GA, "theta = np.max([np.abs(", "theta = np.min([np.abs(",
      "the gain rule takes the smallest |theta*| over the switch values", CORE_TEST, ME, SC),
    M("G6", GA, "T_A = 200.0  # s", "T_A = 100.0  # s",
      "the gain rule's time constant halved", CORE_TEST, SC, ME),
    M("G7", GA, "k = float(np.exp(np.mean(np.log(K_i))))", "k = float(np.mean(K_i))",
      "a diagonal K_i's arithmetic mean instead of its geometric mean", CORE_TEST, ME),
    M("G8", GA, "rms_psi = np.sqrt(np.mean(Psi**2, axis=1))", "rms_psi = np.mean(np.abs(Psi), axis=1)",
      "the gain rule uses the mean |Psi_i| instead of its rms", CORE_TEST, ME, SC),
    M("G9", GA, "Psi = np.sqrt(np.sum(Psi.reshape(m.n, n, -1) ** 2, axis=0)).T",
      "Psi = np.abs(Psi.reshape(m.n, n, -1)[0]).T",
      "an n-joint regressor column sized by its first component only, not its norm", CORE_TEST, ME),
    M("G10", STP, "missing = ctrl.missing_gains(model) if isinstance(ctrl, Adaptive) else []", "missing = []",
      "the control step of an adaptive law without every gain is built with gains missing", CORE_TEST, CS),

    # -- study/: plan, table, resume, signals --------------------------------------------------
    M("Y1", STA, "samples = int(samples) if rand else 1", "samples = int(samples)",
      "--samples on grid-only axes runs every point repeatedly", STY),
    M("Y2", STT, "if header != self.columns:", "if len(header) != len(self.columns):",
      "a table of another study with other axes (as many columns) is overwritten", STY),
    M("Y3", STN, "if row[\"status\"] == \"interrupted\" or caught.received():", "if caught.received():",
      "a run cut short by a signal is recorded as a row", STY),
    M("Y4", STT, "        os.fsync(self._fh.fileno())\n", "",
      "a row is not fsynced when appended (lost to a crash of the machine)", STY),
    M("Y5", STT, "if len(cells) == len(self.columns) and cells[-1] and cells[-1] not in self.rows:",
      "if cells and cells[-1] not in self.rows:",
      "a row cut off mid-write is kept on resume", STY),
    M("Y6", STA, "math.exp(rng.uniform(math.log(p1), math.log(p2)))", "rng.uniform(p1, p2)",
      "loguniform draws uniformly", STY),
    M("Y7", STR, "after = err[r.t >= contacts[0]]", "after = err[r.t > contacts[0]]",
      "max_F_err_after_contact leaves out the contact's own rows", STY),
    M("Y8", STR, "contacts = [e.t for e in r.events if e.kind == \"contact\"]", "contacts = [e.t for e in r.events]",
      "releases counted as contacts", STY),
    M("Y9", STN, "todo = [i for i, k in enumerate(study.keys) if k not in table.rows]",
      "todo = list(range(len(study.keys)))",
      "a resumed study runs again the runs its table holds", STY),
    M("Y10", STT, "        self._rewrite(order)\n", "        self._rewrite()\n",
      "the finished table in the order runs finished, not plan order", STY),
    M("Y11", STN, "caught.signum = signal.SIGTERM if \"SIGTERM\" in row[\"message\"] else signal.SIGINT",
      "caught.signum = signal.SIGINT",
      "a SIGTERM that cut a run short is reported as SIGINT (exit 130)", STY),
    M("Y12", STR, "RUN_KEYS = (\"duration\", \"q0\", \"qdot0\", \"set\")",
      "RUN_KEYS = (\"duration\", \"q0\", \"qdot0\", \"set\", \"F_d\")",
      "a cached Simulator reused across F_d values (F_d is built into it)", STY),
    M("Y13", STN, "same = all(float(row[name]) == value for name, value in planned[key].items())", "same = True",
      "a row whose axis cell contradicts its key is kept", STY),
    M("Y14", STR, "row[\"contacts\"] = _metrics(err.result)[\"contacts\"]  # made before it failed", "pass",
      "a failed run's row loses the contacts made before it failed", STY),
    M("Y15", STR, "doc[base_name][int(i) - 1] = v", "doc[base_name][0] = v",
      "a component axis sets the first component whatever its index", STY),
    M("Y16", STA, "rng = np.random.default_rng([int(seed), j])", "rng = np.random.default_rng(j)",
      "the draws ignore the seed", STY),

    # -- scenario.py: files, flags, run records ------------------------------------------------
    M("R20", SCN, "out.update(sensor_stiffness=sim.sensor.stiffness, sensor_damping=sim.sensor.damping)",
      "out.update(sensor_stiffness=sim.sensor.stiffness)",
      "a sensed run's record loses the sensor damping (re-runs undamped)", SC, SE),
    M("R21", SCN, "out.update(rate=ctrl.rate, noise_F=ctrl.noise_F, noise_q=ctrl.noise_q, seed=ctrl.seed)",
      "out.update(rate=ctrl.rate, noise_F=ctrl.noise_F, noise_q=ctrl.noise_q)",
      "a sampled run's record loses the noise seed", SC, SA),
    M("R22", "apfc/model.py", "if sha256 is not None and hashlib.sha256(raw).hexdigest() != sha256:", "if False:",
      "a record re-run on a changed model", SC, HO),
    M("R23", SCN, "doc[\"model\"] = str(path.parent / model)  # a path relative to the scenario file", "pass",
      "a relative model path in a scenario file read from the working folder", SC),
    M("R24", SCN, "            if key not in self.settings:\n                self.settings[key] = value",
      "            if True:\n                self.settings[key] = value",
      "the mechanism file's [start] overrides the flags", SC),
    M("R25", SCN, "merged = dict(self.settings.get(key, {}))", "merged = {}",
      "--set replaces the scenario file's [set] table instead of merging into it", SC),
    M("R26", SCN, "out[\"theta0\"] = dict(zip(model.theta_names, map(float, x0), strict=True))",
      "out[\"theta0\"] = dict.fromkeys(model.theta_names, 0.0)",
      "a run's record loses its initial estimates", SC),
    M("R27", SCN, "if key in self.settings and controller not in laws:", "if False:",
      "a setting of another law silently ignored", SC),
    M("R28", SCN, "if \"rate\" in self.settings and \"dt\" in self.settings and not self.record:",
      "if \"rate\" in self.settings and \"dt\" in self.settings:",
      "a sampled run's record refused on re-run (it holds dt and rate)", SC, SA),
    M("R29", SCN, "out[\"dt\"] = sim.dt  # a sampled law: the sample time", "pass",
      "a sampled run's record holds the default output interval, not its sample time", SC),

    # -- guards: expressions, output files ------------------------------------------------------
    M("X1", EXP, "            if node.keywords:\n                self.fail(node, f\"{name}(): keyword",
      "            if False:\n                self.fail(node, f\"{name}(): keyword",
      "a keyword argument in an F_d expression ignored (sin(t, y=1) is sin(t))", SC, HO),
    M("X2", EXP, "if not abs(v) <= MAX_NUMBER:", "if not abs(v) <= 1e300:",
      "the literal limit of F_d expressions not applied", SC, HO),
    M("X3", EXP, "if isinstance(b, float) and abs(b) > MAX_EXPONENT:", "if False:",
      "the exponent limit of F_d expressions not applied", SC, HO),
    M("X4", EXP, "            if len(node.args) != want:", "            if len(node.args) < want:",
      "extra arguments of a function in an F_d expression accepted", SC, HO),
    M("X5", EXP, "    if count > MAX_NODES:", "    if count > 100 * MAX_NODES:",
      "the node limit of F_d expressions not applied", SC, HO),
    M("X6", SEX, "            if node.keywords:\n", "            if False:\n",
      "a keyword argument in a mechanism-file expression ignored", MF, HO),
    M("X7", SEX, "if isinstance(node, ast.Compare) and top_compare:", "if isinstance(node, ast.Compare):",
      "a comparison used as a number in a mechanism-file expression (b*(x > 1))", MF, HO),
    M("X8", SEX, "if abs(v) > MAX_NUMBER:", "if abs(v) > 1e300:",
      "the literal limit of mechanism-file expressions not applied", MF, HO),
    M("X9", SEX, "    if depth > MAX_CALL_DEPTH:", "    if depth > 10 * MAX_CALL_DEPTH:",
      "the call-depth limit of mechanism-file expressions not applied", MF, HO),
    M("X10", FIL,
      "        with os.fdopen(fd, mode, **open_args) as fh:\n            yield fh\n        os.replace(tmp, path)",
      "        os.close(fd)\n        os.replace(tmp, path)\n"
      "        with open(path, mode, **open_args) as fh:\n            yield fh",
      "atomic() renames first and writes in place (a reader sees a partial file)", HO),
    M("X11", FIL, "        with contextlib.suppress(OSError):\n            os.unlink(tmp)\n", "",
      "a failed atomic write leaves its temporary file behind", HO),
    # -- the one door and what it owns (issue 32) ----------------------------------------------------
    M("D1", DOOR, "                if stops.pending() and code not in (130, 143):", "                if False:",
      "a signal the command swallowed (a fallback) reported as its success", FA),
    M("D2", DOOR, "                if stops.pending():  # a signal that landed inside CasADi or NumPy\n"
      "                    return out.interrupted(None)\n", "",
      "a signal CasADi turned into a SystemError reported as an internal error", FA),
    M("D3", DOOR, "        if stops.pending():\n            return len(text)\n", "",
      "lines written after a signal reach stderr beside the door's", FA),
    M("D4", DOOR, "        warnings.showwarning = self._warning", "        pass",
      "warnings printed as Python prints them (file, line, source)", FA),
    M("D5", ST, "        self.reason = pending()  # a command a signal already cut short starts no run",
      "        self.reason = None", "a run starts after a signal its command received", FA),
    M("D6", ST, "    if _recording[0] and not _received:", "    if not _received:",
      "signals recorded outside a command (an old Ctrl-C stops the next run in a notebook)", FA),
    M("D7", SIM, "        limit = self.max_seconds if self.max_seconds is not None else budget.default()",
      "        limit = self.max_seconds", "a run with no budget of its own ignores its command's", FA),
    M("D8", STE, "            if stops.pending():  # a signal the set-up received: no run starts after it\n"
      "                return\n", "", "a 1-worker study runs its rows after a signal its set-up swallowed", FA),
    M("D9", CHK, "        if op in _SWITCH and (args[:1] == [True] if op == ca.OP_IF_ELSE_ZERO else depends):",
      "        if False:", "a torque switching on F passes (the plant solved with one branch's torque)", R4),
    M("D10", CHK, "(args[:1] == [True] if op == ca.OP_IF_ELSE_ZERO else depends)", "depends",
      "an if_else switched on a state but with branches in F refused", R4),
    M("D11", CHK,
      "        except (Exception, SystemExit) as err:  # noqa: BLE001 - the law's own failure, in one line\n"
      "            raise LawError(f\"{label}: its {method}", "        except Exception as err:  # noqa: BLE001\n"
      "            raise LawError(f\"{label}: its {method}", "a law's method calling sys.exit ends apfc", FA),
    M("D12", CHK, "        if values.shape not in ((size,), (size, 1)):", "        if False:",
      "an initial state of the wrong size reaches numpy ('could not broadcast')", R4),
    M("D13", BA, "    if foreign:\n        raise ValueError(", "    if False:\n        raise ValueError(",
      "a law's expression of a free symbol reaches CasADi", R4),
    M("D14", FIL, "                if _alive(int(head)):\n                    continue\n", "                pass\n",
      "the next run removes a live process's temporary file or build folder", R4),
    M("D15", FIL, "    reap(path.parent, f\".{path.name}.\", \".tmp\")\n", "",
      "a killed run's hidden temporary file is never removed", R4),
    M("D16", SCN, "        if not (math.isfinite(duration) and duration > 0):",
      "        if not math.isfinite(duration):", "a negative duration runs a study's rows, each failed", R4),
    # -- derive/urdf.py, derive/urdf_chain.py, apfc/rigid_body.py: a robot from its URDF -----------------
    M("U1", URD, 'T[:3, :3] = rpy(*_numbers(o, "rpy", 3, who, (0.0, 0.0, 0.0)))',
      'T[:3, :3] = rpy(*_numbers(o, "rpy", 3, who, (0.0, 0.0, 0.0))[::-1])',
      "an origin's roll and yaw swapped (URDF's fixed-axis order lost)", UPIN),
    M("U2", URD, "return Inertial(mass, T[:3, 3].copy(), mm(R, inertia, R.T))",
      "return Inertial(mass, T[:3, 3].copy(), inertia)", "an <inertial> origin's rotation not applied", UPIN),
    M("U3", UCH, "            fold(folder, robot.joints[name].child, mm(T, moved))", "            pass",
      "a rigidly attached side branch (a camera, locked fingers) left out of its body", UPIN, URT),
    M("U4", UCH, "    return None if source is None else mimic[1] * source + mimic[2]", "    return None",
      "a mimic joint not locked with the joint it mimics", UPIN, URT),
    M("U5", RBD, "            dv = dv + (ca.cross(w, sv) + ca.cross(v, sw)) * qdot[i]",
      "            dv = dv + ca.cross(w, sv) * qdot[i]", "the RNEA's velocity-product acceleration half lost", UPIN),
    M("U7", NA, "        if w is not None:  # a known robot's dynamics (a URDF's), fed forward\n",
      "        if False:\n", "the non-adaptive law without a known robot's gravity and Coriolis torque", UROB),
    M("U8", AD, "        if w is not None:  # a known robot's dynamics (a URDF's), fed forward\n",
      "        if False:\n", "the adaptive law without a known robot's gravity and Coriolis torque", UROB),
    M("U9", RBD, "    Jdot = ca.reshape(ca.mtimes(ca.jacobian(ca.vec(J), q), qdot), J.size1(), J.size2())",
      "    Jdot = ca.reshape(ca.mtimes(ca.jacobian(ca.vec(J.T), q), qdot), J.size1(), J.size2())",
      "a URDF robot's J' transposed (the passive mechanism's J' q' wrong)", UROB),
    M("U10", RCG, '    A = ("A", "ca.solve(J.T, H).T")', '    A = ("A", "ca.solve(J, H)")',
      "a URDF module's H J^-1 written J^-1 H (the regressor no longer rebuilds (3.7))", UR5T),
    M("U11", GA, "rms_F / th if th * ps < UNEXCITED * rms_F else ps", "ps",
      "the gain rule's floor removed (a group the nominal run never excites gets an unbounded gain)", UR5T),
    # -- apfc/identify.py: theta* from a log ----------------------------------------------------------
    M("I1", IDF, "    rhs = st - ca.mtimes(ca.reshape(J, n, n).T, sF)", "    rhs = st",
      "identification without J^T F (tau taken for Phi theta)", IDT),
    M("I2", IDF, "    sigma2 = float(resid @ resid) / max(As.shape[0] - rank, 1)", "    sigma2 = float(resid @ resid)",
      "the residual's sum of squares taken for its variance (standard errors too large)", IDT),
    M("I3", IDF, "        if m.theta_switched[j] and unknown_sw:", "        if False:",
      "a switched group fitted as one number across contact and release", IDT),
    M("I4", IDF, "    theta[list(unknown)] = stderr[list(unknown)] = np.nan  # an unidentified entry is no number",
      "    pass", "an entry the log cannot identify returned as a number", IDT),
    M("I5", LOGS, "        own[key] = [prefix] if key", "        own[key] = own[key] if key",
      "a column map ignored", IDCT),
    M("I6", LOGS, "        keep &= ~((t > t[i] - seconds) & (t < t[i + 1] + seconds))",
      "        pass", "the guard band dropping nothing", IDCT),
    M("I7", "apfc/cli/options.py", "                out.update(theta0_from(item[1:], model))", "                pass",
      "--theta0 @FILE read and ignored", IDCT),
    M("I8", IDF, "        out[np.abs(guard) <= 1e-9 * np.abs(guard).max(axis=0)] = np.nan", "        pass",
      "a run's rows on a guard taken in the guard's round-off mode", IDCT),
    M("I9", LOGS, "    return sosfiltfilt(sos, signal, axis=0)", "    return signal", "--filter-hz filtering nothing",
      IDCT),
    M("I10", IDF, "    blind = [int(k) for k in np.flatnonzero(np.linalg.norm(null, axis=0) > ESTIMABLE)]",
      "    blind = [int(k) for k in np.flatnonzero(np.linalg.norm(null, axis=0) > 0.1)]",
      "an entry an unseen direction moves a little given the minimum-norm solution's number", IDT),
    M("I11", IDF, "                if np.linalg.norm(column) <= ROUND_OFF * whole:", "                if False:",
      "a mode's round-off column (a row at its event) identified", IDT),
    # -- apfc/study/identified.py: a study's identification ------------------------------------------
    M("SI1", "apfc/study/identified.py", "    p = model.params(params)", "    p = model.params(None)",
      "a study's identification scored against the model's default theta*, not its run's", SIT),
    M("SI2", "apfc/study/runs.py", 'if k != "identify"}, sort_keys=True)', 'if k not in ("identify", "set")}, '
      "sort_keys=True)", "a run's log reused for a run of other parameters", SIT),
    M("SI3", "apfc/study/identified.py", 'default_rng(int(settings["seed"]))', "default_rng(0)",
      "the identify.seed axis not reaching the noise", SIT),
    M("SI4", "apfc/study/identified.py", "<= 1.96 * se", "<= 1.0 * se",
      "a 68 % interval counted as the 95 % one", SIT),
    M("SI5", "apfc/study/identified.py", "dtype=float)[:, :len(model.switches)]", "dtype=float)",
      "a saturated run's tau_max switches taken as contact modes", SIT),
    M("SI6", "apfc/study/runner.py", '        if base.get("sensor_stiffness") is not None:', "        if False:",
      "a compliant sensor's run identified as a rigid one's", SIT),
    M("SI7", "apfc/study/identified.py", "    if key not in DEFAULTS:\n", "    if False:\n",
      "an Axis of a misspelt identify key run and ignored", SIT),
    M("SI8", "apfc/study/identified.py", "if errs and not noiseless else", "if errs else",
      "a coverage written for a log without noise", SIT),
    M("SI9", "apfc/study/runner.py", 'identified.COLUMNS if "identify" in self.base', "identified.COLUMNS if True",
      "the identification's columns in every study's table", SIT),
    # -- apfc/robot_unknown.py: a URDF robot's own parameters as unknowns ----------------------------
    M("RU1", RUK, "    Y_H = regressor(bodies, gravity=(0.0, 0.0, 0.0))", "    Y_H = regressor(bodies)",
      "gravity in the inertia's regressor Y_H (counted twice with Y_CG's)", RUT),
    M("RU2", RUK, "*[theta_env[j] * ca.DM(self.pi) for j in", "*[theta_env[0] * ca.DM(self.pi) for j in",
      "every product entry paired with the first environment group's value", RUT),
    M("RU3", RUK, "    if residual > CHECK * size:", "    if False:",
      "a reduction used without its check on fresh states", RUT),
    M("RU4", "derive/robotfile.py", '    if robot_parameters == "unknown" and r.doc.get("gamma"):', "    if False:",
      "an unknown robot's [gamma] checked against the environment's groups", RUT),
    M("RU5", "apfc/model.py", "list(robot.symbols if robot else ())", "[]",
      "another spelling of an unknown robot's entry an expression error", RUT),
    M("RB1", "apfc/base_params.py", "(xx, xy, yy, xz, yz, zz) = pi[", "(xx, xy, xz, yy, yz, zz) = pi[",
      "the regressor's inertia columns in URDF's order, not Pinocchio's (xx xy yy xz yz zz)",
      "tests/test_robots_pinocchio.py"),
    M("U6", URD, "    parser.StartDoctypeDeclHandler = refuse(\"a DOCTYPE declaration\")\n", "",
      "a DOCTYPE let through to the parser (a billion laughs expands)", URT),
]


# -- the machinery -----------------------------------------------------------------------------

def fail(message: str) -> None:
    print(f"mutate.py: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def validate(mutants) -> None:
    """Every snippet occurs exactly once and its replacement changes the file; ids are
    unique; every named test file exists."""
    seen = set()
    for m in mutants:
        if m.id in seen:
            fail(f"mutant {m.id}: duplicate id")
        seen.add(m.id)
        path = ROOT / m.file
        if not path.is_file():
            fail(f"mutant {m.id}: no file {m.file}")
        text = path.read_text()
        count = text.count(m.old)
        if count != 1:
            fail(f"mutant {m.id}: its snippet occurs {count} times in {m.file} (must be exactly once): {m.old[:60]!r}")
        mutated = text.replace(m.old, m.new)
        if mutated == text:
            fail(f"mutant {m.id}: its replacement leaves {m.file} unchanged")
        if m.file.endswith(".py"):
            try:
                compile(mutated, m.file, "exec")
            except SyntaxError as err:
                fail(f"mutant {m.id}: the mutated {m.file} does not compile: {err.msg} (line {err.lineno})")
        for t in m.tests:
            if not (ROOT / t).is_file():
                fail(f"mutant {m.id}: no test file {t}")


def area_of(m: Mutant) -> str:
    return "core" if m.file.startswith(CORE_FILES) else "around"


def tests_of(m: Mutant) -> list[str]:
    """The mutant's test files; for a core mutant tests/test_core.py first when it exists
    (it is quick and pinned to the core's behaviours: a mutant it kills stops there, with -x)."""
    out = [t for t in m.tests if t != CORE_TEST]
    core = area_of(m) == "core" or CORE_TEST in m.tests
    return [CORE_TEST] + out if core and (ROOT / CORE_TEST).is_file() else out


def repo_files() -> list[str]:
    """Tracked files (as in the work tree) and untracked, not ignored, files under tests/."""
    def ls(*args):
        res = subprocess.run(["git", "ls-files", "-z", *args], cwd=ROOT, capture_output=True, text=True, check=False)
        if res.returncode != 0:
            fail(f"git ls-files failed in {ROOT}: {res.stderr.strip()}")
        return [p for p in res.stdout.split("\0") if p]

    files = ls() + ls("--others", "--exclude-standard", "--", "tests")
    return sorted({f for f in files if (ROOT / f).is_file()})


def make_copy(dest: Path, files) -> None:
    for f in files:
        target = dest / f
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, target)


def env_for(copy: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(copy)
    env["PYTHONDONTWRITEBYTECODE"] = "1"  # a mutated file of the original's size and mtime must not meet a stale .pyc
    env.setdefault("MPLBACKEND", "Agg")
    return env


def check_shadowing(copy: Path) -> None:
    code = "import apfc, derive, generated; print(apfc.__file__); print(derive.__file__); print(generated.__file__)"
    res = subprocess.run([sys.executable, "-c", code], cwd=copy, env=env_for(copy), capture_output=True, text=True,
                         check=False)
    paths = res.stdout.split()
    if (res.returncode != 0 or len(paths) != 3
            or not all(Path(p).resolve().is_relative_to(copy.resolve()) for p in paths)):
        fail(f"the scratch copy does not shadow the installed packages: in {copy}, import apfc, derive, generated "
             f"gave {paths or res.stderr.strip()[-200:]} (PYTHONPATH={copy}); the mutants would not be tested")


_running: set = set()  # process groups of pytest runs under way
_lock = threading.Lock()


def run_pytest(copy: Path, tests, timeout: float):
    """(exit code or 'timeout', seconds, output) of pytest on ``tests`` in ``copy``."""
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *XDIST_OFF, *tests]
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=copy, env=env_for(copy), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    with _lock:
        _running.add(proc.pid)
    try:
        out, _ = proc.communicate(timeout=timeout)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        _kill(proc.pid)
        out, _ = proc.communicate()
        code = "timeout"
    finally:
        with _lock:
            _running.discard(proc.pid)
    return code, time.perf_counter() - start, out or ""


def _kill(pgid: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pgid, signal.SIGKILL)  # pytest and the processes its tests started


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def first_failure(output: str) -> str:
    """The first failing test of a pytest output, else the line that says what happened."""
    for line in output.splitlines():
        if line.startswith(("FAILED ", "ERROR ")):
            return line.split(" - ")[0].split(" ", 1)[1]
    lines = [s.strip() for s in output.strip().splitlines() if s.strip()]
    for line in reversed(lines):
        if line.startswith(("!!!", "E ", "KeyboardInterrupt", "Interrupted", "Fatal", "Traceback")) or "Error" in line:
            return line[:160]
    return lines[-1][:160] if lines else "no output"


@dataclass
class Outcome:
    mutant: Mutant
    status: str        # killed, survived, timeout, error
    seconds: float
    detail: str        # the first failing test, or what went wrong


def run_mutant(m: Mutant, copies: queue.Queue, timeout: float) -> Outcome:
    copy = copies.get()
    path = copy / m.file
    original = path.read_text()
    try:
        if original.count(m.old) != 1:
            return Outcome(m, "error", 0.0, f"the copy's {m.file} does not hold the snippet once")
        path.write_text(original.replace(m.old, m.new))
        code, seconds, out = run_pytest(copy, tests_of(m), timeout)
    finally:
        path.write_text(original)
        copies.put(copy)
    if code == "timeout":
        return Outcome(m, "timeout", seconds, f"over {timeout:g} s")
    if code == 0:
        return Outcome(m, "survived", seconds, "")
    if code in (4, 5):
        return Outcome(m, "error", seconds, f"pytest exit {code} (usage error / no tests collected): "
                                            f"{first_failure(out)}")
    detail = first_failure(out)
    return Outcome(m, "killed", seconds, detail if code == 1 else f"pytest exit {code}: {detail}")


def baseline(copies: list[Path], tests: list[str], timeout: float) -> float:
    """Run the selected test files on the unmutated copies (split among them); abort if any fail."""
    start = time.perf_counter()
    durations = {t: (ROOT / t).stat().st_size for t in tests}  # a stand-in for cost
    shares = [[] for _ in copies]
    for t in sorted(tests, key=durations.get, reverse=True):
        min(shares, key=lambda s: sum(durations[x] for x in s)).append(t)
    with concurrent.futures.ThreadPoolExecutor(len(copies)) as pool:
        futures = [pool.submit(run_pytest, c, s, max(timeout, 1800.0))
                   for c, s in zip(copies, shares, strict=True) if s]
        for f in futures:
            code, _, out = f.result()
            if code != 0:
                tail = "\n".join(out.strip().splitlines()[-15:])
                fail(f"the suite fails without mutants: pytest exit {code}\n{tail}")
    return time.perf_counter() - start


def write_report(path: Path, outcomes, summary: str, total: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".csv":
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["id", "file", "status", "seconds", "description", "detail", "tests"])
            for o in outcomes:
                w.writerow([o.mutant.id, o.mutant.file, o.status, f"{o.seconds:.1f}", o.mutant.description, o.detail,
                            " ".join(tests_of(o.mutant))])
        return
    lines = ["# Mutation check", "", f"{summary}; total wall time {total / 60:.1f} min.", "",
             "| id | file | result | s | bug | first failing test / note |", "| --- | --- | --- | ---: | --- | --- |"]
    for o in outcomes:
        cell = lambda s: s.replace("|", "\\|")  # noqa: E731
        lines.append(f"| {o.mutant.id} | {o.mutant.file} | {o.status} | {o.seconds:.0f} | {cell(o.mutant.description)} "
                     f"| {cell(o.detail)} |")
    survivors = [o for o in outcomes if o.status == "survived"]
    if survivors:
        lines += ["", "## Survivors", ""] + [f"- {o.mutant.id} ({o.mutant.file}): {o.mutant.description}; tests run: "
                                             f"{', '.join(tests_of(o.mutant))}" for o in survivors]
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Plant hand-written bugs in apfc's core, one at a time, and run the "
                                             "tests that should catch each.")
    ap.add_argument("--list", action="store_true", help="print the mutants and exit")
    ap.add_argument("--only", metavar="ID[,ID...]", help="run these mutants only")
    ap.add_argument("--area", choices=AREAS, help="run the mutants of one area only (default: both)")
    ap.add_argument("--jobs", type=int, default=1, metavar="N", help="mutants run in parallel (default 1)")
    ap.add_argument("--timeout", type=float, default=600.0, metavar="S", help="seconds per mutant (default 600)")
    ap.add_argument("--report", metavar="FILE", help="write a table (.csv: CSV, else markdown)")
    ap.add_argument("--keep", action="store_true", help="keep the scratch copies (their paths are printed)")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        fail("--jobs must be >= 1")
    if not args.timeout > 0:
        fail("--timeout must be positive")

    validate(MUTANTS)
    selected = [m for m in MUTANTS if args.area in (None, area_of(m))]
    if args.only:
        ids = [i.strip() for i in args.only.split(",") if i.strip()]
        known = {m.id: m for m in MUTANTS}
        unknown = [i for i in ids if i not in known]
        if unknown:
            fail(f"--only: unknown mutant(s) {', '.join(unknown)}")
        selected = [known[i] for i in ids if args.area in (None, area_of(known[i]))]
        if not selected:
            fail(f"--only: none of {', '.join(ids)} is in the area {args.area}")
    if args.list:
        for m in selected:
            print(f"{m.id:<5} {area_of(m):<6} {m.file:<30} {m.description}\n      tests: {' '.join(tests_of(m))}")
        print(f"{len(selected)} mutants")
        return 0

    signal.signal(signal.SIGTERM, _interrupt)  # a SIGTERM, like Ctrl-C, ends the pytest runs under way too
    start = time.perf_counter()
    files = repo_files()
    scratch = Path(tempfile.mkdtemp(prefix="apfc-mutate-"))
    copies = [scratch / f"copy{i}" for i in range(min(args.jobs, len(selected)))]
    try:
        for c in copies:
            make_copy(c, files)
            check_shadowing(c)
        tests = sorted({t for m in selected for t in tests_of(m)})
        print(f"{len(selected)} mutants, {len(files)} files copied to {scratch}; baseline: {' '.join(tests)}",
              flush=True)
        seconds = baseline(copies, tests, args.timeout)
        print(f"baseline passed in {seconds:.0f} s", flush=True)

        pool_copies: queue.Queue = queue.Queue()
        for c in copies:
            pool_copies.put(c)
        outcomes = {}
        pool = concurrent.futures.ThreadPoolExecutor(len(copies))
        try:
            futures = {pool.submit(run_mutant, m, pool_copies, args.timeout): m for m in selected}
            for f in concurrent.futures.as_completed(futures):
                o = f.result()
                outcomes[o.mutant.id] = o
                note = f"  [{o.detail}]" if o.status in ("killed", "error") and o.detail else ""
                print(f"{o.mutant.id:<5} {o.status:<8} {o.seconds:6.1f} s  {o.mutant.description}{note}", flush=True)
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
    except KeyboardInterrupt:
        with _lock:
            for pgid in list(_running):
                _kill(pgid)
        print("mutate.py: interrupted", file=sys.stderr)
        return 130
    finally:
        if args.keep:
            print(f"scratch copies kept in {scratch}")
        else:
            shutil.rmtree(scratch, ignore_errors=True)

    ordered = [outcomes[m.id] for m in selected]
    errors = [o for o in ordered if o.status == "error"]
    total = time.perf_counter() - start
    rates, parts = {}, []
    for area in AREAS:
        mine = [o for o in ordered if area_of(o.mutant) == area]
        if mine:
            killed = sum(o.status in ("killed", "timeout") for o in mine)
            rates[area] = killed / len(mine)
            parts.append(f"{area}: killed {killed} of {len(mine)} ({100 * rates[area]:.1f} %)")
    summary = "; ".join(parts)
    print(summary + f" in {total / 60:.1f} min" + (f"; {len(errors)} errors" if errors else ""))
    survivors = [o for o in ordered if o.status == "survived"]
    if survivors:
        print("survivors: " + ", ".join(f"{o.mutant.id} ({o.mutant.description})" for o in survivors))
    for o in errors:
        print(f"error: {o.mutant.id}: {o.detail}", file=sys.stderr)
    if args.report:
        write_report(Path(args.report), ordered, summary, total)
        print(f"wrote {args.report}")
    if errors:
        return 2
    return 0 if all(r >= KILL_RATE for r in rates.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
