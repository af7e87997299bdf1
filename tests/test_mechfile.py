"""Mechanism files: safe loading (nothing in a file runs), one-line errors naming the
file and field for bad mechanisms, energies, merging, and the derive/simulate commands."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import sympy as sp

from derive.mechanisms import FOLDER
from derive.mechfile import MechanismFileError, load

ROOT = Path(__file__).resolve().parent.parent
PAPER = (FOLDER / "single_link.toml").read_text()


def variant(tmp_path, old, new, name="m.toml"):
    """The paper's file with one piece of text replaced (the replacement must apply)."""
    assert old in PAPER, old
    path = tmp_path / name
    path.write_text(PAPER.replace(old, new, 1))
    return path


def one_line_error(path, *fragments):
    with pytest.raises(MechanismFileError) as exc:
        load(path)
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg, msg
    for f in fragments:
        assert f in msg, msg
    return msg


@pytest.mark.parametrize("payload, fragment", [
    ("__import__('os').system('touch {canary}')", "only calls of named functions"),
    ("open('{canary}', 'w').write('x')", "only calls of named functions"),
    ("open('{canary}', 'w')", "function 'open' is not allowed"),
    ("b.__class__", "Attribute is not allowed"),
    ("(lambda: __import__('os').system('touch {canary}'))()", "only calls of named functions"),
    ("[__import__('os').system('touch {canary}') for _ in [0]][0]", "Subscript is not allowed"),
    ("[__import__('os').system('touch {canary}') for _ in [0]]", "ListComp is not allowed"),
    ("b*xdot if delta else 0", "IfExp is not allowed"),
    ("exec('import os')", "function 'exec' is not allowed"),
    ("'{canary}'", "only numbers are allowed"),
    ("b*xdot + " + "1+" * 10_000 + "1", "characters long"),
    ("10**10**10", "exponent"),
])
def test_payloads_are_refused_and_never_run(tmp_path, payload, fragment):
    """Code in an expression field is refused with the field and column named, and does not
    run: the canary file it would create never appears."""
    canary = tmp_path / "canary"
    path = variant(tmp_path, 'C = "b*delta*xdot"', "C = '''" + payload.format(canary=canary) + "'''")
    one_line_error(path, "passive.C", fragment)
    assert not canary.exists()


def test_huge_expression_and_file(tmp_path):
    """A 10 MB expression is refused by field and position before the expression parser
    sees it; a file over 16 MB is refused before TOML parsing."""
    path = tmp_path / "big.toml"
    path.write_text(PAPER.replace('C = "b*delta*xdot"', 'C = "' + "x+" * 5_000_000 + 'x"'))
    one_line_error(path, "passive.C", "column 10001", "10000001 characters")
    path.write_text(PAPER + "#" * 17_000_000)
    one_line_error(path, "bytes")


@pytest.mark.parametrize("old, new, fragments", [
    ('G = "k*delta*(x + L_m - L_r)"', 'G = "k*delta*(x + L_m - L_r) + zeta*x"',
     ["passive.G", "'zeta' is not a declared symbol"]),
    ('x = "r*sin(q)"\n', '', ["kinematics.x", "missing field"]),
    ('[robot]\nH = "d"', '[robot]\nHH = "d"', ["robot.HH", "unknown field", "did you mean 'H'?"]),
    ('x = "r*sin(q)"', 'x = "r"', ["kinematics.x: J = dx/dq is identically zero"]),
    ('q_range = [-1.5, 1.5]', 'q_range = [0.0, 2.0]', ["kinematics.x", "not monotonic", "changes sign"]),
    ('q_range = [-1.5, 1.5]', 'q_range = [-1.5, 1.5707963267948966]', ["kinematics.x", "vanishes"]),
    ('x = "r*sin(q)"', 'x = "r*q**3"', ["kinematics.x", "vanishes"]),
    ('[robot]\nH = "d"', '[robot]\nH = "d - 25"', ["robot.H", "inertia must be positive"]),
    ('[passive]\nH = "m"', '[passive]\nH = "-m"', ["passive.H", "inertia must be positive"]),
    ('guard = "x > L_r - L_m"', 'guard = "x - L_r + L_m"', ["switch[0].guard", "must be one comparison"]),
    ('guard = "x > L_r - L_m"', 'guard = "x == L_r"', ["switch[0].guard"]),
    ('x = "r*sin(q)"', 'x = "L_r*sin(q)"', ["kinematics.x: uses L_r", "does not know"]),
    ('d = 20.0\n', '', ["defaults.d", "missing field"]),
    ('"d/m" = 10.0', '"d/mass" = 10.0', []),  # caught at derive time, see below
])
def test_bad_mechanisms_get_one_line(tmp_path, old, new, fragments):
    """Each kind of bad mechanism gets a one-line error naming the file and the field."""
    path = variant(tmp_path, old, new)
    if not fragments:
        from derive.codegen import derive

        with pytest.raises(ValueError, match=r"gamma.'d/mass': not a parameter group; did you mean 'd/m'\? "
                                             r"the groups are d/m, d, "):
            derive(load(path))
        return
    one_line_error(path, *fragments)


