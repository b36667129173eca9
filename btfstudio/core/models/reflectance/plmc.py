"""PLM-C: clustered polynomial Lafortune model (thesis 8.2.4, Alg. 5, eqs 8.18–8.19).

Per reflectance field R_v:

1. **Subset** (Alg. 5): normalised 256-bin histograms of the images' 8-bit grey levels; start from the
   image lit from the pole (θ = 0) and add, ``n_subset − 1`` times, the image whose minimal
   Jeffrey divergence (eq. 8.17) to the images already chosen is maximal.
2. **K-means** over the pixels, with the (8-bit-encoded) pixel values of the subset images as
   features (the thesis clusters data features, not parameters), ``clusters`` = 256 by default.
   ``index_mode='channel'`` clusters each colour channel separately (the thesis's colour index
   image, 3 indices per pixel); ``'rgb'`` (default) clusters the RGB features jointly, one index
   per pixel shared by the channels: a third of the index storage, which is what makes ≥ 1/200
   reachable (the index alone bounds the ratio at L·3 / bytes-per-pixel).
3. **Cluster parameters**: one LM lobe per cluster and channel, fitted (same batched LM) to the
   cluster's mean ABRDF over all lights (K_v(c) of eq. 8.18).
4. **Mappings**: the PLM polynomial mappings refitted for the clustered LM images (Alg. 4), so
   the clustering error is partly absorbed by the histogram matching.

Tables and mappings are stored as float16 by default (``table_dtype``): they are O(1) numbers
(ρ ≤ peak value, |D·u| ≤ 1, Chebyshev coefficients) and float16 keeps 3 significant digits.
"""
from __future__ import annotations

import numpy as np

from ...errors import InputError
from .evaluate import codes8
from .lafortune import fit_samples, lafortune_eval
from .plm import fit_mappings_field

__all__ = ["jeffrey_divergence", "choose_subset", "kmeans", "cluster_field", "fit_plmc_field"]


def jeffrey_divergence(P, Q, eps: float = 1e-12) -> np.ndarray:
    """Eq. 8.17 between normalised histograms P (..., B) and Q (..., B) (broadcast)."""
    P = np.asarray(P, np.float64)
    Q = np.asarray(Q, np.float64)
    M = 0.5 * (P + Q)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(P > 0, P * np.log((P + eps) / (M + eps)), 0.0)
        b = np.where(Q > 0, Q * np.log((Q + eps) / (M + eps)), 0.0)
    return np.sum(a + b, axis=-1)


def choose_subset(field, lights_deg, n_subset: int = 10, white: float = 1.0) -> np.ndarray:
    """Alg. 5: indices of ``n_subset`` mutually most different images of a reflectance field (L, H, W, C)."""
    L = field.shape[0]
    n_subset = int(min(max(1, n_subset), L))
    grey = codes8(field, white).astype(np.float32).mean(axis=-1)
    H = np.stack([np.bincount(np.round(g).astype(np.int64).ravel(), minlength=256)[:256] for g in grey])
    H = H / np.maximum(H.sum(axis=1, keepdims=True), 1)
    first = int(np.argmin(np.asarray(lights_deg)[:, 0]))
    chosen = [first]
    dmin = jeffrey_divergence(H[first][None], H)
    for _ in range(n_subset - 1):
        dmin[chosen] = -1.0
        j = int(np.argmax(dmin))
        if dmin[j] < 0:
            break
        chosen.append(j)
        dmin = np.minimum(dmin, jeffrey_divergence(H[j][None], H))
    return np.array(chosen, np.int64)


def kmeans(features, k: int, *, seed: int = 0, max_iter: int = 30, sample: int | None = 20000):
    """K-means (k-means++ start, Lloyd iterations) with a seed; returns (labels (N,), centres (k, d)).

    ``sample``: the centres are learnt on at most this many points (seeded subset) and then every
    point is assigned (the random-sampling speed-up the thesis cites); None: all points.
    """
    from sklearn.cluster import KMeans
    X = np.asarray(features, np.float32)
    N = len(X)
    k = int(min(k, N))
    rng = np.random.default_rng(seed)
    Xs = X if (sample is None or N <= sample) else X[np.sort(rng.choice(N, sample, replace=False))]
    km = KMeans(n_clusters=k, n_init=1, max_iter=max_iter, random_state=int(seed) % (2 ** 31), tol=1e-4)
    km.fit(Xs)
    labels = km.predict(X)
    return labels.astype(np.int64), km.cluster_centers_


def _pca_reduce(X, d: int, seed: int = 0, sample: int = 8192):
    """Project rows of X (N, D) on their top-d principal axes (learnt on a seeded subset of rows)."""
    X = np.asarray(X, np.float32)
    d = int(min(d, X.shape[1]))
    rng = np.random.default_rng(seed)
    S = X if len(X) <= sample else X[np.sort(rng.choice(len(X), sample, replace=False))]
    mu = S.mean(axis=0, dtype=np.float64)
    Sc = S - mu
    G = Sc.T.astype(np.float64) @ Sc.astype(np.float64)  # (D, D) scatter: eigh is cheaper than an SVD
    _, vec = np.linalg.eigh(G)
    axes = vec[:, ::-1][:, :d].astype(np.float32)
    return (X - mu.astype(np.float32)) @ axes


