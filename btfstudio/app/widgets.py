"""Reusable widgets of the workstation: a zoomable image view with axes, colour bar and pixel readout
(pyqtgraph), a polar direction plot, a plot of curves with axes and a legend, and a message bar.

None needs OpenGL, so they work on every Qt platform.
"""
from __future__ import annotations

import math

import numpy as np
from PySide6.QtCore import QPointF, QRectF, QSize, Qt, Signal
from PySide6.QtGui import QColor, QFont, QImage, QPainter, QPen
from PySide6.QtWidgets import QLabel, QSizePolicy, QVBoxLayout, QWidget


def size_text(n: int) -> str:
    """Bytes as B, KiB, MiB, GiB or TiB with three significant digits."""
    x = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if x < 1024:
            return f"{x:.0f} {unit}" if x >= 100 or unit == "B" else f"{x:.3g} {unit}"
        x /= 1024
    return f"{x:.3g} TiB"


def qimage_from_rgb8(rgb8: np.ndarray) -> QImage:
    """A QImage (owning a copy of the pixels) from a uint8 (H, W, 3) array."""
    a = np.ascontiguousarray(rgb8, dtype=np.uint8)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"expected (H, W, 3) uint8, got {a.shape}")
    h, w = a.shape[:2]
    return QImage(a.data, w, h, 3 * w, QImage.Format_RGB888).copy()


