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
from pathlib import Path

from PySide6.QtCore import QTimer
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QGridLayout, QGroupBox,
                               QHBoxLayout, QLabel, QLineEdit, QListWidget, QPushButton,
                               QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget)
from PySide6.QtCore import Qt

from ...core.errors import BTFStudioError, Cancelled
from ..forms import SEED_MAX, add_row, caption, scroll_column, spin_box, splitter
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
        left = QWidget()
        lv = QVBoxLayout(left)
        lv.setContentsMargins(0, 0, 0, 0)
        # connection
        g = QGroupBox("Rig")
        f = QGridLayout(g)
        self.rig_combo = add_row(f, "Rig", QComboBox(), row=0)
        self.rig_combo.setEditable(True)
        self.rig_combo.addItems(builtin_rigs())
        self.rig_combo.setCurrentText(str(self.ctx.settings.value("capture/rig", "bonn") or "bonn"))
        self.sim_check = QCheckBox("simulated")
        self.sim_check.setChecked(True)
        self.sim_check.setToolTip("run the simulated devices in this process (untick for the real rig at the URLs)")
        f.addWidget(self.sim_check, 0, 2, 1, 2)
        self.material_combo = add_row(f, "Material", QComboBox(), row=1, tooltip=(
            "the simulated sample (a virtual material preset); Materials offers the one it shows"))
        try:
            from ...core.materials import PRESETS
            self.material_combo.addItems(list(PRESETS))
        except ImportError:
            self.material_combo.addItem("leather")
        self.material_size_spin = add_row(f, "size", spin_box(
            16, 1024, 64, suffix=" px", tooltip="simulated sample texture: pixels per sample width"), row=1, col=2)
        self.material_seed_spin = add_row(f, "Seed", spin_box(0, SEED_MAX, 0, tooltip="seed of the simulated material"),
                                          row=2)
        self.frame_edit = add_row(f, "frame", QLineEdit("480x360"), row=2, col=2,
                                  tooltip="simulated raw frame size WxH in pixels")
        self.scale_spin = add_row(f, "Time scale", spin_box(
            0.0001, 1.0, 0.01, decimals=4, tooltip="simulated durations x this factor (1 = real time)"), row=3)
        self.faults_edit = add_row(f, "faults", QLineEdit(""), row=3, col=2,
                                   tooltip="injected device faults, e.g. drop=0.05,stall@robot=0.05 (empty: none)")
        self.faults_edit.setPlaceholderText("none")
        self.urls_edit = add_row(f, "URLs", QLineEdit(""), row=4, span=3,
                                 tooltip="device URLs of a real rig as JSON (default: the rig file's [devices])")
        self.urls_edit.setPlaceholderText('real devices: {"robot": "/dev/ttyUSB0", ...}')
        self.material_label = caption("")
        f.addWidget(self.material_label, 5, 0, 1, 4)
        row = QHBoxLayout()
        self.connect_btn = QPushButton("Connect")
        self.connect_btn.clicked.connect(self.connect_rig)
        self.disconnect_btn = QPushButton("Disconnect")
        self.disconnect_btn.clicked.connect(self.disconnect_rig)
        row.addWidget(self.connect_btn)
        row.addWidget(self.disconnect_btn)
        f.addLayout(row, 6, 0, 1, 4)
        lv.addWidget(g)
        # status
        g = QGroupBox("Devices")
        v = QVBoxLayout(g)
        self.status_table = QTableWidget(0, 3)
        self.status_table.setHorizontalHeaderLabels(["device", "state", "position / level"])
        self.status_table.horizontalHeader().setStretchLastSection(True)
        self.status_table.verticalHeader().setVisible(False)
        self.status_table.setMinimumHeight(90)
        v.addWidget(self.status_table)
        jog = QHBoxLayout()
        self.jog_device = QComboBox()
        self.jog_device.setToolTip("device to jog")
        self.jog_device.currentTextChanged.connect(self._fill_axes)
        self.jog_axis = QComboBox()
        self.jog_axis.setToolTip("axis to jog")
        self.jog_step = spin_box(0.01, 90.0, 5.0, suffix="°", tooltip="jog step")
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
        lv.addWidget(g)
        # plan and session
        g = QGroupBox("Plan and session")
        f = QGridLayout(g)
        self.plan_combo = add_row(f, "Plan", QComboBox(), row=0)
        self.plan_combo.setEditable(True)
        self.plan_combo.addItems(PLANS)
        self.plan_combo.setToolTip("bonn81, medium, sparse, rings:θ/n,..., VIEWS:LIGHTS, or a CSV/JSON file")
        self.plan_combo.currentTextChanged.connect(lambda *_: self.estimate())
        self.subset_spin = spin_box(0, 100000, 0, special="all pairs", prefix="keep ",
                                    tooltip="keep this many pairs of the plan (all pairs: the whole plan)")
        self.subset_spin.valueChanged.connect(lambda *_: self.estimate())
        f.addWidget(self.subset_spin, 0, 2)
        self.estimate_label = caption("")
        f.addWidget(self.estimate_label, 1, 0, 1, 3)
        self.out_edit = add_row(f, "Session", QLineEdit(str(self.ctx.settings.value("capture/out", "") or "")), row=2)
        self.out_edit.setPlaceholderText("session folder to create (or an existing session to resume)")
        self.out_edit.textEdited.connect(lambda _t: setattr(self, "_out_typed", True))
        b = QPushButton("Browse…")
        b.clicked.connect(self._browse)
        f.addWidget(b, 2, 2)
        row = QHBoxLayout()
        self.start_btn = QPushButton("Start")
        self.start_btn.clicked.connect(self.start)
        self.pause_btn = QPushButton("Pause")
        self.pause_btn.setToolTip("stop after the current frame (Resume continues)")
        self.pause_btn.clicked.connect(self.pause)
        self.resume_btn = QPushButton("Resume")
        self.resume_btn.clicked.connect(self.resume)
        self.abort_btn = QPushButton("Abort")
        self.abort_btn.setToolTip("end the run after the current frame (it can still be resumed later)")
        self.abort_btn.clicked.connect(self.abort)
        for w in (self.start_btn, self.pause_btn, self.resume_btn, self.abort_btn):
            row.addWidget(w)
        f.addLayout(row, 3, 0, 1, 3)
        self.progress_label = caption("not connected")
        f.addWidget(self.progress_label, 4, 0, 1, 3)
        lv.addWidget(g)
        lv.addStretch(1)
        # right: preview and messages
        pv = QWidget()
        pl = QVBoxLayout(pv)
        pl.setContentsMargins(0, 0, 0, 0)
        self.preview = ImageCanvas(min_size=140)
        self.preview.placeholder = "the last frame captured shows here"
        self.preview_label = caption("last frame: none")
        pl.addWidget(self.preview_label)
        pl.addWidget(self.preview, 1)
        mw = QWidget()
        ml = QVBoxLayout(mw)
        ml.setContentsMargins(0, 0, 0, 0)
        ml.addWidget(QLabel("Faults and messages"))
        self.messages = QListWidget()
        self.messages.setMinimumHeight(50)
        ml.addWidget(self.messages)
        right = splitter(Qt.Vertical, pv, mw, stretch=(3, 1), sizes=(420, 140))
        split = splitter(Qt.Horizontal, scroll_column(left), right, stretch=(0, 1), sizes=(540, 640))
        root = QVBoxLayout(self)
        root.setContentsMargins(4, 4, 4, 4)
        root.addWidget(split, 1)
        root.addWidget(self.job_bar())
        self.persist(*(self._named(w, n) for w, n in (
            (self.material_combo, "material_combo"), (self.material_size_spin, "material_size_spin"),
            (self.material_seed_spin, "material_seed_spin"), (self.frame_edit, "frame_edit"),
            (self.scale_spin, "scale_spin"), (self.plan_combo, "plan_combo"), (self.subset_spin, "subset_spin"))))
        for w in (self.material_combo,):
            w.currentTextChanged.connect(lambda _t: self._suggest_out())
        self.plan_combo.currentTextChanged.connect(lambda _t: self._suggest_out())
        self.ctx.handoff_changed.connect(self._on_handoff)
        m = self.ctx.offered("material")
        if m:
            self.use_material(m)
        self._suggest_out()

    @staticmethod
    def _named(w, name):
        w.setObjectName(name)
        return w

    # ------------------------------------------------------------------ hand-offs
    def _on_handoff(self, kind: str, value) -> None:
        if kind == "material" and value and not self._connected():
            self.use_material(value)

    def _connected(self) -> bool:
        return self.controller is not None and self.controller.connected

    def use_material(self, m: dict) -> None:
        """Take the simulated material from Materials (preset, size, seed); not while connected."""
        if self._connected():
            return
        i = self.material_combo.findText(str(m.get("preset", "")))
        if i >= 0:
            self.material_combo.setCurrentIndex(i)
        self.material_size_spin.setValue(int(m.get("size", self.material_size_spin.value())))
        self.material_seed_spin.setValue(int(m.get("seed", self.material_seed_spin.value())))
        relief = float(m.get("relief", 1.0))
        self.material_label.setText(f"Material from the Materials panel: {m.get('preset')} {m.get('size')}² seed "
                                    f"{m.get('seed')}" + (f" (relief {relief:g} there; the rig renders relief 1)"
                                                          if relief != 1.0 else ""))
        self._suggest_out()

    def state_restored(self) -> None:
        m = self.ctx.offered("material")
        if m:
            self.use_material(m)
        self._suggest_out()

    def default_out(self) -> Path:
        """A new session folder for the material and plan: ``<work>/sessions/<material>-<plan>``, numbered
        when one exists (an existing session is resumed only when chosen)."""
        plan = self.plan_combo.currentText().strip() or "plan"
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in plan)
        base = self.ctx.work_dir() / "sessions" / f"{self.material_combo.currentText()}-{safe}"
        out, n = base, 1
        while out.exists():
            n += 1
            out = base.with_name(f"{base.name}-{n}")
        return out

    def _suggest_out(self) -> None:
        if not getattr(self, "_out_typed", False) and not self.running():
            self.out_edit.setText(str(self.default_out()))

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
        for w in (self.rig_combo, self.sim_check, self.material_combo, self.material_size_spin,
                  self.material_seed_spin, self.frame_edit, self.scale_spin, self.faults_edit, self.urls_edit):
            w.setEnabled(not conn)

    def _fill_axes(self, device: str) -> None:
        self.jog_axis.clear()
        if self.controller is not None and device in self.controller.kin.devices:
            self.jog_axis.addItems(list(self.controller.kin.devices[device]))

    # ------------------------------------------------------------------ connection
    def connect_rig(self):
        from ...hardware.control import RigController
        from ...core.errors import InputError
        try:
            text = self.frame_edit.text().strip()
            try:
                w, h = (int(x) for x in text.lower().split("x"))
            except ValueError:
                raise InputError("frame size", "WIDTHxHEIGHT in pixels, e.g. 480x360", repr(text)) from None
            try:
                urls = json.loads(self.urls_edit.text()) if self.urls_edit.text().strip() else None
            except ValueError as exc:
                raise InputError("device URLs", 'a JSON object, e.g. {"robot": "/dev/ttyUSB0"}',
                                 f"{self.urls_edit.text()!r} ({exc})") from None
            self.controller = RigController(self.rig_combo.currentText(), sim=self.sim_check.isChecked(), urls=urls,
                                            material=self.material_combo.currentText(),
                                            size=self.material_size_spin.value(), seed=self.material_seed_spin.value(),
                                            frame=(w, h), time_scale=self.scale_spin.value(),
                                            faults=self.faults_edit.text().strip() or None)
            urls = self.controller.connect()
        except (BTFStudioError, ValueError, OSError) as exc:
            self.controller = None
            self._say(f"connect failed: {exc}")
            self.show_error(exc, "Connecting the rig")
            self._update_buttons()
            return None
        self.clear_message()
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
                           title=f"Capture {plan}", what="capture", done=self._capture_done,
                           failed=self._capture_error, cancelled=self._capture_error,
                           cancel_note=f" (the frames so far are kept in {out}: Resume continues)")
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
        self.progress_label.setText(f"{fraction * 100:5.1f}%  ETA {format_eta(eta)}  {message}")

    def _capture_done(self, res: dict) -> None:
        self.result = res
        self.state = res["state"]
        self.progress_label.setText(f"{res['state']}: {res['captured']}/{res['planned']} frames, "
                                    f"{res['missing']} missing, {res['duplicates']} duplicates"
                                    + (f" — {res['reason']}" if res.get("reason") else ""))
        self._say(f"capture {res['state']}: {res['captured']}/{res['planned']} frames"
                  + (f" ({res['reason']})" if res.get("reason") else ""))
        session = str(Path(res.get("session") or self.out_edit.text().strip()).resolve())
        if res["captured"]:
            self.ctx.offer("session", session)   # Rectify offers it next
        if res["state"] == "done":
            self.show_message(f"Captured {res['captured']} of {res['planned']} frames into {session}: "
                              "Rectify offers this session now.", "success")
        elif res["state"] in ("paused", "aborted"):
            self.show_message(f"Capture {res['state']} at {res['captured']} of {res['planned']} frames "
                              f"({session}): Resume continues where it stopped.", "info")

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
