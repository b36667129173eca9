"""Range-map relighting of smooth synthesised textures (thesis fig. 7.2, 4.3.1, 4.3.2).

The probabilistic BTF model synthesises smooth subspace images; the material's macrostructure comes
back from its range map through

* :func:`bump_filter`: per-pixel Lambertian shading of the range-map normals for the light direction,
  normalised to mean 1 so the subspace image keeps its brightness (the normal perturbation of bump
  mapping, done per pixel instead of by the three-pass shift-and-subtract of Alg. 1);
* :func:`displacement_filter`: in addition, parallax (texture coordinates shifted by h·tan θv along the
  view azimuth, as parallax/displacement mapping shows relief) and cast shadows (marching the height
  field towards the light).

Heights are in pixel units (one unit = one pixel spacing); ``strength`` scales them.
Directions follow the design conventions: θ from the normal, φ counter-clockwise from +x (image
column), +y = up (decreasing row).
"""
from __future__ import annotations

import cv2
import numpy as np

from ...geometry import sph_to_vec_deg


def height_normals(height, strength: float = 1.0) -> np.ndarray:
    """Unit normals (H, W, 3) of a height field (periodic differences)."""
    h = np.asarray(height, np.float64) * strength
    dhdx = 0.5 * (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1))
    dhdy_up = 0.5 * (np.roll(h, 1, axis=0) - np.roll(h, -1, axis=0))  # +y is up = decreasing row
    n = np.stack([-dhdx, -dhdy_up, np.ones_like(h)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def shading(height, light_deg, strength: float = 1.0, ambient: float = 0.15) -> np.ndarray:
    """Lambertian shading ambient + max(0, n·l) of the range map, normalised to mean 1."""
    n = height_normals(height, strength)
    l = sph_to_vec_deg(*light_deg)
    s = ambient + np.maximum(n @ l, 0.0)
    m = float(s.mean())
    return s / m if m > 1e-12 else np.ones_like(s)


def cast_shadows(height, light_deg, strength: float = 1.0, max_steps: int = 64) -> np.ndarray:
    """1 where lit, 0 where the height field blocks the light (periodic marching)."""
    h = np.asarray(height, np.float64) * strength
    theta, phi = np.radians(light_deg[0]), np.radians(light_deg[1])
    if theta < 1e-6:
        return np.ones_like(h)
    H, W = h.shape
    dx, dy_up = np.cos(phi), np.sin(phi)
    rise = 1.0 / max(np.tan(theta), 1e-6)   # height gained per pixel travelled towards the light
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    lit = np.ones((H, W), bool)
    hmax = float(h.max())
    src = h.astype(np.float32)
    for k in range(1, max_steps + 1):
        ray = h + k * rise
        if ray.min() > hmax:
            break
        mx = (xx + k * dx).astype(np.float32)
        my = (yy - k * dy_up).astype(np.float32)
        hs = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        lit &= hs <= ray
    return lit.astype(np.float64)


def bump_filter(image, height, light_deg, strength: float = 1.0, ambient: float = 0.15) -> np.ndarray:
    """Modulate ``image`` (H, W[, C]) by the normalised range-map shading for ``light_deg`` (θ, φ)."""
    img = np.asarray(image, np.float64)
    s = shading(_fit(height, img.shape[:2]), light_deg, strength, ambient)
    return img * (s[..., None] if img.ndim == 3 else s)


def displacement_filter(image, height, light_deg, view_deg, strength: float = 1.0, ambient: float = 0.15,
                        shadows: bool = True) -> np.ndarray:
    """Parallax, shading and cast shadows of the range map applied to ``image``."""
    img = np.asarray(image, np.float64)
    H, W = img.shape[:2]
    h = _fit(height, (H, W)) * strength
    tv, pv = np.radians(view_deg[0]), np.radians(view_deg[1])
    off = np.tan(min(tv, np.radians(80))) * (h - h.mean())
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    mx = (xx + off * np.cos(pv)).astype(np.float32)
    my = (yy - off * np.sin(pv)).astype(np.float32)
    warp = lambda a: cv2.remap(np.ascontiguousarray(a, np.float32), mx, my, cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_WRAP).astype(np.float64)
    n = height_normals(h)
    l = sph_to_vec_deg(*light_deg)
    s = ambient + np.maximum(n @ l, 0.0) * (cast_shadows(h, light_deg) if shadows else 1.0)
    s = s / max(float(s.mean()), 1e-12)
    shifted = np.stack([warp(img[..., c]) for c in range(img.shape[2])], -1) if img.ndim == 3 else warp(img)
    s = warp(s)
    return shifted * (s[..., None] if img.ndim == 3 else s)


def _fit(height, shape):
    """Tile (periodically) or crop a range map to ``shape``."""
    h = np.asarray(height, np.float64)
    if h.shape == tuple(shape):
        return h
    reps = (-(-shape[0] // h.shape[0]), -(-shape[1] // h.shape[1]))
    return np.tile(h, reps)[: shape[0], : shape[1]]
