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

from PySide6.QtWidgets import QWidget

from ...core.errors import Cancelled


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
        self.setObjectName(f"panel_{type(self).__name__}")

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
                slot: str = "job", bar: bool = True, **kwargs):
        """Run ``fn(*args, progress=..., **kwargs)`` in the background as this panel's job; returns the Job.

        The job becomes ``getattr(self, slot)`` (and stays there after it has ended, until the next job of
        the slot; :meth:`running` tells) and is shown in :meth:`job_bar` (unless ``bar`` is False);
        :meth:`update_controls` is called when it starts and once it has ended. At the end ``done(result)``
        is called, or for a failure the log gets ``"<what> failed: <error>"`` (``what`` defaults to
        ``title``) and ``failed(exc)`` is called, or for a cancellation ``cancelled(exc)``.
        """
        def on_done(result):
            try:
                if done is not None:
                    done(result)
            finally:
                self.update_controls()

        def on_error(exc):
            try:
                if isinstance(exc, Cancelled):
                    if cancelled is not None:
                        cancelled(exc)
                else:
                    self.ctx.log(f"{what or title or self.TITLE} failed: {exc}", "error")
                    if failed is not None:
                        failed(exc)
            finally:
                self.update_controls()

        job = self.submit(fn, *args, title=title, on_done=on_done, on_error=on_error, **kwargs)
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
