"""Panes of one scene, side by side: the Compare panel's layout, drawn without Qt.

One scene (one camera, one light) is drawn into 1, 2 or 4 sub-viewports of a framebuffer. A pane shows
one source, a split screen between two (``split`` of the pane's width) or their difference
``|a − b| × gain`` with a colour bar (:meth:`Renderer.present_difference`); both frames of a pane are
drawn at the same size with the same camera, so their pixels correspond. The Compare panel's GL widget
(``app/glview.py``) draws its panes with :func:`draw_panes`; ``btfstudio render --scene S --panes``
draws the same picture headless with :func:`render_panes`.

A scene file carries its panes in a ``"compare"`` section beside the scene (:func:`compare_dict`)::

    {"format": "btfstudio-scene", ..., "materials": {"original": ..., "plm": ...},
     "compare": {"panes": [{"a": "original", "mode": "split", "b": "plm"}, {"a": "plm", "mode": "single",
                 "b": null}], "split": 0.5, "gain": 4.0}}
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import BTFStudioError, InputError

__all__ = ["MODES", "PaneSpec", "Layout", "pane_rects", "draw_panes", "render_panes", "compare_dict",
           "load_compare", "PANE_BACKGROUND"]

#: pane modes: one source, a split screen between two, their difference
MODES = ("single", "split", "difference")
#: the colour between and behind the panes (linear RGB)
PANE_BACKGROUND = (0.16, 0.16, 0.17)
GAP = 2


@dataclass
class PaneSpec:
    """What a pane shows: material ``a`` alone, or ``a`` split with / differenced against ``b``."""

    a: str | None = None
    mode: str = "single"
    b: str | None = None

    def keys(self) -> list:
        return [k for k in ((self.a,) if self.mode == "single" else (self.a, self.b)) if k is not None]


@dataclass
class Layout:
    """The panes (1, 2 or 4), the split position (0…1 of a pane's width) and the difference gain."""

    panes: list = field(default_factory=lambda: [PaneSpec()])
    split: float = 0.5
    gain: float = 4.0

    def to_dict(self) -> dict:
        return {"panes": [asdict(p) for p in self.panes], "split": float(self.split), "gain": float(self.gain)}

    @classmethod
    def from_dict(cls, d, materials, name="scene") -> "Layout":
        """A layout from a scene file's ``compare`` section; every pane's sources must be among ``materials``
        (a bad section raises :class:`InputError` naming ``name``)."""
        try:
            panes = []
            for p in d["panes"]:
                spec = PaneSpec(p["a"], p.get("mode", "single"), p.get("b"))
                if spec.mode not in MODES:
                    raise ValueError(f"pane mode {spec.mode!r} (not one of {', '.join(MODES)})")
                if spec.mode != "single" and spec.b is None:
                    raise ValueError(f"a {spec.mode} pane without its second source 'b'")
                for k in spec.keys():
                    if k not in materials:
                        raise ValueError(f"pane source {k!r} is not among the materials {sorted(materials)}")
                panes.append(spec)
            if len(panes) not in (1, 2, 4):
                raise ValueError(f"{len(panes)} panes (1, 2 or 4)")
            lay = cls(panes, float(d.get("split", 0.5)), float(d.get("gain", 4.0)))
            if not (0.0 <= lay.split <= 1.0 and lay.gain > 0):
                raise ValueError(f"split {lay.split} (0…1) and gain {lay.gain} (> 0)")
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputError(name, "a 'compare' section with 1, 2 or 4 panes {a, mode, b} naming the scene's "
                                   "materials", f"{type(exc).__name__}: {exc}") from exc
        return lay


def pane_rects(n: int, width: int, height: int, gap: int = GAP) -> list[tuple]:
    """Pane rectangles (x, y, w, h) with a top-left origin: 1 pane fills the picture, 2 stand side by
    side, 4 make a 2 × 2 grid (row by row)."""
    cols, rows = {1: (1, 1), 2: (2, 1), 4: (2, 2)}.get(int(n), (1, 1))
    w = max(1, (int(width) - gap * (cols - 1)) // cols)
    h = max(1, (int(height) - gap * (rows - 1)) // rows)
    return [(c * (w + gap), r * (h + gap), w, h) for r in range(rows) for c in range(cols)][:max(1, int(n))]


def _draw_pane(renderer, scene, pane: PaneSpec, sources, fbo, vp, scale, split, gain):
    keys = pane.keys()
    srcs = [sources.get(k) if sources is not None else k for k in keys]
    if not keys or any(s is None for s in srcs) or (pane.mode != "single" and len(srcs) < 2):
        return None, False, 0.0
    size = (max(1, vp[2]), max(1, vp[3]))
    frames = [renderer.draw(scene, s, size, scale=scale) for s in srcs]   # Frame.ms: without first-use uploads
    ex, bg = scene.exposure, scene.background
    if pane.mode == "split":
        renderer.present_split(frames[0], frames[1], float(split), fbo, vp, exposure=ex, background=bg)
    elif pane.mode == "difference":
        renderer.present_difference(frames[0], frames[1], float(gain), fbo, vp, exposure=ex, background=bg)
    else:
        renderer.present(frames[0], fbo, vp, exposure=ex, background=bg)
    present_ms = float(renderer.timings.get("present_ms", 0.0))
    return sum(f.ms for f in frames) + present_ms, True, present_ms


def draw_panes(renderer, scene, layout: Layout, fbo, size, *, sources=None, scale: float = 1.0,
               on_error=None) -> list[dict]:
    """Draw ``layout``'s panes of ``scene`` into ``fbo`` (a moderngl framebuffer of ``size`` = (W, H)).

    ``sources`` maps a pane's keys to :class:`~btfstudio.render.sources.Source` objects (a key missing
    from it leaves its pane empty: not loaded yet); None: the keys are the scene's material names.
    ``scale`` < 1 draws the frames smaller and upsamples them (adaptive resolution). A pane whose
    rendering fails is left empty and ``on_error(pane, exc)`` is called (re-raised without it).

    Returns per pane ``{"keys", "mode", "ms", "present_ms", "scale", "size", "drawn"}``.
    """
    W, H = (int(size[0]), int(size[1]))
    fbo.use()
    fbo.viewport = (0, 0, W, H)
    fbo.clear(*PANE_BACKGROUND, 1.0)
    info = []
    for pane, (x, y, w, h) in zip(layout.panes, pane_rects(len(layout.panes), W, H)):
        vp = (x, H - y - h, w, h)          # GL: bottom-left origin
        try:
            ms, drawn, pms = _draw_pane(renderer, scene, pane, sources, fbo, vp, scale, layout.split, layout.gain)
        except BTFStudioError as exc:
            if on_error is None:
                raise
            on_error(pane, exc)
            ms, drawn, pms = None, False, 0.0
        info.append({"keys": pane.keys(), "mode": pane.mode, "ms": ms, "present_ms": pms, "scale": scale,
                     "size": [w, h], "drawn": drawn})
    return info


def render_panes(renderer, scene, layout: Layout, size, *, sources=None) -> tuple[np.ndarray, list]:
    """The panes at full resolution as 8-bit sRGB (H, W, 3), and :func:`draw_panes`' per-pane facts."""
    W, H = (int(size[0]), int(size[1]))
    ctx = renderer.ctx
    col = ctx.texture((W, H), 4)
    fbo = ctx.framebuffer([col])
    try:
        info = draw_panes(renderer, scene, layout, fbo, (W, H), sources=sources)
        ctx.finish()
        img = np.frombuffer(col.read(), np.uint8).reshape(H, W, 4)[::-1, :, :3]
    finally:
        fbo.release()
        col.release()
    return np.ascontiguousarray(img), info


def compare_dict(scene, layout: Layout) -> dict:
    """The scene file of ``scene`` with its panes (``scene.to_dict()`` plus the ``compare`` section)."""
    d = scene.to_dict()
    for o, od in zip(scene.objects, d["objects"]):
        m = o.mesh
        if not isinstance(m, (str, dict, Path)) and hasattr(m, "source"):   # a built Mesh: its recipe
            od["mesh"] = {k: v for k, v in dict(m.source).items() if k != "uvs"}
    d["compare"] = layout.to_dict()
    return d


def load_compare(path):
    """(scene, layout) from a scene file (JSON) or a snapshot PNG. Without a ``compare`` section the
    layout shows the objects' materials, one per pane. Bad files raise :class:`InputError` naming them."""
    from .scene import Scene
    path = Path(path)
    if path.suffix.lower() == ".png":
        from .snapshot import read_png_metadata, read_png_scene
        scene = read_png_scene(path)
        raw = read_png_metadata(path).get("btfstudio-scene", {})
    else:
        scene = Scene.load(path)
        raw = json.loads(path.read_text())
    if not scene.objects:
        raise InputError(path, "a scene with an object (a mesh)", "no objects")
    comp = raw.get("compare")
    if comp is None:
        names = list(dict.fromkeys(o.material for o in scene.objects)) or list(scene.materials)
        names = names[:4] if len(names) != 3 else names[:2]
        comp = {"panes": [{"a": k} for k in names]}
    return scene, Layout.from_dict(comp, scene.materials, str(path))
