"""Shared fixtures: the paper's model, its derivation, and simulated runs (built once)."""

import numpy as np
import pytest

from apfc import Simulator, load

PAPER = {"r": 1.0, "g": 9.81, "d": 20.0, "m_r": 20.0, "m": 5.0, "b": 10.0,
         "k": 1000.0, "L_m": 0.2, "L_r": 1.1}


@pytest.fixture(scope="session")
def model():
    return load("single_link")


@pytest.fixture(scope="session")
def derivation():
    from derive.codegen import derive
    from derive.mechanisms import builtin

    return derive(builtin()["single_link"])


@pytest.fixture(scope="session")
def adaptive_run():
    """The paper's adaptive run (paper note 8, docs/explanation/paper.md), 40 s at the default tolerances."""
    return Simulator("single_link", "adaptive").run(40.0)


@pytest.fixture(scope="session")
def pi_run():
    """The paper's PI run, 12 s (long enough to fail; the 40 s run is a slow test)."""
    return Simulator("single_link", "pi").run(12.0)


def row_inputs(model, r, i):
    """(q, qdot, F, p, s, known) at output row i of result r."""
    p = model.params()
    return r.q[i], r.qdot[i], r.F[i], p, r.switches[i], np.array(model.known_values(p))


@pytest.fixture(scope="session", autouse=True)
def private_cache(tmp_path_factory):
    """apfc's caches (compiled objects, the benchmark's reference) go to a temporary
    folder for the test session, never to the user's ~/.cache."""
    import os

    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("cache"))
