"""The numbers the README and the docs quote, in one place: what each says, where, and how
it is measured.

Each ``Quoted`` entry holds a number as a page writes it (``quoted``), the exact text it
stands in on each page (``where``: file -> text, compared with whitespace collapsed, so a
wrapped line matches), and either a function measuring it now (``measure``, with the
tolerance a real change would break: ``tol`` absolute, or ``factor`` for a number at
round-off level, where only its order means something) or, for a benchmark timing, the
command that re-measures it (``command``, which must be quoted on that page too).
tests/test_doc_numbers.py checks that every text is on its page with its number in it
(docs and this file agree), and measures every number (``slow`` ones among the slow
tests). A number the docs quote and this file lacks is not checked: add it here when you
quote it. The suite's test count is not here (the merger updates it).
"""

from __future__ import annotations

import functools
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Quoted:
    name: str
    quoted: str                       # the number as the pages write it
    where: dict[str, str]             # file (from the repository root) -> the text it stands in
    value: float | None = None        # the quoted number, as a float (None: a timing)
    measure: Callable[[], float] | None = None
    tol: float = 0.0                  # |measured - value| <= tol ...
    factor: float | None = None       # ... or value/factor <= |measured| <= value*factor (round-off levels)
    slow: bool = False
    command: str | None = None        # a timing: the command that re-measures it, quoted on its pages
    note: str = field(default="", compare=False)

    def holds(self, measured: float) -> bool:
        if self.factor is not None:
            return self.value / self.factor <= abs(measured) <= self.value * self.factor
        return abs(measured - self.value) <= self.tol


# -- measurements (each run once per process) ---------------------------------------------------


@functools.cache
def _run(model: str, law: str, duration: float, **kw):
    from apfc import Simulator

    return Simulator(model, law, **kw).run(duration)


def _summary(model, law, duration, **kw) -> dict:
    return _run(model, law, duration, **kw).summary()


@functools.cache
def _explicit():
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        from own_law import ExplicitForce
    finally:
        sys.path.remove(str(ROOT / "examples"))
    from apfc import Simulator

    return Simulator("single_link", ExplicitForce()).run(40.0).summary()


@functools.cache
def _radius_at_100_hz() -> float:
    import apfc
    from apfc.controllers import Adaptive, Sampled

    return apfc.analyze("single_link", Sampled(Adaptive(), 100.0)).modes[0]["spectral_radius"]


@functools.cache
def _columns(model: str) -> int:
    from apfc import load

    return len(load(model).theta_names)


@functools.cache
def _rule(model: str) -> dict:
    """The 40 s adaptive run of ``model`` (a built-in name, or a mechanism file derived
    into a temporary folder) with the gain rule's gains alone."""
    import tempfile

    from apfc import Adaptive, Simulator, load
    from apfc.simulate import default_gains

    if model.endswith(".toml"):
        from derive.codegen import write
        from derive.mechfile import load as load_file

        folder = Path(tempfile.mkdtemp(prefix="apfc-doc-numbers-"))
        (module,) = write([load_file(_mechanism_file(model, folder))], folder)
        model = str(module)
    m = load(model)
    return Simulator(m, Adaptive(K_i=800.0, gamma=default_gains(m))).run(40.0).summary()


def _mechanism_file(which: str, folder: Path) -> Path:
    """pressing_link.toml (the file examples/new_mechanism.py writes) or wall.toml
    (tests/test_events.py's template, prismatic, b = 1) written into ``folder``."""
    path = folder / which
    if which == "pressing_link.toml":
        src = (ROOT / "examples/new_mechanism.py").read_text()
        path.write_text(re.search(r"write_text\('''(.*?)'''\)", src, flags=re.DOTALL).group(1))
    else:
        sys.path.insert(0, str(ROOT / "tests"))
        try:
            from test_events import TEMPLATE
        finally:
            sys.path.remove(str(ROOT / "tests"))
        path.write_text(TEMPLATE.format(name="doc_wall", joint="prismatic", x="r*q"))
    return path


