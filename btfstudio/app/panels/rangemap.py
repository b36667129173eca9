"""The Range maps panel: photometric stereo and normal integration of one view (thesis 5.2.3, 7.2).

* Pick the **view** (combo box or a left click on the polar plot) and the **lights** (the checkable
  list, or "θ ≤" to keep lights up to a polar angle; right-click on the polar plot toggles a light).
* **Compute** runs :func:`btfstudio.core.rangemap.range_map_from_dataset` in a background job
  (method dct / fc / local, robust or plain least squares) and stores the normal map, albedo and range
  map in the dataset as new versions of derived products.
* The results are shown as pictures: normal map, albedo, range map, a 3-D rendering of the range map
  (the virtual-material renderer at an oblique view: no OpenGL needed) and a shaded relief; with
  ground truth, the angular-error map and the errors.
* **Shape from shading** runs the thesis's Alg. 2 on the single image of the first checked light
  (with its λ) and stores the result as a ``range_map`` version too.
* **Compare methods** integrates the current normal map by all three methods and tabulates their
  height error against ground truth (and their times); picking a row shows that method's range map.

All computation is in :mod:`btfstudio.core.rangemap` (and :mod:`.photometric`, :mod:`.integrate`); the jobs
and pictures are :mod:`btfstudio.core.rangemap.pictures`.
"""
from __future__ import annotations

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QCheckBox, QComboBox, QGridLayout, QGroupBox, QHBoxLayout,
                               QLabel, QListWidget, QListWidgetItem, QPushButton, QTableWidget,
                               QTableWidgetItem, QVBoxLayout, QWidget)

