"""Newton's method on the rest equations, to their round-off.

Where the rest equations' own round-off is larger than the step tolerance (a robot of
1e9 kg, whose forces cancel to 1e-6 N; K_i = 1e-9, whose integral state moves F by 1e-9
of itself), Newton's steps stall at the solution; the iterate of least residual is the
solution where every component of its residual is within ``FLOOR_FACTOR`` of its
round-off floor (``newton``). Where none is found the line says Newton failed, with its
closest residual (``failed_text``): a grid of starts proves nothing.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FLOOR_FACTOR", "failed_text", "newton"]

FLOOR_FACTOR = 8.0  # a residual within this many times its round-off floor is zero


def newton(f, u, iters: int = 60, stall: int = 6):
    """Newton's method on ``f(u) -> (residual, Jacobian)`` (None where not finite) from
    ``u``: (solution or None, its round-off floor or None, the least residual). Converged
    where a step is below 1e-13 of u (no floor); where the residual stops falling first
    (``stall`` iterations without a new least), the iterate of least residual if every
    component is within ``FLOOR_FACTOR`` of its floor (the largest change of the residual
    under 8 perturbations of u by 1 to 4 ulps: the round-off of the equations there)."""
    best_u, best_r, since = None, None, 0
    for _ in range(iters):
        out = f(u)
        if out is None:
            break
        r, Ju = out
        if best_r is None or np.max(np.abs(r)) < np.max(np.abs(best_r)):
            best_u, best_r, since = u.copy(), r, 0
        else:
            since += 1
            if since >= stall:
                break
        try:
            step = np.linalg.solve(Ju, -r)
        except np.linalg.LinAlgError:
            break
        u = u + step
        if not np.all(np.isfinite(u)):
            break
        if np.max(np.abs(step)) <= 1e-13 * max(1.0, np.max(np.abs(u))):
            return u, None, r
    if best_u is None or best_r is None:  # (set together)
        return None, None, None
    floor = _floor(f, best_u, best_r)
    if floor is not None and np.all(np.abs(best_r) <= FLOOR_FACTOR * floor):
        return best_u, floor, best_r
    return None, None, best_r


def failed_text(F_d, starts: int, modes: int, closest, rejected: int, switch_names, tau_max) -> str:
    """The line of an operating-point search that found nothing: what Newton tried, its
    closest miss (least residual, start, mode), how many solutions the guards refused."""
    text = (f"no steady contact with F = F_d = {np.asarray(F_d).tolist()} N found: Newton's method on the rest "
            f"equations (q'' = 0, F = F_d) failed from {starts} start(s) in each of {modes} contact mode(s)")
    if closest is not None:
        res, q, mode = closest
        where = ", ".join(f"{k} = {v:g}" for k, v in zip(switch_names, mode, strict=True)) or "no switches"
        text += (f" (the closest: residual {res:.3g} from q = {', '.join(f'{v:.6g}' for v in q)} in mode {where})")
    if rejected:
        text += (f"; {rejected} solution(s) it did find are out of contact, outside q_range, off F_d or in a mode "
                 "their guards disagree with")
    if tau_max:
        text += f"; or the torque it needs is past tau_max = {tau_max:g}"
    return text


def _floor(f, u, r):
    """The round-off floor of the residual ``r = f(u)[0]``: the largest change of each
    component under 8 perturbations of u by 1 to 4 ulps (a fixed seed: the same each time)."""
    rng = np.random.default_rng(0)
    floor = np.zeros_like(r)
    eps = np.finfo(float).eps
    for _ in range(8):
        du = u * eps * rng.integers(1, 5, len(u)) * rng.choice([-1.0, 1.0], len(u))
        out = f(u + du)
        if out is not None:
            floor = np.maximum(floor, np.abs(out[0] - r))
    return floor if np.any(floor > 0) else None
