"""Lens distortion: the Brown-Conrady model, ChArUco calibration, undistortion before the homography.

A real lens bends straight lines (the holder's edges, the rows of markers), which no homography can
absorb. The model is OpenCV's: for normalised ideal coordinates ``(x, y) = ((u - cx)/fx, (v - cy)/fy)``
with ``r² = x² + y²``,

    x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
    y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y

(radial k1, k2, k3; tangential, decentring p1, p2), and the distorted pixel is ``(fx x_d + cx, fy y_d + cy)``.

* :func:`calibrate_charuco` finds the intrinsics and distortion from several views of a ChArUco board
  (``cv2.aruco.CharucoDetector`` corners, ``cv2.calibrateCamera``) and reports the reprojection RMS.
* :class:`LensModel` maps points both ways (:meth:`~LensModel.distort_points` in closed form,
  :meth:`~LensModel.undistort_points` by fixed-point iteration) and undistorts whole frames
  (:meth:`~LensModel.undistort_image`, keeping the same camera matrix, so an undistorted frame is what
  the ideal pinhole camera would have seen). Rectification undistorts each frame first and then fits
  the holder homography (:func:`btfstudio.core.rectify.frame.rectify_frame` with ``lens``).
* The model lives in the rig file's ``[lens]`` table (:func:`save_lens`, :func:`load_lens`) with its RMS,
  the number of views and the frame size it was calibrated at.
* :func:`distorted_sample_map` is the simulator's side: where each pixel of a distorted frame looks
  in the ideal image (used by :mod:`btfstudio.core.rectify.sim` and the hardware simulator's camera).
"""
from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError

__all__ = ["LensModel", "CharucoBoardSpec", "calibrate_charuco", "detect_charuco", "save_lens", "load_lens",
           "distorted_sample_map", "parse_distortion"]


@dataclass
class LensModel:
    """Pinhole intrinsics and Brown-Conrady distortion of a camera at a frame size."""

    fx: float
    fy: float
    cx: float
    cy: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    width: int = 0
    height: int = 0
    rms_px: float = float("nan")
    views: int = 0
    source: str = ""
    _maps: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_matrix(cls, K, dist=(0, 0, 0, 0, 0), width: int = 0, height: int = 0, **kw) -> "LensModel":
        K = np.asarray(K, np.float64)
        d = list(np.asarray(dist, np.float64).ravel()) + [0.0] * 5
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), *map(float, d[:5]),
                   width=int(width), height=int(height), **kw)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist(self) -> np.ndarray:
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @property
    def identity(self) -> bool:
        return not np.any(self.dist)

    def to_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if not k.startswith("_")}
        d["rms_px"] = None if not np.isfinite(self.rms_px) else float(self.rms_px)
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "lens") -> "LensModel":
        try:
            kw = {k: d[k] for k in ("fx", "fy", "cx", "cy")}
        except (KeyError, TypeError):
            raise InputError(source, "a [lens] table with fx, fy, cx, cy (and k1, k2, p1, p2, k3)",
                             f"keys {sorted(d) if isinstance(d, dict) else type(d).__name__}") from None
        for k in ("k1", "k2", "p1", "p2", "k3"):
            kw[k] = d.get(k, 0.0)
        try:
            m = cls(**{k: float(v) for k, v in kw.items()}, width=int(d.get("width", 0)),
                    height=int(d.get("height", 0)), rms_px=float(d["rms_px"]) if d.get("rms_px") is not None
                    else float("nan"), views=int(d.get("views", 0)), source=str(d.get("source", source)))
        except (TypeError, ValueError) as exc:
            raise InputError(source, "numbers in the [lens] table", str(exc)) from None
        if not (m.fx > 0 and m.fy > 0) or not np.all(np.isfinite(m.dist)):
            raise InputError(source, "positive focal lengths and finite distortion", f"fx={m.fx}, fy={m.fy}")
        return m

    # ------------------------------------------------------------------ points
    def distort_points(self, pts) -> np.ndarray:
        """Ideal (undistorted) pixel coordinates (n, 2) -> where the lens puts them (closed form)."""
        p = np.asarray(pts, np.float64).reshape(-1, 2)
        x = (p[:, 0] - self.cx) / self.fx
        y = (p[:, 1] - self.cy) / self.fy
        xd, yd = self._distort_norm(x, y)
        return np.stack([xd * self.fx + self.cx, yd * self.fy + self.cy], axis=1)

    def _distort_norm(self, x, y):
        r2 = x * x + y * y
        rad = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xd = x * rad + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
        yd = y * rad + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
        return xd, yd

    def undistort_points(self, pts, iterations: int = 30) -> np.ndarray:
        """Distorted pixel coordinates (n, 2) -> ideal ones (fixed-point iteration, exact to ~1e-10 px for
        distortion of a few per cent)."""
        p = np.asarray(pts, np.float64).reshape(-1, 2)
        xd = (p[:, 0] - self.cx) / self.fx
        yd = (p[:, 1] - self.cy) / self.fy
        x, y = xd.copy(), yd.copy()
        for _ in range(int(iterations)):
            r2 = x * x + y * y
            rad = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
            dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
            dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
            x = (xd - dx) / rad
            y = (yd - dy) / rad
        return np.stack([x * self.fx + self.cx, y * self.fy + self.cy], axis=1)

    def max_displacement_px(self, n: int = 21) -> float:
        """Largest distance between a pixel and its distorted position over the frame."""
        g = np.stack(np.meshgrid(np.linspace(0, self.width - 1, n), np.linspace(0, self.height - 1, n)), -1)
        g = g.reshape(-1, 2)
        return float(np.max(np.linalg.norm(self.distort_points(g) - g, axis=1)))

    # ------------------------------------------------------------------ images
    def _check_size(self, w: int, h: int) -> None:
        if self.width and self.height and (w, h) != (self.width, self.height):
            raise InputError(self.source or "lens model", f"frames of {self.width}x{self.height} px (the size it was "
                             "calibrated at)", f"a frame of {w}x{h}")

    def undistort_maps(self, width: int, height: int):
        self._check_size(width, height)
        key = (int(width), int(height))
        if key not in self._maps:
            self._maps.clear()
            self._maps[key] = cv2.initUndistortRectifyMap(self.K, self.dist, None, self.K, key, cv2.CV_32FC1)
        return self._maps[key]

    def undistort_image(self, image, *, interpolation: int = cv2.INTER_LINEAR, border=cv2.BORDER_REPLICATE):
        """The frame the ideal pinhole camera (same K) would have recorded (bilinear resampling)."""
        a = np.asarray(image)
        mx, my = self.undistort_maps(a.shape[1], a.shape[0])
        if a.dtype == bool:
            return cv2.remap(a.astype(np.uint8), mx, my, cv2.INTER_NEAREST, borderMode=border).astype(bool)
        out = cv2.remap(np.ascontiguousarray(a, np.float32), mx, my, interpolation, borderMode=border)
        if a.ndim == 3 and out.ndim == 2:
            out = out[..., None]
        return out


