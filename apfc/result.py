"""The result of a simulation: named arrays, the event list, solver statistics."""

from __future__ import annotations

import csv
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from apfc.files import atomic

if TYPE_CHECKING:
    from apfc.model import Model

__all__ = ["Event", "Result", "Rows", "law_states"]


@dataclass(frozen=True)
class Event:
    """A located switch crossing: ``kind`` is 'contact' (0 -> 1) or 'release' (1 -> 0)."""

    t: float
    kind: str
    switch: str


@dataclass
class Result:
    """Trajectories on the output grid, with located events inserted.

    At an event time there are two rows: the left limit (old contact mode) and the
    right limit (new mode). States are continuous there; F, tau and theta* may jump.

    Arrays have shape (n,) except ``switches`` (n, n_switches), ``theta_hat`` and
    ``theta_star`` (n, n_theta). Units are those of the model's parameters (SI for the
    paper's example: s, rad, m, N).
    """

    model: str
    controller: str
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    x: np.ndarray
    F: np.ndarray
    F_d: np.ndarray
    int_F_err: np.ndarray
    tau: np.ndarray
    V: np.ndarray | None
    switches: np.ndarray
    switch_names: tuple[str, ...]
    theta_hat: np.ndarray | None
    theta_star: np.ndarray
    theta_names: tuple[str, ...]
    theta_ids: tuple[str, ...]
    events: list[Event] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)
    status: str = "ok"
    message: str = ""
    joint: str | tuple[str, ...] = "revolute"  # units: q in rad and tau in N m, or m and N (prismatic); per joint for n
    coordinates: tuple[str, ...] = ("q",)  # the joint coordinates' names
    endpoint: tuple[str, ...] = ("x",)     # the passive coordinates' names
    x_m: np.ndarray | None = None  # the sensed mass's position (a compliant sensor's), else None
    x_units: tuple[str, ...] = ()  # the passive coordinates' units ("" or absent: none declared)
    # a law's own states beyond int F~ and theta_hat: {name: (N,)}
    states: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """The number of joints: q, qdot, x, F, F_d, int_F_err and tau have shape (N, n)
        for n > 1, (N,) for one joint."""
        return len(self.coordinates)

    def component(self, name: str, i: int) -> np.ndarray:
        """Component i of the array ``name`` (the array itself for one joint)."""
        a = getattr(self, name)
        return a if a.ndim == 1 else a[:, i]

    def joint_units(self, i: int = 0) -> dict[str, str]:
        """Units of q, qdot and tau of joint i, and of the passive coordinate x of component
        i ("" where the mechanism file declares none)."""
        kind = self.joint if isinstance(self.joint, str) else self.joint[i]
        x = self.x_units[i] if i < len(self.x_units) else ""
        if kind == "prismatic":
            return {"q": "m", "qdot": "m/s", "tau": "N", "x": x}
        return {"q": "rad", "qdot": "rad/s", "tau": "N m", "x": x}

    def column_units(self) -> dict[str, str]:
        """The unit of every column of ``columns()`` ("" where none: a switch, an estimate,
        an undeclared passive coordinate)."""
        out = {"t": "s"}
        for i, c in enumerate(self.coordinates):
            u = self.joint_units(i)
            out[c], out[c + "dot"] = u["q"], u["qdot"]
        num = (lambda base: [base]) if self.n == 1 else (lambda base: [f"{base}{i + 1}" for i in range(self.n)])
        for i, e in enumerate(self.endpoint):
            out[e] = self.joint_units(i)["x"]
            if self.x_m is not None:
                out[f"{e}_m"] = out[e]
        for base, unit in (("F", "N"), ("F_d", "N"), ("int_F_err", "N s")):
            out.update(dict.fromkeys(num(base), unit))
        out.update({c: self.joint_units(i)["tau"] for i, c in enumerate(num("tau"))})
        return {c: out.get(c, "") for c in self.columns()}

    @property
    def units(self) -> dict[str, str]:
        """Units of q, qdot and tau for labels: rad, rad/s, N m or m, m/s, N (joint 1)."""
        return self.joint_units(0)

    @property
    def delta(self) -> np.ndarray:
        """The first (for the paper: the only) contact switch."""
        return self.switches[:, 0]

    @property
    def F_err(self) -> np.ndarray:
        """Force error F~ = F_d - F."""
        return self.F_d - self.F

    def columns(self) -> dict[str, np.ndarray]:
        """Every named array as one CSV column each; for n joints one column per component,
        named after the coordinate (q1, q1dot, x1) or numbered (F1, F_d1, int_F_err1, tau1)."""
        n = self.n
        def each(name: str, labels: Sequence[str]) -> dict[str, np.ndarray]:
            return {lab: self.component(name, i) for i, lab in enumerate(labels)}

        def num(base: str) -> list[str]:
            return [base] if n == 1 else [f"{base}{i + 1}" for i in range(n)]

        cols = {"t": self.t}
        cols.update(each("q", self.coordinates))
        cols.update(each("qdot", [c + "dot" for c in self.coordinates]))
        cols.update(each("x", self.endpoint))
        if self.x_m is not None:
            cols.update(each("x_m", [f"{c}_m" for c in self.endpoint]))
        for base in ("F", "F_d", "int_F_err"):
            cols.update(each(base, num(base)))
        for i, name in enumerate(self.switch_names):
            cols[name] = self.switches[:, i]
        cols.update(each("tau", num("tau")))
        if self.V is not None:
            cols["V"] = self.V
        if self.theta_hat is not None:
            for i, ident in enumerate(self.theta_ids):
                cols[f"theta_hat_{ident}"] = self.theta_hat[:, i]
        for i, ident in enumerate(self.theta_ids):
            cols[f"theta_star_{ident}"] = self.theta_star[:, i]
        cols.update({f"xc_{name}": a for name, a in self.states.items()})
        return cols

    def every_nth_sample(self, every: int, rate: float) -> np.ndarray:
        """Which rows a sampled run at ``rate`` keeps writing every ``every``-th sample:
        both rows at every such sample time, both rows of every event (at its time, on the
        sample grid or off it), the first and the last (a mask for ``to_csv``)."""
        k = self.t * rate
        near = np.rint(k)
        keep = (np.abs(k - near) > 1e-9 * np.maximum(1.0, k)) | (near.astype(np.int64) % int(every) == 0)
        keep |= np.isin(self.t, [e.t for e in self.events])
        keep[0] = keep[-1] = True
        return keep

    def to_csv(self, path: str | Path, rows: np.ndarray | Sequence[int] | None = None) -> tuple[Path, Path]:
        """Write ``path`` (one row per output time; ``rows``: a mask or indices of the rows
        to write, default all) and ``<stem>.events.csv`` (t, kind, switch)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        cols = self.columns()
        events = path.with_name(path.stem + ".events.csv")
        # both written whole before either is renamed into place: never a new CSV beside
        # the events of an earlier run
        with atomic(path, newline="") as fh, atomic(events, newline="") as fe:
            w = csv.writer(fh)
            w.writerow(cols)
            # the rows csv.writer would write (repr of every float needs no quoting; its
            # line ends are \r\n), joined in blocks: 800051 rows in 11 s, not 20 s row by row
            columns = [np.asarray(c, dtype=float) for c in cols.values()]
            if rows is not None:
                columns = [c[rows] for c in columns]
            for a in range(0, len(columns[0]), CSV_BLOCK):
                text = zip(*(map(repr, c[a:a + CSV_BLOCK].tolist()) for c in columns), strict=True)
                fh.write("".join(",".join(row) + "\r\n" for row in text))
            w = csv.writer(fe)
            w.writerow(["t", "kind", "switch"])
            for e in self.events:
                w.writerow([repr(e.t), e.kind, e.switch])
        return path, events

    @classmethod
    def from_csv(cls, path: str | Path, model: str | Path | Model | None = None) -> Result:
        """A run read back from the files it wrote: ``path`` (the CSV of ``to_csv``),
        ``<stem>.events.csv`` and, where there is one, ``<stem>.json`` (the record `apfc
        simulate` writes: model, law, status, units). Nothing is imported or run: the
        columns' layout comes from the CSV's header, the rest from the record's data.
        ``model`` (a name, path or Model, loaded) is needed only without a record, and the
        header is checked against it. The arrays are those written, bit for bit (every
        float is written with repr); ``stats`` are not in the files and come back empty.
        Without a record the status and the law are "unknown" (they are in neither the CSV
        nor its events). A file that is not a run's is a ValueError naming it and its
        line, column or field (``apfc.readback``)."""
        return cls.read_back(path, model)[0]

    @classmethod
    def read_back(cls, path: str | Path, model: str | Path | Model | None = None) -> tuple[Result, dict[str, Any]]:
        """``from_csv``'s Result and the record it read ({} without one)."""
        from apfc.model import load
        from apfc.readback import read

        fields, record = read(path, None if model is None else load(model))
        fields["events"] = [Event(*e) for e in fields["events"]]
        return cls(**fields), record

    def settling_time(self, band: float = 0.02, final: float = 0.05) -> float | None:
        """The force's settling time: the last entry into the band |F - F_d| <= ``band``
        |F_d| with no exit after it (for n components, Euclidean norms). It says nothing
        of the motion: the non-adaptive law holds F = F_d from t = 0 while the mass may
        bounce on (``summary`` counts the contacts after this time, ``settling_words``
        says both).

        None ("not settled") when the run ends outside the band or leaves it in the
        final ``final`` fraction of its duration (it cannot be said to stay there). The
        time is that row's to 15 significant digits: 18.4, not the output grid's
        18.400000000000002 (a difference far below the solver's accuracy).
        """
        err, size = np.abs(self.F_err), np.abs(self.F_d)
        if err.ndim == 2:  # n components: the Euclidean norms
            err, size = np.linalg.norm(self.F_err, axis=1), np.linalg.norm(self.F_d, axis=1)
        tol = band * np.maximum(size, 1e-12)
        outside = np.nonzero(err > tol)[0]
        if len(outside) == 0:
            return float(self.t[0])
        last = outside[-1]
        if last == len(self.t) - 1 or self.t[last] > self.t[-1] - final * (self.t[-1] - self.t[0]):
            return None
        return float(f"{self.t[last + 1]:.15g}")

    def summary(self) -> dict[str, Any]:
        """Final F - F_d, the force's settling time (2 % band, ``settling_time``), contacts,
        releases, the contacts after the settling time (None when not settled) and the
        last contact's time (None without one)."""
        settle = self.settling_time()
        contacts = [e.t for e in self.events if e.kind == "contact"]
        return {
            "controller": self.controller,
            "status": self.status,
            "t_end": float(self.t[-1]),
            "final_F_minus_F_d": float(self.F[-1] - self.F_d[-1]) if self.n == 1
            else [float(v) for v in self.F[-1] - self.F_d[-1]],
            "settling_time": settle,
            "contacts": len(contacts),
            "releases": sum(e.kind == "release" for e in self.events),
            "contacts_after_settling": None if settle is None else sum(t > settle for t in contacts),
            "last_contact": max(contacts) if contacts else None,
        }

    def settling_words(self, summary: dict[str, Any] | None = None, final: float = 0.1) -> str:
        """What settled, in words: 'F within 2 % of F_d from 20.66 s on', with the contacts
        after that time where there are any ('the mass still made 12 contacts after that,
        the last at 18.93 s'), said to go on where the last is in the run's final ``final``
        fraction; or 'F not settled'. ``summary``: this run's ``summary()``, if at hand."""
        s = summary or self.summary()
        if s["settling_time"] is None:
            return "F not settled"
        words = f"F within 2 % of F_d from {s['settling_time']:.4g} s on"
        after, last = s["contacts_after_settling"], s["last_contact"]
        if not after:
            return words
        t0, t1 = float(self.t[0]), float(self.t[-1])
        if last >= t1 - final * (t1 - t0):
            return (f"{words}, but the contacts go on: {after} after that, the last at {last:.4g} s, "
                    f"in the run's final {100 * final:g} %")
        contacts = f"{after} contact{'s' if after > 1 else ''}"
        return f"{words}; the mass still made {contacts} after that, the last at {last:.4g} s"


