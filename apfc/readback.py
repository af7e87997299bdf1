"""A run read back from the files it wrote, nothing else: its CSV streamed into one array,
its events and its record checked line by line and field by field.

Nothing is imported or run: the layout of the columns comes from the CSV's header, the
model's name, the units and the figures' facts from the record's data (a model is loaded
only where the caller names one, and the header is then checked against it). Every bad
file is a ``ValueError`` of one line naming the file and its line, column or field.

The CSV is read in blocks of ``BLOCK`` characters into an array allocated once for its
rows (counted first): its floats are held once, never as text (a 1e6-row CSV read as a
list of rows took 2.2 GB, 7 times the run).
"""

from __future__ import annotations

import itertools
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from apfc.files import memory_available
from apfc.model import is_path, short

__all__ = ["read", "read_record", "KINDS", "FACTS"]

BLOCK = 1 << 20            # characters of the CSV read at a time
MAX_HEADER = 1_000_000     # characters of the header line
MAX_NAME = 1000            # characters of one column's name (a group's identifier is about 100)
MAX_CELL = 40              # characters of one number (repr of a float has at most 24)
MAX_RECORD = 1_000_000     # bytes of a record (a page of settings)
MAX_EVENT_LINE = 1000      # characters of a line of the events file
KINDS = ("contact", "release", "saturate", "desaturate")
FACTS = ("rate", "noise_F", "noise_q", "tau_max", "seed", "sensor_stiffness", "sensor_damping", "sigma", "dead_zone")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _text(path: Path, limit: int, what: str) -> str:
    """The UTF-8 text of a regular file of at most ``limit`` bytes."""
    if not path.is_file():
        raise ValueError(f"{path}: not a regular file ({what})")
    with open(path, "rb") as fh:
        raw = fh.read(limit + 1)
    if len(raw) > limit:
        raise ValueError(f"{path}: over {limit} bytes, not {what}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not UTF-8 text (byte {err.start}), not {what}") from None


def read_record(path: Path) -> dict:
    """The record ``path`` (the JSON `apfc simulate` writes beside its CSV), checked: a table
    whose fields read here have their types. {} where there is no file."""
    if not path.exists():
        return {}
    text = _text(path, MAX_RECORD, "a run's record")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err.msg} at line {err.lineno}), not a run's record") from None
    except RecursionError:
        raise ValueError(f"{path}: not a run's record: nested too deep") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: not a run's record: expected a JSON object of settings, got "
                         f"{type(doc).__name__} {short(doc, 40)}")
    table = doc.get("record", {})
    if not isinstance(table, dict):
        raise ValueError(f"{path}: record: expected a table, got {type(table).__name__} {short(table, 40)}")

    def check(where, value, ok, expected):
        if value is not None and not ok(value):
            raise ValueError(f"{path}: {where}: expected {expected}, got {type(value).__name__} {short(value, 60)}")

    is_str = lambda v: isinstance(v, str)  # noqa: E731
    for key in ("model", "controller"):
        check(key, doc.get(key), is_str, "a string")
    for key in ("status", "message", "model_name"):
        check(f"record.{key}", table.get(key), is_str, "a string")
    check("record.summary", table.get("summary"), lambda v: isinstance(v, dict) and is_str(v.get("controller", "")),
          "a table (its controller a string)")
    check("record.units", table.get("units"), lambda v: isinstance(v, dict) and all(map(is_str, v.values())),
          "a table of units by column")
    check("record.theta_names", table.get("theta_names"), lambda v: isinstance(v, list) and all(map(is_str, v)),
          "a list of the groups' names")
    for key in FACTS:
        check(key, doc.get(key), lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
              "a finite number")
    check("bounds", doc.get("bounds"), lambda v: isinstance(v, dict), "a table of bounds by group")
    check("theta0", doc.get("theta0"), lambda v: isinstance(v, dict), "a table of estimates by group")
    return doc


def header_names(H: list[str], where: str, what: str = "run") -> None:
    """The header's names are bounded and each appears once (a run's CSV, or a log's)."""
    for j, name in enumerate(H):
        if len(name) > MAX_NAME:
            raise ValueError(f"{where}: column {j + 1}: a name of {len(name)} characters, not a {what}'s column")
    if len(set(H)) != len(H):
        twice = next(c for c in H if H.count(c) > 1)
        raise ValueError(f"{where}: column {short(twice)} appears twice, not a {what}'s CSV")


