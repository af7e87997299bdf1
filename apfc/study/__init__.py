"""Studies: one base scenario, axes over its settings, many runs, one table.

An axis is a setting and its values: ``--grid NAME=V1,V2,...`` (or ``A:B:N``, N values
linearly spaced, ``log:A:B:N`` logarithmically) or ``--random NAME=uniform(A,B)``
(``normal(MU,SIGMA)``, ``loguniform(A,B)``) drawn ``samples`` times from ``seed``. The runs
are every combination of the grid values, times ``samples`` draws of the random axes (the
same draws at every grid point). NAME is ``set.PARAM`` (a model parameter), ``gamma.GROUP``
(an adaptation gain), ``K_i``, ``K_p``, ``F_d``, ``q0``, ``qdot0`` (for n joints: every
component alike), ``duration``, ``rtol`` or ``atol``.

The base scenario is resolved once, before any run: its parameters, its adaptation gains
(those it leaves to ``apfc.gains`` are computed at the base scenario and then held, so
that a study of the plant never retunes the law) and every other setting in effect.
A run is that scenario with its axis values: the row of a run is what ``apfc simulate``
gives for the same settings. Each run is keyed by the SHA-256 of its full settings and of
the model file (the table's ``settings_digest``: its first 20 hex digits); a table that
already holds a run's digest does not run it again (resume).

Runs go to local processes (``workers``; each keeps its Simulators and reuses them for
runs that differ only in what a run takes: duration, initial state, parameters) or to a
dask.distributed scheduler, through the same function, ``run_one``. A failed run is a
row (status ``failed``, its message), never the end of the study.
"""

from apfc.study.axes import Axis, SweepError, parse_grid, parse_random, plan
from apfc.study.runner import StudyFailed, StudyInterrupted, prepare, run, sweep
from apfc.study.runs import COLUMNS, run_one
from apfc.study.table import typed

__all__ = ["Axis", "COLUMNS", "StudyInterrupted", "StudyFailed", "SweepError", "parse_grid", "parse_random", "plan",
           "prepare", "run", "run_one", "sweep", "typed"]
