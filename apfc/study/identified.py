"""A study's identification outcome (``apfc sweep --identify``): each run's own log (its rows
of t, q, q', F and tau, as its CSV holds them) given seeded Gaussian noise and identified as
``apfc identify`` would (``apfc.logs.identify_log``), its estimates scored against the run's
true theta*. Axes ``identify.KEY`` set the log's noise, its seed, the filter and the guard
band; the log's length is the run's ``duration``, its sample interval the run's ``dt``."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["COLUMNS", "DEFAULTS", "check", "outcome"]

# identify.KEY: its default; noise_X the standard deviation of the noise added to X (its units)
DEFAULTS = {"noise_q": 0.0, "noise_qdot": 0.0, "noise_F": 0.0, "noise_tau": 0.0, "seed": 0.0, "filter_hz": 0.0,
            "guard": 0.0}
DESCRIBE = ("noise_q, noise_qdot, noise_F, noise_tau (std. dev. of the Gaussian noise added to the log's q, q', F, "
            "tau), seed (of that noise, an integer), filter_hz (0: none) and guard (s)")

COLUMNS = ("ident_rank", "ident_entries", "ident_identified", "ident_max_rel_err", "ident_max_rel_se",
           "ident_covered")


def check(name: str, values) -> str | None:
    """Why an ``identify.KEY`` axis's values cannot be taken (None: they can)."""
    key = name.split(".", 1)[1]
    if key not in DEFAULTS:
        return f"axis {name}: not an identification setting (identify.KEY: {DESCRIBE})"
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return f"axis {name}: {v!r} is not a number"
        if not (math.isfinite(v) and v >= 0):
            return f"axis {name}: {v:g} must be a finite number, 0 or more"
        if key == "seed" and (v != int(v) or v > 2**53):
            return f"axis {name}: a seed is a whole number up to 2^53, got {v!r}"
    return None


def _truth(model, p: np.ndarray, name: str) -> tuple[float, float]:
    """An entry's true value (a switched group's in the switch combination its name gives)
    and the scale its error is measured against (its group's largest |theta*| over the
    combinations; 1 where that is 0)."""
    group, _, mode = name.partition(" [")
    j = list(model.theta_names).index(group)
    s = np.zeros(len(model.switches))
    for part in filter(None, mode.rstrip("]").split(", ")):
        sw, _, v = part.partition(" = ")
        s[model.switches.index(sw)] = float(v)
    at = lambda sv: float(np.array(model.theta(p, sv)).ravel()[j])  # noqa: E731
    values = [at(s)]
    if model.theta_switched[j] and len(model.switches):
        values += [at(np.zeros(len(model.switches))), at(np.ones(len(model.switches)))]
    return values[0], max(abs(v) for v in values) or 1.0


def outcome(settings: dict, result, model, params: dict[str, float]) -> dict:
    """The identification columns of one run: the rank, the entries (unknowns) and how
    many the log identifies, the worst relative error and relative standard error over the
    identified, and the share of them whose 95 % interval (1.96 standard errors) holds the
    truth (empty where no noise is added: the errors are then the run's round-off). Raises
    ValueError (one line) where the log cannot be identified."""
    from apfc.logs import Log, identify_log

    rng = np.random.default_rng(int(settings["seed"]))
    noisy = {}
    for key in ("q", "qdot", "F", "tau"):
        a = np.asarray(getattr(result, key), dtype=float).reshape(len(result.t), -1)
        sd = float(settings[f"noise_{key}"])
        with np.errstate(over="ignore"):  # a noise past the floats: its rows refused, in one line, as any log's
            noisy[key] = a + sd * rng.standard_normal(a.shape) if sd > 0 else a
    noiseless = not any(float(settings[f"noise_{key}"]) > 0 for key in ("q", "qdot", "F", "tau"))
    switches = np.asarray(result.switches, dtype=float)[:, :len(model.switches)]  # the contacts' (not tau_max's)
    log = Log(np.asarray(result.t, dtype=float), noisy["q"], noisy["qdot"], noisy["F"], noisy["tau"], switches,
              "the run's log")
    hz = float(settings["filter_hz"]) or None
    try:
        found, _ = identify_log(model, log, params, hz, float(settings["guard"]))
    except ValueError as err:  # in a study's words: its axes, not the command's flags
        text = str(err).removeprefix("identify: ")
        raise ValueError(text.replace("--filter-hz", "identify.filter_hz").replace("--guard", "identify.guard")) \
            from None
    p = model.params(params)
    errs, ses, covered = [], [], 0
    for name, v, se in zip(found.names, found.theta, found.stderr, strict=True):
        if not np.isfinite(v):
            continue
        want, scale = _truth(model, p, name)
        errs.append(float(abs(v - want) / scale))
        ses.append(float(se / scale))
        covered += bool(abs(v - want) <= 1.96 * se)
    return {"ident_rank": int(found.rank), "ident_entries": len(found.names), "ident_identified": len(errs),
            "ident_max_rel_err": max(errs) if errs else "", "ident_max_rel_se": max(ses) if ses else "",
            "ident_covered": covered / len(errs) if errs and not noiseless else ""}