class ImageCanvas(QWidget):
    """An image in a zoomable, pannable view (pyqtgraph): axes with ticks, an optional colour bar and a
    pixel readout under the cursor.

    * **Wheel** zooms, a **left drag** pans, **double click** fits the picture again; a **left click**
      picks a pixel (:attr:`pixel_clicked`), the mouse reports the pixel under it (:attr:`pixel_hovered`)
      and the readout line below the picture shows it with its value.
    * Fitted to the pane, a picture smaller than the pane is shown at an **integer zoom** and one larger at
      an integer reduction, so that nearest-neighbour pixels stay square and even.
    * :meth:`set_image` shows an 8-bit RGB picture; :meth:`set_scalar` a scalar map through a colour map,
      with a colour bar labelled with its quantity and units.

    Signals
    -------
    pixel_clicked(row: int, col: int)
        Row and column of the picture's pixel under a left click.
    pixel_hovered(row: int, col: int)
        Under the mouse (-1, -1 when outside).
    save_requested()
        "Save picture as PNG…" from the context menu.

    Parameters
    ----------
    x_label, y_label : str
        Axis captions (the axes are shown when either is given or ``axes`` is True).
    min_size : int
        Smallest width and height in pixels (kept small: the panels must fit a laptop screen).
    axes : bool
        Show the tick axes (in picture pixels, or the units of :meth:`set_axis_scale`).
    readout : bool
        Show the pixel readout line under the picture.
    """

    pixel_clicked = Signal(int, int)
    pixel_hovered = Signal(int, int)
    save_requested = Signal()

    def __init__(self, parent=None, x_label: str = "", y_label: str = "", min_size: int = 120,
                 axes: bool = False, readout: bool = True):
        super().__init__(parent)
        import pyqtgraph as pg
        self._pg = pg
        self._array: np.ndarray | None = None        # what is shown: uint8 (H, W, 3) or a scalar (H, W)
        self._scalar: dict | None = None              # label, units, levels of a scalar map
        self._shape = (0, 0)
        self._zoomed = False                         # the user zoomed or panned: keep the view on updates
        self._fitting = False
        self._scale = (1.0, 1.0)                      # axis units per picture pixel (x, y)
        self._origin = None                           # axis position of the picture's top-left corner
        self.marker: tuple[int, int] | None = None
        self.row_separators: list[int] = []
        self.col_separators: list[int] = []
        self.x_label, self.y_label = x_label, y_label
        self.value_text = None                        # optional callable (row, col) -> str for the readout
        self._placeholder = "no image"

        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        self.view = pg.GraphicsLayoutWidget()
        self.view.setBackground(QColor(40, 40, 44))
        self.view.setFrameShape(self.view.Shape.NoFrame)
        self.view.setMinimumSize(min_size, min_size)
        self.view.setSizePolicy(QSizePolicy.Expanding, QSizePolicy.Expanding)
        self.view.setCursor(Qt.CrossCursor)
        self.plot = self.view.addPlot(row=0, col=0)
        self.plot.setMenuEnabled(False)
        self.plot.hideButtons()
        self.vb = self.plot.getViewBox()
        self.vb.setAspectLocked(True)
        self.vb.invertY(True)                          # row 0 at the top
        self.vb.setDefaultPadding(0.0)
        self.vb.sigRangeChangedManually.connect(self._on_manual_range)
        show_axes = self._axes = axes or bool(x_label or y_label)
        for name in ("left", "bottom"):
            self.plot.showAxis(name, show_axes)
        if x_label:
            self.plot.setLabel("bottom", x_label)
        if y_label:
            self.plot.setLabel("left", y_label)
        for name in ("left", "bottom"):
            ax = self.plot.getAxis(name)
            ax.setTextPen(QColor(200, 200, 200))
            ax.setPen(QColor(150, 150, 150))
        self.item = pg.ImageItem(axisOrder="row-major")
        self.plot.addItem(self.item)
        from PySide6.QtWidgets import QGraphicsPathItem, QGraphicsRectItem
        pen = QPen(QColor(30, 30, 30, 170), 1)
        pen.setCosmetic(True)
        self._sep_item = QGraphicsPathItem()
        self._sep_item.setPen(pen)
        self.plot.addItem(self._sep_item)
        mpen = QPen(QColor(255, 220, 0), 2)
        mpen.setCosmetic(True)
        self._marker_item = QGraphicsRectItem()
        self._marker_item.setPen(mpen)
        self._marker_item.setVisible(False)
        self.plot.addItem(self._marker_item)
        self._text = pg.TextItem("", color=(170, 170, 170), anchor=(0.5, 0.5))
        self.plot.addItem(self._text)
        self.bar = None                                # the colour bar of a scalar map
        self.readout = QLabel(" ")
        self.readout.setObjectName("pixel_readout")
        self.readout.setTextInteractionFlags(Qt.TextSelectableByMouse)
        f = QFont(self.readout.font())
        f.setPointSizeF(max(7.5, f.pointSizeF() - 1))
        self.readout.setFont(f)
        lay.addWidget(self.view, 1)
        lay.addWidget(self.readout)
        self.readout.setVisible(readout)
        sc = self.view.scene()
        sc.sigMouseMoved.connect(self._on_scene_moved)
        sc.sigMouseClicked.connect(self._on_scene_clicked)
        self.view.viewport().installEventFilter(self)
        self.setSizePolicy(QSizePolicy.Expanding, QSizePolicy.Expanding)
        from PySide6.QtCore import QTimer
        self._fit_timer = QTimer(self)         # refit once the layout has settled (dies with the widget)
        self._fit_timer.setSingleShot(True)
        self._fit_timer.timeout.connect(self._refit)
        self._show_placeholder()

    # ------------------------------------------------------------------ content
    def sizeHint(self) -> QSize:
        return QSize(420, 420)

    @property
    def placeholder(self) -> str:
        return self._placeholder

    @placeholder.setter
    def placeholder(self, text: str) -> None:
        self._placeholder = str(text)
        if self._array is None:
            self._show_placeholder()

    def update(self) -> None:   # kept for callers that set .placeholder and then call update()
        if self._array is None:
            self._show_placeholder()
        super().update()

    def _show_axes(self, on: bool) -> None:
        if self._axes:
            for name in ("left", "bottom"):
                self.plot.getAxis(name).setStyle(showValues=on)

    def _show_placeholder(self) -> None:
        self._show_axes(False)            # no ticks over an empty pane
        self._text.setText(self._placeholder)
        self._text.setPos(0.5, 0.5)
        self._text.setVisible(True)
        self.vb.setRange(xRange=(0, 1), yRange=(0, 1), padding=0)

    def set_image(self, rgb8: np.ndarray | None) -> None:
        """Show ``rgb8`` (uint8 (H, W, 3)) or nothing (None)."""
        if rgb8 is None:
            self._set(None)
            return
        a = np.ascontiguousarray(rgb8, dtype=np.uint8)
        if a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"expected (H, W, 3) uint8, got {a.shape}")
        self._scalar = None
        self._set(a)

    def set_scalar(self, values: np.ndarray | None, *, label: str = "", units: str = "", levels=None,
                   cmap: str = "viridis") -> None:
        """Show a scalar map (H, W) through ``cmap`` with a colour bar labelled ``label (units)``.

        ``levels`` (low, high) default to the finite range of ``values``; NaN pixels are transparent."""
        if values is None:
            self._set(None)
            return
        a = np.asarray(values, np.float64)
        if a.ndim != 2:
            raise ValueError(f"expected a scalar map (H, W), got {a.shape}")
        fin = a[np.isfinite(a)]
        if levels is None:
            lo, hi = (float(fin.min()), float(fin.max())) if fin.size else (0.0, 1.0)
        else:
            lo, hi = (float(levels[0]), float(levels[1]))
        if not hi > lo:
            hi = lo + (abs(lo) * 1e-6 or 1e-6)
        self._scalar = {"label": label, "units": units, "levels": (lo, hi), "cmap": cmap}
        self._set(a)

    def _set(self, a) -> None:
        pg = self._pg
        shape = (0, 0) if a is None else a.shape[:2]
        changed = shape != self._shape
        self._array, self._shape = a, shape
        if a is None:
            self.item.clear()
            self._remove_bar()
            self._marker_item.setVisible(False)
            self._show_placeholder()
            self.readout.setText(" ")
            self._zoomed = False
            return
        self._text.setVisible(False)
        self._show_axes(True)
        if self._scalar is None:
            self._remove_bar()
            self.item.setLookupTable(None)
            self.item.setImage(a, autoLevels=False, levels=(0, 255))
        else:
            s = self._scalar
            cmap = pg.colormap.get(s["cmap"])
            self.item.setImage(a.astype(np.float32), autoLevels=False, levels=s["levels"])
            self.item.setColorMap(cmap)
            title = s["label"] + (f" ({s['units']})" if s["units"] else "")
            if self.bar is None:
                self.bar = pg.ColorBarItem(values=s["levels"], colorMap=cmap, label=None, interactive=False,
                                           width=14, colorMapMenu=False)
                self.bar.setImageItem(self.item, insert_in=self.plot)
                ax = self.bar.axis
                ax.enableAutoSIPrefix(False)       # ticks in the units of the label, never "(x0.001)"
                ax.setTextPen(QColor(210, 210, 210))
                ax.setPen(QColor(150, 150, 150))
            else:
                self.bar.setColorMap(cmap)
                self.bar.setLevels(s["levels"])
            self.bar.axis.setLabel(title, color="#d2d2d2")
            self.bar.setVisible(True)
        self.item.setRect(self._rect())
        self._draw_separators()
        self._draw_marker()
        if changed or not self._zoomed:
            self._zoomed = False
            self.fit()

    def _remove_bar(self) -> None:
        if self.bar is not None:
            self.bar.setVisible(False)

    @property
    def image_shape(self) -> tuple[int, int]:
        return self._shape

    @property
    def image_array(self) -> np.ndarray | None:
        """What is shown: the uint8 (H, W, 3) picture or the scalar map (None when empty)."""
        return self._array

    @property
    def colour_bar(self) -> dict | None:
        """The colour bar shown (``label``, ``units``, ``levels``), or None."""
        if self._scalar is None or self.bar is None or not self.bar.isVisible():
            return None
        return {k: self._scalar[k] for k in ("label", "units", "levels")}

    def set_axis_scale(self, sx: float = 1.0, sy: float | None = None, origin=None) -> None:
        """Axis units per picture pixel, and where the picture's top-left corner is on the axes (default: half
        a pixel before 0, so that integer ticks fall on pixel centres). A segmentation index drawn ``cell``
        pixels per cell shows cell indices with ``1 / cell`` and origin (-0.5, -0.5). Pixel signals stay in
        picture pixels."""
        self._scale = (float(sx), float(sx if sy is None else sy))
        self._origin = None if origin is None else (float(origin[0]), float(origin[1]))
        if self._array is not None:
            self.item.setRect(self._rect())
            self._draw_separators()
            self._draw_marker()
            self.fit()

    def _rect(self) -> QRectF:
        """The picture in axis coordinates: pixel (row, col) is centred on (col, row) × the axis scale, so that
        integer ticks fall on pixel centres (view and light indices, pixel coordinates)."""
        h, w = self._shape
        sx, sy = self._scale
        ox, oy = self._corner()
        return QRectF(ox, oy, w * sx, h * sy)

    def _corner(self) -> tuple[float, float]:
        sx, sy = self._scale
        return self._origin if self._origin is not None else (-0.5 * sx, -0.5 * sy)

    # ------------------------------------------------------------------ view
    def fit(self) -> None:
        """Fit the picture to the pane at an integer zoom (or integer reduction) and forget the user's zoom."""
        if self._array is None:
            return
        h, w = self._shape
        sx, sy = self._scale
        r = self.vb.rect() if hasattr(self.vb, "rect") else None
        vw, vh = (r.width(), r.height()) if r is not None else (0, 0)
        rect = self._rect()
        if vw < 4 or vh < 4:
            self.vb.setRange(xRange=(rect.left(), rect.right()), yRange=(rect.top(), rect.bottom()), padding=0)
            return
        s = min(vw / w, vh / h)            # screen pixels per picture pixel when fitted
        s = float(np.floor(s)) if s >= 1 else 1.0 / float(np.ceil(1.0 / s))
        cx, cy = rect.center().x(), rect.center().y()
        half_w, half_h = vw / s / 2 * sx, vh / s / 2 * sy
        self._fitting = True
        try:
            self.vb.setRange(xRange=(cx - half_w, cx + half_w), yRange=(cy - half_h, cy + half_h), padding=0)
        finally:
            self._fitting = False
        self._zoomed = False

    def zoom(self) -> float:
        """Screen pixels per picture pixel now."""
        if self._array is None:
            return 1.0
        (x0, x1), _ = self.vb.viewRange()
        return float(self.vb.rect().width() / max((x1 - x0) / self._scale[0], 1e-9))

    def _on_manual_range(self, *_):
        if not self._fitting:
            self._zoomed = True

    def resizeEvent(self, ev) -> None:
        super().resizeEvent(ev)
        if not self._zoomed:
            self._fit_timer.start(0)

    def showEvent(self, ev) -> None:
        super().showEvent(ev)
        if not self._zoomed:
            self._fit_timer.start(0)

    def _refit(self) -> None:
        if not self._zoomed:
            if self._array is None:
                self._show_placeholder()
            else:
                self.fit()

    # ------------------------------------------------------------------ overlays
    def set_separators(self, rows=(), cols=()) -> None:
        """Draw thin lines before these picture rows and columns (for example the θ rings of an ABRDF)."""
        self.row_separators = [int(r) for r in rows]
        self.col_separators = [int(c) for c in cols]
        self._draw_separators()

    def _draw_separators(self) -> None:
        from PySide6.QtGui import QPainterPath
        path = QPainterPath()
        h, w = self._shape
        sx, sy = self._scale
        if h and w:
            x0, y0 = self._corner()
            for r in self.row_separators:
                path.moveTo(x0, y0 + r * sy)
                path.lineTo(x0 + w * sx, y0 + r * sy)
            for c in self.col_separators:
                path.moveTo(x0 + c * sx, y0)
                path.lineTo(x0 + c * sx, y0 + h * sy)
        self._sep_item.setPath(path)

    def set_marker(self, row: int | None, col: int | None = None) -> None:
        """Outline the pixel (row, col); None removes the marker."""
        self.marker = None if row is None else (int(row), int(col))
        self._draw_marker()

    def _draw_marker(self) -> None:
        if self.marker is None or self._array is None:
            self._marker_item.setVisible(False)
            return
        row, col = self.marker
        sx, sy = self._scale
        ox, oy = self._corner()
        self._marker_item.setRect(QRectF(ox + col * sx, oy + row * sy, sx, sy))
        self._marker_item.setVisible(True)

    # ------------------------------------------------------------------ coordinates
    def click_target(self) -> QWidget:
        """The widget that receives the mouse (the view's viewport): tests send their clicks there."""
        return self.view.viewport()

    def widget_to_pixel(self, pos) -> tuple[int, int] | None:
        """(row, col) of the picture under a position of :meth:`click_target`, or None outside it."""
        return self._scene_to_pixel(self.view.mapToScene(QPointF(pos).toPoint()))

    def pixel_to_widget(self, row: int, col: int) -> QPointF:
        """Centre of pixel (row, col) in :meth:`click_target` coordinates (for tests and overlays)."""
        sx, sy = self._scale
        ox, oy = self._corner()
        scene = self.vb.mapViewToScene(QPointF(ox + (col + 0.5) * sx, oy + (row + 0.5) * sy))
        return QPointF(self.view.mapFromScene(scene))

    def image_rect(self) -> QRectF:
        """Where the picture is drawn, in :meth:`click_target` coordinates."""
        rect = self._rect()
        a = self.view.mapFromScene(self.vb.mapViewToScene(rect.topLeft()))
        b = self.view.mapFromScene(self.vb.mapViewToScene(rect.bottomRight()))
        return QRectF(QPointF(a), QPointF(b)).normalized()

    def _scene_to_pixel(self, scene_pos) -> tuple[int, int] | None:
        h, w = self._shape
        if h == 0 or not self.vb.sceneBoundingRect().contains(scene_pos):
            return None
        p = self.vb.mapSceneToView(scene_pos)
        ox, oy = self._corner()
        col = int(np.floor((p.x() - ox) / self._scale[0]))
        row = int(np.floor((p.y() - oy) / self._scale[1]))
        if 0 <= row < h and 0 <= col < w:
            return row, col
        return None

    # ------------------------------------------------------------------ mouse
    def _on_scene_moved(self, scene_pos) -> None:
        px = self._scene_to_pixel(scene_pos)
        self.pixel_hovered.emit(*(px if px is not None else (-1, -1)))
        self._show_readout(px)

    def _on_scene_clicked(self, ev) -> None:
        if ev.button() == Qt.LeftButton:
            if ev.double():
                self.fit()
                return
            px = self._scene_to_pixel(ev.scenePos())
            if px is not None:
                self.pixel_clicked.emit(*px)
        elif ev.button() == Qt.RightButton:
            ev.accept()
            self._context_menu(ev.screenPos().toPoint())

    def eventFilter(self, obj, ev) -> bool:
        from PySide6.QtCore import QEvent
        if ev.type() == QEvent.Leave:
            self.pixel_hovered.emit(-1, -1)
            self._show_readout(None)
        return False

    def _show_readout(self, px) -> None:
        if px is None or self._array is None:
            self.readout.setText(" ")
            return
        r, c = px
        if self.value_text is not None:
            try:
                text = self.value_text(r, c)
            except Exception:   # a readout must never break the view
                text = ""
        elif self._scalar is not None:
            v = float(self._array[r, c])
            text = f"{self._scalar['label'] or 'value'} {v:.4g} {self._scalar['units']}".rstrip()
        else:
            rgb = self._array[r, c]
            text = f"sRGB {int(rgb[0])} {int(rgb[1])} {int(rgb[2])}"
        self.readout.setText(f"row {r}, col {c}" + (f": {text}" if text else "")
                             + f"   ·   zoom {self.zoom():.3g}×")

    def _context_menu(self, global_pos) -> None:
        from PySide6.QtWidgets import QMenu
        menu = QMenu(self)
        menu.addAction("Fit to pane (double click)", self.fit)
        menu.addAction("Actual pixels (1:1)", lambda: self.set_zoom(1.0))
        if self._array is not None:
            menu.addSeparator()
            menu.addAction("Save picture as PNG…", self.save_requested.emit)
            menu.addAction("Copy picture", self.copy_to_clipboard)
        menu.popup(global_pos)

    def set_zoom(self, factor: float) -> None:
        """Show the picture at ``factor`` screen pixels per picture pixel, centred."""
        if self._array is None:
            return
        sx, sy = self._scale
        r = self.vb.rect()
        c = self._rect().center()
        cx, cy = c.x(), c.y()
        hw, hh = r.width() / factor / 2 * sx, r.height() / factor / 2 * sy
        self.vb.setRange(xRange=(cx - hw, cx + hw), yRange=(cy - hh, cy + hh), padding=0)
        self._zoomed = True

    def picture(self) -> np.ndarray | None:
        """The shown picture as uint8 (H, W, 3) (a scalar map through its colour map)."""
        a = self._array
        if a is None:
            return None
        if self._scalar is None:
            return a
        lo, hi = self._scalar["levels"]
        lut = self._pg.colormap.get(self._scalar["cmap"]).getLookupTable(nPts=256, alpha=False)
        t = np.clip((np.nan_to_num(a, nan=lo) - lo) / (hi - lo), 0, 1)
        return np.ascontiguousarray(lut[np.round(t * 255).astype(int)][..., :3].astype(np.uint8))

    def copy_to_clipboard(self) -> None:
        pic = self.picture()
        if pic is not None:
            from PySide6.QtWidgets import QApplication
            QApplication.clipboard().setImage(qimage_from_rgb8(pic))


