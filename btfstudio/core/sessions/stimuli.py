"""Stimuli: the images a session shows, rendered once (headless) and stored by content hash.

The stimulus-rendering interface is one callable: a **renderer** takes a condition's settings ::

    {"material": {"id", "dataset" | "preset", ...}, "source": {"id", "kind", "model"?, "seed"?, ...},
     "scene": {"id", "view": [θ, φ], "light": [θ, φ], "size", "mesh"?, "camera"?, ...}}

and returns a linear float32 RGB image (H, W, 3). Renderers are looked up by name
(:func:`get_renderer`); :class:`SampleRenderer` ('sample') renders the flat sample with what exists
today: the measured image of a dataset (the sampled (view, light) itself, or the barycentric blend of
the nine nearest images, thesis eq. 4.14), the ground-truth render of a procedural material, and any
fitted model through the model registry (:mod:`btfstudio.core.models.registry`: LM/PLM/PLM-C by
parametric synthesis, the MRF models by their render at the scene's view and light). A scene renderer
that draws meshes (the viewport's 'scene' renderer, :mod:`btfstudio.render.stimuli`, which core never
imports) is registered with :func:`register_renderer` by the layer that offers it (the command line, the
workstation, the demo); the design's ``renderer`` option picks it (designs whose scenes name a mesh get
'scene' by default), and :func:`create_session` also takes any renderer object directly. A renderer may
keep ``last_settings``: what it drew for its last image beyond the condition (the viewport scene, the
fitted camera distance), stored with the stimulus.

Distortions (:data:`DISTORTIONS`) are applied after the renderer, to make the grossly wrong catch
stimuli and graded test conditions (blur, noise, ...) from any source.

Every stimulus is shown as 8-bit sRGB with one exposure per group (the reference's auto exposure, or the
scene's ``exposure`` in stops; NaN pixels, where a scene renderer drew no object, the session's neutral
surround grey), so every observer sees the same pixels; :func:`stimulus_hash` is the
SHA-256 of its shape and pixels.
"""
from __future__ import annotations

import hashlib
import json
import time
from collections import OrderedDict
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from ..errors import InputError
from .design import size_wh

__all__ = ["StimulusRenderer", "SampleRenderer", "register_renderer", "get_renderer", "renderer_names",
           "DISTORTIONS", "distort", "render_condition", "stimulus_hash", "RenderedStimulus"]


class StimulusRenderer(Protocol):
    """What a stimulus renderer is: ``renderer(settings) -> (H, W, 3) float32 linear``."""

    name: str

    def __call__(self, settings: dict) -> np.ndarray: ...


_RENDERERS: dict[str, Callable[[], StimulusRenderer]] = {}


def register_renderer(name: str, factory: Callable[[], StimulusRenderer]) -> None:
    """Register (or replace) a renderer factory under ``name``."""
    _RENDERERS[name] = factory


def renderer_names() -> list[str]:
    return list(_RENDERERS)


def get_renderer(name: str = "sample") -> StimulusRenderer:
    """A new renderer instance of the registered ``name``."""
    if name not in _RENDERERS:
        hint = (" (the viewport's 'scene' renderer is registered by btfstudio.render.stimuli.register(), which "
                "the btfstudio command line and the workstation call)") if name == "scene" else ""
        raise InputError("stimulus renderer", f"one of {sorted(_RENDERERS)}{hint}", repr(name))
    return _RENDERERS[name]()


