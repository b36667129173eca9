"""Texture similarity without pixel correspondence.

Stochastic synthesis cannot be compared pixel by pixel with its original. This measure compares
*statistics*, in the spirit of Portilla & Simoncelli's texture model: for the luminance and the two
K-L colour planes, over a Gaussian–Laplacian pyramid,

* marginal statistics of every band (log variance, skewness, kurtosis) and of the image (mean colour
  as log chromaticity, colour covariance);
* the normalised autocorrelation of every band in a (2r+1)² window (the second-order structure that
  CAR and GMRF models reproduce);
* oriented energy: the share of gradient energy in 4 orientations per band (the structure that
  distinguishes, e.g., brick from gravel), and the correlation of gradient magnitudes between
  neighbouring scales.

Each group of statistics gives a distance (RMS difference, with group-specific scales); the distance is
their weighted mean and the similarity is exp(−distance) ∈ (0, 1], 1 for identical statistics.
:func:`autocovariance_check` is the separate check that a synthesised field reproduces a fitted
model's own statistics at the support lags.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .pyramid import kl_fit, laplacian_pyramid

GROUP_WEIGHTS = {"marginal": 1.0, "colour": 0.5, "chroma": 1.0, "autocorr": 2.0, "orientation": 1.0,
                 "scale_corr": 0.5}


def _autocorr(band: np.ndarray, r: int) -> np.ndarray:
    b = band - band.mean()
    v = float(np.mean(b * b))
    if v <= 1e-20:
        return np.zeros((2 * r + 1) ** 2 // 2)
    F = np.fft.rfft2(b)
    ac = np.fft.irfft2(np.abs(F) ** 2, s=b.shape) / b.size / v
    ac = np.fft.fftshift(ac)
    cy, cx = b.shape[0] // 2, b.shape[1] // 2
    win = ac[cy - r:cy + r + 1, cx - r:cx + r + 1].ravel()
    return win[: win.size // 2]  # the window is point-symmetric: keep one half (without the centre 1)


def _orientation(band: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    gy, gx = np.gradient(band)
    mag2 = gx * gx + gy * gy
    ang = np.mod(np.arctan2(gy, gx), np.pi)
    bins = np.minimum((ang / (np.pi / 4)).astype(int), 3)
    e = np.bincount(bins.ravel(), weights=mag2.ravel(), minlength=4)
    tot = e.sum()
    return (e / tot if tot > 0 else np.full(4, 0.25)), np.sqrt(mag2)


def _moments(x: np.ndarray) -> np.ndarray:
    x = x.ravel()
    m = x.mean()
    c = x - m
    v = float(np.mean(c * c))
    if v <= 1e-20:
        return np.array([np.log(1e-20), 0.0, 3.0])
    s = float(np.mean(c ** 3)) / v ** 1.5
    k = float(np.mean(c ** 4)) / v ** 2
    return np.array([np.log(v), np.clip(s, -10, 10), np.clip(np.log(k), -5, 5)])


@dataclass
class TextureStatistics:
    groups: dict

    def vector(self) -> np.ndarray:
        return np.concatenate([np.ravel(v) for v in self.groups.values()])


def texture_statistics(image, n_levels: int = 4, radius: int = 3) -> TextureStatistics:
    """The statistics of an image (H, W) or (H, W, C), linear or display values alike."""
    img = np.asarray(image, np.float64)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or not np.all(np.isfinite(img)):
        raise InputError("texture statistics", "a finite image (H, W[, C])", f"shape {img.shape}")
    # every band must hold the (2r+1)² autocorrelation window: cap the levels for small images
    fit = int(np.floor(np.log2(max(1.0, min(img.shape[:2]) / (2 * radius + 2))))) + 1
    n_levels = max(1, min(n_levels, fit))
    if min(img.shape[:2]) < 2 * radius + 2:
        raise InputError("texture statistics", f"an image of at least {2 * radius + 2} pixels a side",
                         f"{img.shape[:2]}")
    C = img.shape[2]
    scale = float(np.abs(img).mean()) or 1.0
    x = img / scale  # statistics are invariant to an overall gain (exposure)
    if C > 1:
        kl = kl_fit(x)
        planes = kl.forward(x)
        cov = np.cov(x.reshape(-1, C).T)
        colour = np.concatenate([np.log(np.maximum(kl.eigenvalues, 1e-12)),
                                 (cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)) + 1e-20))[np.triu_indices(C, 1)]])
        m = np.maximum(np.abs(x.reshape(-1, C).mean(axis=0)), 1e-6)
        chroma = np.log(m / m.mean())   # mean colour, independent of the overall gain
    else:
        planes = x - x.mean()
        colour = np.zeros(0)
        chroma = np.zeros(0)
    marg, acs, ors, scs = [], [], [], []
    for c in range(min(C, 3)):
        pyr = laplacian_pyramid(planes[..., c], n_levels)
        prev_mag = None
        for k, band in enumerate(pyr.levels):
            marg.append(_moments(band))
            acs.append(_autocorr(band, radius))
            o, mag = _orientation(band)
            ors.append(o)
            if prev_mag is not None:
                up = np.kron(mag, np.ones((2, 2)))[: prev_mag.shape[0], : prev_mag.shape[1]]
                a, b = prev_mag - prev_mag.mean(), up - up.mean()
                den = np.sqrt(np.mean(a * a) * np.mean(b * b))
                scs.append(np.mean(a * b) / den if den > 0 else 0.0)
            prev_mag = mag
    return TextureStatistics({"marginal": np.array(marg), "colour": colour, "chroma": chroma, "autocorr": np.array(acs),
                              "orientation": np.array(ors), "scale_corr": np.array(scs)})


_GROUP_SCALES = {"marginal": 1.0, "colour": 1.0, "chroma": 0.1, "autocorr": 0.1, "orientation": 0.05, "scale_corr": 0.2}


def texture_distance(a, b, n_levels: int = 4, radius: int = 3) -> float:
    """Distance between the statistics of two textures (images or :class:`TextureStatistics`)."""
    sa = a if isinstance(a, TextureStatistics) else texture_statistics(a, n_levels, radius)
    sb = b if isinstance(b, TextureStatistics) else texture_statistics(b, n_levels, radius)
    num, den = 0.0, 0.0
    for g, w in GROUP_WEIGHTS.items():
        x, y = np.ravel(sa.groups[g]), np.ravel(sb.groups[g])
        if x.size == 0 or x.size != y.size:
            continue
        num += w * float(np.sqrt(np.mean((x - y) ** 2))) / _GROUP_SCALES[g]
        den += w
    return num / den if den else 0.0


def texture_similarity(a, b, **kw) -> float:
    """exp(−distance): 1 for identical statistics, towards 0 for unrelated textures."""
    return float(np.exp(-texture_distance(a, b, **kw)))


def autocovariance_check(field, reference, lags, rtol: float = 0.1, atol: float = 0.05) -> dict:
    """Compare the normalised autocorrelation of ``field`` with ``reference`` at ``lags`` (dy, dx).

    Returns {"lags", "field", "reference", "max_abs_error", "ok"}: ``ok`` when every lag agrees within
    ``atol + rtol·|reference|``.
    """
    def rho(x, dy, dx):
        x = np.asarray(x, np.float64)
        x = x - x.mean()
        v = float(np.mean(x * x))
        if v <= 1e-30:
            return 0.0
        H, W = x.shape
        a = x[max(0, dy):H + min(0, dy), max(0, dx):W + min(0, dx)]
        b = x[max(0, -dy):H + min(0, -dy), max(0, -dx):W + min(0, -dx)]
        return float(np.mean(a * b)) / v

    lags = np.asarray(lags, int).reshape(-1, 2)
    f = np.array([rho(field, int(dy), int(dx)) for dy, dx in lags])
    r = np.array([rho(reference, int(dy), int(dx)) for dy, dx in lags])
    err = np.abs(f - r)
    return {"lags": lags.tolist(), "field": f.round(4).tolist(), "reference": r.round(4).tolist(),
            "max_abs_error": float(err.max()) if err.size else 0.0,
            "ok": bool(np.all(err <= atol + rtol * np.abs(r)))}