class PolarPlot(QWidget):
    """Sample directions on the hemisphere in the azimuthal-equidistant projection (radius = θ).

    φ is counter-clockwise from +x (to the right), as seen from above the sample (design.md). Two
    samplings can be shown (for example views in blue and lights in orange), each with one selected
    direction; a click selects the nearest direction of the *active* set.

    Signals
    -------
    direction_clicked(set_name: str, index: int)
    """

    direction_clicked = Signal(str, int)

    COLOURS = {"view": QColor(60, 140, 255), "light": QColor(255, 160, 40)}

    def __init__(self, parent=None, theta_max_deg: float = 90.0):
        super().__init__(parent)
        self.theta_max = float(theta_max_deg)
        self.sets: dict[str, np.ndarray] = {}
        self.selected: dict[str, int] = {}
        self.active = "view"
        self.setMinimumSize(160, 160)
        self.setToolTip("Click to pick the nearest direction; right-click picks a light")

    def sizeHint(self) -> QSize:
        return QSize(220, 220)

    def set_directions(self, name: str, angles_deg: np.ndarray | None) -> None:
        """Directions (N, 2) of (θ, φ) in degrees for the set ``name`` ('view' or 'light')."""
        if angles_deg is None:
            self.sets.pop(name, None)
            self.selected.pop(name, None)
        else:
            self.sets[name] = np.asarray(angles_deg, np.float64).reshape(-1, 2)
        self.update()

    def select(self, name: str, index: int) -> None:
        self.selected[name] = int(index)
        self.update()

    def _geom(self):
        side = min(self.width(), self.height()) - 16
        c = QPointF(self.width() / 2, self.height() / 2)
        return c, max(10.0, side / 2)

    def position(self, theta_deg: float, phi_deg: float) -> QPointF:
        c, R = self._geom()
        rr = R * theta_deg / self.theta_max
        ph = math.radians(phi_deg)
        return QPointF(c.x() + rr * math.cos(ph), c.y() - rr * math.sin(ph))   # +y up on screen

    def nearest(self, name: str, pos: QPointF) -> int | None:
        a = self.sets.get(name)
        if a is None or len(a) == 0:
            return None
        pts = np.array([[self.position(t, p).x(), self.position(t, p).y()] for t, p in a])
        d = np.hypot(pts[:, 0] - pos.x(), pts[:, 1] - pos.y())
        return int(np.argmin(d))

    def mousePressEvent(self, ev) -> None:
        name = "light" if ev.button() == Qt.RightButton else self.active
        if name not in self.sets and self.sets:
            name = next(iter(self.sets))
        i = self.nearest(name, ev.position())
        if i is not None:
            self.select(name, i)
            self.direction_clicked.emit(name, i)
        super().mousePressEvent(ev)

    def paintEvent(self, ev) -> None:
        p = QPainter(self)
        p.setRenderHint(QPainter.Antialiasing, True)
        p.fillRect(self.rect(), QColor(250, 250, 250))
        c, R = self._geom()
        p.setPen(QPen(QColor(200, 200, 200), 1))
        for t in range(15, int(self.theta_max) + 1, 15):
            rr = R * t / self.theta_max
            p.drawEllipse(c, rr, rr)
        for k in range(0, 360, 30):
            q = self.position(self.theta_max, k)
            p.drawLine(c, q)
        p.setPen(QColor(120, 120, 120))
        p.drawText(self.position(self.theta_max, 0) + QPointF(-22, -3), "φ=0")
        p.drawText(self.position(self.theta_max, 90) + QPointF(3, 12), "90")
        for name, a in self.sets.items():
            col = self.COLOURS.get(name, QColor(80, 80, 80))
            p.setPen(Qt.NoPen)
            p.setBrush(col.lighter(150))
            for t, ph in a:
                p.drawEllipse(self.position(t, ph), 2.5, 2.5)
            sel = self.selected.get(name)
            if sel is not None and 0 <= sel < len(a):
                p.setBrush(col)
                p.setPen(QPen(QColor(20, 20, 20), 1.2))
                p.drawEllipse(self.position(*a[sel]), 6, 6)
        y = 14
        for name in self.sets:
            p.setPen(self.COLOURS.get(name, QColor(80, 80, 80)).darker(120))
            p.drawText(QPointF(6, y), name)
            y += 14
        p.end()


