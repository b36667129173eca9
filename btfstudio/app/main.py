"""The workstation's main window and entry point.

:func:`run_app` creates the ``QApplication`` and a :class:`MainWindow`: a workflow sidebar (one entry
per available panel, see :mod:`btfstudio.app.panels`), the panel stack, a log dock that also shows
Python logging, a status bar with the active background job (progress, ETA, Cancel), and the File
menu (Open dataset, Import, Recent files, Settings, Quit) and Help menu.
"""
from __future__ import annotations

import html
import logging
import sys
import time
from pathlib import Path

from PySide6.QtCore import QSize, Qt, Slot
from PySide6.QtGui import QAction, QIcon, QKeySequence
from PySide6.QtWidgets import (QApplication, QDialog, QDockWidget, QFileDialog, QFrame, QLabel, QListWidget,
                               QListWidgetItem, QMainWindow, QMessageBox, QPlainTextEdit, QScrollArea, QSplitter,
                               QStackedWidget, QVBoxLayout, QWidget)

from .. import __version__
from ..core.errors import BTFStudioError
from . import importers
from .context import AppContext
from .dialogs import ImportDialog, SettingsDialog, apply_settings_to_context, show_message, start_import
from .jobs import JobStatusWidget
from .widgets import MessageBar
from .panels import available_panels, skipped as skipped_panels

log = logging.getLogger("btfstudio.app")

ICON_PATH = Path(__file__).resolve().parent.parent / "resources" / "icons" / "btfstudio.svg"

LEVEL_COLOURS = {"debug": "#888888", "info": "#202020", "warning": "#a06000", "error": "#c00000",
                 "critical": "#c00000"}


def app_icon() -> QIcon:
    return QIcon(str(ICON_PATH)) if ICON_PATH.exists() else QIcon()


class _LogView(QPlainTextEdit):
    """The log text: a few lines by default, so that a laptop screen keeps its height for the panel."""

    def sizeHint(self):
        return QSize(600, 72)

    def minimumSizeHint(self):
        return QSize(120, 36)


class LogDock(QDockWidget):
    """A dock showing every message of the context log (``ctx.log`` and Python logging)."""

    def __init__(self, ctx: AppContext, parent=None):
        super().__init__("Log", parent)
        self.setObjectName("log_dock")
        self.ctx = ctx
        self.view = _LogView()
        self.view.setReadOnly(True)
        self.view.setMaximumBlockCount(5000)
        self.view.setObjectName("log_view")
        self.setWidget(self.view)
        with ctx._records_lock:
            history = list(ctx.records)
        for created, level, msg, source in history:
            self.append(level, msg, created, source)
        ctx.message_logged.connect(self.append)

    @Slot(str, str, float, str)
    def append(self, level: str, message: str, created: float, source: str = "") -> None:
        stamp = time.strftime("%H:%M:%S", time.localtime(created))
        colour = LEVEL_COLOURS.get(level, "#202020")
        tag = "" if level == "info" else f"{level.upper()}: "
        text = html.escape(message).replace("\n", "<br>")
        self.view.appendHtml(f'<span style="color:#777">{stamp}</span> '
                             f'<span style="color:{colour}">{tag}{text}</span>')

    def text(self) -> str:
        return self.view.toPlainText()


class PanelPage(QWidget):
    """A panel in the main window's stack: its message bar above it, the panel in a scroll area.

    The scroll area lets the window shrink below a panel's comfortable size (a 1280×720 laptop): the panel
    is laid out in the space there is down to its minimum size, and scrolls below that instead of holding
    the whole window larger than the screen."""

    def __init__(self, panel, parent=None):
        super().__init__(parent)
        self.panel = panel
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(2)
        lay.addWidget(panel.message_bar)
        self.scroll = PanelScroll()
        self.scroll.setObjectName(f"scroll_{type(panel).__name__}")
        self.scroll.setFrameShape(QFrame.NoFrame)
        self.scroll.setWidget(panel)
        lay.addWidget(self.scroll, 1)


