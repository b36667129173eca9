"""The base class of every workstation panel.

A panel is one workflow step in the sidebar of the main window (Data, Capture, Rectify, ...). It is a
thin view over core functions: it collects parameters (its controls start from the stage's options
dataclass, :mod:`btfstudio.core.options`; rows built with :mod:`btfstudio.app.forms`), starts the computation
as a background job with :meth:`Panel.run_job` and shows the result. Computation itself lives in
``btfstudio.core`` so that the command line can reach it too.

To add a panel, create a module ``btfstudio/app/panels/<name>.py`` that defines a subclass of
:class:`Panel` and assigns it to a module-level ``PANEL``::

    from btfstudio.app.panels.base import Panel

    class SegmentPanel(Panel):
        TITLE = "Segment"
        ORDER = 60

        def __init__(self, ctx, parent=None):
            super().__init__(ctx, parent)
            ...  # build widgets (btfstudio.app.forms), the job bar (self.job_bar())
            self.follow_dataset()           # on_dataset(ds) now and whenever the dataset changes

        def run(self):
            return self.run_job(segment_path, str(self.ds.path), title="Segmentation", done=self.show)

        def update_controls(self):
            self.run_button.setEnabled(self.ds is not None and not self.running())

    PANEL = SegmentPanel

The main window discovers the module (:func:`btfstudio.app.panels.discover_panels`), lists the panel
in its sidebar when :meth:`Panel.available` returns True, and constructs it as ``PANEL(ctx)``.

Jobs: :meth:`Panel.run_job` is the one way a panel runs its work. It keeps the job in an attribute
(``self.job`` unless another ``slot`` is named; the latest job stays there once it has ended, and
:meth:`Panel.running` says whether it still runs), shows it in the panel's :meth:`job_bar`
(progress, ETA, Cancel), calls :meth:`update_controls` when it starts and ends (so buttons follow the busy
state), logs a failure as ``"<what> failed: <error>"`` and hands it to ``failed``, and tells a
cancellation (``cancelled``) from a failure.
"""
from __future__ import annotations

from PySide6.QtWidgets import (QAbstractButton, QComboBox, QDoubleSpinBox, QLineEdit, QSpinBox, QSplitter,
                               QWidget)

from ...core.errors import BTFStudioError, Cancelled
from ..widgets import MessageBar


def error_text(exc: BaseException, what: str = "") -> str:
    """The message a panel shows for ``exc``: ours as they are (they name the file or device, what was
    expected and what was found); others with their type, after ``what`` (the action that failed)."""
    if isinstance(exc, BTFStudioError):
        text = str(exc)
    else:
        text = f"{type(exc).__name__}: {exc}"
    return f"{what} failed: {text}" if what else text