def cluster_field(field, lights_deg, *, clusters: int = 256, n_subset: int = 10, index_mode: str = "rgb",
                  features: str = "subset", pca_dims: int = 24, seed: int = 0, white: float = 1.0,
                  kmeans_sample: int | None = 20000):
    """Cluster index of a reflectance field (L, H, W, C): (H, W) for 'rgb' or (H, W, C) for 'channel'.

    ``features='subset'``: the 8-bit values of the ``n_subset`` images of Alg. 5 (the thesis);
    ``'pca'``: the 8-bit values of all L images projected on their ``pca_dims`` principal axes
    (more information per dimension, same K-means cost).
    """
    if index_mode not in ("rgb", "channel"):
        raise InputError("index_mode", "'rgb' or 'channel'", repr(index_mode))
    if features not in ("subset", "pca"):
        raise InputError("features", "'subset' or 'pca'", repr(features))
    L, H, W, C = field.shape
    if features == "pca":
        sub = np.arange(L)
        codes = codes8(field, white).astype(np.float32)  # (L, H, W, C)
        if index_mode == "rgb":
            X = _pca_reduce(np.moveaxis(codes, 0, -1).reshape(H * W, C * L), pca_dims, seed)
            lab, _ = kmeans(X, clusters, seed=seed, sample=kmeans_sample)
            return lab.reshape(H, W), sub
        idx = np.empty((H, W, C), np.int64)
        for c in range(C):
            X = _pca_reduce(np.moveaxis(codes[..., c], 0, -1).reshape(H * W, L), pca_dims, seed)
            lab, _ = kmeans(X, clusters, seed=seed + c, sample=kmeans_sample)
            idx[..., c] = lab.reshape(H, W)
        return idx, sub
    sub = choose_subset(field, lights_deg, n_subset, white)
    feats = codes8(field[sub], white).astype(np.float32)  # (S, H, W, C)
    if index_mode == "rgb":
        X = np.moveaxis(feats, 0, -1).reshape(H * W, C * len(sub))
        lab, _ = kmeans(X, clusters, seed=seed, sample=kmeans_sample)
        return lab.reshape(H, W), sub
    idx = np.empty((H, W, C), np.int64)
    for c in range(C):
        X = np.moveaxis(feats[..., c], 0, -1).reshape(H * W, len(sub))
        lab, _ = kmeans(X, clusters, seed=seed + c, sample=kmeans_sample)
        idx[..., c] = lab.reshape(H, W)
    return idx, sub


def fit_plmc_field(field, lights_deg, *, clusters: int = 256, n_subset: int = 10, index_mode: str = "rgb",
                   features: str = "subset", pca_dims: int = 24, degree: int = 5, seed: int = 0,
                   white: float = 1.0, table_dtype: str = "float16", kmeans_sample: int | None = 20000,
                   mapping: str = "histogram", keep_identity: bool = True, **lm_options):
    """PLM-C of one reflectance field.

    Parameters
    ----------
    field : (L, H, W, C) linear images of one view.
    lights_deg : (L, 2) light directions (θ, φ) in degrees.
    clusters : number of clusters (per channel for 'channel').
    n_subset : images chosen by Alg. 5 for the features.
    index_mode : 'rgb' (one index per pixel) or 'channel' (one per pixel and channel, the thesis).
    features, pca_dims : clustering features (see :func:`cluster_field`).
    degree : polynomial degree of the mappings.
    table_dtype : dtype of the stored tables and mappings ('float16' or 'float32').
    mapping, keep_identity : see :func:`~.plm.fit_mappings_field`.
    **lm_options : passed to :func:`~.lafortune.fit_samples`.

    Returns
    -------
    index : uint8/uint16 (H, W) or (H, W, C); table : (M, C, 5); coef : (L, C, degree+1); subset : (S,)
    """
    F = np.nan_to_num(np.asarray(field, np.float32), nan=0.0)
    L, H, W, C = F.shape
    idx, sub = cluster_field(F, lights_deg, clusters=clusters, n_subset=n_subset, index_mode=index_mode,
                             features=features, pca_dims=pca_dims, seed=seed, white=white, kmeans_sample=kmeans_sample)
    M = int(idx.max()) + 1
    flat = np.moveaxis(F, 0, -1).reshape(H * W, C, L)  # (P, C, L)
    means = np.zeros((M, C, L))
    if idx.ndim == 2:
        lab = idx.ravel()
        cnt = np.bincount(lab, minlength=M).astype(np.float64)
        for c in range(C):
            for l in range(L):
                means[:, c, l] = np.bincount(lab, weights=flat[:, c, l], minlength=M)
        means /= np.maximum(cnt, 1)[:, None, None]
    else:
        for c in range(C):
            lab = idx[..., c].ravel()
            cnt = np.bincount(lab, minlength=M).astype(np.float64)
            for l in range(L):
                means[:, c, l] = np.bincount(lab, weights=flat[:, c, l], minlength=M) / np.maximum(cnt, 1)
    Y = means.reshape(M * C, L)
    chans = np.tile(np.arange(C), M)
    opts = dict(lm_options)
    opts.setdefault("init_sample", None)
    p, _, _, _ = fit_samples(Y, np.asarray(lights_deg, float), channels=chans, seed=seed, **opts)
    table = p.reshape(M, C, 5).astype(table_dtype)
    tab32 = table.astype(np.float32)
    if idx.ndim == 2:
        params = tab32[idx]
    else:
        params = np.stack([tab32[idx[..., c], c] for c in range(C)], axis=2)
    lm = lafortune_eval(params, np.asarray(lights_deg, float))
    coef = fit_mappings_field(lm, F, degree=degree, white=white, mapping=mapping,
                              keep_identity=keep_identity).astype(table_dtype)
    itype = np.uint8 if M <= 256 else np.uint16
    return idx.astype(itype), table, coef, sub
