"""The derive step: freshness, determinism, refusals, and the import boundaries."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import sympy as sp

from derive.codegen import GENERATED, _strip_versions, check, derive as derive_mech, render
from derive.mechanism import Mechanism, q, x
from derive.mechanisms import builtin
from derive.regressor import NotLinearInParameters

ROOT = Path(__file__).resolve().parent.parent


def run_py(code: str, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT, env={**os.environ, **(env or {})}, timeout=300)


def test_generated_is_fresh():
    """generated/ is exactly what `apfc derive` writes now (versions line aside)."""
    diff = check(builtin().values())
    assert diff == "", "generated/ is stale; run `apfc derive`\n" + diff


def test_check_detects_a_stale_file(tmp_path):
    """The freshness check can fail: a hand edit shows up as a unified diff."""
    mech = builtin()["single_link"]
    stale = render(derive_mech(mech)).replace("-qdot,", "qdot,")
    (tmp_path / "single_link.py").write_text(stale)
    diff = check([mech], tmp_path)
    assert "\n-        qdot,\n" in diff and "\n+        -qdot,\n" in diff


def test_check_reports_a_changed_source_and_a_missing_module(tmp_path):
    """Freshness covers the header too: a mechanism file whose bytes changed (a comment:
    same physics) changes the recorded SHA-256 and is reported; a deleted module is
    reported as missing; the untouched ones are fresh."""
    import dataclasses
    import shutil

    out = tmp_path / "gen"
    shutil.copytree(GENERATED, out)
    mechs = {n: m for n, m in builtin().items() if n in ("single_link", "cubic_spring")}
    assert check(mechs.values(), out) == ""
    edited = dataclasses.replace(mechs["single_link"], source_sha256="0" * 64)
    diff = check([edited], out)
    assert "-# source sha256: " in diff and "+# source sha256: " + "0" * 64 in diff
    (out / "cubic_spring.py").unlink()
    diff = check(mechs.values(), out)
    assert f"{out / 'cubic_spring.py'}" in diff and "regenerated/cubic_spring.py" in diff
    assert "single_link.py" not in diff


def test_derive_refuses_a_perturbed_regressor_column(monkeypatch):
    """The last check before writing: a regressor whose first column is off by 0.1 %
    (as a bug in the grouping or merging would make it) is refused, not written."""
    import dataclasses

    from derive import codegen

    real = codegen.extract

    def perturbed(mech, js):
        reg = real(mech, js)
        return dataclasses.replace(reg, Phi=(reg.Phi[0] * sp.Rational(1001, 1000),) + reg.Phi[1:])

    monkeypatch.setattr(codegen, "extract", perturbed)
    with pytest.raises(RuntimeError, match=r"\(3.7\)"):
        derive_mech(builtin()["single_link"])


def test_derive_refuses_a_wrong_plant_solution(monkeypatch):
    """A plant whose q'' is off by 0.1 % does not satisfy the robot's equation: refused."""
    import dataclasses

    from derive import codegen

    real = codegen.plant
    monkeypatch.setattr(codegen, "plant", lambda js: dataclasses.replace(real(js), qddot=real(js).qddot * 1.001))
    with pytest.raises(RuntimeError, match="plant solution does not satisfy the robot's equation"):
        derive_mech(builtin()["single_link"])


