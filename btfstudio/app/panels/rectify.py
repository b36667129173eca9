"""The Rectify panel: raw capture frames -> head-on BTF dataset (thesis sec. 3.3, sub-pixel).

* Choose a capture session and the output dataset, the rectified size and the detection method;
  **Rectify session** runs :func:`btfstudio.core.rectify.batch.rectify_session` in a background job
  (progress, ETA, cancel; a second run continues: only new or re-taken frames are processed).
* The **frames** list shows every frame of the session with its status (ok / flagged / pending) and
  flags; the **flagged** list only the frames kept out of the dataset.
* Clicking a frame shows the raw frame with the detected markers (green, with ids) or Hough lines
  (orange) and the sample outline (cyan), and the rectified result beside it, with its statistics
  (:func:`btfstudio.core.rectify.batch.inspect_frame`).
* The **statistics** line summarises the run: frames written and flagged, residual RMSE, predicted
  registration error, blur, methods.

All computation is in :mod:`btfstudio.core.rectify.frame` and :mod:`btfstudio.core.rectify.batch`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (QCheckBox, QFileDialog, QGridLayout, QHBoxLayout, QLabel, QLineEdit,
                               QListWidget, QListWidgetItem, QPushButton, QVBoxLayout, QWidget)

from ...core.colour import to_srgb8
from ...core.errors import BTFStudioError, Cancelled
from ...core.rectify.frame import RectifyParams
from ...core.rectify.batch import frame_overview, inspect_frame, rectify_session, session_records
from ...core.rectify.session import open_session_or_folder as _open_session
from ..forms import add_row, caption, column, combo_box, spin_box, splitter
from ..widgets import ImageCanvas
from .base import Panel


class RectifyPanel(Panel):
    """Rectify a capture session and inspect every frame's detection, result and flags."""

    TITLE = "Rectify"
    ORDER = 25
    DESCRIPTION = "Find the holder in each raw frame, fit the homography, warp to head-on textures"
    #: the options the controls start from (those it does not show are passed as they are)
    DEFAULTS = RectifyParams()

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.root: Path | None = None
        self.records: list[dict] = []
        self.rows: list[dict] = []
        self.summary: dict | None = None
        self.inspect_job = None
        self.inspected: dict | None = None
        self._build()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        form = QGridLayout()
        self.session_edit = add_row(form, "Session", QLineEdit(), row=0)
        self.session_edit.setPlaceholderText("capture session folder (journal.jsonl + frames/); Capture offers its last")
        self.session_edit.editingFinished.connect(self._session_typed)
        b = QPushButton("Browse…")
        b.clicked.connect(self._browse_session)
        form.addWidget(b, 0, 2)
        self.out_edit = add_row(form, "Output dataset", QLineEdit(), row=1)
        self.out_edit.setPlaceholderText("dataset folder to create or continue (*.btfd); follows the session")
        self.out_edit.textEdited.connect(self._out_typed)
        self.out_edit.editingFinished.connect(self._refresh_rows)
        b2 = QPushButton("Browse…")
        b2.clicked.connect(self._browse_out)
        form.addWidget(b2, 1, 2)
        self.offer_label = caption("")
        self.offer_label.setObjectName("offer_label")
        form.addWidget(self.offer_label, 2, 0, 1, 3)

        opts = QHBoxLayout()
        d = self.DEFAULTS
        self.size_spin = add_row(opts, "Size", spin_box(16, 4096, d.size, suffix=" px", name="size_spin"))
        self.method_combo = add_row(opts, "Method", combo_box(
            [("auto", "markers, else Hough lines"), ("markers", "ArUco markers"), ("hough", "Hough lines (thesis)")],
            current=d.method, name="method_combo"))
        self.colour_combo = add_row(opts, "Colour", combo_box(
            [("wb", "white-balanced"), ("raw", "camera raw RGB")], current="wb", name="colour_combo",
            tooltip="white-balanced: the as-shot white balance applied (neutral greys look grey); camera raw: the "
                    "sensor's own RGB (looks green-yellow). The dataset records which (its colour space)."))
        from ..quality import connect_quality, quality_combo
        self.quality_combo = add_row(opts, "Quality", quality_combo("rectify"))
        connect_quality(self, self.quality_combo, lambda t: t == "rectify")
        self.open_check = QCheckBox("open the dataset when done")
        self.open_check.setObjectName("open_check")
        self.open_check.setChecked(True)
        opts.addWidget(self.open_check)
        opts.addStretch(1)
        self.run_button = QPushButton("Rectify session")
        self.run_button.setObjectName("run_button")
        self.run_button.clicked.connect(lambda: self.run_rectify())
        opts.addWidget(self.run_button)
        self.persist(self.size_spin, self.method_combo, self.colour_combo, self.open_check)

        self.stats_label = caption("No session")
        self.stats_label.setObjectName("stats_label")

        # images
        self.raw_canvas = ImageCanvas(min_size=140)
        self.raw_canvas.placeholder = "click a frame"
        self.rect_canvas = ImageCanvas(min_size=120)
        self.rect_canvas.placeholder = "rectified result"
        self.frame_label = caption(" ")
        imgs = QWidget()
        il = QGridLayout(imgs)
        il.setContentsMargins(0, 0, 0, 0)
        il.addWidget(caption("Raw frame with the detected holder (markers green, Hough lines orange, outline cyan)"),
                     0, 0)
        il.addWidget(caption("Rectified (head-on, +x right, +y up)"), 0, 1)
        il.addWidget(self.raw_canvas, 1, 0)
        il.addWidget(self.rect_canvas, 1, 1)
        il.setColumnStretch(0, 3)
        il.setColumnStretch(1, 2)
        il.setRowStretch(1, 1)
        il.addWidget(self.frame_label, 2, 0, 1, 2)

        # lists
        lists, ll = column()
        ll.addWidget(QLabel("Frames"))
        self.frame_list = QListWidget()
        self.frame_list.setObjectName("frame_list")
        self.frame_list.currentRowChanged.connect(self._on_frame_row)
        ll.addWidget(self.frame_list, 3)
        ll.addWidget(QLabel("Flagged frames (kept out of the dataset)"))
        self.flag_list = QListWidget()
        self.flag_list.setObjectName("flag_list")
        self.flag_list.currentRowChanged.connect(self._on_flag_row)
        ll.addWidget(self.flag_list, 2)
        lists.setMinimumWidth(220)

        split = splitter(Qt.Horizontal, imgs, lists, stretch=(3, 1), sizes=(820, 320))
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addLayout(form)
        lay.addLayout(opts)
        lay.addWidget(self.stats_label)
        lay.addWidget(self.job_bar())
        lay.addWidget(split, 1)
        self.ctx.handoff_changed.connect(self._on_handoff)
        start = self.ctx.offered("session") or str(self.ctx.settings.value("rectify/session", "") or "")
        if start:
            self.set_session(start, self._remembered_out(start))

    # ------------------------------------------------------------------ hand-offs
    def _on_handoff(self, kind: str, value) -> None:
        if kind == "session" and value and not self.running():
            self.set_session(value)
            self.offer_label.setText(f"Session offered by Capture: {value}")

    def default_out(self, session) -> Path:
        """The dataset a session is rectified into by default: ``<session>-rectified.btfd`` beside it."""
        p = Path(session)
        return p.with_name(p.name + "-rectified.btfd")

    def _remembered_out(self, session) -> str | None:
        """The output the user chose for this session before (None: the default)."""
        try:
            key = "rectify/out_for/" + str(Path(session).resolve()).replace("/", "|")
        except OSError:
            return None
        v = self.ctx.settings.value(key)
        return str(v) if v else None

    def _out_typed(self, _text) -> None:
        self._out_user = True

    def _session_typed(self) -> None:
        text = self.session_edit.text().strip()
        if text and (self.root is None or Path(text).resolve() != self.root.resolve()):
            self.set_session(text)

    def _browse_session(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Capture session", self.session_edit.text())
        if d:
            self.session_edit.setText(d)
            self.load_session()

    def _browse_out(self) -> None:
        d = QFileDialog.getSaveFileName(self, "Output dataset", self.out_edit.text() or "rectified.btfd")[0]
        if d:
            self.out_edit.setText(d)
            self._out_user = True
            self._refresh_rows()
            if self.root is not None:
                self._describe_out()

    # ------------------------------------------------------------------ session
    def set_session(self, session, out=None) -> None:
        """Point the panel at a session folder and its output dataset: ``out`` when given, else the one
        chosen for this session before, else ``<session>-rectified.btfd``. The output always follows the
        session (a dataset of another session is never kept)."""
        self.session_edit.setText(str(session))
        out = out or self._remembered_out(session) or self.default_out(session)
        self.out_edit.setText(str(out))
        self._out_user = False
        self.summary = None
        self.load_session()

    def load_session(self) -> None:
        text = self.session_edit.text().strip()
        if not text:
            return
        try:
            self.root, self.records = session_records(_open_session(text))
        except BTFStudioError as exc:
            self.root, self.records = None, []
            self.stats_label.setText(f"<b>Cannot read the session:</b> {exc}")
            self.show_error(exc, "Reading the session")
            self.frame_list.clear()
            self.flag_list.clear()
            self._update_controls()
            return
        self.clear_message()
        self.ctx.settings.setValue("rectify/session", text)
        if not self.out_edit.text().strip():
            self.out_edit.setText(str(self.default_out(text)))
        self._refresh_rows()
        if self.summary is None:
            self._describe_out()
        self._update_controls()

    def _describe_out(self) -> None:
        """What the output folder holds for this session: new, or how many of its frames it already has."""
        out = Path(self.out_edit.text().strip()) if self.out_edit.text().strip() else None
        done = sum(r["status"] == "ok" for r in self.rows)
        where = "a new dataset" if out is None or not out.exists() else f"{out.name}"
        self.stats_label.setText(f"{len(self.records)} frames in {self.root.name}; output {where}"
                                 + (f": {done} of them already rectified there (Rectify continues)" if done else ""))

    def _refresh_rows(self) -> None:
        out = self.out_edit.text().strip() or None
        self.rows = frame_overview(self.records, out)
        self.frame_list.blockSignals(True)
        self.flag_list.blockSignals(True)
        self.frame_list.clear()
        self.flag_list.clear()
        colours = {"ok": QColor(30, 140, 40), "flagged": QColor(200, 40, 40), "pending": QColor(110, 110, 110)}
        for i, r in enumerate(self.rows):
            tv, pv, tl, pl = (r.get(k) for k in ("theta_v", "phi_v", "theta_l", "phi_l"))
            txt = (f"#{r['index']}  view θ {tv:.0f}° φ {pv:.0f}°, light θ {tl:.0f}° φ {pl:.0f}°  — {r['status']}"
                   + (f": {', '.join(r['flags'])}" if r["flags"] else ""))
            it = QListWidgetItem(txt)
            it.setForeground(colours[r["status"]])
            self.frame_list.addItem(it)
            if r["status"] == "flagged":
                fi = QListWidgetItem(f"#{r['index']} {Path(r['file']).name}: {', '.join(r['flags'])}")
                fi.setData(Qt.UserRole, i)
                fi.setToolTip(r.get("error") or "")
                self.flag_list.addItem(fi)
        self.frame_list.blockSignals(False)
        self.flag_list.blockSignals(False)

    # ------------------------------------------------------------------ run
    def quality_target(self) -> str:
        return "rectify"

    def set_controls(self, options: dict) -> None:
        """Show rectification options (a quality preset or a trade point) in the controls that take them."""
        if "size" in options:
            self.size_spin.setValue(int(options["size"]))
        if "method" in options:
            i = self.method_combo.findData(options["method"])
            if i >= 0:
                self.method_combo.setCurrentIndex(i)

    def params(self) -> RectifyParams:
        """The rectification options the controls say (the others as :attr:`DEFAULTS`)."""
        import dataclasses
        return dataclasses.replace(self.DEFAULTS, size=int(self.size_spin.value()), method=self.method_combo.currentData())

    options = params

    def run_rectify(self):
        """Rectify the session into the output dataset in a background job; returns the Job."""
        if self.root is None:
            self.load_session()
        if self.root is None:
            return None
        out = self.out_edit.text().strip()
        if not out:
            self.stats_label.setText("<b>Choose an output dataset folder.</b>")
            return None
        self.ctx.settings.setValue("rectify/out", out)
        self.ctx.settings.setValue("rectify/out_for/" + str(self.root.resolve()).replace("/", "|"), out)
        self.stats_label.setText("Rectifying…")
        return self.run_job(rectify_session, _open_session(str(self.root)), out, params=self.params(),
                            colour=self.colour_combo.currentData(), title="Rectify session", what="rectification",
                            done=self._on_done, failed=self._on_error, cancelled=self._on_error,
                            cancel_note=" (the images written so far are kept: Rectify again continues)")

    def update_controls(self) -> None:
        self._update_controls()

    def _update_controls(self) -> None:
        self.run_button.setEnabled(not self.running() and self.root is not None)

    def _on_done(self, summary: dict) -> None:
        self.summary = summary
        st = summary["stats"]

        def fmt(d, unit="px"):
            return "–" if not d else f"mean {d['mean']:.3f} {unit}, max {d['max']:.3f} {unit}"
        meth = ", ".join(f"{k} {v}" for k, v in st.get("methods", {}).items()) or "–"
        self.stats_label.setText(
            f"<b>{summary['written']}</b> of {summary['planned_slots']} images written, "
            f"<b>{len(summary['flagged'])}</b> frame{'' if len(summary['flagged']) == 1 else 's'} flagged ({summary['processed']} processed, "
            f"{summary['skipped']} unchanged, {summary['seconds']:.1f} s). Reprojection residual: "
            f"{fmt(st['residual_rmse_px'])}; predicted registration error: {fmt(st['registration_estimate_px'])}; "
            f"edge blur σ: {fmt(st['blur_px'])}; methods: {meth}.")
        self._refresh_rows()
        self.ctx.log(f"rectified {summary['written']} images into {summary['dataset']}, "
                     f"{len(summary['flagged'])} frames flagged")
        self.ctx.offer("dataset", summary["dataset"])
        if self.open_check.isChecked():
            try:
                self.ctx.open_dataset(summary["dataset"])
            except BTFStudioError as exc:
                self.show_error(exc, f"Opening {summary['dataset']}")

    def _on_error(self, exc) -> None:
        if isinstance(exc, Cancelled):
            self.stats_label.setText("Cancelled: the images written so far are kept; Rectify again continues "
                                     "where it stopped.")
        else:
            self.stats_label.setText(f"<b>Rectification failed:</b> {exc}")
        self._refresh_rows()

    # ------------------------------------------------------------------ inspect one frame
    def _on_flag_row(self, row: int) -> None:
        if row < 0:
            return
        i = self.flag_list.item(row).data(Qt.UserRole)
        if i is not None:
            self.frame_list.setCurrentRow(int(i))

    def _on_frame_row(self, row: int) -> None:
        if 0 <= row < len(self.records):
            self.inspect(row)

    def inspect(self, row: int):
        """Decode and rectify frame ``row`` in a background job and show it; returns the Job."""
        rec = self.records[row]
        self.frame_label.setText(f"frame #{rec.get('index')} {rec['file']}: working…")
        return self.run_job(inspect_frame, self.root, rec, params=self.params(), colour=self.colour_combo.currentData(),
                            title=f"Inspect frame {rec.get('index')}", slot="inspect_job", bar=False,
                            done=self._show_inspected, failed=self._inspect_error)

    def _show_inspected(self, res: dict) -> None:
        self.inspected = res
        self.raw_canvas.set_image(res["raw_picture"])
        img = res["rectified"]
        if img is not None:
            hi = float(np.percentile(img, 99.5)) or 1.0
            self.rect_canvas.set_image(np.ascontiguousarray(to_srgb8(img, 1.0 / hi)))
        else:
            self.rect_canvas.set_image(None)
            self.rect_canvas.placeholder = "flagged: not rectified"
            self.rect_canvas.update()
        st = res["stats"]
        rec = res["record"]
        parts = [f"frame #{rec.get('index')} ({rec['file']}): <b>{'ok' if res['ok'] else 'FLAGGED'}</b>"]
        if res["flags"]:
            parts.append("flags: " + ", ".join(res["flags"]))
        parts.append(f"method {res['method']}")
        for k, label in (("markers_found", "markers"), ("residual_rmse_px", "residual RMSE px"),
                         ("registration_estimate_px", "predicted registration px"), ("blur_px", "blur σ px"),
                         ("saturated_fraction", "saturated"), ("signal", "signal")):
            v = st.get(k)
            if v is not None:
                parts.append(f"{label} {v:.3f}" if isinstance(v, float) else f"{label} {v}")
        self.frame_label.setText(" · ".join(parts))

    def _inspect_error(self, exc) -> None:
        self.raw_canvas.set_image(None)
        self.rect_canvas.set_image(None)
        self.frame_label.setText(f"<b>Cannot show this frame:</b> {exc}")


PANEL = RectifyPanel
