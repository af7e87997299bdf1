"""The repository holds code, docs and generated modules, never run outputs.

A clone once carried an 86 MB temporary CSV of the atomic writer and the logs of a long
run, committed by accident. These tests read ``git ls-files`` and ``git check-ignore``:
they fail when such a file is tracked, and when ``.gitignore`` stops keeping the names the
project itself writes out of ``git add``.
"""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_BYTES = 1_000_000  # outside docs/ and generated/
# temporary files (the atomic writer's .<name>.<random>.tmp among them), editor and merge
# leftovers, run outputs and logs
STRAY = re.compile(r"(\.tmp$|\.tmp\.|~$|\.orig$|\.rej$|\.swp$|(^|/)\.[^/]*\.csv|\.csv$|\.parquet$"
                   r"|\.(log|out|err|rc|tty|pid)$|(^|/)nohup\.)")


def _git(*args) -> subprocess.CompletedProcess:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=False)


def tracked() -> list[str]:
    out = _git("ls-files", "-z")
    assert out.returncode == 0, out.stderr
    return [p for p in out.stdout.split("\0") if p]


def test_no_large_tracked_files():
    """No tracked file outside docs/ and generated/ exceeds 1 MB (a data file or a run's
    output committed by accident would)."""
    big = [(p, (ROOT / p).stat().st_size) for p in tracked()
           if not p.startswith(("docs/", "generated/")) and (ROOT / p).is_file()
           and (ROOT / p).stat().st_size > MAX_BYTES]
    assert not big, f"tracked files over {MAX_BYTES} bytes: {big}"


def test_no_stray_files_tracked():
    """No tracked file looks like a temporary file, a run output or a log."""
    stray = [p for p in tracked() if STRAY.search(p)]
    assert not stray, f"tracked files that look like temporary files or run outputs: {stray}"


@pytest.mark.parametrize("name", [
    ".run.csv.k2j4x8_q.tmp",          # apfc.files.atomic's temporary name for run.csv
    "sub/.map.events.csv.abcd1234.tmp",
    "run.csv", "study.parquet", "figure.png", "run.log", "longp.out", "longp.err", "longt.rc",
    "longt.tty", "nohup.out", "out/run.json", "examples/out/run.json", "out/gen/my_arm.py",
])
def test_outputs_are_ignored(name):
    """git ignores what runs write, so ``git add .`` cannot pick it up by accident."""
    out = _git("check-ignore", "-q", "--no-index", name)
    assert out.returncode == 0, f"{name} is not ignored by .gitignore"


def test_figures_in_docs_are_not_ignored():
    """The docs' figures under docs/ stay addable (the *.png rule has its exception)."""
    out = _git("check-ignore", "-q", "--no-index", "docs/new_figure.png")
    assert out.returncode == 1, "docs/*.png must not be ignored"


def test_atomic_writer_names_match_the_ignore_rule(tmp_path, monkeypatch):
    """The temporary name apfc.files.atomic really creates is one .gitignore covers."""
    import tempfile

    from apfc import files

    seen = []
    real = tempfile.mkstemp

    def spy(*args, **kwargs):
        fd, name = real(*args, **kwargs)
        seen.append(Path(name).name)
        return fd, name

    monkeypatch.setattr(files.tempfile, "mkstemp", spy)
    with files.atomic(tmp_path / "run.csv") as fh:
        fh.write("t\n")
    assert seen and STRAY.search(seen[0])
    out = _git("check-ignore", "-q", "--no-index", seen[0])
    assert out.returncode == 0, f"{seen[0]} is not ignored"


def test_the_license_pyproject_names_is_in_the_repository():
    """pyproject.toml says MIT; the LICENSE file that grants it is tracked and is the MIT
    licence (before: no LICENSE at all)."""
    import tomllib

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["license"]["text"]
    assert "LICENSE" in tracked()
    text = (ROOT / "LICENSE").read_text()
    assert declared == "MIT" and text.startswith("MIT License") and "Permission is hereby granted" in text


def test_the_readme_is_short_and_its_links_resolve():
    """The README is a front page (under 150 lines: the rest is in docs/) and every
    relative link in it names a file of the repository (mkdocs --strict checks the docs'
    own links; nothing else checks the README's, and a page renamed under docs/ would
    leave one dangling). Catches a moved page and a README grown back into a manual."""
    text = (ROOT / "README.md").read_text()
    assert text.count("\n") < 150
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [link for link in links if "://" not in link]
    assert local and all((ROOT / link).exists() for link in local), [x for x in local if not (ROOT / x).exists()]


def test_every_docs_page_is_in_the_sites_navigation():
    """Every Markdown page under docs/ is reachable from mkdocs.yml's nav (mkdocs only
    reports an omitted page, which --strict makes an error only with its validation
    setting: this holds the setting and the nav together)."""
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = sorted(str(p.relative_to(ROOT / "docs")) for p in (ROOT / "docs").rglob("*.md"))
    assert pages and all(p in nav for p in pages), [p for p in pages if p not in nav]
    assert "omitted_files: warn" in nav and "strict: true" in nav


