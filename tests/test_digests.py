"""The paper's runs, bit for bit: SHA-256 digests of their CSVs, stored.

A refactor of the simulator must not change a single bit of a run: the CSV (every row,
``repr`` of every float) and the events file of the paper's runs are hashed and compared
with digests stored in ``tests/digests.json``. A change that is meant to change results
(a numerical fix) stores new digests, on purpose, with the reason in its commit:

    python tests/test_digests.py --store

Bit-identity holds on one platform: the digests are stored with the versions and machine
that made them, and compared only where those match (elsewhere the test is skipped,
saying why); reruns on one machine are bit-identical (``tests/test_paper_math.py``).
"""

import hashlib
import json
import platform
import sys
from pathlib import Path

import casadi
import numpy as np
import pytest

from apfc import Simulator
from apfc.controllers import Adaptive, Sampled

STORE = Path(__file__).with_name("digests.json")
RUNS = {  # name: (law, duration)
    "adaptive_40s": (lambda: "adaptive", 40.0),
    "nonadaptive_40s": (lambda: "nonadaptive", 40.0),
    "pi_12s": (lambda: "pi", 12.0),
    "adaptive_1kHz_noise_10s": (lambda: Sampled(Adaptive(), 1000.0, noise_F=0.01, seed=1), 10.0),
    "adaptive_1kHz_noise_10s_cvodes": (lambda: Sampled(Adaptive(), 1000.0, noise_F=0.01, seed=1), 10.0),
}
CVODES_ONLY = {"adaptive_1kHz_noise_10s_cvodes"}  # every sample through CVODES (apfc.sampling)


def platform_id() -> dict:
    return {"machine": platform.machine(), "python": platform.python_version(), "casadi": casadi.__version__,
            "numpy": np.__version__}


def digest(name: str, folder: Path) -> str:
    law, duration = RUNS[name]
    sim = Simulator("single_link", law())
    if name in CVODES_ONLY:
        sim.sampler.fast = False
    csv, events = sim.run(duration).to_csv(folder / f"{name}.csv")
    return hashlib.sha256(csv.read_bytes() + b"\0" + events.read_bytes()).hexdigest()


@pytest.mark.parametrize("name", sorted(RUNS))
def test_the_papers_runs_are_bit_identical_to_their_stored_digests(name, tmp_path):
    """The run's CSV and events hash to the stored digest. Catches any change of a bit in
    a run (a refactor that reorders a sum, a changed default) on the platform that stored
    them."""
    stored = json.loads(STORE.read_text())
    if stored["platform"] != platform_id():
        pytest.skip(f"digests stored on {stored['platform']}, this is {platform_id()}")
    assert digest(name, tmp_path) == stored["runs"][name], f"{name} changed; see this file's docstring"


if __name__ == "__main__":
    if sys.argv[1:] != ["--store"]:
        sys.exit("usage: python tests/test_digests.py --store")
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        runs = {name: digest(name, Path(tmp)) for name in sorted(RUNS)}
    STORE.write_text(json.dumps({"platform": platform_id(), "runs": runs}, indent=1) + "\n")
    print(f"wrote {STORE}: {runs}")
