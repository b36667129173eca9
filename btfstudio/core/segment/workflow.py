"""The segmentation step: features → clusters and both dimensionality estimates → :class:`Segmentation`
(:func:`segment`), for a whole dataset with the result stored (:func:`segment_dataset`, :func:`segment_path`).
"""
from __future__ import annotations

import time

import numpy as np

from ..errors import InputError
from ..progress import Progress, report
from ..options import resolve
from .clustering import choose_representatives, kmeans, pca_dimensionality, split_clustering
from .features import dataset_features
from .options import SegmentOptions
from .result import Segmentation, save_segmentation

_D = SegmentOptions()

__all__ = ["segment", "segment_dataset", "segment_features", "segment_path"]


def segment(features, shape, n_clusters=_D.clusters, *, patches=None, mean_lab=None, energy: float = _D.energy,
            eigen_power: float = _D.eigen_power, auto_method: str = _D.auto_method, k_min: int = _D.k_min,
            k_max: int = _D.k_max, max_size: int | None = _D.max_size, variance_fraction: float = _D.variance_fraction,
            seed: int = _D.seed, n_init: int = _D.n_init, max_iter: int = _D.max_iter,
            progress: Progress | None = None) -> Segmentation:
    """Cluster image features into BTF subspaces (thesis Alg. 3) and estimate D both ways.

    Parameters
    ----------
    features : float32 (V*L, F)
        Feature rows in (view, light) row-major order.
    shape : (V, L)
    n_clusters : 'auto' or int
        Number of clusters; 'auto' takes the D of ``auto_method``.
    patches : array (V*L, P), optional
        Raw window pixels for the PCA estimate (eq. 6.4); without them the PCA runs on the features.
    mean_lab : array (V*L, 3), optional
        Mean Lab of each image, kept for the statistics.
    energy, eigen_power
        Eq. 6.6 (see :func:`pca_dimensionality`).
    auto_method : 'split' or 'pca'
        Which estimate 'auto' uses (both are always computed and reported).
    k_min, k_max, max_size, variance_fraction
        Thresholds of the splitting estimate (see :func:`split_clustering`); ``k_max`` (20 in the
        thesis) also caps the PCA estimate used by 'auto'.
    seed, n_init, max_iter
        K-means settings; the same seed gives the same result.
    """
    X = np.asarray(features, np.float32)
    V, L = shape
    if X.shape[0] != V * L:
        raise InputError("features", f"{V * L} rows for {V} views × {L} lights", f"{X.shape[0]} rows")
    if auto_method not in ("split", "pca"):
        raise InputError("auto_method", "'split' or 'pca'", repr(auto_method))
    report(progress, 0, 3, "dimensionality (PCA)")
    D_pca, ev = pca_dimensionality(patches if patches is not None else X, energy, eigen_power=eigen_power)
    report(progress, 1, 3, "dimensionality (splitting)")
    lab_s, cen_s, hist = split_clustering(X, k_min=k_min, k_max=k_max, max_size=max_size,
                                          variance_fraction=variance_fraction, seed=seed, n_init=n_init,
                                          max_iter=max_iter)
    D_split = len(cen_s)
    report(progress, 2, 3, "clustering")
    if n_clusters == "auto" or n_clusters is None:
        if auto_method == "split":
            labels, centres = lab_s, cen_s
        else:
            labels, centres = kmeans(X, max(1, min(D_pca, k_max, len(X))), seed=seed, n_init=n_init,
                                     max_iter=max_iter)
        chosen = "auto-" + auto_method
    else:
        k = int(n_clusters)
        labels, centres = kmeans(X, k, seed=seed, n_init=n_init, max_iter=max_iter)
        chosen = "fixed"
    reps = choose_representatives(X, labels, centres)
    rep_vl = np.stack([reps // L, reps % L], axis=1).astype(np.int32)
    params = {"n_clusters": n_clusters if n_clusters in ("auto", None) else int(n_clusters),
              "chosen_by": chosen, "energy": energy, "eigen_power": eigen_power, "auto_method": auto_method,
              "k_min": k_min, "k_max": k_max, "max_size": max_size, "variance_fraction": variance_fraction,
              "seed": seed, "n_init": n_init, "max_iter": max_iter,
              "pca_on": "pixels" if patches is not None else "features"}
    report(progress, 3, 3, "done")
    return Segmentation(index=labels.reshape(V, L).astype(np.int32), representatives=rep_vl, features=X,
                        mean_lab=None if mean_lab is None else np.asarray(mean_lab, np.float32),
                        clusters_pca=int(D_pca), clusters_split=int(D_split), eigenvalues=ev[:256],
                        params=params, attrs={"split_history": hist})


def segment_dataset(ds, n_clusters=None, *, options: SegmentOptions | None = None, save: bool = True,
                    progress: Progress | None = None, **overrides):
    """Segment a dataset: features (streaming), dimensionality, K-means; optionally save the result.

    Parameters
    ----------
    ds : BTFDataset
        Opened with mode 'a' when ``save``.
    n_clusters : 'auto' or int, optional
        Overrides ``options.clusters``.
    options : SegmentOptions, optional
        Every setting (default ``SegmentOptions()``): features (``bins``, ``ranges``, ``window``, ``step``,
        ``scale``, ``pca_window``; see :func:`dataset_features`), ``cache`` (reuse or resume the features of
        an earlier pass with the same settings), ``mask`` ('dataset': the dataset's stored mask, if any;
        'none', a file or bool (H, W): the histograms count the pixels inside only, :mod:`btfstudio.core.masks`)
        and the settings of :func:`segment` (``energy``, ``k_max``, ``variance_fraction``, ``seed``, ...).
    save : bool
        Store a new version of the derived product ``segmentation``.
    **overrides
        Single options by name, over ``options``.

    Returns
    -------
    seg : Segmentation
    derived : Derived or None
    """
    o = resolve(SegmentOptions, options, **overrides)
    if n_clusters is not None:
        o = resolve(SegmentOptions, o, clusters=n_clusters)
    p_feat = progress.sub(0.0, 0.8) if progress is not None else None
    p_seg = progress.sub(0.8, 1.0) if progress is not None else None
    t0 = time.perf_counter()
    from ..masks import resolve_mask
    m, mask_source = resolve_mask(ds, o.mask)
    df = dataset_features(ds, bins=o.bins, ranges=o.ranges, window=o.window, step=o.step, scale=o.scale,
                          pca_window=o.pca_window, cache=o.cache, progress=p_feat, mask=m)
    return segment_features(ds, df, o, save=save, progress=p_seg, seconds_features=time.perf_counter() - t0,
                            mask_source=mask_source, mask_pixels=None if m is None else int(m.sum()))


def segment_features(ds, df, options: SegmentOptions | None = None, *, save: bool = True,
                     progress: Progress | None = None, seconds_features: float | None = None,
                     mask_source: str = "none", mask_pixels: int | None = None, **overrides):
    """Cluster the features ``df`` (:class:`~.features.DatasetFeatures`) of dataset ``ds`` (:func:`segment`)
    and store the result when ``save``: the second half of :func:`segment_dataset` (the batch's clustering
    task calls it on the features of its blocks). ``options`` (the clustering settings of
    :class:`SegmentOptions` matter here: ``clusters``, ``energy``, ``k_max``, ``seed``, ...) and
    ``overrides`` as :func:`segment_dataset`'s; ``mask_source`` and ``mask_pixels`` say which mask the
    features counted (see :func:`btfstudio.core.masks.resolve_mask`). Returns (Segmentation, Derived or None)."""
    o = resolve(SegmentOptions, options, **overrides)
    t1 = time.perf_counter()
    seg = segment(df.features, df.shape, o.clusters, patches=df.patches, mean_lab=df.mean_lab, progress=progress,
                  energy=o.energy, eigen_power=o.eigen_power, auto_method=o.auto_method, k_min=o.k_min,
                  k_max=o.k_max, max_size=o.max_size, variance_fraction=o.variance_fraction, seed=o.seed,
                  n_init=o.n_init, max_iter=o.max_iter)
    t2 = time.perf_counter()
    seg.params.update({"features": df.spec.as_dict(), "pca_window": o.pca_window, "mask": mask_source,
                       "mask_pixels": mask_pixels})
    seg.attrs.update({"seconds_features": round(df.seconds if seconds_features is None else seconds_features, 3),
                      "seconds_clustering": round(t2 - t1, 3),
                      "features_cached": bool(df.cached), "features_resumed_from_view": int(df.resumed_from),
                      "reviewed": False})
    derived = save_segmentation(ds, seg) if save else None
    return seg, derived


def segment_path(path, n_clusters=None, *, progress: Progress | None = None, **kw) -> int:
    """Open the dataset folder ``path`` for appending, segment it, store the result; returns the version.

    A background-job entry point (the GUI's dataset is open read-only); ``**kw`` go to
    :func:`segment_dataset`.
    """
    from ..store import open_dataset
    with open_dataset(path, "a") as ds:
        _, d = segment_dataset(ds, n_clusters, progress=progress, **kw)
    return int(d.version)
