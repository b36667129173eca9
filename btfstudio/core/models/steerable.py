"""Complex steerable pyramid in the frequency domain (Simoncelli & Freeman; as Portilla & Simoncelli use it).

The texture similarity (:mod:`btfstudio.core.models.texsim`) needs oriented, analytic band-pass
coefficients: their magnitudes say where the energy of each orientation and scale is (edges, ridges,
threads), their phases how the scales line up (a ridge is a ridge at every scale). The thesis set the
steerable pyramid aside for *synthesis* as too slow (7.3.4); for *measuring* a 128² texture it costs a
few FFTs.

Construction (periodic, on the FFT grid; frequencies in units of the Nyquist frequency, radius r):

* at each scale the band-pass window is H(r) = cos(π/2 · log2(1/r)) on ½ ≤ r ≤ 1 (1 above, 0 below), the
  low-pass L(r) = √(1 − H²); the low-pass spectrum is cropped to its central half (down-sampling by 2)
  for the next scale;
* orientation k of K has the one-sided angular window A_k(θ) = cos(θ − πk/K)^(K−1) for |θ − πk/K| < π/2,
  0 on the other half-plane, so that each band is analytic (complex): real part the steerable band,
  magnitude its local energy, angle its local phase.

Orientation angles follow the design's sample frame: θ counter-clockwise from +x (columns) with +y up;
band k responds to structure whose *gradient* points along θ_k (stripes running at θ_k + 90°).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["SteerablePyramid", "steerable_pyramid", "upsample_complex"]


@dataclass
class SteerablePyramid:
    """``bands[s][k]``: complex band of scale s (finest 0, size halved per scale) and orientation k;
    ``lowpass``: the real residual low-pass image; ``orientations``: θ_k in radians."""

    bands: list
    lowpass: np.ndarray
    orientations: np.ndarray

    @property
    def n_scales(self) -> int:
        return len(self.bands)

    @property
    def n_orientations(self) -> int:
        return len(self.orientations)


def _grid(shape):
    H, W = shape
    fy = np.fft.fftfreq(H)[:, None] * 2.0         # Nyquist = 1
    fx = np.fft.fftfreq(W)[None, :] * 2.0
    r = np.sqrt(fx * fx + fy * fy)
    theta = np.arctan2(-fy, fx)                   # +y up = decreasing row
    return r, theta


def _crop_half(F):
    """The central half of a (non-shifted) spectrum: the spectrum of the image down-sampled by 2."""
    H, W = F.shape
    h, w = H // 2, W // 2
    ys = np.r_[0:(h + 1) // 2, H - h // 2:H]
    xs = np.r_[0:(w + 1) // 2, W - w // 2:W]
    return F[np.ix_(ys, xs)] / 4.0


def steerable_pyramid(image, n_scales: int = 4, n_orientations: int = 4) -> SteerablePyramid:
    """The complex steerable pyramid of a 2D image whose sides are divisible by 2^n_scales."""
    x = np.asarray(image, np.float64)
    if x.ndim != 2:
        raise InputError("steerable pyramid", "a 2D image", f"shape {x.shape}")
    f = 2 ** n_scales
    if x.shape[0] % f or x.shape[1] % f or min(x.shape) < 2 * f:
        raise InputError("steerable pyramid", f"sides divisible by {f} and at least {2 * f}", f"{x.shape}")
    K = int(n_orientations)
    th_k = np.pi * np.arange(K) / K
    F = np.fft.fft2(x)
    bands = []
    for _ in range(n_scales):
        r, theta = _grid(F.shape)
        with np.errstate(divide="ignore"):
            lr = np.log2(np.maximum(r, 1e-12))
        hi = np.where(r >= 1.0, 1.0, np.where(r <= 0.5, 0.0, np.cos(0.5 * np.pi * np.clip(-lr, 0, 1))))
        lo = np.sqrt(np.maximum(0.0, 1.0 - hi * hi))
        scale_bands = []
        for tk in th_k:
            d = np.angle(np.exp(1j * (theta - tk)))      # in (−π, π]
            a = np.where(np.abs(d) < np.pi / 2, np.cos(d) ** (K - 1), 0.0)
            scale_bands.append(np.fft.ifft2(F * hi * a * 2.0))
        bands.append(scale_bands)
        F = _crop_half(F * lo)
    return SteerablePyramid(bands, np.real(np.fft.ifft2(F)), th_k)


def upsample_complex(band, shape) -> np.ndarray:
    """A band brought to twice its size (``shape``) by zero-padding its spectrum (band-limited interpolation)."""
    b = np.asarray(band)
    H, W = shape
    h, w = b.shape
    F = np.fft.fft2(b)
    out = np.zeros((H, W), complex)
    ys = np.r_[0:(h + 1) // 2, h - h // 2:h]
    yd = np.r_[0:(h + 1) // 2, H - h // 2:H]
    xs = np.r_[0:(w + 1) // 2, w - w // 2:w]
    xd = np.r_[0:(w + 1) // 2, W - w // 2:W]
    out[np.ix_(yd, xd)] = F[np.ix_(ys, xs)]
    return np.fft.ifft2(out) * (H * W) / (h * w)
