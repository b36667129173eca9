"""The Capture panel: drive the gonioreflectometer (simulated by default) and run resumable captures.

* **Connect** starts the simulated rig in this process (or, unticking *simulated*, opens the devices at the
  URLs given as JSON or in the rig file's ``[devices]``); a monitor thread keeps the **device status**
  table current (state, homed, positions, lamp level, camera).
* **Jog** moves one axis by a step, **Home** homes every motion device (background jobs).
* **Plan** (bonn81, medium, sparse, rings:..., VIEWS:LIGHTS, or a CSV/JSON file) with an optional subset
  shows its frame count and planned duration on the real rig.
* **Start** captures into the session folder (an existing session is resumed); **Pause** stops after the
  current frame (**Resume** continues), **Abort** ends the run (it can still be resumed later). Progress,
  ETA, the last frame (demosaiced live preview) and every fault / pause message are shown.

Everything runs through :class:`btfstudio.hardware.control.RigController` (Qt-free) in background jobs.
"""
from __future__ import annotations

import json
import time

from PySide6.QtCore import QTimer
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QGridLayout, QGroupBox,
                               QHBoxLayout, QLabel, QLineEdit, QListWidget, QProgressBar, QPushButton,
                               QSplitter, QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget)
from PySide6.QtCore import Qt

from ...core.errors import BTFStudioError, Cancelled
from ..forms import add_row, column, path_row, spin_box
from ..jobs import format_eta
from ..widgets import ImageCanvas
from .base import Panel

PLANS = ["sparse", "medium", "bonn81", "rings:0/1,45/3", "sparse:bonn81"]


def _fmt_pos(pos: dict) -> str:
    return "  ".join(f"{k} {float(v):8.3f}°" for k, v in pos.items())


