"""Resolution-independent procedural building blocks (periodic on the unit sample square).

Every field here is a function of the continuous sample position, (x, y) ∈ [0, 1)² with +x along
the image columns and +y up (decreasing rows), evaluated at pixel centres; so the same call at 64²
and at 512² gives the same surface at another sampling. All fields are periodic with period 1,
which makes the sample tileable and lets the renderer wrap its ray marches around the edges.

* :func:`spectral_noise`: Gaussian random field with a power-law spectrum. Its Fourier coefficients
  are drawn once per (seed, key) on a fixed frequency grid (|k| < ``MAX_FREQ`` cycles per sample
  width), independent of the output size; a size N keeps the frequencies below N/2 (band-limited
  resampling, no aliasing).
* :func:`voronoi`: distances to the nearest and second-nearest of a fixed set of seed points
  (periodic), and the index of the nearest; cell patterns (leather grain, plaster pits).
* :func:`grid`: pixel-centre coordinates, optionally supersampled, and :func:`box_down` to
  average supersampled analytic fields back to pixels (anti-aliasing).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["MAX_FREQ", "grid", "box_down", "spectral_noise", "voronoi", "smoothstep", "rng_for"]

#: highest spatial frequency (cycles per sample width) any spectral field contains
MAX_FREQ = 256


def rng_for(seed: int, key: int) -> np.random.Generator:
    """A generator determined by (seed, key): independent streams for the layers of a material."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(key) & 0xFFFFFFFF])


def grid(size: int, supersample: int = 1):
    """(x, y) pixel-centre coordinates of a size×size image at ``supersample``² samples per pixel.

    Returns arrays of shape (size·s, size·s); row 0 is the top of the sample (y near 1).
    """
    n = int(size) * int(supersample)
    c = (np.arange(n, dtype=np.float64) + 0.5) / n
    x = np.broadcast_to(c[None, :], (n, n))
    y = np.broadcast_to(1.0 - c[:, None], (n, n))
    return x, y


def box_down(a, supersample: int):
    """Average ``supersample``×``supersample`` blocks of the first two axes."""
    s = int(supersample)
    if s == 1:
        return np.asarray(a)
    a = np.asarray(a)
    h, w = a.shape[0] // s, a.shape[1] // s
    return a.reshape((h, s, w, s) + a.shape[2:]).mean(axis=(1, 3))


def smoothstep(e0, e1, x):
    t = np.clip((np.asarray(x, np.float64) - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


_COEFF_CACHE: dict = {}


def _coefficients(seed: int, key: int) -> np.ndarray:
    k = (int(seed), int(key))
    c = _COEFF_CACHE.get(k)
    if c is None:
        rng = rng_for(seed, key)
        n = 2 * MAX_FREQ
        c = (rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))).astype(np.complex128)
        if len(_COEFF_CACHE) > 64:
            _COEFF_CACHE.clear()
        _COEFF_CACHE[k] = c
    return c


def spectral_noise(size: int, seed: int, key: int, *, beta: float = 2.0, f_min: float = 1.0,
                   f_max: float = 64.0, stretch=(1.0, 1.0)) -> np.ndarray:
    """Periodic Gaussian noise with power spectrum ∝ |k|^-β between f_min and f_max.

    Parameters
    ----------
    size : output size N (pixels per sample width).
    seed, key : the material seed and a layer key (independent fields for different keys).
    beta : spectral slope of the power spectrum, P(k) ∝ |k|^-β (2: smooth fBm, 0: white).
    f_min, f_max : band in cycles per sample width (soft edges).
    stretch : (sx, sy) the spectrum is evaluated at |(kx·sx, ky·sy)|: sx > 1 suppresses x
        frequencies, so features are stretched along x (wood grain, fibres).

    Returns
    -------
    (N, N) float64 with zero mean and unit standard deviation over the *full* band (so the
    amplitude does not depend on N; a small N just lacks the finest detail).
    """
    n = int(size)
    K = MAX_FREQ
    c = _coefficients(seed, key)
    kk = np.fft.fftfreq(2 * K, d=1.0 / (2 * K))  # integer frequencies in [-K, K)
    kx = kk[None, :] * float(stretch[0])
    ky = kk[:, None] * float(stretch[1])
    r = np.hypot(kx, ky)
    with np.errstate(divide="ignore"):
        amp = np.where(r > 0, r, 1.0) ** (-beta / 2.0)
    amp = amp * _soft_band(r, f_min, f_max)
    amp[0, 0] = 0.0
    total = np.sqrt(np.sum(amp ** 2))  # Re(c·e^{iθ}) has unit variance per frequency
    keep = min(n // 2, K)
    sel = np.abs(kk) < keep
    idx = np.nonzero(sel)[0]
    sub = (c * amp)[np.ix_(idx, idx)]
    kf = kk[idx]
    # place into an N×N spectrum; rows index the downward row coordinate v = (i + 0.5) / N
    spec = np.zeros((n, n), np.complex128)
    ri = np.mod(kf.astype(int), n)
    # half-pixel shift: sample at pixel centres
    shift = np.exp(1j * np.pi * kf / n)
    spec[np.ix_(ri, ri)] = sub * shift[:, None] * shift[None, :]
    field = np.fft.ifft2(spec).real * (n * n)
    return field / total if total > 0 else field


def _soft_band(r, f_min, f_max):
    lo = smoothstep(0.5 * f_min, f_min, r) if f_min > 0 else np.ones_like(r)
    hi = 1.0 - smoothstep(f_max, 1.5 * f_max, r)
    return lo * hi


def voronoi(size: int, seed: int, key: int, n_cells: int, *, supersample: int = 1, jitter: float = 1.0):
    """Periodic Voronoi distances of ``n_cells`` seed points (jittered grid when jitter < 1).

    Returns
    -------
    f1, f2 : (N·s, N·s) distances (sample widths) to the nearest and second-nearest seed.
    cell : (N·s, N·s) int index of the nearest seed.
    cell_values : (n_cells,) uniform random numbers, one per cell (for per-cell colour or height).
    """
    rng = rng_for(seed, key)
    m = int(np.ceil(np.sqrt(n_cells)))
    g = (np.stack(np.meshgrid(np.arange(m), np.arange(m)), -1).reshape(-1, 2) + 0.5) / m
    pts = g + (rng.random((m * m, 2)) - 0.5) * jitter / m
    pts = np.mod(pts[: int(n_cells)], 1.0)
    vals = rng.random(len(pts))
    tree = cKDTree(pts, boxsize=1.0)
    x, y = grid(size, supersample)
    q = np.stack([x.ravel(), y.ravel()], -1)
    d, i = tree.query(q, k=2)
    shp = x.shape
    return d[:, 0].reshape(shp), d[:, 1].reshape(shp), i[:, 0].reshape(shp), vals
