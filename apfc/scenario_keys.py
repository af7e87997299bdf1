"""The settings a scenario may hold: each key's kind and its description (with unit and
default), in the order a run's record lists them, the defaults of those a run always has,
and the keys that apply to one law only or to a sampled law. :mod:`apfc.scenario` checks
every setting against them; ``apfc simulate -h`` (and so the docs' command-line reference)
lists them from ``KEYS``.
"""

from __future__ import annotations

from typing import Any

# key: (kind, description with unit and default), in the order a record lists them
KEYS: dict[str, tuple[Any, str]] = {
    "model": (str, ("built-in name (default single_link); a generated .py of your own only by --model on the "
                    "command line (a module runs code when loaded)")),
    "controller": (str, ("pi, nonadaptive or adaptive (required); --controller MODULE:CLASS, on the command line "
                         "only, names a law of your own")),
    "duration": (float, "s (default 40)"),
    "dt": (float, "output interval, s (default 0.01)"),
    "rtol": (float, "CVODES relative tolerance (default 1e-10)"),
    "atol": (float, "CVODES absolute tolerance (default 1e-11)"),
    "q0": ((float, list), "initial joint position, rad or m (default 0); a list for n joints"),
    "qdot0": ((float, list), "initial joint rate, rad/s or m/s (default 0); a list for n joints"),
    "F_d": ((float, str, list), ("desired force, N: a number or an expression of t (default 2); "
                                 "a list for n joints")),
    "K_i": ((float, list), ("integral force gain, 1/s (default: the law's, 800; PI 10); n joints: "
                            "a number or a list (a diagonal gain)")),
    "K_p": (float, "proportional force gain of PI (default 1)"),
    "jit": (bool, ("compile to C: true, everything; false, nothing (default: a sampled run's batches where "
                   "that pays back, where a C compiler exists)")),
    "rate": (float, "run the law at this many samples per second, zero-order hold on tau (default: continuous)"),
    "noise_F": (float, "with rate: std. dev. of Gaussian noise on the measured F, N (default 0)"),
    "noise_q": (float, "with rate: std. dev. of Gaussian noise on the measured q, rad or m (default 0)"),
    "tau_max": (float, ("saturation of every torque component at +-tau_max: at each sample with rate, else as "
                        "switches located like contacts (default none)")),
    "seed": (float, "with rate: seed of the noise (default 0)"),
    "record_every": (float, ("with rate: write the rows of every N-th sample to the CSV (and both rows of every "
                             "event; the run and its summary use every row; default 1)")),
    "batches": (bool, ("with rate: many samples per call, each checked (default true); false: every sample "
                       "through CVODES")),
    "sensor_stiffness": (float, "a compliant force sensor of this stiffness, N/m (default: rigid)"),
    "sensor_damping": (float, "with sensor_stiffness: the sensor's damping, N s/m (default 0)"),
    "stop_outside_range": (bool, "stop a run where q leaves the model's q_range (default false)"),
    "set": (dict, "parameter values by name, overriding the model's defaults"),
    "gamma": (dict, "adaptation gains by parameter group (any spelling of its expression)"),
    "theta0": (dict, "initial estimates by parameter group (default 0)"),
    "sigma": (float, "adaptive law: sigma-modification rate, 1/s (default 0: none)"),
    "dead_zone": (float, "adaptive law: dead zone of the update on |K_i int F~|, N (default 0: none)"),
    "bounds": ("bounds", "adaptive law: [lo, hi] per parameter group, the estimate projected onto it"),
}
DEFAULTS = {"model": "single_link", "duration": 40.0, "dt": 0.01, "rtol": 1e-10, "atol": 1e-11,
            "q0": 0.0, "qdot0": 0.0, "F_d": 2.0, "stop_outside_range": False}
SAMPLING = ("noise_F", "noise_q", "tau_max", "seed")
CONTROLLER_KEYS = {"K_p": ("pi",), "gamma": ("adaptive",), "theta0": ("adaptive",), "sigma": ("adaptive",),
                   "dead_zone": ("adaptive",), "bounds": ("adaptive",)}