def parse_distortion(s) -> tuple:
    """'k1,k2,p1,p2[,k3]' (or 'none') to a 5-tuple."""
    if s is None or (isinstance(s, str) and s.strip().lower() in ("", "none", "0")):
        return (0.0,) * 5
    if isinstance(s, str):
        try:
            v = [float(x) for x in s.split(",") if x.strip()]
        except ValueError:
            v = []
    else:
        v = [float(x) for x in s]
    if not 1 <= len(v) <= 5:
        raise InputError("--distortion", "k1[,k2[,p1,p2[,k3]]] or 'none'", repr(s))
    return tuple(v + [0.0] * (5 - len(v)))


def distorted_sample_map(lens: LensModel, x0: int, y0: int, w: int, h: int, ss: int = 1,
                         step: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Where the sub-pixels of a distorted frame's window look in the ideal image, as float32 maps for
    ``cv2.remap``.

    The window is ``w × h`` raw pixels from ``(x0, y0)``, split into ``ss × ss`` sub-pixels (centres at
    ``x0 + (i + 0.5)/ss - 0.5``). The undistortion is computed exactly on a grid every ``step`` raw
    pixels and interpolated bilinearly (the field is smooth: for 28 px of barrel distortion over a
    2000 px frame the interpolation error is about 3e-4 px at step 4).
    """
    step = max(1, int(step))
    nx, ny = (w - 1) // step + 2, (h - 1) // step + 2
    gy, gx = np.mgrid[0:ny, 0:nx].astype(np.float64)
    u = lens.undistort_points(np.stack([x0 + step * gx.ravel(), y0 + step * gy.ravel()], 1), iterations=12)
    cmx = u[:, 0].reshape(ny, nx)
    cmy = u[:, 1].reshape(ny, nx)
    fx = ((np.arange(w * ss, dtype=np.float64) + 0.5) / ss - 0.5) / step
    fy = ((np.arange(h * ss, dtype=np.float64) + 0.5) / ss - 0.5) / step
    # separable bilinear interpolation in float64 (cv2.remap would quantise the positions to 1/32)
    ix = np.clip(np.floor(fx).astype(np.int64), 0, nx - 2)
    iy = np.clip(np.floor(fy).astype(np.int64), 0, ny - 2)
    ax = (fx - ix)[None, :]
    ay = (fy - iy)[:, None]

    ay32 = ay.astype(np.float32)

    def interp(c):
        rows = c[:, ix] * (1.0 - ax) + c[:, ix + 1] * ax            # (ny, W') float64
        r0 = rows.astype(np.float32)                               # float32 keeps 1e-4 px at 2000 px
        d = (rows[1:] - rows[:-1]).astype(np.float32)
        out = r0[iy]
        out += d[iy] * ay32
        return out
    mx, my = interp(cmx), interp(cmy)
    return mx, my


# --------------------------------------------------------------------------- ChArUco calibration

@dataclass
class CharucoBoardSpec:
    """A ChArUco calibration board: ``squares_x × squares_y`` chessboard squares of ``square_mm`` with
    ArUco markers of ``marker_mm`` from ``dictionary`` in the white squares."""

    squares_x: int = 11
    squares_y: int = 8
    square_mm: float = 20.0
    marker_mm: float = 15.0
    dictionary: str = "DICT_5X5_100"

    def board(self):
        d = getattr(cv2.aruco, self.dictionary, None)
        if d is None:
            raise InputError("--dictionary", "a cv2.aruco predefined dictionary name", repr(self.dictionary))
        return cv2.aruco.CharucoBoard((int(self.squares_x), int(self.squares_y)), float(self.square_mm),
                                      float(self.marker_mm), cv2.aruco.getPredefinedDictionary(d))

    @property
    def size_mm(self) -> tuple[float, float]:
        return self.squares_x * self.square_mm, self.squares_y * self.square_mm

    def texture(self, px_per_mm: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
        """The board as a float32 grey texture and T: board mm (origin at the board centre, x right,
        y down as OpenCV's board coordinates) -> texture px."""
        wmm, hmm = self.size_mm
        w, h = int(round(wmm * px_per_mm)), int(round(hmm * px_per_mm))
        img = self.board().generateImage((w, h), marginSize=0, borderBits=1).astype(np.float32) / 255.0
        img = 0.05 + 0.85 * img
        T = np.array([[px_per_mm, 0.0, wmm / 2 * px_per_mm - 0.5], [0.0, px_per_mm, hmm / 2 * px_per_mm - 0.5],
                      [0.0, 0.0, 1.0]])
        return img, T

    def to_dict(self) -> dict:
        return asdict(self)


def _gray_u8(image) -> np.ndarray:
    a = np.asarray(image, np.float32)
    if a.ndim == 3:
        a = a.mean(axis=2)
    hi = float(np.percentile(a, 99.5)) or 1.0
    return np.clip(a / hi * 255.0, 0, 255).astype(np.uint8)


def detect_charuco(image, spec: CharucoBoardSpec = CharucoBoardSpec()):
    """ChArUco corners of one view: ``(object_points (n, 3) in board mm, image_points (n, 2) px)`` or None."""
    board = spec.board()
    det = cv2.aruco.CharucoDetector(board)
    corners, ids, _, _ = det.detectBoard(_gray_u8(image))
    if ids is None or len(ids) < 6:
        return None
    obj, img = board.matchImagePoints(corners, ids)
    if obj is None or len(obj) < 6:
        return None
    return obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32)


def calibrate_charuco(images, spec: CharucoBoardSpec = CharucoBoardSpec(), *, fix_k3: bool = True,
                      fix_aspect: bool = False, source: str = "calibration views", progress=None) -> LensModel:
    """Intrinsics and distortion from views of a ChArUco board (at least 3 usable views).

    ``fix_k3`` keeps k3 = 0 (a two-term radial model, steadier with few views); the returned model's
    ``rms_px`` is OpenCV's reprojection RMS over all corners.
    """
    obj, img, size = [], [], None
    images = list(images)
    for k, im in enumerate(images):
        a = np.asarray(im)
        if size is None:
            size = (a.shape[1], a.shape[0])
        elif (a.shape[1], a.shape[0]) != size:
            raise InputError(f"{source} #{k}", f"views of one size {size[0]}x{size[1]}", f"{a.shape[1]}x{a.shape[0]}")
        r = detect_charuco(a, spec)
        if r is not None:
            obj.append(r[0])
            img.append(r[1])
        if progress is not None:
            progress.update(k + 1, len(images), f"view {k + 1}")
    if len(obj) < 3:
        raise InputError(source, "at least 3 views in which the ChArUco board is found", f"{len(obj)} of {len(images)}")
    flags = (cv2.CALIB_FIX_K3 if fix_k3 else 0) | (cv2.CALIB_FIX_ASPECT_RATIO if fix_aspect else 0)
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, size, None, None, flags=flags)
    return LensModel.from_matrix(K, dist.ravel()[:5], size[0], size[1], rms_px=float(rms), views=len(obj),
                                 source=source)


