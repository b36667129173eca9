"""The virtual material: a periodic height field with spatially varying reflectance.

Units and frames
----------------
The sample spans [0, 1]² in the sample plane (x along image columns, y up = decreasing rows), and
the height is in the same unit (sample widths), measured from the reference plane z = 0 onto
which datasets are rectified. So a preset made at 64² and at 512² is the same physical surface:
only the sampling differs. Normals are in the sample frame (+z out of the sample).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

__all__ = ["Material", "normals_from_height", "PARAM_NAMES"]

#: names of the reflectance parameter maps (each (H, W) float32)
PARAM_NAMES = ("specular", "roughness_x", "roughness_y", "tangent_deg", "metallic", "anisotropy")


def normals_from_height(height: np.ndarray) -> np.ndarray:
    """Unit normals (H, W, 3) of a periodic height field given in sample widths.

    Central differences with wrap-around; the pixel pitch is 1/W along x and 1/H along y, and +y
    is up (decreasing row), so n ∝ (-∂h/∂x, -∂h/∂y, 1).
    """
    h = np.asarray(height, np.float64)
    H, W = h.shape
    dhdx = (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1)) * (W / 2.0)
    dhdy = (np.roll(h, 1, axis=0) - np.roll(h, -1, axis=0)) * (H / 2.0)  # row i-1 is further up
    n = np.stack([-dhdx, -dhdy, np.ones_like(h)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n.astype(np.float32)


@dataclass
class Material:
    """A procedural (or hand-made) material sample.

    Attributes
    ----------
    preset : str
        Preset name (or ``'custom'``).
    seed, size : int
        The seed and the size (pixels per sample width) it was made with.
    height : (H, W) float32
        Height above the reference plane, in sample widths.
    albedo : (H, W, 3) float32
        Diffuse albedo ρd (linear RGB, in [0, 1]); for metals it tints the specular lobe.
    normals : (H, W, 3) float32
        Unit normals of the height field (sample frame).
    params : dict of (H, W) float32
        ``specular`` (ρs), ``roughness_x`` / ``roughness_y`` (GGX α along the tangent and the
        bitangent), ``tangent_deg`` (tangent azimuth in the sample plane, degrees CCW from +x),
        ``metallic`` (0 dielectric ... 1 metal) and ``anisotropy`` (1 - min(α)/max(α), derived).
    translucent : bool
        Whether subsurface blur is applied by default.
    subsurface_radius : (3,) float
        Gaussian radius (sample widths) of the subsurface blur per RGB channel.
    translucency : float
        Fraction of the diffuse light that travels under the surface (0..1).
    interreflection : float
        Strength of the cavity inter-reflection term (0 = off, 1 = physical estimate).
    description : str
        One line saying what the preset imitates.
    """

    preset: str
    seed: int
    size: int
    height: np.ndarray
    albedo: np.ndarray
    normals: np.ndarray
    params: dict
    translucent: bool = False
    subsurface_radius: tuple = (0.0, 0.0, 0.0)
    translucency: float = 0.0
    interreflection: float = 1.0
    description: str = ""
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.height.shape)

    @property
    def height_range(self) -> tuple[float, float]:
        return float(self.height.min()), float(self.height.max())

    @classmethod
    def from_maps(cls, height, albedo=0.8, *, specular=0.0, roughness=0.3, roughness_y=None,
                  tangent_deg=0.0, metallic=0.0, preset: str = "custom", seed: int = 0,
                  translucent: bool = False, subsurface_radius=(0.0, 0.0, 0.0), translucency: float = 0.0,
                  interreflection: float = 0.0, description: str = "") -> "Material":
        """A material from explicit maps (scalars broadcast); normals are derived from ``height``.

        Parameters
        ----------
        height : (H, W) heights in sample widths (H == W).
        albedo : scalar, (3,) or (H, W, 3) diffuse albedo.
        specular, roughness, roughness_y, tangent_deg, metallic : scalars or (H, W) maps;
            ``roughness_y`` defaults to ``roughness`` (isotropic).
        """
        h = np.asarray(height, np.float64)
        if h.ndim != 2 or h.shape[0] != h.shape[1] or not np.all(np.isfinite(h)):
            raise InputError("material height", "a finite square (N, N) array", f"shape {h.shape}")
        H, W = h.shape
        try:
            a = np.broadcast_to(np.asarray(albedo, np.float64), (H, W, 3))
        except ValueError:
            raise InputError("material albedo", f"a scalar, (3,) or ({H}, {W}, 3) array",
                             f"shape {np.shape(albedo)}") from None
        if np.any(a < 0) or np.any(a > 1):
            raise InputError("material albedo", "values in [0, 1]", f"range [{a.min():.3g}, {a.max():.3g}]")

        def m(v):
            return np.ascontiguousarray(np.broadcast_to(np.asarray(v, np.float64), (H, W)), np.float32)

        rx = m(roughness)
        ry = m(roughness if roughness_y is None else roughness_y)
        params = {"specular": m(specular), "roughness_x": rx, "roughness_y": ry,
                  "tangent_deg": m(tangent_deg), "metallic": m(metallic),
                  "anisotropy": (1.0 - np.minimum(rx, ry) / np.maximum(np.maximum(rx, ry), 1e-6)).astype(np.float32)}
        return cls(preset=preset, seed=int(seed), size=int(H), height=h.astype(np.float32),
                   albedo=np.ascontiguousarray(a, np.float32), normals=normals_from_height(h), params=params,
                   translucent=bool(translucent), subsurface_radius=tuple(float(r) for r in subsurface_radius),
                   translucency=float(translucency), interreflection=float(interreflection),
                   description=description)

    def cached(self, key, fn):
        """Per-material memo for derived render data (packed attribute maps, openness)."""
        if key not in self._cache:
            self._cache[key] = fn()
        return self._cache[key]