class PanelScroll(QScrollArea):
    """A scroll area that gives its panel the whole viewport, down to the panel's *minimum* size, and scrolls
    only below that. (Qt's resizable scroll area asks a layout with word-wrapped labels for its preferred
    height for the width, and scrolls long before the panel's controls would stop fitting.)"""

    def setWidget(self, w) -> None:
        super().setWidget(w)
        w.installEventFilter(self)
        self._fit()

    def eventFilter(self, obj, ev) -> bool:
        from PySide6.QtCore import QEvent
        if obj is self.widget() and ev.type() == QEvent.LayoutRequest:
            self._fit()
        return False

    def resizeEvent(self, ev) -> None:
        super().resizeEvent(ev)
        self._fit()

    def _fit(self) -> None:
        w = self.widget()
        if w is None:
            return
        m = w.minimumSizeHint().expandedTo(w.minimumSize())
        vp = self.maximumViewportSize()
        need_h = m.height() > vp.height()
        need_w = m.width() > vp.width() - (self.verticalScrollBar().sizeHint().width() if need_h else 0)
        need_h = need_h or (need_w and m.height() > vp.height() - self.horizontalScrollBar().sizeHint().height())
        W = vp.width() - (self.verticalScrollBar().sizeHint().width() if need_h else 0)
        H = vp.height() - (self.horizontalScrollBar().sizeHint().height() if need_w else 0)
        w.resize(max(W, m.width()), max(H, m.height()))

    @property
    def scrolls(self) -> bool:
        """Whether the panel is larger than the viewport now (a scroll bar is needed)."""
        w = self.widget()
        vp = self.maximumViewportSize()
        m = w.minimumSizeHint().expandedTo(w.minimumSize())
        return m.height() > vp.height() or m.width() > vp.width()


