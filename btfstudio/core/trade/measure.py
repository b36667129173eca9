"""What one point of a sweep costs and whether its outputs are sound.

:func:`metered` runs a function and measures its wall time, its CPU time (this process, all threads) and
its peak resident memory (the kernel's high-water mark ``VmHWM``, reset before the call through
``/proc/self/clear_refs``; where that is not possible, :mod:`tracemalloc`'s peak of Python and NumPy
allocations). :func:`check_outputs` looks at every number a point produced and :func:`status_of` classifies
the point:

``finite``
    every output is finite and nothing was flagged;
``flagged``
    the computation said something was wrong with the input: it raised one of our exception types (a clear
    error naming what it expected), emitted a :class:`~btfstudio.core.errors.NumericalWarning`, or returned
    flags of its own (a rectified frame that is not ``ok``, invalid photometric-stereo pixels, model notes).
    Non-finite outputs are acceptable only when flagged;
A point function may meter its own core part (:func:`metered` nests) and return ``wall_s``, ``cpu_s`` and
``peak_mb`` among its metrics: those replace the outer figures (so that evaluating the error is not
counted in the time of the setting).

``failed``
    anything else: an exception that is not ours, or a NaN/inf in the outputs that nothing flagged (a
    *silent* NaN). A failed point never enters a front.
"""
from __future__ import annotations

import math
import os
import time
import tracemalloc
import warnings

import numpy as np

from ..errors import BTFStudioError, NumericalWarning

__all__ = ["metered", "check_outputs", "status_of", "PointError"]


def _hwm_kb() -> int | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _rss_kb() -> int | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_hwm() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


class PointError(Exception):
    """Carries the exception a point raised, with the wall and CPU time it ran for."""

    def __init__(self, exc: BaseException, wall_s: float, cpu_s: float):
        super().__init__(str(exc))
        self.exc, self.wall_s, self.cpu_s = exc, wall_s, cpu_s


def metered(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` measured: returns ``(result, metrics, warnings)``.

    ``metrics`` holds ``wall_s``, ``cpu_s`` and ``peak_mb`` (the peak resident memory above what the process
    held when the call started, MiB; ``peak_source`` says how it was measured); ``warnings`` the messages of
    the :class:`~btfstudio.core.errors.NumericalWarning` s raised meanwhile. An exception is re-raised as
    :class:`PointError` carrying the times.
    """
    use_proc = _reset_hwm()
    base = _rss_kb() if use_proc else None
    if not use_proc or base is None:
        use_proc = False
        tracemalloc.start()
    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", NumericalWarning)
        try:
            result = fn(*args, **kwargs)
        except BaseException as exc:
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            if not use_proc:
                tracemalloc.stop()
            if isinstance(exc, (KeyboardInterrupt, SystemExit, PointError)):
                raise
            from ..errors import Cancelled
            if isinstance(exc, Cancelled):
                raise
            raise PointError(exc, wall, cpu) from exc
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if use_proc:
        peak = max(0, (_hwm_kb() or 0) - base) / 1024.0
        src = "VmHWM"
    else:
        peak = tracemalloc.get_traced_memory()[1] / 2 ** 20
        tracemalloc.stop()
        src = "tracemalloc"
    msgs = [str(w.message) for w in caught if issubclass(w.category, NumericalWarning)]
    return result, {"wall_s": wall, "cpu_s": cpu, "peak_mb": round(peak, 2), "peak_source": src}, msgs


def check_outputs(*outputs) -> dict:
    """Count the numbers in ``outputs`` (arrays, numbers, nested lists/dicts) and the non-finite ones."""
    total = bad = 0

    def visit(o):
        nonlocal total, bad
        if o is None or isinstance(o, (str, bool)):
            return
        if isinstance(o, dict):
            for v in o.values():
                visit(v)
            return
        if isinstance(o, (list, tuple)):
            for v in o:
                visit(v)
            return
        a = np.asarray(o)
        if a.dtype.kind in "fc":
            total += a.size
            bad += int(a.size - np.count_nonzero(np.isfinite(a)))
        elif a.dtype.kind in "iub":
            total += a.size
    for o in outputs:
        visit(o)
    return {"numbers": int(total), "nonfinite": int(bad)}


def status_of(*, error: BaseException | None = None, flags=(), nonfinite: int = 0) -> str:
    """``finite``, ``flagged`` or ``failed`` (see the module docstring)."""
    if error is not None:
        return "flagged" if isinstance(error, BTFStudioError) else "failed"
    if nonfinite and not flags:
        return "failed"
    return "flagged" if flags else "finite"


def finite_metrics(metrics: dict) -> list[str]:
    """The names of the metrics that are numbers but not finite (a front needs them finite)."""
    out = []
    for k, v in metrics.items():
        if isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isfinite(float(v)):
            out.append(k)
    return out


def process_cpus() -> int:
    return os.cpu_count() or 1
