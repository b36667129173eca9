"""Seeded white-noise textures for MRF synthesis, cached.

The thesis's fast implementation (7.5.1) drives the CAR recursion with a stored floating-point noise
texture for fixed image sizes, and the probabilistic BTF model synthesises all its subspace images from
one seed so that they stay registered (7.3.6). Both mean the same white noise is used again and again:
this module makes it once per (seed, shape) and keeps it in a small LRU cache bounded in bytes.

* :func:`white_noise`: N(0, 1) float32 samples on a (H, W[, d]) grid (numpy's ziggurat generator).
* :func:`white_spectrum`: the rfft2 of N(0, 1) white noise on (H, W), drawn directly in the frequency
  domain as complex64 Gaussians (E|Z|² = H·W). ``irfft2`` keeps only the real part of the kx = 0 and
  kx = W/2 columns after the inverse transform along y, so those two columns are scaled by √2; the
  resulting real field then has exactly the covariance of filtered white noise.

Arrays returned are read-only views of the cache.
"""
from __future__ import annotations

import numpy as np

from ...lru import ArrayLRU

CACHE_BYTES = 256 * 2**20
_cache = ArrayLRU(CACHE_BYTES)


def clear() -> None:
    _cache.clear()


def white_noise(seed: int, shape) -> np.ndarray:
    """Read-only N(0, 1) float32 noise of ``shape`` for ``seed`` (same seed and shape, same array)."""
    shape = tuple(int(s) for s in shape)
    return _cache.get(("n", int(seed), shape),
                lambda: np.random.default_rng(int(seed)).standard_normal(shape, dtype=np.float32))


def white_spectrum(seed: int, shape) -> np.ndarray:
    """Read-only complex64 (H, W//2+1) spectrum of N(0, 1) white noise on (H, W) (see module docstring)."""
    H, W = (int(s) for s in shape)

    def make():
        rng = np.random.default_rng(int(seed))
        n = W // 2 + 1
        z = np.empty((H, n), np.complex64)
        scale = np.float32(np.sqrt(H * W / 2.0))
        z.real = rng.standard_normal((H, n), dtype=np.float32) * scale
        z.imag = rng.standard_normal((H, n), dtype=np.float32) * scale
        z[:, 0] *= np.float32(np.sqrt(2.0))
        if W % 2 == 0:
            z[:, -1] *= np.float32(np.sqrt(2.0))
        return z
    return _cache.get(("s", int(seed), (H, W)), make)
