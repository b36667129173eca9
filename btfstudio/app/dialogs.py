"""Dialogs of the workstation: settings, import; and starting an import job."""
from __future__ import annotations

import logging
import os
from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDialog, QDialogButtonBox, QFileDialog, QFormLayout,
                               QHBoxLayout, QLabel, QLineEdit, QMessageBox, QPushButton, QSpinBox)

from ..core.errors import Cancelled
from . import importers
from .context import AppContext


class SettingsDialog(QDialog):
    """Edits the workstation settings kept in ``ctx.settings``."""

    def __init__(self, ctx: AppContext, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Settings")
        self.ctx = ctx
        form = QFormLayout(self)
        self.threads = QSpinBox()
        self.threads.setRange(1, max(1, os.cpu_count() or 1) * 2)
        self.threads.setValue(ctx.setting("jobs/max_threads", ctx.jobs.pool.maxThreadCount(), int))
        self.threads.setToolTip("Background jobs that may run at once; more wait in a queue")
        form.addRow("Background job threads", self.threads)
        self.max_recent = QSpinBox()
        self.max_recent.setRange(1, 50)
        self.max_recent.setValue(ctx.setting("recent/max", ctx.MAX_RECENT, int))
        form.addRow("Recent files kept", self.max_recent)
        self.restore_last = QCheckBox("Reopen the last dataset at start")
        self.restore_last.setChecked(ctx.setting("startup/reopen_last", False, bool))
        form.addRow("", self.restore_last)
        self.log_level = QComboBox()
        self.log_level.addItems(["debug", "info", "warning", "error"])
        self.log_level.setCurrentText(ctx.setting("log/level", "info", str))
        self.log_level.setToolTip("Lowest level of btfstudio messages shown in the log dock")
        form.addRow("Log level", self.log_level)
        clear = QPushButton("Clear recent files")
        clear.clicked.connect(ctx.clear_recent_files)
        form.addRow("", clear)
        buttons = QDialogButtonBox(QDialogButtonBox.Ok | QDialogButtonBox.Cancel)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        form.addRow(buttons)

    def accept(self) -> None:
        apply_settings(self.ctx, max_threads=self.threads.value(), max_recent=self.max_recent.value(),
                       reopen_last=self.restore_last.isChecked(), log_level=self.log_level.currentText())
        super().accept()


def apply_settings(ctx: AppContext, max_threads: int | None = None, max_recent: int | None = None,
                   reopen_last: bool | None = None, log_level: str | None = None) -> None:
    """Store settings and apply them to the running context (arguments left None are unchanged)."""
    s = ctx.settings
    if max_threads is not None:
        s.setValue("jobs/max_threads", int(max_threads))
    if max_recent is not None:
        s.setValue("recent/max", int(max_recent))
    if reopen_last is not None:
        s.setValue("startup/reopen_last", bool(reopen_last))
    if log_level is not None:
        s.setValue("log/level", str(log_level))
    s.sync()
    apply_settings_to_context(ctx)


def apply_settings_to_context(ctx: AppContext) -> None:
    threads = ctx.setting("jobs/max_threads", None)
    if threads is not None:
        ctx.jobs.pool.setMaxThreadCount(max(1, int(threads)))
    ctx.MAX_RECENT = ctx.setting("recent/max", AppContext.MAX_RECENT, int)
    level = ctx.setting("log/level", "info", str)
    logging.getLogger("btfstudio").setLevel(getattr(logging, level.upper(), logging.INFO))


class ImportDialog(QDialog):
    """Choose a format, a source, the new dataset folder and the import options.

    Picking a source detects its format (``btfstudio.core.formats.detect`` when present), says what it
    holds (``btfstudio.core.formats.describe``, as ``btfstudio info SRC`` does, or why it cannot be read)
    and proposes ``<source>.btfd`` beside it as the dataset folder. :attr:`options` holds the reader options
    (``size``: keep or N / HxW pixels, with ``resize`` 'area' or 'crop'; ``dtype``: storage precision).
    """

    def __init__(self, ctx: AppContext, formats: list[importers.ImportFormat], parent=None):
        super().__init__(parent)
        self.setWindowTitle("Import dataset")
        self.ctx = ctx
        self.formats = formats
        form = QFormLayout(self)
        self.format = QComboBox()
        for f in formats:
            self.format.addItem(f.label, f.name)
        form.addRow("Format", self.format)
        self.src = QLabel("(none)")
        src_btn = QPushButton("Choose source…")
        src_btn.clicked.connect(self._choose_src)
        row = QHBoxLayout()
        row.addWidget(self.src, 1)
        row.addWidget(src_btn)
        form.addRow("Source", row)
        self.contents = QLabel("")
        self.contents.setObjectName("import_contents")
        self.contents.setWordWrap(True)
        form.addRow("Contents", self.contents)
        self.out = QLabel("(none)")
        out_btn = QPushButton("Choose dataset folder…")
        out_btn.clicked.connect(self._choose_out)
        row2 = QHBoxLayout()
        row2.addWidget(self.out, 1)
        row2.addWidget(out_btn)
        form.addRow("New dataset", row2)
        self.size = QLineEdit()
        self.size.setPlaceholderText("keep (or N, or HxW pixels)")
        self.size.setToolTip("Bring every image to this size; empty keeps the source size")
        self.resize_mode = QComboBox()
        self.resize_mode.addItems(["area", "crop"])
        self.resize_mode.setToolTip("area: resample the whole image; crop: keep the texel size, cut the centre")
        row3 = QHBoxLayout()
        row3.addWidget(self.size, 1)
        row3.addWidget(self.resize_mode)
        form.addRow("Image size", row3)
        self.dtype = QComboBox()
        self.dtype.addItems(["float32", "float16"])
        self.dtype.setToolTip("Storage precision of the dataset (float16 halves the disk space)")
        form.addRow("Precision", self.dtype)
        self.buttons = QDialogButtonBox(QDialogButtonBox.Ok | QDialogButtonBox.Cancel)
        self.buttons.accepted.connect(self.accept)
        self.buttons.rejected.connect(self.reject)
        form.addRow(self.buttons)
        self.src_path: str | None = None
        self.out_path: str | None = None
        self._update()

    @property
    def chosen(self) -> importers.ImportFormat:
        return self.formats[self.format.currentIndex()]

    @property
    def options(self) -> dict:
        size = self.size.text().strip()
        opts = {"dtype": self.dtype.currentText(), "resize": self.resize_mode.currentText()}
        if size and size.lower() != "keep":
            opts["size"] = size
        return opts

    def set_source(self, path) -> None:
        """Use ``path`` as the source: detect its format and propose the dataset folder beside it."""
        self.src_path = str(path)
        self.src.setText(self.src_path)
        kind = importers.detect_format(path)
        names = [f.name for f in self.formats]
        if kind in names:
            self.format.setCurrentIndex(names.index(kind))
        self.contents.setText(importers.describe_source(path, kind))
        if self.out_path is None:
            p = Path(path)
            self.set_output(p.parent / (p.stem + ".btfd"))
        self._update()

    def set_output(self, path) -> None:
        self.out_path = str(path)
        self.out.setText(self.out_path)
        self._update()

    def _choose_src(self):
        f = self.chosen
        start = self.ctx.setting("paths/import_dir", str(Path.home()), str)
        if f.source_kind == "folder":
            p = QFileDialog.getExistingDirectory(self, f"{f.label} folder", start)
        else:
            p, _ = QFileDialog.getOpenFileName(self, f"{f.label} file", start, f.file_filter)
        if p:
            self.ctx.settings.setValue("paths/import_dir", str(Path(p).parent))
            self.set_source(p)

    def _choose_out(self):
        start = str(Path(self.src_path).parent) if self.src_path else str(Path.home())
        p, _ = QFileDialog.getSaveFileName(self, "New dataset folder", start)
        if p:
            self.set_output(p)

    def _update(self):
        self.buttons.button(QDialogButtonBox.Ok).setEnabled(bool(self.src_path and self.out_path))


def show_message(parent, title: str, text: str, level: str = "warning") -> QMessageBox | None:
    """Show a message box over ``parent`` without blocking (the caller goes on; the user closes it).

    Errors raised in jobs reach the GUI through callbacks; a blocking ``QMessageBox.warning`` there
    would stall the event loop (and scripted use). Returns the box (None when ``parent`` is None).
    """
    if parent is None:
        return None
    icon = {"info": QMessageBox.Information, "warning": QMessageBox.Warning,
            "error": QMessageBox.Critical}.get(level, QMessageBox.Warning)
    box = QMessageBox(icon, title, text, QMessageBox.Ok, parent)
    box.setAttribute(Qt.WA_DeleteOnClose, True)
    box.setObjectName("btfstudio_message")
    box.open()
    return box


def start_import(ctx: AppContext, fmt: importers.ImportFormat, src, out, parent=None,
                 open_when_done: bool = True, on_done=None, options: dict | None = None):
    """Import ``src`` (format ``fmt``) into the new dataset folder ``out`` as a background job.

    ``options`` go to the reader (those it accepts: ``size``, ``resize``, ``dtype``, ...).

    When the job succeeds the dataset is opened (``open_when_done``) and ``on_done(path)`` called; a
    failure is logged and shown in a message box over ``parent`` (when given).
    """
    def done(path):
        ctx.log(f"imported {src} → {path}")
        if open_when_done:
            try:
                ctx.open_dataset(path)
            except Exception as exc:
                if parent is not None:
                    show_message(parent, "Open dataset", str(exc))
                return
        if on_done is not None:
            on_done(path)

    def failed(exc):
        if isinstance(exc, Cancelled):
            ctx.log(f"import of {src} cancelled", "warning")
        else:
            ctx.log(f"import of {src} failed: {exc}", "error")
            if parent is not None:
                show_message(parent, "Import", str(exc), "error")

    return ctx.jobs.submit(importers.run_import, fmt.name, str(src), str(out),
                           title=f"Import {fmt.label}", on_done=done, on_error=failed, **(options or {}))
