"""The Data panel: open or import a dataset, browse its images, show a pixel's ABRDF.

* Open (a dataset folder) and Import (UTIA / UBO2003 / UBO2014, whichever readers are installed) run
  as background jobs; Recent lists the last datasets.
* View and light pickers list every direction with its index, θ and φ; the polar plot shows both
  samplings and the chosen pair (left click picks a view, right click a light).
* The image of the chosen (view, light) pair is shown with an exposure slider (stops; Auto places the
  99th luminance percentile near white). Missing (unwritten) pixels are magenta.
* A click on the image picks a pixel; its ABRDF (all views × lights at that pixel) is read in a job and
  shown as the image of thesis fig. 2.4 (column = view, row = light). A click on the ABRDF image
  selects that (view, light) pair.
* The info table lists ``ds.info()`` and the dataset's attributes.

The computations are :mod:`btfstudio.core.browse` and :mod:`btfstudio.core.display`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, Slot
from PySide6.QtWidgets import (QAbstractItemView, QFileDialog, QHBoxLayout, QHeaderView, QLabel, QListWidget,
                               QMenu, QPushButton, QSlider, QSplitter, QTableWidget, QTableWidgetItem,
                               QToolButton, QVBoxLayout, QDialog)

from ...core import browse, display
from ...core.errors import Cancelled
from .. import importers
from ..dialogs import show_message
from ..forms import column
from ..widgets import ImageCanvas, PolarPlot, size_text
from .base import Panel

#: exposure slider resolution: steps per stop
STEPS_PER_STOP = 10


class DataPanel(Panel):
    """Open, import and browse a BTF dataset; show the ABRDF of a pixel."""

    TITLE = "Data"
    ORDER = 10
    DESCRIPTION = "Open or import a dataset, browse its images by view and light, inspect a pixel's ABRDF"

    def __init__(self, ctx, parent=None):
        super().__init__(ctx, parent)
        self.ds = None
        self.view = 0
        self.light = 0
        self.pixel: tuple[int, int] | None = None
        self.image: np.ndarray | None = None          # linear (H, W, 3) of the current pair
        self.abrdf: np.ndarray | None = None          # linear (L, V, 3) of the current pixel
        self.abrdf_pixel: tuple[int, int] | None = None
        self.abrdf_job = None
        self._abrdf_request = 0
        self._updating = False
        self._build()
        ctx.recent_files_changed.connect(self._rebuild_recent)
        self.follow_dataset()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        top = QHBoxLayout()
        self.open_button = QPushButton("Open dataset…")
        self.open_button.clicked.connect(self.open_dialog)
        self.import_button = QPushButton("Import…")
        self.import_button.clicked.connect(self.import_dialog)
        self.import_button.setEnabled(bool(importers.available_formats()))
        self.recent_button = QToolButton()
        self.recent_button.setText("Recent")
        self.recent_button.setPopupMode(QToolButton.InstantPopup)
        self.recent_menu = QMenu(self.recent_button)
        self.recent_button.setMenu(self.recent_menu)
        self._rebuild_recent()
        self.title_label = QLabel("No dataset open")
        self.title_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        for w in (self.open_button, self.import_button, self.recent_button):
            top.addWidget(w)
        top.addSpacing(12)
        top.addWidget(self.title_label, 1)

        # left: pickers and polar plot
        left, ll = column()
        ll.addWidget(QLabel("View"))
        self.view_list = QListWidget()
        self.view_list.setObjectName("view_list")
        ll.addWidget(self.view_list, 1)
        ll.addWidget(QLabel("Light"))
        self.light_list = QListWidget()
        self.light_list.setObjectName("light_list")
        ll.addWidget(self.light_list, 1)
        for lw in (self.view_list, self.light_list):
            lw.setSelectionMode(QAbstractItemView.SingleSelection)
            lw.setUniformItemSizes(True)
        self.view_list.currentRowChanged.connect(self._on_view_row)
        self.light_list.currentRowChanged.connect(self._on_light_row)
        self.polar = PolarPlot()
        self.polar.direction_clicked.connect(self._on_polar)
        ll.addWidget(self.polar, 1)
        left.setMinimumWidth(190)

        # centre: image and exposure
        centre, cl = column()
        self.image_title = QLabel("")
        cl.addWidget(self.image_title)
        self.image_canvas = ImageCanvas()
        self.image_canvas.setObjectName("image_canvas")
        self.image_canvas.placeholder = "Open or import a dataset"
        self.image_canvas.pixel_clicked.connect(self.set_pixel)
        self.image_canvas.pixel_hovered.connect(self._on_hover)
        self.image_canvas.save_requested.connect(lambda: self.save_picture_dialog("image"))
        cl.addWidget(self.image_canvas, 1)
        er = QHBoxLayout()
        er.addWidget(QLabel("Exposure"))
        self.exposure_slider = QSlider(Qt.Horizontal)
        self.exposure_slider.setRange(-12 * STEPS_PER_STOP, 12 * STEPS_PER_STOP)
        self.exposure_slider.setValue(0)
        self.exposure_slider.setToolTip("Display exposure in stops (×2 per stop); the data are not changed")
        self.exposure_slider.valueChanged.connect(self._on_exposure)
        er.addWidget(self.exposure_slider, 1)
        self.exposure_label = QLabel("+0.0 EV")
        self.exposure_label.setMinimumWidth(60)
        er.addWidget(self.exposure_label)
        self.auto_button = QPushButton("Auto")
        self.auto_button.setToolTip("Put the 99th luminance percentile of this image near white")
        self.auto_button.clicked.connect(self.auto_expose)
        er.addWidget(self.auto_button)
        cl.addLayout(er)
        self.hover_label = QLabel("")
        cl.addWidget(self.hover_label)

        # right: ABRDF and info
        right, rl = column()
        self.abrdf_title = QLabel("ABRDF: click a pixel of the image")
        rl.addWidget(self.abrdf_title)
        self.abrdf_canvas = ImageCanvas(x_label="view index →", y_label="light index →")
        self.abrdf_canvas.setObjectName("abrdf_canvas")
        self.abrdf_canvas.placeholder = "ABRDF (view × light) of a pixel"
        self.abrdf_canvas.pixel_clicked.connect(self._on_abrdf_click)
        self.abrdf_canvas.save_requested.connect(lambda: self.save_picture_dialog("abrdf"))
        rl.addWidget(self.abrdf_canvas, 3)
        self.info_table = QTableWidget(0, 2)
        self.info_table.setObjectName("info_table")
        self.info_table.setHorizontalHeaderLabels(["Property", "Value"])
        self.info_table.verticalHeader().setVisible(False)
        self.info_table.horizontalHeader().setSectionResizeMode(0, QHeaderView.ResizeToContents)
        self.info_table.horizontalHeader().setStretchLastSection(True)
        self.info_table.setEditTriggers(QAbstractItemView.NoEditTriggers)
        rl.addWidget(self.info_table, 2)

        split = QSplitter(Qt.Horizontal)
        split.addWidget(left)
        split.addWidget(centre)
        split.addWidget(right)
        split.setStretchFactor(1, 3)
        split.setStretchFactor(2, 2)
        split.setSizes([220, 560, 420])
        lay = QVBoxLayout(self)
        lay.addLayout(top)
        lay.addWidget(split, 1)

    # ----------------------------------------------------------- open / import
    @Slot()
    def open_dialog(self) -> None:
        start = self.ctx.setting("paths/open_dir", str(Path.home()), str)
        p = QFileDialog.getExistingDirectory(self, "Open BTF dataset folder", start)
        if p:
            self.ctx.settings.setValue("paths/open_dir", str(Path(p).parent))
            self.open_path(p)

    def open_path(self, path):
        """Open the dataset folder ``path`` in a background job; returns the job."""
        return self.ctx.open_dataset_job(path, on_error=self._open_failed)

    def _open_failed(self, exc) -> None:
        if not isinstance(exc, Cancelled) and self.isVisible():
            show_message(self, "Open dataset", str(exc))

    @Slot()
    def import_dialog(self) -> None:
        from ..dialogs import ImportDialog, start_import

        formats = importers.available_formats()
        if not formats:
            show_message(self, "Import", "No format readers are installed.", "info")
            return
        dlg = ImportDialog(self.ctx, formats, self)
        if dlg.exec() == QDialog.Accepted:
            start_import(self.ctx, dlg.chosen, dlg.src_path, dlg.out_path, parent=self, options=dlg.options)

    @Slot()
    def _rebuild_recent(self, *_):
        self.recent_menu.clear()
        files = self.ctx.recent_files()
        for f in files:
            self.recent_menu.addAction(f, lambda p=f: self.open_path(p))
        self.recent_button.setEnabled(bool(files))

    # --------------------------------------------------------------- dataset
    @Slot(object)
    def on_dataset(self, ds) -> None:
        self.ds = ds
        self.image = self.abrdf = None
        self.pixel = self.abrdf_pixel = None
        self._abrdf_request += 1
        self._updating = True
        try:
            self.view_list.clear()
            self.light_list.clear()
            if ds is None:
                self.title_label.setText("No dataset open")
                self.polar.set_directions("view", None)
                self.polar.set_directions("light", None)
                self.image_canvas.set_image(None)
                self.abrdf_canvas.set_image(None)
                self.info_table.setRowCount(0)
                self.image_title.setText("")
                self.abrdf_title.setText("ABRDF: click a pixel of the image")
                return
            self.view_list.addItems(browse.direction_labels(ds.views))
            self.light_list.addItems(browse.direction_labels(ds.lights))
            self.polar.set_directions("view", ds.views.angles_deg)
            self.polar.set_directions("light", ds.lights.angles_deg)
            self.title_label.setText(f"<b>{ds.material or Path(ds.path).name}</b> — {ds.path}")
            # ABRDF image: rows are lights, columns views; lines mark where a new θ ring starts
            self.abrdf_canvas.set_separators(browse.ring_boundaries(ds.lights), browse.ring_boundaries(ds.views))
            self._fill_info(ds)
        finally:
            self._updating = False
        self.view = self.light = 0
        self.view_list.setCurrentRow(0)
        self.light_list.setCurrentRow(0)
        self.show_pair(0, 0)
        if self.ctx.setting("data/auto_exposure", True, bool):
            self.auto_expose()
        self.set_pixel(ds.height // 2, ds.width // 2)

    def _fill_info(self, ds) -> None:
        info = ds.info()
        rows = []
        for k, v in info.items():
            if k == "bytes":
                v = f"{v:,} ({size_text(v)})"
            elif isinstance(v, (list, tuple)):
                v = ", ".join(map(str, v)) or "(none)"
            rows.append((k, str(v)))
        rows.append(("view sampling", f"{ds.views.name} ({len(ds.views)})"))
        rows.append(("light sampling", f"{ds.lights.name} ({len(ds.lights)})"))
        for k, v in sorted((ds.attrs or {}).items()):
            rows.append((f"attr: {k}", str(v)))
        prov = ds.provenance or []
        if prov:
            last = prov[-1]
            rows.append(("provenance", " → ".join(str(p.get("step", "?")) for p in prov)
                         + (f" (last: {last.get('time', '')})" if isinstance(last, dict) else "")))
        self.info_table.setRowCount(len(rows))
        for i, (k, v) in enumerate(rows):
            self.info_table.setItem(i, 0, QTableWidgetItem(k))
            item = QTableWidgetItem(v)
            item.setToolTip(v)
            self.info_table.setItem(i, 1, item)

    def info_rows(self) -> dict[str, str]:
        """The info table as a dict (for tests and copy-paste)."""
        return {self.info_table.item(i, 0).text(): self.info_table.item(i, 1).text()
                for i in range(self.info_table.rowCount())}

    # --------------------------------------------------------------- browsing
    @property
    def stops(self) -> float:
        return self.exposure_slider.value() / STEPS_PER_STOP

    def set_exposure(self, stops: float) -> None:
        self.exposure_slider.setValue(int(round(stops * STEPS_PER_STOP)))

    @Slot()
    def auto_expose(self) -> None:
        if self.image is not None:
            self.set_exposure(display.auto_exposure(self.image))

    @Slot(int)
    def _on_exposure(self, value: int) -> None:
        self.exposure_label.setText(f"{value / STEPS_PER_STOP:+.1f} EV")
        self._render_image()
        self._render_abrdf()

    @Slot(int)
    def _on_view_row(self, row: int) -> None:
        if not self._updating and row >= 0:
            self.show_pair(row, self.light)

    @Slot(int)
    def _on_light_row(self, row: int) -> None:
        if not self._updating and row >= 0:
            self.show_pair(self.view, row)

    @Slot(str, int)
    def _on_polar(self, name: str, index: int) -> None:
        if name == "view":
            self.show_pair(index, self.light)
        else:
            self.show_pair(self.view, index)

    def show_pair(self, view: int, light: int) -> None:
        """Show the image of (view, light) and select it in the pickers, the polar plot and the ABRDF."""
        if self.ds is None:
            return
        self.view, self.light = int(view), int(light)
        self._updating = True
        try:
            self.view_list.setCurrentRow(self.view)
            self.light_list.setCurrentRow(self.light)
        finally:
            self._updating = False
        self.polar.select("view", self.view)
        self.polar.select("light", self.light)
        self.image = browse.read_image_safe(self.ds, self.view, self.light)
        vt, vp = self.ds.views.angles_deg[self.view]
        lt, lp = self.ds.lights.angles_deg[self.light]
        st = display.pixel_stats(self.image)
        miss = f", {st['missing']:.0%} missing" if st["missing"] > 0 else ""
        self.image_title.setText(f"view {self.view} (θv {vt:g}°, φv {vp:g}°) · light {self.light} "
                                 f"(θl {lt:g}°, φl {lp:g}°) — max {st['max']:.4g}, mean {st['mean']:.4g}{miss}")
        self._render_image()
        self.abrdf_canvas.set_marker(self.light, self.view)

    def _render_image(self) -> None:
        if self.image is None:
            self.image_canvas.set_image(None)
            return
        self.image_canvas.set_image(display.to_display(self.image, self.stops))

    @Slot(int, int)
    def _on_hover(self, row: int, col: int) -> None:
        if self.image is None or row < 0:
            self.hover_label.setText("")
            return
        r, g, b = self.image[row, col]
        self.hover_label.setText(f"pixel (row {row}, col {col}): RGB {r:.4g} {g:.4g} {b:.4g}")

    @Slot(int, int)
    def set_pixel(self, y: int, x: int):
        """Select pixel (y, x) and read its ABRDF in a background job (returns the job)."""
        if self.ds is None:
            return None
        self.pixel = (int(y), int(x))
        self.image_canvas.set_marker(y, x)
        self._abrdf_request += 1
        req = self._abrdf_request
        self.abrdf_title.setText(f"ABRDF of pixel (row {y}, col {x}): reading…")

        def done(img, req=req, px=(int(y), int(x))):
            if req != self._abrdf_request:   # a newer pixel was picked meanwhile
                return
            self.abrdf, self.abrdf_pixel = img, px
            self.abrdf_title.setText(f"ABRDF of pixel (row {px[0]}, col {px[1]}): "
                                     f"{img.shape[1]} views × {img.shape[0]} lights (fig. 2.4)")
            self._render_abrdf()

        def failed(exc, req=req):
            if req == self._abrdf_request:
                self.abrdf_title.setText(f"ABRDF: {exc}")

        return self.run_job(browse.abrdf_image, self.ds, int(y), int(x), title=f"ABRDF ({y}, {x})",
                            slot="abrdf_job", bar=False, done=done, failed=failed)

    def _render_abrdf(self) -> None:
        if self.abrdf is None:
            self.abrdf_canvas.set_image(None)
            return
        self.abrdf_canvas.set_image(display.to_display(self.abrdf, self.stops))
        self.abrdf_canvas.set_marker(self.light, self.view)

    def save_picture(self, which: str, path, cell: int = 1) -> Path:
        """Write the shown image (``which='image'``) or ABRDF (``'abrdf'``) as an 8-bit sRGB PNG at
        the current exposure; ``cell`` enlarges each pixel to a cell × cell block."""
        from ...core.imageio import write_png8
        a = self.image if which == "image" else self.abrdf
        if a is None:
            raise ValueError(f"no {which} is shown")
        pic = display.to_display(a, self.stops)
        if cell > 1:
            pic = np.repeat(np.repeat(pic, int(cell), axis=0), int(cell), axis=1)
        return write_png8(path, pic)

    def save_picture_dialog(self, which: str) -> None:
        if self.ds is None:
            return
        if which == "image":
            name = f"{Path(self.ds.path).stem}_v{self.view:02d}_l{self.light:02d}.png"
        elif self.abrdf_pixel is not None:
            name = f"{Path(self.ds.path).stem}_abrdf_y{self.abrdf_pixel[0]}_x{self.abrdf_pixel[1]}.png"
        else:
            return
        start = str(Path(self.ctx.setting("paths/save_dir", str(Path.home()), str)) / name)
        p, _ = QFileDialog.getSaveFileName(self, "Save picture", start, "PNG images (*.png)")
        if p:
            self.ctx.settings.setValue("paths/save_dir", str(Path(p).parent))
            try:
                self.save_picture(which, p, cell=1 if which == "image" else 8)
                self.ctx.log(f"saved {p}")
            except Exception as exc:
                show_message(self, "Save picture", str(exc), "error")

    @Slot(int, int)
    def _on_abrdf_click(self, row: int, col: int) -> None:
        self.show_pair(col, row)     # column = view, row = light


PANEL = DataPanel