class CapturePanel(Panel):
    """Rig connection, device status, jog/home, plan estimate, capture control, live preview, faults."""

    TITLE = "Capture"
    ORDER = 20
    DESCRIPTION = "Drive the gonioreflectometer (or its simulator) and capture a measurement plan"

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.controller = None
        self.estimate_job = self.motion_job = None
        self.result: dict | None = None
        self.state = "disconnected"
        self._seen_events = 0
        self._preview_index = None
        self._build()
        self.timer = QTimer(self)
        self.timer.setInterval(250)
        self.timer.timeout.connect(self._tick)
        self.timer.start()
        self._update_buttons()

    @classmethod
    def available(cls) -> bool:
        try:
            import serial  # noqa: F401
            return True
        except ImportError:
            return False

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        from ...hardware.kinematics import builtin_rigs
        root = QHBoxLayout(self)
        left = QVBoxLayout()
        # connection
        g = QGroupBox("Rig")
        f = QGridLayout(g)
        f.addWidget(QLabel("Rig"), 0, 0)
        self.rig_combo = QComboBox()
        self.rig_combo.setEditable(True)
        self.rig_combo.addItems(builtin_rigs())
        self.rig_combo.setCurrentText(str(self.ctx.settings.value("capture/rig", "bonn") or "bonn"))
        f.addWidget(self.rig_combo, 0, 1)
        self.sim_check = QCheckBox("simulated")
        self.sim_check.setChecked(True)
        f.addWidget(self.sim_check, 0, 2)
        f.addWidget(QLabel("Material"), 1, 0)
        self.material_combo = QComboBox()
        try:
            from ...core.materials import PRESETS
            self.material_combo.addItems(list(PRESETS))
        except ImportError:
            self.material_combo.addItem("leather")
        f.addWidget(self.material_combo, 1, 1)
        self.frame_edit = QLineEdit("480x360")
        self.frame_edit.setToolTip("simulated raw frame size WxH")
        f.addWidget(self.frame_edit, 1, 2)
        self.scale_spin = add_row(f, "Time scale", spin_box(
            0.0001, 1.0, 0.01, decimals=4, tooltip="simulated durations x this factor (1 = real time)"), row=2)
        self.faults_edit = QLineEdit("")
        self.faults_edit.setPlaceholderText("faults, e.g. drop=0.05,stall@robot=0.05")
        f.addWidget(self.faults_edit, 2, 2)
        f.addWidget(QLabel("URLs"), 3, 0)
        self.urls_edit = QLineEdit("")
        self.urls_edit.setPlaceholderText('real devices: {"robot": "/dev/ttyUSB0", ...} (or the rig file [devices])')
        f.addWidget(self.urls_edit, 3, 1, 1, 2)
        row = QHBoxLayout()
        self.connect_btn = QPushButton("Connect")
        self.connect_btn.clicked.connect(self.connect_rig)
        self.disconnect_btn = QPushButton("Disconnect")
        self.disconnect_btn.clicked.connect(self.disconnect_rig)
        row.addWidget(self.connect_btn)
        row.addWidget(self.disconnect_btn)
        f.addLayout(row, 4, 0, 1, 3)
        left.addWidget(g)
        # status
        g = QGroupBox("Devices")
        v = QVBoxLayout(g)
        self.status_table = QTableWidget(0, 3)
        self.status_table.setHorizontalHeaderLabels(["device", "state", "position / level"])
        self.status_table.horizontalHeader().setStretchLastSection(True)
        self.status_table.verticalHeader().setVisible(False)
        self.status_table.setMinimumHeight(150)
        v.addWidget(self.status_table)
        jog = QHBoxLayout()
        self.jog_device = QComboBox()
        self.jog_device.currentTextChanged.connect(self._fill_axes)
        self.jog_axis = QComboBox()
        self.jog_step = spin_box(0.01, 90.0, 5.0, suffix="°")
        self.jog_minus = QPushButton("−")
        self.jog_plus = QPushButton("+")
        self.jog_minus.clicked.connect(lambda: self.jog(-1))
        self.jog_plus.clicked.connect(lambda: self.jog(+1))
        self.home_btn = QPushButton("Home all")
        self.home_btn.clicked.connect(self.home)
        for w in (QLabel("Jog"), self.jog_device, self.jog_axis, self.jog_step, self.jog_minus, self.jog_plus,
                  self.home_btn):
            jog.addWidget(w)
        v.addLayout(jog)
        left.addWidget(g)
        # plan and session
        g = QGroupBox("Plan and session")
        f = QGridLayout(g)
        f.addWidget(QLabel("Plan"), 0, 0)
        self.plan_combo = QComboBox()
        self.plan_combo.setEditable(True)
        self.plan_combo.addItems(PLANS)
        self.plan_combo.currentTextChanged.connect(lambda *_: self.estimate())
        f.addWidget(self.plan_combo, 0, 1)
        self.subset_spin = spin_box(0, 100000, 0, special="all pairs", tooltip="keep this many pairs of the plan (0: all)")
        self.subset_spin.valueChanged.connect(lambda *_: self.estimate())
        f.addWidget(self.subset_spin, 0, 2)
        self.estimate_label = QLabel("")
        self.estimate_label.setWordWrap(True)
        f.addWidget(self.estimate_label, 1, 0, 1, 3)
        self.out_edit = path_row(f, 2, "Session", str(self.ctx.settings.value("capture/out", "") or ""),
                                 placeholder="session folder to create (or an existing session to resume)",
                                 on_browse=self._browse)
        row = QHBoxLayout()
        self.start_btn = QPushButton("Start")
        self.start_btn.clicked.connect(self.start)
        self.pause_btn = QPushButton("Pause")
        self.pause_btn.clicked.connect(self.pause)
        self.resume_btn = QPushButton("Resume")
        self.resume_btn.clicked.connect(self.resume)
        self.abort_btn = QPushButton("Abort")
        self.abort_btn.clicked.connect(self.abort)
        for w in (self.start_btn, self.pause_btn, self.resume_btn, self.abort_btn):
            row.addWidget(w)
        f.addLayout(row, 3, 0, 1, 3)
        self.progress_bar = QProgressBar()
        self.progress_bar.setRange(0, 1000)
        f.addWidget(self.progress_bar, 4, 0, 1, 3)
        self.progress_label = QLabel("not connected")
        self.progress_label.setWordWrap(True)
        f.addWidget(self.progress_label, 5, 0, 1, 3)
        left.addWidget(g)
        lw = QWidget()
        lw.setLayout(left)
        # right: preview and messages
        right = QSplitter(Qt.Vertical)
        pv, pl = column()
        self.preview = ImageCanvas(min_size=240)
        self.preview_label = QLabel("last frame: none")
        pl.addWidget(self.preview_label)
        pl.addWidget(self.preview, 1)
        right.addWidget(pv)
        mw, ml = column()
        ml.addWidget(QLabel("Faults and messages"))
        self.messages = QListWidget()
        ml.addWidget(self.messages)
        right.addWidget(mw)
        right.setSizes([520, 200])
        split = QSplitter(Qt.Horizontal)
        split.addWidget(lw)
        split.addWidget(right)
        split.setSizes([560, 640])
        root.addWidget(split)

    # ------------------------------------------------------------------ helpers
    def _say(self, msg: str) -> None:
        self.messages.addItem(f"{time.strftime('%H:%M:%S')}  {msg}")
        self.messages.scrollToBottom()
        self.ctx.log(f"capture: {msg}")

    def _error(self, exc) -> None:
        if isinstance(exc, Cancelled):
            self._say("cancelled")
        else:
            self._say(f"error: {exc}")
        self._update_buttons()

    def _browse(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Session folder")
        if d:
            self.out_edit.setText(d)

    def _running(self) -> bool:
        return self.running()

    def update_controls(self) -> None:
        self._update_buttons()

    def _update_buttons(self) -> None:
        conn = self.controller is not None and self.controller.connected
        run = self._running()
        self.connect_btn.setEnabled(not conn)
        self.disconnect_btn.setEnabled(conn and not run)
        for w in (self.jog_minus, self.jog_plus, self.home_btn):
            w.setEnabled(conn and not run)
        self.start_btn.setEnabled(conn and not run)
        self.pause_btn.setEnabled(run)
        self.abort_btn.setEnabled(run)
        self.resume_btn.setEnabled(conn and not run and self.state in ("paused", "aborted"))
        for w in (self.rig_combo, self.sim_check, self.material_combo, self.frame_edit, self.scale_spin,
                  self.faults_edit, self.urls_edit):
            w.setEnabled(not conn)

    def _fill_axes(self, device: str) -> None:
        self.jog_axis.clear()
        if self.controller is not None and device in self.controller.kin.devices:
            self.jog_axis.addItems(list(self.controller.kin.devices[device]))

    # ------------------------------------------------------------------ connection
    def connect_rig(self):
        from ...hardware.control import RigController
        try:
            w, h = (int(x) for x in self.frame_edit.text().lower().split("x"))
            urls = json.loads(self.urls_edit.text()) if self.urls_edit.text().strip() else None
            self.controller = RigController(self.rig_combo.currentText(), sim=self.sim_check.isChecked(), urls=urls,
                                            material=self.material_combo.currentText(), frame=(w, h),
                                            time_scale=self.scale_spin.value(),
                                            faults=self.faults_edit.text().strip() or None)
            urls = self.controller.connect()
        except (BTFStudioError, ValueError) as exc:
            self.controller = None
            self._say(f"connect failed: {exc}")
            self._update_buttons()
            return None
        self.ctx.settings.setValue("capture/rig", self.rig_combo.currentText())
        self.controller.start_monitor(0.3)
        self.jog_device.clear()
        self.jog_device.addItems(list(self.controller.kin.devices))
        self.state = "connected"
        self._say(f"connected to {'the simulated ' if self.controller.sim_enabled else ''}rig "
                  f"{self.controller.kin.name}: " + ", ".join(f"{k} {v}" for k, v in urls.items()))
        self.progress_label.setText("connected")
        self._update_buttons()
        self.estimate()
        return urls

    def disconnect_rig(self) -> None:
        if self.controller is not None:
            self.controller.disconnect()
        self.controller = None
        self.state = "disconnected"
        self.status_table.setRowCount(0)
        self._say("disconnected")
        self._update_buttons()

    def shutdown(self) -> None:
        self.timer.stop()
        if self.controller is not None:
            self.controller.request_abort()
            if self.job is not None:
                self.job.wait(30)
            self.controller.disconnect()

    # ------------------------------------------------------------------ jog / home
    def jog(self, sign: int):
        if self.controller is None:
            return None
        dev, ax = self.jog_device.currentText(), self.jog_axis.currentText()
        return self.run_job(self.controller.jog, dev, ax, sign * self.jog_step.value(), title=f"Jog {dev} {ax}",
                            slot="motion_job", bar=False, done=lambda pos: self._say(f"{dev}: {_fmt_pos(pos)}"),
                            failed=self._error, cancelled=self._error)

    def home(self):
        if self.controller is None:
            return None
        return self.run_job(self.controller.home, title="Home the rig", slot="motion_job", bar=False,
                            done=lambda pos: self._say("homed: " + "; ".join(f"{d} {_fmt_pos(p)}"
                                                                             for d, p in pos.items())),
                            failed=self._error, cancelled=self._error)

    # ------------------------------------------------------------------ plan
    def estimate(self):
        from ...hardware.control import plan_estimate
        rig = self.controller.kin if self.controller is not None else self.rig_combo.currentText()
        plan = self.plan_combo.currentText().strip()
        if not plan:
            return None
        subset = self.subset_spin.value() or None
        self.estimate_label.setText(f"estimating {plan}…")

        def current():
            return self.plan_combo.currentText().strip() == plan and (self.subset_spin.value() or None) == subset

        def done(d):
            if not current():      # a later estimate for another plan is on its way
                return
            self.estimate_label.setText(
                f"<b>{d['frames']}</b> frames, planned <b>{d['total_h']:.2f} h</b> on the real rig "
                f"(motion {d['motion_s'] / 60:.1f} min in nearest-neighbour order vs {d['naive_motion_s'] / 60:.1f} min "
                f"view by view; {d['per_frame_s']:.2f} s per frame for settling, exposure and readout; "
                f"lamp warm-up {d['warmup_s']:.0f} s)" + (f"; {d['skipped']} unreachable pairs left out"
                                                          if d["skipped"] else ""))

        def err(exc):
            if current():
                self.estimate_label.setText(f"plan: {exc}")
        return self.run_job(plan_estimate, rig, plan, subset, title=f"Estimate plan {plan}", slot="estimate_job",
                            bar=False, done=done, failed=err, cancelled=err)

    # ------------------------------------------------------------------ capture
    def start(self, resume: bool = False):
        if self.controller is None or self._running():
            return None
        out = self.out_edit.text().strip()
        if not out:
            self._say("choose a session folder first")
            return None
        self.ctx.settings.setValue("capture/out", out)
        plan = self.plan_combo.currentText().strip()
        self.result = None
        self.state = "running"
        self._say(("resuming" if resume else "starting") + f" capture {plan} into {out}")
        job = self.run_job(self.controller.capture, out, plan, resume=resume, subset=self.subset_spin.value() or None,
                           title=f"Capture {plan}", what="capture", bar=False,   # the panel shows its own progress
                           done=self._capture_done, failed=self._capture_error, cancelled=self._capture_error)
        job.progressed.connect(self._progressed)
        return job

    def resume(self):
        return self.start(resume=True)

    def pause(self) -> None:
        if self.controller is not None and self._running():
            self.controller.request_pause()
            self._say("pause requested: stopping after the current frame")

    def abort(self) -> None:
        if self.controller is not None and self._running():
            self.controller.request_abort()
            self._say("abort requested: stopping after the current frame")

    def _progressed(self, fraction, message, eta) -> None:
        self.progress_bar.setValue(int(round(1000 * fraction)))
        self.progress_label.setText(f"{fraction * 100:5.1f}%  ETA {format_eta(eta)}  {message}")

    def _capture_done(self, res: dict) -> None:
        self.result = res
        self.state = res["state"]
        self.progress_label.setText(f"{res['state']}: {res['captured']}/{res['planned']} frames, "
                                    f"{res['missing']} missing, {res['duplicates']} duplicates"
                                    + (f" — {res['reason']}" if res.get("reason") else ""))
        self._say(f"capture {res['state']}: {res['captured']}/{res['planned']} frames"
                  + (f" ({res['reason']})" if res.get("reason") else ""))

    def _capture_error(self, exc) -> None:
        self.state = "paused"
        self._say(f"capture stopped: {exc}")

    # ------------------------------------------------------------------ periodic view update
    def _tick(self) -> None:
        c = self.controller
        if c is None:
            return
        self._show_status(c.status)
        ev = c.events
        while self._seen_events < len(ev):
            rec = ev[self._seen_events]
            self._seen_events += 1
            if rec.get("event") == "fault":
                self._say(f"fault at frame {rec.get('index')} (try {rec.get('attempt')}): {rec.get('error')}")
            elif rec.get("event") == "pause":
                self._say(f"paused: {rec.get('reason')}")
            elif rec.get("event") == "abort":
                self._say("aborted")
            elif rec.get("event") == "start" and rec.get("captured"):
                self._say(f"resumed with {rec['captured']} of {rec['planned']} frames already captured")
        f = c.last_frame
        if f is not None and f.get("index") != self._preview_index and self.controller.engine is not None:
            self._preview_index = f["index"]
            try:
                from ...hardware.control import preview_rgb8
                self.preview.set_image(preview_rgb8(self.controller.engine.session.path / f["file"]))
                self.preview_label.setText(
                    f"last frame {f['index']}: θl={f['theta_l']:.0f}° φl={f['phi_l']:.0f}° θv={f['theta_v']:.0f}° "
                    f"φv={f['phi_v']:.0f}°, {f['bytes'] / 1024:.0f} KiB, sha256 {f['sha256'][:12]}…")
            except Exception as exc:  # a preview must never break the capture view
                self.preview_label.setText(f"last frame {f['index']}: preview failed ({exc})")
        self._update_buttons()

    def _show_status(self, status: dict) -> None:
        rows = list(status.items())
        self.status_table.setRowCount(len(rows))
        for i, (name, st) in enumerate(rows):
            if "error" in st:
                state, extra = "ERROR", st["error"]
            else:
                state = st.get("state", "?")
                if "homed" in st:
                    state += "" if st["homed"] in ("1", 1) else " (not homed)"
                if "position" in st:
                    extra = _fmt_pos(st["position"])
                elif "level" in st:
                    extra = f"output {float(st['level']) * 100:.0f}%"
                else:
                    extra = f"last frame id {st.get('last', '-')}"
            for j, text in enumerate((name, state, extra)):
                item = self.status_table.item(i, j)
                if item is None:
                    self.status_table.setItem(i, j, QTableWidgetItem(str(text)))
                else:
                    item.setText(str(text))


PANEL = CapturePanel