class MessageBar(QWidget):
    """A non-blocking message line (error, warning, info or success) with a close button.

    A panel shows its failures here (:meth:`btfstudio.app.panels.base.Panel.show_message`) instead of in a
    modal dialog: the message names the file or device, what was expected and what was found, and stays
    until it is closed or replaced; the panel stays usable meanwhile.
    """

    COLOURS = {"error": ("#fde7e7", "#a40000"), "warning": ("#fff4d6", "#7a5200"),
               "info": ("#e8f0fc", "#1d4f91"), "success": ("#e6f5e6", "#1e6b1e")}

    def __init__(self, parent=None):
        super().__init__(parent)
        from PySide6.QtWidgets import QHBoxLayout, QToolButton
        self.setObjectName("message_bar")
        self.level = ""
        lay = QHBoxLayout(self)
        lay.setContentsMargins(8, 4, 4, 4)
        self.label = QLabel()
        self.label.setWordWrap(True)
        self.label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.label.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        lay.addWidget(self.label, 1)
        self.close_button = QToolButton()
        self.close_button.setText("✕")
        self.close_button.setToolTip("Dismiss")
        self.close_button.setAutoRaise(True)
        self.close_button.clicked.connect(self.clear)
        lay.addWidget(self.close_button)
        self.setAttribute(Qt.WA_StyledBackground, True)
        self.setVisible(False)

    @property
    def text(self) -> str:
        return self.label.text() if self.level else ""

    def show_message(self, text: str, level: str = "error") -> None:
        bg, fg = self.COLOURS.get(level, self.COLOURS["info"])
        self.level = level
        self.setStyleSheet(f"#message_bar {{ background: {bg}; border: 1px solid {fg}; border-radius: 3px; }}"
                           f" QLabel {{ color: {fg}; }}")
        self.label.setText(text)
        self.setVisible(True)

    def clear(self) -> None:
        self.level = ""
        self.label.setText("")
        self.setVisible(False)


