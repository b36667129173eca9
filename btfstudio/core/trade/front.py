"""Non-dominated fronts, their knee, and the three quality presets drawn from a front.

A measured point is a dict with the objectives as numbers (``wall_s``, ``bytes``, an error...). Every
objective is minimised (an accuracy to maximise, such as the adjusted Rand index, is measured as its
complement ``1 - ARI``). A point *dominates* another when it is no worse in both objectives of the pair and
better in at least one; the *front* of a pair is the set of points no other point dominates, sorted by the
first objective. Points whose objectives are missing or not finite, or whose status is ``failed``, never
enter a front (they are reported beside it).

The **knee** of a front is the point farthest below the chord joining its two ends, in coordinates where
both objectives are put on a log scale and then scaled to [0, 1] over the front (a time and an error span
decades; a log scale makes "twice as fast" and "half the error" equal steps). With two points or fewer
there is no bend and the knee is the most accurate end.

:func:`quality_points` names three points of a time–error front: ``best`` (the lowest error; the faster of
equal errors), ``fast`` (the fastest front point whose error is at most ``max(fast_factor × best error,
best error + fast_slack)``: the fastest setting that is still usable) and ``balanced`` (the knee of the front;
the knee of its usable part when the bend lies among the unusable points).
"""
from __future__ import annotations

import math

__all__ = ["dominates", "pareto_front", "knee", "quality_points", "finite_number"]


def finite_number(v) -> bool:
    """Whether ``v`` is a real number that is neither NaN nor infinite (bools are not numbers here)."""
    if isinstance(v, bool) or v is None:
        return False
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _usable(p, x, y) -> bool:
    return p.get("status", "finite") != "failed" and finite_number(p.get(x)) and finite_number(p.get(y))


def dominates(a: dict, b: dict, x: str, y: str) -> bool:
    """Whether point ``a`` dominates ``b`` in the objectives (x, y), both minimised."""
    ax, ay, bx, by = float(a[x]), float(a[y]), float(b[x]), float(b[y])
    return ax <= bx and ay <= by and (ax < bx or ay < by)


def pareto_front(points, x: str, y: str) -> list:
    """The non-dominated points of ``points`` in (x, y), sorted by x then y.

    Exact duplicates in (x, y) are kept once (the first given). O(n log n): sort by x (then y) and keep
    each point whose y is below every y seen so far.
    """
    pts = [p for p in points if _usable(p, x, y)]
    order = sorted(range(len(pts)), key=lambda i: (float(pts[i][x]), float(pts[i][y]), i))
    front, best_y = [], math.inf
    for i in order:
        py = float(pts[i][y])
        if py < best_y:
            front.append(pts[i])
            best_y = py
    return front


def _log_unit(values):
    logs = [math.log10(max(float(v), 1e-300)) for v in values]
    lo, hi = min(logs), max(logs)
    span = hi - lo
    return [(v - lo) / span if span > 0 else 0.0 for v in logs]


def knee(front: list, x: str, y: str):
    """The knee of a front sorted by x (see the module docstring); None for an empty front."""
    if not front:
        return None
    if len(front) <= 2:
        return min(front, key=lambda p: (float(p[y]), float(p[x])))
    u = _log_unit([p[x] for p in front])
    v = _log_unit([p[y] for p in front])
    (x0, y0), (x1, y1) = (u[0], v[0]), (u[-1], v[-1])
    dx, dy = x1 - x0, y1 - y0
    norm = math.hypot(dx, dy) or 1.0
    # signed distance below the chord (the side towards the origin, where both objectives are small)
    dist = [((x1 - x0) * (v[i] - y0) - (u[i] - x0) * (y1 - y0)) / norm for i in range(len(front))]
    # the chord runs from (fast, high error) down to (slow, low error): points under it have dist < 0
    i = min(range(len(front)), key=lambda k: (dist[k], float(front[k][y])))
    if dist[i] >= -1e-6:      # no point bends below the chord: the front is straight or concave
        return min(front, key=lambda p: (float(p[y]), float(p[x])))
    return front[i]


def quality_points(points, time_key: str, error_key: str, *, fast_factor: float = 3.0,
                   fast_slack: float = 0.0) -> dict:
    """``{"fast": point, "balanced": point, "best": point}`` on the (time, error) front of ``points``.

    Empty dict when no point is usable. See the module docstring for the three choices.
    """
    front = pareto_front(points, time_key, error_key)
    if not front:
        return {}
    best = min(front, key=lambda p: (float(p[error_key]), float(p[time_key])))
    e_best = float(best[error_key])
    limit = max(fast_factor * e_best, e_best + fast_slack)
    usable = [p for p in front if float(p[error_key]) <= limit + 1e-15]
    fast = min(usable, key=lambda p: (float(p[time_key]), float(p[error_key])))
    balanced = knee(front, time_key, error_key)
    if balanced is None or float(balanced[error_key]) > limit + 1e-15:   # the bend is in the unusable part
        balanced = knee(usable, time_key, error_key) or best
    return {"fast": fast, "balanced": balanced, "best": best}