# --------------------------------------------------------------------------- the rig file

_LENS_TABLE = re.compile(r"(?ms)^\[lens\][^\n]*\n.*?(?=^\[|\Z)")


def save_lens(path, lens: LensModel) -> Path:
    """Write ``lens`` as the ``[lens]`` table of a rig TOML file (replacing an earlier one; the rest of
    the file, comments included, is kept), atomically."""
    from .. import atomic
    path = Path(path)
    text = path.read_text() if path.exists() else ""
    text = _LENS_TABLE.sub("", text).rstrip("\n")
    d = lens.to_dict()
    lines = ["[lens]", "# Brown-Conrady model (OpenCV), calibrated from ChArUco views: pixels of a "
             f"{lens.width}x{lens.height} frame"]
    for k in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "width", "height", "rms_px", "views", "source"):
        v = d[k]
        if v is None:
            continue
        lines.append(f"{k} = " + (f'"{v}"' if isinstance(v, str) else repr(float(v)) if isinstance(v, float)
                                  else str(int(v))))
    atomic.write_text(path, (text + "\n\n" if text else "") + "\n".join(lines) + "\n")
    return path


def load_lens(path) -> LensModel | None:
    """The ``[lens]`` table of a rig TOML file (or a JSON file holding the model's dict); None when a rig
    file has no ``[lens]`` table."""
    import json
    import tomllib
    path = Path(path)
    if not path.exists():
        raise InputError(path, "a rig TOML file with a [lens] table (or a lens JSON file)", "no such file")
    try:
        if path.suffix.lower() == ".json":
            d = json.loads(path.read_text())
        else:
            d = tomllib.loads(path.read_text()).get("lens")
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        raise InputError(path, "valid TOML or JSON", str(exc)) from None
    if d is None:
        return None
    return LensModel.from_dict(d, str(path))


