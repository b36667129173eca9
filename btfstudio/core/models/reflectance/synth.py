"""Synthesis from reflectance models for any (θl, φl, θv, φv) and any output size.

At the model's resolution: :meth:`~.model.ReflectanceModel.render` (LM at the light, mapping
polynomials interpolated between the three nearest lights, barycentric blend of the three
nearest views, thesis 8.2.5). At another size, the model's planes are enlarged by parametric-plane
tiling (8.3.1, :mod:`btfstudio.core.models.tiling`): the cuts are found once on a few model images that
represent different view and light directions (the thesis's first tiling stage), and the same
cuts are applied to the rendered image of any direction, so every direction is tiled consistently.
Because the models are pixel-wise, re-indexing the rendered image is the same as rendering the
re-indexed parametric planes; boundary blends are done on the images, never on the parameters.
"""
from __future__ import annotations

import numpy as np

from ...errors import InputError
from ..tiling import make_tiles
from .plm import encode

__all__ = ["cut_planes", "model_tiles", "synthesize"]

_TILE_CACHE: dict = {}


def cut_planes(model, n: int = 4) -> np.ndarray:
    """Planes (H, W, 3·k) deciding the cuts: encoded model images at a few (view, light) directions."""
    V = model.n_views
    vt = model.views[:, 0]
    views = [int(np.argmin(vt))] + [int(v) for v in np.argsort(-vt)[:max(0, n - 1)]]
    lights_t = model.lights[:, 0]
    li = [int(np.argmin(np.abs(lights_t - 45)))]
    imgs = [encode(model.field(v, li)[0], model.white) for v in dict.fromkeys(views) if v < V]
    return np.concatenate(imgs, axis=-1)


def model_tiles(model, *, tiles: int = 4, seed: int = 0, method: str = "dp", **kw):
    """The :class:`~btfstudio.core.models.tiling.TileSet` of a model (cached per model path and settings)."""
    key = (str(model.path), id(model) if model.path is None else 0, tiles, seed, method, tuple(sorted(kw.items())))
    ts = _TILE_CACHE.get(key)
    if ts is None:
        ts = make_tiles(cut_planes(model), tiles, seed=seed, method=method, **kw)
        _TILE_CACHE[key] = ts
    return ts


def synthesize(model, theta_l: float, phi_l: float, theta_v: float, phi_v: float, *, size=None,
               tiles: int = 4, seed: int = 0, method: str = "dp") -> np.ndarray:
    """An image (N, N, 3) (or the model's size when ``size`` is None) linear for any direction."""
    for name, t in (("θl", theta_l), ("θv", theta_v)):
        if not (0.0 <= float(t) <= 90.0):
            raise InputError(name, "a polar angle in [0, 90] degrees", repr(t))
    img = model.render(float(theta_l), float(phi_l), float(theta_v), float(phi_v))
    if size is None:
        return img
    if isinstance(size, (tuple, list)):
        h, w = int(size[0]), int(size[1])
    else:
        h = w = int(size)
    if h <= 0 or w <= 0:
        raise InputError("size", "a positive output size", repr(size))
    H, W = img.shape[:2]
    if (h, w) == (H, W):
        return img
    ts = model_tiles(model, tiles=tiles, seed=seed, method=method)
    return ts.synthesize(img, h, w, seed=seed)
