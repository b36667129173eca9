"""Shape from shading from one image under a known light: the iterative Frankot-Chellappa method
(thesis 5.2.2, Algorithm 2).

Each pass (a) smooths the current integrable slopes with the Laplacian stencil without the centre
(eq. 5.5: 1/5 for the four edge neighbours, 1/20 for the four diagonal ones), (b) moves them along the
gradient of the Lambertian reflectance map towards the image (eq. 5.6, step ``1/λ``), (c-e) projects the
raw slopes on the nearest integrable ones in the Fourier basis (eqs 5.7-5.9, with the ``2π`` frequency
scaling of :func:`btfstudio.core.rangemap.integrate.fc_project`). The height is the by-product of the last
projection (eq. 5.10). The thesis writes the loop as ``WHILE d < threshold``; it is meant as *while not
converged*: we stop when the mean squared change of the integrable slopes between passes falls below
``tol`` (or after ``max_iter``), and report the distance ``d`` of eq. 5.4 of every pass.

Conventions: the reflectance map is written for the outward normal ``n ∝ (-p, -q, 1)`` of the sample
frame (``p = ∂z/∂x``, ``q = ∂z/∂y``, y up), i.e. ``R = (l·n)``; the thesis's eq. 5.2 writes the same map
for its normal ``(z_x, z_y, -1)``. Boundaries are periodic (the Fourier basis is).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, NumericalWarning
from ..geometry import sph_to_vec_deg
from .integrate import fc_project, gradients_to_normals
from ..progress import report
from .options import RangeMapOptions

_D = RangeMapOptions()

__all__ = ["SFSResult", "reflectance_map", "shape_from_shading"]


@dataclass
class SFSResult:
    """Result of :func:`shape_from_shading`: height (zero mean), slopes, normals, albedo and history."""

    height: np.ndarray
    p: np.ndarray
    q: np.ndarray
    normals: np.ndarray
    albedo: float
    iterations: int
    converged: bool
    distance: list = field(default_factory=list)
    change: list = field(default_factory=list)
    params: dict = field(default_factory=dict)


def reflectance_map(p, q, light):
    """Lambertian reflectance map ``R(p, q) = l·n`` (unclamped) and its partial derivatives ``R_p, R_q``."""
    lx, ly, lz = light
    s2 = 1.0 + p * p + q * q
    s = np.sqrt(s2)
    num = -p * lx - q * ly + lz
    R = num / s
    Rp = -lx / s - num * p / (s2 * s)
    Rq = -ly / s - num * q / (s2 * s)
    return R, Rp, Rq


def _smooth(a):
    """Eq. 5.5 (periodic borders)."""
    e = np.roll(a, 1, 0) + np.roll(a, -1, 0) + np.roll(a, 1, 1) + np.roll(a, -1, 1)
    d = (np.roll(np.roll(a, 1, 0), 1, 1) + np.roll(np.roll(a, 1, 0), -1, 1)
         + np.roll(np.roll(a, -1, 0), 1, 1) + np.roll(np.roll(a, -1, 0), -1, 1))
    return e / 5.0 + d / 20.0


def _luminance_slopes(E):
    """Initial slopes for a head-on light: the smoothed image taken as a height (bright = high), scaled so
    that the median slope magnitude is the one the Lambertian image implies, |∇z| = √(1/E² − 1)."""
    from scipy import ndimage
    z0 = ndimage.gaussian_filter(E, 1.0, mode="wrap")
    p0 = 0.5 * (np.roll(z0, -1, 1) - np.roll(z0, 1, 1))
    q0 = 0.5 * (np.roll(z0, 1, 0) - np.roll(z0, -1, 0))        # +y up = decreasing row
    g = np.hypot(p0, q0)
    # the median, and E ≥ 0.5 (slopes up to 60°): dark pixels of a photograph are as often dark albedo or
    # shadow as steep facets
    want = float(np.median(np.sqrt(1.0 / np.clip(E, 0.5, 1.0) ** 2 - 1.0)))
    k = want / max(float(g.mean()), 1e-12)
    return p0 * k, q0 * k


def shape_from_shading(image, light_deg, *, albedo: float | None = None, lam: float = _D.lam,
                       max_iter: int = _D.sfs_max_iter, tol: float = 1e-8, albedo_percentile: float = 99.5,
                       spacing: float = 1.0, init: str | None = None, progress=None) -> SFSResult:
    """Range map from a single image with a known light direction (thesis Alg. 2).

    Parameters
    ----------
    image : array (H, W) or (H, W, C)
        Linear radiance; colour is averaged to grey.
    light_deg : (θ, φ)
        Light direction in degrees (sample frame).
    albedo : float, optional
        The surface's albedo ρ (``E = I / ρ``). By default it is estimated as the
        ``albedo_percentile`` of the image (the brightest pixels are assumed to face the light).
    lam : float, default 0.5
        The regularisation λ of eq. 5.6 (step ``1/λ``): larger is slower and smoother, smaller is faster
        and may oscillate (below about 0.2 on smooth test surfaces). It is relative to intensities normalised by the albedo (the thesis's λ = 500
        was for 8-bit intensities).
    max_iter : int, default 500
    tol : float, default 1e-8
        Convergence: mean squared change of the slopes between passes.
    albedo_percentile : float, default 99.5
    spacing : float, default 1.0
        Pixel pitch in height units.
    init : {None, "luminance"}, default None
        Start from flat slopes (the thesis), or from the smoothed image taken as a height with the slope
        magnitude the image implies. Under a head-on light the reflectance map's gradient is zero at flat
        slopes, so the iteration never leaves a flat start: use "luminance" there (with ``max_iter=0`` the
        result is that start, projected on integrable slopes; more passes drift into broad spurious relief
        on photographs, whose darkness is not all shading).
    progress : Progress, optional

    Returns
    -------
    SFSResult
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 3:
        img = img.mean(axis=2)
    if img.ndim != 2 or min(img.shape) < 3:
        raise InputError("shape from shading image", "an image (H, W) or (H, W, C) of at least 3×3",
                         f"shape {np.shape(image)}")
    if not lam > 0:
        raise InputError("shape from shading λ", "a positive regularisation λ", repr(lam))
    theta, phi = float(light_deg[0]), float(light_deg[1])
    if not 0.0 <= theta < 90.0:
        raise InputError("shape from shading light", "a polar angle θ in [0°, 90°)", f"θ = {theta}°")
    if theta >= 75.0:
        warnings.warn(f"shape from shading: grazing light (θ = {theta:g}°): the reflectance map is nearly "
                      f"flat in the tilt and the result is unreliable", NumericalWarning, stacklevel=2)
    bad = ~np.isfinite(img)
    if bad.any():
        warnings.warn(f"shape from shading: {int(bad.sum())} non-finite pixel(s) set to the median",
                      NumericalWarning, stacklevel=2)
        img = np.where(bad, np.nanmedian(img) if (~bad).any() else 0.0, img)
    if albedo is None:
        albedo = float(np.percentile(img, albedo_percentile))
    black = not albedo > 0
    if black:
        warnings.warn("shape from shading: black image (albedo 0): flat surface returned",
                      NumericalWarning, stacklevel=2)
        albedo = 1.0
    E = np.clip(img / albedo, 0.0, 1.0)
    if not black and float(E.max() - E.min()) < 1e-6:
        warnings.warn("shape from shading: constant image: no shading to invert, flat surface returned",
                      NumericalWarning, stacklevel=2)
    light = sph_to_vec_deg(theta, phi)
    h, w = E.shape
    if init not in (None, "luminance"):
        raise InputError("shape from shading init", "None or 'luminance'", repr(init))
    pt = np.zeros((h, w)); qt = np.zeros((h, w)); z = np.zeros((h, w))
    if init == "luminance":
        z, pt, qt = fc_project(*_luminance_slopes(E))
    dist, change = [], []
    converged = False
    it = 0
    for it in range(1, int(max_iter) + 1):
        ps, qs = _smooth(pt), _smooth(qt)                                   # (a) eq. 5.5
        R, Rp, Rq = reflectance_map(ps, qs, light)
        err = E - np.maximum(R, 0.0)
        ph = ps + err * Rp / lam                                           # (b) eq. 5.6
        qh = qs + err * Rq / lam
        np.clip(ph, -50, 50, out=ph); np.clip(qh, -50, 50, out=qh)
        z, pn, qn = fc_project(ph, qh)                                     # (c-e) eqs 5.7-5.9
        dist.append(float(np.mean((pn - ph) ** 2 + (qn - qh) ** 2)))       # eq. 5.4
        ch = float(np.mean((pn - pt) ** 2 + (qn - qt) ** 2))
        change.append(ch)
        pt, qt = pn, qn
        report(progress, it, max_iter, f"SFS pass {it}")
        if ch < tol:
            converged = True
            break
    if not np.all(np.isfinite(z)):
        warnings.warn("shape from shading diverged (non-finite heights): increase λ", NumericalWarning,
                      stacklevel=2)
        z = np.nan_to_num(z); pt = np.nan_to_num(pt); qt = np.nan_to_num(qt)
    z = (z - z.mean()) * spacing                                            # eq. 5.10 (zero mean)
    return SFSResult(z, pt, qt, gradients_to_normals(pt, qt), float(albedo), it, converged, dist, change,
                     {"light_deg": [theta, phi], "lam": lam, "max_iter": int(max_iter), "tol": tol, "init": init,
                      "albedo": float(albedo), "albedo_percentile": albedo_percentile})
