"""Default gains are resolved where the scenario is, before its Simulator is built.

An adaptive law that lacks gains gets them from ``apfc.gains``' rule over a nominal
(non-adaptive) run of the scenario (``apfc.simulate.resolve_gains``). The places that
build a Simulator from user input (``Scenario.simulator``, behind the commands, studies
and analyze's held run; ``simulate()``) run that nominal run first and then build the
Simulator with every gain given: no Simulator is under construction while the nominal
one is built. ``Simulator(model, law)`` of the Python API resolves through the same
function, to the same gains.
"""

import numpy as np
import pytest

from apfc.controllers import Adaptive, NonAdaptive, Sampled
from apfc.scenario import Scenario, ScenarioError
from apfc.simulate import Simulator, resolve_gains, simulate


@pytest.fixture
def built(monkeypatch):
    """Every Simulator construction as (its law's name, how many Simulator constructors
    were under way when it began), in the order they began."""
    real, depth, seen = Simulator.__init__, [0], []

    def spy(self, model="single_link", controller="adaptive", **options):
        seen.append((getattr(controller, "name", controller), depth[0]))
        depth[0] += 1
        try:
            real(self, model, controller, **options)
        finally:
            depth[0] -= 1

    monkeypatch.setattr(Simulator, "__init__", spy)
    return seen


def _scenario(**settings):
    sc = Scenario()
    sc.update({"model": "planar_two_link", "controller": "adaptive", "duration": 3.0, **settings}, lambda k: f"--{k}")
    return sc


def test_a_scenario_runs_its_nominal_run_before_it_builds_its_simulator(built):
    """planar_two_link has no [gamma] table: the scenario's nominal run is a Simulator of
    its own, built and run before the scenario's Simulator, which gets every gain and
    records which the rule gave. Catches the nominal Simulator built inside the
    scenario's Simulator's constructor (as it was: [("adaptive", 0), ("nonadaptive", 1)])."""
    sim, _ = _scenario().simulator()
    assert built == [("nonadaptive", 0), ("adaptive", 0)], built
    assert sorted(sim.default_gains) == sorted(sim.model.theta_names)
    assert sim.controller.gains(sim.model) == sim.default_gains


def test_simulate_resolves_the_gains_before_its_simulator(built):
    """``simulate()`` likewise: the nominal run first, then the Simulator of the run.
    Catches simulate() leaving the nominal run to the Simulator's constructor."""
    r = simulate("adaptive", 0.05, model="planar_two_link")
    assert built == [("nonadaptive", 0), ("adaptive", 0)], built
    assert r.status == "ok"


def test_the_python_api_resolves_through_the_same_function_to_the_same_gains():
    """``Simulator(model, Adaptive(...))`` with gains missing fills them as
    ``resolve_gains`` does (the groups given kept, the rest the rule's, for the law's
    K_i), a sampled law keeps its sampling, and a law with every gain or no adaptation
    runs no nominal run. Catches the two entries drifting apart (another nominal
    scenario, another K_i, the sampled law's settings lost)."""
    law = Adaptive(K_i=400.0, gamma={"m2": 3.0})
    ctrl, filled = resolve_gains("planar_two_link", law)
    sim = Simulator("planar_two_link", law)
    assert sim.controller.gains(sim.model) == ctrl.gains(sim.model) and sim.default_gains == filled
    assert "m2" not in filled and ctrl.gains(sim.model)["m2"] == 3.0
    sampled, got = resolve_gains("planar_two_link", Sampled(law, 500.0, noise_F=0.01, seed=3))
    assert (sampled.rate, sampled.noise_F, sampled.seed) == (500.0, 0.01, 3) and got == filled
    whole = Adaptive(K_i=400.0, gamma=ctrl.gains(sim.model))
    assert resolve_gains("planar_two_link", whole)[1] == {}
    pi = NonAdaptive()
    assert resolve_gains("planar_two_link", pi) == (pi, {})


def test_a_bad_tolerance_is_refused_before_the_nominal_run(built):
    """A scenario's rtol, atol and dt are checked before any work: the nominal run behind
    default gains does not start when the Simulator would refuse them. Catches the gains
    resolved ahead of the Simulator's checks of its numbers."""
    for key, value in (("rtol", 5.0), ("atol", -1.0), ("dt", 0.0)):
        with pytest.raises(ScenarioError, match=f"^--{key}: {key} must be"):
            _scenario(**{key: value}).simulator()
    assert all(name != "nonadaptive" for name, _ in built), built


def test_the_nominal_run_behind_a_scenario_is_its_own():
    """The nominal run is that of the scenario (its duration, start and parameters), so a
    scenario changed changes the gains, and the scenario's gains are those of
    ``resolve_gains`` over the same values. Catches the scenario's values not handed to
    the resolution (the default 40 s scenario run instead)."""
    sc = _scenario(q0=[0.1, 1.4], set={"m2": 1.5})
    sim, _ = sc.simulator()
    _, filled = resolve_gains(sim.model, Adaptive(), None, {"duration": 3.0, "q0": [0.1, 1.4], "qdot0": 0.0,
                                                             "params": {"m2": 1.5}})
    assert sim.default_gains == filled
    assert not np.isclose(filled["m2"], resolve_gains(sim.model, Adaptive())[1]["m2"])
