"""Background jobs for the workstation: a Qt runner over :mod:`btfstudio.core.progress`.

A panel starts a computation with::

    job = ctx.jobs.submit(core_function, arg1, arg2, title="Fitting Lafortune model",
                          on_done=self.show_result, on_error=self.show_error, lobes=2)

``core_function(arg1, arg2, progress=Progress, lobes=2)`` then runs in a worker thread of a
:class:`~PySide6.QtCore.QThreadPool`. Its ``progress.update(done, total, message)`` calls reach the GUI
thread as queued signals (coalesced: the GUI sees the newest report, never a backlog), carrying the fraction, message and ETA; :meth:`Job.cancel` sets
the job's :class:`~btfstudio.core.progress.CancelToken`, so the next ``progress.update`` (or
``progress.check()``) raises :class:`~btfstudio.core.errors.Cancelled` inside the worker.

A function without a ``progress`` parameter (nor ``**kwargs``) is called without it: it cannot report
progress or be interrupted, but its result still arrives on the GUI thread.

``on_done(result)`` and ``on_error(exc)`` are always called on the GUI thread. A cancelled job calls
``on_error`` with the :class:`~btfstudio.core.errors.Cancelled` exception (check ``job.state ==
'cancelled'`` or ``isinstance(exc, Cancelled)`` to tell it from a failure). :class:`JobStatusWidget` is
the status-bar view of the active job (title, progress bar, ETA, Cancel button); :class:`JobBar` the same view
inside a panel, of the job that panel started (:meth:`btfstudio.app.panels.base.Panel.run_job`).

Tests use :meth:`Job.wait` / :meth:`JobRunner.wait_all`, which spin the Qt event loop until the job has
ended and its callbacks have run.
"""
from __future__ import annotations

import inspect
import itertools
import logging
import threading
import time
import traceback
from typing import Any, Callable

from PySide6.QtCore import (QCoreApplication, QEventLoop, QObject, QRunnable, QThread, QThreadPool, Qt,
                            Signal, Slot)
from PySide6.QtWidgets import QHBoxLayout, QLabel, QProgressBar, QPushButton, QWidget

from ..core.errors import Cancelled
from ..core.progress import CancelToken, Progress

log = logging.getLogger("btfstudio.app.jobs")

#: Job states. A job is 'queued', then 'running', then one of the three terminal states.
QUEUED, RUNNING, DONE, FAILED, CANCELLED = "queued", "running", "done", "failed", "cancelled"
TERMINAL = (DONE, FAILED, CANCELLED)

_ids = itertools.count(1)


