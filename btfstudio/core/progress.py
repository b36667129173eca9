"""Long computations as cancellable tasks that report progress.

A core function that may run long takes ``progress`` (a :class:`Progress` or ``None``) and calls
``progress.update(done, total, message)``; that call raises :class:`~btfstudio.core.errors.Cancelled`
when the caller has cancelled. The CLI passes a terminal bar, the GUI a Qt job, tests ``None``.
Resumable tasks keep their state on disk (see the capture journal and dataset write mask).
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Callable

from .errors import Cancelled


class CancelToken:
    def __init__(self):
        self._event = threading.Event()

    def cancel(self) -> None:
        self._event.set()

    @property
    def cancelled(self) -> bool:
        return self._event.is_set()

    def raise_if_cancelled(self) -> None:
        if self._event.is_set():
            raise Cancelled("cancelled by the user")


class Progress:
    """Progress sink with cancellation. ``callback(fraction, message, eta_s)`` is optional."""

    def __init__(self, callback: Callable[[float, str, float | None], None] | None = None,
                 cancel: CancelToken | None = None):
        self.callback = callback
        self.cancel = cancel or CancelToken()
        self.t0 = time.monotonic()
        self.fraction = 0.0
        self.message = ""

    def update(self, done: float, total: float, message: str = "") -> None:
        self.cancel.raise_if_cancelled()
        frac = 0.0 if total <= 0 else min(1.0, max(0.0, done / total))
        self.fraction, self.message = frac, message
        el = time.monotonic() - self.t0
        eta = (el / frac - el) if frac > 1e-6 else None
        if self.callback is not None:
            self.callback(frac, message, eta)

    def check(self) -> None:
        self.cancel.raise_if_cancelled()

    def sub(self, start: float, stop: float) -> "SubProgress":
        """A view reporting into the fraction range [start, stop] of this progress."""
        return SubProgress(self, start, stop)


class SubProgress(Progress):
    def __init__(self, parent: Progress, start: float, stop: float):
        self.parent, self.start, self.stop = parent, start, stop
        self.cancel = parent.cancel
        self.callback = None
        self.t0 = time.monotonic()

    def update(self, done, total, message=""):
        frac = 0.0 if total <= 0 else min(1.0, max(0.0, done / total))
        self.parent.update(self.start + (self.stop - self.start) * frac, 1.0, message)


def report(progress: Progress | None, done, total, message: str = "") -> None:
    if progress is not None:
        progress.update(done, total, message)


class TerminalBar:
    """A progress bar with ETA on stderr, for the CLI."""

    def __init__(self, label: str = "", stream=None, min_interval: float = 0.2):
        self.label = label
        self.stream = stream or sys.stderr
        self.min_interval = min_interval
        self._last = 0.0
        self.enabled = True

    def __call__(self, fraction: float, message: str, eta: float | None) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if fraction < 1.0 and now - self._last < self.min_interval:
            return
        self._last = now
        width = 28
        fill = int(round(width * fraction))
        eta_s = "--:--" if eta is None else f"{int(eta // 60):02d}:{int(eta % 60):02d}"
        line = f"\r{self.label} [{'#' * fill}{'.' * (width - fill)}] {fraction * 100:5.1f}% ETA {eta_s} {message[:40]:<40}"
        self.stream.write(line)
        if fraction >= 1.0:
            self.stream.write("\n")
        self.stream.flush()


def terminal_progress(label: str = "", quiet: bool = False) -> Progress:
    bar = TerminalBar(label)
    bar.enabled = not quiet
    return Progress(bar)