from ...core.options import resolve
from ...core.rangemap import pictures as P
from ...core.rangemap.options import RangeMapOptions
from ..forms import add_row, column, combo_box, spin_box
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
        self.light_list.itemChanged.connect(lambda _i: self._update_controls())
        ll.addWidget(self.light_list, 1)

        opts = QGroupBox("Method")
        og = QGridLayout(opts)
        self.method_combo = add_row(og, "Integration", combo_box(
            [("dct", "dct: Poisson, Neumann boundary"), ("fc", "fc: Frankot-Chellappa"),
             ("local", "local: four scans (eqs 5.14-5.16)")], current=d.method), row=0)
        self.kernel_combo = add_row(og, "FC kernel", combo_box(
            [("spectral", "spectral (iω)"), ("central", "central differences")], current=d.fc_kernel), row=1)
        self.robust_check = QCheckBox("Robust (reject shadows and highlights)")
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
        self.lam_spin = add_row(og, "SFS λ", spin_box(
            0.05, 1000.0, d.lam, tooltip="regularisation λ of shape from shading (eq. 5.6): larger = smaller steps"),
            row=5)
        self.sfs_button = QPushButton("Shape from shading (first checked light)")
        self.sfs_button.setToolTip("Thesis Alg. 2 on the single image of the first checked light")
        self.sfs_button.clicked.connect(lambda: self.compute_sfs())
        og.addWidget(self.sfs_button, 6, 0, 1, 2)
        ll.addWidget(opts)

        grid = QWidget()
        gl = QGridLayout(grid)
        gl.setContentsMargins(0, 0, 0, 0)
        self.canvases = {}
        for i, (key, title) in enumerate((("normals", "Normal map"), ("albedo", "Albedo"),
                                          ("height", "Range map"), ("relief3d", "Range map, 3-D"),
                                          ("hillshade", "Shaded relief"), ("error", "Normal error vs truth"))):
            box = QVBoxLayout()
            lab = QLabel(title)
            box.addWidget(lab)
            c = ImageCanvas(min_size=200)
            c.setObjectName(f"canvas_{key}")
            c.placeholder = "compute a range map" if key != "error" else "no ground truth"
            box.addWidget(c, 1)
            gl.addLayout(box, i // 3, i % 3)
            self.canvases[key] = c
        right = QVBoxLayout()
        self.summary_label = QLabel("No dataset")
        self.summary_label.setWordWrap(True)
        self.summary_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        right.addWidget(self.summary_label)
        right.addWidget(grid, 1)
        self.table = QTableWidget(0, 3)
        self.table.setObjectName("compare_table")
        self.table.setHorizontalHeaderLabels(["method", "height RMSE / true std", "ms"])
        from PySide6.QtWidgets import QHeaderView
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.setMaximumHeight(130)
        self.table.cellClicked.connect(self._on_table)
        right.addWidget(self.table)
        right.addWidget(self.job_bar())

        main = QHBoxLayout(self)
        left.setMaximumWidth(320)
        main.addWidget(left)
        main.addLayout(right, 1)
        self._update_controls()

    # ------------------------------------------------------------------ dataset, view and lights
    def on_dataset(self, ds) -> None:
        self.ds = ds
        self.result = self.truth = self.comparison = None
        self.view_combo.blockSignals(True)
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
            self.light_list.blockSignals(True)
            for i, (t, p) in enumerate(ds.lights.angles_deg):
                it = QListWidgetItem(f"{i}: θ={t:g}° φ={p:g}°")
                it.setFlags(it.flags() | Qt.ItemIsUserCheckable)
                it.setCheckState(Qt.Checked)
                self.light_list.addItem(it)
            self.light_list.blockSignals(False)
            self.summary_label.setText(f"{ds.path.name}: {ds.n_views} views × {ds.n_lights} lights, "
                                       f"{ds.height}×{ds.width} px. Pick a view and lights, then compute.")
            if ds.has_derived("range_map"):
                self._show_stored()
        else:
            self.polar.set_directions("view", None)
            self.polar.set_directions("light", None)
            self.summary_label.setText("No dataset")
        self.view_combo.blockSignals(False)
        self._update_controls()

    def _show_stored(self) -> None:
        """Show the latest stored range map (with its normals and albedo) when the dataset has one."""
        st = P.stored_pictures(self.ds)
        if st is None:
            return
        self.spacing, self.units, self.truth = st["spacing"], st["units"], st["truth"]
        self._set_pictures(st["pictures"])
        self.stored_normals = st["normals"]
        h = st["range_map"]
        self.summary_label.setText(f"Stored range map v{h.version} ({h.attrs.get('method')}, "
                                   f"{'robust' if h.attrs.get('robust') else 'least squares'}, view "
                                   f"{h.attrs.get('view_deg')}); errors {self._fmt_errors(h.attrs.get('errors', {}))}")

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
        self._update_controls()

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

    def update_controls(self) -> None:
        self._update_controls()

    def _update_controls(self) -> None:
        ok = self.ds is not None and len(self.checked_lights()) >= 3 and not self.running()
        self.compute_button.setEnabled(ok)
        self.sfs_button.setEnabled(self.ds is not None and len(self.checked_lights()) >= 1 and not self.running())
        self.compare_button.setEnabled(not self.running() and (self.result is not None
                                                             or getattr(self, "stored_normals", None) is not None))
        if self.ds is not None:
            self.compute_button.setToolTip(f"{len(self.checked_lights())} lights checked (3 or more needed)")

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

    def compute_sfs(self):
        """Start shape from shading on the image of the first checked light; returns the Job."""
        lights = self.checked_lights()
        if self.ds is None or not lights:
            return None
        return self.run_job(compute_sfs, str(self.ds.path), self.view, lights[0], self.lam_spin.value(),
                            title="Shape from shading", what="range map", done=self._on_done, failed=self._on_failed)

    def compare(self):
        """Integrate the current normal map by every method (a job); returns the Job."""
        normals = self.result.normals if self.result is not None else getattr(self, "stored_normals", None)
        if normals is None:
            return None
        return self.run_job(compare_job, normals, self.spacing, self.truth, self.kernel_combo.currentData(),
                            title="Compare integration methods", what="range map", done=self._on_compared,
                            failed=self._on_failed)

    def _on_done(self, out: dict) -> None:
        self.result, self.truth = out["result"], out["truth"]
        self.spacing, self.units = out["spacing"], out["units"]
        self._set_pictures(out["pictures"])
        r = self.result
        how = "shape from shading" if r.method == "sfs" else ("robust" if r.robust else "least squares")
        txt = (f"View {r.view_index} (θ={r.view_deg[0]:g}°, φ={r.view_deg[1]:g}°), {len(r.light_indices)} lights, "
               f"{r.method}, {how}; heights in {r.units}, "
               f"range {np.nanmin(r.height):.4g} … {np.nanmax(r.height):.4g}; valid {np.mean(r.valid) * 100:.1f}%; "
               f"saved {r.saved}.")
        if r.errors:
            txt += f" Errors vs ground truth: {self._fmt_errors(r.errors)}."
        if r.warnings:
            txt += " Warnings: " + "; ".join(w.split(": ", 1)[-1] for w in r.warnings)
        self.summary_label.setText(txt)
        self.ctx.log(f"range map: {txt}")

    def _on_compared(self, cm: dict) -> None:
        self.comparison = cm
        sd = float(np.std(self.truth["height"])) if self.truth and "height" in self.truth else None
        self.table.setRowCount(len(cm))
        for row, (m, v) in enumerate(cm.items()):
            rel = "n/a" if v["rmse"] is None or not sd else f"{v['rmse'] / sd:.3f}"
            for col, s in enumerate((m, rel, f"{v['seconds'] * 1000:.1f}")):
                self.table.setItem(row, col, QTableWidgetItem(s))

    def _on_table(self, row: int, _col: int) -> None:
        if self.comparison is None:
            return
        m = list(self.comparison)[row]
        self.canvases["height"].set_image(self.comparison[m]["picture"])
        self.ctx.log(f"range map shown: {m}")

    def _on_failed(self, exc) -> None:
        self.summary_label.setText(f"Failed: {exc}")

    # ------------------------------------------------------------------ pictures
    def _set_pictures(self, pics: dict) -> None:
        for k, c in self.canvases.items():
            c.set_image(pics.get(k))

    @staticmethod
    def _fmt_errors(e: dict) -> str:
        parts = []
        if "mean_angular_error_deg" in e:
            parts.append(f"mean normal error {e['mean_angular_error_deg']:.2f}° (all pixels)")
        if "height_rmse_relative" in e:
            parts.append(f"height RMSE {e['height_rmse_relative'] * 100:.1f}% of the true std")
        if "albedo_mae" in e:
            parts.append(f"albedo MAE {e['albedo_mae']:.3f}")
        return ", ".join(parts) or "none"


PANEL = RangeMapPanel