def format_eta(eta: float | None) -> str:
    """Seconds as ``m:ss`` (or ``h:mm:ss``); ``--:--`` when unknown."""
    if eta is None or eta != eta or eta < 0:
        return "--:--"
    s = int(round(eta))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Job(QObject):
    """One background computation. Lives in the GUI thread; its worker emits into it.

    Signals
    -------
    progressed(fraction: float, message: str, eta: object)
        On the GUI thread; ``eta`` is seconds (float) or None while unknown.
    state_changed(state: str)
        'running', 'done', 'failed' or 'cancelled'.
    ended(job: Job)
        Once, after the result or error has been delivered to the callbacks.

    Attributes
    ----------
    id : int
    title : str
    state : str
    fraction, message, eta
        The last progress report.
    result : object
        The function's return value once ``state == 'done'``.
    error : BaseException or None
        The exception once ``state`` is 'failed' or 'cancelled'.
    traceback : str
        Formatted traceback of a failure ('' otherwise).
    started_at, ended_at : float
        ``time.monotonic()`` stamps (None until they happen).
    """

    progressed = Signal(float, str, object)
    state_changed = Signal(str)
    ended = Signal(object)

    # worker-thread -> GUI-thread bridges (connected queued in __init__)
    _w_started = Signal()
    _w_progress = Signal()                      # "new progress is waiting" (coalesced)
    _w_finished = Signal(object, object, str)   # result, error, traceback text

    def __init__(self, fn: Callable, args: tuple, kwargs: dict, title: str = "",
                 on_done: Callable[[Any], None] | None = None,
                 on_error: Callable[[BaseException], None] | None = None,
                 parent: QObject | None = None):
        super().__init__(parent)
        self.id = next(_ids)
        self.fn, self.args, self.kwargs = fn, args, kwargs
        self.title = title or getattr(fn, "__name__", "job")
        self.on_done, self.on_error = on_done, on_error
        self.token = CancelToken()
        self.state = QUEUED
        self.fraction, self.message, self.eta = 0.0, "", None
        self.result: Any = None
        self.error: BaseException | None = None
        self.traceback = ""
        self.submitted_at = time.monotonic()
        self.started_at: float | None = None
        self.ended_at: float | None = None
        self._latest: tuple | None = None          # newest report from the worker, not yet shown
        self._pending = False                        # a _w_progress signal is queued
        self._lock = threading.Lock()
        self._ended_event = threading.Event()
        self._w_started.connect(self._on_started, Qt.QueuedConnection)
        self._w_progress.connect(self._on_progress, Qt.QueuedConnection)
        self._w_finished.connect(self._on_finished, Qt.QueuedConnection)

    # ------------------------------------------------------------------ public
    def cancel(self) -> None:
        """Ask the job to stop: its next ``progress.update``/``check`` raises Cancelled. Thread-safe."""
        if self.state not in TERMINAL:
            self.token.cancel()
            log.info("cancel requested: %s", self.title)

    @property
    def cancel_requested(self) -> bool:
        return self.token.cancelled

    @property
    def is_finished(self) -> bool:
        """True once the job has ended and its callbacks have run (on the GUI thread)."""
        return self._ended_event.is_set()

    @property
    def elapsed(self) -> float:
        if self.started_at is None:
            return 0.0
        return (self.ended_at or time.monotonic()) - self.started_at

    def wait(self, timeout: float = 30.0) -> bool:
        """Block, spinning the Qt event loop, until the job has ended and its callbacks have run.

        For tests and scripts; a panel never waits (it passes ``on_done``). Returns True when the job
        ended within ``timeout`` seconds.
        """
        return _spin_until(lambda: self._ended_event.is_set(), timeout)

    def __repr__(self):
        return f"<Job {self.id} {self.title!r} {self.state} {self.fraction:.0%}>"

    # ------------------------------------------------------------ worker side
    def _run_in_worker(self) -> None:
        progress = Progress(self._report, self.token)
        try:
            self.token.raise_if_cancelled()
            self._w_started.emit()
            if _accepts_progress(self.fn):
                result = self.fn(*self.args, progress=progress, **self.kwargs)
            else:  # a quick function without a progress parameter: run it as it is
                result = self.fn(*self.args, **self.kwargs)
        except BaseException as exc:  # delivered to the GUI thread, never lost in the pool
            tb = "" if isinstance(exc, Cancelled) else traceback.format_exc()
            self._w_finished.emit(None, exc, tb)
        else:
            self._w_finished.emit(result, None, "")

    def _report(self, fraction: float, message: str, eta: float | None) -> None:
        # Coalesce: keep only the newest report; signal the GUI thread only when it has taken the
        # previous one. A worker reporting a million times costs a million tuple stores, not a
        # million queued events, and the newest state always arrives.
        with self._lock:
            self._latest = (float(fraction), str(message), eta)
            if self._pending:
                return
            self._pending = True
        self._w_progress.emit()

    # --------------------------------------------------------------- GUI side
    @Slot()
    def _on_started(self) -> None:
        if self.state == QUEUED:
            self.state = RUNNING
            self.started_at = time.monotonic()
            self.state_changed.emit(RUNNING)

    @Slot()
    def _on_progress(self) -> None:
        with self._lock:
            latest, self._latest, self._pending = self._latest, None, False
        if latest is None or self.state in TERMINAL:
            return
        fraction, message, eta = latest
        self.fraction, self.message, self.eta = fraction, message, eta
        self.progressed.emit(fraction, message, eta)

    @Slot(object, object, str)
    def _on_finished(self, result, error, tb: str) -> None:
        if self.started_at is None:
            self.started_at = time.monotonic()
        self.ended_at = time.monotonic()
        if error is None:
            self.state, self.result = DONE, result
            self.fraction, self.eta = 1.0, 0.0
            self.progressed.emit(1.0, self.message, 0.0)
        else:
            self.state = CANCELLED if isinstance(error, Cancelled) else FAILED
            self.error, self.traceback = error, tb
        self.state_changed.emit(self.state)
        try:
            if self.state == DONE and self.on_done is not None:
                self.on_done(result)
            elif self.state != DONE and self.on_error is not None:
                self.on_error(error)
        except Exception:
            log.error("callback of job %r raised:\n%s", self.title, traceback.format_exc())
        finally:
            self._ended_event.set()
            self.ended.emit(self)


