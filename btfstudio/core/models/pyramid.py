"""Spatial and spectral factorisation for the MRF models (thesis 7.3.3, 7.3.4).

* Gaussian–Laplacian pyramid with the 5-tap generating kernel ŵ = (¼−α/2, ¼, α, ¼, ¼−α/2), α = 0.4
  (separable, normalised, symmetric, equal contribution), reduction factor 2 (eqs 7.4–7.6). The
  pyramid is exactly invertible: the Laplacian levels are defined as the differences that the collapse
  adds back, so ``collapse(laplacian_pyramid(x))`` returns ``x`` up to float rounding (tested).
  Boundaries are periodic (``wrap``), which matches toroidal synthesis.
* Karhunen–Loève colour decorrelation (eqs 7.1–7.3, 7.32): T has the eigenvectors of the centred
  second-moment matrix as rows; the transform is orthonormal, so its inverse is Tᵀ.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np
from scipy import ndimage

from ..errors import InputError


def generating_kernel(alpha: float = 0.4) -> np.ndarray:
    """The 5-tap kernel of eq. 7.5 for reduction factor 2 (Burt–Adelson)."""
    if not 0.0 < alpha < 0.5 + 1e-12:
        raise InputError("pyramid kernel", "0 < α ≤ 0.5", f"α = {alpha}")
    return np.array([0.25 - alpha / 2, 0.25, alpha, 0.25, 0.25 - alpha / 2])


def _blur(img: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Separable periodic filtering (OpenCV on a wrap-padded copy; float64)."""
    img = np.ascontiguousarray(img, np.float64)
    r = len(w) // 2
    if img.ndim == 3 and img.shape[2] > 4:
        return np.stack([_blur(img[..., c], w) for c in range(img.shape[2])], axis=-1)
    if min(img.shape[:2]) <= r:
        out = ndimage.correlate1d(img, w, axis=0, mode="wrap")
        return ndimage.correlate1d(out, w, axis=1, mode="wrap")
    pad = np.pad(img, ((r, r), (r, r)) + ((0, 0),) * (img.ndim - 2), mode="wrap")
    out = cv2.sepFilter2D(pad, cv2.CV_64F, w, w, borderType=cv2.BORDER_CONSTANT)
    out = out[r:-r, r:-r]
    return out.reshape(img.shape)


def reduce(img: np.ndarray, alpha: float = 0.4) -> np.ndarray:
    """One Gaussian pyramid step (eq. 7.4): blur, then keep every second pixel."""
    return _blur(np.asarray(img, np.float64), generating_kernel(alpha))[::2, ::2]


