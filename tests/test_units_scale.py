"""One mechanism in metres and in micrometres: the same verdicts, gains and derivation.

tests/data/units_scale/ holds the files of a report (issue 32, 3d): a prismatic robot
pushing a mass onto a contact, once in metres (lin_m, hc15_m) and once with x_unit = "um",
q_range and defaults in micrometres (lin_um, hc15_um). A run or a derivation must not
depend on the unit the file is written in: the divergence watch takes its rate scale from
the model (the decade of its q_range), and derive draws its numeric points where the
model works (q in its q_range) with tolerances relative to the columns' sizes.
"""

from pathlib import Path

import numpy as np
import pytest

from apfc import Simulator, load
from apfc.simulate import default_gains

DATA = Path(__file__).resolve().parent / "data" / "units_scale"
UM = 1e6  # micrometres per metre


def derived(tmp_path, name, text=None):
    """The generated model of tests/data/units_scale/<name>.toml (or of ``text``)."""
    from derive.codegen import write
    from derive.mechfile import load as load_file

    path = tmp_path / f"{name}.toml"
    path.write_text((DATA / f"{name}.toml").read_text() if text is None else text)
    (module,) = write([load_file(path)], tmp_path / "gen")
    return load(str(module))


def in_micrometres() -> str:
    """lin_m.toml with its lengths in micrometres and every parameter converted with them
    (forces stay in N: M, m in N s^2/um, b_r in N s/um, k in N/um, b in N s/um^2), so
    that it is the same physics as lin_m, term by term; no [gamma] (the rule sets it)."""
    text = (DATA / "lin_m.toml").read_text()
    text = text[:text.index("[gamma]")].replace('name = "lin_m"', 'name = "lin_same_um"')
    for old, new in (('x_unit = "m"', 'x_unit = "um"'), ("q_range = [-2.0, 2.0]", "q_range = [-2e6, 2e6]"),
                     ("L = 0.5", "L = 5e5"), ("M = 2.0", "M = 2e-6"), ("b_r = 1.0", "b_r = 1e-6"),
                     ("m = 1.0", "m = 1e-6"), ("k = 2000.0", "k = 2e-3"), ("b = 2000.0", "b = 2e-9")):
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """(lin_m, the same mechanism in micrometres) as generated models."""
    folder = tmp_path_factory.mktemp("units")
    return derived(folder, "lin_m"), derived(folder, "lin_same_um", in_micrometres())


def test_the_same_run_in_micrometres_is_the_same_run(pair):
    """The non-adaptive law on lin_m and on the same mechanism in micrometres, 40 s from
    rest: both finish (status ok), with the same contacts at the same times (1e-6 s), the
    same force (1e-6 N) and positions 1e6 times larger. Catches the divergence watch's
    fixed rate scale of 1 (rad/s or m/s whatever the unit): the run in micrometres was
    stopped as 'diverged at t=0.707 s: qdot = 1.41e+06' when the mass moved at 1.4 m/s."""
    m, um = (Simulator(model, "nonadaptive").run(40.0, progress=False) for model in pair)
    assert m.status == um.status == "ok"
    assert [e.kind for e in m.events] == [e.kind for e in um.events] and len(m.events) >= 10
    assert max(abs(a.t - b.t) for a, b in zip(m.events, um.events, strict=True)) < 1e-6
    assert np.max(np.abs(m.F - um.F)) < 1e-6 and np.max(np.abs(UM * m.x - um.x)) < 1e-6 * UM * np.max(np.abs(m.x))


def test_default_gains_in_micrometres_are_the_same_gains_in_its_units(pair):
    """default_gains (apfc.gains' rule over a nominal run) on both: every group gets a
    gain, and each is the metre file's gain times (theta*_um / theta*_m)^2 (theta* Psi is a
    force: Psi scales as 1/theta*, and the rule's Gamma as theta*/Psi), to 1e-6. Catches
    the nominal run of the micrometre file stopped as diverged, so that it had no default
    gains ('give --gamma for every group')."""
    m, um = pair
    g_m, g_um = default_gains(m), default_gains(um)
    assert list(g_m) == list(g_um) == list(m.theta_names)
    for name, th_m, th_um in zip(m.theta_names, *(np.abs(np.array(x.theta(x.params(), [1.0])).ravel())
                                                  for x in pair), strict=True):
        assert g_um[name] == pytest.approx(g_m[name] * (th_um / th_m) ** 2, rel=1e-6), name