def test_not_linear_in_parameters_names_the_term(tmp_path):
    """An unknown inside a nonlinear function (spring k sin(w x) with w unknown) cannot be
    written as Phi . theta*: refused, naming the offending term."""
    from derive.codegen import derive
    from derive.regressor import NotLinearInParameters

    path = variant(tmp_path, 'unknown = ["d", "m_r", "m", "b", "k", "L_m", "L_r"]',
                   'unknown = ["d", "m_r", "m", "b", "k", "L_m", "L_r", "w"]')
    path.write_text(path.read_text().replace('G = "k*delta*(x + L_m - L_r)"', 'G = "k*delta*sin(w*x)"')
                    .replace("L_r = 1.1\n", "L_r = 1.1\nw = 2.0\n"))
    with pytest.raises(NotLinearInParameters, match=r"m.toml: passive.G: .*sin\(r\*w\*sin\(q\)\)"):
        derive(load(path))


def test_fractional_power_of_a_possibly_negative_base_suggests_max(tmp_path):
    """(x - L)**1.5 is complex where x < L: refused by field, suggesting max(x - L, 0);
    max(...)**1.5 is accepted."""
    path = variant(tmp_path, 'G = "k*delta*(x + L_m - L_r)"', 'G = "k*delta*(x + L_m - L_r)**1.5"')
    one_line_error(path, "passive.G", "fractional power of", "write max(")
    path = variant(tmp_path, 'G = "k*delta*(x + L_m - L_r)"', 'G = "k*delta*max(x + L_m - L_r, 0)**1.5"')
    assert load(path).name == "single_link"


def test_multi_file_derive_names_each_bad_file_and_derives_the_rest(tmp_path):
    """Three files, two bad: each bad one gets its own line naming it and its field, the
    good one is still written, and the command exits 2."""
    bad1 = variant(tmp_path, 'C = "b*delta*xdot"', 'C = "b*delta*xdot.real"', name="bad1.toml")
    bad2 = variant(tmp_path, 'x = "r*sin(q)"', 'x = "r*sin(q) + nosuch"', name="bad2.toml")
    good = variant(tmp_path, 'name = "single_link"', 'name = "good_link"', name="good.toml")
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "derive", str(bad1), str(good), str(bad2),
                          "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert res.returncode == 2
    errors = [line for line in res.stderr.splitlines() if "error:" in line]
    assert len(errors) == 2 and "bad1.toml: passive.C" in errors[0] and "bad2.toml: kinematics.x" in errors[1]
    assert (tmp_path / "good_link.py").is_file() and "Traceback" not in res.stderr


def test_generated_header_names_the_command_that_regenerates_it(tmp_path):
    """A user's module says how to regenerate it (its own file and folder), the built-ins
    'apfc derive' (which rebuilds generated/)."""
    path = variant(tmp_path, 'name = "single_link"', 'name = "mine"')
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "derive", str(path), "--out", str(tmp_path / "gen")],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    header = (tmp_path / "gen" / "mine.py").read_text().splitlines()[:5]
    assert f"# Regenerate with: apfc derive {path} --out {tmp_path / 'gen'}" in header
    assert "# Regenerate with: apfc derive" in (ROOT / "generated" / "single_link.py").read_text().splitlines()[:5]


def test_energies_give_the_same_model(tmp_path):
    """The slotted lever's passive side written as energies (Lagrange) equals the same
    written as H, C, G: I_p, b_p xdot, k_p x."""
    text = (FOLDER / "slotted_lever.toml").read_text()
    direct = text.replace('kinetic = "I_p*xdot**2/2"\npotential = "k_p*x**2/2"\ndissipation = "b_p*xdot**2/2"',
                          'H = "I_p"\nC = "b_p*xdot"\nG = "k_p*x"')
    assert direct != text
    (tmp_path / "a.toml").write_text(text)
    (tmp_path / "b.toml").write_text(direct)
    a, b = load(tmp_path / "a.toml"), load(tmp_path / "b.toml")
    for f in ("Hp_star", "Cp_star", "Gp_star", "H", "C", "G"):
        assert sp.simplify(getattr(a, f) - getattr(b, f)) == 0, f


def test_kinetic_energy_must_be_quadratic(tmp_path):
    """Kinetic energy must be (1/2) H(q) qdot^2; anything else is refused by field."""
    path = variant(tmp_path, '[robot]\nH = "d"\nC = "0"\nG = "-m_r*g*r*sin(q)/2"',
                   '[robot]\nkinetic = "d*qdot**4"')
    one_line_error(path, "robot.kinetic", "kinetic energy must be")