# ------------------------------------------------------------------------------------------ sample
class SampleRenderer:
    """The flat sample at the scene's view and light, from the renderers that exist in core."""

    name = "sample"

    def __init__(self, cache: int = 8):
        self._models: OrderedDict = OrderedDict()
        self._cache = cache

    def _cached(self, key, make):
        if key in self._models:
            self._models.move_to_end(key)
            return self._models[key]
        v = make()
        self._models[key] = v
        while len(self._models) > self._cache:
            self._models.popitem(last=False)
        return v

    def __call__(self, settings: dict) -> np.ndarray:
        mat, src, sc = settings["material"], settings["source"], settings["scene"]
        if sc.get("mesh"):
            raise InputError(f"scene {sc.get('id')}", "a flat-sample scene (no mesh) for the 'sample' renderer "
                             "(meshes need the scene viewport's renderer)", f"mesh {sc['mesh']!r}")
        tv, pv = (float(x) for x in sc["view"])
        tl, pl = (float(x) for x in sc["light"])
        kind = src.get("kind", "original")
        size = sc.get("size")
        if kind == "original":
            img = self._original(mat, tv, pv, tl, pl)
            return _fit_size(img, size, f"material {mat.get('id')}")
        if kind == "model":
            H, W = self._native_size(mat)
            if size:
                W, H = size_wh(size)
            model = self._cached(("model", src["model"]), lambda: _load_model(src["model"]))
            img = model.render(tl, pl, tv, pv, size=(H, W), seed=int(src.get("seed", 0)))
            return np.asarray(img, np.float32)
        raise InputError(f"source {src.get('id')}", "kind 'original' or 'model' for the renderer", repr(kind))

    def _native_size(self, mat) -> tuple[int, int]:
        if mat.get("dataset"):
            ds = self._cached(("ds", mat["dataset"]), lambda: _open_dataset(mat["dataset"]))
            return ds.height, ds.width
        s = int(mat.get("size", 64))
        return s, s

    def _original(self, mat, tv, pv, tl, pl) -> np.ndarray:
        if mat.get("dataset"):
            ds = self._cached(("ds", mat["dataset"]), lambda: _open_dataset(mat["dataset"]))
            return dataset_image(ds, (tv, pv), (tl, pl))
        from ..materials import make_material, render_image
        m = self._cached(("preset", mat["preset"], int(mat.get("size", 64)), int(mat.get("seed", 0))),
                         lambda: make_material(mat["preset"], int(mat.get("size", 64)), int(mat.get("seed", 0))))
        return render_image(m, tl, pl, tv, pv)


register_renderer("sample", SampleRenderer)


def _open_dataset(path):
    from ..store import open_dataset
    return open_dataset(path)


def _load_model(path):
    from ..models.registry import kind_of_meta
    d = Path(path)
    try:
        meta = json.loads((d / "meta.json").read_text())
    except FileNotFoundError:
        raise InputError(d, "a fitted model folder (derived/model-KIND/NNN with meta.json)", "no meta.json") from None
    except (OSError, ValueError) as exc:
        raise InputError(d / "meta.json", "a model metadata file", f"unreadable ({exc})") from None
    k = kind_of_meta(meta)
    if k is None:
        raise InputError(d, "a model of a registered kind", f"kind {meta.get('attrs', {}).get('kind')!r}")
    return k.load(d)


def dataset_image(ds, view, light) -> np.ndarray:
    """The measured image at (θv, φv), (θl, φl): the sampled image when both directions are sampled,
    else the blend of the nine nearest (barycentric weights of views × lights, thesis eq. 4.14)."""
    from ..geometry import pair_weights, sph_to_vec_deg
    vv = sph_to_vec_deg(*view)
    lv = sph_to_vec_deg(*light)
    dv = ds.views.vectors @ vv
    dl = ds.lights.vectors @ lv
    v, l = int(np.argmax(dv)), int(np.argmax(dl))
    if dv[v] > 1 - 1e-9 and dl[l] > 1 - 1e-9:
        return ds.read_image(v, l)
    vi, li, w = pair_weights(ds.view_triangulation(), ds.light_triangulation(), vv[None], lv[None])
    out = None
    for a, b, c in zip(vi[0], li[0], w[0]):
        if c <= 0:
            continue
        img = ds.read_image(int(a), int(b)) * np.float32(c)
        out = img if out is None else out + img
    return out.astype(np.float32)


def _fit_size(img, size, what):
    """A centred crop to ``size`` (a side or [W, H]; the measured original cannot be enlarged)."""
    if not size:
        return img
    H, W = img.shape[:2]
    w, h = size_wh(size)
    if w > W or h > H:
        raise InputError(f"scene size {size}", f"at most the measured size of {what} ({H}×{W}); leave 'size' out "
                         "for the native size", f"{w}×{h}")
    y0, x0 = (H - h) // 2, (W - w) // 2
    return img[y0:y0 + h, x0:x0 + w]


