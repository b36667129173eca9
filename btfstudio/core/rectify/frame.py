"""Rectification of raw frames to head-on sample textures (thesis sec. 3.3, made sub-pixel).

Pipeline for one frame (:func:`rectify_frame`)
----------------------------------------------
1. **Holder detection**, two ways:

   a. *Markers* (:func:`detect_markers`): ``cv2.aruco`` finds the holder's printed markers (on a
      downscaled copy when the frame is large); every marker corner is then refined to sub-pixel
      precision at full resolution by fitting straight lines to the marker's four outer edges (edge
      points located by the gradient centroid across the edge, total-least-squares fit with robust
      reweighting) and intersecting them.
   b. *Hough lines* (:func:`detect_hough`), the thesis method, used when there are no markers: a binary
      image (Otsu threshold), the holder's dark frame band found as the largest dark quadrilateral,
      the Hough transform of its outline, the four main lines, each refined by a least-squares fit to
      sub-pixel edge points, and the corners as the intersections of neighbouring lines.

2. **Homography** from holder millimetres to raw pixels: ``cv2.findHomography`` with outlier rejection
   (RANSAC by default; MAGSAC++ or LMedS on request) and Levenberg-Marquardt refinement on the inliers (markers: 4 points per
   marker); the four line intersections give it directly for the Hough method.
3. **Error estimate**: reprojection residuals (raw px and rectified px) and a predicted registration
   error ``rmse_rect * sqrt(8 / n_points)`` (the homography's 8 parameters averaged over the points).
4. **Warp** (:func:`warp_sample`) of the sample square to ``size x size`` pixels with area-correct
   anti-aliasing: the local Jacobian of output -> raw gives the largest raw footprint of an output pixel;
   the warp supersamples by that factor (bilinear, never skipping a raw pixel) and box-averages back
   with ``INTER_AREA``, so grazing views (where the raw image is denser than the output along one axis)
   do not alias.
5. **Flags** (the frame is then *not* written to the dataset): ``underexposed`` (all black),
   ``no_holder`` (neither markers nor the Hough quadrilateral), ``markers_missing`` (too few markers;
   the Hough fallback was tried), ``saturated`` (too many clipped pixels on the sample), ``blur``
   (edge blur sigma above the limit), ``residual`` (reprojection RMSE above the limit).

Coordinates: holder mm as in :mod:`btfstudio.core.rectify.holder` (origin at the sample centre, +y up); raw and
rectified pixel coordinates in OpenCV's convention (pixel centres at integers). The rectified image's
row 0 is the sample's top edge (y = +a), column 0 its left edge (x = -a), so it follows the dataset
convention (+x = column, +y = up).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..errors import InputError
from .holder import HolderSpec

__all__ = ["RectifyParams", "Detection", "FrameResult", "detect_markers", "detect_hough", "fit_homography",
           "sample_to_output", "warp_sample", "rectify_frame", "to_gray", "apply_h", "FLAG_NAMES",
           "draw_detection", "fit_edges", "edge_blur", "refine_marker_corners"]

FLAG_NAMES = ("underexposed", "no_holder", "markers_missing", "saturated", "blur", "residual", "orientation",
              "unreadable", "not_in_sampling")


# RectifyParams lives in .options (no OpenCV there, so the command line builds its flags cheaply)
from .options import RectifyParams  # noqa: E402


@dataclass
class Detection:
    """Where the holder was found in one frame."""

    method: str                       # "markers" or "hough"
    image_points: np.ndarray          # (n, 2) raw px
    model_points: np.ndarray          # (n, 2) holder mm
    ids: np.ndarray                   # (n,) marker id per point (-1 for Hough corners)
    H: np.ndarray | None = None       # holder mm -> raw px
    inliers: np.ndarray | None = None
    residuals: np.ndarray | None = None   # (n,) raw px
    lines: np.ndarray | None = None   # (4, 3) Hough edge lines a x + b y + c = 0 (unit normal)
    blur_px: float = float("nan")
    markers_found: int = 0
    notes: list = field(default_factory=list)
    line_points: np.ndarray | None = None   # Hough: edge points used per line

    @property
    def n_points(self) -> int:
        return int(len(self.image_points))

    @property
    def rmse_px(self) -> float:
        if self.residuals is None or len(self.residuals) == 0:
            return float("nan")
        r = self.residuals if self.inliers is None else self.residuals[self.inliers]
        return float(np.sqrt(np.mean(r ** 2))) if len(r) else float("nan")


@dataclass
class FrameResult:
    """Result of :func:`rectify_frame`."""

    ok: bool
    flags: list
    method: str
    H: np.ndarray | None
    image: np.ndarray | None
    detection: Detection | None
    stats: dict

    def summary(self) -> dict:
        return {"ok": self.ok, "flags": list(self.flags), "method": self.method,
                "H": None if self.H is None else np.asarray(self.H).tolist(), **self.stats}


# ----------------------------------------------------------------------------- small helpers

def apply_h(H: np.ndarray, pts) -> np.ndarray:
    """Apply a 3x3 homography to (n, 2) points."""
    p = np.asarray(pts, np.float64).reshape(-1, 2)
    q = p @ H[:, :2].T + H[:, 2]
    return q[:, :2] / q[:, 2:3]


def to_gray(image) -> np.ndarray:
    """Float32 grey (H, W) from an (H, W, 3) or (H, W) image (channel mean)."""
    a = np.asarray(image, np.float32)
    if a.ndim == 3:
        if a.shape[2] == 3:
            return cv2.transform(np.ascontiguousarray(a), np.full((1, 3), 1.0 / 3.0, np.float32))
        a = a.mean(axis=2) if a.shape[2] > 1 else a[..., 0]
    return np.ascontiguousarray(a)


def _subsample(a: np.ndarray, n: int = 160) -> np.ndarray:
    """A strided subsample of about n x n pixels (for cheap robust statistics)."""
    return a[:: max(1, a.shape[0] // n), :: max(1, a.shape[1] // n)]


def _to_u8(gray: np.ndarray) -> tuple[np.ndarray, float]:
    hi = float(np.percentile(_subsample(gray), 99.5))
    hi = hi if hi > 1e-6 else 1.0
    return cv2.convertScaleAbs(gray, alpha=255.0 / hi), hi


def _downscale(gray: np.ndarray, max_side: int) -> tuple[np.ndarray, float]:
    h, w = gray.shape
    if max_side <= 0 or max(h, w) <= max_side:
        return gray, 1.0
    f = max_side / max(h, w)
    small = cv2.resize(gray, (max(1, int(round(w * f))), max(1, int(round(h * f)))), interpolation=cv2.INTER_AREA)
    # exact scale per axis: pixel centres map as x_small = (x + 0.5) * fx - 0.5
    return small, small.shape[1] / w


def _up(points_small: np.ndarray, f: float) -> np.ndarray:
    return (np.asarray(points_small, np.float64) + 0.5) / f - 0.5


def _intersect(l1, l2) -> np.ndarray:
    p = np.cross(l1, l2)
    if abs(p[2]) < 1e-12:
        return np.array([np.nan, np.nan])
    return p[:2] / p[2]


def fit_edges(gray: np.ndarray, p0: np.ndarray, p1: np.ndarray, normal: np.ndarray, half_range: np.ndarray,
              n_along: int = 32, n_across: int = 21, t_lo=0.1, t_hi=0.9, robust_iters: int = 3):
    """Fit straight dark-to-bright edges near E segments at once, to sub-pixel precision.

    For each segment ``p0[e] -> p1[e]`` (raw px), ``n_along`` profiles are sampled across it along
    ``normal[e]`` (unit, pointing to the bright side) over ``±half_range[e]`` px with bilinear
    interpolation; the edge point of each profile is the centroid of its positive gradient lobe
    (unbiased for a symmetric blur), and a total-least-squares line with Tukey reweighting is fitted
    to the points.

    Returns
    -------
    lines : (E, 3)
        ``a x + b y + c = 0`` with unit normal (a, b) pointing to the bright side; NaN where too few points.
    sigma : (E,)
        Median edge blur sigma estimate (px): step contrast / (max gradient * sqrt(2 pi)).
    n_used : (E,)
        Profiles kept.
    """
    p0 = np.asarray(p0, np.float64).reshape(-1, 2)
    p1 = np.asarray(p1, np.float64).reshape(-1, 2)
    nrm = np.asarray(normal, np.float64).reshape(-1, 2)
    hr = np.asarray(half_range, np.float64).reshape(-1)
    E = len(p0)
    t_lo = np.broadcast_to(np.asarray(t_lo, np.float64), (E,))
    t_hi = np.broadcast_to(np.asarray(t_hi, np.float64), (E,))
    u = np.linspace(0, 1, n_along)
    t = t_lo[:, None] + (t_hi - t_lo)[:, None] * u[None]                      # (E, k)
    base = p0[:, None] + t[..., None] * (p1 - p0)[:, None]                    # (E, k, 2)
    sn = np.linspace(-1, 1, n_across)
    off = hr[:, None] * sn[None]                                              # (E, m)
    xy = base[:, :, None, :] + off[:, None, :, None] * nrm[:, None, None, :]  # (E, k, m, 2)
    mx = xy[..., 0].reshape(E * n_along, n_across).astype(np.float32)
    my = xy[..., 1].reshape(E * n_along, n_across).astype(np.float32)
    prof = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.reshape(E, n_along, n_across).astype(np.float64)
    step = (2 * hr / (n_across - 1))[:, None, None]
    g = np.diff(prof, axis=2) / step
    sm = 0.5 * (off[:, 1:] + off[:, :-1])[:, None, :]                        # (E, 1, m-1)
    gp = np.clip(g, 0, None)
    gmax = gp.max(axis=2, keepdims=True)
    gw = np.clip(gp - 0.15 * gmax, 0, None)
    sw = gw.sum(axis=2)
    d = (gw * sm).sum(axis=2) / np.maximum(sw, 1e-12)                         # (E, k) offset of the edge
    lo = prof[:, :, :2].mean(axis=2)
    hi = prof[:, :, -2:].mean(axis=2)
    contrast = hi - lo
    sigma = contrast / np.maximum(gmax[..., 0] * math.sqrt(2 * math.pi), 1e-12)
    medc = np.median(contrast, axis=1, keepdims=True)
    w = ((sw > 0) & (contrast > 0.3 * np.abs(medc))).astype(np.float64)
    pts = base + d[..., None] * nrm[:, None, :]                               # (E, k, 2)
    lines = np.full((E, 3), np.nan)
    for it in range(robust_iters + 1):
        ws = w.sum(axis=1)
        m = (pts * w[..., None]).sum(axis=1) / np.maximum(ws, 1e-12)[:, None]
        q = pts - m[:, None]
        cxx = (w * q[..., 0] ** 2).sum(1)
        cyy = (w * q[..., 1] ** 2).sum(1)
        cxy = (w * q[..., 0] * q[..., 1]).sum(1)
        ang = 0.5 * np.arctan2(2 * cxy, cxx - cyy)                            # major axis direction
        nx, ny = -np.sin(ang), np.cos(ang)
        flip = (nx * nrm[:, 0] + ny * nrm[:, 1]) < 0
        nx, ny = np.where(flip, -nx, nx), np.where(flip, -ny, ny)
        c = -(nx * m[:, 0] + ny * m[:, 1])
        lines = np.stack([nx, ny, c], axis=1)
        if it == robust_iters:
            break
        r = pts[..., 0] * nx[:, None] + pts[..., 1] * ny[:, None] + c[:, None]
        valid = w > 0
        rm = np.where(valid, np.abs(r), np.nan)
        mad = np.nanmedian(rm, axis=1) * 1.4826 + 0.02
        cut = 3.5 * mad[:, None]
        w = np.where(valid & (np.abs(r) < cut), (1 - (r / cut) ** 2) ** 2, 0.0)
    n_used = (w > 0).sum(axis=1)
    lines[n_used < 4] = np.nan
    sig = np.where(w > 0, sigma, np.nan)
    with np.errstate(all="ignore"):
        sig_med = np.nanmedian(np.where(n_used[:, None] > 0, sig, 0.0), axis=1)
        r = pts[..., 0] * lines[:, 0:1] + pts[..., 1] * lines[:, 1:2] + lines[:, 2:3]
        fit_edges.last_rms = np.sqrt((w * r ** 2).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-12))
    return lines, sig_med, n_used


def edge_blur(gray: np.ndarray, p0, p1, normal, inner_px, outer_px, n_along: int = 16, n_across: int = 41) -> float:
    """Blur sigma (px) of dark-to-bright edges from profiles reaching the plateaus on both sides.

    The contrast is measured between the plateaus ``inner_px`` inside (dark side) and ``outer_px``
    outside (bright side), the slope at its steepest: sigma = contrast / (max gradient * sqrt(2 pi)) for a
    Gaussian-blurred step. Returns the median over all profiles of all edges.
    """
    p0 = np.asarray(p0, np.float64).reshape(-1, 2)
    p1 = np.asarray(p1, np.float64).reshape(-1, 2)
    nrm = np.asarray(normal, np.float64).reshape(-1, 2)
    E = len(p0)
    inner = np.broadcast_to(np.asarray(inner_px, np.float64), (E,))
    outer = np.broadcast_to(np.asarray(outer_px, np.float64), (E,))
    t = np.linspace(0.2, 0.8, n_along)
    base = p0[:, None] + t[None, :, None] * (p1 - p0)[:, None]
    off = -inner[:, None] + (inner + outer)[:, None] * np.linspace(0, 1, n_across)[None]
    xy = base[:, :, None, :] + off[:, None, :, None] * nrm[:, None, None, :]
    prof = cv2.remap(gray, xy[..., 0].reshape(E * n_along, -1).astype(np.float32),
                     xy[..., 1].reshape(E * n_along, -1).astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).reshape(E, n_along, n_across).astype(np.float64)
    step = ((inner + outer) / (n_across - 1))[:, None]
    gmax = (np.diff(prof, axis=2) / step[..., None]).max(axis=2)
    contrast = prof[:, :, -2:].mean(axis=2) - prof[:, :, :2].mean(axis=2)
    ok = (gmax > 0) & (contrast > 0)
    if not ok.any():
        return float("nan")
    return float(np.median(contrast[ok] / (gmax[ok] * math.sqrt(2 * math.pi))))


def _quad_edges(c: np.ndarray):
    """For quads (Q, 4, 2): segment ends (Q*4, 2) x2, outward unit normals (Q*4, 2), depth (Q*4,)."""
    c = np.asarray(c, np.float64).reshape(-1, 4, 2)
    p0 = c
    p1 = np.roll(c, -1, axis=1)
    d = p1 - p0
    L = np.linalg.norm(d, axis=2, keepdims=True)
    n = np.stack([d[..., 1], -d[..., 0]], axis=2) / np.maximum(L, 1e-9)
    centre = c.mean(axis=1, keepdims=True)
    mid = 0.5 * (p0 + p1)
    s = np.sign(np.sum(n * (mid - centre), axis=2, keepdims=True))
    n = n * np.where(s == 0, 1, s)
    opp = 0.5 * (np.roll(c, -2, axis=1) + np.roll(c, -3, axis=1))
    depth = np.abs(np.sum(n * (opp - mid), axis=2))
    return p0.reshape(-1, 2), p1.reshape(-1, 2), n.reshape(-1, 2), depth.reshape(-1), L.reshape(-1)


def _intersect_quads(lines: np.ndarray) -> np.ndarray:
    """Corners (Q, 4, 2) of quads from their edge lines (Q*4, 3): corner i = edge i-1 x edge i."""
    l = lines.reshape(-1, 4, 3)
    prev = np.roll(l, 1, axis=1)
    p = np.cross(prev, l)
    with np.errstate(all="ignore"):
        return p[..., :2] / p[..., 2:3]


# ----------------------------------------------------------------------------- markers

_DETECTORS: dict = {}


def _aruco_detector(spec: HolderSpec):
    key = spec.dictionary
    if key not in _DETECTORS:
        p = cv2.aruco.DetectorParameters()
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        p.minMarkerPerimeterRate = 0.01
        p.polygonalApproxAccuracyRate = 0.05
        _DETECTORS[key] = cv2.aruco.ArucoDetector(spec.aruco_dictionary(), p)
    return _DETECTORS[key]


def refine_marker_corners(gray: np.ndarray, quads: np.ndarray, nmod: int, iterations: int = 2):
    """Refine marker corners (Q, 4, 2; TL, TR, BR, BL raw px) by fitting each marker's four outer edges.

    The search range across an edge is 0.7 module (the marker's black border is one module wide, so no
    other edge is reached). Returns (refined (Q, 4, 2), ok (Q,), blur sigma (Q,)); markers whose fit
    failed or moved implausibly keep their input corners with ok False.
    """
    c = np.asarray(quads, np.float64).reshape(-1, 4, 2).copy()
    Q = len(c)
    ok = np.ones(Q, bool)
    sig = np.full(Q, np.nan)
    margin = max(0.08, 0.6 / nmod)
    for _ in range(max(1, iterations)):
        p0, p1, n, depth, L = _quad_edges(c)
        module = depth / nmod
        hr = np.clip(0.7 * module, 1.25, 6.0)
        lines, s, nu = fit_edges(gray, p0, p1, n, hr, n_along=24, n_across=17, t_lo=margin, t_hi=1 - margin)
        new = _intersect_quads(lines)
        move = np.linalg.norm(new - c, axis=2).max(axis=1)
        size = L.reshape(Q, 4).min(axis=1)
        good = np.all(np.isfinite(new.reshape(Q, -1)), axis=1) & (move < np.maximum(1.0, 0.6 * size / nmod)) \
            & (size >= 4)
        ok &= good
        c[good] = new[good]
        sig = np.nanmedian(s.reshape(Q, 4), axis=1) if np.any(np.isfinite(s)) else sig
    return c, ok, sig


def detect_markers(gray: np.ndarray, spec: HolderSpec = HolderSpec(), params: RectifyParams = RectifyParams()):
    """Find the holder's ArUco markers with sub-pixel corners.

    Returns a :class:`Detection` (``H`` not yet fitted) or None when no marker is found.
    """
    g = to_gray(gray)
    small, f = _downscale(g, params.detect_max_side)
    u8, _ = _to_u8(small)
    corners, ids, _rej = _aruco_detector(spec).detectMarkers(u8)
    if ids is None or len(ids) == 0:
        return None
    ids = ids.ravel()
    model = spec.marker_corners_mm()
    keep = [(c.reshape(4, 2), int(i)) for c, i in zip(corners, ids) if int(i) in model]
    # a duplicate id is a misdetection: drop all copies
    counts = {}
    for _, i in keep:
        counts[i] = counts.get(i, 0) + 1
    keep = [(c, i) for c, i in keep if counts[i] == 1]
    if not keep:
        return None
    nmod = spec.aruco_dictionary().markerSize + 2
    quads = np.stack([_up(c, f) for c, _ in keep])
    mids = [i for _, i in keep]
    notes = []
    sigma = float("nan")
    if params.refine == "lines":
        quads, ok, sig = refine_marker_corners(g, quads, nmod, params.refine_iterations)
        for i, o in zip(mids, ok):
            if not o:
                notes.append(f"marker {i}: edge refinement failed, marker left out")
        if ok.any():
            p0, p1, n, depth, L = _quad_edges(quads[ok])
            module = depth / nmod
            px_per_mm = module * nmod / spec.marker_mm
            sigma = edge_blur(g, p0, p1, n, 0.5 * module, np.maximum(0.5 * spec.quiet_mm * px_per_mm, 1.0))
        if not ok.all():
            # an unrefined corner is ~1 px off: leave such markers out rather than dilute the fit
            quads = quads[ok]
            mids = [i for i, o in zip(mids, ok) if o]
            if not mids:
                return None
    elif params.refine == "subpix":
        for q in range(len(quads)):
            c = quads[q]
            side = np.min(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1))
            win = int(np.clip(side / nmod * 0.6, 2, 8))
            cc = c.astype(np.float32).reshape(-1, 1, 2)
            cv2.cornerSubPix(g, cc, (win, win), (-1, -1),
                             (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 0.005))
            quads[q] = cc.reshape(4, 2)
    img_pts = list(quads)
    mod_pts = [model[i] for i in mids]
    pid = [i for i in mids for _ in range(4)]
    det = Detection(method="markers", image_points=np.concatenate(img_pts), model_points=np.concatenate(mod_pts),
                    ids=np.array(pid), markers_found=len(mids), notes=notes, blur_px=sigma)
    return det


# ----------------------------------------------------------------------------- Hough (thesis 3.3)

def _order_quad(pts: np.ndarray) -> np.ndarray:
    """Order 4 image points clockwise on screen (row down), starting with the top-left-most."""
    c = pts.mean(axis=0)
    ang = np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0])
    o = pts[np.argsort(ang)]          # increasing angle with y down = clockwise on screen
    start = int(np.argmin(o[:, 0] + o[:, 1]))
    return np.roll(o, -start, axis=0)


def _hough_peaks(edges: np.ndarray, n: int = 4, theta_res: float = np.pi / 720):
    """The n strongest distinct lines (rho, theta) of a binary edge map (non-maximum suppression)."""
    lines = cv2.HoughLines(edges, 1, theta_res, threshold=max(10, int(0.02 * max(edges.shape))))
    if lines is None:
        return []
    lines = lines[:, 0, :]
    out = []
    for rho, th in lines:   # sorted by votes, strongest first
        ok = True
        for r2, t2 in out:
            dt = abs((th - t2 + np.pi / 2) % np.pi - np.pi / 2)
            # same line if nearly the same angle and close rho (handle the rho sign flip at theta ~ 0/pi)
            same_dir = abs(th - t2) < np.pi / 2
            dr = abs(rho - r2) if same_dir else abs(rho + r2)
            if dt < np.radians(8) and dr < 0.05 * max(edges.shape):
                ok = False
                break
        if ok:
            out.append((float(rho), float(th)))
        if len(out) == n:
            break
    return out


def detect_hough(gray: np.ndarray, spec: HolderSpec = HolderSpec(), params: RectifyParams = RectifyParams(),
                 hint_H: np.ndarray | None = None):
    """The thesis method: binary image, Hough lines of the holder's dark frame edge, their intersections.

    Parameters
    ----------
    gray : (H, W) float
    spec : HolderSpec
    params : RectifyParams
    hint_H : (3, 3), optional
        A rough holder-mm -> raw-px homography (a nominal camera model, or another frame of the same
        view) that fixes which image corner is which: without markers the square frame has a four-fold
        symmetry. Without it the holder is assumed upright in the image (+y up within ±45°).

    Returns a :class:`Detection` with ``H`` fitted, or None when no holder frame is found.
    """
    g = to_gray(gray)
    small, f = _downscale(g, min(params.detect_max_side or 1000, 1000))
    u8, _ = _to_u8(small)
    u8 = cv2.GaussianBlur(u8, (3, 3), 0)
    _t, binary = cv2.threshold(u8, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)   # dark = 255
    n, lab, stats, _c = cv2.connectedComponentsWithStats(binary, connectivity=8)
    h, w = binary.shape
    best, best_area = None, 0.0
    for k in range(1, n):
        x, y, bw, bh, area = stats[k]
        if x == 0 or y == 0 or x + bw >= w or y + bh >= h:
            continue        # touches the image border: background, not the frame
        if bw * bh < 0.005 * h * w:
            continue
        mask = (lab[y:y + bh, x:x + bw] == k).astype(np.uint8)
        cnts, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cnt = max(cnts, key=cv2.contourArea)
        hull = cv2.convexHull(cnt)
        ha = cv2.contourArea(hull)
        if ha <= best_area:
            continue
        if cv2.contourArea(cnt) < 0.9 * ha:
            continue
        approx = cv2.approxPolyDP(hull, 0.02 * cv2.arcLength(hull, True), True)
        if len(approx) != 4:
            continue
        best, best_area = (cnt + np.array([x, y]), approx.reshape(4, 2) + np.array([x, y])), ha
    if best is None:
        return None
    cnt, quad = best
    outline = np.zeros_like(binary)
    cv2.drawContours(outline, [cnt], -1, 255, 1)
    peaks = _hough_peaks(outline, 4)
    if len(peaks) < 4:
        return None
    lines_small = np.array([[math.cos(t), math.sin(t), -r] for r, t in peaks])
    # corners: intersections of each line with its two neighbours (the lines nearest each quad side)
    # order the lines around the quad by the angle of their closest points to the quad centre
    qc = quad.mean(axis=0)
    foot = np.array([qc - (l[:2] @ qc + l[2]) * l[:2] for l in lines_small])
    order = np.argsort(np.arctan2(foot[:, 1] - qc[1], foot[:, 0] - qc[0]))
    lines_small = lines_small[order]
    corners_small = np.array([_intersect(lines_small[i - 1], lines_small[i]) for i in range(4)])
    if not np.all(np.isfinite(corners_small)):
        return None
    # least-squares line fit to the outline pixels that voted for each Hough line (downscaled image)
    opts = cnt.reshape(-1, 2).astype(np.float64)
    fitted = []
    for l in lines_small:
        r = np.abs(opts @ l[:2] + l[2])
        near = opts[r < 2.0]
        if len(near) < 10:
            fitted.append(l)
            continue
        m = near.mean(axis=0)
        q = near - m
        ev, evec = np.linalg.eigh(q.T @ q)
        nn = evec[:, 0]
        fitted.append(np.array([nn[0], nn[1], -nn @ m]))
    corners_small2 = np.array([_intersect(fitted[i - 1], fitted[i]) for i in range(4)])
    if params.hough_refine and np.all(np.isfinite(corners_small2)) \
            and np.max(np.abs(corners_small2 - corners_small)) < 0.05 * max(h, w):
        corners_small = corners_small2
    # refine the four lines at full resolution by least-squares fits to sub-pixel edge points
    corners = _up(corners_small, f)
    lines = np.array([[l[0], l[1], l[2] / f + 0.5 * (1 - 1 / f) * (l[0] + l[1])] for l in lines_small])
    sig = np.full(4, np.nan)
    for it in range(max(2, params.refine_iterations + 1) if params.hough_refine else 0):
        p0, p1, nrm, depth, L = _quad_edges(corners)
        if np.any(L < 8):
            return None
        px_per_mm = depth / (2 * spec.frame_outer_mm)
        room = min(spec.quiet_mm, spec.frame_mm) if spec.quiet_mm > 0 else spec.frame_mm
        hr = np.clip(0.45 * room * px_per_mm, 1.25, 10.0)
        if it == 0:
            hr = np.maximum(hr, np.minimum(2.5 / f, 0.8 * room * px_per_mm))
        lines, sig, nu = fit_edges(g, p0, p1, nrm, hr, n_along=int(np.clip(L.max() / 3, 32, 256)), n_across=21,
                                   t_lo=0.05, t_hi=0.95)
        line_rms, line_n = fit_edges.last_rms.copy(), nu.copy()
        new = _intersect_quads(lines)[0]
        if not np.all(np.isfinite(new)):
            return None
        corners = new
    p0, p1, nrm, depth, L = _quad_edges(corners)
    px_per_mm = depth / (2 * spec.frame_outer_mm)
    blur = edge_blur(g, p0, p1, nrm, np.maximum(0.5 * spec.frame_mm * px_per_mm, 1.0),
                     np.maximum(0.5 * spec.quiet_mm * px_per_mm, 1.0))
    img_quad = _order_quad(corners)
    model = spec.edge_corners_mm()
    cands = [np.roll(img_quad, -k, axis=0) for k in range(4)]
    if hint_H is not None:
        pred = apply_h(np.asarray(hint_H, np.float64), model)
        k = int(np.argmin([np.sum((c - pred) ** 2) for c in cands]))
    else:
        k = 0       # upright: the top-left-most image corner is the holder's TL
    img = cands[k]
    H = cv2.getPerspectiveTransform(model.astype(np.float32), img.astype(np.float32)).astype(np.float64)
    if not params.hough_refine:
        line_rms, line_n = np.full(4, np.nan), np.zeros(4, int)
    det = Detection(method="hough", image_points=img, model_points=model, ids=-np.ones(4, int), H=H,
                    inliers=np.ones(4, bool), residuals=np.asarray(line_rms, float), lines=np.asarray(lines),
                    blur_px=blur, markers_found=0, line_points=np.asarray(line_n))
    return det


# ----------------------------------------------------------------------------- homography

def fit_homography(det: Detection, params: RectifyParams = RectifyParams()) -> Detection:
    """Fit ``det.H`` (holder mm -> raw px) with outlier rejection, and the per-point residuals."""
    src = det.model_points.astype(np.float64)
    dst = det.image_points.astype(np.float64)
    if len(src) < 4:
        raise InputError("homography", "at least 4 point correspondences", f"{len(src)}")
    method = {"magsac": cv2.USAC_MAGSAC, "ransac": cv2.RANSAC, "lmeds": cv2.LMEDS, "none": 0}[params.ransac]
    if len(src) < 8:
        method = 0
    H, mask = cv2.findHomography(src, dst, method, params.ransac_threshold_px, maxIters=2000, confidence=0.999)
    if H is None and method not in (0, cv2.RANSAC):
        H, mask = cv2.findHomography(src, dst, cv2.RANSAC, params.ransac_threshold_px)
    if H is None:
        det.H = None
        return det
    inl = mask.ravel().astype(bool) if mask is not None else np.ones(len(src), bool)
    if method != 0 and inl.sum() >= 4:
        # final least-squares fit on the inliers (OpenCV refines with LM; redo plainly for determinism)
        H2, _ = cv2.findHomography(src[inl], dst[inl], 0)
        if H2 is not None:
            H = H2
    H = H / H[2, 2]
    det.H = H
    det.inliers = inl
    det.residuals = np.linalg.norm(apply_h(H, src) - dst, axis=1)
    return det


# ----------------------------------------------------------------------------- warp

def sample_to_output(spec: HolderSpec, size: int, margin_mm: float = 0.0) -> np.ndarray:
    """3x3 matrix from holder mm to rectified output px (row 0 = top edge y = +a + margin)."""
    a = spec.sample_mm / 2 + margin_mm
    s = size / (2 * a)
    return np.array([[s, 0.0, a * s - 0.5], [0.0, -s, a * s - 0.5], [0.0, 0.0, 1.0]])


def _jacobian_at(M: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Largest singular value of the Jacobian of homography ``M`` at (n, 2) points."""
    p = np.c_[np.asarray(pts, np.float64).reshape(-1, 2), np.ones(len(pts))]
    q = p @ M.T
    w = q[:, 2]
    x, y = q[:, 0] / w, q[:, 1] / w
    J = np.empty((len(w), 2, 2))
    J[:, 0, 0] = (M[0, 0] - x * M[2, 0]) / w
    J[:, 0, 1] = (M[0, 1] - x * M[2, 1]) / w
    J[:, 1, 0] = (M[1, 0] - y * M[2, 0]) / w
    J[:, 1, 1] = (M[1, 1] - y * M[2, 1]) / w
    return np.linalg.svd(J, compute_uv=False)[:, 0]


