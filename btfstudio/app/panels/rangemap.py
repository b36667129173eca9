"""The Range maps panel: photometric stereo and normal integration of one view (thesis 5.2.3, 7.2).

* Pick the **view** (combo box or a left click on the polar plot) and the **lights** (the checkable
  list, or "θ ≤" to keep lights up to a polar angle; right-click on the polar plot toggles a light).
* **Compute** runs :func:`btfstudio.core.rangemap.range_map_from_dataset` in a background job
  (method dct / fc / local, robust or plain least squares) and stores the normal map, albedo and range
  map in the dataset as new versions of derived products.
* The results are shown as pictures: normal map, albedo, range map, a 3-D rendering of the range map
  (the virtual-material renderer at an oblique view: no OpenGL needed) and a shaded relief; with
  ground truth, the angular-error map and the errors.
* **Shape from shading** runs the thesis's Alg. 2 on the single image of the light chosen under *SFS light*
  (default: the first checked light that is not head-on; a head-on light gives a flat result and is
  refused unless confirmed) with its λ, and stores the result as a ``range_map`` version too.
* **Stored** lists every stored range map version (method, lights, relief, FLAT when it holds none); the one
  shown is offered to the model panels as their range map. A damaged stored file is reported, naming it,
  and the panel stays usable.
* **Compare methods** integrates the current normal map by all three methods and tabulates their
  height error against ground truth (and their times); picking a row shows that method's range map.

All computation is in :mod:`btfstudio.core.rangemap` (and :mod:`.photometric`, :mod:`.integrate`); the jobs
and pictures are :mod:`btfstudio.core.rangemap.pictures`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QCheckBox, QComboBox, QGridLayout, QGroupBox, QHBoxLayout, QHeaderView,
                               QLabel, QListWidget, QListWidgetItem, QMessageBox, QPushButton, QTableWidget,
                               QTableWidgetItem, QVBoxLayout, QWidget)

from ...core import rangemap as R
from ...core.errors import BTFStudioError
from ...core.options import resolve
from ...core.rangemap import pictures as P
from ...core.rangemap.options import RangeMapOptions
from ..forms import add_row, caption, column, combo_box, scroll_column, spin_box, splitter
from ..widgets import ImageCanvas, PolarPlot
from .base import Panel

# the panel's jobs, by their former names here
compute_range_map, compute_sfs, compare_job = (P.range_map_with_pictures, P.sfs_with_pictures,
                                               P.compare_methods_with_pictures)


class RangeMapPanel(Panel):
    """Normal, albedo and range maps of one view by photometric stereo."""

    TITLE = "Range maps"
    ORDER = 30
    DESCRIPTION = "Photometric stereo (normals, albedo) and normal integration into a range map"
    #: the options the controls start from (those it does not show are passed as they are)
    DEFAULTS = RangeMapOptions()

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.ds = None
        self.result = None
        self.truth = None
        self.spacing = 1.0
        self.units = "pixels"
        self.comparison = None
        self.stored_normals = None
        self.shown_version: int | None = None
        self._build()
        self.follow_dataset()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        left, ll = column()
        ll.addWidget(QLabel("View"))
        self.view_combo = QComboBox()
        self.view_combo.setObjectName("view_combo")
        self.view_combo.currentIndexChanged.connect(self._on_view_combo)
        ll.addWidget(self.view_combo)
        self.polar = PolarPlot()
        self.polar.setMinimumSize(140, 140)
        self.polar.setToolTip("Left click: pick the view; right click: use / leave out a light")
        self.polar.direction_clicked.connect(self._on_polar)
        ll.addWidget(self.polar)
        lh = QHBoxLayout()
        d = self.DEFAULTS
        self.theta_spin = add_row(lh, "Lights θ ≤", spin_box(
            0.0, 90.0, 90.0 if d.max_theta is None else float(d.max_theta), suffix="°"))
        self.theta_button = QPushButton("Apply")
        self.theta_button.clicked.connect(lambda: self.set_lights_max_theta(self.theta_spin.value()))
        lh.addWidget(self.theta_button)
        ll.addLayout(lh)
        self.light_list = QListWidget()
        self.light_list.setObjectName("light_list")
        self.light_list.setMinimumHeight(80)
        self.light_list.itemChanged.connect(lambda _i: self._lights_changed())
        ll.addWidget(self.light_list, 1)

        opts = QGroupBox("Photometric stereo")
        og = QGridLayout(opts)
        self.method_combo = add_row(og, "Integration", combo_box(
            [("dct", "dct: Poisson, Neumann boundary"), ("fc", "fc: Frankot-Chellappa"),
             ("local", "local: four scans (eqs 5.14-5.16)")], current=d.method, name="method_combo"), row=0)
        self.kernel_combo = add_row(og, "FC kernel", combo_box(
            [("spectral", "spectral (iω)"), ("central", "central differences")], current=d.fc_kernel,
            name="kernel_combo"), row=1)
        self.robust_check = QCheckBox("Robust (reject shadows and highlights)")
        self.robust_check.setObjectName("robust_check")
        self.robust_check.setChecked(d.robust)
        og.addWidget(self.robust_check, 2, 0, 1, 2)
        from ..quality import connect_quality, quality_combo
        self.quality_combo = add_row(og, "Quality", quality_combo("rangemap"), row=7)
        connect_quality(self, self.quality_combo, lambda t: t == "rangemap")
        self.compute_button = QPushButton("Compute range map")
        self.compute_button.setObjectName("compute_button")
        self.compute_button.clicked.connect(lambda: self.compute())
        og.addWidget(self.compute_button, 3, 0, 1, 2)
        self.compare_button = QPushButton("Compare methods")
        self.compare_button.clicked.connect(lambda: self.compare())
        og.addWidget(self.compare_button, 4, 0, 1, 2)
        ll.addWidget(opts)
        sfs = QGroupBox("Shape from shading (one image)")
        sg = QGridLayout(sfs)
        self.sfs_light_combo = add_row(sg, "SFS light", QComboBox(), row=0, tooltip=(
            "the image SFS uses: one of the checked lights; a head-on light (θ < 10°) gives a flat result"))
        self.sfs_light_combo.setObjectName("sfs_light_combo")
        self.sfs_light_combo.currentIndexChanged.connect(lambda _i: self._update_controls())
        self.lam_spin = add_row(sg, "SFS λ", spin_box(
            0.05, 1000.0, d.lam, tooltip="regularisation λ of shape from shading (eq. 5.6): larger = smaller steps",
            name="lam_spin"), row=1)
        self.sfs_warning = caption("")
        self.sfs_warning.setStyleSheet("color: #a06000")
        sg.addWidget(self.sfs_warning, 2, 0, 1, 2)
        self.sfs_button = QPushButton("Shape from shading")
        self.sfs_button.setToolTip("Thesis Alg. 2 on the single image of the SFS light")
        self.sfs_button.clicked.connect(lambda: self.compute_sfs())
        sg.addWidget(self.sfs_button, 3, 0, 1, 2)
        ll.addWidget(sfs)
        self.persist(self.method_combo, self.kernel_combo, self.robust_check, self.lam_spin)

        grid = QWidget()
        gl = QGridLayout(grid)
        gl.setContentsMargins(0, 0, 0, 0)
        self.canvases = {}
        self.titles = {}
        for i, (key, title) in enumerate((("normals", "Normal map (RGB = (n + 1) / 2)"), ("albedo", "Albedo (sRGB)"),
                                          ("height", "Range map"), ("relief3d", "Range map, 3-D (exaggerated ×3)"),
                                          ("hillshade", "Shaded relief"), ("error", "Normal error vs truth"))):
            box = QVBoxLayout()
            lab = caption(title)
            box.addWidget(lab)
            c = ImageCanvas(min_size=90)
            c.setObjectName(f"canvas_{key}")
            c.placeholder = "compute a range map" if key != "error" else "no ground truth"
            box.addWidget(c, 1)
            gl.addLayout(box, i // 3, i % 3)
            self.canvases[key] = c
            self.titles[key] = lab
        stored = QHBoxLayout()
        self.stored_combo = add_row(stored, "Stored", QComboBox(), tooltip=(
            "the stored range map versions; the one shown is what the model panels use by default"))
        self.stored_combo.setObjectName("stored_combo")
        self.stored_combo.activated.connect(self._on_stored_chosen)
        self.stored_combo.setSizeAdjustPolicy(QComboBox.AdjustToMinimumContentsLengthWithIcon)
        self.stored_combo.setMinimumContentsLength(30)
        stored.setStretch(1, 1)
        self.summary_label = caption("No dataset")
        top = QWidget()
        tl = QVBoxLayout(top)
        tl.setContentsMargins(0, 0, 0, 0)
        tl.addLayout(stored)
        tl.addWidget(self.summary_label)
        tl.addWidget(grid, 1)
        self.table = QTableWidget(0, 3)
        self.table.setObjectName("compare_table")
        self.table.setHorizontalHeaderLabels(["method", "height RMSE / true std", "time (ms)"])
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.setMinimumHeight(60)
        self.table.cellClicked.connect(self._on_table)
        right = splitter(Qt.Vertical, top, self.table, stretch=(5, 1), sizes=(520, 110))
        main = splitter(Qt.Horizontal, scroll_column(left), right, stretch=(0, 1), sizes=(300, 1000))
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addWidget(main, 1)
        lay.addWidget(self.job_bar())
        self._update_controls()

    # ------------------------------------------------------------------ dataset, view and lights
    def on_dataset(self, ds) -> None:
        self.ds = ds
        self.result = self.truth = self.comparison = self.stored_normals = None
        self.shown_version = None
        self.clear_message()
        self.view_combo.blockSignals(True)
        self.light_list.blockSignals(True)
        try:
            self.view_combo.clear()
            self.light_list.clear()
            self.table.setRowCount(0)
            for c in self.canvases.values():
                c.set_image(None)
            if ds is not None:
                for i, (t, p) in enumerate(ds.views.angles_deg):
                    self.view_combo.addItem(f"{i}: θ={t:g}° φ={p:g}°", i)
                self.polar.set_directions("view", ds.views.angles_deg)
                self.polar.set_directions("light", ds.lights.angles_deg)
                v0 = int(ds.views.nearest(0.0, 0.0))
                self.view_combo.setCurrentIndex(v0)
                self.polar.select("view", v0)
                for i, (t, p) in enumerate(ds.lights.angles_deg):
                    it = QListWidgetItem(f"{i}: θ={t:g}° φ={p:g}°")
                    it.setFlags(it.flags() | Qt.ItemIsUserCheckable)
                    it.setCheckState(Qt.Checked)
                    self.light_list.addItem(it)
                self.summary_label.setText(f"{ds.path.name}: {ds.n_views} views × {ds.n_lights} lights, "
                                           f"{ds.height}×{ds.width} px. Pick a view and lights, then compute.")
            else:
                self.polar.set_directions("view", None)
                self.polar.set_directions("light", None)
                self.summary_label.setText("No dataset")
        finally:   # whatever happens below, the pickers keep working
            self.view_combo.blockSignals(False)
            self.light_list.blockSignals(False)
        self._refresh_stored()
        if ds is not None and ds.has_derived("range_map"):
            self.show_stored(self.ctx.offered_version("range_map", ds))
        self._lights_changed()

    def _refresh_stored(self) -> None:
        """List the stored range map versions, newest first (a damaged version is listed as such)."""
        self.stored_combo.blockSignals(True)
        try:
            self.stored_combo.clear()
            if self.ds is None:
                return
            for v in reversed(self.ds.derived_versions("range_map")):
                try:
                    inp = R.range_map_inputs(self.ds.load_derived("range_map", v))
                    txt = (f"v{v}: {inp['method']}, view {inp['view_index']}, {inp.get('n_lights') or '?'} light(s), "
                           + ("FLAT (no relief)" if inp["flat"] else f"relief {inp['height_ptp_px']:.3g} px"))
                except Exception as exc:
                    txt = f"v{v}: unreadable ({type(exc).__name__})"
                self.stored_combo.addItem(txt, v)
            if self.shown_version is not None:
                i = self.stored_combo.findData(self.shown_version)
                if i >= 0:
                    self.stored_combo.setCurrentIndex(i)
        finally:
            self.stored_combo.blockSignals(False)

    def _on_stored_chosen(self, i: int) -> None:
        v = self.stored_combo.itemData(i)
        if v is not None:
            self.show_stored(int(v))

    def show_stored(self, version: int | None = None) -> bool:
        """Show a stored range map version (default: the latest) with its normals and albedo; offer it to the
        model panels. A damaged file gives a message naming it (and False); the panel stays usable."""
        if self.ds is None:
            return False
        try:
            st = P.stored_pictures(self.ds, version=version)
        except BTFStudioError as exc:
            self.show_error(exc, "Loading the stored range map")
            self._update_controls()
            return False
        if st is None:
            return False
        self.result = None
        self.spacing, self.units, self.truth = st["spacing"], st["units"], st["truth"]
        self._set_pictures(st["pictures"], st["range_map"]["height"], st["normals"])
        self.stored_normals = st["normals"]
        h = st["range_map"]
        self.shown_version = int(h.version)
        inp = R.range_map_inputs(h)
        a = h.attrs
        how = "shape from shading" if a.get("method") == "sfs" else (
            "robust" if a.get("robust") else "least squares")
        txt = (f"Stored range map v{h.version}: {a.get('method')}, {how}, view {a.get('view_index')} "
               f"(θ, φ = {', '.join(f'{x:g}°' for x in a.get('view_deg', []))}), "
               f"{a.get('n_lights', '?')} light(s)" + (f" {inp['lights']}" if inp.get("lights") else "")
               + f"; relief {inp['height_ptp_px']:.3g} px peak to peak. "
               + self._errors_sentence(a.get("errors", {})))
        self.summary_label.setText(txt)
        if inp["flat"]:
            self.show_message(f"Range map v{h.version} is flat (heights span {inp['height_ptp_px']:.3g} px): "
                              "it holds no relief. The model panels refuse it unless confirmed.", "warning")
        self._refresh_stored()
        self.ctx.offer("range_map", {"dataset": str(Path(self.ds.path).resolve()), "version": self.shown_version})
        self._update_controls()
        return True

    @property
    def view(self) -> int | None:
        d = self.view_combo.currentData()
        return None if d is None else int(d)

    def checked_lights(self) -> list[int]:
        return [i for i in range(self.light_list.count())
                if self.light_list.item(i).checkState() == Qt.Checked]

    def set_lights(self, indices) -> None:
        keep = set(int(i) for i in indices)
        self.light_list.blockSignals(True)
        for i in range(self.light_list.count()):
            self.light_list.item(i).setCheckState(Qt.Checked if i in keep else Qt.Unchecked)
        self.light_list.blockSignals(False)
        self._lights_changed()

    def set_lights_max_theta(self, theta: float) -> None:
        if self.ds is None:
            return
        self.set_lights([i for i, t in enumerate(self.ds.lights.theta_deg) if t <= theta + 1e-9])

    def set_view(self, index: int) -> None:
        self.view_combo.setCurrentIndex(int(index))

    def _on_view_combo(self, i: int) -> None:
        if i >= 0:
            self.polar.select("view", i)

    def _on_polar(self, name: str, index: int) -> None:
        if name == "view":
            self.set_view(index)
        else:
            it = self.light_list.item(index)
            it.setCheckState(Qt.Unchecked if it.checkState() == Qt.Checked else Qt.Checked)

    def _lights_changed(self) -> None:
        """The SFS light list follows the checked lights; the default is the first that is not head-on."""
        prev = self.sfs_light_combo.currentData()
        self.sfs_light_combo.blockSignals(True)
        self.sfs_light_combo.clear()
        default = None
        if self.ds is not None:
            for i in self.checked_lights():
                t, p = self.ds.lights.angles_deg[i]
                head_on = bool(R.sfs_light_problem(t))
                self.sfs_light_combo.addItem(f"{i}: θ={t:g}° φ={p:g}°" + ("  (head-on: flat)" if head_on else ""), i)
                if default is None and not head_on:
                    default = i
        j = self.sfs_light_combo.findData(prev) if prev is not None else -1
        if j < 0 and default is not None:
            j = self.sfs_light_combo.findData(default)
        self.sfs_light_combo.setCurrentIndex(max(j, 0) if self.sfs_light_combo.count() else -1)
        self.sfs_light_combo.blockSignals(False)
        self._update_controls()

    def sfs_light(self) -> int | None:
        d = self.sfs_light_combo.currentData()
        return None if d is None else int(d)

    def update_controls(self) -> None:
        self._update_controls()

    def _update_controls(self) -> None:
        busy = self.running()
        ok = self.ds is not None and len(self.checked_lights()) >= 3 and not busy
        self.compute_button.setEnabled(ok)
        self.sfs_button.setEnabled(self.ds is not None and self.sfs_light() is not None and not busy)
        self.compare_button.setEnabled(not busy and (self.result is not None or self.stored_normals is not None))
        if self.ds is not None:
            self.compute_button.setToolTip(f"{len(self.checked_lights())} lights checked (3 or more needed)")
            l = self.sfs_light()
            self.sfs_warning.setText(R.sfs_light_problem(self.ds.lights.theta_deg[l]) if l is not None else
                                     "check at least one light")
        else:
            self.sfs_warning.setText("")

    # ------------------------------------------------------------------ running
    def quality_target(self) -> str:
        return "rangemap"

    def set_controls(self, options: dict) -> None:
        """Show range-map options (a quality preset or a trade point): integration method, robust, the lights'
        θ limit (applied to the checked lights)."""
        if "method" in options:
            i = self.method_combo.findData(options["method"])
            if i >= 0:
                self.method_combo.setCurrentIndex(i)
        if "robust" in options:
            self.robust_check.setChecked(bool(options["robust"]))
        if "max_theta" in options:
            t = options["max_theta"]
            self.theta_spin.setValue(90.0 if t is None else float(t))
            if self.ds is not None:
                self.set_lights_max_theta(self.theta_spin.value())

    def options(self) -> RangeMapOptions:
        """The range-map options the controls say: the view and checked lights by index, method, kernel, robust
        and λ (the others as :attr:`DEFAULTS`)."""
        return resolve(RangeMapOptions, self.DEFAULTS, view=self.view, lights=tuple(self.checked_lights()),
                       method=self.method_combo.currentData(), fc_kernel=self.kernel_combo.currentData(),
                       robust=self.robust_check.isChecked(), lam=float(self.lam_spin.value()))

    def compute(self):
        """Start the range-map job for the chosen view, lights and method; returns the Job."""
        if self.ds is None:
            return None
        return self.run_job(compute_range_map, str(self.ds.path), self.options(), title="Range map",
                            what="range map", done=self._on_done, failed=self._on_failed)

    def compute_sfs(self, light: int | None = None, confirm: bool | None = None):
        """Start shape from shading on the image of the SFS light (or ``light``); returns the Job.

        A head-on light (flat result) is refused unless confirmed: ``confirm=True`` goes ahead, ``False``
        refuses, None asks (a dialog) when the panel is visible and refuses otherwise."""
        light = self.sfs_light() if light is None else int(light)
        if self.ds is None or light is None:
            return None
        problem = R.sfs_light_problem(self.ds.lights.theta_deg[light])
        if problem:
            if confirm is None:
                confirm = self.isVisible() and QMessageBox.question(
                    self, "Shape from shading", f"Light {light}: {problem}.\n\nRun it anyway?",
                    QMessageBox.Yes | QMessageBox.No, QMessageBox.No) == QMessageBox.Yes
            if not confirm:
                self.show_message(f"Shape from shading not run: light {light}: {problem}.", "warning")
                return None
        return self.run_job(compute_sfs, str(self.ds.path), self.view, light, self.lam_spin.value(),
                            title="Shape from shading", what="range map", done=self._on_done, failed=self._on_failed)

    def compare(self):
        """Integrate the current normal map by every method (a job); returns the Job."""
        normals = self.result.normals if self.result is not None else self.stored_normals
        if normals is None:
            return None
        return self.run_job(compare_job, normals, self.spacing, self.truth, self.kernel_combo.currentData(),
                            title="Compare integration methods", what="range map", done=self._on_compared,
                            failed=self._on_failed)

    def _on_done(self, out: dict) -> None:
        self.result, self.truth = out["result"], out["truth"]
        self.spacing, self.units = out["spacing"], out["units"]
        r = self.result
        self._set_pictures(out["pictures"], r.height, r.normals)
        how = "shape from shading" if r.method == "sfs" else ("robust" if r.robust else "least squares")
        relief = R.relief_stats(r.height, r.spacing)
        stored = ", ".join(f"{k} v{v}" for k, v in r.saved.items())
        txt = (f"View {r.view_index} (θ={r.view_deg[0]:g}°, φ={r.view_deg[1]:g}°), {len(r.light_indices)} light(s) "
               f"{r.light_indices if len(r.light_indices) <= 8 else ''}, {r.method}, {how}; heights in {r.units}, "
               f"range {np.nanmin(r.height):.4g} … {np.nanmax(r.height):.4g} ({relief['height_ptp_px']:.3g} px "
               f"peak to peak); valid {np.mean(r.valid) * 100:.1f}%"
               + (f"; stored as {stored}" if stored else "") + ". " + self._errors_sentence(r.errors))
        if r.warnings:
            txt += " Warnings: " + "; ".join(w.split(": ", 1)[-1] for w in r.warnings)
        self.summary_label.setText(txt)
        self.ctx.log(f"range map: {txt}")
        if relief["flat"]:
            self.show_message(f"The new range map is flat (heights span {relief['height_ptp_px']:.3g} px): it holds "
                              "no relief; the model panels refuse it unless confirmed.", "warning")
        if r.saved.get("range_map"):
            self.shown_version = int(r.saved["range_map"])
            self._refresh_stored()
            self.ctx.offer("range_map", {"dataset": str(Path(self.ds.path).resolve()), "version": self.shown_version})

    def _on_compared(self, cm: dict) -> None:
        self.comparison = cm
        sd = float(np.std(self.truth["height"])) if self.truth and "height" in self.truth else None
        self.table.setRowCount(len(cm))
        for row, (m, v) in enumerate(cm.items()):
            rel = "n/a (no ground truth)" if v["rmse"] is None or not sd else f"{v['rmse'] / sd:.3f}"
            for col, s in enumerate((m, rel, f"{v['seconds'] * 1000:.1f}")):
                self.table.setItem(row, col, QTableWidgetItem(s))

    def _on_table(self, row: int, _col: int) -> None:
        if self.comparison is None:
            return
        m = list(self.comparison)[row]
        self._show_height(self.comparison[m]["height"], f"Range map ({m})")
        self.ctx.log(f"range map shown: {m}")

    def _on_failed(self, exc) -> None:
        self.summary_label.setText(f"Failed: {exc}")

    # ------------------------------------------------------------------ pictures
    def _set_pictures(self, pics: dict, height=None, normals=None) -> None:
        for k, c in self.canvases.items():
            if k in ("height", "error"):
                continue
            c.set_image(pics.get(k))
        if height is not None:
            self._show_height(height, "Range map")
        else:
            self.canvases["height"].set_image(pics.get("height"))
        err = None
        if normals is not None and self.truth is not None and "normals" in self.truth:
            from ...core.rangemap.photometric import angular_error_deg
            err = angular_error_deg(normals, self.truth["normals"])
        if err is not None:
            self.canvases["error"].set_scalar(err, label="normal error", units="°", levels=(0.0, 10.0), cmap="inferno")
            self.titles["error"].setText(f"Normal error vs truth: mean {float(np.nanmean(err)):.2f}° (scale 0–10°)")
        else:
            self.canvases["error"].set_image(None)
            self.canvases["error"].placeholder = "no ground truth in this dataset"
            self.titles["error"].setText("Normal error vs truth")

    def _show_height(self, height, title: str) -> None:
        """The range map with a colour bar in pixel spacings (stored heights are in the dataset's units)."""
        px = np.asarray(height, np.float64) / (float(self.spacing) or 1.0)
        self.canvases["height"].set_scalar(px, label="height", units="px", cmap="viridis")
        self.titles["height"].setText(f"{title}: height in pixel spacings (stored in {self.units or 'pixels'}), "
                                      "zero mean")

    @staticmethod
    def _errors_sentence(e: dict) -> str:
        parts = []
        if "mean_angular_error_deg" in e:
            parts.append(f"mean normal error {e['mean_angular_error_deg']:.2f}° (all pixels)")
        if "height_rmse_relative" in e:
            parts.append(f"height RMSE {e['height_rmse_relative'] * 100:.1f}% of the true std")
        if "albedo_mae" in e:
            parts.append(f"albedo MAE {e['albedo_mae']:.3f}")
        return ("Errors vs ground truth: " + ", ".join(parts) + ".") if parts else \
            "No ground truth in this dataset: no errors to show."

    _fmt_errors = _errors_sentence


PANEL = RangeMapPanel
