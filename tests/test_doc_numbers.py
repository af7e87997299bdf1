"""The numbers the docs quote are the numbers the code gives (tests/doc_numbers.py holds
them: each number, the pages and texts it stands in, and how it is measured).

Two checks: every quoted text is on its page with its number in it (the docs and the
list agree: a page edited without the list, or the list without the page, fails), and
every measurable number measured now is the quoted one within a tolerance a real change
breaks (a count exactly, a time to its last quoted digit, a round-off-level error to its
order). A benchmark timing is only checked to be quoted beside the command that
re-measures it.
"""

import re

import pytest

from doc_numbers import NUMBERS, ROOT


def _flat(text: str) -> str:
    return re.sub(r"\s+", " ", text)


PAGES = {}


def _page(name: str) -> str:
    if name not in PAGES:
        PAGES[name] = _flat((ROOT / name).read_text())
    return PAGES[name]


def test_every_quoted_number_stands_in_its_texts_on_its_pages():
    """Each entry's texts are on their pages (whitespace collapsed: a wrapped line
    matches), each holds the number as quoted, and a timing's command is quoted on its
    page. Catches a number changed on a page and not in the list (or the reverse), and a
    timing left without the command that re-measures it."""
    missing = []
    for q in NUMBERS:
        assert q.measure is not None or q.command, f"{q.name}: neither measured nor a timing with its command"
        for page, text in q.where.items():
            if _flat(text) not in _page(page) or q.quoted not in text:
                missing.append((q.name, page, text))
        if q.command:
            missing += [(q.name, page, q.command) for page in q.where if _flat(q.command) not in _page(page)]
    assert not missing
    assert len({q.name for q in NUMBERS}) == len(NUMBERS)


@pytest.mark.parametrize("q", [pytest.param(q, id=q.name, marks=[pytest.mark.slow] if q.slow else [])
                               for q in NUMBERS if q.measure is not None])
def test_each_number_measured_now_is_the_quoted_one(q):
    """The number measured now (doc_numbers' function) is the quoted one within its
    tolerance. Catches a stale number in the docs: the two-link regressor quoted with 25
    columns (27), five built-ins (seven), 8037 thinned rows (8051), the PI torque of -1046
    N m (-4.9e5 by 12 s), the sensor runs' CVODES steps and the rule gains' final errors
    as they were before the solver's changes."""
    measured = q.measure()
    assert measured is not None and q.holds(measured), f"{q.name}: the docs say {q.quoted}, measured {measured!r}"
