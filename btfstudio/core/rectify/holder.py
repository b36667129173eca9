"""The sample holder: a printed board that frames the measured sample and is found in every raw frame.

Layout (all positions in the *holder frame*: millimetres, origin at the sample centre, +x right,
+y up, the board lying in z = 0)::

    +------------------------------------------------+  <- holder edge, half size ``half_mm`` (82 mm)
    |  [M]      [M]      [M]      [M]      [M]       |     white board (albedo ``white``)
    |    +--------------------------------------+    |  <- frame outer edge, half size ``frame_outer_mm`` (60)
    | [M]|  ##################################  |[M] |     the dark frame band (albedo ``black``)
    |    |  #+------------------------------+#  |    |  <- sample edge, half size ``sample_mm / 2`` (50)
    | [M]|  #|          sample              |#  |[M] |
    |    ...                                    ...  |
    |  [M]      [M]      [M]      [M]      [M]       |
    +------------------------------------------------+

* The **sample** is the square ``|x|, |y| <= sample_mm / 2``.
* A **dark frame band** of width ``frame_mm`` surrounds it; its outer edge, a straight dark-to-light
  edge ``2 * frame_outer_mm`` long with the dark side inside, is what the Hough-line method of thesis
  sec. 3.3 detects when there are no markers (:meth:`HolderSpec.edge_corners_mm`).
* **ArUco markers** (``cv2.aruco``, dictionary ``dictionary``) sit on the white board around the frame,
  ``markers_per_side`` per side including the corners (16 markers for 5 per side), separated from the frame
  and from the board edge by white quiet zones wider than one marker module.

Corner order
------------
Every set of four corners is listed in OpenCV's ArUco order as seen head-on (image row 0 at the top):
top-left, top-right, bottom-right, bottom-left, i.e. (-a, +a), (+a, +a), (+a, -a), (-a, -a) in mm.
Marker ``i``'s corners are exactly the corners ``cv2.aruco.ArucoDetector`` reports for it in a head-on
image, so detected and model corners pair up one to one.

Texture convention
------------------
:func:`render_holder` returns a planar texture and the 3x3 matrix ``T`` from holder mm to texture pixel
coordinates in OpenCV's convention (pixel ``(col, row)`` centred at integer ``(u, v)``, so the texture's
outer edge lies at u = -0.5 and u = W - 0.5): ``u = (x + half) * ppm - 0.5``, ``v = (half - y) * ppm - 0.5``.
A camera homography ``K`` (texture px -> raw px) composes as ``K @ T`` (holder mm -> raw px).
"""
from __future__ import annotations

from dataclasses import dataclass, asdict
from functools import lru_cache

import cv2
import numpy as np

from ..errors import InputError

__all__ = ["HolderSpec", "render_holder", "render_holder_layers", "holder_to_texture", "marker_bits"]


