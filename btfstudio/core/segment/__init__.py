"""BTF segmentation into subspaces (thesis chapter 6 and section 7.1).

The V × L images of a BTF are described by their cumulative histograms in CIE Lab (D65), one per
channel (eqs. 6.1, 6.2: 3 × 256 = 768 values by default), and clustered with K-means (Alg. 3). Each
cluster (a *subspace*) is represented by the image nearest its centre, and the *cluster index* maps
every (view, light) pair to its subspace (fig. 6.2). The number of clusters, the BTF dimensionality D,
is estimated two ways (section 6.2), and both are reported:

* **PCA energy** (6.2.1, eq. 6.6): the smallest D whose leading eigenvalues of the raw-pixel
  covariance of a window cut from every image hold the fraction F (0.9) of the total;
* **splitting** (6.2): start from ``k_min`` clusters and split the cluster of largest inner
  variance J_k (eq. 6.3) until every cluster holds at most ``max_size`` images or every J_k is at most
  ``variance_fraction`` × J of the unsplit data (or ``k_max`` is reached; the thesis caps D at 20).

Features are computed streaming, one reflectance field at a time, by a Numba kernel that converts to
Lab with a table for the cube root (error < 1e-5 in f, far below one histogram bin) and bins in the
same pass. :func:`lab_cumulative_histograms_reference` is the plain numpy definition the kernel is
tested against.

The result is stored as the versioned derived product ``segmentation`` (arrays ``index``,
``representatives``, ``centres``, ``features``, ``mean_lab``, per-cluster statistics). Analysts
correct it with :class:`SegmentationReview` (reassign, merge, split, choose representatives, undo,
redo, note); saving a review creates a new version that records the reviewer, the time and the whole
history, and leaves every earlier version in place.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from ..colour import _M_RGB2XYZ, _WHITE_D65
from ..errors import DatasetError, InputError
from ..progress import Progress, report

__all__ = [
    "DEFAULT_RANGES", "FeatureSpec", "DatasetFeatures", "Segmentation", "SegmentationReview",
    "lab_cumulative_histograms", "lab_cumulative_histograms_reference", "estimate_scale",
    "dataset_features", "features_from_fields", "feature_block", "features_from_blocks", "segment_features", "pca_dimensionality", "inner_variance", "kmeans", "split_clustering",
    "cluster_means", "choose_representatives", "segment", "segment_dataset", "save_segmentation",
    "load_segmentation", "PRODUCT", "PALETTE", "cluster_colours", "index_image", "representative_montage",
    "segment_path", "save_review", "version_label",
]

#: Name of the derived product.
PRODUCT = "segmentation"

#: Default histogram ranges of L*, a*, b* (values outside go to the first or last bin).
DEFAULT_RANGES = ((0.0, 100.0), (-128.0, 128.0), (-128.0, 128.0))

# linear sRGB -> XYZ (the matrix and white of core/colour.py), rows divided by the D65 white so that
# X/Xn, Y/Yn, Z/Zn come out directly
_M_NORM = (_M_RGB2XYZ / _WHITE_D65[:, None]).astype(np.float64)
_EPS = (6 / 29) ** 3
_LUT_TMAX = 4.0
_LUT_N = 1 << 15


def _make_lut():
    t = np.linspace(0.0, _LUT_TMAX, _LUT_N + 1)
    f = np.where(t > _EPS, np.cbrt(np.maximum(t, _EPS)), t / (3 * (6 / 29) ** 2) + 4 / 29)
    return f.astype(np.float64)


_LUT = _make_lut()


# --------------------------------------------------------------------------- features
@dataclass(frozen=True)
class FeatureSpec:
    """How an image becomes a feature vector.

    Parameters
    ----------
    bins : int
        Histogram bins per Lab channel (the feature has ``3 * bins`` values; 256 in the thesis).
    ranges : tuple of 3 (lo, hi)
        Value ranges of L*, a*, b*; values outside are counted in the first or last bin.
    window : (y0, y1, x0, x1) or None
        Image window the histograms are taken over; None = the whole image.
    step : int
        Pixel stride in both directions (1 = every pixel; larger is faster and coarser).
    scale : float
        Factor applied to the linear RGB before the Lab conversion (exposure; Lab assumes white = 1).
    """

    bins: int = 256
    ranges: tuple = DEFAULT_RANGES
    window: tuple | None = None
    step: int = 1
    scale: float = 1.0

    def as_dict(self) -> dict:
        return {"bins": int(self.bins), "ranges": [list(map(float, r)) for r in self.ranges],
                "window": None if self.window is None else [int(w) for w in self.window],
                "step": int(self.step), "scale": float(self.scale)}

    @property
    def n_features(self) -> int:
        return 3 * int(self.bins)


def _check_spec(bins, ranges, window, step, shape, source="images"):
    if int(bins) < 2:
        raise InputError(source, "at least 2 histogram bins", str(bins))
    if int(step) < 1:
        raise InputError(source, "a pixel step ≥ 1", str(step))
    rng = np.asarray(ranges, dtype=np.float64)
    if rng.shape != (3, 2) or not np.all(rng[:, 1] > rng[:, 0]):
        raise InputError(source, "three (lo, hi) Lab ranges with hi > lo", repr(ranges))
    H, W = shape
    if window is None:
        win = (0, H, 0, W)
    else:
        win = tuple(int(w) for w in window)
        if len(win) != 4 or not (0 <= win[0] < win[1] <= H and 0 <= win[2] < win[3] <= W):
            raise InputError(source, f"a window (y0, y1, x0, x1) inside {H}x{W}", repr(window))
    return rng, win


@njit(inline="always", fastmath=True, cache=True)
def _f_lab(t, lut, lut_scale, tmax, eps, lin_k):
    # CIE f(t): linear below eps, cube root above (table with linear interpolation up to tmax)
    if t <= eps:
        return t * lin_k + 4.0 / 29.0
    if t < tmax:
        u = t * lut_scale
        i = int(u)
        w = u - i
        return lut[i] + w * (lut[i + 1] - lut[i])
    return t ** (1.0 / 3.0)


@njit(inline="always", cache=True)
def _bin_of(x, lo, invw, bins):
    k = int((x - lo) * invw) if x > lo else 0
    return k if k < bins else bins - 1


@njit(parallel=True, cache=True, fastmath=True, nogil=True)
def _lab_hist(imgs, y0, y1, x0, x1, step, scale, m, lut, lut_scale, tmax, eps, lo, invw, bins,
             hist, mean_lab):
    lin_k = 1.0 / (3.0 * (6.0 / 29.0) ** 2)
    m00, m01, m02 = m[0, 0] * scale, m[0, 1] * scale, m[0, 2] * scale
    m10, m11, m12 = m[1, 0] * scale, m[1, 1] * scale, m[1, 2] * scale
    m20, m21, m22 = m[2, 0] * scale, m[2, 1] * scale, m[2, 2] * scale
    lo0, lo1, lo2 = lo[0], lo[1], lo[2]
    iw0, iw1, iw2 = invw[0], invw[1], invw[2]
    for n in prange(imgs.shape[0]):
        sL = 0.0
        sa = 0.0
        sb = 0.0
        cnt = 0
        h = hist[n]
        for y in range(y0, y1, step):
            row = imgs[n, y]
            for x in range(x0, x1, step):
                r = row[x, 0]
                g = row[x, 1]
                b = row[x, 2]
                fx = _f_lab(m00 * r + m01 * g + m02 * b, lut, lut_scale, tmax, eps, lin_k)
                fy = _f_lab(m10 * r + m11 * g + m12 * b, lut, lut_scale, tmax, eps, lin_k)
                fz = _f_lab(m20 * r + m21 * g + m22 * b, lut, lut_scale, tmax, eps, lin_k)
                L = 116.0 * fy - 16.0
                A = 500.0 * (fx - fy)
                B = 200.0 * (fy - fz)
                sL += L
                sa += A
                sb += B
                cnt += 1
                h[0, _bin_of(L, lo0, iw0, bins)] += 1
                h[1, _bin_of(A, lo1, iw1, bins)] += 1
                h[2, _bin_of(B, lo2, iw2, bins)] += 1
        if cnt > 0:
            mean_lab[n, 0] = sL / cnt
            mean_lab[n, 1] = sa / cnt
            mean_lab[n, 2] = sb / cnt


def lab_cumulative_histograms(images, bins: int = 256, *, ranges=DEFAULT_RANGES, window=None,
                              step: int = 1, scale: float = 1.0, return_mean_lab: bool = False, mask=None):
    """Cumulative CIE Lab (D65) histograms of images, one per channel (thesis eqs. 6.1, 6.2).

    Parameters
    ----------
    images : array (N, H, W, 3) or (H, W, 3)
        Linear RGB images (sRGB primaries), float32 preferred.
    bins : int
        Bins per channel; the feature length is ``3 * bins`` (768 by default).
    ranges : three (lo, hi) pairs
        Ranges of L*, a*, b*; values outside fall in the end bins.
    window : (y0, y1, x0, x1) or None
        Only pixels inside this window are counted (None = all).
    step : int
        Pixel stride (1 = every pixel).
    scale : float
        Exposure factor applied before conversion (Lab takes RGB white = 1).
    return_mean_lab : bool
        Also return the mean L*, a*, b* of each image.
    mask : bool (H, W), optional
        Only pixels inside the mask (and the window, on the step grid) are counted.

    Returns
    -------
    features : float32 array (N, 3 * bins)
        For each image, the L*, a* and b* cumulative histograms, normalised to end at 1.
    mean_lab : float32 array (N, 3)
        Only with ``return_mean_lab``.
    """
    a = np.asarray(images)
    single = a.ndim == 3
    if single:
        a = a[None]
    if a.ndim != 4 or a.shape[-1] != 3:
        raise InputError("images", "an array (N, H, W, 3) or (H, W, 3)", f"shape {np.shape(images)}")
    if a.dtype != np.float32 and a.dtype != np.float64:
        a = a.astype(np.float32)
    rng, (y0, y1, x0, x1) = _check_spec(bins, ranges, window, step, a.shape[1:3])
    if mask is not None:
        m = np.asarray(mask, bool)
        if m.shape != a.shape[1:3]:
            raise InputError("segmentation mask", f"a boolean array of shape {a.shape[1:3]}", f"shape {m.shape}")
        sel = np.zeros_like(m)
        sel[y0:y1:int(step), x0:x1:int(step)] = m[y0:y1:int(step), x0:x1:int(step)]
        if not sel.any():
            raise InputError("segmentation mask", "pixels inside the window", "none")
        # the masked pixels as one row: the same kernel, counting only them
        a = np.ascontiguousarray(a[:, sel][:, None])
        y0, y1, x0, x1, step = 0, 1, 0, a.shape[2], 1
    bins = int(bins)
    hist = np.zeros((a.shape[0], 3, bins), np.int64)
    mean_lab = np.zeros((a.shape[0], 3), np.float64)
    if a.shape[0]:
        _lab_hist(a, y0, y1, x0, x1, int(step), float(scale), _M_NORM, _LUT, _LUT_N / _LUT_TMAX,
                      _LUT_TMAX, _EPS, np.ascontiguousarray(rng[:, 0]), bins / (rng[:, 1] - rng[:, 0]),
                      bins, hist, mean_lab)
    feats = _cumulate(hist)
    if single:
        feats, mean_lab = feats[0], mean_lab[0]
    if return_mean_lab:
        return feats, mean_lab.astype(np.float32)
    return feats


def _cumulate(hist: np.ndarray) -> np.ndarray:
    c = np.cumsum(hist, axis=-1).astype(np.float64)
    tot = np.maximum(c[..., -1:], 1.0)
    return (c / tot).reshape(hist.shape[0], -1).astype(np.float32)


def lab_cumulative_histograms_reference(images, bins: int = 256, *, ranges=DEFAULT_RANGES, window=None,
                                        step: int = 1, scale: float = 1.0) -> np.ndarray:
    """The same features as :func:`lab_cumulative_histograms`, by the plain numpy definition.

    Uses :func:`btfstudio.core.colour.linear_rgb_to_lab` and exact cube roots; slow, kept as the
    reference for tests and as the benchmark baseline.
    """
    from ..colour import linear_rgb_to_lab
    a = np.asarray(images)
    single = a.ndim == 3
    if single:
        a = a[None]
    rng, (y0, y1, x0, x1) = _check_spec(bins, ranges, window, step, a.shape[1:3])
    out = np.zeros((a.shape[0], 3, int(bins)), np.int64)
    for n in range(a.shape[0]):
        lab = linear_rgb_to_lab(a[n, y0:y1:step, x0:x1:step].astype(np.float64) * scale).reshape(-1, 3)
        for c in range(3):
            k = np.floor((lab[:, c] - rng[c, 0]) * (bins / (rng[c, 1] - rng[c, 0])))
            k = np.clip(np.nan_to_num(k, nan=0.0), 0, bins - 1).astype(np.int64)
            out[n, c] = np.bincount(k, minlength=bins)
    f = _cumulate(out)
    return f[0] if single else f


def estimate_scale(images_or_ds, *, percentile: float = 99.5, max_images: int = 32) -> float:
    """Exposure factor mapping bright radiance to Lab white (1.0 when the data is already ≤ 1).

    Takes the ``percentile`` of luminance over up to ``max_images`` evenly spread images; returns
    ``1 / p`` when ``p > 1`` (HDR data), else 1.
    """
    from ..colour import luminance
    if hasattr(images_or_ds, "read_image"):
        ds = images_or_ds
        idx = np.argwhere(ds.written)
        if len(idx) == 0:
            return 1.0
        pick = idx[np.linspace(0, len(idx) - 1, min(max_images, len(idx))).round().astype(int)]
        ys = [luminance(ds.read_image(int(v), int(l))[::4, ::4]).ravel() for v, l in pick]
    else:
        a = np.asarray(images_or_ds)
        a = a[None] if a.ndim == 3 else a
        pick = np.linspace(0, len(a) - 1, min(max_images, len(a))).round().astype(int)
        ys = [luminance(a[i][::4, ::4]).ravel() for i in pick]
    p = float(np.percentile(np.concatenate(ys), percentile))
    return 1.0 / p if p > 1.0 else 1.0


@dataclass
class DatasetFeatures:
    """Features of every image of a dataset, in (view, light) row-major order.

    Attributes
    ----------
    features : float32 (V*L, 3*bins)
        Cumulative Lab histograms.
    mean_lab : float32 (V*L, 3)
        Mean L*, a*, b* of each image.
    patches : float32 (V*L, 3*M*N) or None
        Raw pixels of the PCA window of each image (for eq. 6.4), when requested.
    shape : (V, L)
    spec : FeatureSpec
    seconds : float
        Time spent computing (reading included).
    cached : bool
        True when reused from an earlier pass (see :func:`dataset_features`).
    resumed_from : int
        The view an interrupted pass was resumed from (0 = computed from the start).
    """

    features: np.ndarray
    mean_lab: np.ndarray
    patches: np.ndarray | None
    shape: tuple
    spec: FeatureSpec
    seconds: float = 0.0
    cached: bool = False
    resumed_from: int = 0


def _pca_window(win, size):
    y0, y1, x0, x1 = win
    if size is None or size <= 0:
        return None
    h, w = min(size, y1 - y0), min(size, x1 - x0)
    cy, cx = (y0 + y1) // 2, (x0 + x1) // 2
    return (cy - h // 2, cy - h // 2 + h, cx - w // 2, cx - w // 2 + w)


def features_from_fields(fields, shape, *, bins: int = 256, ranges=DEFAULT_RANGES, window=None,
                         step: int = 1, scale: float = 1.0, pca_window: int | None = 20,
                         progress: Progress | None = None, source: str = "images", start: int = 0,
                         resume: dict | None = None, checkpoint=None, mask=None) -> DatasetFeatures:
    """Features of a BTF given as an iterable of reflectance fields (one (L, H, W, 3) array per view).

    This is the streaming core of :func:`dataset_features`; the benchmark feeds it generated fields.
    ``pca_window`` is the side of the centred raw-pixel window kept for the PCA estimate (thesis:
    20 × 20); None or 0 keeps none.

    To resume, ``fields`` yields the views from ``start`` on and ``resume`` holds the arrays
    ``features``, ``mean_lab`` (and ``patches``) filled for the views before ``start``.
    ``checkpoint(views_done, arrays)``, when given, is called after every view. ``mask`` (bool (H, W))
    limits the histograms to the pixels inside it (the PCA window stays the centred one).
    """
    V, L = shape
    t0 = time.perf_counter()
    feats = None
    mean_lab = np.zeros((V * L, 3), np.float32)
    patches = None
    spec = None
    pw = None
    n = int(start)
    for v, rf in enumerate(fields, start=int(start)):
        rf = np.asarray(rf)
        if rf.ndim != 4 or rf.shape[0] != L or rf.shape[-1] != 3:
            raise InputError(source, f"a reflectance field of shape ({L}, H, W, 3) for view {v}",
                             f"shape {rf.shape}")
        if feats is None:
            rng, win = _check_spec(bins, ranges, window, step, rf.shape[1:3], source)
            spec = FeatureSpec(int(bins), tuple(tuple(map(float, r)) for r in rng), None if window is None
                               else win, int(step), float(scale))
            feats = np.zeros((V * L, spec.n_features), np.float32)
            pw = _pca_window(win, pca_window)
            if pw is not None:
                patches = np.zeros((V * L, (pw[1] - pw[0]) * (pw[3] - pw[2]) * 3), np.float32)
            if resume is not None and start > 0:
                k = start * L
                feats[:k] = resume["features"][:k]
                mean_lab[:k] = resume["mean_lab"][:k]
                if patches is not None:
                    patches[:k] = resume["patches"][:k]
        f, m, pt = _field_features(rf, bins, ranges, window, step, scale, pw, mask)
        feats[v * L:(v + 1) * L] = f
        mean_lab[v * L:(v + 1) * L] = m
        if patches is not None:
            patches[v * L:(v + 1) * L] = pt
        n += 1
        if checkpoint is not None:
            checkpoint(n, {"features": feats, "mean_lab": mean_lab, "patches": patches})
        report(progress, n, V, f"features: view {n}/{V}")
    if n != V:
        raise InputError(source, f"{V} reflectance fields", f"{n}")
    return DatasetFeatures(feats, mean_lab, patches, (V, L), spec, time.perf_counter() - t0)


def _field_features(rf, bins, ranges, window, step, scale, pw, mask=None):
    """Features, mean Lab and PCA-window pixels (or None) of the images of one reflectance field."""
    f, m = lab_cumulative_histograms(rf, bins, ranges=ranges, window=window, step=step, scale=scale,
                                     return_mean_lab=True, mask=mask)
    pt = None if pw is None else rf[:, pw[0]:pw[1], pw[2]:pw[3], :].reshape(len(rf), -1) * scale
    return f, m, pt


def feature_block(ds, views, *, bins: int = 256, ranges=DEFAULT_RANGES, window=None, step: int = 1,
                  scale: float = 1.0, pca_window: int | None = 20, mask=None) -> dict:
    """Features of the images of the given views of ``ds``: the unit of work of a batch task.

    Reads one reflectance field per view (one contiguous read each) and returns ``features``,
    ``mean_lab`` and (when ``pca_window``) ``patches`` for those views' images, in (view, light)
    order: exactly the rows :func:`dataset_features` computes for them, so blocks stacked in view
    order equal a whole pass byte for byte. ``scale`` must be a number (see :func:`estimate_scale`);
    ``mask`` a bool (H, W) array or None (see :func:`btfstudio.core.masks.resolve_mask`).
    """
    rng, win = _check_spec(bins, ranges, window, step, (ds.height, ds.width), str(ds.path))
    pw = _pca_window(win, pca_window)
    out = {"features": [], "mean_lab": [], "patches": []}
    for v in views:
        f, m, pt = _field_features(ds.read_reflectance_field(int(v)), bins, ranges, window, step, float(scale), pw,
                                   mask)
        out["features"].append(f)
        out["mean_lab"].append(m.astype(np.float32))
        if pt is not None:
            out["patches"].append(pt.astype(np.float32))
    return {k: np.concatenate(a) for k, a in out.items() if a}


def features_from_blocks(blocks, shape, image_shape, *, bins: int = 256, ranges=DEFAULT_RANGES, window=None,
                         step: int = 1, scale: float = 1.0, source: str = "images") -> DatasetFeatures:
    """:class:`DatasetFeatures` of a (V, L) dataset of ``image_shape`` (H, W) images from its
    :func:`feature_block` results, given in view order."""
    rng, win = _check_spec(bins, ranges, window, step, image_shape, source)
    spec = FeatureSpec(int(bins), tuple(tuple(map(float, r)) for r in rng), None if window is None else win,
                       int(step), float(scale))
    feats = np.concatenate([b["features"] for b in blocks]).astype(np.float32)
    V, L = shape
    if feats.shape[0] != V * L:
        raise InputError(source, f"features of {V * L} images", f"{feats.shape[0]}")
    mean_lab = np.concatenate([b["mean_lab"] for b in blocks]).astype(np.float32)
    patches = (np.concatenate([b["patches"] for b in blocks]).astype(np.float32)
               if all("patches" in b for b in blocks) else None)
    return DatasetFeatures(feats, mean_lab, patches, (V, L), spec)


def _prefetched(read, n):
    """Yield read(0..n-1), reading the next item in a helper thread while the caller works."""
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(1, thread_name_prefix="segment-read") as ex:
        fut = ex.submit(read, 0) if n else None
        for i in range(n):
            item = fut.result()
            if i + 1 < n:
                fut = ex.submit(read, i + 1)
            yield item


class _FeatureCache:
    """Features of a dataset kept in ``derived/.segment_cache`` (hidden from :meth:`derived_names`).

    A finished pass is stored as ``KEY.npz``; an unfinished one as ``KEY.partial.npz`` (rewritten
    atomically at most every ``interval`` seconds) so an interrupted or cancelled pass resumes where
    it stopped. KEY hashes the feature settings and the identity, size and modification times of the
    dataset's images, so any rewrite of the images invalidates it.
    """

    def __init__(self, ds, settings: dict, interval: float = 5.0):
        import hashlib
        import json
        raw, mask = ds.path / "images.raw", ds.path / "written.npy"
        ident = {"settings": settings, "id": ds.meta.get("id"), "raw": [raw.stat().st_size, raw.stat().st_mtime_ns],
                 "mask": mask.stat().st_mtime_ns if mask.exists() else None}
        self.key = hashlib.sha1(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:16]
        self.root = ds.path / "derived" / ".segment_cache"
        self.done_file = self.root / f"{self.key}.npz"
        self.partial_file = self.root / f"{self.key}.partial.npz"
        self.interval = float(interval)
        self._last = time.monotonic()

    @staticmethod
    def _load(f):
        try:
            with np.load(f, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError):
            return None

    def load_done(self):
        return self._load(self.done_file) if self.done_file.exists() else None

    def load_partial(self):
        return self._load(self.partial_file) if self.partial_file.exists() else None

    def _write(self, target, arrays):
        from .. import atomic
        with atomic.atomic_path(target, durable=False) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **{k: v for k, v in arrays.items() if v is not None})

    def checkpoint(self, done, arrays, total):
        if done >= total or time.monotonic() - self._last < self.interval:
            return
        self._write(self.partial_file, dict(arrays, views_done=np.array(done)))
        self._last = time.monotonic()

    def finish(self, df: "DatasetFeatures"):
        self._write(self.done_file, {"features": df.features, "mean_lab": df.mean_lab, "patches": df.patches})
        if self.partial_file.exists():
            self.partial_file.unlink()


def dataset_features(ds, *, bins: int = 256, ranges=DEFAULT_RANGES, window=None, step: int = 1,
                     scale="auto", pca_window: int | None = 20, prefetch: bool = True, cache: bool = True,
                     checkpoint_s: float = 5.0, progress: Progress | None = None, mask=None) -> DatasetFeatures:
    """Features of every image of a dataset, read one reflectance field at a time (constant memory).

    Parameters
    ----------
    ds : BTFDataset
        A complete dataset (every image written).
    bins, ranges, window, step
        See :func:`lab_cumulative_histograms`.
    scale : float or 'auto'
        Exposure factor; 'auto' uses :func:`estimate_scale`.
    pca_window : int or None
        Side of the centred window of raw pixels kept for the PCA dimensionality (eq. 6.4).
    prefetch : bool
        Read the next reflectance field in a helper thread while the current one is processed.
    cache : bool
        With a dataset opened for writing: reuse the features of an earlier pass with the same
        settings on the same images, and resume an interrupted pass (see ``checkpoint_s``).
    checkpoint_s : float
        Seconds between saves of an unfinished pass (for resuming).
    progress : Progress, optional
        Reports per view; cancellable.
    mask : bool (H, W), optional
        Only the pixels inside are counted (see :func:`lab_cumulative_histograms`).
    """
    if not ds.complete:
        missing = int(ds.written.size - ds.written.sum())
        raise DatasetError(ds.path, "a complete dataset to segment", f"{missing} image(s) not written")
    if scale == "auto":
        scale = estimate_scale(ds)
    V, L = ds.n_views, ds.n_lights
    kw = dict(bins=bins, ranges=ranges, window=window, step=step, scale=float(scale), pca_window=pca_window)
    fc = None
    mask_key = None
    if mask is not None:
        import hashlib
        mask = np.asarray(mask, bool)
        mask_key = hashlib.sha1(np.packbits(mask).tobytes() + str(mask.shape).encode()).hexdigest()[:16]
    start, resume = 0, None
    if cache and ds.mode != "r":
        fc = _FeatureCache(ds, {**{k: (list(map(list, v)) if k == "ranges" else v) for k, v in kw.items()},
                                **({"mask": mask_key} if mask_key else {})}, checkpoint_s)
        done = fc.load_done()
        if done is not None and done["features"].shape[0] == V * L:
            t0 = time.perf_counter()
            rng, win = _check_spec(bins, ranges, window, step, (ds.height, ds.width), str(ds.path))
            spec = FeatureSpec(int(bins), tuple(tuple(map(float, r)) for r in rng),
                               None if window is None else win, int(step), float(scale))
            report(progress, V, V, "features: reused from the cache")
            return DatasetFeatures(done["features"], done["mean_lab"], done.get("patches"), (V, L), spec,
                                   time.perf_counter() - t0, cached=True)
        part = fc.load_partial()
        if part is not None and part["features"].shape[0] == V * L:
            start, resume = int(part["views_done"]), part

    def read(i):
        return ds.read_reflectance_field(start + i)
    n_left = V - start
    fields = _prefetched(read, n_left) if prefetch else (read(i) for i in range(n_left))
    ckpt = None if fc is None else (lambda n, arrays: fc.checkpoint(n, arrays, V))
    df = features_from_fields(fields, (V, L), progress=progress, source=str(ds.path), start=start,
                              resume=resume, checkpoint=ckpt, mask=mask, **kw)
    df.resumed_from = start
    if fc is not None:
        fc.finish(df)
    return df


# --------------------------------------------------------------------------- dimensionality
def pca_dimensionality(samples, energy: float = 0.9, *, eigen_power: float = 1.0, threads: int | None = -1):
    """BTF dimensionality by PCA energy (thesis 6.2.1, eqs. 6.4-6.6).

    Parameters
    ----------
    samples : array (N, P)
        One row per image (raw pixels of a window, eq. 6.4; or features).
    energy : float
        The fraction F of eq. 6.6 (0.9 in the thesis).
    eigen_power : float
        Power of the eigenvalues of M = AᵀA summed in eq. 6.6. 1 sums the eigenvalues (the captured
        variance, the usual PCA energy); 2 is the literal reading "squared eigenvalues".
    threads : int or None
        BLAS/LAPACK threads (-1 = :data:`THREADS`, None = no limit).

    Returns
    -------
    D : int
        Smallest number of leading eigenvalues holding ``energy`` of the total.
    eigenvalues : float64 array
        Eigenvalues of AᵀA (equal to those of AAᵀ, whichever is smaller is decomposed), descending.
    """
    if not 0.0 < energy <= 1.0:
        raise InputError("energy", "a fraction F in (0, 1]", str(energy))
    A = np.asarray(samples, np.float32)
    if A.ndim != 2 or A.shape[0] < 2:
        raise InputError("samples", "an array (N ≥ 2, P)", f"shape {A.shape}")
    A = A - A.astype(np.float64).mean(axis=0, keepdims=True).astype(np.float32)
    with _limit_threads(threads):
        G = A.T @ A if A.shape[1] <= A.shape[0] else A @ A.T
        ev = np.linalg.eigvalsh(G.astype(np.float64))[::-1]
    ev = np.clip(ev, 0.0, None)
    w = ev ** eigen_power
    tot = w.sum()
    if tot <= 0:
        return 1, ev
    frac = np.cumsum(w) / tot
    D = int(np.searchsorted(frac, energy - 1e-12) + 1)
    return min(D, len(ev)), ev


def cluster_means(features, labels, n_clusters: int) -> np.ndarray:
    """Mean feature vector of each cluster (zeros for an empty one)."""
    from scipy.sparse import csr_matrix
    X = np.asarray(features, np.float32)
    lab = np.asarray(labels).ravel()
    cnt = np.bincount(lab, minlength=n_clusters).astype(np.float64)
    onehot = csr_matrix((np.ones(len(lab), np.float64), (lab, np.arange(len(lab)))),
                        shape=(n_clusters, len(lab)))
    s = onehot @ X.astype(np.float64)
    return (np.asarray(s) / np.maximum(cnt, 1)[:, None]).astype(np.float32)


def inner_variance(features, labels, centres) -> np.ndarray:
    """Inner variance J_k = Σ_{j∈S_k} |x_j − μ_k| of every cluster (eq. 6.3; J is their sum)."""
    X = np.asarray(features, np.float32)
    lab = np.asarray(labels).ravel()
    C = np.asarray(centres, np.float32)
    d = np.linalg.norm(X - C[lab], axis=1)
    return np.bincount(lab, weights=d, minlength=len(C))


#: Threads scikit-learn's K-means and the BLAS/LAPACK calls of the PCA estimate may use. The problems
#: are small (V·L × 768 features, a 1200² Gram matrix); on a busy 2-core machine OpenMP/BLAS
#: spin-waiting made two threads 10-15x slower than one (measured: eigh 9.0 s vs 0.58 s), so one is
#: the default. None = the libraries' default.
THREADS: int | None = 1


def _limit_threads(threads):
    from threadpoolctl import threadpool_limits
    return threadpool_limits(limits=THREADS if threads == -1 else threads)


def kmeans(features, k: int, *, seed: int = 0, n_init: int = 4, max_iter: int = 300, tol: float = 1e-6,
           init=None, threads: int | None = -1):
    """K-means (scikit-learn, Lloyd) on feature rows; returns (labels int32, centres float32).

    ``init`` may give starting centres (k, F); then one run is made from them. ``threads`` limits
    the OpenMP/BLAS threads (-1 = :data:`THREADS`, None = no limit).
    """
    with _limit_threads(threads):
        return _kmeans(features, k, seed=seed, n_init=n_init, max_iter=max_iter, tol=tol, init=init)


def _kmeans(features, k, *, seed, n_init, max_iter, tol, init):
    from sklearn.cluster import KMeans
    X = np.asarray(features, np.float32)
    k = int(k)
    if not 1 <= k <= len(X):
        raise InputError("clusters", f"a number of clusters in [1, {len(X)}]", str(k))
    if k == 1:
        return np.zeros(len(X), np.int32), X.mean(axis=0, keepdims=True).astype(np.float32)
    if init is not None:
        km = KMeans(k, init=np.asarray(init, np.float32), n_init=1, max_iter=max_iter, tol=tol,
                    random_state=seed, algorithm="lloyd")
    else:
        km = KMeans(k, n_init=n_init, max_iter=max_iter, tol=tol, random_state=seed, algorithm="lloyd")
    labels = km.fit_predict(X).astype(np.int32)
    labels, centres = _compact(X, labels)
    return labels, centres


def _compact(X, labels):
    """Renumber labels 0..D-1 without gaps and recompute the centres as member means."""
    uniq, inv = np.unique(labels, return_inverse=True)
    inv = inv.astype(np.int32)
    return inv, cluster_means(X, inv, len(uniq))


def split_clustering(features, *, k_min: int = 1, k_max: int = 20, max_size: int | None = None,
                     variance_fraction: float = 0.05, seed: int = 0, n_init: int = 4,
                     max_iter: int = 300, refine: bool = True):
    """BTF dimensionality by splitting the cluster of largest inner variance (thesis 6.2).

    Starts with ``k_min`` K-means clusters; while the thresholds do not hold, the cluster with the
    largest J_k (eq. 6.3) is split in two by K-means on its members and, with ``refine``, all clusters
    are then re-iterated by K-means from the current centres (Alg. 3).

    Stops when every cluster holds at most ``max_size`` images (when given), or when every
    J_k ≤ ``variance_fraction`` · J_1 (J_1 = inner variance of all data as one cluster), or at
    ``k_max`` clusters.

    Returns
    -------
    labels : int32 (N,)
    centres : float32 (D, F)
    history : list of dict
        Per step: number of clusters, largest J_k / J_1, largest cluster size.
    """
    X = np.asarray(features, np.float32)
    N = len(X)
    k_max = max(1, min(int(k_max), N))
    k_min = max(1, min(int(k_min), k_max))
    J1 = float(inner_variance(X, np.zeros(N, np.int32), X.mean(axis=0, keepdims=True))[0])
    labels, centres = kmeans(X, k_min, seed=seed, n_init=n_init, max_iter=max_iter)
    history = []
    step = 0
    while True:
        J = inner_variance(X, labels, centres)
        sizes = np.bincount(labels, minlength=len(centres))
        rel = float(J.max() / J1) if J1 > 0 else 0.0
        history.append({"clusters": int(len(centres)), "max_inner_variance": rel,
                        "max_size": int(sizes.max())})
        size_ok = max_size is not None and sizes.max() <= max_size
        var_ok = rel <= variance_fraction
        if size_ok or var_ok or len(centres) >= k_max:
            break
        order = np.argsort(-J)
        done = False
        for c in order:  # a cluster of identical images cannot be split; try the next
            members = np.flatnonzero(labels == c)
            if len(members) < 2 or J[c] <= 0:
                continue
            sub, subc = kmeans(X[members], 2, seed=seed + step, n_init=n_init, max_iter=max_iter)
            if len(subc) < 2:
                continue
            new_centres = np.concatenate([np.delete(centres, c, axis=0), subc], axis=0)
            if refine:
                labels, centres = kmeans(X, len(new_centres), seed=seed, init=new_centres, max_iter=max_iter)
            else:
                lab = labels.copy()
                lab[members] = np.where(sub == 0, len(centres) - 1, len(centres))
                lab[lab > c] -= 1
                labels, centres = _compact(X, lab)
            done = True
            break
        step += 1
        if not done:
            break
    return labels, centres, history


def choose_representatives(features, labels, centres) -> np.ndarray:
    """For each cluster, the flat index of its member nearest the centre (Alg. 3, step 3)."""
    X = np.asarray(features, np.float32)
    lab = np.asarray(labels).ravel()
    C = np.asarray(centres, np.float32)
    d = np.linalg.norm(X - C[lab], axis=1)
    reps = np.full(len(C), -1, np.int64)
    best = np.full(len(C), np.inf)
    order = np.lexsort((d, lab))
    first = np.ones(len(order), bool)
    first[1:] = lab[order][1:] != lab[order][:-1]
    for j in order[first]:
        reps[lab[j]] = j
        best[lab[j]] = d[j]
    return reps


# --------------------------------------------------------------------------- the result
@dataclass
class Segmentation:
    """A segmentation of a BTF into subspaces.

    Attributes
    ----------
    index : int32 (V, L)
        Cluster of every (view, light) pair: the cluster index of thesis fig. 6.2.
    representatives : int32 (D, 2)
        (view, light) of each cluster's representative image.
    features : float32 (V*L, F) or None
        The features clustered (needed to split clusters or recompute centres in review).
    mean_lab : float32 (V*L, 3) or None
        Mean L*, a*, b* of every image.
    clusters_pca, clusters_split : int or None
        The dimensionality D estimated by PCA energy (eq. 6.6) and by splitting (6.2).
    eigenvalues : float64 array or None
        Eigenvalues of the PCA estimate, descending.
    params : dict
        Every parameter used.
    attrs : dict
        Extra attributes (review information, history, timings).
    """

    index: np.ndarray
    representatives: np.ndarray
    features: np.ndarray | None = None
    mean_lab: np.ndarray | None = None
    clusters_pca: int | None = None
    clusters_split: int | None = None
    eigenvalues: np.ndarray | None = None
    params: dict = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)

    @property
    def n_clusters(self) -> int:
        return int(len(self.representatives))

    @property
    def shape(self) -> tuple:
        return tuple(self.index.shape)

    @property
    def labels(self) -> np.ndarray:
        """Flat cluster labels, (view, light) row-major."""
        return self.index.ravel()

    def centres(self) -> np.ndarray | None:
        if self.features is None:
            return None
        return cluster_means(self.features, self.labels, self.n_clusters)

    def members(self, cluster: int) -> np.ndarray:
        """(view, light) pairs of a cluster, (n, 2)."""
        return np.argwhere(self.index == cluster)

    def statistics(self) -> dict:
        """Per-cluster statistics: size, inner variance J_k (6.3), mean / max distance to the centre,
        distance of the representative, mean Lab, mean view and light polar angle indices."""
        D = self.n_clusters
        lab = self.labels
        sizes = np.bincount(lab, minlength=D)
        out = {"size": sizes.astype(np.int32)}
        if self.features is not None:
            C = self.centres()
            d = np.linalg.norm(self.features - C[lab], axis=1)
            J = np.bincount(lab, weights=d, minlength=D)
            out["inner_variance"] = J.astype(np.float64)
            out["mean_distance"] = (J / np.maximum(sizes, 1)).astype(np.float64)
            mx = np.zeros(D)
            np.maximum.at(mx, lab, d)
            out["max_distance"] = mx
            flat = self.representatives[:, 0] * self.shape[1] + self.representatives[:, 1]
            out["representative_distance"] = d[flat].astype(np.float64)
        if self.mean_lab is not None:
            out["mean_lab"] = cluster_means(self.mean_lab, lab, D).astype(np.float64)
        return out

    def summary(self) -> dict:
        st = self.statistics()
        return {"clusters": self.n_clusters, "clusters_pca": self.clusters_pca,
                "clusters_split": self.clusters_split, "sizes": st["size"].tolist(),
                "representatives": self.representatives.tolist(),
                "inner_variance": st.get("inner_variance", np.zeros(0)).round(4).tolist()}

    def to_arrays(self) -> dict:
        arrays = {"index": self.index.astype(np.int32), "representatives": self.representatives.astype(np.int32)}
        if self.features is not None:
            arrays["features"] = self.features.astype(np.float32)
            arrays["centres"] = self.centres()
        if self.mean_lab is not None:
            arrays["mean_lab"] = self.mean_lab.astype(np.float32)
        if self.eigenvalues is not None:
            arrays["eigenvalues"] = np.asarray(self.eigenvalues, np.float64)
        for k, v in self.statistics().items():
            arrays[f"stat_{k}"] = v
        return arrays

    def to_attrs(self) -> dict:
        a = dict(self.attrs)
        a.update({"clusters": self.n_clusters, "clusters_pca": self.clusters_pca,
                  "clusters_split": self.clusters_split, "params": self.params})
        return a


def segment(features, shape, n_clusters="auto", *, patches=None, mean_lab=None, energy: float = 0.9,
            eigen_power: float = 1.0, auto_method: str = "split", k_min: int = 1, k_max: int = 20,
            max_size: int | None = None, variance_fraction: float = 0.05, seed: int = 0, n_init: int = 4,
            max_iter: int = 300, progress: Progress | None = None) -> Segmentation:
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


def segment_dataset(ds, n_clusters="auto", *, bins: int = 256, ranges=DEFAULT_RANGES, window=None,
                    step: int = 1, scale="auto", pca_window: int | None = 20, save: bool = True,
                    cache: bool = True, progress: Progress | None = None, mask="dataset", **segment_kw):
    """Segment a dataset: features (streaming), dimensionality, K-means; optionally save the result.

    Parameters
    ----------
    ds : BTFDataset
        Opened with mode 'a' when ``save``.
    n_clusters : 'auto' or int
    bins, ranges, window, step, scale, pca_window
        Feature settings (see :func:`dataset_features`).
    save : bool
        Store a new version of the derived product ``segmentation``.
    cache : bool
        Reuse (or resume) the features of an earlier pass with the same settings
        (see :func:`dataset_features`).
    mask : 'dataset' (default: the dataset's stored mask, if any), 'none', a file or bool (H, W)
        The histograms count the pixels inside only (:mod:`btfstudio.core.masks`).
    **segment_kw
        Passed to :func:`segment` (energy, k_max, variance_fraction, seed, ...).

    Returns
    -------
    seg : Segmentation
    derived : Derived or None
    """
    p_feat = progress.sub(0.0, 0.8) if progress is not None else None
    p_seg = progress.sub(0.8, 1.0) if progress is not None else None
    t0 = time.perf_counter()
    from ..masks import resolve_mask
    m, mask_source = resolve_mask(ds, mask)
    df = dataset_features(ds, bins=bins, ranges=ranges, window=window, step=step, scale=scale,
                          pca_window=pca_window, cache=cache, progress=p_feat, mask=m)
    return segment_features(ds, df, n_clusters, pca_window=pca_window, save=save, progress=p_seg,
                            seconds_features=time.perf_counter() - t0, mask_source=mask_source,
                            mask_pixels=None if m is None else int(m.sum()), **segment_kw)


def segment_features(ds, df: DatasetFeatures, n_clusters="auto", *, pca_window: int | None = 20,
                     save: bool = True, progress: Progress | None = None, seconds_features: float | None = None,
                     mask_source: str = "none", mask_pixels: int | None = None, **segment_kw):
    """Cluster the features ``df`` of dataset ``ds`` (:func:`segment`) and store the result when ``save``:
    the second half of :func:`segment_dataset` (the batch's clustering task calls it on the features
    of its blocks). ``mask_source`` and ``mask_pixels`` say which mask the features counted (see
    :func:`btfstudio.core.masks.resolve_mask`). Returns (Segmentation, Derived or None)."""
    t1 = time.perf_counter()
    seg = segment(df.features, df.shape, n_clusters, patches=df.patches, mean_lab=df.mean_lab,
                  progress=progress, **segment_kw)
    t2 = time.perf_counter()
    seg.params.update({"features": df.spec.as_dict(), "pca_window": pca_window, "mask": mask_source,
                       "mask_pixels": mask_pixels})
    seg.attrs.update({"seconds_features": round(df.seconds if seconds_features is None else seconds_features, 3),
                      "seconds_clustering": round(t2 - t1, 3),
                      "features_cached": bool(df.cached), "features_resumed_from_view": int(df.resumed_from),
                      "reviewed": False})
    derived = save_segmentation(ds, seg) if save else None
    return seg, derived


def save_segmentation(ds, seg: Segmentation, provenance: list | None = None):
    """Store ``seg`` as a new version of the derived product ``segmentation``; returns the Derived."""
    from ..store import provenance_step
    if provenance is None:
        provenance = [provenance_step("segment", seg.params, inputs=[str(ds.path)])]
    return ds.save_derived(PRODUCT, seg.to_arrays(), seg.to_attrs(), provenance)


def load_segmentation(ds, version: int | None = None) -> tuple[Segmentation, object]:
    """Load a stored segmentation (latest version by default); returns (Segmentation, Derived)."""
    d = ds.load_derived(PRODUCT, version)
    names = set(d.array_names)
    for k in ("index", "representatives"):
        if k not in names:
            raise DatasetError(d.path, f"array {k!r} in a segmentation", f"only {sorted(names)}")
    a = d.attrs
    seg = Segmentation(index=d.array("index").astype(np.int32),
                       representatives=d.array("representatives").astype(np.int32),
                       features=d.array("features") if "features" in names else None,
                       mean_lab=d.array("mean_lab") if "mean_lab" in names else None,
                       clusters_pca=a.get("clusters_pca"), clusters_split=a.get("clusters_split"),
                       eigenvalues=d.array("eigenvalues") if "eigenvalues" in names else None,
                       params=dict(a.get("params", {})),
                       attrs={k: v for k, v in a.items()
                              if k not in ("clusters", "clusters_pca", "clusters_split", "params")})
    V, L = ds.n_views, ds.n_lights
    if seg.index.shape != (V, L):
        raise DatasetError(d.path, f"a cluster index of shape {(V, L)}", f"shape {seg.index.shape}")
    return seg, d


# --------------------------------------------------------------------------- review
class SegmentationReview:
    """Interactive correction of a segmentation, without Qt (the GUI panel is a view over it).

    Every edit (:meth:`reassign`, :meth:`merge`, :meth:`split`, :meth:`set_representative`) can be
    undone and redone. A cluster that becomes empty is removed and the last cluster takes its id; a
    representative that stops being a member of its cluster is replaced by the member nearest the
    cluster's centre. :meth:`save` stores a new reviewed version; earlier versions stay.

    Parameters
    ----------
    seg : Segmentation
        The segmentation under review (copied, never modified).
    base_version : int, optional
        The stored version it came from (recorded in the history).
    """

    def __init__(self, seg: Segmentation, base_version: int | None = None):
        self.base = seg
        self.base_version = base_version
        self.shape = seg.shape
        self._index = seg.index.astype(np.int32).copy()
        self._reps = seg.representatives.astype(np.int32).copy()
        self._undo: list = []
        self._redo: list = []
        self._edits: list = []
        self.note = ""
        self.listeners: list = []

    # ------------------------------------------------------------------ state
    @property
    def index(self) -> np.ndarray:
        """Current cluster index (a copy)."""
        return self._index.copy()

    @property
    def representatives(self) -> np.ndarray:
        return self._reps.copy()

    @property
    def n_clusters(self) -> int:
        return int(len(self._reps))

    @property
    def edits(self) -> list:
        """Descriptions of the edits currently applied (undone ones excluded)."""
        return list(self._edits)

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    @property
    def modified(self) -> bool:
        return bool(self._edits)

    def sizes(self) -> np.ndarray:
        return np.bincount(self._index.ravel(), minlength=self.n_clusters)

    def cluster_of(self, view: int, light: int) -> int:
        return int(self._index[view, light])

    def _snapshot(self):
        return (self._index.copy(), self._reps.copy(), list(self._edits))

    def _restore(self, snap):
        self._index, self._reps, self._edits = snap[0].copy(), snap[1].copy(), list(snap[2])

    def _push(self):
        self._undo.append(self._snapshot())
        self._redo.clear()

    def _changed(self):
        for fn in list(self.listeners):
            fn(self)

    def undo(self) -> bool:
        """Undo the last edit; returns False when there is none."""
        if not self._undo:
            return False
        self._redo.append(self._snapshot())
        self._restore(self._undo.pop())
        self._changed()
        return True

    def redo(self) -> bool:
        """Redo the last undone edit; returns False when there is none."""
        if not self._redo:
            return False
        self._undo.append(self._snapshot())
        self._restore(self._redo.pop())
        self._changed()
        return True

    # ------------------------------------------------------------------ helpers
    def _check_cluster(self, c, allow_new=False) -> int:
        c = int(c)
        hi = self.n_clusters + (1 if allow_new else 0)
        if not 0 <= c < hi:
            raise InputError("cluster", f"a cluster id in [0, {hi})", str(c))
        return c

    def _cells(self, cells) -> np.ndarray:
        a = np.asarray(cells)
        if a.dtype == bool:
            if a.shape != self.shape:
                raise InputError("cells", f"a bool mask of shape {self.shape}", f"shape {a.shape}")
            return np.argwhere(a)
        a = np.atleast_2d(a).astype(np.int64)
        if a.size == 0:
            return np.zeros((0, 2), np.int64)
        if a.ndim != 2 or a.shape[1] != 2:
            raise InputError("cells", "(view, light) pairs", f"shape {a.shape}")
        V, L = self.shape
        if a.min() < 0 or np.any(a[:, 0] >= V) or np.any(a[:, 1] >= L):
            raise InputError("cells", f"(view, light) inside {V} × {L}", f"{a.tolist()[:4]}...")
        return a

    def _nearest_member(self, c) -> np.ndarray:
        members = np.flatnonzero(self._index.ravel() == c)
        X = self.base.features
        if X is None:
            j = members[0]
        else:
            mu = X[members].mean(axis=0)
            j = members[int(np.argmin(np.linalg.norm(X[members] - mu, axis=1)))]
        return np.array(divmod(int(j), self.shape[1]), np.int32)

    def _tidy(self, recompute=()):
        """Remove empty clusters and fix representatives.

        An emptied cluster's id is taken by the highest-numbered cluster (swap-remove), so that only
        that one cluster changes its id (and its colour in the pictures), not every cluster above.
        """
        D = len(self._reps)
        sizes = np.bincount(self._index.ravel(), minlength=D)
        recompute = set(int(c) for c in recompute)
        if np.any(sizes == 0):
            remap = np.arange(D, dtype=np.int32)
            alive = list(np.flatnonzero(sizes > 0))
            n = len(alive)
            for c in np.flatnonzero(sizes == 0):
                remap[c] = -1
            # empty slots below n are filled by the alive clusters at or above n
            holes = [c for c in range(n) if sizes[c] == 0]
            movers = [c for c in alive if c >= n]
            for h, m in zip(holes, movers):
                remap[m] = h
            reps = np.empty((n, 2), np.int32)
            for c in range(D):
                if remap[c] >= 0:
                    reps[remap[c]] = self._reps[c]
            self._index = remap[self._index]
            self._reps = reps
            recompute = {int(remap[c]) for c in recompute if c < D and remap[c] >= 0}
        for c in range(len(self._reps)):
            v, l = self._reps[c]
            if c in recompute or v < 0 or self._index[v, l] != c:
                self._reps[c] = self._nearest_member(c)

    # ------------------------------------------------------------------ edits
    def reassign(self, cells, cluster: int) -> int:
        """Move cells to a cluster; ``cluster == n_clusters`` creates a new one. Returns its id
        (which changes only if it was the last cluster and the move emptied another one)."""
        cells = self._cells(cells)
        cluster = self._check_cluster(cluster, allow_new=True)
        if len(cells) == 0:
            return cluster
        self._push()
        new = cluster == self.n_clusters
        if new:
            self._reps = np.concatenate([self._reps, np.array([[-1, -1]], np.int32)])
        self._index[cells[:, 0], cells[:, 1]] = cluster
        self._tidy(recompute=[cluster] if new else [])
        cid = int(self._index[cells[0, 0], cells[0, 1]])
        self._edits.append({"op": "reassign", "cells": cells.tolist(), "cluster": cid, "new": bool(new)})
        self._changed()
        return cid

    def merge(self, a: int, b: int) -> int:
        """Merge cluster ``b`` into ``a``; returns the merged cluster's id (``a``, unless ``a`` was the
        last cluster: then it takes ``b``'s id)."""
        a, b = self._check_cluster(a), self._check_cluster(b)
        if a == b:
            raise InputError("merge", "two different clusters", f"{a} and {b}")
        self._push()
        m = self._index == a
        self._index[self._index == b] = a
        self._tidy(recompute=[a])
        cid = int(self._index[m][0])
        self._edits.append({"op": "merge", "a": a, "b": b, "result": cid})
        self._changed()
        return cid

    def split(self, cluster: int, k: int = 2, seed: int = 0) -> list[int]:
        """Split a cluster into ``k`` by K-means on its members' features (seeded); returns the ids
        of the parts (the first keeps the cluster's id, the others are appended)."""
        c = self._check_cluster(cluster)
        X = self.base.features
        if X is None:
            raise InputError("split", "a segmentation that stores its features", "no features")
        members = np.flatnonzero(self._index.ravel() == c)
        k = int(k)
        if not 2 <= k <= len(members):
            raise InputError("split", f"k in [2, {len(members)}] for cluster {c}", str(k))
        sub, _ = kmeans(X[members], k, seed=seed)
        parts = int(sub.max()) + 1
        if parts < 2:
            raise InputError("split", f"cluster {c} with distinct images to split", "identical features")
        self._push()
        D = self.n_clusters
        ids = [c] + list(range(D, D + parts - 1))
        flat = self._index.ravel()
        flat[members] = np.asarray(ids, np.int32)[sub]
        self._index = flat.reshape(self.shape)
        self._reps = np.concatenate([self._reps, np.full((parts - 1, 2), -1, np.int32)])
        self._tidy(recompute=ids)
        self._edits.append({"op": "split", "cluster": c, "k": k, "seed": seed, "result": ids})
        self._changed()
        return ids

    def set_representative(self, cluster: int, cell) -> None:
        """Choose the representative image (view, light) of a cluster (must be one of its members)."""
        c = self._check_cluster(cluster)
        v, l = (int(x) for x in cell)
        self._cells([(v, l)])
        if self._index[v, l] != c:
            raise InputError("representative", f"an image of cluster {c}",
                             f"(view {v}, light {l}) in cluster {int(self._index[v, l])}")
        self._push()
        self._reps[c] = (v, l)
        self._edits.append({"op": "representative", "cluster": c, "cell": [v, l]})
        self._changed()

    # ------------------------------------------------------------------ results
    def to_segmentation(self) -> Segmentation:
        """The reviewed state as a :class:`Segmentation` (statistics recomputed)."""
        b = self.base
        return Segmentation(index=self._index.copy(), representatives=self._reps.copy(), features=b.features,
                            mean_lab=b.mean_lab, clusters_pca=b.clusters_pca, clusters_split=b.clusters_split,
                            eigenvalues=b.eigenvalues, params=dict(b.params), attrs=dict(b.attrs))

    def save(self, ds, reviewer: str, note: str | None = None):
        """Store the reviewed segmentation as a new version; returns the Derived.

        The attributes record ``reviewed``, ``reviewer``, ``review_time``, ``note``, ``based_on``
        (the version reviewed) and ``history``: the earlier history plus this review's entry with its
        edits. Earlier versions are left untouched.
        """
        from ..store import now_iso, provenance_step
        reviewer = (reviewer or "").strip()
        if not reviewer:
            raise InputError("reviewer", "the reviewer's name", "an empty name")
        if note is not None:
            self.note = note
        seg = self.to_segmentation()
        when = now_iso()
        entry = {"reviewer": reviewer, "time": when, "note": self.note, "based_on": self.base_version,
                 "edits": self._edits_summary()}
        history = list(self.base.attrs.get("history", [])) + [entry]
        seg.attrs.update({"reviewed": True, "reviewer": reviewer, "review_time": when, "note": self.note,
                          "based_on": self.base_version, "history": history})
        prov = []
        if self.base_version is not None:
            try:
                prov = list(ds.load_derived(PRODUCT, self.base_version).provenance)
            except DatasetError:
                prov = []
        prov.append(provenance_step("segment-review", {"reviewer": reviewer, "note": self.note,
                                                       "edits": entry["edits"]},
                                    inputs=[f"{PRODUCT} v{self.base_version}"]))
        d = save_segmentation(ds, seg, prov)
        return d

    def _edits_summary(self) -> list:
        out = []
        for e in self._edits:
            e = dict(e)
            if e.get("op") == "reassign" and len(e["cells"]) > 64:
                e["n_cells"] = len(e["cells"])
                e["cells"] = e["cells"][:64] + [["..."]]
            out.append(e)
        return out


# --------------------------------------------------------------------------- pictures
#: Distinct colours for cluster ids (Kelly's 22 colours of maximum contrast, white and black left out).
PALETTE = np.array([
    (242, 243, 244), (243, 195, 0), (135, 86, 146), (243, 132, 0), (161, 202, 241), (190, 0, 50),
    (194, 178, 128), (132, 132, 130), (0, 136, 86), (230, 143, 172), (0, 103, 165), (249, 147, 121),
    (96, 78, 151), (246, 166, 0), (179, 68, 108), (220, 211, 0), (136, 45, 23), (141, 182, 0),
    (101, 69, 34), (226, 88, 34), (43, 61, 38)], np.uint8)[1:]


def cluster_colours(n: int) -> np.ndarray:
    """``n`` distinct uint8 RGB colours (Kelly's palette, then golden-ratio hues beyond 20)."""
    if n <= len(PALETTE):
        return PALETTE[:n].copy()
    import colorsys
    extra = [tuple(int(255 * c) for c in colorsys.hsv_to_rgb((i * 0.618034) % 1.0, 0.65 + 0.3 * (i % 2),
                                                              0.95 - 0.3 * (i % 3 == 2)))
             for i in range(n - len(PALETTE))]
    return np.concatenate([PALETTE, np.array(extra, np.uint8)])


def index_image(index, cell: int = 4, *, lights_down: bool = True, grid: bool = False) -> np.ndarray:
    """The cluster index (V, L) as a picture, one colour per cluster, ``cell`` pixels per image.

    With ``lights_down`` (default, as thesis fig. 6.2, where light elevation makes horizontal
    stripes) rows are lights and columns views: uint8 (L*cell, V*cell, 3); otherwise views down.
    With ``grid``, every cell's last row and column are darkened.
    """
    idx = np.asarray(index)
    if lights_down:
        idx = idx.T
    img = cluster_colours(int(idx.max()) + 1)[idx]
    img = np.repeat(np.repeat(img, cell, axis=0), cell, axis=1)
    if grid and cell >= 3:
        img = img.copy()
        img[cell - 1::cell] = (img[cell - 1::cell] * 0.6).astype(np.uint8)
        img[:, cell - 1::cell] = (img[:, cell - 1::cell] * 0.6).astype(np.uint8)
    return img


def representative_montage(ds, seg: Segmentation, *, columns: int = 8, border: int = 3,
                           scale: float | None = None) -> np.ndarray:
    """The representative images side by side, each framed in its cluster colour; uint8 RGB."""
    from ..colour import to_srgb8
    if scale is None:
        scale = float(seg.params.get("features", {}).get("scale", 1.0))
    D = seg.n_clusters
    cols = max(1, min(columns, D))
    rows = (D + cols - 1) // cols
    H, W = ds.height, ds.width
    th, tw = H + 2 * border, W + 2 * border
    out = np.full((rows * th, cols * tw, 3), 255, np.uint8)
    colours = cluster_colours(D)
    for c, (v, l) in enumerate(seg.representatives):
        r, q = divmod(c, cols)
        tile = out[r * th:(r + 1) * th, q * tw:(q + 1) * tw]
        tile[:] = colours[c]
        tile[border:border + H, border:border + W] = to_srgb8(ds.read_image(int(v), int(l)), scale)
    return out


def segment_path(path, n_clusters="auto", *, progress: Progress | None = None, **kw) -> int:
    """Open the dataset folder ``path`` for appending, segment it, store the result; returns the version.

    A background-job entry point (the GUI's dataset is open read-only); ``**kw`` go to
    :func:`segment_dataset`.
    """
    from ..store import open_dataset
    with open_dataset(path, "a") as ds:
        _, d = segment_dataset(ds, n_clusters, progress=progress, **kw)
    return int(d.version)


def save_review(path, review: SegmentationReview, reviewer: str, note: str | None = None) -> int:
    """Save ``review`` into the dataset folder ``path`` (opened for appending); returns the new version."""
    from ..store import open_dataset
    with open_dataset(path, "a") as ds:
        return int(review.save(ds, reviewer, note).version)


def version_label(derived) -> str:
    """One line describing a stored segmentation version (for lists)."""
    a = derived.attrs
    s = f"v{derived.version}: {a.get('clusters', '?')} clusters"
    if a.get("reviewed"):
        s += f", reviewed by {a.get('reviewer', '?')} {str(a.get('review_time', ''))[:16].replace('T', ' ')}"
    else:
        s += f", computed {str(derived.meta.get('created', ''))[:16].replace('T', ' ')}"
    return s
