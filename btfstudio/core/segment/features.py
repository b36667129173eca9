"""Image features of the segmentation (thesis eqs. 6.1, 6.2): cumulative CIE Lab (D65) histograms, one per
channel (3 × 256 = 768 values by default), computed streaming, one reflectance field at a time, by a Numba
kernel that converts to Lab with a table for the cube root (error < 1e-5 in f, far below one histogram bin)
and bins in the same pass. :func:`lab_cumulative_histograms_reference` is the plain numpy definition the
kernel is tested against. :func:`dataset_features` caches (and resumes) the features of a dataset.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from ..colour import _M_RGB2XYZ, _WHITE_D65
from ..errors import DatasetError, InputError
from ..progress import Progress, report
from .options import DEFAULT_RANGES, SegmentOptions

_D = SegmentOptions()

__all__ = ["DEFAULT_RANGES", "FeatureSpec", "DatasetFeatures", "lab_cumulative_histograms",
           "lab_cumulative_histograms_reference", "estimate_scale", "dataset_features", "features_from_fields",
           "feature_block", "features_from_blocks"]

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


def lab_cumulative_histograms(images, bins: int = _D.bins, *, ranges=DEFAULT_RANGES, window=None,
                              step: int = _D.step, scale: float = 1.0, return_mean_lab: bool = False, mask=None):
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


def lab_cumulative_histograms_reference(images, bins: int = _D.bins, *, ranges=DEFAULT_RANGES, window=None,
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


def features_from_fields(fields, shape, *, bins: int = _D.bins, ranges=DEFAULT_RANGES, window=None,
                         step: int = _D.step, scale: float = 1.0, pca_window: int | None = _D.pca_window,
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


def feature_block(ds, views, *, bins: int = _D.bins, ranges=DEFAULT_RANGES, window=None, step: int = _D.step,
                  scale: float = 1.0, pca_window: int | None = _D.pca_window, mask=None) -> dict:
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


def features_from_blocks(blocks, shape, image_shape, *, bins: int = _D.bins, ranges=DEFAULT_RANGES, window=None,
                         step: int = _D.step, scale: float = 1.0, source: str = "images") -> DatasetFeatures:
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


def dataset_features(ds, *, bins: int = _D.bins, ranges=_D.ranges, window=_D.window, step: int = _D.step,
                     scale=_D.scale, pca_window: int | None = _D.pca_window, prefetch: bool = True, cache: bool = _D.cache,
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