def test_the_tutorials_mechanism_file_derives_and_runs(tmp_path):
    """The whole mechanism file docs/tutorials/own-mechanism.md shows (the one a newcomer
    copies) is read by the reader, derived and simulated, with the units it declares on
    the result: an example in the docs cannot rot unnoticed."""
    import subprocess
    import sys

    text = (ROOT / "docs" / "tutorials" / "own-mechanism.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, flags=re.DOTALL)
    assert len(blocks) == 1
    (tmp_path / "pressing_link.toml").write_text(blocks[0])
    res = subprocess.run([sys.executable, "-m", "apfc.cli", "derive", str(tmp_path / "pressing_link.toml"), "--out",
                          str(tmp_path)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    from apfc import Simulator, load

    model = load(str(tmp_path / "pressing_link.py"))
    assert model.x_units == ("m",) and model.parameter_units["k"] == "N/m"
    r = Simulator(model, "nonadaptive").run(3.0)
    assert r.status == "ok" and r.column_units()["x"] == "m"


def _prose(markdown: str) -> str:
    """``markdown`` without its fenced code blocks, code spans and HTML comments: the
    text Markdown reads as prose, where ``<name>`` would be taken for an HTML tag."""
    markdown = re.sub(r"```.*?```", "", markdown, flags=re.DOTALL)
    markdown = re.sub(r"<!--.*?-->", "", markdown, flags=re.DOTALL)
    return re.sub(r"(`+).+?\1", "", markdown, flags=re.DOTALL)


def _api_objects():
    """The objects docs/reference/api.md renders (``::: module.name``)."""
    import importlib

    names = re.findall(r"^::: (\S+)", (ROOT / "docs/reference/api.md").read_text(), flags=re.MULTILINE)
    out = []
    for name in names:
        module, _, attr = name.rpartition(".")
        try:
            out.append((name, getattr(importlib.import_module(module), attr)))
        except AttributeError:  # a module itself
            out.append((name, importlib.import_module(name)))
    return out


def test_no_placeholder_is_taken_for_an_html_tag():
    """A placeholder in prose (``<name>.py``) is read by Markdown as an HTML tag and
    vanishes from the page: the mechanism-file reference, generated from derive.mechfile_schema's
    SCHEMA by tools/docs_hooks.py, showed 'the generated module is .py'. No page's prose,
    no generated reference's and no docstring of the API page has a raw '<x' outside code.
    Catches a hook that stops escaping, and a placeholder typed bare in a page."""
    import importlib.util
    import inspect

    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "tools/docs_hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    texts = {"cli reference": hooks._cli(), "mechanism-file reference": hooks._mechanism_file()}
    pages = [ROOT / "README.md", *(ROOT / "docs").rglob("*.md")]
    texts.update({str(p.relative_to(ROOT)): p.read_text() for p in pages})
    for name, obj in _api_objects():
        members = [obj] + [m for _, m in inspect.getmembers(obj) if inspect.isfunction(m) or isinstance(m, property)]
        texts[name] = "\n".join(inspect.getdoc(m) or "" for m in members)
    bare = {name: re.findall(r"<[A-Za-z_][^>]*>", _prose(t)) for name, t in texts.items()}
    assert not {k: v for k, v in bare.items() if v}
    assert "the generated module is &lt;name&gt;.py" in texts["mechanism-file reference"]


def test_the_api_pages_defaults_are_the_signatures():
    """mkdocstrings renders a numpy entry naming several parameters ('rtol, atol : float')
    with the first one's default for each: the API page said atol's default was 1e-10
    (it is 1e-11). Such an entry is allowed only where the parameters' defaults agree.
    Catches two parameters of different defaults documented in one entry."""
    import inspect

    for name, obj in _api_objects():
        for member in [obj, getattr(obj, "__init__", None), *vars(obj).values()] if inspect.isclass(obj) else [obj]:
            if not callable(member):
                continue
            try:
                sig = inspect.signature(member)
            except (TypeError, ValueError):
                continue
            doc = inspect.getdoc(obj if member is getattr(obj, "__init__", None) else member) or ""
            for entry in re.findall(r"^(\w+(?:, \w+)+) : ", doc, flags=re.MULTILINE):
                params = [p.strip() for p in entry.split(",")]
                defaults = {repr(sig.parameters[p].default) for p in params if p in sig.parameters}
                assert len(defaults) <= 1, f"{name}: '{entry}' documented in one entry, defaults {defaults}"


def test_the_mutation_list_matches_the_code():
    """``tools/mutate.py --list`` validates every mutant (its snippet occurs exactly once
    in its file, the mutated file compiles, its test files exist) and exits 0. Catches the
    list gone stale as the code changed: seven snippets had (C2, E2, R3, S6, S10, A11,
    R22), and the tool then refused to run any mutant, --only included."""
    import sys

    res = subprocess.run([sys.executable, str(ROOT / "tools" / "mutate.py"), "--list"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.rstrip().endswith(" mutants"), res.stderr
