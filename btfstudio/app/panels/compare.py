"""The Compare panel: the original BTF and its models on one 3D object, side by side (issue 15, thesis 4.1–4.3,
8.2.5, figures 7.13–7.16 and 9.2–9.3).

* **Panes.** 1, 2 or 4 panes of one :class:`~btfstudio.app.glview.CompareView` (one GL context, one camera,
  one light). Each pane shows a source alone, split with a second one (the *Split* slider moves the
  line), or their difference ``|a − b| × gain`` with a colour bar. By default: original | PLM | PLM-C |
  MRF, or what the dataset has.
* **Sources** are what the current dataset has: the measured images (*original*), the head-on image
  (*plain*) and every stored model version under ``DATASET/derived/model-KIND/NNN`` (LM, PLM, PLM-C and
  the MRF models). They are prepared (tiled, mip-mapped, MRF subspaces synthesised) in a background job
  with progress and cancel, only when a pane needs them.
* **Camera** (left-drag orbit, middle- or Shift-drag pan, wheel zoom) and **light** (Ctrl-drag, or the
  θ / φ / distance boxes) are locked across panes. While they move the panes render at a reduced
  resolution (adaptive), at full resolution once still; each pane shows its frame time.
* **Mesh**: plane, sphere, cylinder, torus, the armrest, or a mesh file (OBJ, PLY, glTF, ... via trimesh).
* **Snapshot** writes the panes as PNG with the scene in its metadata; **Save scene** / **Open scene**
  write and read scene files (JSON; a snapshot PNG opens as its scene). ``btfstudio render --scene``
  renders the same scene headless.

All rendering is :mod:`btfstudio.render`'s; this panel only chooses what to show.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QCheckBox, QFileDialog, QGridLayout, QHBoxLayout, QLabel, QPushButton, QSizePolicy,
                               QSlider, QVBoxLayout)

from ...core.errors import BTFStudioError, InputError
from ...render.scene import COMPARE_SOURCES
from ..dialogs import show_message
from ..forms import add_row, combo_box, spin_box
from ..glview import MODES, CompareView, PaneSpec
from .base import Panel

#: the default panes (issue 15): original | PLM | PLM-C | MRF
DEFAULT_KINDS = COMPARE_SOURCES
#: labels of the source kinds
KIND_LABELS = {"original": "original", "plain": "plain (head-on image)", "lm": "LM", "plm": "PLM",
               "plmc": "PLM-C", "mrf": "MRF"}
#: stored model products, by source kind
MODEL_PRODUCTS = {"lm": ("model-lm",), "plm": ("model-plm",), "plmc": ("model-plmc",),
                  "mrf": ("model-car2d", "model-car3d", "model-gmrf", "model-mrf")}
SHAPE_ITEMS = (("armrest", "armrest"), ("sphere", "sphere"), ("cylinder", "cylinder"), ("torus", "torus"),
               ("plane", "plane"), ("file", "mesh file…"))
MODE_ITEMS = (("single", "alone"), ("split", "split with"), ("difference", "difference with"))
MESH_FILTER = "Meshes (*.obj *.ply *.stl *.off *.glb *.gltf);;All files (*)"


@dataclass
class SourceEntry:
    """A source a pane can show: ``key`` (the scene's material name), its kind, label and material."""

    key: str
    kind: str
    label: str
    material: object      # btfstudio.render.scene.Material


def dataset_sources(ds, view_options=None) -> list[SourceEntry]:
    """The sources of a dataset: original, every stored model version (latest of each kind first, named
    after its kind; older ones ``model-KIND/NNN``), and the head-on image."""
    from ...render.scene import Material, ViewOptions, material_options
    opts = view_options or ViewOptions()
    path = Path(ds.path)
    out = [SourceEntry("original", "original", "original",
                       Material("original", str(path), material_options("original", opts)))]
    for kind, products in MODEL_PRODUCTS.items():
        found = []
        for name in products:
            for v in ds.derived_versions(name):
                folder = path / "derived" / name / f"{v:03d}"
                found.append((folder.stat().st_mtime, name, v, folder))
        found.sort(key=lambda f: (-f[0], f[1], -f[2]))
        for i, (_, name, v, folder) in enumerate(found):
            key = kind if i == 0 else f"{name}/{v:03d}"
            label = f"{KIND_LABELS[kind]} ({name}/{v:03d})" if len(found) > 1 or kind == "mrf" else KIND_LABELS[kind]
            out.append(SourceEntry(key, kind, label,
                                   Material(kind, str(folder), material_options(kind, opts, path))))
    out.append(SourceEntry("plain", "plain", KIND_LABELS["plain"], Material("plain", str(path), {})))
    return out


def default_panes(entries, n: int = 4) -> list[PaneSpec]:
    """original | PLM | PLM-C | MRF where the dataset has them; a missing kind gives its pane to the next
    source not yet shown."""
    keys = [e.key for e in entries]
    chosen = []
    for kind in DEFAULT_KINDS[:n]:
        chosen.append(kind if kind in keys else None)
    rest = [k for k in keys if k not in chosen and k != "plain"]
    chosen = [k if k is not None else (rest.pop(0) if rest else None) for k in chosen]
    while len(chosen) < n:
        chosen.append(rest.pop(0) if rest else (keys[0] if keys else None))
    return [PaneSpec(k or (keys[0] if keys else None)) for k in chosen]


def prepare_sources(materials: dict, base=None, progress=None) -> dict:
    """Open the :class:`~btfstudio.render.sources.Source` of each material (reading, tiling, mip-mapping,
    synthesising: the CPU part; textures go to the GPU on first draw). Returns {name: Source or the
    :class:`BTFStudioError` that explains why it could not be made}."""
    from ...core.progress import report
    from ...render.sources import open_source
    out = {}
    n = len(materials)
    for i, (name, mat) in enumerate(materials.items()):
        report(progress, i, n, f"preparing {name}")
        try:
            out[name] = open_source(mat, base)
        except BTFStudioError as exc:
            out[name] = exc
    report(progress, n, n, "sources ready")
    return out


def prepare_mesh(spec, camera, size, fov_deg: float, progress=None):
    """(mesh, camera at the same angles whose distance fits the mesh in a picture of ``size``)."""
    from ...core.progress import report
    from ...render.mesh import make_mesh
    from ...render.scene import ViewOptions, build_scene
    report(progress, 0, 2, "mesh")
    mesh = make_mesh(spec)
    report(progress, 1, 2, "fitting the camera")
    sc = build_scene({}, ViewOptions(mesh=mesh, camera=(camera.theta, camera.phi, 0.0), size=tuple(size),
                                     fov_deg=fov_deg))
    return mesh, sc.camera


class _PaneControls:
    """The row of one pane: its source, the mode and the second source."""

    def __init__(self, index: int, on_change):
        self.label = QLabel(f"{index + 1}")
        self.label.setStyleSheet("font-weight: bold")
        self.a = combo_box([], tooltip=f"pane {index + 1}: the source shown", name=f"pane{index + 1}_a")
        self.mode = combo_box(MODE_ITEMS, tooltip="the pane shows the source alone, a split screen between "
                                                  "it and a second source, or their difference",
                              name=f"pane{index + 1}_mode")
        self.b = combo_box([], tooltip=f"pane {index + 1}: the second source (split or difference)",
                           name=f"pane{index + 1}_b")
        for w in (self.a, self.b):
            w.setSizeAdjustPolicy(w.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
            w.setMinimumContentsLength(9)
            w.setSizePolicy(QSizePolicy.Expanding, QSizePolicy.Fixed)
        for w in (self.a, self.mode, self.b):
            w.currentIndexChanged.connect(lambda _i: on_change())

    def widgets(self):
        return (self.label, self.a, self.mode, self.b)

    def set_entries(self, entries) -> None:
        for w in (self.a, self.b):
            w.blockSignals(True)
            w.clear()
            for e in entries:
                w.addItem(e.label, e.key)
            w.blockSignals(False)

    def set_spec(self, spec: PaneSpec) -> None:
        for w, v in ((self.a, spec.a), (self.mode, spec.mode), (self.b, spec.b)):
            w.blockSignals(True)
            i = w.findData(v) if v is not None else -1
            if i >= 0 or w is self.b:
                w.setCurrentIndex(i)          # the second source is blank while the pane shows one
            w.blockSignals(False)
        self.b.setEnabled(spec.mode != "single")

    def spec(self) -> PaneSpec:
        mode = self.mode.currentData() or "single"
        return PaneSpec(self.a.currentData(), mode, self.b.currentData() if mode != "single" else None)

    def set_visible(self, on: bool) -> None:
        for w in self.widgets():
            w.setVisible(on)


class ComparePanel(Panel):
    """The original and its models on a 3D object, under one camera and one light."""

    TITLE = "Compare"
    ORDER = 65
    DESCRIPTION = "The original BTF and its models (LM, PLM, PLM-C, MRF) on 3D objects side by side"

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        from ...render.scene import Camera, Light, Scene, SceneObject, ViewOptions
        self.options = ViewOptions()
        self.ds = None
        self.entries: dict[str, SourceEntry] = {}
        self.specs: list[PaneSpec] = [PaneSpec() for _ in range(4)]
        self.failed: dict[str, str] = {}
        self.shown = False
        self._generation = 0
        self._more = False
        o = self.options
        self.scene = Scene([SceneObject(o.mesh, "original")], {},
                           Camera(o.camera[0], o.camera[1], 500.0, fov_deg=o.fov_deg),
                           Light(*o.light, o.intensity, o.directional), tuple(o.background), o.exposure)
        self.mesh_spec = o.mesh
        self._build()
        self.follow_dataset()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        row1 = QHBoxLayout()
        self.panes_combo = add_row(row1, "Panes", combo_box([(1, "1"), (2, "2"), (4, "4")], 4, name="panes"))
        self.panes_combo.currentIndexChanged.connect(lambda _i: self._panes_changed())
        self.mesh_combo = add_row(row1, "Mesh", combo_box(SHAPE_ITEMS, "armrest", name="mesh"))
        self.mesh_combo.activated.connect(lambda _i: self._mesh_chosen())
        self.exposure_spin = add_row(row1, "Exposure", spin_box(
            -8.0, 8.0, float(self.options.exposure), step=0.25, decimals=2, suffix=" EV",
            tooltip="exposure of every pane in stops"))
        self.exposure_spin.valueChanged.connect(self._exposure_changed)
        self.reset_button = QPushButton("Reset view")
        self.reset_button.setToolTip("the camera back to its default angles, fitted to the mesh")
        self.reset_button.clicked.connect(lambda: self.reset_view())
        row1.addWidget(self.reset_button)
        row1.addStretch(1)
        self.open_button = QPushButton("Open scene…")
        self.open_button.setToolTip("read a scene file (JSON) or a snapshot PNG: mesh, camera, light, panes")
        self.open_button.clicked.connect(self._open_dialog)
        self.save_button = QPushButton("Save scene…")
        self.save_button.setToolTip("write the scene (mesh, camera, light, sources, panes) as JSON; "
                                    "`btfstudio render --scene FILE` renders it")
        self.save_button.clicked.connect(self._save_dialog)
        self.snap_button = QPushButton("Snapshot…")
        self.snap_button.setToolTip("the panes at full resolution as PNG, the scene in its metadata")
        self.snap_button.clicked.connect(self._snapshot_dialog)
        for b in (self.open_button, self.save_button, self.snap_button):
            row1.addWidget(b)

        row2 = QHBoxLayout()
        L = self.scene.light
        self.light_theta = add_row(row2, "Light θ", spin_box(0.0, 90.0, float(L.theta), step=5.0, decimals=1,
                                                             suffix="°", name="light_theta"))
        self.light_phi = add_row(row2, "φ", spin_box(0.0, 360.0, float(L.phi), step=10.0, decimals=1, suffix="°",
                                                     wrapping=True, name="light_phi"))
        self.light_dist = add_row(row2, "distance", spin_box(10.0, 100000.0, float(L.distance), step=50.0,
                                                             decimals=0, suffix=" mm", name="light_distance"))
        self.directional_check = QCheckBox("directional")
        self.directional_check.setChecked(bool(L.directional))
        self.directional_check.setToolTip("a directional light (the distance no longer matters)")
        row2.addWidget(self.directional_check)
        for w in (self.light_theta, self.light_phi, self.light_dist):
            w.setToolTip("the light, locked across panes (or Ctrl-drag in a pane)")
            w.valueChanged.connect(lambda _v: self._light_from_controls())
        self.directional_check.toggled.connect(lambda _v: self._light_from_controls())
        row2.addSpacing(16)
        row2.addWidget(QLabel("Split"))
        self.split_slider = QSlider(Qt.Horizontal)
        self.split_slider.setObjectName("split")
        self.split_slider.setRange(0, 1000)
        self.split_slider.setValue(500)
        self.split_slider.setMinimumWidth(120)
        self.split_slider.setToolTip("where split panes change from their first source to their second")
        self.split_slider.valueChanged.connect(self._split_changed)
        row2.addWidget(self.split_slider, 1)
        self.gain_spin = add_row(row2, "Gain", spin_box(1.0, 256.0, 4.0, step=1.0, decimals=1, prefix="× ",
                                                        tooltip="difference panes show |a − b| × gain "
                                                                "(display-encoded values)", name="gain"))
        self.gain_spin.valueChanged.connect(self._gain_changed)
        row2.addStretch(1)

        self.pane_grid = QGridLayout()
        self.pane_grid.setHorizontalSpacing(6)
        self.pane_grid.setVerticalSpacing(2)
        self.pane_controls = [_PaneControls(i, lambda i=i: self._pane_edited(i)) for i in range(4)]

        self.status_label = QLabel("open a dataset")
        self.status_label.setObjectName("compare_status")
        self.status_label.setWordWrap(True)
        self.status_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.hint_label = QLabel("drag: orbit · Shift/middle-drag: pan · wheel: zoom · Ctrl-drag: light")
        self.hint_label.setStyleSheet("color: gray")

        self.view = CompareView(self)
        self.view.set_scene(None)
        self.view.light_changed.connect(self._light_from_view)
        self.view.failed.connect(self._view_failed)

        lay = QVBoxLayout(self)
        lay.setSpacing(4)
        lay.addLayout(row1)
        lay.addLayout(row2)
        lay.addLayout(self.pane_grid)
        status = QHBoxLayout()
        status.addWidget(self.status_label, 1)
        status.addWidget(self.hint_label)
        lay.addLayout(status)
        lay.addWidget(self.job_bar())
        lay.addWidget(self.view, 1)
        self._layout_pane_controls()
        self.update_controls()

    def n_panes(self) -> int:
        return int(self.panes_combo.currentData() or 1)

    def _layout_pane_controls(self) -> None:
        for pc in self.pane_controls:
            for w in pc.widgets():
                self.pane_grid.removeWidget(w)
        n = self.n_panes()
        cols = 1 if n == 1 else 2
        for i, pc in enumerate(self.pane_controls):
            pc.set_visible(i < n)
            if i < n:
                r, c = divmod(i, cols)
                for j, w in enumerate(pc.widgets()):
                    self.pane_grid.addWidget(w, r, c * 4 + j)
        for c in range(8):
            self.pane_grid.setColumnStretch(c, 1 if c % 4 in (1, 3) else 0)

    # ------------------------------------------------------------------ dataset and sources
    def on_dataset(self, ds) -> None:
        self._generation += 1
        self.cancel_job("load_job")
        self.view.release_sources(list(self.view.sources))
        self.view.pending.clear()
        self.failed.clear()
        self.ds = ds
        if ds is None:
            self.entries = {}
            self.view.set_scene(None)
            self.status_label.setText("open a dataset")
        else:
            try:
                self.entries = {e.key: e for e in dataset_sources(ds, self.options)}
            except BTFStudioError as exc:
                self.entries = {}
                self.status_label.setText(str(exc))
            self.specs = default_panes(list(self.entries.values()), 4)
            self.status_label.setText(self._summary())
        self._entries_changed()
        if ds is not None and self.shown:
            self._start()

    def _summary(self) -> str:
        if self.ds is None:
            return "open a dataset"
        kinds = sorted({e.kind for e in self.entries.values()} - {"plain"}, key=list(KIND_LABELS).index)
        missing = [KIND_LABELS[k] for k in DEFAULT_KINDS if k not in kinds]
        s = f"{Path(self.ds.path).name}: {', '.join(KIND_LABELS[k] for k in kinds)}"
        if missing:
            s += f" (no {', '.join(missing)} model yet: fit one in the Models panels)"
        return s

    def _entries_changed(self) -> None:
        entries = list(self.entries.values())
        for pc, spec in zip(self.pane_controls, self.specs):
            pc.set_entries(entries)
            pc.set_spec(spec)
        self.view.names = {e.key: e.label for e in entries}
        self._apply_panes()

    def activated(self) -> None:
        """Sources are prepared when the panel is first shown (the workstation builds every panel at
        start-up), then whenever a pane needs one."""
        if not self.shown:
            self.shown = True
            if self.ds is not None:
                self._start()

    def _start(self) -> None:
        if self.view.scene is None:
            self.view.set_scene(self.scene)
        self.set_mesh(self.mesh_spec, fit=True)
        self._ensure_sources()

    def needed(self) -> list[str]:
        """Source keys the visible panes show, in pane order."""
        keys = []
        for s in self.specs[:self.n_panes()]:
            keys += [k for k in s.keys() if k not in keys]
        return keys

    def _ensure_sources(self):
        """Prepare the sources the panes need and do not have yet (one background job at a time)."""
        if self.ds is None and not self.entries:
            return None
        want = {k: self.entries[k].material for k in self.needed()
                if k in self.entries and k not in self.view.sources and k not in self.failed}
        if not want:
            return None
        if self.running("load_job"):
            self._more = True
            return self.load_job
        for k in want:
            self.view.pending[k] = "preparing…"
        self.view.update()
        gen = self._generation
        return self.run_job(prepare_sources, want, None, title="Compare: preparing sources",
                            what="preparing sources", slot="load_job",
                            done=lambda res, gen=gen: self._sources_ready(res, gen),
                            failed=lambda exc: self.status_label.setText(f"preparing sources failed: {exc}"),
                            cancelled=lambda _e, keys=list(want): self._load_cancelled(keys))

    def _sources_ready(self, result: dict, gen: int) -> None:
        if gen != self._generation:      # a dataset change came first: these belong to the old one
            return
        for k, v in result.items():
            self.view.pending.pop(k, None)
            if isinstance(v, BTFStudioError):
                self.failed[k] = str(v)
                self.view.pending[k] = "cannot be shown (see the log)"
                self.ctx.log(f"Compare: {self.entries[k].label if k in self.entries else k}: {v}", "error")
            else:
                self.view.sources[k] = v
        keep = {k for s in self.specs for k in s.keys()}
        extra = [k for k in self.view.sources if k not in keep]
        self.view.release_sources(extra)
        if self.failed:
            self.status_label.setText(self._summary() + "  ·  not shown: " + "; ".join(
                f"{self.entries[k].label if k in self.entries else k}: {m}" for k, m in self.failed.items()))
        self.view.update()
        if self._more:
            self._more = False
            self._ensure_sources()

    def _load_cancelled(self, keys) -> None:
        for k in keys:
            self.view.pending[k] = "cancelled (choose it again to prepare it)"
        self.view.update()

    # ------------------------------------------------------------------ panes
    def _panes_changed(self) -> None:
        self._layout_pane_controls()
        self._apply_panes()
        self._ensure_sources()

    def _pane_edited(self, i: int) -> None:
        spec = self.pane_controls[i].spec()
        if spec.mode != "single" and spec.b is None:
            spec.b = spec.a
        self.specs[i] = spec
        self.pane_controls[i].set_spec(spec)
        for k in spec.keys():
            self.failed.pop(k, None) if self.view.pending.get(k, "").startswith("cancelled") else None
        self._apply_panes()
        self._ensure_sources()

    def set_pane(self, i: int, a: str, mode: str = "single", b: str | None = None):
        """Show source ``a`` (alone, or ``mode`` 'split' / 'difference' with ``b``) in pane ``i``; returns the
        job preparing its sources (None when they are ready)."""
        if mode not in MODES:
            raise InputError("pane mode", f"one of {', '.join(MODES)}", repr(mode))
        for k in (a, b):
            if k is not None and k not in self.entries:
                raise InputError(f"pane {i + 1} source", f"one of {sorted(self.entries)}", repr(k))
        self.specs[i] = PaneSpec(a, mode, b if mode != "single" else None)
        self.pane_controls[i].set_spec(self.specs[i])
        self._apply_panes()
        return self._ensure_sources()

    def set_layout(self, n: int) -> None:
        i = self.panes_combo.findData(int(n))
        if i < 0:
            raise InputError("panes", "1, 2 or 4", repr(n))
        self.panes_combo.setCurrentIndex(i)

    def _apply_panes(self) -> None:
        self.view.set_panes(self.specs[:self.n_panes()])

    # ------------------------------------------------------------------ mesh, camera, light
    def _mesh_chosen(self) -> None:
        spec = self.mesh_combo.currentData()
        if spec == "file":
            start = self.ctx.setting("paths/mesh_dir", str(Path.home()), str)
            path, _ = QFileDialog.getOpenFileName(self, "Open a mesh", start, MESH_FILTER)
            if not path:
                self._show_mesh_choice()
                return
            self.ctx.settings.setValue("paths/mesh_dir", str(Path(path).parent))
            spec = {"kind": "file", "path": path, "unit_mm": float(self.options.mesh_unit_mm)}
        self.set_mesh(spec, fit=True)

    def _show_mesh_choice(self) -> None:
        name = self.mesh_spec if isinstance(self.mesh_spec, str) else \
            (self.mesh_spec.get("kind") if isinstance(self.mesh_spec, dict) else "file")
        i = self.mesh_combo.findData(name)
        self.mesh_combo.blockSignals(True)
        self.mesh_combo.setCurrentIndex(i if i >= 0 else self.mesh_combo.findData("file"))
        self.mesh_combo.blockSignals(False)

    def set_mesh(self, spec, fit: bool = True):
        """Put the mesh ``spec`` (a shape name, a dict or a file path) in the scene, built in a background job;
        with ``fit`` the camera keeps its angles and moves to fit the mesh. Returns the job."""
        def done(res, spec=spec):
            mesh, cam = res
            self.mesh_spec = spec
            self.scene.objects[0].mesh = mesh
            if fit:
                self.view.set_camera(cam)
            self._show_mesh_choice()
            self.view.update()

        def failed(exc, spec=spec):
            self._show_mesh_choice()
            self.status_label.setText(f"mesh not loaded: {exc}")
            show_message(self, "Mesh", str(exc), "error")

        size = (max(64, self.view.width() // (2 if self.n_panes() > 1 else 1)),
                max(64, self.view.height() // (2 if self.n_panes() == 4 else 1)))
        return self.run_job(prepare_mesh, spec, self.scene.camera, size, self.scene.camera.fov_deg,
                            title="Compare: mesh", what="loading the mesh", slot="mesh_job", done=done,
                            failed=failed)

    def reset_view(self):
        from ...render.scene import Camera
        o = self.options
        self.scene.camera = Camera(o.camera[0], o.camera[1], self.scene.camera.distance, fov_deg=o.fov_deg)
        return self.set_mesh(self.mesh_spec, fit=True)

    def _light_from_controls(self) -> None:
        L = replace(self.scene.light, theta=self.light_theta.value(), phi=self.light_phi.value() % 360.0,
                    distance=self.light_dist.value(), directional=self.directional_check.isChecked())
        self.scene.light = L
        self.light_dist.setEnabled(not L.directional)
        if self.view.scene is not None:
            self.view.set_light(L, moving=True)

    def _light_from_view(self, L) -> None:
        for w, v in ((self.light_theta, L.theta), (self.light_phi, L.phi), (self.light_dist, L.distance)):
            w.blockSignals(True)
            w.setValue(float(v))
            w.blockSignals(False)

    def _show_light(self) -> None:
        self._light_from_view(self.scene.light)
        self.directional_check.blockSignals(True)
        self.directional_check.setChecked(bool(self.scene.light.directional))
        self.directional_check.blockSignals(False)

    def _exposure_changed(self, v) -> None:
        self.scene.exposure = float(v)
        self.view.update()

    def _split_changed(self, v) -> None:
        self.view.split = v / 1000.0
        self.view.update()

    def _gain_changed(self, v) -> None:
        self.view.gain = float(v)
        self.view.update()

    def _view_failed(self, msg: str) -> None:
        self.ctx.log(f"Compare: {msg}", "error")
        self.status_label.setText(msg)

    # ------------------------------------------------------------------ scene files, snapshots
    def scene_dict(self) -> dict:
        """The scene as a ``btfstudio-scene`` dict: the mesh, camera, light, the panes' sources as
        materials, and the panes themselves under ``"compare"`` (:func:`btfstudio.render.compare.compare_dict`)."""
        from ...render.compare import compare_dict
        from ...render.scene import Scene, SceneObject
        keys = [k for k in self.needed() if k in self.entries]
        mats = {k: self.entries[k].material for k in keys}
        sc = Scene([SceneObject(self.scene.objects[0].mesh, keys[0] if keys else "original")], mats,
                   self.scene.camera, self.scene.light, self.scene.background, self.scene.exposure)
        return compare_dict(sc, self.view.layout())

    def save_scene(self, path) -> Path:
        from ...core import atomic
        path = Path(path)
        atomic.write_json(path, self.scene_dict())
        self.ctx.log(f"Compare: scene saved to {path}")
        return path

    def open_scene(self, path):
        """Read a scene file (or a snapshot PNG): mesh, camera, light, exposure, the panes and their sources.
        A bad file raises :class:`InputError` naming it (and changes nothing). Returns the job preparing
        the sources (or None)."""
        from ...render.compare import load_compare
        path = Path(path)
        sc, layout = load_compare(path)
        specs = [replace(p) for p in layout.panes]
        split, gain = layout.split, layout.gain
        n = len(specs)
        # the scene's materials join the sources (paths resolved against the file's folder)
        from ...render.scene import Material
        rename = {}
        for name, m in sc.materials.items():
            mat = Material(m.source, None if m.path is None else str(sc.resolve(m.path)), dict(m.options))
            key = name
            if key in self.entries and self.entries[key].material.key() != mat.key():
                key = f"{name} ({path.name})"
            rename[name] = key
            if key not in self.entries:
                self.entries[key] = SourceEntry(key, m.source, f"{KIND_LABELS.get(m.source, m.source)} ({path.name}: "
                                                                f"{name})", mat)
            self.failed.pop(key, None)
        self.specs = [PaneSpec(rename[s.a], s.mode, rename.get(s.b) if s.b else None) for s in specs] + \
            self.specs[len(specs):]
        self.specs = (self.specs + [PaneSpec(self.specs[0].a) for _ in range(4)])[:4]
        self.scene.camera = sc.camera
        self.scene.light = sc.light
        self.scene.exposure = sc.exposure
        self.scene.background = sc.background
        self.exposure_spin.blockSignals(True)
        self.exposure_spin.setValue(float(sc.exposure))
        self.exposure_spin.blockSignals(False)
        self._show_light()
        self.view.split, self.view.gain = split, gain
        self.split_slider.blockSignals(True)
        self.split_slider.setValue(int(round(split * 1000)))
        self.split_slider.blockSignals(False)
        self.gain_spin.blockSignals(True)
        self.gain_spin.setValue(gain)
        self.gain_spin.blockSignals(False)
        self.panes_combo.blockSignals(True)
        self.panes_combo.setCurrentIndex(self.panes_combo.findData(n))
        self.panes_combo.blockSignals(False)
        self._layout_pane_controls()
        self._entries_changed()
        self.shown = True
        self.view.set_scene(self.scene)
        mesh = sc.objects[0].mesh
        self.set_mesh(sc.resolve(mesh) if isinstance(mesh, str) and Path(mesh).suffix else
                      ({**mesh, "path": str(sc.resolve(mesh["path"]))} if isinstance(mesh, dict) and "path" in mesh
                       else mesh), fit=False)
        self.ctx.log(f"Compare: scene {path} opened")
        return self._ensure_sources()

    def snapshot(self, path) -> Path:
        """Write the panes at full resolution to ``path`` (PNG), the scene (:meth:`scene_dict`) and the
        render facts (panes, frame times, size, GL renderer) in its metadata."""
        from ... import __version__
        from ...render.snapshot import write_png_with_scene
        img = self.view.render_image()
        info = {"panes": [{"title": self.view.title(s), **asdict(s),
                           "ms": (self.view.last[i].get("ms") if i < len(self.view.last) else None)}
                          for i, s in enumerate(self.specs[:self.n_panes()])],
                "size": [int(img.shape[1]), int(img.shape[0])], "gl": self.view.gl_info,
                "software": f"btfstudio {__version__}", "dataset": None if self.ds is None else str(self.ds.path)}
        out = write_png_with_scene(path, img, self.scene_dict(), info)
        self.ctx.log(f"Compare: snapshot saved to {out}")
        return out

    def _file_action(self, what: str, fn, path) -> None:
        try:
            fn(path)
        except (BTFStudioError, OSError) as exc:
            self.status_label.setText(f"{what} failed: {exc}")
            self.ctx.log(f"Compare: {what} failed: {exc}", "error")
            show_message(self, what, str(exc), "error")

    def _open_dialog(self) -> None:
        start = self.ctx.setting("paths/scene_dir", str(Path.home()), str)
        path, _ = QFileDialog.getOpenFileName(self, "Open a scene", start,
                                              "Scenes (*.json *.png);;All files (*)")
        if path:
            self.ctx.settings.setValue("paths/scene_dir", str(Path(path).parent))
            self._file_action("Open scene", self.open_scene, path)

    def _save_dialog(self) -> None:
        start = self.ctx.setting("paths/scene_dir", str(Path.home()), str)
        path, _ = QFileDialog.getSaveFileName(self, "Save the scene", str(Path(start) / "compare.scene.json"),
                                              "Scenes (*.json)")
        if path:
            self.ctx.settings.setValue("paths/scene_dir", str(Path(path).parent))
            self._file_action("Save scene", self.save_scene, path)

    def _snapshot_dialog(self) -> None:
        start = self.ctx.setting("paths/scene_dir", str(Path.home()), str)
        path, _ = QFileDialog.getSaveFileName(self, "Snapshot", str(Path(start) / "compare.png"), "PNG (*.png)")
        if path:
            self.ctx.settings.setValue("paths/scene_dir", str(Path(path).parent))
            self._file_action("Snapshot", self.snapshot, path)

    # ------------------------------------------------------------------ state
    def update_controls(self) -> None:
        has = self.ds is not None or bool(self.entries)
        for w in (self.save_button, self.snap_button, self.reset_button):
            w.setEnabled(has)

    def shutdown(self) -> None:
        self.cancel_job("load_job")
        self.view.release_sources(list(self.view.sources))


PANEL = ComparePanel
