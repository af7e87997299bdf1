"""Bad input and singular closed loops give one clear error, never a C++ traceback or NaN."""

import math

import numpy as np
import pytest

from apfc import Adaptive, SimulationError, Simulator, make, simulate


def test_unknown_controller():
    """An unknown controller name lists the valid ones."""
    with pytest.raises(ValueError, match=r"unknown controller 'pd'.*adaptive"):
        make("pd")


@pytest.mark.parametrize("duration", [-1.0, 0.0, math.nan, math.inf])
def test_bad_duration(duration):
    """A non-positive or non-finite duration is refused before any work."""
    with pytest.raises(ValueError, match="duration must be positive"):
        Simulator("single_link", "pi").run(duration)


@pytest.mark.parametrize("opt", ["rtol", "atol", "dt"])
@pytest.mark.parametrize("value", [0.0, -1e-8])
def test_bad_tolerances_and_step(opt, value):
    """Tolerances and the output step must be positive."""
    with pytest.raises(ValueError, match=f"{opt} must be positive"):
        Simulator("single_link", "pi", **{opt: value})


def test_bad_parameters_and_gains(model):
    """Unknown parameter names, negative gains and incomplete or unknown Gamma entries
    are refused with a message naming them."""
    with pytest.raises(ValueError, match="unknown parameter"):
        simulate("pi", 1.0, params={"mass": 3.0})
    with pytest.raises(ValueError, match="K_p must be positive"):
        make("pi", K_p=-1)
    with pytest.raises(KeyError, match="not a parameter group"):
        Adaptive(gamma={"d/m": 1.0, "nonsense": 1.0}).gamma_vector(model)
    # a gain given overrides the file's for that group only; the others stay
    g = Adaptive(gamma={"d*k*delta/m": 7.0}).gamma_vector(model)
    assert g[model.theta_index("d*delta*k/m")] == 7.0 and g[model.theta_index("d/m")] == 10.0


def test_gamma_is_mapped_by_name_not_position(model):
    """paper note 3, docs/explanation/paper.md: the two large gains go to the two contact-stiffness groups,
    whatever order the model lists its groups in."""
    g = Adaptive().gamma_vector(model)
    big = {model.theta_names[i] for i in np.nonzero(g == 1000.0)[0]}
    assert big == {"d*delta*k/m", "d*delta*k*(L_m - L_r)/m"}
    assert g[model.theta_index("d")] == 10.0 and g[model.theta_index("m_r")] == 10.0


def test_ill_posed_force_loop_is_reported(model):
    """d + m J^2 - m theta_hat_(d/m) = 0 at t = 0 (theta_hat_(d/m)(0) = (d + m)/m = 5):
    the algebraic force loop has no solution; the error names it and t = 0."""
    ctrl = Adaptive(theta0={"d/m": 5.0})
    with pytest.raises(SimulationError, match=r"ill-posed at t=0 s: the force loop determinant") as exc:
        Simulator("single_link", ctrl).run(1.0)
    assert exc.value.t == 0.0 and exc.value.state["q"] == 0.0
    assert exc.value.result is not None and len(exc.value.result.t) == 1


def test_zero_jacobian_is_reported():
    """At q = pi/2, J = r cos q = 0 and Psi = Phi/J is undefined: a clear error (with the
    operating range lifted, which would refuse q0 = pi/2 first)."""
    sim = Simulator("single_link", "adaptive")
    sim.model.q_range = None
    with pytest.raises(SimulationError, match="the Jacobian J"):
        sim.run(1.0, q0=math.pi / 2)


@pytest.mark.parametrize("q0", [1.6, -1.51, math.pi / 2])
def test_initial_angle_outside_the_operating_range_is_refused(q0):
    """q0 outside the file's q_range [-1.5, 1.5] (where J = r cos q reaches 0 at pi/2) is
    refused before any work, naming the range, not blamed on a singularity later."""
    with pytest.raises(ValueError, match=r"outside the operating range of single_link, q_range = \[-1.5, 1.5\]"):
        Simulator("single_link", "pi").run(1.0, q0=q0)


def test_solver_failure_mid_run_keeps_partial_result():
    """Approaching the ill-posed loop during a run (theta_hat_(d/m)(0) just below the
    singular value, so the determinant goes through zero as q moves) stops with an error
    naming the time, the state and the nearest singularity, and keeps the rows computed."""
    ctrl = Adaptive(theta0={"d/m": 4.9})
    with pytest.raises(SimulationError) as exc:
        Simulator("single_link", ctrl).run(5.0)
    err = exc.value
    assert err.t > 0 and "q=" in str(err)
    assert "determinant" in str(err)
    r = err.result
    assert r.status == "failed" and r.t[-1] <= err.t and np.all(np.isfinite(r.F))