@dataclass(frozen=True)
class HolderSpec:
    """Geometry and print of the sample holder (millimetres; see the module docstring for the layout).

    Parameters
    ----------
    sample_mm : float
        Side of the square sample.
    frame_mm : float
        Width of the dark frame band around the sample.
    quiet_mm : float
        White gap between the frame's outer edge and the markers.
    marker_mm : float
        Side of one ArUco marker, including its black border (6 modules for 4x4 dictionaries).
    margin_mm : float
        White gap between the markers and the board edge.
    markers_per_side : int
        Markers along each side, corners included (>= 2). Total markers: ``4 * (n - 1)``.
    dictionary : str
        Name of the ``cv2.aruco`` predefined dictionary (e.g. ``"DICT_4X4_50"``).
    white, black : float
        Linear albedo of the white board / dark print (frame and marker black modules).
    """

    sample_mm: float = 100.0
    frame_mm: float = 10.0
    quiet_mm: float = 4.0
    marker_mm: float = 14.0
    margin_mm: float = 4.0
    markers_per_side: int = 5
    dictionary: str = "DICT_4X4_50"
    white: float = 0.85
    black: float = 0.03

    def __post_init__(self):
        if self.markers_per_side < 2:
            raise InputError("HolderSpec.markers_per_side", "an integer >= 2", str(self.markers_per_side))
        for name in ("sample_mm", "marker_mm"):
            if not getattr(self, name) > 0:
                raise InputError(f"HolderSpec.{name}", "a positive length in mm", str(getattr(self, name)))
        for name in ("frame_mm", "quiet_mm", "margin_mm"):
            if getattr(self, name) < 0:
                raise InputError(f"HolderSpec.{name}", "a non-negative length in mm", str(getattr(self, name)))
        if not hasattr(cv2.aruco, self.dictionary):
            raise InputError("HolderSpec.dictionary", "a cv2.aruco predefined dictionary name", self.dictionary)
        n = 4 * (self.markers_per_side - 1)
        if n > self.aruco_dictionary().bytesList.shape[0]:
            raise InputError("HolderSpec.markers_per_side", f"at most the dictionary's marker count",
                             f"{n} markers needed")

    # ------------------------------------------------------------------ derived sizes
    @property
    def frame_outer_mm(self) -> float:
        """Half size of the dark frame's outer edge (the Hough target)."""
        return self.sample_mm / 2 + self.frame_mm

    @property
    def marker_ring_mm(self) -> float:
        """Distance from the centre to the marker centres' line on each side."""
        return self.frame_outer_mm + self.quiet_mm + self.marker_mm / 2

    @property
    def half_mm(self) -> float:
        """Half size of the whole board."""
        return self.marker_ring_mm + self.marker_mm / 2 + self.margin_mm

    @property
    def n_markers(self) -> int:
        return 4 * (self.markers_per_side - 1)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "HolderSpec":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})

    def aruco_dictionary(self):
        """The ``cv2.aruco.Dictionary`` the markers come from."""
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    # ------------------------------------------------------------------ positions
    def marker_centres_mm(self) -> dict[int, np.ndarray]:
        """Marker id -> centre (2,) in mm. Ids go clockwise from the top-left corner marker."""
        r = self.marker_ring_mm
        t = np.linspace(-r, r, self.markers_per_side)
        pts = []
        pts += [(x, r) for x in t[:-1]]          # top edge, left to right
        pts += [(r, y) for y in t[::-1][:-1]]    # right edge, top to bottom
        pts += [(x, -r) for x in t[::-1][:-1]]   # bottom edge, right to left
        pts += [(-r, y) for y in t[:-1]]         # left edge, bottom to top
        return {i: np.array(p, dtype=np.float64) for i, p in enumerate(pts)}

    def marker_corners_mm(self) -> dict[int, np.ndarray]:
        """Marker id -> (4, 2) corners in mm, in ArUco order TL, TR, BR, BL (head-on view)."""
        h = self.marker_mm / 2
        offs = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
        return {i: c + offs for i, c in self.marker_centres_mm().items()}

    def sample_corners_mm(self) -> np.ndarray:
        """(4, 2) corners of the sample square in mm: TL, TR, BR, BL = (-a,a), (a,a), (a,-a), (-a,-a)."""
        return _square(self.sample_mm / 2)

    def edge_corners_mm(self) -> np.ndarray:
        """(4, 2) corners of the dark frame's outer edge (the lines the Hough method finds), TL, TR, BR, BL."""
        return _square(self.frame_outer_mm)

    def holder_corners_mm(self) -> np.ndarray:
        """(4, 2) corners of the whole board in mm, TL, TR, BR, BL."""
        return _square(self.half_mm)

    def all_marker_points_mm(self, ids=None) -> tuple[np.ndarray, np.ndarray]:
        """Stacked corners ((4n, 2) mm) and their marker ids ((4n,)) for ``ids`` (default: all)."""
        mc = self.marker_corners_mm()
        ids = sorted(mc) if ids is None else [int(i) for i in ids]
        if not ids:
            return np.zeros((0, 2)), np.zeros((0,), int)
        return np.concatenate([mc[i] for i in ids]), np.repeat(np.array(ids), 4)

    # ------------------------------------------------------------------ print
    def albedo(self, x_mm, y_mm, markers: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Printed albedo at holder points and a mask of points inside the sample.

        Returns ``(albedo, in_sample)``; albedo is 0 where ``in_sample`` (the sample supplies its own colour)
        and 0 outside the board.
        """
        x = np.asarray(x_mm, dtype=np.float64)
        y = np.asarray(y_mm, dtype=np.float64)
        ax, ay = np.abs(x), np.abs(y)
        m = np.maximum(ax, ay)
        in_sample = m < self.sample_mm / 2
        a = np.where(m <= self.half_mm, self.white, 0.0)
        a = np.where(m < self.frame_outer_mm, self.black, a)
        if markers:
            h = self.marker_mm / 2
            band = np.nonzero((np.abs(m - self.marker_ring_mm) < h).ravel())[0]
            xb, yb = x.ravel()[band], y.ravel()[band]
            vb = a.ravel()[band].copy()
            for i, c in self.marker_centres_mm().items():
                inside = np.nonzero((np.abs(xb - c[0]) < h) & (np.abs(yb - c[1]) < h))[0]
                if inside.size == 0:
                    continue
                bits = marker_bits(self.dictionary, i)
                nmod = bits.shape[0]
                mod = self.marker_mm / nmod
                col = np.clip(((xb[inside] - (c[0] - h)) / mod).astype(int), 0, nmod - 1)
                row = np.clip((((c[1] + h) - yb[inside]) / mod).astype(int), 0, nmod - 1)
                vb[inside] = np.where(bits[row, col], self.white, self.black)
            a = a.copy().reshape(-1)
            a[band] = vb
            a = a.reshape(m.shape)
        a = np.where(in_sample, 0.0, a)
        return a, in_sample


def _square(a: float) -> np.ndarray:
    return np.array([[-a, a], [a, a], [a, -a], [-a, -a]], dtype=np.float64)


@lru_cache(maxsize=256)
def _marker_bits_cached(dictionary: str, marker_id: int) -> bytes:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    nmod = d.markerSize + 2
    img = cv2.aruco.generateImageMarker(d, int(marker_id), nmod, borderBits=1)
    return (img > 127).astype(np.uint8).tobytes() + bytes([nmod])


def marker_bits(dictionary: str, marker_id: int) -> np.ndarray:
    """(n, n) bool module pattern of one ArUco marker, black border included; True = white, row 0 = top."""
    raw = _marker_bits_cached(dictionary, int(marker_id))
    n = raw[-1]
    return np.frombuffer(raw[:-1], np.uint8).reshape(n, n).astype(bool)


def holder_to_texture(spec: HolderSpec, px_per_mm: float) -> np.ndarray:
    """3x3 matrix from holder mm to the texture pixel coordinates of :func:`render_holder`."""
    h = spec.half_mm
    s = float(px_per_mm)
    return np.array([[s, 0.0, h * s - 0.5], [0.0, -s, h * s - 0.5], [0.0, 0.0, 1.0]])


def _cov1d(lo_mm: float, hi_mm: float, n: int, px_per_mm: float, half: float, flip: bool) -> tuple[int, np.ndarray]:
    """Fraction of each texture pixel (along one axis) covered by the interval [lo, hi] mm.

    Returns (first index, coverage of the pixels from there on); pixel i spans
    [i / ppm - half, (i + 1) / ppm - half] mm along x, or along -y when ``flip``.
    """
    if flip:
        lo_mm, hi_mm = -hi_mm, -lo_mm
    a = (lo_mm + half) * px_per_mm
    b = (hi_mm + half) * px_per_mm
    i0 = max(0, int(np.floor(a)))
    i1 = min(n, int(np.ceil(b)))
    if i1 <= i0:
        return 0, np.zeros(0, np.float64)
    idx = np.arange(i0, i1, dtype=np.float64)
    cov = np.clip(np.minimum(idx + 1, b) - np.maximum(idx, a), 0, 1)
    return i0, cov


def render_holder_layers(spec: HolderSpec, px_per_mm: float = 8.0, markers: bool = True):
    """The printed albedo, the sample coverage and ``T`` of a holder texture (exact pixel-area coverage).

    Every printed edge is axis-aligned in the holder frame, so each pixel's value is the exact area
    integral of the print over the pixel (no aliasing, no supersampling needed).

    Returns
    -------
    albedo : float32 (N, N)
        Printed albedo times the fraction of the pixel outside the sample.
    frac : float32 (N, N)
        Fraction of each pixel covered by the sample square.
    T : (3, 3) holder mm -> texture px.
    """
    if not px_per_mm > 0:
        raise InputError("render_holder px_per_mm", "a positive resolution", str(px_per_mm))
    T = holder_to_texture(spec, px_per_mm)
    n = int(round(2 * spec.half_mm * px_per_mm))
    half = spec.half_mm
    alb = np.zeros((n, n), np.float32)

    def add_rect(x0, x1, y0, y1, value, target):
        cx0, cx = _cov1d(x0, x1, n, px_per_mm, half, False)
        cy0, cy = _cov1d(y0, y1, n, px_per_mm, half, True)
        if cx.size and cy.size:
            target[cy0:cy0 + cy.size, cx0:cx0 + cx.size] += value * np.outer(cy, cx)

    h = spec.half_mm
    add_rect(-h, h, -h, h, spec.white, alb)
    f = spec.frame_outer_mm
    add_rect(-f, f, -f, f, spec.black - spec.white, alb)
    a = spec.sample_mm / 2
    add_rect(-a, a, -a, a, -spec.black, alb)
    frac = np.zeros((n, n), np.float32)
    add_rect(-a, a, -a, a, 1.0, frac)
    if markers:
        hm = spec.marker_mm / 2
        for i, c in spec.marker_centres_mm().items():
            bits = marker_bits(spec.dictionary, i)
            nmod = bits.shape[0]
            mod = spec.marker_mm / nmod
            for r in range(nmod):
                for q in range(nmod):
                    if not bits[r, q]:
                        x0 = c[0] - hm + q * mod
                        y1 = c[1] + hm - r * mod
                        add_rect(x0, x0 + mod, y1 - mod, y1, spec.black - spec.white, alb)
    return np.clip(alb, 0, None).astype(np.float32), np.clip(frac, 0, 1).astype(np.float32), T


def render_holder(spec: HolderSpec, sample_image=None, px_per_mm: float = 8.0, markers: bool = True,
                  supersample: int = 4, chunk_rows: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Render the holder with the sample in it as a planar (head-on) texture.

    Parameters
    ----------
    spec : HolderSpec
        The holder.
    sample_image : array (h, w, 3) or (h, w), optional
        Linear RGB of the sample, stretched over the sample square (row 0 = the sample's top edge, y = +a).
        Default: uniform mid grey 0.3.
    px_per_mm : float
        Texture resolution.
    markers : bool
        Print the ArUco markers (False: a plain board with only the dark frame, for the Hough method).
    supersample, chunk_rows : int
        Accepted for compatibility; the print is rendered by exact pixel-area coverage
        (:func:`render_holder_layers`), which is what infinite supersampling would give.

    Returns
    -------
    texture : float32 (N, N, 3) linear RGB, N = round(2 * half_mm * px_per_mm)
        ``albedo + frac * sample``: printed albedo outside the sample, the sample image (bilinear from an
        area-resized copy) inside, blended by exact coverage on the sample's border pixels.
    T : float64 (3, 3)
        Holder mm -> texture px (see the module docstring).
    """
    alb, frac, T = render_holder_layers(spec, px_per_mm, markers)
    n = alb.shape[0]
    a = spec.sample_mm / 2
    if sample_image is None:
        samp = np.full((n, n, 3), 0.3, np.float32)
    else:
        img = np.asarray(sample_image, dtype=np.float32)
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] < 3:
            raise InputError("render_holder sample_image", "an (h, w, 3) or (h, w) image", f"shape {img.shape}")
        img = np.ascontiguousarray(img[..., :3])
        side = max(2, int(round(spec.sample_mm * px_per_mm)))
        if img.shape[0] > side or img.shape[1] > side:
            img = cv2.resize(img, (min(side, img.shape[1]), min(side, img.shape[0])), interpolation=cv2.INTER_AREA)
        hs, ws = img.shape[:2]
        # texture px -> holder mm -> sample px (pixel centres at integers on both sides)
        A = np.linalg.inv(T)
        S = np.array([[ws / (2 * a), 0, a * ws / (2 * a) - 0.5], [0, -hs / (2 * a), a * hs / (2 * a) - 0.5], [0, 0, 1]])
        M = (S @ A)[:2]
        samp = cv2.warpAffine(img, M, (n, n), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)
    tex = alb[..., None] + frac[..., None] * samp
    return tex.astype(np.float32), T
