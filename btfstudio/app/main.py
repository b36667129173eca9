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
from PySide6.QtWidgets import (QApplication, QDialog, QDockWidget, QFileDialog, QLabel, QListWidget,
                               QListWidgetItem, QMainWindow, QMessageBox, QPlainTextEdit, QSplitter,
                               QStackedWidget)

from .. import __version__
from ..core.errors import BTFStudioError
from . import importers
from .context import AppContext
from .dialogs import ImportDialog, SettingsDialog, apply_settings_to_context, show_message, start_import
from .jobs import JobStatusWidget
from .panels import available_panels, skipped as skipped_panels

log = logging.getLogger("btfstudio.app")

ICON_PATH = Path(__file__).resolve().parent.parent / "resources" / "icons" / "btfstudio.svg"

LEVEL_COLOURS = {"debug": "#888888", "info": "#202020", "warning": "#a06000", "error": "#c00000",
                 "critical": "#c00000"}


def app_icon() -> QIcon:
    return QIcon(str(ICON_PATH)) if ICON_PATH.exists() else QIcon()


class LogDock(QDockWidget):
    """A dock showing every message of the context log (``ctx.log`` and Python logging)."""

    def __init__(self, ctx: AppContext, parent=None):
        super().__init__("Log", parent)
        self.setObjectName("log_dock")
        self.ctx = ctx
        self.view = QPlainTextEdit()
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
        splitter = QSplitter(Qt.Horizontal)
        splitter.addWidget(self.sidebar)
        splitter.addWidget(self.stack)
        splitter.setStretchFactor(1, 1)
        splitter.setSizes([180, 1220])
        self.setCentralWidget(splitter)

        self.log_dock = LogDock(self.ctx, self)
        self.addDockWidget(Qt.BottomDockWidgetArea, self.log_dock)
        self.resizeDocks([self.log_dock], [140], Qt.Vertical)
        self.job_status = JobStatusWidget(self.ctx.jobs)
        self.statusBar().addPermanentWidget(self.job_status)
        self.dataset_label = QLabel("No dataset")
        self.statusBar().addWidget(self.dataset_label)

        self.panels = []
        self._build_panels(available_panels() if panels is None else panels)
        self.sidebar.currentRowChanged.connect(self._show_panel)
        if self.sidebar.count():
            self.sidebar.setCurrentRow(0)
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
            self.stack.addWidget(panel)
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

    def show_panel(self, title: str):
        p = self.panel(title)
        self.sidebar.setCurrentRow(self.panels.index(p))
        return p

    @Slot(int)
    def _show_panel(self, row: int) -> None:
        if 0 <= row < len(self.panels):
            self.stack.setCurrentWidget(self.panels[row])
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
            return True
        except BTFStudioError as exc:
            if str(path) in self.ctx.recent_files() or str(Path(path).resolve()) in self.ctx.recent_files():
                self.ctx.remove_recent_file(path)
            show_message(self, "Open dataset", str(exc))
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
        """Import ``src`` in format ``fmt`` into the dataset folder ``out`` as a background job."""
        return start_import(self.ctx, fmt, src, out, parent=self, open_when_done=open_when_done,
                            options=options)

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
            show_message(self, "Export", str(exc), "error")

        return self.ctx.jobs.submit(importers.run_export, fmt.name, str(ds.path), str(dst),
                                    title=f"Export {fmt.label}", on_error=failed,
                                    on_done=lambda p: self.ctx.log(f"exported {ds.path} → {p}"),
                                    **(options or {}))

    @Slot()
    def settings_dialog(self) -> None:
        SettingsDialog(self.ctx, self).exec()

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

    def closeEvent(self, event) -> None:
        self.ctx.settings.setValue("window/geometry", self.saveGeometry())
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
        win.close()
    return code