class MainWindow(QMainWindow):
    """The workstation window: workflow sidebar, panel stack, log dock, job status bar, menus.

    Parameters
    ----------
    ctx : AppContext, optional
        Default: a new context with the user's settings.
    panels : list of Panel classes, optional
        Default: :func:`btfstudio.app.panels.available_panels`.
    """

    def __init__(self, ctx: AppContext | None = None, panels: list | None = None, parent=None):
        super().__init__(parent)
        self.ctx = ctx if ctx is not None else AppContext()
        apply_settings_to_context(self.ctx)
        self.setWindowTitle(f"BTF Studio {__version__}")
        self.setWindowIcon(app_icon())
        self.resize(1400, 900)

        self.sidebar = QListWidget()
        self.sidebar.setObjectName("workflow_sidebar")
        self.sidebar.setIconSize(QSize(20, 20))
        self.sidebar.setMinimumWidth(150)
        self.sidebar.setMaximumWidth(240)
        self.stack = QStackedWidget()
        self.stack.setObjectName("panel_stack")
        self.message_bar = MessageBar()      # File-menu actions (open, export) report here, non-blocking
        self.message_bar.setObjectName("window_message_bar")
        right = QWidget()
        rl = QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.setSpacing(2)
        rl.addWidget(self.message_bar)
        rl.addWidget(self.stack, 1)
        splitter = QSplitter(Qt.Horizontal)
        splitter.addWidget(self.sidebar)
        splitter.addWidget(right)
        splitter.setStretchFactor(1, 1)
        splitter.setSizes([180, 1220])
        self.setCentralWidget(splitter)

        self.log_dock = LogDock(self.ctx, self)
        self.addDockWidget(Qt.BottomDockWidgetArea, self.log_dock)
        self.resizeDocks([self.log_dock], [96], Qt.Vertical)
        self.job_status = JobStatusWidget(self.ctx.jobs)
        self.statusBar().addPermanentWidget(self.job_status)
        self.dataset_label = QLabel("No dataset")
        self.statusBar().addWidget(self.dataset_label)

        self.panels = []
        self._build_panels(available_panels() if panels is None else panels)
        self.sidebar.currentRowChanged.connect(self._show_panel)
        if self.sidebar.count():
            last = str(self.ctx.settings.value("window/panel", "") or "")
            titles = self.panel_titles()
            self.sidebar.setCurrentRow(titles.index(last) if last in titles else 0)
        else:
            empty = QLabel("No workflow panels are available in this installation.")
            empty.setAlignment(Qt.AlignCenter)
            self.stack.addWidget(empty)

        self._build_menus()
        self.setAcceptDrops(True)
        self.ctx.dataset_changed.connect(self._on_dataset_changed)
        self.ctx.recent_files_changed.connect(self._rebuild_recent_menu)
        geom = self.ctx.settings.value("window/geometry")
        if geom is not None:
            try:
                self.restoreGeometry(geom)
            except TypeError:
                pass
        state = self.ctx.settings.value("window/state")
        if state is not None:
            try:
                self.restoreState(state)
            except TypeError:
                pass
        for p in self.panels:
            try:
                p.restore_state(self.ctx.settings)
            except Exception as exc:   # stale settings must never stop the workstation
                log.warning("panel %s: restoring its state failed: %s", p.TITLE, exc)
        for name, reason in skipped_panels.items():
            self.ctx.log(f"panel {name} left out: {reason}", "warning")
        self.ctx.log(f"BTF Studio {__version__} ready: {len(self.panels)} panels "
                     f"({', '.join(p.TITLE for p in self.panels) or 'none'})")

    # ------------------------------------------------------------------ panels
    def _build_panels(self, classes) -> None:
        for cls in classes:
            try:
                panel = cls(self.ctx)
            except Exception as exc:  # one broken panel must not stop the workstation
                log.error("panel %s failed to start: %s: %s", getattr(cls, "TITLE", cls), type(exc).__name__, exc)
                continue
            self.panels.append(panel)
            self.stack.addWidget(PanelPage(panel))
            item = QListWidgetItem(cls.TITLE or cls.__name__)
            if getattr(cls, "DESCRIPTION", ""):
                item.setToolTip(cls.DESCRIPTION)
            self.sidebar.addItem(item)

    def panel_titles(self) -> list[str]:
        return [self.sidebar.item(i).text() for i in range(self.sidebar.count())]

    def panel(self, title: str):
        """The panel instance with the given TITLE (KeyError when absent)."""
        for p in self.panels:
            if p.TITLE == title:
                return p
        raise KeyError(title)

    def current_panel(self):
        """The panel shown now (None when there is none)."""
        page = self.stack.currentWidget()
        return getattr(page, "panel", None)

    def show_panel(self, title: str):
        p = self.panel(title)
        self.sidebar.setCurrentRow(self.panels.index(p))
        return p

    @Slot(int)
    def _show_panel(self, row: int) -> None:
        if 0 <= row < len(self.panels):
            self.stack.setCurrentIndex(row)
            self.ctx.settings.setValue("window/panel", self.panels[row].TITLE)
            try:
                self.panels[row].activated()
            except Exception as exc:
                log.error("panel %s: activated() raised %s", self.panels[row].TITLE, exc)

    # ------------------------------------------------------------------- menus
    def _build_menus(self) -> None:
        mb = self.menuBar()
        fm = mb.addMenu("&File")
        self.act_open = QAction("&Open dataset…", self)
        self.act_open.setShortcut(QKeySequence.Open)
        self.act_open.triggered.connect(self.open_dataset_dialog)
        fm.addAction(self.act_open)
        self.import_formats = importers.available_formats()
        self.act_import = QAction("&Import…", self)
        self.act_import.setShortcut(QKeySequence("Ctrl+I"))
        self.act_import.triggered.connect(self.import_dialog)
        self.act_import.setEnabled(bool(self.import_formats))
        if not self.import_formats:
            self.act_import.setToolTip("No format readers are installed (btfstudio.core.formats)")
        fm.addAction(self.act_import)
        self.export_formats = importers.available_exports()
        self.act_export = QAction("&Export…", self)
        self.act_export.setShortcut(QKeySequence("Ctrl+E"))
        self.act_export.triggered.connect(self.export_dialog)
        self.act_export.setEnabled(False)   # enabled while a dataset is open
        fm.addAction(self.act_export)
        self.recent_menu = fm.addMenu("Recent files")
        self._rebuild_recent_menu()
        self.act_close = QAction("&Close dataset", self)
        self.act_close.triggered.connect(self.ctx.close_dataset)
        fm.addAction(self.act_close)
        fm.addSeparator()
        self.act_settings = QAction("&Settings…", self)
        self.act_settings.setShortcut(QKeySequence.Preferences)
        self.act_settings.triggered.connect(self.settings_dialog)
        fm.addAction(self.act_settings)
        fm.addSeparator()
        self.act_quit = QAction("&Quit", self)
        self.act_quit.setShortcut(QKeySequence.Quit)
        self.act_quit.triggered.connect(self.close)
        fm.addAction(self.act_quit)

        vm = mb.addMenu("&View")
        vm.addAction(self.log_dock.toggleViewAction())

        hm = mb.addMenu("&Help")
        self.act_getting_started = QAction("&Getting started", self)
        self.act_getting_started.setShortcut(QKeySequence.HelpContents)
        self.act_getting_started.triggered.connect(self.getting_started)
        hm.addAction(self.act_getting_started)
        self.act_about = QAction("&About BTF Studio", self)
        self.act_about.triggered.connect(self.about)
        hm.addAction(self.act_about)

    @Slot()
    def _rebuild_recent_menu(self, *_):
        self.recent_menu.clear()
        files = self.ctx.recent_files()
        for f in files:
            act = QAction(f, self.recent_menu)
            act.triggered.connect(lambda checked=False, p=f: self.open_dataset(p))
            self.recent_menu.addAction(act)
        if not files:
            act = QAction("(none)", self.recent_menu)
            act.setEnabled(False)
            self.recent_menu.addAction(act)
        else:
            self.recent_menu.addSeparator()
            self.recent_menu.addAction("Clear list", self.ctx.clear_recent_files)

    # ----------------------------------------------------------------- actions
    def open_dataset(self, path) -> bool:
        """Open a dataset folder; on failure show why (and drop it from the recent files)."""
        try:
            self.ctx.open_dataset(path)
            self.message_bar.clear()
            return True
        except BTFStudioError as exc:
            if str(path) in self.ctx.recent_files() or str(Path(path).resolve()) in self.ctx.recent_files():
                self.ctx.remove_recent_file(path)
            self.message_bar.show_message(f"Open dataset failed: {exc}", "error")
            return False

    @Slot()
    def open_dataset_dialog(self) -> None:
        start = self.ctx.setting("paths/open_dir", str(Path.home()), str)
        p = QFileDialog.getExistingDirectory(self, "Open BTF dataset folder", start)
        if p:
            self.ctx.settings.setValue("paths/open_dir", str(Path(p).parent))
            self.open_dataset(p)

    @Slot()
    def import_dialog(self) -> None:
        if not self.import_formats:
            show_message(self, "Import", "No format readers are installed.", "info")
            return
        dlg = ImportDialog(self.ctx, self.import_formats, self)
        if dlg.exec() == QDialog.Accepted:
            self.start_import(dlg.chosen, dlg.src_path, dlg.out_path, options=dlg.options)

    def start_import(self, fmt: importers.ImportFormat, src, out, open_when_done: bool = True,
                     options: dict | None = None):
        """Import ``src`` in format ``fmt`` into the dataset folder ``out`` as a background job (shown in the
        Data panel's job bar too)."""
        job = start_import(self.ctx, fmt, src, out, parent=self, open_when_done=open_when_done, options=options)
        self._follow_in_data(job)
        return job

    def _follow_in_data(self, job) -> None:
        try:
            data = self.panel("Data")
        except KeyError:
            return
        if job is not None and hasattr(data, "follow_job"):
            data.follow_job(job)

    @Slot()
    def export_dialog(self) -> None:
        ds = self.ctx.dataset
        if ds is None or not self.export_formats:
            return
        from PySide6.QtWidgets import QInputDialog
        labels = [f.label for f in self.export_formats]
        label, ok = QInputDialog.getItem(self, "Export dataset", "Format", labels, 0, False)
        if not ok:
            return
        fmt = self.export_formats[labels.index(label)]
        start = str(Path(ds.path).with_suffix(fmt.suffix)) if fmt.suffix else str(Path(ds.path).parent)
        if fmt.target_kind == "folder":
            dst = QFileDialog.getExistingDirectory(self, f"Export to a new {fmt.label} (choose the parent)",
                                                   start)
            dst = str(Path(dst) / (Path(ds.path).stem + "_utia")) if dst else ""
        else:
            dst, _ = QFileDialog.getSaveFileName(self, f"Export as {fmt.label}", start)
        if dst:
            self.start_export(fmt, dst)

    def start_export(self, fmt: importers.ExportFormat, dst, options: dict | None = None):
        """Export the current dataset to ``dst`` in format ``fmt`` as a background job."""
        ds = self.ctx.dataset
        if ds is None:
            raise RuntimeError("no dataset is open")

        def failed(exc):
            self.ctx.log(f"export to {dst} failed: {exc}", "error")
            self.message_bar.show_message(f"Export to {dst} failed: {exc}", "error")

        job = self.ctx.jobs.submit(importers.run_export, fmt.name, str(ds.path), str(dst),
                                   title=f"Export {fmt.label}", on_error=failed,
                                   on_done=lambda p: self.ctx.log(f"exported {ds.path} → {p}"),
                                   **(options or {}))
        self._follow_in_data(job)
        return job

    @Slot()
    def settings_dialog(self) -> None:
        SettingsDialog(self.ctx, self).exec()

    @Slot()
    def getting_started(self):
        """Show the getting-started page (the workflow, the panel and command of each step); returns the dialog."""
        from .help import GettingStartedDialog
        dlg = getattr(self, "_help_dialog", None)
        if dlg is None:
            dlg = self._help_dialog = GettingStartedDialog(self, self.panel_titles())
            dlg.panel_requested.connect(self._help_panel)
        dlg.show()
        dlg.raise_()
        return dlg

    def _help_panel(self, title: str) -> None:
        if title in self.panel_titles():
            self.show_panel(title)

    @Slot()
    def about(self) -> None:
        QMessageBox.about(self, "About BTF Studio",
                          f"<b>BTF Studio {__version__}</b><p>Measurement-to-model workstation for "
                          "Bidirectional Texture Functions: capture, rectify, analyse, model, view.</p>"
                          "<p>The science follows J. Filip, <i>Colour Rough Textures Modelling</i> (2005).</p>"
                          f"<p>Python {sys.version.split()[0]}, Qt {_qt_version()}</p>")

    @Slot(object)
    def _on_dataset_changed(self, ds) -> None:
        self.act_export.setEnabled(ds is not None and bool(self.export_formats))
        if ds is None:
            self.dataset_label.setText("No dataset")
            self.setWindowTitle(f"BTF Studio {__version__}")
        else:
            self.dataset_label.setText(f"{ds.material or Path(ds.path).name}: {ds.n_views}×{ds.n_lights} "
                                       f"images of {ds.height}×{ds.width}")
            self.setWindowTitle(f"BTF Studio {__version__} — {Path(ds.path).name}")
            self.ctx.settings.setValue("startup/last_dataset", str(ds.path))

    # ------------------------------------------------------------ drag and drop
    def dragEnterEvent(self, event) -> None:
        if event.mimeData().hasUrls() and any(u.isLocalFile() for u in event.mimeData().urls()):
            event.acceptProposedAction()

    def dropEvent(self, event) -> None:
        paths = [u.toLocalFile() for u in event.mimeData().urls() if u.isLocalFile()]
        if paths:
            event.acceptProposedAction()
            self.open_paths(paths)

    def open_paths(self, paths) -> list:
        """Open dropped paths: a dataset folder opens; a UTIA folder, UBO2003 zip or UBO2014 file is
        imported into ``<name>.btfd`` beside it (not overwriting anything). Returns what was started:
        'opened' or an import :class:`~btfstudio.app.jobs.Job` per path (None when not recognised)."""
        from ..core.store import is_dataset
        started = []
        fmts = {f.name: f for f in self.import_formats}
        for p in map(Path, paths):
            if is_dataset(p):
                started.append("opened" if self.open_dataset(p) else None)
                continue
            kind = importers.detect_format(p)
            if kind in fmts:
                out = p.parent / (p.stem + ".btfd")
                n = 1
                while out.exists():
                    n += 1
                    out = p.parent / f"{p.stem}-{n}.btfd"
                started.append(self.start_import(fmts[kind], p, out))
            else:
                self.ctx.log(f"{p}: neither a dataset folder nor a file of a known format", "warning")
                started.append(None)
        return started

    def running_jobs(self) -> list:
        """The work that would stop if the window closed now: queued or running jobs, oldest first, except
        the quick ones a panel runs for browsing (``job.quiet``: previews, pixel reads, estimates)."""
        return [j for j in self.ctx.jobs.active if not getattr(j, "quiet", False)]

    def confirm_close(self) -> bool:
        """With jobs running, ask whether to stop them and close (they resume when run again); True: close."""
        jobs = self.running_jobs()
        if not jobs:
            return True
        names = "".join(f"<li>{html.escape(j.title)} ({j.fraction * 100:.0f}%)</li>" for j in jobs)
        box = QMessageBox(QMessageBox.Warning, "Close BTF Studio",
                          f"<b>{len(jobs)} job{'s are' if len(jobs) > 1 else ' is'} still running:</b><ul>{names}"
                          "</ul>Closing stops them after their current step. Captures, rectification, "
                          "simulations and fits keep what they have done and <b>resume</b> where they stopped "
                          "when you run them again (same session or dataset).",
                          QMessageBox.Cancel, self)
        close = box.addButton("Stop and close", QMessageBox.DestructiveRole)
        box.setDefaultButton(QMessageBox.Cancel)
        self._close_box = box
        box.exec()
        self._close_box = None
        return box.clickedButton() is close

    def closeEvent(self, event) -> None:
        if not getattr(self, "_closing_confirmed", False) and not self.confirm_close():
            event.ignore()
            return
        jobs = self.running_jobs()
        if jobs:
            self.ctx.log(f"closing: stopping {len(jobs)} job(s) ({', '.join(j.title for j in jobs)}); "
                         "they resume when run again", "warning")
        self.ctx.settings.setValue("window/geometry", self.saveGeometry())
        self.ctx.settings.setValue("window/state", self.saveState())
        for p in self.panels:
            try:
                p.save_state(self.ctx.settings)
            except Exception as exc:
                log.warning("panel %s: saving its state failed: %s", p.TITLE, exc)
        for p in self.panels:
            try:
                p.shutdown()
            except Exception as exc:
                log.warning("panel %s: shutdown() raised %s", p.TITLE, exc)
        self.ctx.shutdown()
        super().closeEvent(event)


