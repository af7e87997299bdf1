"""The house keeps its shape: no file of apfc/ or derive/ over 400 lines (issue 33).

Issue 17 closed with every module of apfc/ and derive/ at most 400 lines; three issues
later apfc/bench.py had 530, derive/mechfile.py 518, apfc/analyze.py 776. Nothing held the
limit, so nothing noticed. These tests do: a file of apfc/ or derive/ over 400 lines fails,
named with its count, and is split by concern rather than let grow.

tests/ and tools/ have their own limit, 1000 lines: their files are lists of independent
cases (tests, each read by its name and docstring; mutants, one plausible bug each) that
grow by a few entries an issue, not one flow read top to bottom. Measured when the limit
was set (``wc -l tests/*.py tools/*.py``): the largest were tests/test_hostile_round3.py,
933 lines, and tools/mutate.py, 864 (its mutant list and the runner that plants them). The
limit holds them from growing far; one that reaches it is split by subject.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIMIT = 400  # apfc/ and derive/
LIMIT_TESTS_TOOLS = 1000  # tests/ and tools/: lists of cases (see the module's docstring)
# Files that are over and may stay so: none. (A file named here would need its reason.)
EXCEPTIONS: dict[str, str] = {}


def lines(path: Path) -> int:
    """The file's line count, as ``wc -l`` gives it for a file ending in a newline."""
    return len(path.read_text(encoding="utf-8").splitlines())


def over(folders, limit: int, skip=frozenset(), root: Path = ROOT) -> list[str]:
    """``"path: N lines"`` for every .py file under ``folders`` (relative to ``root``) with
    more than ``limit`` lines, largest first, ``skip`` left out."""
    found = []
    for folder in folders:
        for path in sorted((root / folder).rglob("*.py")):
            name = path.relative_to(root).as_posix()
            if name not in skip and (n := lines(path)) > limit:
                found.append((n, name))
    return [f"{name}: {n} lines" for n, name in sorted(found, reverse=True)]


def test_the_count_names_a_file_one_line_over_and_passes_one_at_the_limit(tmp_path):
    """The check itself: a file of 401 lines is named with its count, one of exactly 400 is
    not, and a file in a subfolder (a package: apfc/bench/) is seen. Catches a count off by
    one, a glob that misses packages, a message without the count."""
    (tmp_path / "pkg" / "sub").mkdir(parents=True)
    (tmp_path / "pkg" / "at.py").write_text("x = 1\n" * 400)
    (tmp_path / "pkg" / "sub" / "over.py").write_text("x = 1\n" * 401)
    assert over(["pkg"], LIMIT, root=tmp_path) == ["pkg/sub/over.py: 401 lines"]


def test_the_count_reads_the_files_of_the_house():
    """Not vacuous: the folders are found and their modules, packages' too, counted (a
    wrong ROOT or glob would find nothing over any limit)."""
    for name in ("apfc/plot.py", "apfc/bench/work_precision.py", "derive/mechfile.py", "tools/mutate.py"):
        assert lines(ROOT / name) > 50, name
    assert over(["apfc", "derive"], 50)


def test_no_file_of_apfc_or_derive_is_over_400_lines():
    """Every .py file of apfc/ and derive/ (packages included) has at most 400 lines.
    Catches a module grown past the limit, as apfc/bench.py (530) and derive/mechfile.py
    (518) had; the message names each file with its count."""
    big = over(["apfc", "derive"], LIMIT, skip=set(EXCEPTIONS))
    assert not big, f"files of apfc/ and derive/ over {LIMIT} lines (split each by concern): {', '.join(big)}"


def test_no_file_of_tests_or_tools_is_over_1000_lines():
    """Every .py file of tests/ and tools/ has at most 1000 lines (the module's docstring
    says why that limit). Catches a test file or the mutant list grown past it."""
    big = over(["tests", "tools"], LIMIT_TESTS_TOOLS)
    assert not big, f"tests/ and tools/ files over {LIMIT_TESTS_TOOLS} lines (split each by subject): {', '.join(big)}"
