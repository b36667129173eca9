"""The JSON vocabulary every ``btfstudio bench STAGE --json`` result shares, and the helpers behind it.

Every result (the last stdout line, one JSON object) holds, besides the stage's own figures:

``load_average_at_start``, ``load_average_at_end``
    The 1-minute load average before the stage ran and after (None where the system has none): on a
    shared machine, timings are comparable only with the load they ran under.
``cpus``
    ``os.cpu_count()``.
``baseline``
    What the stage compares itself against *in the same run* (one line; a dict of the baseline's own
    figures may follow under the stage's keys).
``speedup``
    The headline ratio: baseline time over the stage's time for the figure its issue names (None where a
    stage has no timing baseline, e.g. an accuracy-only run).

:func:`measure` adds the load and CPU keys around a stage's ``run(args)`` (``btfstudio bench`` calls it);
the stage sets ``baseline`` and ``speedup`` itself (:func:`speedup` divides safely). :func:`check_vocabulary`
says which shared keys a result lacks.
"""
from __future__ import annotations

import os

__all__ = ["SHARED_KEYS", "load_average", "speedup", "measure", "check_vocabulary"]

SHARED_KEYS = ("load_average_at_start", "load_average_at_end", "cpus", "baseline", "speedup")


def load_average() -> float | None:
    """The 1-minute load average, rounded to 0.01 (None where the system does not report one)."""
    try:
        return round(float(os.getloadavg()[0]), 2)
    except (OSError, AttributeError):
        return None


def speedup(baseline_value, value, digits: int = 2) -> float | None:
    """``baseline_value / value`` rounded (None when either is missing or ``value`` is not positive)."""
    try:
        b, v = float(baseline_value), float(value)
    except (TypeError, ValueError):
        return None
    return round(b / v, digits) if v > 0 and b == b and v == v else None


def measure(run, args) -> dict:
    """``run(args)`` with the shared load and CPU keys added (a stage's own values are kept)."""
    start = load_average()
    result = dict(run(args))
    result.setdefault("load_average_at_start", start)
    result.setdefault("load_average_at_end", load_average())
    result.setdefault("cpus", os.cpu_count())
    result.setdefault("baseline", None)
    result.setdefault("speedup", None)
    return result


def check_vocabulary(result: dict) -> list[str]:
    """The shared keys missing from ``result``."""
    return [k for k in SHARED_KEYS if k not in result]