def _qt_version() -> str:
    from PySide6.QtCore import qVersion
    return qVersion()


def _exec(app) -> int:
    """Run the application's event loop (a seam for tests: after ``QApplication.exec()`` has returned
    once, later ``QEventLoop`` waits in the same process no longer deliver queued signals, so tests
    replace this instead of running the real loop)."""
    return int(app.exec())


def run_app(argv=None, dataset=None) -> int:
    """Open the workstation and run the Qt event loop until the window closes.

    Parameters
    ----------
    argv : list of str, optional
        Qt arguments (default: ``sys.argv[:1]``).
    dataset : path, optional
        A dataset folder to open at start.

    Returns
    -------
    int
        The application's exit code.
    """
    argv = list(sys.argv[:1] if argv is None else argv) or ["btfstudio"]
    app = QApplication.instance() or QApplication(argv)
    app.setOrganizationName("BTFStudio")
    app.setApplicationName("BTFStudio")
    app.setApplicationDisplayName("BTF Studio")
    app.setWindowIcon(app_icon())
    win = MainWindow()
    win.show()
    if dataset is not None:
        win.open_dataset(dataset)
    elif win.ctx.setting("startup/reopen_last", False, bool):
        last = win.ctx.setting("startup/last_dataset", None)
        if last and Path(last).exists():
            win.open_dataset(last)
    code = _exec(app)
    if win.isVisible():   # the loop was quit from elsewhere: still save settings and stop the jobs
        win._closing_confirmed = True
        win.close()
    return code