def _jacobian_scale(M: np.ndarray, size: int) -> float:
    """Largest singular value of d(raw)/d(out) over a grid of output points."""
    g = np.linspace(-0.5, size - 0.5, 5)
    U, V = np.meshgrid(g, g)
    return float(np.max(_jacobian_at(M, np.c_[U.ravel(), V.ravel()])))


def warp_sample(image: np.ndarray, H: np.ndarray, size: int, spec: HolderSpec = HolderSpec(),
                supersample: int = 0, max_supersample: int = 6, margin_mm: float = 0.0,
                interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Warp the sample square of a raw frame to a head-on ``size x size`` image, anti-aliased.

    Parameters
    ----------
    image : (H, W, C) or (H, W) float
    H : (3, 3)
        Holder mm -> raw px.
    size : int
    supersample : int
        0 = automatic: ``ceil`` of the largest raw-pixel footprint of an output pixel (local Jacobian),
        capped by ``max_supersample``; each output pixel is the box average of ``s x s`` bilinear samples,
        spaced at most one raw pixel apart (area-correct, no aliasing at grazing views).
    margin_mm : float
        Include this much holder around the sample.
    """
    R = sample_to_output(spec, size, margin_mm)
    M = np.asarray(H, np.float64) @ np.linalg.inv(R)       # out px -> raw px
    if supersample <= 0:
        s = int(np.clip(math.ceil(_jacobian_scale(M, size) - 1e-6), 1, max_supersample))
    else:
        s = int(supersample)
    img = np.asarray(image, np.float32)
    if s > 1:
        S = np.array([[1.0 / s, 0, 0.5 / s - 0.5], [0, 1.0 / s, 0.5 / s - 0.5], [0, 0, 1]])
        big = cv2.warpPerspective(img, M @ S, (size * s, size * s), flags=interpolation | cv2.WARP_INVERSE_MAP,
                                  borderMode=cv2.BORDER_REPLICATE)
        out = cv2.resize(big, (size, size), interpolation=cv2.INTER_AREA)
    else:
        out = cv2.warpPerspective(img, M, (size, size), flags=interpolation | cv2.WARP_INVERSE_MAP,
                                  borderMode=cv2.BORDER_REPLICATE)
    if img.ndim == 3 and out.ndim == 2:
        out = out[..., None]
    return out


def _print_check(gray: np.ndarray, H: np.ndarray, spec: HolderSpec, n: int = 24) -> float:
    """Relative contrast between the white board just outside the frame edge and the dark frame band,
    sampled where the homography says they are: (white - dark) / white, about 1 - black/white (0.96)
    for a correct fit and near 0 (or negative) for a wrong one."""
    a_dark = spec.sample_mm / 2 + 0.5 * spec.frame_mm
    a_white = spec.frame_outer_mm + 0.5 * spec.quiet_mm
    t = np.linspace(-0.8, 0.8, n)

    def ring(a):
        return np.concatenate([np.c_[t * a, np.full(n, a)], np.c_[t * a, np.full(n, -a)],
                               np.c_[np.full(n, a), t * a], np.c_[np.full(n, -a), t * a]])
    vals = []
    for a in (a_dark, a_white):
        p = apply_h(H, ring(a)).astype(np.float32)
        v = cv2.remap(gray, p[:, 0].reshape(1, -1), p[:, 1].reshape(1, -1), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        vals.append(float(np.median(v)))
    dark, white = vals
    return (white - dark) / white if white > 1e-9 else 0.0


# ----------------------------------------------------------------------------- one frame

def rectify_frame(image: np.ndarray, *, spec: HolderSpec = HolderSpec(), params: RectifyParams = RectifyParams(),
                  saturated: np.ndarray | None = None, hint_H: np.ndarray | None = None,
                  warp: bool = True, lens=None) -> FrameResult:
    """Detect the holder, fit the homography, estimate the error, flag problems and warp one frame.

    Parameters
    ----------
    image : (H, W, 3) float
        Linear frame (1 = white level), e.g. :attr:`btfstudio.core.rectify.raw.RawFrame.image`.
    spec, params
        Holder and knobs.
    saturated : (H, W) bool, optional
        Clipped pixels (:attr:`RawFrame.saturated`); default: pixels >= 0.98.
    hint_H : (3, 3), optional
        Rough homography fixing the corner order for the Hough method (see :func:`detect_hough`).
    warp : bool
        Produce the rectified image (for ok frames).
    lens : LensModel, optional
        The camera's lens distortion (:mod:`btfstudio.core.rectify.lens`): the frame (and ``saturated``)
        is undistorted first, so detection, the homography (holder mm -> *ideal* raw px) and the warp
        see straight edges.

    Returns
    -------
    FrameResult
        ``ok`` is False with ``flags`` set whenever the frame must not enter the dataset; ``image`` is then
        None (never a silently mis-rectified texture).
    """
    params.check()
    t0 = time.perf_counter()
    img = np.asarray(image, np.float32)
    if img.ndim not in (2, 3) or img.shape[0] < 8 or img.shape[1] < 8:
        raise InputError("frame", "an (H, W, 3) image of at least 8x8 px", f"shape {img.shape}")
    undistorted = lens is not None and not lens.identity
    if undistorted:
        img = lens.undistort_image(img)
        if saturated is not None:
            saturated = lens.undistort_image(np.asarray(saturated, bool))
    gray = to_gray(img)
    flags: list[str] = []
    stats: dict = {"raw_height": int(gray.shape[0]), "raw_width": int(gray.shape[1]), "undistorted": undistorted}
    signal = float(np.percentile(_subsample(gray, 256), 99.9))
    stats["signal"] = signal
    if not np.isfinite(signal) or signal < params.min_signal:
        flags.append("underexposed")
        stats["seconds"] = time.perf_counter() - t0
        return FrameResult(False, flags, "none", None, None, None, stats)

    det = None
    method = "none"
    if params.method in ("auto", "markers"):
        det = detect_markers(gray, spec, params)
        if det is not None and det.markers_found >= params.min_markers:
            det = fit_homography(det, params)
            method = "markers"
            if det.H is None:
                stats["markers_found"] = det.markers_found
                det, method = None, "none"
        else:
            stats["markers_found"] = 0 if det is None else det.markers_found
            det = None
    if det is None and params.method in ("auto", "hough"):
        if params.method == "auto":
            flags.append("markers_missing")
        det = detect_hough(gray, spec, params, hint_H=hint_H)
        method = "hough" if det is not None else "none"
    if det is None or det.H is None:
        if params.method == "markers":
            flags.append("markers_missing")
        flags.append("no_holder")
        stats["seconds"] = time.perf_counter() - t0
        return FrameResult(False, flags, method, None, None, det, stats)
    if method == "hough" and "markers_missing" in flags:
        flags.remove("markers_missing")       # the fallback worked: reported as the method, not a flag
        stats["fallback"] = "hough"

    H = det.H
    R = sample_to_output(spec, params.size, params.margin_mm)
    stats["markers_found"] = int(det.markers_found)
    stats["points"] = int(det.n_points)
    stats["inliers"] = int(det.inliers.sum()) if det.inliers is not None else det.n_points
    stats["residual_rmse_px"] = det.rmse_px if method == "markers" else float("nan")
    if method == "markers":
        inl = det.inliers if det.inliers is not None else np.ones(det.n_points, bool)
        Hinv = np.linalg.inv(H)
        back = apply_h(R @ Hinv, det.image_points[inl])
        truth = apply_h(R, det.model_points[inl])
        rr = np.linalg.norm(back - truth, axis=1)
        rms = float(np.sqrt(np.mean(rr ** 2)))
        stats["residual_rmse_rect_px"] = rms
        dof = max(1, 2 * len(rr) - 8)
        sigma = rms * math.sqrt(2 * len(rr) / dof)
        stats["registration_estimate_px"] = float(sigma * math.sqrt(8.0 / (2 * len(rr))))
    else:
        # Hough: RMS of the sub-pixel edge points about their fitted lines (raw px); a line's offset is
        # known to rms / sqrt(n); the corners (and so the registration) inherit about sqrt(2) of that,
        # scaled to rectified px by the output / raw resolution at the sample
        rms = det.residuals
        n_pts = det.line_points if det.line_points is not None else np.zeros(4)
        if np.all(np.isfinite(rms)) and np.all(n_pts > 0):
            stats["residual_rmse_px"] = float(np.sqrt(np.mean(rms ** 2)))
            corner_sigma = float(np.sqrt(2.0 * np.mean(rms ** 2 / n_pts)))
            M = H @ np.linalg.inv(R)
            raw_per_out = float(np.mean(_jacobian_at(M, np.array([[params.size / 2, params.size / 2]]))))
            stats["registration_estimate_px"] = corner_sigma / max(raw_per_out, 1e-9)
        else:
            stats["registration_estimate_px"] = float("nan")
        stats["residual_rmse_rect_px"] = float("nan")
    stats["blur_px"] = float(det.blur_px)

    # geometry sanity: the sample must project inside the frame, with positive orientation
    sc = apply_h(H, spec.sample_corners_mm())
    h, w = gray.shape
    inside = np.all((sc[:, 0] > -0.5) & (sc[:, 0] < w - 0.5) & (sc[:, 1] > -0.5) & (sc[:, 1] < h - 0.5))
    if not inside:
        flags.append("no_holder")
        stats["note"] = "the sample square does not lie inside the frame"

    if np.isfinite(stats["residual_rmse_px"]) and stats["residual_rmse_px"] > params.max_residual_px:
        flags.append("residual")
    if inside and "no_holder" not in flags:
        contrast = _print_check(gray, H, spec)
        stats["print_contrast"] = contrast
        if not contrast > 0.25:
            # the dark frame band and the white board are not where the homography puts them
            flags.append("residual")
            stats["note"] = "holder print check failed: frame band / board contrast " + f"{contrast:.2f}"
    if np.isfinite(det.blur_px) and det.blur_px > params.max_blur_px:
        flags.append("blur")

    # saturation inside the sample area (computed on the sample's bounding box only)
    sat_in = 0.0
    if inside:
        x0, y0 = np.floor(sc.min(axis=0)).astype(int)
        x1, y1 = np.ceil(sc.max(axis=0)).astype(int) + 1
        x0, y0 = max(0, x0), max(0, y0)
        x1, y1 = min(w, x1), min(h, y1)
        if saturated is None:
            crop = img[y0:y1, x0:x1]
            satc = (np.maximum(np.maximum(crop[..., 0], crop[..., 1]), crop[..., 2]) if crop.ndim == 3
                    else crop) >= 0.98
        else:
            satc = np.asarray(saturated, bool)[y0:y1, x0:x1]
        m = np.zeros(satc.shape, np.uint8)
        cv2.fillConvexPoly(m, np.round(sc - [x0, y0]).astype(np.int32), 1)
        cnt = int(np.count_nonzero(m))
        sat_in = float(np.count_nonzero(satc & m.astype(bool))) / max(1, cnt)
    stats["saturated_fraction"] = sat_in
    if sat_in > params.max_saturated_fraction:
        flags.append("saturated")

    ok = not flags
    out = None
    if ok and warp:
        out = warp_sample(img, H, params.size, spec, params.supersample, params.max_supersample, params.margin_mm)
    stats["seconds"] = time.perf_counter() - t0
    return FrameResult(ok, flags, method, H, out, det, stats)


# ----------------------------------------------------------------------------- pictures

def draw_detection(image: np.ndarray, det: Detection | None, spec: HolderSpec = HolderSpec(),
                   exposure: float | None = None, max_side: int = 960) -> np.ndarray:
    """An 8-bit sRGB picture of a raw frame with what was detected drawn on it.

    Markers: green outlines and ids at the refined corners; Hough: the four edge lines in orange and
    their corners; the sample square under the fitted homography in cyan. ``exposure`` scales the linear
    frame (default: its 99.5th percentile maps to white). The picture is downscaled to ``max_side``.
    """
    from ..colour import to_srgb8
    img = np.asarray(image, np.float32)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if exposure is None:
        hi = float(np.percentile(_subsample(to_gray(img)), 99.5))
        exposure = 1.0 / hi if hi > 1e-6 else 1.0
    s = min(1.0, max_side / max(img.shape[:2]))
    if s < 1.0:
        img = cv2.resize(img, (int(round(img.shape[1] * s)), int(round(img.shape[0] * s))),
                         interpolation=cv2.INTER_AREA)
    pic = np.ascontiguousarray(to_srgb8(img, exposure))
    if det is None:
        return pic

    def P(pts):
        return np.round((np.asarray(pts) + 0.5) * s - 0.5).astype(np.int32)

    th = max(1, int(round(2 * s + 0.5)))
    if det.method == "markers":
        pts = det.image_points.reshape(-1, 4, 2)
        for q, i in zip(pts, det.ids[::4]):
            cv2.polylines(pic, [P(q)], True, (40, 220, 40), th, cv2.LINE_AA)
            c = P(q.mean(axis=0))
            cv2.putText(pic, str(int(i)), tuple(int(v) for v in c), cv2.FONT_HERSHEY_SIMPLEX, 0.35 + 0.4 * s,
                        (255, 60, 60), 1, cv2.LINE_AA)
    elif det.lines is not None:
        h, w = pic.shape[:2]
        for l in np.asarray(det.lines):
            if not np.all(np.isfinite(l)):
                continue
            a, b, c = l
            # line in full-res px -> picture px: a x + b y + c = 0 with x = (X + 0.5) / s - 0.5
            cs = c + (a + b) * (0.5 / s - 0.5)
            if abs(b) > abs(a):
                xs = np.array([0, w - 1.0])
                ys = -(a * xs / s + cs) / (b / s)
            else:
                ys = np.array([0, h - 1.0])
                xs = -(b * ys / s + cs) / (a / s)
            cv2.line(pic, (int(xs[0]), int(ys[0])), (int(xs[1]), int(ys[1])), (255, 150, 30), th, cv2.LINE_AA)
        for p in P(det.image_points):
            cv2.circle(pic, (int(p[0]), int(p[1])), 3 * th, (255, 60, 60), th, cv2.LINE_AA)
    if det.H is not None:
        cv2.polylines(pic, [P(apply_h(det.H, spec.sample_corners_mm()))], True, (40, 220, 255), th, cv2.LINE_AA)
    return pic
