"""The import graph of apfc/ and derive/: arrows point one way.

Every import statement of every module counts, those inside functions too (a deferred
import is still a dependency). Package ``__init__`` files only re-export, and are left
out. Neither derive/ nor apfc/ has a circle: the default-gain rule is handed a function
that runs its nominal simulation, and the control step needs every gain given (the
layer above, apfc.simulate, fills the missing ones), so neither calls the Simulator back.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def graph(package: str) -> dict[str, set[str]]:
    """{module: modules of the same package it imports}, __init__ files left out."""
    files = {".".join(p.relative_to(ROOT).with_suffix("").parts): p for p in (ROOT / package).rglob("*.py")
             if p.name != "__init__.py"}
    edges = {}
    for name, path in files.items():
        out = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                out |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                out |= {f"{node.module}.{a.name}" for a in node.names} | {node.module}
        edges[name] = {m for m in out if m in files and m != name}
    return edges


def circles(edges: dict[str, set[str]]) -> set[frozenset]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), set()

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.add(frozenset(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return found


def test_the_graph_sees_deferred_imports():
    """The parser counts an import inside a function (apfc.study.runs imports
    apfc.scenario only there): without it the tests below would pass vacuously."""
    assert "apfc.scenario" in graph("apfc")["apfc.study.runs"]


def test_derive_has_no_import_circle():
    """No module of derive/ imports, directly or through others, one that imports it.
    Catches: a helper of the one-joint writer imported back by the n-joint writer."""
    assert circles(graph("derive")) == set()


def test_apfc_has_no_import_circle():
    """No module of apfc/ imports, directly or through others, one that imports it.
    Catches: the gain rule or the control step importing the Simulator back (as they
    did); the control step's benchmark kept beside the step."""
    assert circles(graph("apfc")) == set()
