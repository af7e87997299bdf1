"""The held run: where an adaptive law's estimates are held for the analysis.

An adaptive law's estimates stop wherever the torque is right, which depends on the way
there, so they are held where the scenario's continuous run ends: that run is the
scenario as ``apfc simulate`` runs it (its tolerances, torque bound, range stop, sensor
and F_d; a sampled law's scenario less its sampling, the torque bound then the continuous
run's switches), with a wall-time budget. A held run that diverges, fails or is stopped
is one line (``HeldRunError``), not an analysis of a point the run never reaches.
"""

from __future__ import annotations

import numpy as np

from apfc.analyze.errors import AnalysisError, HeldRunError

__all__ = ["HELD_SECONDS", "SAMPLING_KEYS", "continuous_simulator", "held_run", "scenario_F_d", "scenario_held"]

HELD_SECONDS = 600.0  # wall-time budget of the held run where its Simulator has none (apfc analyze's default)
SAMPLING_KEYS = ("rate", "noise_F", "noise_q", "seed", "batches", "record_every", "dt")  # a sampled scenario's own


def scenario_F_d(sim):
    """``sim``'s F_d as another Simulator of the same scenario is given it."""
    return list(sim.F_d) if isinstance(sim.F_d, tuple) else sim.F_d


def continuous_simulator(sim):
    """The Simulator of ``sim``'s held run: ``sim`` itself for a continuous law; for a
    sampled one the same scenario run continuously (the inner law, the sampled law's
    torque bound as the continuous run's switches, the same tolerances, F_d, sensor,
    range stop and budgets). ``scenario_held`` builds it from a Scenario instead."""
    from apfc.controllers import Sampled
    from apfc.simulate import Simulator

    law = sim.controller
    if not isinstance(law, Sampled):
        return sim
    return Simulator(sim.model, law.inner, rtol=sim.rtol, atol=sim.atol, F_d=scenario_F_d(sim), sensor=sim.sensor,
                     stop_outside_range=sim.stop_outside_range, tau_max=law.tau_max, max_seconds=sim.max_seconds,
                     max_events=sim.max_events, jit=sim.jit)


def scenario_held(sc, sim):
    """The held run's Simulator as the scenario ``sc`` gives it (``sim`` is the one
    ``sc.simulator`` built): ``sim`` for a continuous law, else the scenario less its
    sampling settings (``SAMPLING_KEYS``), its torque bound then the continuous run's,
    with the default gains the sampled law was given (no second nominal run)."""
    from apfc.controllers import Sampled
    from apfc.scenario import Scenario

    if not isinstance(sim.controller, Sampled):
        return sim
    cont = Scenario({k: v for k, v in sc.settings.items() if k not in SAMPLING_KEYS}, dict(sc.origin), dict(sc.record),
                    set(sc.from_files) - set(SAMPLING_KEYS))
    if sim.default_gains:
        cont.update({"gamma": dict(sim.default_gains)}, lambda key: "the default gains")
    held, _ = cont.simulator()
    held.max_seconds, held.max_events = sim.max_seconds, sim.max_events
    return held


def held_run(held, inner, params, theta0, start, duration, qdot0=None, budget: float | None = HELD_SECONDS):
    """(estimates, how found, q at the end) of the adaptive law ``inner``'s held run: the
    continuous run ``held`` of ``duration`` from (``start``, ``qdot0``), with its
    Simulator's wall-time budget or else ``budget`` (None: none); None where the law has
    no estimates or ``theta0`` freezes them. Raises ``HeldRunError`` where the run does
    not reach its end, ``AnalysisError`` where it cannot start."""
    from apfc.controllers import Adaptive
    from apfc.simulate import SimulationError, SimulationStopped

    if not isinstance(inner, Adaptive) or theta0:
        return None
    what = (f"the held run (the scenario's continuous run of {duration:g} s, whose end gives the adaptive law's "
            "estimates)")
    own = held.max_seconds
    held.max_seconds = own or budget
    try:
        r = held.run(duration, q0=start, qdot0=qdot0, params=params, progress=False)
    except SimulationStopped as err:
        if err.reason in ("SIGINT", "SIGTERM"):  # the command's end, never a refusal of the analysis
            from apfc.stops import Interrupted

            raise Interrupted(err.reason, f"{err} (the held run; nothing analysed)") from None
        raise HeldRunError(f"{what} {err}; nothing analysed", err.exit_code, True) from None
    except SimulationError as err:
        raise HeldRunError(f"{what} failed: {err}; its end, which the analysis linearises at, is never reached "
                           "(--theta0 freezes the estimates to analyse the loop at a point of your choice)", 1,
                           False) from None
    except ValueError as err:
        raise AnalysisError(f"{what}: {err}") from None
    finally:
        held.max_seconds = own
    F_err = float(np.max(np.abs(r.F_err[-1])))
    settled = r.summary()["settling_time"] is not None
    how = (f"held where the continuous run of the scenario ({duration:g} s from q0) ends "
           f"(|F - F_d| = {F_err:.3g} N there" + ("" if settled else "; not settled: its estimates still move, a "
                                                   "longer --duration may end elsewhere") + ")")
    return r.theta_hat[-1].copy(), how, np.atleast_1d(r.q[-1]).astype(float)  # its end: a first start too
