"""The Batch panel: a plan's materials × stages, run in process or on a dask cluster, live.

* Choose a plan (TOML, :mod:`btfstudio.batch.plan`) and where it runs: in this process, on N local
  worker processes (``local:N``) or on an existing dask scheduler (``tcp://HOST:PORT``); **Run**
  starts :class:`btfstudio.batch.runner.BatchRun` as the panel's job (its bar shows the tasks done of the
  tasks known; **Cancel** stops it after the tasks in flight; a second run resumes: finished tasks are
  skipped).
* The **grid** has one row per material and one column per stage (the source stage first: simulate,
  rectify, import or check). Each cell shows the state and the tasks done of the tasks known, coloured
  by state, and is updated live from the run's snapshot; a failed cell's tooltip, and the error list
  below, say which task failed and why (the file at fault).

Everything runs through :func:`btfstudio.batch.runner.BatchRun.run`, as ``btfstudio batch`` does.
"""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QBrush, QColor
from PySide6.QtWidgets import (QFileDialog, QGridLayout, QHBoxLayout, QHeaderView, QLabel, QLineEdit, QPlainTextEdit,
                               QPushButton, QTableWidget, QTableWidgetItem, QVBoxLayout)

from ...batch import BatchRun, load_plan
from ...core.errors import BTFStudioError
from ..forms import add_row, combo_box, spin_box
from .base import Panel

#: Cell colours by state.
STATE_COLOURS = {"waiting": "#3a3f44", "running": "#2f6690", "done": "#2e7d32", "failed": "#b23b3b",
                 "blocked": "#7a5c2e", "cancelled": "#5f5f5f"}


def cell_text(cell: dict) -> str:
    """What a grid cell shows: the state, tasks done / known, and failures."""
    t = f"{cell['state']}  {cell['done']}/{cell['tasks']}" if cell["tasks"] else cell["state"]
    if cell.get("failed"):
        t += f"  ({cell['failed']} failed)"
    return t