def test_linearly_dependent_columns_are_merged(tmp_path):
    """Gravity written as a1 sin^2 q + a2 cos^2 q + a3 gives three columns of rank two
    (sin^2 + cos^2 = 1): merged into two groups (derive verifies (3.7) for them)."""
    from derive.codegen import derive

    path = variant(tmp_path, 'unknown = ["d", "m_r", "m", "b", "k", "L_m", "L_r"]',
                   'unknown = ["d", "m_r", "m", "b", "k", "L_m", "L_r", "a1", "a2", "a3"]')
    path.write_text(path.read_text().replace('G = "-m_r*g*r*sin(q)/2"', 'G = "a1*sin(q)**2 + a2*cos(q)**2 + a3"')
                    .replace("L_r = 1.1\n", "L_r = 1.1\na1 = 1.0\na2 = 2.0\na3 = 3.0\n"))
    text = path.read_text()
    path.write_text(text[:text.index("[gamma]")])
    reg = derive(load(path)).regressor
    groups = [t for t in reg.theta if t.free_symbols & set(sp.symbols("a1 a2 a3", positive=True))]
    assert len(groups) == 2  # three parameters, two identifiable combinations
    print(reg.names)


def test_derive_a_file_then_simulate_it(tmp_path):
    """`apfc derive FILE --out DIR` writes DIR/<name>.py with the usual header, and
    `apfc simulate --model DIR/<name>.py` runs it."""
    src = variant(tmp_path, 'name = "single_link"', 'name = "my_link"', "my_link.toml")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "derive", str(src), "--out", str(tmp_path / "gen")],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    gen = tmp_path / "gen" / "my_link.py"
    head = gen.read_text().splitlines()[:3]
    assert str(src) in head[0] and "Do NOT modify" in head[0] and "sha256" in head[1]
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "derive", str(src), "--out", str(tmp_path / "gen"),
                          "--check"], capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "simulate", "--model", str(gen), "--controller",
                          "adaptive", "--duration", "3", "--out", str(tmp_path / "run.csv"), "--plot"],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "run.events.csv").read_text().startswith("t,kind,switch")
    for kind in ("force", "motion", "torque", "parameters"):
        assert (tmp_path / f"run.{kind}.png").stat().st_size > 10_000


def test_derive_cli_bad_file_is_one_line(tmp_path):
    """A bad file through the command line: exit 2, one line, no traceback."""
    path = variant(tmp_path, 'C = "b*delta*xdot"', 'C = "b*delta*xdot.real"')
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "derive", str(path), "--out", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "passive.C" in res.stderr and "Traceback" not in res.stderr


def test_a_start_table_in_a_one_joint_file_is_refused_not_ignored(tmp_path):
    """[start] is the n-joint form's default scenario; a one-joint file that gave one had
    it accepted and silently ignored (its q0 never used). Found writing the generated
    mechanism-file reference: now one line saying where q0 and F_d go instead."""
    path = tmp_path / "m.toml"
    path.write_text(PAPER + "\n[start]\nq0 = 0.5\n")
    one_line_error(path, "start: a table of the [coordinates] form (n joints) only")


def test_every_table_and_key_the_reader_accepts_has_its_reference_text():
    """The mechanism-file reference in the docs is generated from derive.mechfile_schema's
    TABLES and SCHEMA, which the reader also checks keys against: every table has a
    description and every key of a keyed table one (a key added to the reader without its
    text fails here, so the reference cannot fall behind the format)."""
    from derive.mechfile_schema import SCHEMA, TABLES

    assert set(TABLES) == set(SCHEMA) and all(TABLES.values())
    for table, keys in SCHEMA.items():
        assert keys is None or (isinstance(keys, dict) and keys and all(
            isinstance(v, str) and len(v) > 10 for v in keys.values())), table


def test_units_are_declared_defaulted_and_checked(tmp_path):
    """[kinematics].x_unit and [parameters].units reach the model (and from it every figure
    and run record); without x_unit, x has q's unit where x = +-q + const and none
    otherwise; a unit that could break a figure label ('$' starts mathematics there) or a
    units entry for an undeclared parameter is one line. Catches a declared unit lost on
    the way, and a unit guessed where J says nothing."""
    assert load(FOLDER / "single_link.toml").x_units == ("m",)
    assert load(FOLDER / "single_link.toml").parameter_units["k"] == "N/m"
    assert load(variant(tmp_path, 'x_unit = "m"\n', "")).x_units == ("",)  # r sin q: J says nothing
    same = variant(tmp_path, 'x = "r*sin(q)"\nq_range = [-1.5, 1.5]\nx_unit = "m"\n',
                   'x = "L_x - q"\nq_range = [-1.5, 1.5]\n', "same.toml")
    same.write_text(same.read_text().replace('known = ["r", "g"]', 'known = ["r", "g", "L_x"]')
                    .replace("[defaults]\n", "[defaults]\nL_x = 1.0\n"))
    assert load(same).x_units == ("rad",)  # x = L_x - q: q's unit
    one_line_error(variant(tmp_path, 'x_unit = "m"', 'x_unit = "$m$"'), "kinematics.x_unit", "is not a unit")
    one_line_error(variant(tmp_path, 'L_r = "m" }', 'L_rr = "m" }'), "parameters.units.L_rr",
                   "not a declared parameter; did you mean 'L_r'?")
