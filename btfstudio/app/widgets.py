"""Reusable widgets of the workstation: an image canvas that reports pixel clicks, a polar direction plot.

Both draw with QPainter only (no OpenGL), so they work on every Qt platform.
"""
from __future__ import annotations

import math

import numpy as np
from PySide6.QtCore import QPointF, QRectF, QSize, Qt, Signal
from PySide6.QtGui import QColor, QFont, QImage, QPainter, QPen
from PySide6.QtWidgets import QSizePolicy, QWidget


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
    """Shows an 8-bit RGB picture scaled to fit (nearest-neighbour, aspect kept) and reports clicks.

    Signals
    -------
    pixel_clicked(row: int, col: int)
        Row and column of the picture's pixel under a left click.
    pixel_hovered(row: int, col: int)
        Under the mouse (-1, -1 when outside).

    Parameters
    ----------
    x_label, y_label : str
        Optional axis captions drawn along the bottom and left edges.
    """

    pixel_clicked = Signal(int, int)
    pixel_hovered = Signal(int, int)
    save_requested = Signal()

    def __init__(self, parent=None, x_label: str = "", y_label: str = "", min_size: int = 160):
        super().__init__(parent)
        self._image: QImage | None = None
        self._shape = (0, 0)
        self.marker: tuple[int, int] | None = None
        self.row_separators: list[int] = []
        self.col_separators: list[int] = []
        self.x_label, self.y_label = x_label, y_label
        self.placeholder = "no image"
        self.setMinimumSize(min_size, min_size)
        self.setSizePolicy(QSizePolicy.Expanding, QSizePolicy.Expanding)
        self.setMouseTracking(True)
        self.setCursor(Qt.CrossCursor)
        self.setContextMenuPolicy(Qt.CustomContextMenu)
        self.customContextMenuRequested.connect(self._context_menu)

    def sizeHint(self) -> QSize:
        return QSize(512, 512)

    def set_image(self, rgb8: np.ndarray | None) -> None:
        """Show ``rgb8`` (uint8 (H, W, 3)) or nothing (None)."""
        if rgb8 is None:
            self._image, self._shape = None, (0, 0)
        else:
            self._image = qimage_from_rgb8(rgb8)
            self._shape = rgb8.shape[:2]
        self.update()

    @property
    def image_shape(self) -> tuple[int, int]:
        return self._shape

    def _context_menu(self, pos) -> None:
        if self._image is None:
            return
        from PySide6.QtWidgets import QMenu
        menu = QMenu(self)
        menu.addAction("Save picture as PNG…", self.save_requested.emit)
        menu.addAction("Copy picture", self.copy_to_clipboard)
        menu.exec(self.mapToGlobal(pos))

    def copy_to_clipboard(self) -> None:
        if self._image is not None:
            from PySide6.QtWidgets import QApplication
            QApplication.clipboard().setImage(self._image)

    def set_separators(self, rows=(), cols=()) -> None:
        """Draw thin lines before these picture rows and columns (for example the θ rings of an ABRDF)."""
        self.row_separators = [int(r) for r in rows]
        self.col_separators = [int(c) for c in cols]
        self.update()

    def set_marker(self, row: int | None, col: int | None = None) -> None:
        """Outline the pixel (row, col); None removes the marker."""
        self.marker = None if row is None else (int(row), int(col))
        self.update()

    def _margins(self):
        left = 18 if self.y_label else 0
        bottom = 18 if self.x_label else 0
        return left, bottom

    def image_rect(self) -> QRectF:
        """Where the picture is drawn, in widget coordinates."""
        h, w = self._shape
        left, bottom = self._margins()
        aw, ah = max(1, self.width() - left), max(1, self.height() - bottom)
        if h == 0 or w == 0:
            return QRectF(left, 0, aw, ah)
        s = min(aw / w, ah / h)
        dw, dh = w * s, h * s
        return QRectF(left + (aw - dw) / 2, (ah - dh) / 2, dw, dh)

    def widget_to_pixel(self, pos: QPointF) -> tuple[int, int] | None:
        """(row, col) of the picture under the widget position, or None outside the picture."""
        h, w = self._shape
        if h == 0:
            return None
        r = self.image_rect()
        if not r.contains(pos):
            return None
        col = int((pos.x() - r.left()) / r.width() * w)
        row = int((pos.y() - r.top()) / r.height() * h)
        return min(row, h - 1), min(col, w - 1)

    def pixel_to_widget(self, row: int, col: int) -> QPointF:
        """Centre of pixel (row, col) in widget coordinates (for tests and overlays)."""
        h, w = self._shape
        r = self.image_rect()
        return QPointF(r.left() + (col + 0.5) * r.width() / w, r.top() + (row + 0.5) * r.height() / h)

    def mousePressEvent(self, ev) -> None:
        if ev.button() == Qt.LeftButton:
            px = self.widget_to_pixel(ev.position())
            if px is not None:
                self.pixel_clicked.emit(*px)
        super().mousePressEvent(ev)

    def mouseMoveEvent(self, ev) -> None:
        px = self.widget_to_pixel(ev.position())
        self.pixel_hovered.emit(*(px if px is not None else (-1, -1)))
        if px is not None and ev.buttons() & Qt.LeftButton:
            self.pixel_clicked.emit(*px)
        super().mouseMoveEvent(ev)

    def paintEvent(self, ev) -> None:
        p = QPainter(self)
        p.fillRect(self.rect(), QColor(40, 40, 44))
        r = self.image_rect()
        if self._image is None:
            p.setPen(QColor(170, 170, 170))
            p.drawText(self.rect(), Qt.AlignCenter, self.placeholder)
        else:
            p.setRenderHint(QPainter.SmoothPixmapTransform, False)
            p.drawImage(r, self._image)
            if self.row_separators or self.col_separators:
                h, w = self._shape
                p.setPen(QPen(QColor(30, 30, 30, 160), 1))
                for row in self.row_separators:
                    yy = r.top() + row * r.height() / h
                    p.drawLine(QPointF(r.left(), yy), QPointF(r.right(), yy))
                for col in self.col_separators:
                    xx = r.left() + col * r.width() / w
                    p.drawLine(QPointF(xx, r.top()), QPointF(xx, r.bottom()))
            if self.marker is not None:
                h, w = self._shape
                row, col = self.marker
                cw, ch = r.width() / w, r.height() / h
                cell = QRectF(r.left() + col * cw, r.top() + row * ch, cw, ch)
                p.setPen(QPen(QColor(255, 220, 0), 1.5))
                if cw < 6:  # tiny pixels: draw a crosshair instead of the outline
                    c = cell.center()
                    p.drawLine(QPointF(r.left(), c.y()), QPointF(cell.left() - 2, c.y()))
                    p.drawLine(QPointF(cell.right() + 2, c.y()), QPointF(r.right(), c.y()))
                    p.drawLine(QPointF(c.x(), r.top()), QPointF(c.x(), cell.top() - 2))
                    p.drawLine(QPointF(c.x(), cell.bottom() + 2), QPointF(c.x(), r.bottom()))
                else:
                    p.drawRect(cell)
        p.setPen(QColor(200, 200, 200))
        f = QFont(p.font())
        f.setPointSizeF(max(7.0, f.pointSizeF() - 1))
        p.setFont(f)
        if self.x_label:
            p.drawText(QRectF(r.left(), self.height() - 18, r.width(), 18), Qt.AlignCenter, self.x_label)
        if self.y_label:
            p.save()
            p.translate(0, r.top() + r.height() / 2)
            p.rotate(-90)
            p.drawText(QRectF(-r.height() / 2, 0, r.height(), 18), Qt.AlignCenter, self.y_label)
            p.restore()
        p.end()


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