def test_the_reported_micrometre_file_runs_and_gets_default_gains(tmp_path):
    """lin_um.toml as it was reported (its damping b not converted with the lengths: a
    stiffer contact damping, not the same physics as lin_m): the non-adaptive run and
    the nominal run of the default gains finish, where both stopped as 'diverged at
    t=0.707107 s: qdot = 1.41e+06, more than 1e+06 times its scale 1'."""
    model = derived(tmp_path, "lin_um")
    r = Simulator(model, "nonadaptive").run(40.0, progress=False)
    assert r.status == "ok" and len(r.events) >= 1
    assert set(default_gains(model)) == set(model.theta_names)


def test_the_watch_takes_the_decade_of_the_operating_range(pair):
    """The rate scale of the watch is the decade of q_range's half-width: 1 m/s for lin_m
    (and for every built-in but the URDF arm, whose watch is as it was; the arm's prismatic
    slide of 0.25 m gets 0.1 m/s), 1e6 um/s for the same file in micrometres; a model with
    no q_range keeps 1."""
    from apfc.closed_loop import build
    from apfc.controllers import NonAdaptive
    from apfc.model import builtin_models
    from apfc.watch import rate_scales

    m, um = pair
    assert rate_scales(m) == [1.0] and rate_scales(um) == [UM]
    for name in builtin_models():
        model = load(name)
        assert rate_scales(model) == ([1.0, 1.0, 0.1] if name == "arm_press" else [1.0] * model.n), name
    assert build(m, NonAdaptive()) is not None


def hunt_crossley_in(metres_per_unit: float) -> str:
    """hc15_m.toml in a length unit of ``metres_per_unit`` m, every default converted
    with it (forces in N: x, L and q_range / unit; M, m, b_r * unit; k * unit^1.5; b *
    unit^2.5): the same physics."""
    u = metres_per_unit
    text = (DATA / "hc15_m.toml").read_text()
    name = f"hc15_{u:.0e}".replace("-", "m").replace("+", "")
    text = text[:text.index("[gamma]")].replace('name = "hc15_m"', f'name = "{name}"')
    for old, new in (('x_unit = "m"', f'x_unit = "{u:g} m"'),
                     ("q_range = [-2.0, 2.0]", f"q_range = [{-2 / u!r}, {2 / u!r}]"),
                     ("L = 0.5", f"L = {0.5 / u!r}"), ("M = 2.0", f"M = {2 * u!r}"), ("b_r = 1.0", f"b_r = {u!r}"),
                     ("m = 1.0", f"m = {u!r}"), ("k = 2000.0", f"k = {2000 * u ** 1.5!r}"),
                     ("b = 2000.0", f"b = {2000 * u ** 2.5!r}")):
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


@pytest.mark.parametrize("name, unit", [("hc15_um", None), ("nm", 1e-9), ("km", 1e3), ("Gm", 1e9)])
def test_hunt_crossley_derives_whatever_the_unit_of_its_defaults(tmp_path, name, unit):
    """The Hunt-Crossley contact (spring k pen^1.5, damping b pen^1.5 x') derives with its
    defaults in micrometres (the reported file) and in nanometres, kilometres and
    gigametres, to the regressor of its file in metres: the same groups, the same
    columns. Catches derive's numeric points drawn at q in [-1.2, 1.2] whatever the file's
    scale (with the wall at L = 5e5 um no point touched it, the column
    -qdot*Max(0, -L + a*q)**n was zero at every point, and derive refused it as
    'numerically a combination of others but the combination could not be proved'), and
    its least squares judged against absolute floors (max(1, |column|): in gigametres
    every column is below 1e-9 and was called a combination of the others)."""
    from derive.codegen import derive
    from derive.mechfile import load as load_file

    regs = []
    for each, text in (("hc15_m", None), (name, None if unit is None else hunt_crossley_in(unit))):
        path = tmp_path / f"{each}.toml"
        path.write_text((DATA / f"{each}.toml").read_text() if text is None else text)
        regs.append(derive(load_file(path)).regressor)
    assert regs[1].names == regs[0].names
    assert regs[1].Phi == regs[0].Phi


def test_a_column_zero_at_every_point_names_the_range_to_give(tmp_path):
    """hc15_um.toml without its q_range: points are drawn at q in [-1.2, 1.2] um, where
    the contact column is zero; derive refuses in one line that says so and names
    kinematics.q_range, not 'a combination ... could not be proved' (which pointed at
    nothing the user could change)."""
    from derive.codegen import derive
    from derive.mechfile import load as load_file
    from derive.regressor import NotLinearInParameters

    text = (DATA / "hc15_um.toml").read_text()
    assert "q_range = [-2000000.0, 2000000.0]\n" in text
    path = tmp_path / "hc15_um.toml"
    path.write_text(text.replace("q_range = [-2000000.0, 2000000.0]\n", ""))
    with pytest.raises(NotLinearInParameters) as err:
        derive(load_file(path))
    msg = str(err.value)
    assert "\n" not in msg and "vanishes at every random point" in msg and "kinematics.q_range" in msg, msg
