"""Evaluation of reflectance models: MAE (thesis eqs 8.14, 8.15), storage size and compression ratio.

MAE. Both the original and the model image are encoded as 8-bit sRGB (``round(255·srgb(v/white))``,
as the thesis measures its 8-bit Bonn images), and eq. 8.14 is evaluated averaged over the spectral
channels too (Table 8.1 reports "the average of E_v for all reflectance fields and spectral
channels"): MAE = mean over pixels and channels of |Y − Ŷ| / 255. Eq. 8.15 averages over the
images of a reflectance field, and the dataset figure averages over the reflectance fields.

Storage. The size on disk of a stored model is the sum of its files' sizes; the raw size is the
8-bit size Bonn distributes, views × lights × H × W × 3 bytes, at the same resolution; the
compression ratio is raw / model.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .plm import encode

__all__ = ["codes8", "mae_image", "mae_images", "mae_field", "mapping_bound_images", "vq_floor_field", "disk_bytes",
           "raw_bytes", "compression_ratio"]


def codes8(v, white: float = 1.0) -> np.ndarray:
    """8-bit sRGB codes (uint8) of linear values (NaN counts as 0)."""
    return np.round(encode(np.nan_to_num(np.asarray(v, np.float32), nan=0.0), white) * 255.0).astype(np.uint8)


def mae_image(original, model, white: float = 1.0) -> float:
    """Eq. 8.14 (averaged over channels) of one image (H, W, C) linear."""
    a = codes8(original, white).astype(np.int16)
    b = codes8(model, white).astype(np.int16)
    return float(np.mean(np.abs(a - b)) / 255.0)


def mae_images(original, model, white: float = 1.0) -> np.ndarray:
    """Eq. 8.14 for a stack of images (..., H, W, C) -> (...)."""
    a = codes8(original, white).astype(np.int16)
    b = codes8(model, white).astype(np.int16)
    return np.mean(np.abs(a - b), axis=(-3, -2, -1)) / 255.0


def mae_field(original_field, model_field, white: float = 1.0) -> float:
    """Eq. 8.15: mean of eq. 8.14 over the images (L, H, W, C) of a reflectance field."""
    return float(np.mean(mae_images(original_field, model_field, white)))


def mapping_bound_images(original, estimate, white: float = 1.0) -> np.ndarray:
    """The lowest eq.-8.14 MAE that *any* per-image, per-channel mapping of the estimate's 8-bit levels
    can reach: for a stack of images (L, H, W, C) -> (L,).

    PLM (eq. 8.12) replaces every 8-bit level ``a`` of an LM image by one value ``M(a)``, the same for
    all the pixels at that level. Whatever ``M`` is (polynomial or not, fitted by histogram matching or
    by regression), the pixels at level ``a`` keep their spread of original levels, and the MAE-optimal
    value for them is their median. This function evaluates that optimum from the joint histogram of
    (estimate level, original level) of each image and channel. It is the floor of every mapping of
    the estimate's 8-bit levels (Alg. 4's domain), so a measured PLM figure can be read against what
    its class can do on these lobes. It is not a strict floor for our polynomials: they are evaluated
    on the continuous encoded value, and where a mapping is steeper than 1 it splits an 8-bit level
    between two outputs; on small images PLM can end slightly below it.
    """
    a = codes8(original, white).astype(np.int64)
    b = codes8(estimate, white).astype(np.int64)
    L, H, W, C = a.shape
    out = np.empty(L)
    lev = np.arange(256)
    for i in range(L):
        tot = 0
        for c in range(C):
            h = np.bincount((b[i, ..., c] * 256 + a[i, ..., c]).ravel(), minlength=65536).reshape(256, 256)
            n = h.sum(axis=1)  # pixels per estimate level
            cum = np.cumsum(h, axis=1)
            med = np.argmax(cum * 2 >= n[:, None], axis=1)  # the (lower) median original level per row
            tot += int(np.sum(h * np.abs(lev[None, :] - med[:, None])))
        out[i] = tot / (H * W * C * 255.0)
    return out


def vq_floor_field(field, clusters: int = 256, *, seed: int = 0, sample: int = 30000, max_iter: int = 50,
                   white: float = 1.0) -> float:
    """Eq. 8.15 of a reflectance field (L, H, W, C) vector-quantised with ``clusters`` codewords.

    Every pixel's ABRDF (its L × C 8-bit codes) is replaced by the per-code median of its K-means
    cluster (centres learnt on ``sample`` seeded pixels, then every pixel assigned). This is what a
    model that stores one index of ``clusters`` levels per pixel could reach if it stored each
    cluster's whole ABRDF: PLM-C stores much less per cluster (an LM lobe and shared mappings), so
    this error is, up to K-means being a local optimum, a floor for it at that index size.
    """
    from sklearn.cluster import KMeans
    F = np.asarray(field)
    L, H, W, C = F.shape
    X = np.moveaxis(codes8(F, white).astype(np.float32), 0, -1).reshape(H * W, C * L)
    k = int(min(clusters, len(X)))
    rng = np.random.default_rng(seed)
    S = X if len(X) <= sample else X[np.sort(rng.choice(len(X), sample, replace=False))]
    km = KMeans(n_clusters=k, n_init=1, max_iter=max_iter, random_state=int(seed) % (2 ** 31)).fit(S)
    lab = km.predict(X)
    order = np.argsort(lab, kind="stable")
    bounds = np.searchsorted(lab[order], np.arange(k + 1))
    err = 0.0
    for j in range(k):
        rows = X[order[bounds[j]:bounds[j + 1]]]
        if len(rows):
            err += float(np.abs(rows - np.median(rows, axis=0)).sum())
    return err / (X.size * 255.0)


def disk_bytes(path) -> int:
    """Total size of the files under ``path`` (a file or folder)."""
    p = Path(path)
    if p.is_file():
        return p.stat().st_size
    total = 0
    for root, _dirs, files in os.walk(p):
        for f in files:
            total += os.path.getsize(os.path.join(root, f))
    return total


def raw_bytes(n_views: int, n_lights: int, height: int, width: int) -> int:
    """The raw 8-bit size views × lights × H × W × 3 bytes."""
    return int(n_views) * int(n_lights) * int(height) * int(width) * 3


def compression_ratio(model_bytes: int, n_views: int, n_lights: int, height: int, width: int) -> float:
    return raw_bytes(n_views, n_lights, height, width) / max(int(model_bytes), 1)
