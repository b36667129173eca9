"""The Compare panel's GL widget: one ``QOpenGLWidget`` drawing 1, 2 or 4 panes of one scene.

All panes share one GL context, one :class:`~btfstudio.render.Renderer` (so every source's textures are
uploaded once, whichever panes show it) and one :class:`~btfstudio.render.Scene`: the camera and the
light are locked across panes because there is only one of each. Each pane is a sub-viewport showing a
source alone, a split screen between two sources (``split`` of the width) or the difference
``|a − b| × gain`` of two sources with a colour bar; the two frames of a split or a difference are drawn
with the same scene at the same size, so their pixels correspond.

Mouse, in any pane:

* left-drag orbits the camera (θ, φ about its target), middle-drag or Shift+left-drag pans it, the
  wheel zooms;
* Ctrl+left-drag moves the light (its θ, φ follow the mouse).

While the camera or the light moves the panes are drawn at a reduced resolution chosen by
:class:`~btfstudio.render.AdaptiveResolution` (the frame time of all panes together is held near
``target_ms``); :data:`STILL_MS` after the last move they are drawn again at full resolution. Each pane
shows its sources top-left and its frame time (and render scale while moving) bottom-left.

No rendering happens here: the frames come from ``Renderer.draw`` and reach the widget's framebuffer
through ``Renderer.present`` / ``present_split`` / ``present_difference``.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from PySide6.QtCore import QRect, Qt, QTimer, Signal
from PySide6.QtOpenGLWidgets import QOpenGLWidget
from PySide6.QtWidgets import QLabel

from ..core.errors import BTFStudioError
from ..render.compare import MODES, Layout, PaneSpec, draw_panes, render_panes
from ..render.compare import pane_rects as _pane_rects

__all__ = ["PaneSpec", "CompareView", "MODES", "pane_rects", "STILL_MS"]

#: milliseconds without movement after which the panes are drawn again at full resolution
STILL_MS = 250
#: render scales offered while moving (quantised so that frame targets are reused, not remade per frame)
SCALES = (1.0, 0.85, 0.7, 0.6, 0.5, 0.42, 0.35, 0.3, 0.25, 0.2)
#: degrees of orbit (and of light movement) per pixel of mouse drag
DEG_PER_PX = 0.4
#: while moving, the panes' labels (frame time, scale) are refreshed at most this often (a label change makes
#: Qt upload the window's raster layer again: ~17 ms of CPU per frame on llvmpipe at 1366 x 768)
LABELS_EVERY_S = 1.0


def pane_rects(n: int, width: int, height: int) -> list[QRect]:
    """:func:`btfstudio.render.compare.pane_rects` as QRects (widget coordinates, top-left origin)."""
    return [QRect(*r) for r in _pane_rects(n, width, height)]


def _quantise(scale: float) -> float:
    for s in SCALES:
        if s <= scale + 1e-9:
            return s
    return SCALES[-1]


_LABEL_STYLE = ("QLabel { color: #f0f0f0; background: rgba(0, 0, 0, 150); padding: 1px 5px; "
                "border-radius: 3px; }")


class _Overlay:
    """The labels of one pane: sources (top-left), frame time (bottom-left), colour-bar scale."""

    def __init__(self, parent):
        self.title = QLabel(parent)
        self.time = QLabel(parent)
        self.bar_top = QLabel(parent)
        self.bar_bottom = QLabel(parent)
        for w, name in ((self.title, "pane_title"), (self.time, "pane_time"), (self.bar_top, "bar_top"),
                        (self.bar_bottom, "bar_bottom")):
            w.setStyleSheet(_LABEL_STYLE)
            w.setObjectName(name)
            w.setAttribute(Qt.WA_TransparentForMouseEvents, True)
            w.hide()

    def widgets(self):
        return (self.title, self.time, self.bar_top, self.bar_bottom)

    def place(self, rect: QRect, title: str, time_text: str, bar: tuple | None) -> None:
        self.title.setText(title)
        self.title.adjustSize()
        self.title.setMaximumWidth(max(40, rect.width() - 30))
        self.title.move(rect.left() + 6, rect.top() + 6)
        self.title.setVisible(bool(title))
        self.time.setText(time_text)
        self.time.adjustSize()
        self.time.move(rect.left() + 6, rect.bottom() - self.time.height() - 5)
        self.time.setVisible(bool(time_text))
        for lab, text, top in ((self.bar_top, bar[0] if bar else "", True),
                               (self.bar_bottom, bar[1] if bar else "", False)):
            lab.setText(text)
            lab.adjustSize()
            y = rect.top() + 4 if top else rect.bottom() - lab.height() - 3
            lab.move(rect.right() - 16 - lab.width(), y)
            lab.setVisible(bool(text))

    def hide(self) -> None:
        for w in self.widgets():
            w.hide()

    def delete(self) -> None:
        for w in self.widgets():
            w.deleteLater()


class CompareView(QOpenGLWidget):
    """The panes of the Compare panel over one scene (see the module docstring).

    Attributes set by the panel: :attr:`scene` (its camera and light are the locked ones),
    :attr:`sources` (key → :class:`~btfstudio.render.sources.Source`, the loaded ones), :attr:`names`
    (key → label), :attr:`pending` (key → "loading…" or why a source is missing) and the panes
    (:meth:`set_panes`), :attr:`split`, :attr:`gain`.

    Signals
    -------
    camera_changed(Camera), light_changed(Light)
        Emitted when the mouse moves them.
    drawn(list)
        After each paint: per pane ``{"keys", "mode", "ms", "scale", "size"}``.
    failed(str)
        A GL or rendering error (each distinct message once).
    """

    camera_changed = Signal(object)
    light_changed = Signal(object)
    drawn = Signal(list)
    failed = Signal(str)

    def __init__(self, parent=None, *, target_ms: float = 80.0):
        super().__init__(parent)
        from ..render import AdaptiveResolution
        self.setObjectName("compare_view")
        self.setMinimumSize(240, 180)
        self.setFocusPolicy(Qt.StrongFocus)
        self.scene = None
        self.sources: dict = {}
        self.names: dict = {}
        self.pending: dict = {}
        self.panes: list[PaneSpec] = [PaneSpec()]
        self.split = 0.5
        self.gain = 4.0
        self.adaptive = AdaptiveResolution(target_ms=target_ms, min_scale=SCALES[-1])
        self.renderer = None
        self.gl_error: str | None = None
        self.gl_info: dict = {}
        self.moving = False
        self.adaptive_on = True     # False: full resolution even while moving (the bench's baseline)
        self.frames = 0             # paints so far
        self._labels_at, self._labels_scale = 0.0, None
        self.last: list = []
        self._overlays: list[_Overlay] = []
        self._drag = None
        self._reported: set = set()
        self._still = QTimer(self)
        self._still.setSingleShot(True)
        self._still.setInterval(STILL_MS)
        self._still.timeout.connect(self._on_still)
        self._message = QLabel(self)
        self._message.setObjectName("view_message")
        self._message.setAlignment(Qt.AlignCenter)
        self._message.setWordWrap(True)
        self._message.setStyleSheet("QLabel { color: #d0d0d0; }")
        self._message.setAttribute(Qt.WA_TransparentForMouseEvents, True)
        self._message.hide()
        self._sync_overlays()

    # ------------------------------------------------------------------ model
    def set_panes(self, panes) -> None:
        self.panes = [replace(p) for p in panes] or [PaneSpec()]
        self._sync_overlays()
        self.update()

    def set_scene(self, scene) -> None:
        self.scene = scene
        self.update()

    def set_camera(self, camera, moving: bool = False) -> None:
        if self.scene is not None:
            self.scene.camera = camera
            self._changed(moving)

    def set_light(self, light, moving: bool = False) -> None:
        if self.scene is not None:
            self.scene.light = light
            self._changed(moving)

    def set_message(self, text: str) -> None:
        """A line shown in the middle of the widget (nothing to show yet, no GL context...)."""
        self._message.setText(text)
        self._message.setGeometry(self.rect().adjusted(20, 20, -20, -20))
        self._message.setVisible(bool(text))

    def release_sources(self, keys) -> None:
        """Free the GL textures of sources that are being dropped."""
        srcs = [self.sources.pop(k) for k in list(keys) if k in self.sources]
        if srcs and self.renderer is not None and self.context() is not None:
            self.makeCurrent()
            try:
                for s in srcs:
                    s.release()
            finally:
                self.doneCurrent()

    def pane_rects(self) -> list[QRect]:
        return pane_rects(len(self.panes), self.width(), self.height())

    def pane_at(self, pos) -> int | None:
        for i, r in enumerate(self.pane_rects()):
            if r.contains(pos):
                return i
        return None

    def title(self, pane: PaneSpec) -> str:
        name = lambda k: self.names.get(k, k or "—")
        if pane.mode == "split":
            return f"{name(pane.a)}  |  {name(pane.b)}"
        if pane.mode == "difference":
            return f"|{name(pane.a)} − {name(pane.b)}| × {self.gain:g}"
        return name(pane.a)

    # ------------------------------------------------------------------ GL
    def initializeGL(self) -> None:
        import moderngl
        from ..render import Renderer
        try:
            ctx = moderngl.create_context()
            self.renderer = Renderer(ctx)
            self.gl_info = {k: ctx.info.get(k, "") for k in ("GL_RENDERER", "GL_VERSION")}
        except Exception as exc:   # moderngl raises plain Exceptions; Renderer raises InputError
            self.renderer = None
            self.gl_error = f"Compare view: {exc}" if isinstance(exc, BTFStudioError) else \
                f"OpenGL context of the Compare view: expected an OpenGL 3.3 context, found none ({exc})"
            self._message.setStyleSheet("QLabel { color: #a02020; }")
            self._report(self.gl_error)

    def layout(self) -> Layout:
        return Layout(self.panes, self.split, self.gain)

    def paintGL(self) -> None:
        r = self.renderer
        if r is None:
            self.set_message(self.gl_error or "no OpenGL context")
            return
        fbo = r.ctx.detect_framebuffer(self.defaultFramebufferObject())
        if self.scene is None:
            fbo.use()
            fbo.clear(0.16, 0.16, 0.17, 1.0)
            self._place_overlays([], "open a dataset to compare its sources")
            return
        scale = _quantise(self.adaptive.scale(True)) if self.moving and self.adaptive_on else 1.0
        t0 = time.perf_counter()
        info = draw_panes(r, self.scene, self.layout(), fbo, fbo.size, sources=self.sources, scale=scale,
                          on_error=lambda pane, exc: self._report(f"{self.title(pane)}: {exc}"))
        total = (time.perf_counter() - t0) * 1e3
        if any(i["drawn"] for i in info):
            # the presentation's upsampling pass works at the viewport's size: it does not shrink with the scale
            fixed = sum(i["present_ms"] for i in info if i["drawn"])
            self.adaptive.update(total, scale, fixed_ms=min(fixed, 0.9 * total))
        self.last = info
        self.frames += 1
        now = time.perf_counter()
        if not self.moving or scale != self._labels_scale or now - self._labels_at > LABELS_EVERY_S:
            self._labels_at, self._labels_scale = now, scale     # fewer widget repaints while moving
            self._place_overlays(info, "")
        self.drawn.emit(info)

    def render_image(self, size=None) -> np.ndarray:
        """The panes at full resolution, composed as on screen, as 8-bit sRGB (H, W, 3) (for snapshots).
        ``size`` (W, H) defaults to the widget's size in device pixels."""
        if self.renderer is None:
            raise BTFStudioError(self.gl_error or "OpenGL context of the Compare view: none yet (not shown)")
        if self.scene is None:
            raise BTFStudioError("Compare view: no scene to picture (open a dataset)")
        d = self.devicePixelRatioF()
        W, H = (int(round(self.width() * d)), int(round(self.height() * d))) if size is None else map(int, size)
        self.makeCurrent()
        try:
            img, _ = render_panes(self.renderer, self.scene, self.layout(), (W, H), sources=self.sources)
        finally:
            self.doneCurrent()
        return img

    # ------------------------------------------------------------------ overlays
    def _sync_overlays(self) -> None:
        while len(self._overlays) < len(self.panes):
            self._overlays.append(_Overlay(self))
        while len(self._overlays) > len(self.panes):
            self._overlays.pop().delete()

    def _place_overlays(self, info, message: str) -> None:
        self.set_message(message)
        if message:
            for o in self._overlays:
                o.hide()
            return
        for k, (o, pane, rect) in enumerate(zip(self._overlays, self.panes, self.pane_rects())):
            i = info[k] if k < len(info) else {}
            missing = [self.pending.get(key) for key in pane.keys() if key not in self.sources]
            title = self.title(pane)
            if missing:
                title += "  —  " + "; ".join(m or "not loaded" for m in missing)
            if i.get("ms") is not None:
                t = f"{i['ms']:.0f} ms"
                if i["scale"] < 1.0:
                    t += f" · {i['scale'] * 100:.0f} %"
            else:
                t = ""
            bar = (f"{1.0 / self.gain:.3g}", "0") if pane.mode == "difference" and i.get("drawn") else None
            o.place(rect, title, t, bar)

    # ------------------------------------------------------------------ interaction
    def _report(self, msg: str) -> None:
        if msg not in self._reported:
            self._reported.add(msg)
            self.failed.emit(msg)

    def _changed(self, moving: bool) -> None:
        if moving:
            self.moving = True
            self._still.start()
        self.update()

    def _on_still(self) -> None:
        self.moving = False
        self.update()

    def still_now(self) -> None:
        """End the current move now (full resolution from the next frame)."""
        self._still.stop()
        self._on_still()

    def orbit(self, dx: float, dy: float) -> None:
        """Turn the camera as a drag of (dx, dy) pixels does."""
        c = self.scene.camera
        self.set_camera(c.orbit(-dy * DEG_PER_PX, -dx * DEG_PER_PX), moving=True)
        self.camera_changed.emit(self.scene.camera)

    def pan(self, dx: float, dy: float, pane_height: int) -> None:
        """Move the camera's target so that the scene follows a drag of (dx, dy) pixels."""
        c = self.scene.camera
        right, up, _ = c.basis()
        mm_per_px = 2 * c.distance * np.tan(np.radians(c.fov_deg) / 2) / max(1, pane_height)
        if c.ortho and c.ortho_height:
            mm_per_px = c.ortho_height / max(1, pane_height)
        t = np.asarray(c.target, float) - (dx * right - dy * up) * mm_per_px
        self.set_camera(replace(c, target=tuple(float(x) for x in t)), moving=True)
        self.camera_changed.emit(self.scene.camera)

    def zoom(self, steps: float) -> None:
        """Wheel steps (positive: closer)."""
        c = self.scene.camera
        self.set_camera(c.orbit(zoom=float(0.9 ** steps)), moving=True)
        self.camera_changed.emit(self.scene.camera)

    def move_light(self, dx: float, dy: float) -> None:
        """Move the light as a Ctrl-drag of (dx, dy) pixels does: right turns its azimuth, down lowers it."""
        L = self.scene.light
        self.set_light(replace(L, theta=float(np.clip(L.theta + dy * DEG_PER_PX, 0.0, 90.0)),
                               phi=float((L.phi - dx * DEG_PER_PX) % 360.0)), moving=True)
        self.light_changed.emit(self.scene.light)

    def mousePressEvent(self, ev) -> None:
        if self.scene is None:
            return
        pos = ev.position().toPoint()
        pane = self.pane_at(pos)
        mods = ev.modifiers()
        if ev.button() == Qt.LeftButton and mods & Qt.ControlModifier:
            what = "light"
        elif ev.button() == Qt.MiddleButton or (ev.button() == Qt.LeftButton and mods & Qt.ShiftModifier):
            what = "pan"
        elif ev.button() == Qt.LeftButton:
            what = "orbit"
        else:
            return
        h = self.pane_rects()[pane].height() if pane is not None else self.height()
        self._drag = (what, pos, h)
        ev.accept()

    def mouseMoveEvent(self, ev) -> None:
        if self._drag is None or self.scene is None:
            return
        what, last, h = self._drag
        pos = ev.position().toPoint()
        d = pos - last
        self._drag = (what, pos, h)
        if what == "orbit":
            self.orbit(d.x(), d.y())
        elif what == "pan":
            self.pan(d.x(), d.y(), h)
        else:
            self.move_light(d.x(), d.y())
        ev.accept()

    def mouseReleaseEvent(self, ev) -> None:
        self._drag = None
        ev.accept()

    def wheelEvent(self, ev) -> None:
        if self.scene is None:
            return
        steps = ev.angleDelta().y() / 120.0
        if steps:
            self.zoom(steps)
        ev.accept()

    def showEvent(self, ev) -> None:
        super().showEvent(ev)
        QTimer.singleShot(200, self._check_context)

    def _check_context(self) -> None:
        """Qt gives no callback when it cannot make the widget's context: say so in the view and once to
        whoever listens (the panel's status line and log)."""
        if self.renderer is not None or self.gl_error is not None or not self.isVisible():
            return
        ctx = self.context()
        if ctx is None or not ctx.isValid():
            from PySide6.QtGui import QGuiApplication
            self.gl_error = (f"OpenGL context of the Compare view (Qt platform "
                             f"'{QGuiApplication.platformName()}'): expected an OpenGL 3.3 context, found none "
                             "(Qt could not create one; run on a display with OpenGL, e.g. xvfb-run with Mesa)")
            self._message.setStyleSheet("QLabel { color: #a02020; }")   # on the window's own background
            self.set_message(self.gl_error)
            self._report(self.gl_error)

    def resizeEvent(self, ev) -> None:
        super().resizeEvent(ev)
        if self._message.isVisible():
            self._message.setGeometry(self.rect().adjusted(20, 20, -20, -20))
