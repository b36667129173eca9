"""Turning linear radiance into pictures for a screen: exposure, sRGB encoding, missing data.

Used by the workstation's image views (and anything that wants the same picture headless). Images are
linear float RGB (H, W, 3); exposure is given in photographic stops (factor ``2 ** stops``).
"""
from __future__ import annotations

import numpy as np

from .colour import linear_to_srgb, luminance

#: colour (8-bit sRGB) painted where an image holds NaN (not yet written / not measured)
MISSING_RGB8 = (255, 0, 255)


def auto_exposure(image, percentile: float = 99.0, target: float = 0.9) -> float:
    """Exposure in stops that maps the given luminance percentile of ``image`` to ``target``.

    Parameters
    ----------
    image : array_like, (..., 3)
        Linear RGB; NaN and non-positive pixels are ignored.
    percentile : float
        Which luminance percentile to place at ``target`` (99 keeps small highlights from setting it).
    target : float
        Linear display value in (0, 1] the percentile is mapped to.

    Returns
    -------
    float
        Stops; 0.0 when the image holds no positive finite pixel.
    """
    lum = luminance(np.asarray(image, np.float32))
    lum = lum[np.isfinite(lum) & (lum > 0)]
    if lum.size == 0:
        return 0.0
    ref = float(np.percentile(lum, percentile))
    if not ref > 0:
        return 0.0
    return float(np.log2(target / ref))


def to_display(image, stops: float = 0.0, missing=MISSING_RGB8) -> np.ndarray:
    """Linear RGB to a contiguous 8-bit sRGB (H, W, 3) picture with an exposure of ``stops``.

    Parameters
    ----------
    image : array_like, (H, W, 3) or (H, W)
        Linear values; a 2-D array is shown as grey.
    stops : float
        Exposure in stops (the values are multiplied by ``2 ** stops`` before clipping to [0, 1]).
    missing : tuple of 3 ints
        8-bit colour for NaN pixels.

    Returns
    -------
    numpy.ndarray
        uint8, C-contiguous, shape (H, W, 3).
    """
    a = np.asarray(image, np.float32)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"to_display expects (H, W, 3) or (H, W), got shape {a.shape}")
    nan = ~np.isfinite(a).all(axis=2)
    out = np.round(linear_to_srgb(np.nan_to_num(a, nan=0.0, posinf=1.0, neginf=0.0) * np.float32(2.0 ** stops))
                   * 255.0).astype(np.uint8)
    if nan.any():
        out[nan] = np.asarray(missing, np.uint8)
    return np.ascontiguousarray(out)


def pixel_stats(image) -> dict:
    """Minimum, maximum, mean and the fraction of missing (NaN) pixels of a linear image."""
    a = np.asarray(image, np.float32)
    finite = np.isfinite(a).all(axis=-1)
    vals = a[finite]
    if vals.size == 0:
        return {"min": float("nan"), "max": float("nan"), "mean": float("nan"), "missing": 1.0}
    return {"min": float(vals.min()), "max": float(vals.max()), "mean": float(vals.mean()),
            "missing": float(1.0 - finite.mean())}
