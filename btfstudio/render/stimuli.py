"""The 'scene' stimulus renderer of blind comparison sessions (issue 16) on the viewport (issue 15).

A session condition (``{"material", "source", "scene"}``, :mod:`btfstudio.core.sessions.stimuli`) whose
scene names a ``mesh`` is drawn headless (standalone EGL) by :class:`~.renderer.Renderer`: the mesh wearing
the condition's source (the measured original, or the model folder's kind: LM, PLM, PLM-C, an MRF model),
seen from the scene's ``view`` (or ``camera`` [θ, φ, distance]; no distance fits the object in the
picture) and lit by a point light from ``light`` at ``light_distance`` mm (default
:class:`~.scene.ViewOptions`' 600; ``directional`` for a distant one), ``size`` pixels ([W, H] or a
side, default 192×128). Uncovered pixels are NaN, which the session shows as its neutral surround grey
at any exposure (or the scene's linear ``background`` when it names one). The image is linear; the
session encodes it once with its group's exposure and stores it by content hash, with
:attr:`SceneStimulusRenderer.last_settings` (the viewport scene actually drawn: fitted camera distance,
materials and their options) beside the condition's settings.

Core never imports this module: the layers that offer the renderer call :func:`register` (the
``btfstudio session`` commands, the Sessions panel, the demo), after which designs whose scenes name a
mesh render through it by default (``"renderer": "scene"``).
"""
from __future__ import annotations

import numpy as np

from ..core.errors import InputError

__all__ = ["SceneStimulusRenderer", "register", "viewport_scene", "MRF_KINDS"]

#: model kinds (meta attrs) drawn by the viewport's MRF source
MRF_KINDS = ("mrf", "car2d", "car3d", "gmrf")


def register() -> None:
    """Register the 'scene' renderer with the sessions' renderer registry (idempotent)."""
    from ..core.sessions.stimuli import register_renderer
    register_renderer("scene", SceneStimulusRenderer)


def _source_kind(src: dict) -> tuple[str, str | None]:
    """(viewport source kind, path) of a session source (original or a model folder)."""
    kind = src.get("kind", "original")
    if kind == "original":
        return "original", None
    if kind != "model":
        raise InputError(f"source {src.get('id')}", "kind 'original' or 'model' for the scene renderer", repr(kind))
    from pathlib import Path
    from .sources import _kind_of, _model_dir
    path = Path(src["model"])
    if not path.exists():
        raise InputError(path, "a fitted model folder", "no such folder")
    d = _model_dir(path, "model")
    k = _kind_of(d)
    if k in MRF_KINDS:
        return "mrf", str(d)
    if k in ("lm", "plm", "plmc"):
        return k, str(d)
    raise InputError(d, "a model the viewport draws (lm, plm, plmc or an MRF model)", f"kind {k!r}")


def viewport_scene(settings: dict):
    """(Scene, material name, (W, H)) of a session condition whose scene names a mesh."""
    from ..core.sessions.design import size_wh
    from .scene import Material, ViewOptions, build_scene, material_options
    mat, src, sc = settings["material"], settings["source"], settings["scene"]
    if not sc.get("mesh"):
        raise InputError(f"scene {sc.get('id')}", "a scene with a 'mesh' for the 'scene' renderer (flat-sample "
                         "scenes are the 'sample' renderer's)", "no mesh")
    if not mat.get("dataset"):
        raise InputError(f"material {mat.get('id')}", "a dataset (the viewport tiles its measured images and "
                         "checks models against it)", f"procedural preset {mat.get('preset')!r}")
    d = ViewOptions()
    wh = size_wh(sc.get("size")) or (192, 128)
    cam = sc.get("camera") or list(sc["view"])
    dist = float(cam[2]) if len(cam) > 2 else 0.0
    lt, lp = (float(x) for x in sc["light"])
    opts = ViewOptions(mesh=sc["mesh"], camera=(float(cam[0]), float(cam[1]), dist),
                       light=(lt, lp, float(sc.get("light_distance") or d.light[2])),
                       directional=bool(sc.get("directional", False)), size=tuple(wh),
                       relight=str(src.get("relight", d.relight)), tiles=int(src.get("tiles", d.tiles)),
                       seed=int(src.get("seed", 0)),
                       background=tuple(float(x) for x in (sc.get("background") or d.background)))
    kind, path = _source_kind(src)
    dataset = str(mat["dataset"])
    material = Material(kind, dataset if kind == "original" else path,
                        material_options(kind, opts, None if kind == "original" else dataset))
    name = str(src.get("id", kind))
    return build_scene({name: material}, opts, name), name, tuple(wh)


class SceneStimulusRenderer:
    """``renderer(settings) -> (H, W, 3)`` linear: a condition's mesh, camera and light drawn by the
    viewport, headless. One EGL context per instance (made on the first image; :meth:`release`)."""

    name = "scene"

    def __init__(self, renderer=None):
        self._r = renderer
        self._own = renderer is None
        self.last_settings: dict | None = None
        self.last_ms: float | None = None

    @property
    def renderer(self):
        if self._r is None:
            from .renderer import Renderer
            self._r = Renderer()
        return self._r

    def __call__(self, settings: dict) -> np.ndarray:
        scene, name, (W, H) = viewport_scene(settings)
        r = self.renderer
        with r.ctx:   # current on this thread whatever another GL user made current
            frame = r.draw(scene, name, (W, H))
            img, mask = frame.read()
            frame.release()
        bg = np.asarray(settings["scene"].get("background") or (np.nan,) * 3, np.float32)
        out = np.where(mask[..., None], img, bg[None, None, :]).astype(np.float32)
        src = r.source(scene, name)
        self.last_ms = float(frame.ms)
        self.last_settings = {"viewport_scene": scene.to_dict(), "size": [W, H], "source_kind": src.kind,
                              "fetches": int(src.fetches), "coverage": round(float(mask.mean()), 4)}
        return out

    def release(self) -> None:
        if self._r is not None and self._own:
            self._r.release()
        self._r = None