# ------------------------------------------------------------------------------------------ distortions
def _blur(img, strength, rng):
    import cv2
    s = max(float(strength), 1e-3)
    return cv2.GaussianBlur(img, (0, 0), s, borderType=cv2.BORDER_REFLECT)


def _noise(img, strength, rng):
    sd = float(np.std(img)) * float(strength)
    return np.maximum(img + rng.normal(0.0, sd, img.shape).astype(np.float32), 0.0)


def _gain(img, strength, rng):
    return img * np.float32(2.0 ** float(strength))


def _scramble(img, strength, rng):
    """Grossly wrong: blocks of 1/8 of the side shuffled and the colour channels rotated."""
    H, W = img.shape[:2]
    b = max(2, min(H, W) // 8)
    ny, nx = H // b, W // b
    out = img.copy()
    blocks = img[:ny * b, :nx * b].reshape(ny, b, nx, b, -1).transpose(0, 2, 1, 3, 4).reshape(ny * nx, b, b, -1)
    blocks = blocks[rng.permutation(ny * nx)]
    out[:ny * b, :nx * b] = blocks.reshape(ny, nx, b, b, -1).transpose(0, 2, 1, 3, 4).reshape(ny * b, nx * b, -1)
    return np.ascontiguousarray(np.roll(out, 1, axis=2))


#: name -> f(image, strength, rng) -> image
DISTORTIONS = {"blur": _blur, "noise": _noise, "gain": _gain, "scramble": _scramble}


def distort(img, name: str, strength: float = 1.0, seed: int = 0) -> np.ndarray:
    if name not in DISTORTIONS:
        raise InputError("distortion", f"one of {sorted(DISTORTIONS)}", repr(name))
    return np.asarray(DISTORTIONS[name](np.asarray(img, np.float32), strength, np.random.default_rng(seed)),
                      np.float32)


def render_condition(spec: dict, renderer: StimulusRenderer) -> np.ndarray:
    """The linear image of a condition: the renderer's image, distorted for a 'distorted' source."""
    src = spec["source"]
    if src.get("kind") == "distorted":
        base = dict(spec, source=spec["base_source"])
        base.pop("base_source", None)
        img = render_condition(base, renderer)
        return distort(img, src["distortion"], float(src.get("strength", 1.0)), int(src.get("seed", 0)))
    img = np.asarray(renderer(spec), np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"renderer {getattr(renderer, 'name', renderer)!r}", "an (H, W, 3) image",
                         f"shape {img.shape}")
    return img


def stimulus_hash(pixels: np.ndarray) -> str:
    a = np.ascontiguousarray(pixels)
    h = hashlib.sha256(f"{a.shape}|{a.dtype}|".encode())
    h.update(a.tobytes())
    return h.hexdigest()


class RenderedStimulus:
    """A displayed stimulus: 8-bit sRGB pixels, their hash, the settings and the frame time."""

    def __init__(self, pixels: np.ndarray, settings: dict, render_ms: float, renderer: str):
        self.pixels = np.ascontiguousarray(pixels, np.uint8)
        self.hash = stimulus_hash(self.pixels)
        self.settings = settings
        self.render_ms = float(render_ms)
        self.renderer = renderer


def render_display(spec: dict, renderer: StimulusRenderer, stops: float,
                   surround: int = 128) -> tuple[RenderedStimulus, np.ndarray]:
    """Render a condition and encode it for display with ``stops`` of exposure (returns the stimulus and
    the linear image). NaN pixels (a scene renderer's background, where no object is) show the session's
    neutral ``surround`` grey (8-bit code), whatever the exposure."""
    from ..display import to_display
    t0 = time.perf_counter()
    img = render_condition(spec, renderer)
    ms = (time.perf_counter() - t0) * 1000.0
    settings = dict(spec, exposure_stops=float(stops), renderer=getattr(renderer, "name", "custom"))
    drawn = getattr(renderer, "last_settings", None)
    if drawn:
        settings["render"] = drawn
    if not np.isfinite(img).all():
        settings["background"] = int(surround)
    pix = to_display(img, stops, missing=(int(surround),) * 3)
    return RenderedStimulus(pix, settings, ms, settings["renderer"]), img