class BatchPanel(Panel):
    """Run a batch plan and watch every material × stage."""

    TITLE = "Batch"
    ORDER = 90
    DESCRIPTION = "Many materials through many stages, in process or on a dask cluster"

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.plan = None
        self.run_ = None
        self.report = None
        self.snapshot = None
        self.timer = QTimer(self)
        self.timer.setInterval(200)
        self.timer.timeout.connect(self.refresh)
        self._build()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        form = QGridLayout()
        form.addWidget(QLabel("Plan"), 0, 0)
        self.plan_edit = QLineEdit(str(self.ctx.settings.value("batch/plan", "") or ""))
        self.plan_edit.setPlaceholderText("batch plan (TOML: [[sources]] and [stages.*]; see docs/batch.md)")
        self.plan_edit.editingFinished.connect(self.load_plan)
        form.addWidget(self.plan_edit, 0, 1)
        b = QPushButton("Browse…")
        b.clicked.connect(self._browse)
        form.addWidget(b, 0, 2)

        row = QHBoxLayout()
        self.where_combo = add_row(row, "Run on", combo_box(
            [("in-process", "this process"), ("local", "local workers"), ("address", "a dask scheduler")],
            tooltip="this process (all cores), N local worker processes (cores / N threads each), or an existing "
                    "dask scheduler whose workers see the plan's paths", name="where_combo"))
        self.where_combo.currentIndexChanged.connect(self._where_changed)
        self.workers_spin = spin_box(1, 256, 2, suffix=" workers", tooltip="local worker processes (local:N)")
        row.addWidget(self.workers_spin)
        self.address_edit = QLineEdit("tcp://127.0.0.1:8786")
        self.address_edit.setPlaceholderText("tcp://HOST:PORT")
        row.addWidget(self.address_edit)
        row.addStretch(1)
        self.run_button = QPushButton("Run")
        self.run_button.setObjectName("run_button")
        self.run_button.setToolTip("run the plan; a rerun resumes (finished tasks are skipped)")
        self.run_button.clicked.connect(lambda: self.start())
        row.addWidget(self.run_button)

        self.status_label = QLabel("No plan")
        self.status_label.setObjectName("status_label")
        self.status_label.setWordWrap(True)
        self.status_label.setTextInteractionFlags(Qt.TextSelectableByMouse)

        self.grid = QTableWidget(0, 0)
        self.grid.setObjectName("batch_grid")
        self.grid.setEditTriggers(QTableWidget.NoEditTriggers)
        self.grid.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
        self.grid.verticalHeader().setDefaultSectionSize(30)

        self.errors = QPlainTextEdit()
        self.errors.setObjectName("errors")
        self.errors.setReadOnly(True)
        self.errors.setPlaceholderText("errors of failed tasks appear here")
        self.errors.setMaximumHeight(130)

        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addLayout(row)
        lay.addWidget(self.job_bar())
        lay.addWidget(self.status_label)
        lay.addWidget(self.grid, 1)
        lay.addWidget(QLabel("Errors"))
        lay.addWidget(self.errors)
        self._where_changed()
        if self.plan_edit.text():
            self.load_plan()
        self.update_controls()

    def _where_changed(self, *_):
        w = self.where_combo.currentData()
        self.workers_spin.setVisible(w == "local")
        self.address_edit.setVisible(w == "address")

    def _browse(self) -> None:
        f = QFileDialog.getOpenFileName(self, "Batch plan", self.plan_edit.text(), "Batch plans (*.toml)")[0]
        if f:
            self.plan_edit.setText(f)
            self.load_plan()

    # ------------------------------------------------------------------ plan
    def scheduler(self) -> str | None:
        """The scheduler string of the current choice (None = in process)."""
        w = self.where_combo.currentData()
        if w == "local":
            return f"local:{self.workers_spin.value()}"
        if w == "address":
            return self.address_edit.text().strip()
        return None

    def set_plan(self, path) -> None:
        self.plan_edit.setText(str(path))
        self.load_plan()

    def load_plan(self) -> bool:
        text = self.plan_edit.text().strip()
        if not text:
            return False
        try:
            self.plan = load_plan(text)
        except BTFStudioError as exc:
            self.plan = None
            self.status_label.setText(f"<b>Cannot read the plan:</b> {exc}")
            self.grid.setRowCount(0)
            return False
        self.ctx.settings.setValue("batch/plan", text)
        self._setup_grid([s.name for s in self.plan.sources], self.plan.columns())
        for r, src in enumerate(self.plan.sources):
            self.grid.verticalHeaderItem(r).setToolTip(src.describe())
        self.status_label.setText(f"{len(self.plan.sources)} materials × {len(self.plan.columns())} stages; "
                                  f"work folder {self.plan.workdir}")
        return True

    def _setup_grid(self, materials, columns) -> None:
        self.grid.clear()
        self.grid.setRowCount(len(materials) + 1)
        self.grid.setColumnCount(len(columns))
        self.grid.setHorizontalHeaderLabels(columns)
        self.grid.setVerticalHeaderLabels(list(materials) + ["all"])
        for r in range(len(materials)):
            for c in range(len(columns)):
                self._set_cell(r, c, {"state": "waiting", "tasks": 0, "done": 0, "failed": 0, "error": None})
        for c in range(len(columns)):
            self._set_total(c, {"done": 0, "total": 0, "failed": 0, "states": {"waiting": len(materials)}})

    def _set_total(self, c: int, agg: dict) -> None:
        """The last row: one stage over all materials (tasks done / known, materials by state)."""
        r = self.grid.rowCount() - 1
        item = self.grid.item(r, c)
        if item is None:
            item = QTableWidgetItem()
            item.setTextAlignment(Qt.AlignCenter)
            self.grid.setItem(r, c, item)
        states = ", ".join(f"{n} {st}" for st, n in sorted(agg["states"].items()))
        item.setText(f"{agg['done']}/{agg['total']} tasks · {states}")
        frac = agg["done"] / agg["total"] if agg["total"] else 0.0
        item.setBackground(QBrush(QColor(40, int(60 + 60 * frac), 70)))
        item.setForeground(QBrush(QColor("#f0f0f0")))

    def _set_cell(self, r: int, c: int, cell: dict) -> None:
        item = self.grid.item(r, c)
        if item is None:
            item = QTableWidgetItem()
            item.setTextAlignment(Qt.AlignCenter)
            self.grid.setItem(r, c, item)
        item.setText(cell_text(cell))
        item.setBackground(QBrush(QColor(STATE_COLOURS.get(cell["state"], "#3a3f44"))))
        item.setForeground(QBrush(QColor("#f0f0f0")))
        item.setToolTip(cell.get("error") or "")
        item.setData(Qt.UserRole, cell["state"])

    def cell_state(self, material: str, column: str) -> str:
        """The state shown for a material × stage (for tests and scripts)."""
        r = [self.grid.verticalHeaderItem(i).text() for i in range(self.grid.rowCount())].index(material)
        c = [self.grid.horizontalHeaderItem(i).text() for i in range(self.grid.columnCount())].index(column)
        return self.grid.item(r, c).data(Qt.UserRole)

    # ------------------------------------------------------------------ running
    def start(self):
        """Run the plan in a background job; returns the Job (None without a plan or while one runs)."""
        if self.running() or not self.load_plan():      # (re-read: the file may have changed)
            return None
        self.report = None
        self.errors.clear()
        self.run_ = BatchRun(self.plan, self.scheduler())
        job = self.run_job(self.run_.run, title=f"Batch {Path(self.plan_edit.text()).name}", done=self._done,
                           failed=self._failed, cancelled=self._cancelled, what="Batch")
        self.status_label.setText(f"running on {self.scheduler() or 'this process'}…")
        self.timer.start()
        return job

    def cancel(self) -> None:
        """Stop after the tasks in flight (the finished ones are kept: Run resumes)."""
        if self.running():
            self.cancel_job()
            self.status_label.setText("cancelling after the tasks in flight…")

    def update_controls(self) -> None:
        self.run_button.setEnabled(self.plan is not None and not self.running())

    def refresh(self) -> None:
        """Show the run's latest snapshot in the grid."""
        if self.run_ is None:
            return
        snap = self.run_.snapshot()
        self.snapshot = snap
        mats = list(snap["materials"])
        for r, m in enumerate(mats):
            for c, col in enumerate(snap["columns"]):
                self._set_cell(r, c, snap["materials"][m][col])
        for c, col in enumerate(snap["columns"]):
            self._set_total(c, snap["stages"][col])
        errs = [f"{m} / {col}: {cell['error']}" for m in mats for col, cell in snap["materials"][m].items()
                if cell["error"] and cell["state"] == "failed"]
        text = "\n".join(errs)
        if text != self.errors.toPlainText():
            self.errors.setPlainText(text)
        if self.running():
            self.status_label.setText(f"running on {self.scheduler() or 'this process'}: {snap['done']}/{snap['total']} "
                                      f"tasks known, {snap['elapsed']:.1f} s")

    def _finish(self) -> None:
        self.timer.stop()
        self.refresh()

    def _done(self, report) -> None:
        self.report = report
        self._finish()
        t = report["tasks"]
        failed = [m for m, d in report["materials"].items() if not d["ok"]]
        self.status_label.setText(
            f"<b>{'done' if report['ok'] else 'done with failures'}</b>: {t['tasks']} tasks, {t['ran']} ran, "
            f"{t['done_before']} done before, {t['failed']} failed, {report['seconds']:.1f} s on "
            f"{report['scheduler']}" + (f"; failed: {', '.join(failed)}" if failed else ""))
        self.ctx.log(f"batch {self.plan_edit.text()}: {t['ran']} tasks ran, {t['failed']} failed",
                     "warning" if failed else "info")

    def _failed(self, exc) -> None:
        self._finish()
        self.status_label.setText(f"<b>batch failed:</b> {exc}")

    def _cancelled(self, exc) -> None:
        self._finish()
        self.status_label.setText("<b>cancelled</b>: finished tasks are kept; Run again to resume")

    def shutdown(self) -> None:
        self.timer.stop()
        self.cancel_job()


PANEL = BatchPanel
