"""Codecs of the same data as the reflectance models, to compare at equal stored bytes (issue "trade").

Each function takes the reflectance fields of a dataset and returns the reconstruction and the bytes its
codec would store; the trade sweep (:mod:`btfstudio.core.trade.stages.reflectance`) measures them beside LM,
PLM and PLM-C on the bytes–error axes.

* :func:`pca_views` — per-view PCA (thesis 2.5.3, :mod:`.pca`): ``k`` eigen-images per reflectance field,
  float32 (today's baseline).
* :func:`lab_pca_btf` — the BTF-CIELab idea (Guthe et al. 2009): the whole BTF in CIE L*a*b*, one PCA per
  colour channel over the per-pixel ABRDFs (all views and lights of a pixel are one vector), with more
  components for L* than for a* and b*; stored as float16 (per channel: k eigen-ABRDFs of V·L values, k
  weights per pixel, the mean ABRDF). Its size grows with H·W·k and V·L·k, so the compression at a given k
  grows with the number of views: a full bonn81 × bonn81 BTF compresses far more than a few views.
* :func:`vq_views` — per-view vector quantisation of the 8-bit ABRDFs (K-means, each pixel's L·3 codes
  replaced by its cluster's per-code median): an index per pixel (uint8, uint16 above 256 codewords) and the
  codebook of K × L × 3 8-bit codes. With the codebook counted this is a codec; without it, it is the "VQ
  floor" of docs/reflectance.md (:func:`~.evaluate.vq_floor_field`), a floor for any model with one such
  index per pixel.
* :func:`tiled_original` — the original itself, kept as one T × T tile of every image (8-bit) and repeated
  over the sample: what storing raw data costs at a given size (the thesis tiles its models, 8.3.1; the
  pixel-wise error of a repeated tile is what tiling costs where pixels must correspond).
"""
from __future__ import annotations

import numpy as np

from ...colour import lab_to_linear_rgb, linear_rgb_to_lab
from .evaluate import codes8
from .pca import pca_bytes, pca_field
from .plm import decode

__all__ = ["pca_views", "lab_pca_btf", "lab_pca_bytes", "vq_views", "vq_bytes", "tiled_original", "tile_bytes"]


def pca_views(fields, k: int, *, white: float = 1.0):
    """Per-view PCA with ``k`` components (float32 factors, as :mod:`.pca` stores them): (fields, bytes)."""
    out, nbytes = [], 0
    for f in fields:
        L, H, W, _ = f.shape
        out.append(pca_field(f, k, white))
        nbytes += pca_bytes(k, H, W, L)
    return out, int(nbytes)


def lab_pca_bytes(components, n_pixels: int, n_samples: int, itemsize: int = 2) -> int:
    """Bytes of :func:`lab_pca_btf`: per channel k·(pixels + samples) + the mean ABRDF."""
    return int(itemsize * sum(int(k) * (n_pixels + n_samples) + n_samples for k in components))


def lab_pca_btf(fields, components=(8, 2, 2), *, white: float = 1.0):
    """Whole-BTF PCA per CIE L*a*b* channel: (reconstructed fields, bytes).

    ``fields``: the V reflectance fields (L, H, W, 3) linear; ``components``: components of L*, a*, b*.
    The factors are rounded to float16 before the reconstruction, as they would be stored.
    """
    F = np.stack([np.clip(np.nan_to_num(np.asarray(f, np.float32), nan=0.0), 0.0, None) for f in fields])
    V, L, H, W, _ = F.shape
    lab = linear_rgb_to_lab(np.clip(F / np.float32(white), 0.0, 1.0))        # (V, L, H, W, 3)
    X = np.moveaxis(lab, (0, 1), (2, 3)).reshape(H * W, V * L, 3)            # pixels × samples × channel
    R = np.empty_like(X)
    for c, k in enumerate(components):
        Xc = X[..., c]
        mu = Xc.mean(axis=0)
        D = Xc - mu
        k = int(max(0, min(k, V * L, H * W)))
        if k:
            if D.shape[1] <= D.shape[0]:                    # the Gram matrix of the smaller side
                w, U = np.linalg.eigh(D.T @ D)              # samples × samples
                B = U[:, ::-1][:, :k]
            else:
                w, P = np.linalg.eigh(D @ D.T)              # pixels × pixels
                P = P[:, ::-1][:, :k]
                B = D.T @ P
                B /= np.maximum(np.linalg.norm(B, axis=0, keepdims=True), 1e-300)
            B = B.astype(np.float16).astype(np.float64)     # eigen-ABRDFs (samples, k), as stored
            Wt = (D @ B).astype(np.float16).astype(np.float64)              # weights per pixel (pixels, k)
            R[..., c] = mu.astype(np.float16) + Wt @ B.T
        else:
            R[..., c] = mu.astype(np.float16)
    rgb = lab_to_linear_rgb(R.reshape(H, W, V, L, 3)) * white
    rgb = np.moveaxis(rgb, (2, 3), (0, 1)).astype(np.float32)
    out = [np.clip(rgb[v], 0.0, None) for v in range(V)]
    return out, lab_pca_bytes(components, H * W, V * L)


def vq_bytes(clusters: int, n_pixels: int, n_lights: int) -> int:
    """Bytes of one view of :func:`vq_views`: index (1 or 2 bytes per pixel) + codebook (K · L · 3 bytes)."""
    return int(n_pixels * (1 if clusters <= 256 else 2) + clusters * n_lights * 3)


def vq_views(fields, clusters: int = 64, *, seed: int = 0, sample: int = 30000, max_iter: int = 50,
             white: float = 1.0):
    """Per-view vector quantisation of the 8-bit ABRDFs: (reconstructed fields, bytes)."""
    from sklearn.cluster import KMeans
    out, nbytes = [], 0
    for v, f in enumerate(fields):
        L, H, W, C = f.shape
        X = np.moveaxis(codes8(f, white).astype(np.float32), 0, -1).reshape(H * W, C * L)
        k = int(min(clusters, len(X)))
        rng = np.random.default_rng(seed + v)
        S = X if len(X) <= sample else X[np.sort(rng.choice(len(X), sample, replace=False))]
        km = KMeans(n_clusters=k, n_init=1, max_iter=max_iter, random_state=int(seed + v) % (2 ** 31)).fit(S)
        lab = km.predict(X)
        book = np.zeros((k, C * L), np.float32)
        for j in range(k):
            rows = X[lab == j]
            if len(rows):
                book[j] = np.median(rows, axis=0)
        rec = np.round(book[lab]).reshape(H, W, C, L)
        out.append(decode(np.moveaxis(rec, -1, 0) / 255.0, white).astype(np.float32))
        nbytes += vq_bytes(clusters, H * W, L)
    return out, int(nbytes)


def tile_bytes(tile: int, n_lights: int) -> int:
    """Bytes of one view of :func:`tiled_original`: a tile × tile 8-bit RGB crop of every image."""
    return int(tile * tile * 3 * n_lights)


def tiled_original(fields, tile: int = 16, *, white: float = 1.0):
    """Each view's images kept as their top-left ``tile`` × ``tile`` crop (8-bit) repeated over the sample."""
    out, nbytes = [], 0
    for f in fields:
        L, H, W, C = f.shape
        t = int(max(1, min(tile, H, W)))
        crop = codes8(f[:, :t, :t], white)
        rep = np.tile(crop, (1, -(-H // t), -(-W // t), 1))[:, :H, :W]
        out.append(decode(rep.astype(np.float32) / 255.0, white))
        nbytes += tile_bytes(t, L)
    return out, int(nbytes)
