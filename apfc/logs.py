"""A log for identification: a CSV of t, q, q', F and tau, read bounded, mapped to a model's
joints, and made ready for the least squares of ``apfc.identify`` (filtered, its rows near a
contact event dropped).

The CSV is apfc's own run CSV or a user's, read as a run's is (``apfc.readback``: streamed into
one array, its size checked against the memory, a NaN, a cell that is no number or a time that
goes back is one line naming its line and column). Its columns are found by name: ``t``, and per
signal the model's coordinates (``q1, q2`` or ``q`` for one joint), their rates (``q1dot``),
``F1``/``F`` and ``tau1``/``tau``, as a run writes them; a column map renames a signal to a
prefix of the user's (``q=joint_pos`` reads ``joint_pos1`` ... ``joint_posn``, or ``joint_pos`` for
one joint). Contact switches come from the log's columns of the model's switch names where it
has them (a run's ``delta``), else from the model's guards at each row.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from apfc.model import Model, short

__all__ = ["Log", "SIGNALS", "columns_map", "read_log", "filtered", "guard_band", "identify_log"]

SIGNALS = ("t", "q", "qdot", "F", "tau")
MAX_LOG = 4_000_000_000  # bytes: 40 numbers a row at 1 kHz for about 14 hours


@dataclass(frozen=True)
class Log:
    """A log's rows for the model it was read for: t (N,), q, qdot, F, tau (N, n), and the
    switches (N, switches) where the log has them (None: from the model's guards)."""

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    F: np.ndarray
    tau: np.ndarray
    switches: np.ndarray | None
    path: str


def columns_map(text: str | None) -> dict[str, str]:
    """``--columns``: "q=joint_pos,qdot=joint_vel,..." as {signal: prefix}; one line for a
    signal apfc does not read or a name given twice."""
    out: dict[str, str] = {}
    for item in filter(None, (s.strip() for s in (text or "").split(","))):
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or not value:
            raise ValueError(f"--columns: {short(item)} is not SIGNAL=NAME")
        if key not in SIGNALS:
            raise ValueError(f"--columns: {short(key)} is not a signal of a log (one of {', '.join(SIGNALS)})")
        if key in out:
            raise ValueError(f"--columns: {key} is given twice")
        out[key] = value
    return out


def _names(model: Model, columns: dict[str, str]) -> dict[str, list[str]]:
    """The CSV column names of each signal for ``model``, the map applied."""
    n = model.n
    coords = list(model.coordinates)
    own = {"t": ["t"], "q": coords, "qdot": [c + "dot" for c in coords],
           "F": ["F"] if n == 1 else [f"F{i + 1}" for i in range(n)],
           "tau": ["tau"] if n == 1 else [f"tau{i + 1}" for i in range(n)]}
    for key, prefix in columns.items():
        own[key] = [prefix] if key == "t" or n == 1 else [f"{prefix}{i + 1}" for i in range(n)]
    return own


def read_log(path: str | Path, model: Model, columns: dict[str, str] | None = None) -> Log:
    """The log at ``path`` for ``model``: every signal's columns found (a missing one is one
    line naming it and the columns the log has), the rows read bounded."""
    from apfc.readback import _rows, header_names

    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise ValueError(f"{where}: no such file (the log)" if not path.exists() else f"{where}: not a regular file")
    size = path.stat().st_size
    if size > MAX_LOG:
        raise ValueError(f"{where}: {size / 1e9:.3g} GB, over the {MAX_LOG / 1e9:g} GB a log may have; "
                         "identify from a part of it (its rows are independent equations)")
    names = _names(model, columns or {})

    def layout(H, where):
        header_names(H, where, "log")
        taken: dict[str, str] = {}
        for key in SIGNALS:
            for c in names[key]:
                if c in taken:
                    raise ValueError(f"--columns: {key} and {taken[c]} both read column {c!r}")
                taken[c] = key
        for key, prefix in (columns or {}).items():
            stem, digits = prefix.rstrip("0123456789"), prefix[len(prefix.rstrip("0123456789")):]
            extra = f"{prefix}{model.n + 1}" if model.n > 1 or not digits else f"{stem}{int(digits) + 1}"
            if key != "t" and extra in H:
                raise ValueError(f"{where}: column {extra!r} is beyond the {model.n} joint(s) of {model.name}: "
                                 "a log of another model?")
        for key in SIGNALS:
            missing = [c for c in names[key] if c not in H]
            if missing:
                hint = f" (--columns {key}={'NAME' if key == 't' else 'PREFIX'} names another)"
                raise ValueError(f"{where}: no column {missing[0]!r} for {key} of the {model.n}-joint model "
                                 f"{model.name}{hint}; the log has {short(', '.join(H), 160)}")
        return {}

    H, _, D = _rows(path, where, layout, "log")
    col = {c: j for j, c in enumerate(H)}
    get = lambda key: D[[col[c] for c in names[key]]].T  # noqa: E731  (N, n)
    sw = [col[s] for s in model.switches if s in col]
    switches = D[sw].T if model.switches and len(sw) == len(model.switches) else None
    if switches is not None and not np.all((switches == 0) | (switches == 1)):
        i, j = np.argwhere((switches != 0) & (switches != 1))[0]
        raise ValueError(f"{where}: line {i + 2}, column {model.switches[j]!r}: {switches[i, j]!r}; a switch is 0 or 1")
    return Log(D[col[names["t"][0]]], get("q"), get("qdot"), get("F"), get("tau"), switches, where)


def filtered(t: np.ndarray, signal: np.ndarray, hz: float, what: str) -> np.ndarray:
    """``signal`` (N, k) through a zero-phase 4th-order Butterworth low-pass at ``hz``
    (scipy.signal's sosfiltfilt: no delay, the magnitude response squared), the rows taken
    as evenly sampled at the median interval (up to 5 % of the intervals may differ: a run's
    rows at its events; rows at one time are one sample, the first's, the others keeping their
    step from it); one line where they are not, or too few."""
    try:
        from scipy.signal import butter, sosfiltfilt
    except ImportError:
        raise ValueError("--filter-hz needs scipy: pip install 'apfc[identify]' (or scipy)") from None
    times, first, back = np.unique(t, return_index=True, return_inverse=True)
    if len(times) < len(t):  # rows at one time (a sampled run's two a sample, an event's): filtered as one
        head = signal[first][back]  # sample, each row keeping its own step from the first (an event's jump)
        return filtered(times, signal[first], hz, what)[back] + (signal - head)
    dt = np.diff(t)
    h = float(np.median(dt)) if len(dt) else 0.0
    if not h > 0:
        raise ValueError(f"--filter-hz: the log's rows are not spread in time (median interval {h:g} s)")
    off = np.abs(dt - h) > 0.01 * h
    if np.count_nonzero(off) > 0.05 * len(dt):  # a run's CSV: its event rows, two short intervals each
        raise ValueError(f"--filter-hz: the log is not evenly sampled ({np.count_nonzero(off)} of {len(dt)} "
                         f"intervals differ from the median {h:g} s by over 1 %); resample it first")
    nyquist = 0.5 / h
    if not 0 < hz < nyquist:
        raise ValueError(f"--filter-hz: {hz:g} Hz must be above 0 and below the log's Nyquist frequency "
                         f"{nyquist:g} Hz")
    span = float(t[-1] - t[0])
    if hz * span < 1.0:
        raise ValueError(f"--filter-hz: {hz:g} Hz is below one cycle over the log's {span:g} s")
    sos = butter(4, hz / nyquist, output="sos")
    if len(t) <= 3 * (2 * sos.shape[0] + 1):
        raise ValueError(f"--filter-hz: {len(t)} rows are too few to filter ({what})")
    return sosfiltfilt(sos, signal, axis=0)


def guard_band(t: np.ndarray, switches: np.ndarray, seconds: float) -> np.ndarray:
    """The rows kept (a bool mask): those at least ``seconds`` from every change of a switch
    (a contact event's discontinuity, and a filter's ringing about it)."""
    keep = np.ones(len(t), dtype=bool)
    if seconds <= 0 or switches is None or switches.size == 0:
        return keep
    change = np.flatnonzero(np.any(np.diff(np.nan_to_num(switches, nan=0.5), axis=0) != 0, axis=1))
    for i in change:  # the event lies between rows i and i + 1
        keep &= ~((t > t[i] - seconds) & (t < t[i + 1] + seconds))
    return keep


def identify_log(model: Model, log: Log, params: dict[str, float] | None = None, filter_hz: float | None = None,
                 guard: float = 0.0, weights=None):
    """``apfc identify``'s pipeline on a log: q' and F filtered (``filter_hz``), each row's
    switches (the log's, else the model's guards), the rows within ``guard`` seconds of a
    contact event and those on a guard dropped, the least squares solved. Returns the
    Identification and the number of rows dropped."""
    from apfc.identify import identify, modes

    qdot, F = log.qdot, log.F
    if filter_hz is not None:
        qdot, F = (filtered(log.t, a, filter_hz, log.path) for a in (qdot, F))
    switches = log.switches if log.switches is not None else modes(model, log.q, log.qdot, params)
    keep = guard_band(log.t, switches, guard) & ~np.isnan(switches).any(axis=1)
    if not keep.any():
        raise ValueError(f"--guard {guard:g}: every row of the log is within it of a contact event")
    found = identify(model, log.q[keep], qdot[keep], F[keep], log.tau[keep], switches[keep], params, weights)
    return found, int(np.count_nonzero(~keep))
