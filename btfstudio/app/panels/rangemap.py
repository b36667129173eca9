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

All computation is in :mod:`btfstudio.core.rangemap` (and :mod:`.photometric`, :mod:`.integrate`).
"""
from __future__ import annotations

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QGridLayout, QGroupBox, QHBoxLayout,
                               QLabel, QListWidget, QListWidgetItem, QPushButton, QTableWidget,
                               QTableWidgetItem, QVBoxLayout, QWidget)

from ...core import display
from ...core import rangemap as R
from ...core.errors import Cancelled
from ...core.rangemap.photometric import angular_error_deg
from ..widgets import ImageCanvas, PolarPlot
from .base import Panel


def compute_range_map(path, view: int, lights, method: str, robust: bool, fc_kernel: str = "spectral",
                      relief_exaggeration: float = 3.0, progress=None) -> dict:
    """Job body: the range map of a view (stored in the dataset) and its display pictures."""
    from ...core.store import open_dataset
    res = R.range_map_from_dataset(path, view=int(view), lights=lights, method=method, robust=robust,
                                   fc_kernel=fc_kernel, progress=progress.sub(0.0, 0.8) if progress else None)
    with open_dataset(path) as ds:
        truth = R.load_ground_truth(ds)
        spacing, units = R.height_spacing(ds)
    if progress is not None:
        progress.update(0.85, 1.0, "3-D rendering")
    pics = _pictures(res.normals, res.albedo, res.height, spacing, truth, relief_exaggeration)
    return {"result": res, "truth": truth, "spacing": spacing, "units": units, "pictures": pics}


def compute_sfs(path, view: int, light: int, lam: float = 0.5, relief_exaggeration: float = 3.0,
                progress=None) -> dict:
    """Job body: shape from shading of one image (stored in the dataset) and its display pictures."""
    from ...core.store import open_dataset
    res = R.sfs_from_dataset(path, view=int(view), light=int(light), lam=lam,
                             progress=progress.sub(0.0, 0.8) if progress else None)
    with open_dataset(path) as ds:
        truth = R.load_ground_truth(ds)
        spacing, units = R.height_spacing(ds)
    pics = _pictures(res.normals, res.albedo, res.height, spacing, truth, relief_exaggeration)
    return {"result": res, "truth": truth, "spacing": spacing, "units": units, "pictures": pics}


def compare_job(normals, spacing: float, truth, fc_kernel: str = "spectral", progress=None) -> dict:
    """Job body: every integration method on one normal map, with pictures of each range map."""
    th = truth.get("height") if truth else None
    cm = R.compare_methods(normals, spacing=spacing, true_height=th, fc_kernel=fc_kernel)
    for k, v in cm.items():
        v["picture"] = R.height_gray(v["height"])
        if progress is not None:
            progress.update(list(cm).index(k) + 1, len(cm), k)
    return cm


def _pictures(normals, albedo, height, spacing, truth, exaggeration) -> dict:
    alb = albedo if albedo.shape[-1] == 3 else np.repeat(albedo, 3, axis=-1)
    pics = {"normals": R.normal_rgb(normals), "albedo": display.to_display(alb),
            "height": R.height_gray(height),
            "relief3d": display.to_display(R.relief_3d(height, spacing=spacing, exaggeration=exaggeration)),
            "hillshade": R.hillshade(height, spacing=spacing, exaggeration=exaggeration)}
    if truth is not None and "normals" in truth:
        pics["error"] = R.error_rgb(angular_error_deg(normals, truth["normals"]), vmax=10.0)
    return pics


class RangeMapPanel(Panel):
    """Normal, albedo and range maps of one view by photometric stereo."""

    TITLE = "Range maps"
    ORDER = 30
    DESCRIPTION = "Photometric stereo (normals, albedo) and normal integration into a range map"

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.ds = None
        self.result = None
        self.truth = None
        self.spacing = 1.0
        self.units = "pixels"
        self.comparison = None
        self.job = None
        self._build()
        ctx.dataset_changed.connect(self.on_dataset)
        if ctx.dataset is not None:
            self.on_dataset(ctx.dataset)

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        left = QWidget()
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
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
        lh.addWidget(QLabel("Lights θ ≤"))
        self.theta_spin = QDoubleSpinBox()
        self.theta_spin.setRange(0.0, 90.0)
        self.theta_spin.setValue(90.0)
        self.theta_spin.setSuffix("°")
        lh.addWidget(self.theta_spin)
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
        og.addWidget(QLabel("Integration"), 0, 0)
        self.method_combo = QComboBox()
        for m, label in (("dct", "dct: Poisson, Neumann boundary"), ("fc", "fc: Frankot-Chellappa"),
                         ("local", "local: four scans (eqs 5.14-5.16)")):
            self.method_combo.addItem(label, m)
        og.addWidget(self.method_combo, 0, 1)
        og.addWidget(QLabel("FC kernel"), 1, 0)
        self.kernel_combo = QComboBox()
        self.kernel_combo.addItem("spectral (iω)", "spectral")
        self.kernel_combo.addItem("central differences", "central")
        og.addWidget(self.kernel_combo, 1, 1)
        self.robust_check = QCheckBox("Robust (reject shadows and highlights)")
        self.robust_check.setChecked(True)
        og.addWidget(self.robust_check, 2, 0, 1, 2)
        self.compute_button = QPushButton("Compute range map")
        self.compute_button.setObjectName("compute_button")
        self.compute_button.clicked.connect(lambda: self.compute())
        og.addWidget(self.compute_button, 3, 0, 1, 2)
        self.compare_button = QPushButton("Compare methods")
        self.compare_button.clicked.connect(lambda: self.compare())
        og.addWidget(self.compare_button, 4, 0, 1, 2)
        og.addWidget(QLabel("SFS λ"), 5, 0)
        self.lam_spin = QDoubleSpinBox()
        self.lam_spin.setRange(0.05, 1000.0)
        self.lam_spin.setValue(0.5)
        self.lam_spin.setToolTip("regularisation λ of shape from shading (eq. 5.6): larger = smaller steps")
        og.addWidget(self.lam_spin, 5, 1)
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
        ds = self.ds
        try:
            h = ds.load_derived("range_map")
            n = ds.load_derived("normal_map")
            a = ds.load_derived("albedo")
        except Exception:  # a product without the others: nothing to show yet
            return
        self.spacing, self.units = R.height_spacing(ds)
        self.truth = R.load_ground_truth(ds)
        pics = _pictures(n["normals"], a["albedo"], h["height"], self.spacing, self.truth, 3.0)
        self._set_pictures(pics)
        self.stored_normals = n["normals"]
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

    def _update_controls(self) -> None:
        ok = self.ds is not None and len(self.checked_lights()) >= 3 and self.job is None
        self.compute_button.setEnabled(ok)
        self.sfs_button.setEnabled(self.ds is not None and len(self.checked_lights()) >= 1 and self.job is None)
        self.compare_button.setEnabled(self.job is None and (self.result is not None
                                                             or getattr(self, "stored_normals", None) is not None))
        if self.ds is not None:
            self.compute_button.setToolTip(f"{len(self.checked_lights())} lights checked (3 or more needed)")

    # ------------------------------------------------------------------ running
    def compute(self):
        """Start the range-map job for the chosen view, lights and method; returns the Job."""
        if self.ds is None:
            return None
        self.job = self.submit(compute_range_map, str(self.ds.path), self.view, self.checked_lights(),
                               self.method_combo.currentData(), self.robust_check.isChecked(),
                               self.kernel_combo.currentData(), title="Range map",
                               on_done=self._on_done, on_error=self._on_failed)
        self._update_controls()
        return self.job

    def compute_sfs(self):
        """Start shape from shading on the image of the first checked light; returns the Job."""
        lights = self.checked_lights()
        if self.ds is None or not lights:
            return None
        self.job = self.submit(compute_sfs, str(self.ds.path), self.view, lights[0], self.lam_spin.value(),
                               title="Shape from shading", on_done=self._on_done, on_error=self._on_failed)
        self._update_controls()
        return self.job

    def compare(self):
        """Integrate the current normal map by every method (a job); returns the Job."""
        normals = self.result.normals if self.result is not None else getattr(self, "stored_normals", None)
        if normals is None:
            return None
        self.job = self.submit(compare_job, normals, self.spacing, self.truth, self.kernel_combo.currentData(),
                               title="Compare integration methods", on_done=self._on_compared,
                               on_error=self._on_failed)
        self._update_controls()
        return self.job

    def _on_done(self, out: dict) -> None:
        self.job = None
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
        self._update_controls()

    def _on_compared(self, cm: dict) -> None:
        self.job = None
        self.comparison = cm
        sd = float(np.std(self.truth["height"])) if self.truth and "height" in self.truth else None
        self.table.setRowCount(len(cm))
        for row, (m, v) in enumerate(cm.items()):
            rel = "n/a" if v["rmse"] is None or not sd else f"{v['rmse'] / sd:.3f}"
            for col, s in enumerate((m, rel, f"{v['seconds'] * 1000:.1f}")):
                self.table.setItem(row, col, QTableWidgetItem(s))
        self._update_controls()

    def _on_table(self, row: int, _col: int) -> None:
        if self.comparison is None:
            return
        m = list(self.comparison)[row]
        self.canvases["height"].set_image(self.comparison[m]["picture"])
        self.ctx.log(f"range map shown: {m}")

    def _on_failed(self, exc) -> None:
        self.job = None
        self._update_controls()
        if not isinstance(exc, Cancelled):
            self.summary_label.setText(f"Failed: {exc}")
            self.ctx.log(f"range map failed: {exc}", "error")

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