def test_cli_check_reports_fix_command(tmp_path):
    """`apfc derive --check` exits 1 on a stale folder and names the fix command."""
    from derive.cli import main

    assert main(["--check"]) == 0
    (tmp_path / "single_link.py").write_text("# stale\n")
    out = subprocess.run([sys.executable, "-m", "derive", "--check", "--out", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 1
    assert "apfc derive" in out.stderr and "+++" in out.stdout


def test_output_is_byte_identical_across_hash_seeds():
    """Determinism: two fresh processes with different PYTHONHASHSEED emit the same bytes
    for every built-in mechanism, and those are the checked-in files."""
    code = ("import sys; from derive.codegen import render, derive; from derive.mechanisms import builtin;"
            "sys.stdout.write(''.join(render(derive(m)) for m in builtin().values()))")
    a = run_py(code, {"PYTHONHASHSEED": "1"})
    b = run_py(code, {"PYTHONHASHSEED": "12345"})
    assert a.returncode == 0, a.stderr
    assert a.stdout == b.stdout
    checked_in = "".join((GENERATED / f"{n}.py").read_text() for n in builtin())
    # the versions line records this machine's SymPy/CasADi and is informational
    assert _strip_versions(a.stdout) == _strip_versions(checked_in)


def test_derive_never_imports_casadi_or_apfc():
    """derive/ is pure SymPy: deriving and rendering loads neither casadi nor apfc."""
    out = run_py("import sys; from derive.codegen import render, derive; from derive.mechanisms import builtin;"
                 "render(derive(builtin()['single_link']));"
                 "print(sorted(m for m in sys.modules if m.split('.')[0] in ('casadi', 'apfc')))")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_apfc_never_imports_sympy():
    """A user who only simulates needs no SymPy: a full simulation leaves it unloaded."""
    out = run_py("import sys, apfc; apfc.simulate('adaptive', 1.0);"
                 "print('sympy' in sys.modules)")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def _toy(**changes):
    """A small valid mechanism: a prismatic robot of mass M (x = c q) pushing a mass m on
    a spring k, with fields replaced."""
    M, m, k, c = sp.symbols("M m k c", positive=True)
    fields = dict(name="toy", known=(c,), unknown=(M, m, k), H=M, C=sp.Integer(0), G=sp.Integer(0),
                  x_of_q=c * q, Hp_star=m, Cp_star=sp.Integer(0), Gp_star=k * x,
                  defaults={"M": 2.0, "m": 1.0, "k": 3.0, "c": 1.5})
    fields.update(changes)
    return Mechanism(**fields)


def test_toy_mechanism_derives():
    """A second, hand-checkable mechanism: (3.7) is M/(m c) (F - k c q), so theta* is
    {M/m, M k/m} with columns F/c and -q."""
    reg = derive_mech(_toy()).regressor
    got = dict(zip(reg.names, reg.Phi, strict=True))
    assert set(got) == {"M/m", "M*k/m"}
    F, c = sp.Symbol("F", real=True), sp.Symbol("c", positive=True)
    assert sp.simplify(got["M/m"] - F / c) == 0 and sp.simplify(got["M*k/m"] + q) == 0


def test_refuses_a_term_without_unknowns():
    """A term of (3.7) made only of known quantities belongs to no parameter group:
    refused with a message, not silently dropped."""
    m = sp.Symbol("m", positive=True)
    with pytest.raises(NotLinearInParameters, match="holds no unknown parameter"):
        derive_mech(_toy(H=m))


def test_refuses_unknown_inside_a_function():
    """An unknown inside sin() cannot be a linear parameter: refused, naming the term."""
    k = sp.Symbol("k", positive=True)
    mech = _toy(Gp_star=sp.sin(k * x))
    with pytest.raises(NotLinearInParameters, match=r"sin\(c\*k\*q\)"):
        derive_mech(mech)


def test_refuses_undeclared_symbol():
    """A symbol that is neither a parameter nor a coordinate is named in the error."""
    zeta = sp.Symbol("zeta")
    with pytest.raises(ValueError, match=r"Gp_star uses undeclared symbol.*zeta"):
        derive_mech(_toy(Gp_star=zeta * x))


def test_refuses_reserved_names_and_zero_jacobian():
    """Names the generated code uses itself, and a constant x(q), are refused."""
    J = sp.Symbol("J", positive=True)
    with pytest.raises(ValueError, match="reserved"):
        derive_mech(_toy(known=(J,), x_of_q=J * q, defaults={"m": 1.0, "k": 2.0, "J": 1.0}))
    c = sp.Symbol("c", positive=True)
    with pytest.raises(ValueError, match="identically zero"):
        derive_mech(_toy(x_of_q=c))


def test_printer_piecewise_and_refusal():
    """Piecewise prints as if_else and evaluates correctly; an unsupported function is
    refused at derive time rather than failing at import."""
    import casadi as ca

    from derive.printer import casadi_code

    a = sp.Symbol("a")
    code = casadi_code(sp.Piecewise((a**2, a > 1), (-a, True)))
    sym = ca.SX.sym("a")
    f = ca.Function("f", [sym], [eval(code, {"ca": ca, "a": sym})])  # noqa: S307 - the printer's own output
    assert float(f(2.0)) == 4.0 and float(f(0.5)) == -0.5
    with pytest.raises(ValueError, match="no CasADi counterpart"):
        casadi_code(sp.besselj(0, a))


@pytest.mark.parametrize("expr,zero", [
    ("sin(q)**2 + cos(q)**2 - 1", True),                     # needs sin^2 + cos^2 = 1: the numeric test
    ("sqrt(q + 2)**2*sin(q)**2 + (q + 2)*cos(q)**2 - q - 2", True),
    ("sin(q)**2 + cos(q)**2 - 1 - 10**-30", False),            # off by 1e-30 of terms of size 1
])
def test_the_zero_test_decides_at_fifty_digits(expr, zero):
    """derive's zero test where the rational test cannot decide: a trigonometric or root
    identity is zero to 1e-35 of its terms (evaluated by mpmath with 50 digits and guard
    digits), and an expression off by 1e-30 of its terms is not. Catches: the terms
    evaluated in doubles (then 1e-16 of noise: the identities would be refused) or without
    guard digits, and a fast path that disagrees with SymPy's evalf."""
    import derive.zero as zero_test

    e = sp.sympify(expr, locals={"q": q})
    assert zero_test.is_zero(e) is zero
    point = {q: sp.Float("0.73", 50)}
    fast = zero_test._size_at(e, point, 50)
    terms = sp.Add.make_args(sp.expand(e, deep=False))
    slow = [t.evalf(50, subs=point) for t in terms]
    assert abs(fast[0] - float(abs(sp.Add(*slow).evalf(50)))) <= 1e-45 + 1e-12 * fast[0]
    assert fast[1] == pytest.approx(float(sum(abs(complex(v)) for v in slow)), rel=1e-12)


STEPS = ("kinematics", "passive model", "regressor", "identity check", "printing")


def _derive_progress(files, cwd, *flags, tty=False):
    """`python -m derive FILES --out gen FLAGS` in ``cwd`` (made): (exit status, stderr),
    stderr a terminal (a pseudo-terminal) when ``tty``."""
    import pty

    cwd.mkdir()
    cmd = [sys.executable, "-m", "derive", *map(str, files), "--out", "gen", *flags]
    if not tty:
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=300)
        return res.returncode, res.stderr
    master, slave = pty.openpty()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=slave, cwd=cwd)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # the child closed its end
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    return proc.wait(timeout=300), b"".join(chunks).decode().replace("\r\n", "\n")