def expand(img: np.ndarray, shape: tuple[int, int], alpha: float = 0.4) -> np.ndarray:
    """Up-sample by 2 to ``shape``, the ↑ of eq. 7.6: zero insertion on the periodic grid of ``shape``
    followed by the kernel 2ŵ per axis, computed polyphase (only the non-zero taps; numba)."""
    img = np.asarray(img)
    if img.dtype != np.float32:
        img = img.astype(np.float64)
    w2 = (2.0 * generating_kernel(alpha)).astype(img.dtype)
    H, W = int(shape[0]), int(shape[1])
    src = img[: (H + 1) // 2, : (W + 1) // 2]
    if src.ndim == 2:
        return _expand2d(np.ascontiguousarray(src), H, W, w2)
    return np.stack([_expand2d(np.ascontiguousarray(src[..., c]), H, W, w2) for c in range(src.shape[2])], -1)


@numba.njit(cache=True, nogil=True)
def _kl_inverse(x, T, mean):
    n, C = x.shape
    out = np.empty((n, C), x.dtype)
    for p in range(n):
        for j in range(C):
            acc = mean[j]
            for i in range(C):
                acc += T[i, j] * x[p, i]
            out[p, j] = acc
    return out


@numba.njit(cache=True, nogil=True)
def _expand2d(x, H, W, w):
    h, wd = x.shape
    tmp = np.zeros((H, wd), x.dtype)
    for y in range(H):
        for t in range(-2, 3):
            idx = (y + t) % H
            if idx % 2 == 0 and idx // 2 < h:
                wt = w[t + 2]
                r = idx // 2
                for c in range(wd):
                    tmp[y, c] += wt * x[r, c]
    out = np.zeros((H, W), x.dtype)
    for y in range(H):
        for xo in range(W):
            acc = 0.0
            for t in range(-2, 3):
                idx = (xo + t) % W
                if idx % 2 == 0 and idx // 2 < wd:
                    acc += w[t + 2] * tmp[y, idx // 2]
            out[y, xo] = acc
    return out


@dataclass
class Pyramid:
    """Laplacian levels (finest first) and the coarsest Gaussian level."""

    levels: list
    alpha: float = 0.4

    @property
    def n_levels(self) -> int:
        return len(self.levels)


def laplacian_pyramid(img, n_levels: int = 3, alpha: float = 0.4) -> Pyramid:
    """Decompose ``img`` (H, W[, C]) into ``n_levels`` planes: n_levels−1 Laplacian band-pass planes
    and the low-pass Gaussian top (the "Gaussian–Laplacian pyramid" of fig. 7.5)."""
    g = np.asarray(img, np.float64)
    if n_levels < 1:
        raise InputError("pyramid", "at least one level", str(n_levels))
    if min(g.shape[:2]) < 2 ** (n_levels - 1) * 2:
        raise InputError("pyramid", f"an image of at least {2 ** n_levels} pixels a side for {n_levels} levels",
                         f"{g.shape[:2]}")
    levels = []
    for _ in range(n_levels - 1):
        small = reduce(g, alpha)
        levels.append(g - expand(small, g.shape, alpha))
        g = small
    levels.append(g)
    return Pyramid(levels, alpha)


def collapse(pyr: Pyramid) -> np.ndarray:
    """Invert :func:`laplacian_pyramid`."""
    g = pyr.levels[-1]
    for lap in reversed(pyr.levels[:-1]):
        g = lap + expand(g, lap.shape, pyr.alpha)
    return g


def level_shapes(shape: tuple[int, int], n_levels: int) -> list[tuple[int, int]]:
    """Sizes of the pyramid planes for an output of ``shape``."""
    out = [tuple(shape[:2])]
    for _ in range(n_levels - 1):
        h, w = out[-1]
        out.append(((h + 1) // 2, (w + 1) // 2))
    return out


@dataclass
class KLTransform:
    """Orthonormal colour decorrelation: ȳ = T (y − mean)."""

    mean: np.ndarray      # (C,)
    T: np.ndarray         # (C, C), rows are eigenvectors, by decreasing eigenvalue
    eigenvalues: np.ndarray

    def forward(self, img) -> np.ndarray:
        img = np.asarray(img, np.float64)
        C = img.shape[-1]
        return ((img.reshape(-1, C) - self.mean) @ self.T.T).reshape(img.shape)

    def inverse(self, planes) -> np.ndarray:
        planes = np.asarray(planes)
        dt = np.float32 if planes.dtype == np.float32 else np.float64
        planes = np.ascontiguousarray(planes, dt)
        C = planes.shape[-1]
        flat = _kl_inverse(planes.reshape(-1, C), np.ascontiguousarray(self.T, dt), np.ascontiguousarray(self.mean, dt))
        return flat.reshape(planes.shape)


def kl_fit(img) -> KLTransform:
    """Estimate the K-L transform of a multispectral image (H, W, C) (eq. 7.1)."""
    img = np.asarray(img, np.float64)
    if img.ndim != 3:
        raise InputError("K-L transform", "a multispectral image (H, W, C)", f"shape {img.shape}")
    x = img.reshape(-1, img.shape[2])
    mean = x.mean(axis=0)
    xc = x - mean
    phi = xc.T @ xc / max(1, len(xc))
    evals, evecs = np.linalg.eigh(phi)
    order = np.argsort(evals)[::-1]
    T = evecs[:, order].T
    # a deterministic sign: the largest component of each eigenvector is positive
    sign = np.sign(T[np.arange(len(T)), np.argmax(np.abs(T), axis=1)])
    sign[sign == 0] = 1
    return KLTransform(mean, T * sign[:, None], evals[order])
