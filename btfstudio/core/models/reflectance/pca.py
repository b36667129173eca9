"""Per-view PCA baseline (thesis 2.5.3, Sattler et al.): eigen-images of each reflectance field.

R_v(r, i) ≈ mean_v(r) + Σ_k α_{v,k}(i) E_{v,k}(r) (eq. 2.22 with the mean image kept apart). The
images of a reflectance field are the data vectors, factorised by SVD (through the L × L Gram
matrix). The factorisation is done on 8-bit-encoded values (the domain of the MAE, which favours
the baseline), stored as float32: per view (k + 1)·H·W·3 + k·L numbers.
"""
from __future__ import annotations

import numpy as np

from .plm import decode, encode

__all__ = ["pca_bytes", "components_for_bytes", "pca_field"]


def pca_bytes(k: int, height: int, width: int, n_lights: int, itemsize: int = 4) -> int:
    """Storage of one view's PCA with k components."""
    return int(itemsize * ((k + 1) * height * width * 3 + k * n_lights))


def components_for_bytes(budget: float, height: int, width: int, n_lights: int, itemsize: int = 4) -> int:
    """The most components whose storage per view fits ``budget`` bytes (0 when not even one fits)."""
    k = int((budget / itemsize - height * width * 3) // (height * width * 3 + n_lights))
    return max(0, min(k, n_lights))


def pca_field(field, k: int, white: float = 1.0) -> np.ndarray:
    """Reconstruction (L, H, W, C) linear of a reflectance field (L, H, W, C) from k components."""
    F = np.nan_to_num(np.asarray(field, np.float32), nan=0.0)
    L = F.shape[0]
    X = encode(F, white).reshape(L, -1).astype(np.float64)
    mu = X.mean(axis=0)
    Xc = X - mu
    k = int(max(0, min(k, L)))
    if k:
        G = Xc @ Xc.T
        w, U = np.linalg.eigh(G)
        U = U[:, ::-1][:, :k]
        coef_basis = U.T @ Xc          # (k, P): unnormalised eigen-images
        R = mu + U @ coef_basis
    else:
        R = np.broadcast_to(mu, X.shape)
    return decode(np.clip(R, 0, 1).reshape(F.shape).astype(np.float32), white)
