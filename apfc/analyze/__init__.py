"""Stability before simulation: the closed loop linearised at the steady contact it would settle at.

``analyze(...)`` builds the closed loop as ``apfc simulate`` would (a ``Simulator``, whose
law, default gains, F_d and sensor it shares) and

1. **finds the operating point**: the robot and the mass at rest (q' = 0, the sensed
   mass's x_m' = 0) with the force at F_d, in a contact mode whose guards agree with it.
   The unknowns are the positions (q, and x_m with a sensor) and int F~; the equations
   are q'' = 0, x_m'' = 0 and F = F_d (int F~' = 0): Newton's method on CasADi's exact
   Jacobian from starts spread over the joint range, in every contact mode, the
   solution nearest the run's start q0 kept. The adaptive law's estimates are not
   unknowns: they stop wherever the torque is right, which depends on the way there, so
   they are held where the continuous run of the scenario ends (its duration from q0,
   as ``apfc simulate`` runs it: ``apfc.analyze.held``; a run that does not reach
   its end is said, not analysed) and come out as marginal directions; with ``theta0``
   they are frozen at that estimate instead (the loop of the other states at a point the
   adaptation passes through; the estimates are then constants of the linear model).
2. **linearises** the continuous closed loop there (CasADi's exact Jacobian of the
   right-hand side in that mode) and reports the eigenvalues, the slowest and the least
   damped mode and a verdict: stable (every real part below -tol), unstable (one above
   tol) or marginal (eigenvalues on the imaginary axis, tol = 1e-10 of the largest
   |eigenvalue|; their directions are named: the adaptive law's parameter directions).
   A sampled law: the one-sample map exactly as ``apfc simulate --rate`` runs it (the
   control step at the sample, then the plant over h with the torque held: the flow's
   sensitivity from CVODES), its eigenvalues, spectral radius and verdict against the
   unit circle; its noise is left out.
3. **margins** by bisection on the linear model: the largest K_i (the operating point
   found again at each K_i; sampled: the control step with its gains as inputs) and,
   sampled, the longest sample period h that keeps it stable, the others held.

With a sensor, also the smallest sensor damping b_s_min (the stiffness, law and an
adaptive law's held estimates held). ``Analysis.statespace()``: the linear model for
python-control (a sampled law's: the one-sample map's, discrete); an estimate frozen
outside the law's bounds is projected onto them. ``apfc.analyze.figure.analysis_figure``:
the eigenvalues and the margin's sweep (``sweep=True``).

One step a module: ``held`` (the held run), ``point`` (the operating point, with
``newton``), ``linear`` (the continuous linearisation), ``sampled`` (the one-sample map),
``margins`` (by bisection, and the margin's sweep), ``export`` (the linear model's inputs
and outputs, python-control), ``report`` (``Analysis``: its table and JSON) and
``figure``; ``steps`` runs them in order, ``errors`` holds the one-line refusals.
"""

from apfc.analyze.errors import AnalysisError
from apfc.analyze.report import Analysis
from apfc.analyze.steps import analyze, analyze_simulator

__all__ = ["Analysis", "AnalysisError", "analyze", "analyze_simulator"]