def _rot(ax: float, ay: float, az: float) -> np.ndarray:
    return cv2.Rodrigues(np.array([ax, ay, az], np.float64))[0]


def charuco_view_homographies(n: int, K, width: int, height: int, spec: CharucoBoardSpec = CharucoBoardSpec(),
                              seed: int = 0, distance_mm: float | None = None) -> list[np.ndarray]:
    """Board mm -> ideal px homographies of ``n`` varied calibration poses (tilts up to 35°, the board
    moved over the whole frame): the simulator's calibration session."""
    rng = np.random.default_rng(seed)
    K = np.asarray(K, np.float64)
    wmm, hmm = spec.size_mm
    f = K[0, 0]
    if distance_mm is None:       # the board spans about 70% of the frame width head-on
        distance_mm = f * wmm / (0.7 * width)
    out = []
    for k in range(n):
        R = _rot(math.radians(rng.uniform(-35, 35)), math.radians(rng.uniform(-35, 35)),
                 math.radians(rng.uniform(-20, 20)))
        # aim the board centre at a point spread over the frame
        u = (0.5 + 0.32 * math.cos(2 * math.pi * k / max(n, 1))) * width if k else width / 2
        v = (0.5 + 0.3 * math.sin(2 * math.pi * k / max(n, 1))) * height if k else height / 2
        ray = np.linalg.inv(K) @ np.array([u, v, 1.0])
        t = ray / ray[2] * distance_mm * rng.uniform(0.9, 1.1)
        H = K @ np.column_stack([R[:, 0], R[:, 1], t])
        out.append(H / H[2, 2])
    return out


def model_error_px(estimated: LensModel, true: LensModel, n: int = 41) -> dict:
    """How far undistorting with ``estimated`` what ``true`` distorted is from a perspective image, over a
    grid of the frame: max and RMS residual (px) after the best homography. Intrinsics that differ only
    by a homography (focal length, principal point) do not count: the holder homography absorbs them."""
    w, h = true.width or estimated.width, true.height or estimated.height
    g = np.stack(np.meshgrid(np.linspace(0, w - 1, n), np.linspace(0, h - 1, max(2, n * h // max(w, 1)))), -1)
    g = g.reshape(-1, 2)
    u = estimated.undistort_points(true.distort_points(g))
    Hm, _ = cv2.findHomography(g, u, 0)
    r = np.linalg.norm(apply_h3(Hm, g) - u, axis=1)
    return {"max": float(r.max()), "rms": float(np.sqrt(np.mean(r ** 2)))}


def apply_h3(H, pts) -> np.ndarray:
    p = np.c_[np.asarray(pts, np.float64), np.ones(len(pts))] @ np.asarray(H, np.float64).T
    return p[:, :2] / p[:, 2:3]