def _layout(H: list[str], where: str) -> dict[str, Any]:
    """Where each field's columns are in the header ``H``: {field: slice} and the names."""
    header_names(H, where)
    if H[0] != "t":
        raise ValueError(f"{where}: not a run's CSV: its first column is {short(H[0])}, not t")
    n = next((k for k in range(1, len(H) // 2 + 1) if H[1 + k:1 + 2 * k] == [c + "dot" for c in H[1:1 + k]]), None)
    if n is None:
        raise ValueError(f"{where}: not a run's CSV: no rate column {short(H[1] + 'dot' if len(H) > 1 else 'qdot')} "
                         "after the joint coordinates")
    num = (lambda b: [b]) if n == 1 else (lambda b: [f"{b}{i + 1}" for i in range(n)])
    out: dict[str, Any] = {"n": n, "t": slice(0, 1), "q": slice(1, 1 + n), "qdot": slice(1 + n, 1 + 2 * n)}

    def expect(names, at):
        for k, name in enumerate(names):
            if at + k >= len(H) or H[at + k] != name:
                raise ValueError(f"{where}: not a run's CSV: no column {name!r} after {H[at + k - 1]!r}")
        return at + len(names)

    def find(names, start, after):
        if names[0] not in H[start:]:
            raise ValueError(f"{where}: not a run's CSV: no column {names[0]!r} after {after}")
        at = H.index(names[0], start)
        expect(names, at)
        return at

    p, at = 1 + 2 * n, find(num("F"), 1 + 2 * n, "the rates")
    out["x"] = slice(p, p + n)
    if at - p == 2 * n and H[p + n:at] == [e + "_m" for e in H[p:p + n]]:
        out["x_m"] = slice(p + n, at)
    elif at - p != n:
        raise ValueError(f"{where}: not a run's CSV: columns {short(H[p:at], 120)} between the rates and "
                         f"{H[at]!r}: expected the {n} passive coordinate(s) (and a sensor's x_m)")
    for name in ("F", "F_d", "int_F_err"):
        out[name], at = slice(at, at + n), expect(num(name), at)
    tau = find(num("tau"), at, "the switches")
    bad = [s for s in H[at:tau] if not _NAME.fullmatch(s)]
    if bad:
        raise ValueError(f"{where}: column {short(bad[0])}: not a switch's name (between int_F_err and tau)")
    out["switches"], out["tau"], at = slice(at, tau), slice(tau, tau + n), tau + n
    if at < len(H) and H[at] == "V":
        out["V"], at = slice(at, at + 1), at + 1
    for prefix in ("theta_hat_", "theta_star_", "xc_"):
        start = at
        while at < len(H) and H[at].startswith(prefix) and _NAME.fullmatch(H[at]):
            at += 1
        out[prefix[:-1]] = slice(start, at)
    if at < len(H):
        raise ValueError(f"{where}: column {at + 1} {short(H[at])}: not a column a run writes there "
                         f"(after {H[at - 1]!r})")
    hat, star = (H[out[k]] for k in ("theta_hat", "theta_star"))
    if hat and [c.removeprefix("theta_hat_") for c in hat] != [c.removeprefix("theta_star_") for c in star]:
        raise ValueError(f"{where}: not a run's CSV: its theta_hat columns are not its theta_star groups")
    return out


def _check_model(L: dict, H: list[str], m, where: str) -> None:
    """The header's layout is that of a run of the model ``m`` (one the caller named)."""
    names = lambda k: tuple(H[L[k]])  # noqa: E731
    switches = names("switches")
    given = {"coordinates": (names("q"), tuple(m.coordinates)), "passive coordinates": (names("x"), tuple(m.endpoint)),
             "contact switches": (switches[:len(m.switches)], tuple(m.switches)),
             "parameter groups": (tuple(c.removeprefix("theta_star_") for c in names("theta_star")),
                                  tuple(m.theta_ids))}
    for what, (csv, model) in given.items():
        if csv != model:
            raise ValueError(f"{where}: not a run of {m.name}: its {what} are {short(csv, 100)}, the model's "
                             f"{short(model, 100)}")
    extra = [s for s in switches[len(m.switches):] if not re.fullmatch(r"tau_(high|low)[0-9]*", s)]
    if extra:
        raise ValueError(f"{where}: not a run of {m.name}: column {short(extra[0])} is none of its switches")


def _diagnose(lines, first: int, H, limit: int, where: str, err=None, what: str = "run"):
    """The one line that says what is wrong in ``lines`` (file line ``first`` onwards)."""
    w = len(H)
    for i, raw in enumerate(lines):
        line = raw.removesuffix("\r")
        cells = line.split(",")
        for j, cell in enumerate(cells[:w]):
            if len(cell) > MAX_CELL:
                raise ValueError(f"{where}: line {first + i}, column {H[j]!r}: a cell of {len(cell)} characters, "
                                 "not a number")
        if len(cells) != w:
            raise ValueError(f"{where}: line {first + i}: {len(cells)} cell{'s' * (len(cells) != 1)}, the header "
                             f"has {w}")
        if len(line) > limit:
            raise ValueError(f"{where}: line {first + i}: longer than a row of {w} numbers")
        for j, cell in enumerate(cells):
            try:
                float(cell)
            except ValueError:
                raise ValueError(f"{where}: line {first + i}, column {H[j]!r}: {short(cell, 40)} is not a "
                                 "number") from None
    raise ValueError(f"{where}: lines {first}-{first + len(lines) - 1}: not a {what}'s rows ({short(str(err), 100)})")


def _rows(path: Path, where: str, layout=_layout, what: str = "run") -> tuple[list[str], dict, np.ndarray]:
    """(header, layout, data) of the CSV: data an array (columns, rows), filled block by block;
    ``layout(header, where)`` reads the header (a run's by default), ``what`` names the file
    in the messages ("run", or "log" for ``apfc.identify``'s logs)."""
    with open(path, "rb") as fh:
        lines, last = 0, b""
        for raw in iter(lambda: fh.read(1 << 22), b""):
            lines, last = lines + raw.count(b"\n"), raw[-1:]
    lines += last not in (b"", b"\n")
    if lines == 0:
        raise ValueError(f"{where}: empty, not a {what}'s CSV")
    with open(path, encoding="utf-8", newline="") as fh:
        try:
            header = fh.readline(MAX_HEADER + 1)
            if len(header) > MAX_HEADER:
                raise ValueError(f"{where}: a header of over {MAX_HEADER} characters, not a {what}'s CSV")
            if header.endswith("\r") and fh.read(1) != "\n":
                raise ValueError(f"{where}: its lines end in a carriage return alone (a classic Mac file): convert "
                                 "them to line feeds first")
            H = header.rstrip("\r\n").split(",")
            if lines < 2:
                raise ValueError(f"{where}: no rows, only a header")
            L = layout(H, where)
            w, rows = len(H), lines - 1
            need, free = 8 * w * rows / 1e9, memory_available()
            if free is not None and need > 0.8 * free:
                raise ValueError(f"{where}: {rows} rows of {w} numbers need {need:.2g} GB, more than the "
                                 f"{free:.2g} GB of memory available")
            data = np.empty((w, rows))
            limit, r, rest, eof = w * (MAX_CELL + 1) + 2, 0, "", False
            while not eof:
                block = fh.read(BLOCK)
                eof = not block
                text = rest + block
                cut = len(text) if eof else text.rfind("\n") + 1
                if cut == 0 and len(text) > limit:
                    raise ValueError(f"{where}: line {r + 2}: longer than a row of {w} numbers")
                text, rest = text[:cut], text[cut:]
                if not text:
                    continue
                chunk = text.split("\n")  # a line's "\r" is the parser's line end too
                if chunk[-1] == "":
                    chunk.pop()
                if r + len(chunk) > rows:
                    raise ValueError(f"{where}: changed while it was read")
                first = r + 2  # the file's line number of the chunk's first line
                if set(map(str.count, chunk, itertools.repeat(","))) != {w - 1} or max(map(len, chunk)) > limit:
                    _diagnose(chunk, first, H, limit, where, what=what)
                try:
                    a = np.loadtxt(chunk, delimiter=",", dtype=float, comments=None, ndmin=2)
                except ValueError as err:
                    _diagnose(chunk, first, H, limit, where, err, what)
                if a.shape != (len(chunk), w):
                    _diagnose(chunk, first, H, limit, where, f"{a.shape[0]} rows read of {len(chunk)}", what)
                bad = np.argwhere(~np.isfinite(a))
                if len(bad):
                    i, j = bad[0]
                    raise ValueError(f"{where}: line {first + i}, column {H[j]!r}: {float(a[i, j])!r}; a {what}'s rows "
                                     "hold finite numbers only")
                data[:, r:r + len(chunk)] = a.T
                r += len(chunk)
        except UnicodeDecodeError as err:
            raise ValueError(f"{where}: not UTF-8 text ({err.reason}), not a {what}'s CSV") from None
    if r != rows:
        raise ValueError(f"{where}: changed while it was read")
    back = np.flatnonzero(np.diff(data[0]) < 0)
    if len(back):
        i = back[0] + 1
        raise ValueError(f"{where}: line {i + 2}, column 't': {float(data[0, i])!r} is before the row above's "
                         f"{float(data[0, i - 1])!r}; a {what}'s time never decreases")
    return H, L, data


def _events(path: Path, switches, rows: int) -> list[tuple]:
    """(t, kind, switch) of each line of the events file, checked."""
    if not path.is_file():
        raise ValueError(f"{path}: " + ("no such file: a run writes its events beside its CSV" if not path.exists()
                                       else "not a regular file (a run's events)"))
    out: list[tuple] = []
    with open(path, encoding="utf-8", newline="") as fh:
        try:
            for no, line in enumerate(iter(lambda: fh.readline(MAX_EVENT_LINE + 1), ""), start=1):
                if len(line) > MAX_EVENT_LINE:
                    raise ValueError(f"{path}: line {no}: over {MAX_EVENT_LINE} characters, not an event")
                cells = line.rstrip("\r\n").split(",")
                if no == 1:
                    if cells != ["t", "kind", "switch"]:
                        raise ValueError(f"{path}: not a run's events: its header is {short(','.join(cells), 60)}, "
                                         "not t,kind,switch")
                    continue
                if len(cells) != 3:
                    raise ValueError(f"{path}: line {no}: {len(cells)} cell(s), not t,kind,switch")
                t_cell, kind, switch = cells
                try:
                    t = float(t_cell)
                except ValueError:
                    t = math.nan
                if not math.isfinite(t):
                    raise ValueError(f"{path}: line {no}: t {short(cells[0], 40)} is not a finite number")
                if kind not in KINDS:
                    raise ValueError(f"{path}: line {no}: kind {short(kind, 40)}, not one of {', '.join(KINDS)}")
                if switch not in switches:
                    raise ValueError(f"{path}: line {no}: switch {short(switch, 40)} is not a column of the CSV")
                if len(out) >= rows:
                    raise ValueError(f"{path}: more events than the CSV has rows")
                out.append((t, kind, switch))
        except UnicodeDecodeError as err:
            raise ValueError(f"{path}: not UTF-8 text ({err.reason}), not a run's events") from None
    return out


def read(path: str | Path, model=None) -> tuple[dict, dict]:
    """(the fields of a Result, the record) of the run whose CSV is ``path``, from it,
    ``<stem>.events.csv`` and ``<stem>.json`` (the record, where there is one). ``model``
    (a Model, or None): the model whose run it must be; without one the record names it
    (without either: refused, the units are in neither the CSV nor its events)."""
    path = Path(path)
    record_path = path.with_name(path.stem + ".json")
    doc = read_record(record_path)
    if model is None and not doc:
        raise ValueError(f"{path}: no record {record_path.name} beside it to name its model; give the model "
                         "(model=, or --model)")
    H, L, D = _rows(path, str(path))
    if model is not None:
        _check_model(L, H, model, str(path))
    n, rows = L["n"], D.shape[1]
    table = doc.get("record", {})
    def col(k):  # a field's columns: (N,) for one component, (N, k) for several, None for none
        c = L.get(k)
        if c is None or c.start == c.stop:
            return None
        return D[c.start] if k == "V" or (n == 1 and k not in ("theta_hat", "theta_star", "switches")) else D[c].T

    ids = tuple(c.removeprefix("theta_star_") for c in H[L["theta_star"]])
    coordinates, endpoint = tuple(H[L["q"]]), tuple(H[L["x"]])
    if model is not None:
        name, joint, x_units, theta_names = model.name, model.joint, model.x_units, model.theta_names
    else:
        units = table.get("units", {})
        kinds = tuple("prismatic" if units.get(c) == "m" else "revolute" for c in coordinates)
        joint, x_units = kinds[0] if n == 1 else kinds, tuple(units.get(e, "") for e in endpoint)
        theta_names = table.get("theta_names", list(doc.get("theta0", {})))
        if len(theta_names) != len(ids):
            if "theta_names" in table:
                raise ValueError(f"{record_path}: record.theta_names: expected the {len(ids)} names of the CSV's "
                                 f"groups, got {len(theta_names)}")
            theta_names = ids
        theta_names = tuple(theta_names)
        given = doc.get("model", "")
        name = table.get("model_name") or (Path(given).stem if is_path(given) else given) or path.stem
    if doc:
        status, message = table.get("status", "unknown"), table.get("message", "")
        # the run's Result.controller (the law's name, as simulate titled it), else the setting
        controller = table.get("summary", {}).get("controller") or doc.get("controller") or "unknown"
    else:
        status, controller = "unknown", "unknown"
        message = (f"no record {record_path.name} beside {path.name}: how the run ended and which law ran are not "
                   "in its CSV or events")
    switch_names = tuple(H[L["switches"]])
    fields = dict(
        model=name, controller=controller, t=D[0], q=col("q"), qdot=col("qdot"), x=col("x"), F=col("F"),
        F_d=col("F_d"), int_F_err=col("int_F_err"), tau=col("tau"), V=col("V"),
        switches=D[L["switches"]].T, switch_names=switch_names, theta_hat=col("theta_hat"),
        theta_star=D[L["theta_star"]].T, theta_names=theta_names, theta_ids=ids,
        events=_events(path.with_name(path.stem + ".events.csv"), switch_names, rows),
        status=status, message=message, joint=joint, coordinates=coordinates, endpoint=endpoint, x_m=col("x_m"),
        x_units=x_units, states={c.removeprefix("xc_"): D[j] for j, c in enumerate(H) if j >= L["xc"].start})
    return fields, doc