class CurvePlot(QWidget):
    """Curves over a common x axis (pyqtgraph): axes with ticks and labels, a legend, a hover readout.

    :meth:`set_curves` takes ``{name: (x, y)}``; ``colours`` maps names to QColors."""

    def __init__(self, parent=None, x_label: str = "", y_label: str = "", colours: dict | None = None,
                 empty_text: str = "no data", min_height: int = 120):
        super().__init__(parent)
        import pyqtgraph as pg
        self._pg = pg
        self.colours = dict(colours or {})
        self.curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.plot_widget = pg.PlotWidget(background="w")
        self.plot_widget.setMinimumHeight(min_height)
        self.plot = self.plot_widget.getPlotItem()
        self.plot.setMenuEnabled(False)
        self.plot.showGrid(x=True, y=True, alpha=0.25)
        for name, text in (("bottom", x_label), ("left", y_label)):
            ax = self.plot.getAxis(name)
            ax.enableAutoSIPrefix(False)      # ticks in the plotted units, never a hidden "(x0.001)"
            ax.setPen(QColor(60, 60, 60))
            ax.setTextPen(QColor(30, 30, 30))
            if text:
                self.plot.setLabel(name, text, color="#202020")
        self.legend = self.plot.addLegend(offset=(-10, 10), labelTextColor=(20, 20, 20),
                                          brush=pg.mkBrush(255, 255, 255, 210), pen=pg.mkPen(160, 160, 160))
        self.empty = pg.TextItem(empty_text, color=(90, 90, 90), anchor=(0.5, 0.5))
        self.plot.addItem(self.empty, ignoreBounds=True)
        self.empty.setPos(0.5, 0.5)
        self.readout = QLabel(" ")
        self.readout.setObjectName("curve_readout")
        lay.addWidget(self.plot_widget, 1)
        lay.addWidget(self.readout)
        self.plot_widget.scene().sigMouseMoved.connect(self._on_moved)

    def sizeHint(self) -> QSize:
        return QSize(640, 240)

    def set_curves(self, curves: dict) -> None:
        """``{name: (x, y)}`` (arrays of equal length); an empty dict clears the plot."""
        pg = self._pg
        self.plot.clear()
        self.legend.clear()
        self.curves = {k: (np.asarray(x, float), np.asarray(y, float)) for k, (x, y) in curves.items() if len(y)}
        if not self.curves:
            self.plot.addItem(self.empty, ignoreBounds=True)
            self.plot.setRange(xRange=(0, 1), yRange=(0, 1))
            return
        for name, (x, y) in self.curves.items():
            col = self.colours.get(name, QColor(0, 0, 0))
            self.plot.plot(x, y, pen=pg.mkPen(col, width=2), symbol="o", symbolSize=5, symbolBrush=col,
                           symbolPen=None, name=f"{name}  (mean {np.mean(y):.4f})")
        self.plot.enableAutoRange()
        ymax = max(float(np.nanmax(y)) for _, y in self.curves.values())
        self.plot.setYRange(0, ymax * 1.08 if ymax > 0 else 1.0, padding=0)

    def _on_moved(self, scene_pos) -> None:
        if not self.curves or not self.plot.vb.sceneBoundingRect().contains(scene_pos):
            self.readout.setText(" ")
            return
        p = self.plot.vb.mapSceneToView(scene_pos)
        parts = []
        for name, (x, y) in self.curves.items():
            i = int(np.argmin(np.abs(x - p.x())))
            parts.append(f"{name} {y[i]:.4f}")
        x0 = next(iter(self.curves.values()))[0]
        i = int(np.argmin(np.abs(x0 - p.x())))
        self.readout.setText(f"x = {x0[i]:g}: " + ", ".join(parts))