@functools.cache
def _thin_rows() -> int:
    """Rows in the CSV of `apfc simulate --controller adaptive --rate 10000 --record-every 100`."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "apfc.cli", "simulate", "--controller", "adaptive", "--rate", "10000",
                        "--record-every", "100", "--out", f"{tmp}/thin.csv"], check=True, capture_output=True)
        with open(f"{tmp}/thin.csv") as fh:
            return sum(1 for _ in fh) - 1


@functools.cache
def _sensor() -> dict:
    from apfc.compliance import convergence

    res = convergence(runs=1)
    return {"rigid": res["rigid_steps"], **{f"{row['k_s']:.0e}": row["steps"] for row in res["rows"]}}


def _events(model, law, duration, kinds, **kw) -> int:
    return sum(e.kind in kinds for e in _run(model, law, duration, **kw).events)


def _identified_worst() -> float:
    """The largest error, over the entries, of theta* identified from the noise-free paper log."""
    from test_identify import VARYING, truth

    from apfc.identify import identify_result

    r = _run("single_link", "nonadaptive", 40.0, F_d=VARYING)
    found = identify_result(r)
    return max(abs(found.theta[k] - truth(r, nm)[0]) / truth(r, nm)[1] for k, nm in enumerate(found.names))


def _coverage() -> float:
    """The 95 % intervals' coverage, in %, over the 200 seeded noisy logs of tests/test_identify.py."""
    import numpy as np
    from test_identify import VARYING, truth

    from apfc.identify import identify, identify_result

    r = _run("single_link", "nonadaptive", 10.0, F_d=VARYING)
    truths = np.array([truth(r, nm)[0] for nm in identify_result(r).names])
    rng, hits = np.random.default_rng(35), 0
    for _ in range(200):
        noisy = identify("single_link", r.q, r.qdot, r.F, r.tau + rng.normal(0.0, 0.05, r.tau.shape),
                         switches=r.switches)
        hits += int(np.sum(np.abs(noisy.theta - truths) <= 1.96 * noisy.stderr))
    return 100.0 * hits / (200 * len(truths))


def _final(model, law, duration, **kw) -> float:
    """|F - F_d| at the run's end (n components: the largest)."""
    err = _summary(model, law, duration, **kw)["final_F_minus_F_d"]
    return max(abs(e) for e in err) if isinstance(err, list) else abs(err)


@functools.cache
def _ur5():
    """The UR5 tutorial's model (docs/tutorials/urdf.md, "Six joints"), derived once."""
    import tempfile
    from pathlib import Path

    from test_urdf_ur5 import derive_ur5

    return derive_ur5(Path(tempfile.mkdtemp(prefix="apfc-doc-numbers-ur5-")))


@functools.cache
def _ur5_run(duration: float):
    from apfc import Simulator
    from apfc.controllers import Adaptive

    return Simulator(_ur5(), Adaptive(K_i=800.0)).run(duration)


def _ur5_final(duration: float) -> float:
    import numpy as np

    r = _ur5_run(duration)
    return float(np.abs(r.F - r.F_d)[-1].max())


@functools.cache
def _filter_errors() -> dict:
    import tempfile
    from pathlib import Path

    from test_identify_cli import filter_errors

    return filter_errors(Path(tempfile.mkdtemp(prefix="apfc-doc-numbers-filter-")))


def _warm_start_failure() -> float:
    """Where the warm start from q0 = 0 turns singular (s)."""
    import re

    from apfc import Simulator
    from apfc.controllers import Adaptive
    from apfc.hybrid import SimulationError

    theta0 = identify_result(_run("single_link", "nonadaptive", 10.0, F_d="2 + 0.5*sin(2*t)")).theta0()
    try:
        Simulator("single_link", Adaptive(theta0=theta0)).run(40.0)
    except SimulationError as err:
        return float(re.search(r"at t=([0-9.]+) s", str(err)).group(1))
    return float("nan")


def identify_result(r):
    from apfc.identify import identify_result as ir

    return ir(r)


def _warm(q0: float, warm: bool) -> float:
    from apfc import Simulator
    from apfc.controllers import Adaptive

    log = _run("single_link", "nonadaptive", 10.0, F_d="2 + 0.5*sin(2*t)", dt=0.001)
    theta0 = identify_result(log).theta0() if warm else None
    return Simulator("single_link", Adaptive(theta0=theta0)).run(40.0, q0=q0).summary()["settling_time"]


@functools.cache
def _base_count(case: str) -> int:
    """How many base parameters apfc.base_params finds for a robot of tests/test_robots_pinocchio.py."""
    from test_robots_pinocchio import CASES, robot_file

    from apfc.base_params import base
    from derive import urdf, urdf_chain

    relative, tip, locked = CASES[case]
    chain = urdf_chain.chain(urdf.read(robot_file(relative)), tip, locked=locked)
    return len(base(chain.bodies, [b.lower for b in chain.bodies], [b.upper for b in chain.bodies]).names)


@functools.cache
def _slide_steps(duration: float) -> int:
    """CVODES steps of the adaptive run at K_i = 500 (the slide along a guard at 59 s)."""
    from apfc import Adaptive, Simulator

    return Simulator("single_link", Adaptive(K_i=500.0), jit=False).run(duration).stats["cvodes_steps"]


@functools.cache
def _slide_rate() -> float:
    """CVODES steps per simulated second of the slide at K_i = 500: the 59 s run's call
    from 18.16 s (where it slid) integrated by today's integrator with its full budget
    over 64 output times, its steps over its frozen time w."""
    from apfc import Adaptive, Simulator

    sim = Simulator("single_link", Adaptive(K_i=500.0), jit=False)
    mode, calls = sim.hybrid.mode, []
    real = mode.advance

    def advance(X, P, t, times, steps=None):
        if len(times) == 2048 and abs(t - 18.16) < 1e-9 and not calls:
            calls.append((X.copy(), P.copy(), t, times.copy()))
        return real(X, P, t, times, steps)

    mode.advance = advance
    sim.run(59.0)
    X, P, t, times = calls[0]
    mode.reset_totals()
    _, w = real(X, P, t, times[:64])
    return mode.totals["steps"] / w[-1]