CSV_BLOCK = 16384  # rows formatted at a time by Result.to_csv


def law_states(model: Model, names: Sequence[str], X: np.ndarray) -> tuple[np.ndarray | None, dict[str, np.ndarray]]:
    """(theta_hat, states) of a law's states ``X`` (rows, named ``names``) after its n
    int F~: the estimates where the next are named theta_hat_<id> for each of the model's
    groups (an adaptive law), the rest the law's own, by name (a name that is not an
    identifier, or repeats one, by its position: state_<j>)."""
    k = model.n
    names, X = list(names)[k:], X[:, k:]
    ids = [f"theta_hat_{i}" for i in model.theta_ids]
    theta = None
    if ids and names[:len(ids)] == ids:
        theta, names, X = X[:, :len(ids)], names[len(ids):], X[:, len(ids):]
    states = {}
    for j, given in enumerate(names):
        name = given
        if not (isinstance(name, str) and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,63}", name)) or name in states:
            name = f"state_{k + j + 1}"
            while name in states:
                name += "_"
        states[name] = X[:, j]
    return theta, states


class Rows:
    """Output rows collected during a run: (t, X, switches) side by side, in a first block
    of ``capacity`` rows (the rows a run expects: then ``arrays`` copies nothing) and then in
    chunks of ``CHUNK`` rows, so that a sampled run's one-row additions cost a row, not an
    array. The first block is allocated, not written: a run that stops early touches only
    the rows it made."""

    CHUNK = 4096

    def __init__(self, t: float, X: ArrayLike, mode: ArrayLike, capacity: int = 0) -> None:
        X, mode = np.asarray(X, float), np.asarray(mode, float)
        self.nx, self.width = len(X), 1 + len(X) + len(mode)
        self.first = max(int(capacity), 1)
        self.chunks: list[np.ndarray] = [np.empty((self.first, self.width))]
        self.n = 0  # rows committed: what a run stopped at any instant keeps
        self.add([t], [X], mode)

    def _at(self, row: int) -> tuple[int, int]:
        """(chunk, offset) of a row."""
        if row < self.first:
            return 0, row
        i, at = divmod(row - self.first, self.CHUNK)
        return i + 1, at

    def add(self, ts: ArrayLike, Xs: ArrayLike, mode: ArrayLike, keep: np.ndarray | None = None) -> None:
        ts, Xs = np.asarray(ts, float), np.asarray(Xs, float)
        if keep is not None:
            ts, Xs = ts[keep], Xs[keep]
        done, n = 0, self.n
        while done < len(ts):
            i, at = self._at(n + done)
            if i == len(self.chunks):
                self.chunks.append(np.empty((self.CHUNK, self.width)))
            c = min(len(ts) - done, len(self.chunks[i]) - at)
            block = self.chunks[i][at:at + c]
            block[:, 0], block[:, 1:1 + self.nx], block[:, 1 + self.nx:] = ts[done:done + c], Xs[done:done + c], mode
            done += c
        self.n = n + done  # the whole block at once: rows stay consistent whatever stops the run

    def add_pairs(self, t0: np.ndarray, X0: np.ndarray, t1: np.ndarray, X1: np.ndarray, mode: ArrayLike) -> None:
        """Rows (t0[i], X0[:, i]), (t1[i], X1[:, i]) for each i, in that order (a sample
        after its update, then at the next sample time): written in place where they fit
        in the current block, else through ``add``."""
        count = 2 * len(t0)
        i, at = self._at(self.n)
        if i < len(self.chunks) and at + count <= len(self.chunks[i]):
            block, nx = self.chunks[i][at:at + count], self.nx
            block[0::2, 0], block[1::2, 0] = t0, t1
            block[0::2, 1:1 + nx], block[1::2, 1:1 + nx] = X0.T, X1.T
            block[:, 1 + nx:] = mode
            self.n += count
            return
        both = np.empty((count, self.nx))
        both[0::2], both[1::2] = X0.T, X1.T
        self.add(np.column_stack([t0, t1]).ravel(), both, mode)

    def whole(self) -> np.ndarray:
        """All rows as one C-ordered array (n, 1 + nx + switches): the first block's view
        where the rows fit in it, else the blocks copied into one, one by one and let go, so
        the rows are held once, not twice."""
        if len(self.chunks) > 1:
            whole = np.empty((self.n, self.width))
            a = 0
            while a < self.n:
                c = min(len(self.chunks[0]), self.n - a)
                whole[a:a + c] = self.chunks[0][:c]
                del self.chunks[0]
                a += c
            self.chunks, self.first = [whole], self.n
        return self.chunks[0][:self.n]

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, X, switches) of all rows, as views of ``whole()``."""
        whole = self.whole()
        return whole[:, 0], whole[:, 1:1 + self.nx], whole[:, 1 + self.nx:]
