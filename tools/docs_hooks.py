"""MkDocs hooks: the reference pages generated from the code they describe.

A page holding ``<!-- generated: cli -->`` gets the help of every command, rendered from
the parsers themselves (``apfc.cli.commands.parser``, ``derive.cli.parser``); one holding
``<!-- generated: mechanism-file -->`` gets the mechanism-file reference from
``derive.mechfile_schema.TABLES`` and ``SCHEMA`` (which the reader checks files against) and the
built-in files as examples. Nothing is copied by hand, so nothing drifts.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _cli() -> str:
    from apfc.cli.commands import parser as apfc_parser
    from derive.cli import parser as derive_parser

    os.environ["COLUMNS"] = "100"  # argparse wraps to it: the page is the same on every machine
    ap = apfc_parser()
    subs = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    out = ["Every command and flag, as `--help` prints it (this page is generated from the parsers).", "",
           "```text", ap.format_help().rstrip(), "```", ""]
    for name, sub in subs.choices.items():
        helptext = (derive_parser() if name == "derive" else sub).format_help().rstrip()
        out += [f"## apfc {name}", "", "```text", helptext, "```", ""]
    return "\n".join(out)


def _text(prose: str) -> str:
    """``prose`` safe as Markdown text: its ``<`` and ``>`` as entities, so that a
    placeholder such as ``<name>.py`` is shown, not taken for an HTML tag and dropped."""
    return prose.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _mechanism_file() -> str:
    from derive.mechfile_schema import SCHEMA, TABLES

    out = [("This page is generated from `derive.mechfile_schema.TABLES` and `SCHEMA`, the tables and keys the "
            "reader accepts (any other is refused in one line naming the nearest valid one)."), ""]
    for table, what in TABLES.items():
        head = f"[[{table}]]" if table == "switch" else f"[{table}]"
        out += [f"## `{head}`", "", _text(what[0].upper() + what[1:]) + ".", ""]
        keys = SCHEMA[table]
        if keys:
            out += ["| key | meaning |", "| --- | --- |"]
            out += [f"| `{k}` | {_text(v).replace('|', '&#124;')} |" for k, v in keys.items()]
            out.append("")
    for name, title in (("single_link", "One joint: the paper's mechanism"),
                        ("planar_two_link", "Two joints: the `[coordinates]` form")):
        text = (ROOT / "derive" / "mechanisms" / f"{name}.toml").read_text()
        out += [f"## Example. {title}", "", f"`derive/mechanisms/{name}.toml`, as shipped:", "", "```toml",
                text.rstrip(), "```", ""]
    return "\n".join(out)


GENERATED = {"<!-- generated: cli -->": _cli, "<!-- generated: mechanism-file -->": _mechanism_file}


def on_page_markdown(markdown: str, page, config, files) -> str:
    for marker, make in GENERATED.items():
        if marker in markdown:
            markdown = markdown.replace(marker, make())
    return markdown