def test_derive_names_its_long_steps_on_stderr_and_writes_the_same_bytes(tmp_path):
    """`apfc derive` of a several-joint mechanism takes seconds to a minute and said
    nothing while it worked: it names each step (kinematics, passive model, regressor,
    identity check, printing) of each mechanism on stderr, with the time so far, on a
    terminal by default and anywhere with --progress; without either, stderr stays
    empty. The modules written are byte-identical with and without the lines. Catches
    the lines missing, out of order, on stdout, or changing what is written."""
    files = [ROOT / "derive/mechanisms/single_link.toml", ROOT / "derive/mechanisms/planar_two_link.toml"]
    status, quiet = _derive_progress(files, tmp_path / "quiet")
    assert status == 0 and quiet == ""
    status, loud = _derive_progress(files, tmp_path / "loud", "--progress")
    assert status == 0, loud
    for name in ("single_link", "planar_two_link"):
        lines = [line for line in loud.splitlines() if line.startswith(f"apfc derive: {name}: ")]
        assert [line.split(": ")[2].split(" (")[0] for line in lines] == list(STEPS), loud
    for f in ("single_link.py", "planar_two_link.py"):
        assert (tmp_path / "quiet/gen" / f).read_bytes() == (tmp_path / "loud/gen" / f).read_bytes()
    status, tty = _derive_progress(files[:1], tmp_path / "tty", tty=True)
    assert status == 0 and "apfc derive: single_link: identity check (" in tty, tty
