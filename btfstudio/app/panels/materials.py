"""The Materials panel: explore the virtual materials and simulate BTF datasets of them (issue 3).

* Pick a **preset** (size, seed, relief), a **view** and a **light** (θ/φ in degrees) and the render
  options (cast shadows, masking/parallax, subsurface, inter-reflection); the preview re-renders in a
  background job with :func:`btfstudio.core.materials.render_image`. The first preview is rendered
  when the panel is first shown, not when the workstation starts.
* The ground-truth maps (height, normals, albedo, specular, roughness, tangent) are shown beside it.
* **Contact sheet** renders the preset's sheet of (view, light) pairs
  (:func:`~btfstudio.core.materials.contact_sheet`); **Save sheet…** writes it as PNG.
* **Simulate dataset…** renders every (view, light) pair of a sampling into a dataset folder with its
  ground truth (:func:`~btfstudio.core.materials.simulate_dataset`: progress, cancel, resume) and
  opens it as the current dataset.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QGridLayout, QGroupBox,
                               QHBoxLayout, QLabel, QLineEdit, QPushButton, QVBoxLayout, QWidget)

from ...core import display
from ..forms import SEED_MAX, add_row, column, combo_box, spin_box
from ..widgets import ImageCanvas
from .base import Panel

GT_MAPS = ("height", "normals", "albedo", "specular", "roughness_x", "tangent_deg")


def gt_picture(material, name: str) -> np.ndarray:
    """A uint8 RGB picture of one ground-truth map of ``material``.

    Height is normalised to its range; specular and roughness are shown on their absolute [0, 1]
    scale; the tangent azimuth maps [0°, 180°) to black … white; normals as (n + 1) / 2 in RGB.
    """
    if name == "normals":
        return np.round(np.clip(material.normals * 0.5 + 0.5, 0, 1) * 255).astype(np.uint8)
    if name == "albedo":
        return display.to_display(material.albedo)
    a = material.height if name == "height" else material.params[name]
    a = np.asarray(a, np.float64)
    if name == "tangent_deg":
        a = np.mod(a, 180.0) / 180.0
    elif name in ("specular", "roughness_x", "roughness_y", "metallic"):
        a = np.clip(a, 0.0, 1.0)  # absolute: these live in [0, 1]
    else:
        lo, hi = float(a.min()), float(a.max())
        a = (a - lo) / (hi - lo) if hi > lo else np.zeros_like(a)
    return np.ascontiguousarray(np.repeat(np.round(a * 255).astype(np.uint8)[..., None], 3, axis=2))


def preview_job(key, material, angles, options, progress=None) -> dict:
    """Job body: (re)make the material when ``key`` changed, render one image and its GT pictures."""
    from ...core.materials import make_material, render_image
    preset, size, seed, relief = key
    if material is None:
        material = make_material(preset, size, seed, relief=relief)
    if progress is not None:
        progress.update(0.5, 1.0, "rendering")
    tl, pl, tv, pv = angles
    img = render_image(material, tl, pl, tv, pv, **options)
    return {"key": key, "material": material, "image": img,
            "gt": {k: gt_picture(material, k) for k in GT_MAPS}}


def sheet_job(material, options, progress=None) -> np.ndarray:
    from ...core.materials import contact_sheet
    return contact_sheet(material, **options)


def simulate_job(material, directions: str, out: str, options, overwrite: bool = False, progress=None):
    from ...core.geometry import sampling
    from ...core.materials import simulate_dataset
    s = sampling(directions)
    ds = simulate_dataset(material, material.size, s, s, out, seed=material.seed, progress=progress,
                          overwrite=overwrite, **options)
    ds.close()
    return out


class MaterialsPanel(Panel):
    TITLE = "Materials"
    ORDER = 15
    DESCRIPTION = "Virtual materials: preview the procedural presets and simulate BTF datasets with ground truth"

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.material = None
        self.image = None
        self.sheet = None
        self.sheet_job = self.simulate_job = None
        self._pending = False
        self._build()
        self.description_label.setText(self._description())
        # Nothing is rendered until the panel is first shown (or a control changes): the main window
        # builds every panel at start-up, and a preview nobody looks at should not take a core.

    def activated(self) -> None:
        """First time shown: render the preview."""
        if self.image is None and not self._busy():
            self.request_preview()

    def _description(self) -> str:
        from ...core.materials import DESCRIPTIONS
        return DESCRIPTIONS.get(self.preset_combo.currentText(), "")

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        from ...core.materials import DESCRIPTIONS, PRESETS
        left, ll = column()

        mat_box = QGroupBox("Material")
        g = QGridLayout(mat_box)
        self.preset_combo = add_row(g, "preset", combo_box(PRESETS, name="preset_combo"))
        for i, p in enumerate(PRESETS):
            self.preset_combo.setItemData(i, DESCRIPTIONS.get(p, ""), 3)  # Qt.ToolTipRole
        self.size_spin = add_row(g, "size", spin_box(
            16, 1024, 128, tooltip="pixels per sample width (the same surface at another sampling)"))
        self.seed_spin = add_row(g, "seed", spin_box(0, SEED_MAX, 0))
        self.relief_spin = add_row(g, "relief", spin_box(0.0, 5.0, 1.0, step=0.25, tooltip="height multiplier (0: flat)"))
        self.description_label = QLabel("")
        self.description_label.setWordWrap(True)
        g.addWidget(self.description_label, 4, 0, 1, 2)
        ll.addWidget(mat_box)

        dir_box = QGroupBox("Directions (degrees)")
        d = QGridLayout(dir_box)
        self.angle_spins = {}
        for r, (name, theta, phi) in enumerate((("view", 45.0, 0.0), ("light", 45.0, 90.0))):
            t = add_row(d, f"{name} θ", spin_box(0.0, 89.0, theta), row=r)
            p = add_row(d, "φ", spin_box(0.0, 360.0, phi, step=15.0, wrapping=True), row=r, col=2)
            self.angle_spins[name] = (t, p)
        ll.addWidget(dir_box)

        opt_box = QGroupBox("Render")
        o = QGridLayout(opt_box)
        self.shadows_check = QCheckBox("cast shadows")
        self.shadows_check.setChecked(True)
        self.masking_check = QCheckBox("masking / parallax")
        self.masking_check.setChecked(True)
        o.addWidget(self.shadows_check, 0, 0)
        o.addWidget(self.masking_check, 0, 1)
        self.subsurface_combo = add_row(o, "subsurface", combo_box(
            ["auto", "on", "off"], tooltip="subsurface blur (auto: on for translucent presets)"))
        self.inter_spin = add_row(o, "inter-reflection", spin_box(
            -1.0, 4.0, -1.0, step=0.25, special="preset",
            tooltip="cavity inter-reflection strength (preset: the material's own)"))
        self.stops_spin = add_row(o, "exposure", spin_box(-8.0, 8.0, 0.0, step=0.5, tooltip="display exposure in stops"))
        ll.addWidget(opt_box)

        sim_box = QGroupBox("Simulate dataset")
        s = QGridLayout(sim_box)
        self.directions_combo = QComboBox()
        self.directions_combo.setEditable(True)
        self.directions_combo.addItems(["sparse", "medium", "bonn81"])
        self.directions_combo.setToolTip("view and light sampling (or rings:θ/n,...)")
        s.addWidget(QLabel("directions"), 0, 0)
        s.addWidget(self.directions_combo, 0, 1, 1, 2)
        self.out_edit = QLineEdit()
        self.out_edit.setPlaceholderText("dataset folder (.btfd)")
        browse = QPushButton("…")
        browse.clicked.connect(self._browse_out)
        s.addWidget(self.out_edit, 1, 0, 1, 2)
        s.addWidget(browse, 1, 2)
        self.simulate_button = QPushButton("Simulate dataset")
        self.simulate_button.setObjectName("simulate_button")
        self.simulate_button.clicked.connect(lambda: self.simulate())
        s.addWidget(self.simulate_button, 2, 0, 1, 3)
        ll.addWidget(sim_box)
        ll.addStretch(1)

        centre, cl = column()
        self.status_label = QLabel("")
        cl.addWidget(self.status_label)
        self.canvas = ImageCanvas(min_size=256)
        self.canvas.setObjectName("preview_canvas")
        self.canvas.placeholder = "rendering…"
        cl.addWidget(self.canvas, 3)
        row = QHBoxLayout()
        self.sheet_button = QPushButton("Contact sheet")
        self.sheet_button.clicked.connect(lambda: self.make_sheet())
        self.save_sheet_button = QPushButton("Save sheet…")
        self.save_sheet_button.setEnabled(False)
        self.save_sheet_button.clicked.connect(self._save_sheet_dialog)
        row.addWidget(self.sheet_button)
        row.addWidget(self.save_sheet_button)
        row.addStretch(1)
        cl.addLayout(row)
        self.sheet_canvas = ImageCanvas(min_size=120)
        self.sheet_canvas.placeholder = "no contact sheet"
        cl.addWidget(self.sheet_canvas, 2)
        cl.addWidget(self.job_bar())

        right = QWidget()
        rl = QGridLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        self.gt_canvases = {}
        for i, k in enumerate(GT_MAPS):
            box = QVBoxLayout()
            box.addWidget(QLabel(f"ground truth: {k}"))
            c = ImageCanvas(min_size=120)
            c.placeholder = "—"
            box.addWidget(c, 1)
            w = QWidget()
            w.setLayout(box)
            rl.addWidget(w, i // 2, i % 2)
            self.gt_canvases[k] = c

        lay = QHBoxLayout(self)
        lay.addWidget(left, 0)
        lay.addWidget(centre, 2)
        lay.addWidget(right, 1)

        for w in (self.preset_combo, self.subsurface_combo):
            w.currentIndexChanged.connect(lambda _i: self.request_preview())
        for w in (self.size_spin, self.seed_spin):
            w.valueChanged.connect(lambda _v: self.request_preview())
        for w in (self.relief_spin, self.inter_spin, *[x for pair in self.angle_spins.values() for x in pair]):
            w.valueChanged.connect(lambda _v: self.request_preview())
        for w in (self.shadows_check, self.masking_check):
            w.toggled.connect(lambda _b: self.request_preview())
        self.stops_spin.valueChanged.connect(lambda _v: self._show_image())

    # ------------------------------------------------------------------ state
    @property
    def key(self) -> tuple:
        return (self.preset_combo.currentText(), int(self.size_spin.value()), int(self.seed_spin.value()),
                float(self.relief_spin.value()))

    @property
    def angles(self) -> tuple:
        (tv, pv), (tl, pl) = self.angle_spins["view"], self.angle_spins["light"]
        return (tl.value(), pl.value(), tv.value(), pv.value())

    def render_options(self) -> dict:
        opts = {"shadows": self.shadows_check.isChecked(), "masking": self.masking_check.isChecked()}
        sub = self.subsurface_combo.currentText()
        if sub != "auto":
            opts["subsurface"] = sub == "on"
        if self.inter_spin.value() >= 0:
            opts["interreflection"] = float(self.inter_spin.value())
        return opts

    def _busy(self) -> bool:
        return self.running()

    def update_controls(self) -> None:
        self.simulate_button.setEnabled(not self.running("simulate_job"))

    # ------------------------------------------------------------------ actions
    def request_preview(self) -> None:
        """Re-render the preview (coalesced: one job at a time, the newest request wins)."""
        self.description_label.setText(self._description())
        if self._busy():
            self._pending = True
            return
        self._pending = False
        mat = self.material if (self.material is not None and self._key_of(self.material) == self.key) else None
        self.run_job(preview_job, self.key, mat, self.angles, self.render_options(), title=f"Render {self.key[0]}",
                     what="Materials preview", bar=False, done=self._preview_done, failed=self._job_failed,
                     cancelled=self._job_failed)

    @staticmethod
    def _key_of(material) -> tuple:
        return material.cached("panel_key", lambda: None)

    def _preview_done(self, res: dict) -> None:
        mat = res["material"]
        mat._cache["panel_key"] = res["key"]
        self.material = mat
        self.image = res["image"]
        for k, pic in res["gt"].items():
            self.gt_canvases[k].set_image(pic)
        lo, hi = mat.height_range
        self.status_label.setText(f"{mat.preset} {mat.size}² seed {mat.seed}: height {lo:.4f} … {hi:.4f} "
                                  f"sample widths; image max {float(self.image.max()):.3f}")
        self._show_image()
        if self._pending:
            self.request_preview()

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block (spinning the event loop) until the preview is rendered and nothing is pending."""
        from ..jobs import _spin_until
        return _spin_until(lambda: not self._busy() and not self._pending and self.image is not None, timeout)

    def _show_image(self) -> None:
        if self.image is not None:
            self.canvas.set_image(display.to_display(self.image, stops=float(self.stops_spin.value())))

    def _job_failed(self, exc) -> None:
        from ...core.errors import Cancelled
        if not isinstance(exc, Cancelled):
            self.status_label.setText(f"error: {exc}")
        if self._pending:
            self.request_preview()

    def make_sheet(self):
        if self.material is None:
            return None

        def done(sheet):
            self.sheet = sheet
            self.sheet_canvas.set_image(sheet)
            self.save_sheet_button.setEnabled(True)
        return self.run_job(sheet_job, self.material, self.render_options(), title="Contact sheet", slot="sheet_job",
                            done=done, failed=self._job_failed)

    def save_sheet(self, path) -> Path:
        from ...core.materials.simulate import write_sheet_png
        return write_sheet_png(path, self.sheet)

    def _save_sheet_dialog(self) -> None:
        if self.sheet is None:
            return
        path, _ = QFileDialog.getSaveFileName(self, "Save contact sheet", f"{self.key[0]}.png", "PNG (*.png)")
        if path:
            self.save_sheet(path)
            self.ctx.log(f"wrote {path}")

    def _browse_out(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Parent folder of the new dataset")
        if path:
            self.out_edit.setText(str(Path(path) / f"{self.key[0]}-{self.key[1]}.btfd"))

    def simulate(self, out: str | None = None, directions: str | None = None):
        """Start the dataset simulation job; opens the dataset when it is done. Returns the job."""
        from ...core.materials import make_material
        out = out or self.out_edit.text().strip()
        if not out:
            self.status_label.setText("choose a dataset folder first")
            return None
        directions = directions or self.directions_combo.currentText().strip()
        mat = self.material if (self.material is not None and self._key_of(self.material) == self.key) \
            else make_material(*self.key[:3], relief=self.key[3])
        return self.run_job(simulate_job, mat, directions, out, self.render_options(), slot="simulate_job",
                            title=f"Simulate {mat.preset} ({directions})", done=self.ctx.open_dataset,
                            failed=self._job_failed)


PANEL = MaterialsPanel