def _least_first_budget(law: str, duration: float) -> int:
    """The least first-attempt budget (steps an output interval) at which the paper's run
    of ``law`` fails no first attempt (as ``python tests/test_prefix.py --budgets``)."""
    from apfc import Simulator

    sim = Simulator("single_link", law, jit=False)

    def fails(budget):
        sim.hybrid.first_steps = budget
        return sim.run(duration, progress=False).stats["solver_failures"] > 0

    lo, hi = 1, sim.hybrid.slide_base
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if fails(mid) else (lo, mid)
    return hi


def _constant(name: str) -> float:
    from apfc import hybrid

    return getattr(hybrid, name)


@functools.cache
def _unknown_arm():
    """examples/arm_press_unknown.toml derived and loaded (docs/tutorials/urdf.md)."""
    import tempfile

    from apfc import load
    from derive.codegen import write
    from derive.mechfile import load as load_file

    folder = Path(tempfile.mkdtemp(prefix="apfc-doc-numbers-"))
    (module,) = write([load_file(ROOT / "examples" / "arm_press_unknown.toml")], folder)
    return load(module)


def _rhs_size(model) -> int:
    """The operations of the largest function a Simulator's compilation would build."""
    from apfc import Simulator

    sim = Simulator(model or _unknown_arm(), "nonadaptive", jit=False)
    return sim.hybrid.mode.size(sim.assembler.function)


def _unknown_final(T: float) -> float:
    import numpy as np

    return float(np.abs(_run(_unknown_arm(), "adaptive", T, jit=False).F_err[-1]).max())


IDENT_STUDY = {"controller": "nonadaptive", "F_d": "2 + 0.5*sin(2*t)", "dt": 0.001}


@functools.cache
def _ident_map() -> dict:
    """The how-to's identification study: its worst standard error (relative) by duration
    at 0.01 N m of noise on tau."""
    import tempfile

    from apfc import study

    with tempfile.TemporaryDirectory() as tmp:
        rows = study.sweep(IDENT_STUDY, grid=["duration=2,5,10,20", "identify.noise_tau=0.01"],
                           out=Path(tmp) / "map.csv", workers=1, progress=False)
    return {int(r["duration"]): r["ident_max_rel_se"] for r in rows}


def _ident_coverage(axis: str) -> float:
    """The how-to's Monte Carlo: the mean share of entries covered over 200 seeds."""
    import tempfile

    from apfc import study

    with tempfile.TemporaryDirectory() as tmp:
        rows = study.sweep({**IDENT_STUDY, "duration": 10.0}, grid=[axis, "identify.seed=0:199:200"],
                           out=Path(tmp) / "mc.csv", workers=1, progress=False)
    return sum(r["ident_covered"] for r in rows) / len(rows)


FRONT = ("README.md", "docs/index.md")  # the same front page twice
FIG5 = ("each of the mass's 13 contacts with the spring (shaded), the bounces shorten, and F settles at F_d = 2 N "
        "(within 2 % from 20.66 s; 3e-12 N off at 40 s)")
TABLE = "| adaptive (4.2)-(4.3) | 3e-12 N | 20.66 s | 13 |"
GS = "docs/getting-started.md"
OWN_LAW = "docs/tutorials/own-law.md"
MECH = "docs/tutorials/own-mechanism.md"
HW = "docs/tutorials/hardware.md"
NJ = "docs/tutorials/n-joints.md"
URDF = "docs/tutorials/urdf.md"
HOWTO = "docs/how-to.md"
API = "docs/reference/api.md"
EVT, OUT, OPEN = "docs/explanation/events.md", "docs/reference/outputs.md", "docs/open-work.md"