class Panel(QWidget):
    """A workflow panel of the workstation.

    Parameters
    ----------
    ctx : btfstudio.app.context.AppContext
        The application context: job runner, current dataset, log and settings.
    parent : QWidget, optional
        Parent widget (the main window's stack sets it).

    Attributes
    ----------
    TITLE : str
        Name shown in the sidebar.
    ORDER : int
        Position in the sidebar; panels are sorted by ascending ORDER (Data is 10; leave gaps of 10).
    DESCRIPTION : str
        One-line tooltip for the sidebar entry.
    """

    TITLE: str = ""
    ORDER: int = 1000
    DESCRIPTION: str = ""

    def __init__(self, ctx, parent: QWidget | None = None):
        super().__init__(parent)
        self.ctx = ctx
        self.job = None            # the panel's latest job (see run_job)
        self._job_bar = None
        self._persisted: list = []
        self.setObjectName(f"panel_{type(self).__name__}")
        #: the panel's non-blocking messages (the main window shows it above the panel)
        self.message_bar = MessageBar(self)

    @classmethod
    def available(cls) -> bool:
        """Whether this panel works in this installation (its core modules import, its hardware exists...).

        The sidebar lists only panels whose ``available()`` is True. The default is True; override it
        to probe optional dependencies without raising.
        """
        return True

    def activated(self) -> None:
        """Called each time the panel becomes the visible page of the main window. Default: nothing."""

    def shutdown(self) -> None:
        """Called once when the main window closes: stop timers, release devices. Default: nothing."""

    def submit(self, fn, *args, title: str = "", on_done=None, on_error=None, **kwargs):
        """Shorthand for ``self.ctx.jobs.submit(...)``, titled with the panel name when no title is given."""
        return self.ctx.jobs.submit(fn, *args, title=title or self.TITLE, on_done=on_done,
                                    on_error=on_error, **kwargs)

    # ------------------------------------------------------------------ dataset
    def follow_dataset(self) -> None:
        """Call ``self.on_dataset(ds)`` with the current dataset (when one is open) and whenever it changes."""
        self.ctx.dataset_changed.connect(self.on_dataset)
        if self.ctx.dataset is not None:
            self.on_dataset(self.ctx.dataset)

    def on_dataset(self, ds) -> None:
        """The current dataset changed (None: closed). Panels that call :meth:`follow_dataset` override it."""

    # ------------------------------------------------------------------ jobs
    def job_bar(self):
        """The panel's own view of the job it runs (title, progress, ETA, Cancel; hidden when idle), created
        on first call: put it in the panel's layout. :meth:`run_job` shows its jobs there."""
        if self._job_bar is None:
            from ..jobs import JobBar
            self._job_bar = JobBar(self)
        return self._job_bar

    def running(self, slot: str = "job") -> bool:
        """Whether the job in ``slot`` is queued or running."""
        job = getattr(self, slot, None)
        return job is not None and job.state in ("queued", "running")

    def run_job(self, fn, *args, title: str = "", done=None, failed=None, cancelled=None, what: str = "",
                slot: str = "job", bar: bool = True, cancel_note: str = "", **kwargs):
        """Run ``fn(*args, progress=..., **kwargs)`` in the background as this panel's job; returns the Job.

        The job becomes ``getattr(self, slot)`` (and stays there after it has ended, until the next job of
        the slot; :meth:`running` tells) and is shown in :meth:`job_bar` (unless ``bar`` is False);
        :meth:`update_controls` is called when it starts and once it has ended. At the end ``done(result)``
        is called, or for a failure the message bar and the log get ``"<what> failed: <error>"`` (``what``
        defaults to ``title``) and ``failed(exc)`` is called, or for a cancellation ``cancelled(exc)`` (a job
        shown in the job bar also says "<title>: cancelled" and ``cancel_note``, e.g. how to resume, in the
        message bar).
        """
        if bar:
            self.message_bar.clear()
        def on_done(result):
            try:
                if done is not None:
                    done(result)
            finally:
                self.update_controls()

        def on_error(exc):
            try:
                if isinstance(exc, Cancelled):
                    if bar:
                        self.show_message(f"{title or what or self.TITLE}: cancelled{cancel_note}", "info")
                    if cancelled is not None:
                        cancelled(exc)
                else:
                    self.show_error(exc, what or title or self.TITLE)
                    if failed is not None:
                        failed(exc)
            finally:
                self.update_controls()

        job = self.submit(fn, *args, title=title, on_done=on_done, on_error=on_error, **kwargs)
        job.quiet = not bar          # a quick browsing job: closing the window does not ask about it
        setattr(self, slot, job)
        if bar:
            self.job_bar().follow(job)
        self.update_controls()
        return job

    def cancel_job(self, slot: str = "job") -> None:
        """Ask the job in ``slot`` to stop (its ``cancelled`` callback follows)."""
        job = getattr(self, slot, None)
        if job is not None:
            job.cancel()

    def update_controls(self) -> None:
        """Enable or disable the panel's controls for its state; :meth:`run_job` calls it when a job starts
        and ends. Default: nothing."""

    # ------------------------------------------------------------------ messages
    def show_message(self, text: str, level: str = "error") -> None:
        """Show ``text`` in the panel's message bar (non-blocking) and log it at ``level``
        ('error', 'warning', 'info'; 'success' logs as info)."""
        self.message_bar.show_message(text, level)
        self.ctx.log(f"{self.TITLE}: {text}", "info" if level == "success" else level)

    def show_error(self, exc: BaseException, what: str = "") -> str:
        """Show a failure (see :func:`error_text`) in the message bar and the log; returns the text."""
        text = error_text(exc, what)
        self.show_message(text, "error")
        return text

    def clear_message(self) -> None:
        self.message_bar.clear()

    # ------------------------------------------------------------------ state
    def persist(self, *widgets) -> None:
        """Keep the values of these widgets (spin boxes, combo boxes, check boxes, line edits; each with an
        object name) across sessions: :meth:`save_state` stores them and :meth:`restore_state` sets them."""
        for w in widgets:
            if not w.objectName():
                raise ValueError(f"{type(self).__name__}.persist: {type(w).__name__} needs an object name")
            self._persisted.append(w)

    def _key(self, name: str) -> str:
        return f"panels/{type(self).__name__}/{name}"

    def save_state(self, settings) -> None:
        """Store the splitter positions and the persisted widgets' values under ``panels/<class>/``."""
        for i, sp in enumerate(self.findChildren(QSplitter)):
            settings.setValue(self._key(f"splitter{i}"), sp.saveState())
        for w in self._persisted:
            key = self._key(w.objectName())
            if isinstance(w, (QSpinBox, QDoubleSpinBox)):
                settings.setValue(key, w.value())
            elif isinstance(w, QComboBox):
                settings.setValue(key, w.currentText() if w.isEditable() else str(w.currentData()))
            elif isinstance(w, QAbstractButton):
                settings.setValue(key, bool(w.isChecked()))
            elif isinstance(w, QLineEdit):
                settings.setValue(key, w.text())

    def restore_state(self, settings) -> None:
        """Set the splitters and persisted widgets from what :meth:`save_state` stored (missing keys: unchanged)."""
        for i, sp in enumerate(self.findChildren(QSplitter)):
            v = settings.value(self._key(f"splitter{i}"))
            if v is not None:
                try:
                    sp.restoreState(v)
                except TypeError:
                    pass
        for w in self._persisted:
            v = settings.value(self._key(w.objectName()))
            if v is None:
                continue
            blocked = w.blockSignals(True)   # no jobs at start-up: restoring is not an edit
            try:
                if isinstance(w, QSpinBox):
                    w.setValue(int(v))
                elif isinstance(w, QDoubleSpinBox):
                    w.setValue(float(v))
                elif isinstance(w, QComboBox):
                    if w.isEditable():
                        w.setCurrentText(str(v))
                    else:
                        i = next((k for k in range(w.count()) if str(w.itemData(k)) == str(v)), -1)
                        if i >= 0:
                            w.setCurrentIndex(i)
                elif isinstance(w, QAbstractButton):
                    w.setChecked(v if isinstance(v, bool) else str(v).lower() in ("1", "true"))
                elif isinstance(w, QLineEdit):
                    w.setText(str(v))
            except (TypeError, ValueError):
                pass
            finally:
                w.blockSignals(blocked)
        self.state_restored()

    def state_restored(self) -> None:
        """Called after :meth:`restore_state` set the persisted widgets (without their change signals):
        bring what depends on them up to date. Default: nothing."""