class _Runnable(QRunnable):
    def __init__(self, job: Job):
        super().__init__()
        self.job = job
        self.setAutoDelete(True)

    def run(self):
        self.job._run_in_worker()


class JobRunner(QObject):
    """Runs functions as :class:`Job` s on a thread pool and tracks them.

    Parameters
    ----------
    max_threads : int, optional
        Worker threads (default: ``QThreadPool`` ideal count, at least 1). Jobs beyond it queue.
    parent : QObject, optional

    Signals
    -------
    job_added(job), job_ended(job)
    active_changed(count: int)
        Number of queued or running jobs, after each change.
    """

    job_added = Signal(object)
    job_ended = Signal(object)
    active_changed = Signal(int)

    def __init__(self, max_threads: int | None = None, parent: QObject | None = None):
        super().__init__(parent)
        self.pool = QThreadPool(self)
        if max_threads is not None:
            self.pool.setMaxThreadCount(max(1, int(max_threads)))
        self.jobs: list[Job] = []     # active jobs, oldest first
        self.history: list[Job] = []  # ended jobs, oldest first (capped; see history_limit)
        self.history_limit = 100      # ended jobs remembered (state, timing, error)
        self.keep_results = 5         # of which the newest keep their result object
        self.log_min_seconds = 0.5   # successful jobs shorter than this are logged at debug level

    def submit(self, fn: Callable, *args, title: str = "", on_done: Callable | None = None,
               on_error: Callable | None = None, **kwargs) -> Job:
        """Run ``fn(*args, progress=Progress, **kwargs)`` in a worker thread.

        Parameters
        ----------
        fn : callable
            A core function accepting a ``progress`` keyword (:class:`~btfstudio.core.progress.Progress`).
        *args, **kwargs
            Passed to ``fn``.
        title : str
            Shown in the status bar and log (default: the function's name).
        on_done : callable(result), optional
            Called on the GUI thread with the return value.
        on_error : callable(exc), optional
            Called on the GUI thread with the exception (a Cancelled one when the job was cancelled).
            Without it, failures are logged as errors.

        Returns
        -------
        Job

        Raises
        ------
        RuntimeError
            When called from another thread than the runner's (the GUI thread): a job's signals and
            callbacks belong to the GUI thread, so a worker that wants a follow-up job returns and lets
            its ``on_done`` submit it.
        """
        if QThread.currentThread() is not self.thread():
            raise RuntimeError("JobRunner.submit must be called from the GUI thread "
                               f"(called from {threading.current_thread().name})")
        job = Job(fn, args, kwargs, title=title, on_done=on_done, on_error=on_error, parent=self)
        job.ended.connect(self._on_job_ended)
        self.jobs.append(job)
        log.debug("job started: %s", job.title)
        self.job_added.emit(job)
        self.active_changed.emit(len(self.jobs))
        self.pool.start(_Runnable(job))
        return job

    @property
    def active(self) -> list[Job]:
        """Queued or running jobs, oldest first."""
        return list(self.jobs)

    @property
    def current(self) -> Job | None:
        """The most recently submitted active job (what the status bar shows), or None."""
        return self.jobs[-1] if self.jobs else None

    def cancel_all(self) -> None:
        for job in list(self.jobs):
            job.cancel()

    def wait_all(self, timeout: float = 30.0) -> bool:
        """Block, spinning the event loop, until no job is active. True when that happened in time."""
        return _spin_until(lambda: not self.jobs, timeout)

    def shutdown(self, timeout: float = 10.0) -> bool:
        """Cancel every job and wait for the worker threads (on application exit)."""
        self.cancel_all()
        ok = self.pool.waitForDone(int(timeout * 1000))
        QCoreApplication.processEvents()
        return ok

    @Slot(object)
    def _on_job_ended(self, job: Job) -> None:
        if job in self.jobs:
            self.jobs.remove(job)
        job.fn = job.args = job.kwargs = None      # inputs may be large arrays: let them go
        self.history.append(job)
        for old in self.history[:-self.history_limit]:
            old.deleteLater()
        del self.history[:-self.history_limit]
        for old in self.history[:-self.keep_results]:
            old.result = None                      # results are for the callbacks; keep only recent ones
        if job.state == DONE:   # quick jobs (browsing) would flood the log at info level
            log.log(logging.INFO if job.elapsed >= self.log_min_seconds else logging.DEBUG,
                    "job done: %s (%.1f s)", job.title, job.elapsed)
        elif job.state == CANCELLED:
            log.info("job cancelled: %s", job.title)
        else:
            msg = f"job failed: {job.title}: {type(job.error).__name__}: {job.error}"
            if job.on_error is None:
                log.error("%s\n%s", msg, job.traceback)
            else:
                log.warning(msg)
        self.job_ended.emit(job)
        self.active_changed.emit(len(self.jobs))