NUMBERS = [
    # the front page and getting started: the paper's adaptive run
    Quoted("figure 5's contacts", "13", {**dict.fromkeys(FRONT, FIG5), GS: TABLE}, 13,
           lambda: _summary("single_link", "adaptive", 40.0)["contacts"]),
    Quoted("figure 5's settling time", "20.66 s", {**dict.fromkeys(FRONT, FIG5), GS: TABLE}, 20.66,
           lambda: _summary("single_link", "adaptive", 40.0)["settling_time"], tol=0.005),
    Quoted("figure 5's |F - F_d| at 40 s", "3e-12 N", {**dict.fromkeys(FRONT, FIG5), GS: TABLE}, 3e-12,
           lambda: _final("single_link", "adaptive", 40.0), factor=3.0),
    Quoted("the analyze example's spectral radius", "1.148",
           dict.fromkeys(FRONT, "--rate 100 # unstable at 100 Hz? (yes: radius 1.148)"),
           1.148, _radius_at_100_hz, tol=5e-4),
    Quoted("the adaptive run's last contact", "19.18 s", {GS: "from 19.18 s it stays in contact"}, 19.18,
           lambda: _summary("single_link", "adaptive", 40.0)["last_contact"], tol=0.005),
    Quoted("the adaptive run's final angle", "1.1243798", {GS: "asin(L_r - L_m + F_d/k) = 1.1243798"}, 1.1243798,
           lambda: float(_run("single_link", "adaptive", 40.0).q[-1]), tol=5e-8),
    Quoted("the PI run's first contact", "2.09", {GS: "after the first contact (2.09-2.95 s)"}, 2.09,
           lambda: _run("single_link", "pi", 4.0).events[0].t, tol=0.005),
    Quoted("the PI run's first release", "2.95 s", {GS: "after the first contact (2.09-2.95 s)"}, 2.95,
           lambda: _run("single_link", "pi", 4.0).events[1].t, tol=0.005),
    Quoted("the PI run's events in 10 s", "212", {GS: "find the same 212 contacts and releases in the first 10 s"},
           212, lambda: _events("single_link", "pi", 10.0, ("contact", "release"))),
    Quoted("the PI run's contacts in 40 s", "about 5300", {GS: "oscillating | never | about 5300 |"},
           5300, lambda: _summary("single_link", "pi", 40.0)["contacts"], tol=100, slow=True),
    Quoted("apfc reproduce's time", "about 30 s", {"README.md": "The first takes about 30 s after the install"},
           command="apfc reproduce --out out"),
    # your own law: the table of examples/own_law.py
    Quoted("the explicit law's final error", "1.5e-10 N",
           {OWN_LAW: "| explicit (K_p = 3, K_i = 2, K_v = 150) | 1.5e-10 N | 16.66 s | 1 |"}, 1.5e-10,
           lambda: abs(_explicit()["final_F_minus_F_d"]), factor=1.5),
    Quoted("the explicit law's settling time", "16.66 s",
           {OWN_LAW: "| explicit (K_p = 3, K_i = 2, K_v = 150) | 1.5e-10 N | 16.66 s | 1 |"}, 16.66,
           lambda: _explicit()["settling_time"], tol=0.005),
    Quoted("the own-law table's adaptive error", "3.3e-12 N",
           {OWN_LAW: "| adaptive (the paper's) | 3.3e-12 N | 20.66 s | 13 |"},
           3.3e-12, lambda: _final("single_link", "adaptive", 40.0), factor=3.0),
    Quoted("the non-adaptive run's contacts", "12",
           {OWN_LAW: "| non-adaptive (exact parameters) | -3.6e-12 N | 0 s | 12 |"},
           12, lambda: _summary("single_link", "nonadaptive", 40.0)["contacts"]),
    Quoted("the non-adaptive run's final error", "-3.6e-12 N",
           {OWN_LAW: "| non-adaptive (exact parameters) | -3.6e-12 N | 0 s | 12 |"}, 3.6e-12,
           lambda: _final("single_link", "nonadaptive", 40.0), factor=3.0),
    # the regressors: columns of the built-ins, and how many built-ins there are
    Quoted("the two-link arm's regressor columns", "27", {NJ: "| 2 revolute | 27 | 2.0 s |"}, 27,
           lambda: _columns("planar_two_link")),
    Quoted("the Cartesian robot's regressor columns", "8", {NJ: "| 2 prismatic | 8 | 0.10 s |"}, 8,
           lambda: _columns("cartesian_hertz")),
    *[Quoted(f"{m}'s regressor columns", str(n), {MECH: text}, n, functools.partial(_columns, m)) for m, n, text in (
        ("single_link", 6, "| `single_link` (the paper) | 6 | 0.11 s |"),
        ("prismatic_hunt_crossley", 4, "b pen^1.5 x' | 4 | 0.17 s |"),
        ("slotted_lever", 5, "x = atan2(r sin q, D - r cos q) | 5 | 0.21 s |"),
        ("cubic_spring", 8, "k_1 pen + k_3 pen^3 | 8 | 0.22 s |"),
        ("crank_slider", 9, "pressing a mass onto a wall | 9 | 4.0 s |"))],
    # the built-ins under the adaptive law with their files' gains, 40 s (and non-adaptive, n joints)
    *[q for model, page, text, final, settle, contacts in (
        ("prismatic_hunt_crossley", MECH, "| 4 | 0.17 s | 2e-7, settles at 5.3 s, 6 contacts |", "2e-7", "5.3", 6),
        ("slotted_lever", MECH, "| 5 | 0.21 s | 1.5e-7, settles at 0.7 s,", "1.5e-7", "0.7", None),
        ("cubic_spring", MECH, "| 8 | 0.22 s | 3e-6, settles at 23 s, 23 contacts |", "3e-6", "23", 23),
        ("crank_slider", MECH, "| 9 | 4.0 s | 1e-14, settles at 0.91 s, 2 contacts |", "1e-14", "0.91", 2),
        ("planar_two_link", NJ, "1e-14 N, settles at 0.33 s, 1 contact | 5e-15 N |", "1e-14", "0.33", 1),
        ("cartesian_hertz", NJ, "| 1.6e-4 N, settles at 0.47 s, 1 contact | 2e-14 N |", "1.6e-4", "0.47", 1))
      for q in (
        Quoted(f"{model}'s adaptive final error", final, {page: text}, float(final),
               functools.partial(lambda m: _final(m, "adaptive", 40.0), model), factor=3.0),
        Quoted(f"{model}'s adaptive settling time", f"settles at {settle} s", {page: text}, float(settle),
               functools.partial(lambda m: _summary(m, "adaptive", 40.0)["settling_time"], model),
               tol=0.5 * 10 ** -len(settle.partition(".")[2])),
        *([Quoted(f"{model}'s adaptive contacts", f"{contacts} contact", {page: text}, contacts,
                  functools.partial(lambda m: _summary(m, "adaptive", 40.0)["contacts"], model))]
          if contacts is not None else []))],
    *[Quoted(f"{model}'s non-adaptive final error", quoted, {NJ: text}, value,
             functools.partial(lambda m: _final(m, "nonadaptive", 40.0), model), factor=3.0)
      for model, quoted, value, text in (
          ("planar_two_link", "5e-15 N", 5e-15, "1 contact | 5e-15 N |"),
          ("cartesian_hertz", "2e-14 N", 2e-14, "1 contact | 2e-14 N |"))],
    Quoted("the built-in mechanisms", "eight", {MECH: "`apfc derive` for all eight built-ins"}, 8,
           lambda: len(__import__("apfc").builtin_models())),
    # identification from a log (docs/reference/api.md)
    Quoted("the noise-free identification's worst error", "7e-13",
           {API: "every group comes back to 7e-13 of its size"}, 7e-13, _identified_worst, factor=3.0),
    Quoted("the identification's interval coverage", "95.1 %", {API: "held the truth 95.1 % of the time"}, 95.1,
           _coverage, tol=0.05),
    # a robot from a URDF: apfc's three-joint arm pressing a part against a ceiling
    Quoted("arm_press's regressor columns", "eight", {URDF: "groups alone (eight here:"}, 8,
           lambda: _columns("arm_press")),
    Quoted("arm_press's adaptive settling time", "0.52 s", {URDF: "2 % of F_d from 0.52 s"}, 0.52,
           lambda: _summary("arm_press", "adaptive", 40.0)["settling_time"], tol=0.005),
    Quoted("arm_press's adaptive final error", "1.2e-7 N", {URDF: "ends 1.2e-7 N from F_d at 80 s"}, 1.2e-7,
           lambda: _final("arm_press", "adaptive", 80.0), factor=1.5),
    Quoted("arm_press's adaptive error at 40 s", "1.0e-6 N", {URDF: "(1.0e-6 N at 40 s"}, 1.0e-6,
           lambda: _final("arm_press", "adaptive", 40.0), factor=1.5),
    # identification from a log (docs/how-to.md)
    Quoted("the warm start's settling time", "1.65 s", {HOWTO: "warm start settles within 2 % from 1.65 s"}, 1.65,
           lambda: _warm(1.1, True), tol=0.005),
    Quoted("the cold start's settling time", "3.08 s", {HOWTO: "against 3.08 s from theta_hat = 0"}, 3.08,
           lambda: _warm(1.1, False), tol=0.005),
    Quoted("the warm start from q0 = 0 fails at", "5.05 s", {HOWTO: "singularity at 5.05 s"}, 5.05,
           _warm_start_failure, tol=0.005),
    Quoted("the filter's worst error, raw", "1.0 %", {HOWTO: "worst group's error from 1.0 % to 0.34 %"}, 1.0,
           lambda: 100 * _filter_errors()["raw"]["worst"], tol=0.05),
    Quoted("the filter's worst error, filtered", "0.34 %", {HOWTO: "worst group's error from 1.0 % to 0.34 %"}, 0.34,
           lambda: 100 * _filter_errors()["filtered"]["worst"], tol=0.005),
    Quoted("the spring's error, raw", "0.08 %", {HOWTO: "the spring's own from 0.08 % to 0.24 %"}, 0.08,
           lambda: 100 * _filter_errors()["raw"]["spring"], tol=0.005),
    Quoted("the spring's error, filtered", "0.24 %", {HOWTO: "the spring's own from 0.08 % to 0.24 %"}, 0.24,
           lambda: 100 * _filter_errors()["filtered"]["spring"], tol=0.005),
    *[Quoted(f"the identification study's worst standard error from {T} s", text.split()[0],
             {HOWTO: text}, value, (lambda T=T: _ident_map()[T]), factor=1.05)
      for T, text, value in ((2, "1.0e-2 of |theta*| from 2 s", 1.0e-2), (5, "2.1e-4 from 5 s", 2.1e-4),
                             (10, "8.3e-5 from 10 s", 8.3e-5), (20, "3.0e-5 from 20 s", 3.0e-5))],
    *[Quoted(f"the identification Monte Carlo's coverage ({axis})", f"{value} %", where, value,
             (lambda axis=axis: 100 * _ident_coverage(axis)), tol=0.05, slow=True)
      for axis, where, value in (
          ("identify.noise_tau=0.05", {HOWTO: "cover the truth for 95.9 % of",
                                       OPEN: "coverage falling from 95.9 % (noise on tau)"}, 95.9),
          ("identify.noise_F=0.01", {HOWTO: "with `identify.noise_F=0.01` (N) covers 53.6 %",
                                     OPEN: "53.6 % (0.01 N on F)"}, 53.6),
          ("identify.noise_qdot=0.01", {HOWTO: "with `identify.noise_qdot=0.01` (rad/s) 63.3 %"}, 63.3))],
    Quoted("the identification Monte Carlo's time", "10 s", {HOWTO: "simulated once (10 s for the study here)"},
           command="apfc sweep --controller nonadaptive --F-d \"2 + 0.5*sin(2*t)\" --dt 0.001 --duration 10"),
    Quoted("identification of 40 055 rows", "0.14 s", {HOWTO: "(40 055 rows) is identified in 0.14 s"},
           command="/usr/bin/time apfc identify out/long.csv"),
    *[Quoted(f"base parameters of {case}", text.split(" of ")[0].split()[-1], {URDF: text}, value,
             (lambda c=case: _base_count(c)))
      for case, text, value in (("three_link_arm", "12 of 30 for this arm", 12),
                                ("ur5_three_joints", "15 of 30 for the UR5 with its wrists locked", 15),
                                ("ur5", "36 of 60 for the UR5", 36), ("panda", "43 of 70 for the Panda", 43))],
    # the same page: the robot's parameters unknown
    Quoted("the unknown-robot arm's entries", "89", {URDF: "For the arm above: 89 entries"}, 89,
           lambda: len(_unknown_arm().theta_names)),
    Quoted("the unknown-robot arm's base parameters", "12", {URDF: "12 of them its base parameters"}, 12,
           lambda: _unknown_arm().module.UNKNOWN_ROBOT.robot_only),
    Quoted("the unknown-robot arm's products", "77", {URDF: "and 77 products naming all 8 of"}, 77,
           lambda: len(_unknown_arm().theta_names) - _unknown_arm().module.UNKNOWN_ROBOT.robot_only),
    Quoted("the unknown-robot arm's environment groups", "8", {URDF: "and 77 products naming all 8 of"}, 8,
           lambda: len(_unknown_arm().module.ENVIRONMENT)),
    Quoted("the unknown robot's torque against the known one's", "8e-13",
           {URDF: "known robot's Phi theta* + w to 8e-13 at 300 random"}, 8e-13,
           lambda: __import__("test_urdf_unknown").torque_gap(_unknown_arm()), factor=10),
    Quoted("the unknown-robot arm's adaptive error at 40 s", "2.0e-7 N", {URDF: "ends 40 s\n2.0e-7 N from F_d"},
           2.0e-7, lambda: _unknown_final(40.0), factor=1.5),
    *[Quoted(f"the operations of the largest function to compile: {what}", str(value), {"docs/benchmarks.md": text},
             value,
             (lambda m=model: _rhs_size(m)))
      for what, value, text, model in (("arm_press", 58742, "result function has 58742 and compiles", "arm_press"),
                                       ("its robot unknown", 114543, "unknown it has 114543 and outlasts", None))],
    Quoted("the unknown-robot arm's derivation", "0.26 s", {URDF: "the derivation takes 0.26 s"},
           command="apfc derive examples/arm_press_unknown.toml --out out/gen"),
    *[Quoted(f"the unknown-robot UR5: {what}", quoted, {URDF: text},
             command="python -m pytest tests/test_urdf_unknown.py -m slow -s")
      for what, quoted, text in (("build", "15 s", "The Simulator takes 15 s to\nbuild"),
                                 ("run", "59 s", "a 10 s adaptive run 59 s of wall time"),
                                 ("steps", "1163", "(1163 CVODES steps;"),
                                 ("error", "2.8e-6 N", "2.8e-6 N from F_d at\n10 s"),
                                 ("entries", "407", "has 407 entries"),
                                 ("base", "36", "(36 base\nparameters"),
                                 ("products", "371", "and 371 products with its eleven groups"),
                                 ("zeros", "225", "225 of them are zero at the URDF's numbers"))],
    # the UR5 of the same page: six joints
    Quoted("the UR5's regressor columns", "eleven", {URDF: "theta* holds the environment's eleven groups"}, 11,
           lambda: len(_ur5().theta_names), slow=True),
    Quoted("the UR5's adaptive final error", "2.2e-7 N",
           {URDF: "ends 2.2e-7 N from F_d in the worst component at 80 s"}, 2.2e-7, lambda: _ur5_final(80.0),
           factor=1.5, slow=True),
    Quoted("the UR5's adaptive error at 40 s", "1.5e-6 N", {URDF: "(1.5e-6 N at 40 s)"}, 1.5e-6,
           lambda: _ur5_final(40.0), factor=1.5, slow=True),
    Quoted("the UR5's adaptive settling time", "0.14 s", {URDF: "settles within 2 % of F_d from 0.14 s"}, 0.14,
           lambda: _ur5_run(80.0).summary()["settling_time"], tol=0.005, slow=True),
    Quoted("the UR5's adaptive CVODES steps", "1409", {URDF: "in 1409 CVODES steps"}, 1409,
           lambda: _ur5_run(80.0).stats["cvodes_steps"], slow=True),
    Quoted("the UR5's apparent mass", "9.8 kg", {URDF: "(up to 9.8 kg and 0.31 kg m^2 at this pose)"}, 9.8,
           lambda: __import__("test_urdf_ur5").apparent_inertia(_ur5())[0], tol=0.05, slow=True),
    Quoted("the UR5's apparent rotational inertia", "0.31 kg m^2",
           {URDF: "(up to 9.8 kg and 0.31 kg m^2 at this pose)"}, 0.31,
           lambda: __import__("test_urdf_ur5").apparent_inertia(_ur5())[1], tol=0.005, slow=True),
    Quoted("the UR5's error at 10 s (continuous; the 1 kHz run's test holds it below 1e-4 N)", "8.3e-5 N",
           {URDF: "the continuous run's, 8.3e-5 N"}, 8.3e-5,
           lambda: _ur5_final(10.0), factor=1.1, slow=True),
    Quoted("the UR5's C step time", "3.3 us", {URDF: "runs it in 3.3 us per step here"},
           command="apfc codegen --model out/gen/ur5_press.py --controller adaptive --out out/c"),
    Quoted("the UR5's derivation time", "0.37 s", {URDF: "the derivation takes 0.37 s"},
           command="apfc derive ur5_press.toml --out out/gen"),
    Quoted("the UR5's integration time", "3.9 s", {URDF: "3.9 s of integration here"},
           command="apfc simulate --model out/gen/ur5_press.py --controller adaptive --duration 80 "
                   "--out out/ur5.csv --plot"),
    # docs/benchmarks.md: a URDF robot against Pinocchio (timings, re-measured by their command)
    *[Quoted(f"bench --robot: {what}", text.split(" | ")[k], {"docs/benchmarks.md": text}, command="apfc bench --robot")
      for what, text, k in (
          ("the arm", "| apfc's three-joint arm | 3 | 505 ns | 2055 ns | 0.25x-0.29x |", 4),
          ("the UR5", "| UR5 | 6 | 1177 ns | 3322 ns | 0.35x |", 4),
          ("the Panda", "| Panda (fingers locked) | 7 | 1670 ns | 3582 ns | 0.45x-0.47x |", 4))],
    Quoted("the UR5's CVODES steps in 10 s", "1242",
           {"docs/benchmarks.md": "takes 1242 CVODES steps for its first 10 s"}, 1242,
           lambda: _ur5_run(10.0).stats["cvodes_steps"], slow=True),
    # the gain rule's table: 40 s adaptive runs with the rule's gains alone
    *[q for model, row, final, factor, settle, contacts in (
        ("single_link", "| `single_link` (the paper) | 9.3e-12 N | 20.1 s (paper gains: 20.7 s) | 12 |", 9.3e-12, 3.0,
         20.1, 12),
        ("cubic_spring", "| `cubic_spring` | 7.5e-13 N | 4.2 s (file gains: 23 s) | 5 |", 7.5e-13, 3.0, 4.2, 5),
        ("prismatic_hunt_crossley", "| `prismatic_hunt_crossley` | 6.4e-6 N | 4.7 s (file gains: 5.3 s) | 6 |", 6.4e-6,
         1.1, 4.7, 6),
        ("slotted_lever", "| `slotted_lever` | 6.6e-7 N | 0.69 s | 0 |", 6.6e-7, 1.1, 0.69, 0),
        ("pressing_link.toml", "| `pressing_link` (`examples/new_mechanism.py`) | 2.0e-6 N | 1.27 s | 2 |", 2.0e-6, 1.1,
         1.27, 2),
        ("wall.toml", "(`tests/test_events.py` template, b = 1) | 7.8e-5 N | 37 s | 15 |", 7.8e-5, 1.1, 37, 15))
      for q in (
        Quoted(f"the rule's final error on {model}", row.split(" | ")[1],
               {MECH: row}, final, functools.partial(lambda m: abs(_rule(m)["final_F_minus_F_d"]), model),
               factor=factor, slow=True),
        Quoted(f"the rule's settling time on {model}", f"{settle:g} s", {MECH: row}, settle,
               functools.partial(lambda m: _rule(m)["settling_time"], model),
               tol=0.5 * 10 ** -len(f"{settle:g}".partition(".")[2]), slow=True),
        Quoted(f"the rule's contacts on {model}", str(contacts), {MECH: row}, contacts,
               functools.partial(lambda m: _rule(m)["contacts"], model), slow=True))],
    # from simulation to hardware
    Quoted("the thinned 10 kHz CSV's rows", "8051 rows",
           {HW: "against 8051 rows and 2.3 MB with `--record-every 100`"}, 8051, _thin_rows, slow=True),
    Quoted("the unbounded PI torque by 12 s", "-4.9e5 N m", {HW: "its torque reaches -4.9e5 N m by 12 s"}, -4.9e5,
           lambda: float(_run("single_link", "pi", 12.0).tau.min()), tol=0.05e5),
    Quoted("the saturated PI run's events", "94 events", {HW: "12 s, 94 events, of them 61 switches of the saturation"},
           94, lambda: _events("single_link", "pi", 12.0, ("contact", "release", "saturate", "desaturate"),
                               tau_max=100.0)),
    Quoted("the saturated PI run's switches", "61 switches",
           {HW: "12 s, 94 events, of them 61 switches of the saturation"}, 61,
           lambda: _events("single_link", "pi", 12.0, ("saturate", "desaturate"), tau_max=100.0)),
    *[Quoted(f"CVODES steps with a sensor of {k}", str(steps), {HW: f"| {label} |"}, steps,
             functools.partial(lambda k: _sensor()[k], k)) for k, label, steps in (
        ("rigid", "rigid | | | | 1103", 1103), ("1e+04", "1e4 N/m | 0.24 rad | 6.6 ms | 3.1 N | 1481", 1481),
        ("1e+05", "1e5 N/m | 0.058 rad | 1.5 ms | 0.82 N | 2730", 2730),
        ("1e+06", "1e6 N/m | 0.0063 rad | 0.12 ms | 0.10 N | 3793", 3793),
        ("1e+07", "1e7 N/m | 0.00064 rad | 0.012 ms | 0.0099 N | 8220", 8220))],
    Quoted("a rigid 5 s run's time", "9.4-10 ms", {HW: "| rigid | | | | 1103 | 9.4-10 ms (1x) |"},
           command="apfc bench --sensor --runs 5"),
    Quoted("the built-ins' derivation time", "6 to 9 s", {MECH: "SymPy import included, takes 6 to 9 s"},
           command="/usr/bin/time apfc derive --out DIR"),
    # a slide along a guard (events.md): its cost, the budget that tells it, the runs it ended
    Quoted("a slide's CVODES steps per simulated second", "1.4e6",
           {EVT: "h |f| is below its tolerance, 1.4e6 CVODES steps per simulated second for the rest of the call",
            OPEN: "intervals under 0.36 ms at the 1.4e6 per second measured"}, 1.4e6, _slide_rate, tol=0.05e6,
           slow=True),
    Quoted("the first attempt's budget per simulated second", "1e5",
           {EVT: "a call's first attempt gets at most 1e5 steps per simulated second of an output interval",
            OUT: "A call's first attempt gets at most 1e5 steps per simulated second of an interval",
            OPEN: "slower than 1e5 steps per simulated second"}, 1e5, lambda: _constant("SLIDE_RATE")),
    Quoted("the first attempt's budget per interval, at least", "500",
           {EVT: "(at least 500 an interval: a call's start, an event;",
            OUT: "(at least 500 an interval)", OPEN: "one below 500 steps an interval"}, 500,
           lambda: _constant("SLIDE_FLOOR")),
    Quoted("the raise of the first attempt's budget", "4 times",
           {EVT: "raises the first attempt's budget to 4 times its steps"}, 4, lambda: _constant("SLIDE_MARGIN")),
    Quoted("the paper's runs' costliest interval", "292",
           {EVT: "the paper's runs need at most 292 in an interval"}, 292, lambda: _least_first_budget("pi", 12.0),
           slow=True),
    Quoted("the 59 s run's CVODES steps at K_i = 500", "19584",
           {EVT: "59 s run takes 19584 steps (the 58 s run 19493)"}, 19584, lambda: _slide_steps(59.0)),
    Quoted("the 58 s run's CVODES steps at K_i = 500", "19493",
           {EVT: "59 s run takes 19584 steps (the 58 s run 19493)"}, 19493, lambda: _slide_steps(58.0)),
    Quoted("the sweep over K_i of 59 s runs", "1.4 s",
           {EVT: "--grid K_i=400,500,600 --duration 59 --workers 1` 1.4 s"},
           command="apfc sweep --controller adaptive --grid K_i=400,500,600 --duration 59 --workers 1"),
]
