"""The base class of every workstation panel.

A panel is one workflow step in the sidebar of the main window (Data, Capture, Rectify, ...). It is a
thin view over core functions: it collects parameters, starts the computation as a background job
through ``self.ctx.jobs.submit`` and shows the result. Computation itself lives in ``btfstudio.core``
so that the command line can reach it too.

To add a panel, create a module ``btfstudio/app/panels/<name>.py`` that defines a subclass of
:class:`Panel` and assigns it to a module-level ``PANEL``::

    from btfstudio.app.panels.base import Panel

    class SegmentPanel(Panel):
        TITLE = "Segment"
        ORDER = 60

        def __init__(self, ctx, parent=None):
            super().__init__(ctx, parent)
            ...  # build widgets; ctx.dataset_changed.connect(self.on_dataset)

    PANEL = SegmentPanel

The main window discovers the module (:func:`btfstudio.app.panels.discover_panels`), lists the panel
in its sidebar when :meth:`Panel.available` returns True, and constructs it as ``PANEL(ctx)``.
"""
from __future__ import annotations

from PySide6.QtWidgets import QWidget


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