def _accepts_progress(fn) -> bool:
    """Whether ``fn`` takes a ``progress`` keyword (explicitly or through ``**kwargs``)."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):   # builtins without a signature: assume the documented contract
        return True
    return "progress" in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def _spin_until(cond: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return False
        QCoreApplication.processEvents(QEventLoop.AllEvents, 20)
        if not cond():
            time.sleep(0.002)
    QCoreApplication.processEvents()
    return True


class JobView(QWidget):
    """One job's title, progress bar, ETA and Cancel button; hidden while it shows no job.

    :class:`JobStatusWidget` (the status bar) shows the runner's newest job; :class:`JobBar` (inside a
    panel, :meth:`btfstudio.app.panels.base.Panel.job_bar`) the job its panel started.
    """

    def __init__(self, parent: QWidget | None = None, bar_width: int = 220):
        super().__init__(parent)
        self.job: Job | None = None
        self._lay = QHBoxLayout(self)
        self._lay.setContentsMargins(4, 0, 4, 0)
        self.title_label = QLabel()
        self.bar = QProgressBar()
        self.bar.setRange(0, 1000)
        self.bar.setFixedWidth(bar_width)
        self.bar.setTextVisible(True)
        self.eta_label = QLabel()
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setToolTip("Cancel the running job")
        self.cancel_button.clicked.connect(self.cancel)
        for w in (self.title_label, self.bar, self.eta_label, self.cancel_button):
            self._lay.addWidget(w)
        self.setVisible(False)

    @Slot()
    def cancel(self) -> None:
        if self.job is not None:
            self.job.cancel()
            self.cancel_button.setEnabled(False)
            self.cancel_button.setText("Cancelling…")

    def show_job(self, job: Job | None) -> None:
        """Show ``job`` (None: nothing, hidden)."""
        if job is not self.job:
            if self.job is not None:
                try:
                    self.job.progressed.disconnect(self._on_progress)
                except (RuntimeError, TypeError):
                    pass
            self.job = job
            if job is not None:
                job.progressed.connect(self._on_progress)
                self.cancel_button.setEnabled(not job.cancel_requested)
                self.cancel_button.setText("Cancelling…" if job.cancel_requested else "Cancel")
                self._on_progress(job.fraction, job.message, job.eta)
        self.setVisible(job is not None)

    @Slot(float, str, object)
    def _on_progress(self, fraction: float, message: str, eta) -> None:
        if self.job is None:
            return
        self.title_label.setText(self.job.title + (f": {message}" if message else ""))
        self.bar.setValue(int(round(fraction * 1000)))
        self.bar.setFormat(f"{fraction * 100:.0f}%")
        self.eta_label.setText(f"ETA {format_eta(eta)}")


class JobStatusWidget(JobView):
    """Status-bar view of the active job: title, progress bar, ETA and a Cancel button.

    Shows the most recently submitted active job (with "+N" when more are queued or running) and
    hides itself when none is active.
    """

    def __init__(self, runner: JobRunner, parent: QWidget | None = None):
        super().__init__(parent)
        self.runner = runner
        self.more_label = QLabel()
        self._lay.insertWidget(3, self.more_label)
        runner.job_added.connect(self._refresh)
        runner.job_ended.connect(self._refresh)
        self._refresh()

    def _refresh(self, *_):
        self.show_job(self.runner.current)
        n = len(self.runner.jobs)
        self.more_label.setText(f"+{n - 1}" if n > 1 else "")


class JobBar(JobView):
    """A panel's own view of the job it started (progress, ETA, Cancel), hidden once the job has ended."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent, bar_width=260)
        self._lay.addStretch(1)              # the bar keeps to the left; the Cancel button its own size
        self.setObjectName("job_bar")

    def follow(self, job: Job) -> None:
        """Show ``job`` until it ends (or until another job is followed)."""
        self.show_job(job)
        job.ended.connect(self._on_ended)

    @Slot(object)
    def _on_ended(self, job) -> None:
        if job is self.job:
            self.show_job(None)
