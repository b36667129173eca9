"""The options of rectification (``btfstudio rectify``, the Rectify panel,
:func:`btfstudio.core.rectify.frame.rectify_frame` and :func:`~btfstudio.core.rectify.batch.rectify_session`):
one definition each, see :mod:`btfstudio.core.options`. No OpenCV here."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError
from ..options import option

__all__ = ["RectifyParams", "METHODS", "REFINES", "RANSACS"]

METHODS = ("auto", "markers", "hough")
REFINES = ("lines", "subpix", "none")
RANSACS = ("magsac", "ransac", "lmeds", "none")


@dataclass
class RectifyParams:
    """Every knob of the rectification (speed vs accuracy).

    Parameters
    ----------
    size : int
        Output side in pixels for the sample square.
    method : {"auto", "markers", "hough"}
        ``auto``: markers, falling back to the Hough method when fewer than ``min_markers`` are found.
    min_markers : int
        Fewest markers accepted for a marker-based homography.
    detect_max_side : int
        Marker/Hough detection runs on a copy downscaled so that its longer side is at most this
        (corners are refined at full resolution afterwards). 0 = never downscale.
    refine : {"lines", "subpix", "none"}
        Marker corner refinement: edge-line fits (most accurate), ``cv2.cornerSubPix``, or ArUco's own.
    refine_iterations : int
        Passes of the edge-line refinement.
    hough_refine : bool
        Refine the Hough lines by least-squares fits to sub-pixel edge points (False: the plain thesis
        method, corners straight from the Hough accumulator's lines; the benchmark's baseline).
    ransac : {"magsac", "ransac", "lmeds", "none"}
        Outlier rejection for the homography.
    ransac_threshold_px : float
        Inlier threshold (raw px).
    max_residual_px : float
        Flag ``residual`` above this reprojection RMSE (raw px).
    max_blur_px : float
        Flag ``blur`` above this edge blur sigma (raw px).
    max_saturated_fraction : float
        Flag ``saturated`` above this fraction of clipped pixels in the sample area.
    min_signal : float
        Flag ``underexposed`` when the 99.9th percentile of the frame is below this (1 = white level).
    supersample : int
        Warp supersampling factor; 0 = automatic from the local Jacobian (area-correct).
    max_supersample : int
        Cap of the automatic factor.
    margin_mm : float
        Extra border around the sample included in the output (mm on each side; 0 = the sample only).
    """

    size: int = option(256, "rectified image side in px")
    method: str = option("auto", "holder detection: ArUco markers, the thesis' Hough lines, or markers then Hough",
                         choices=METHODS)
    min_markers: int = option(4, "fewest markers accepted for a marker-based homography")
    detect_max_side: int = option(2400, "detect on a copy at most this large")
    refine: str = option("lines", "marker corner refinement (edge-line fits are the most accurate)", choices=REFINES)
    refine_iterations: int = option(2, "passes of the edge-line refinement", cli=False)
    hough_refine: bool = option(True, "least-squares refinement of the Hough lines", cli=False)
    ransac: str = option("ransac", "outlier rejection for the homography", choices=RANSACS, cli=False)
    ransac_threshold_px: float = option(1.0, "inlier threshold (raw px)", cli=False)
    max_residual_px: float = option(1.0, "flag frames above this RMSE (raw px)", flag="--max-residual")
    max_blur_px: float = option(3.0, "flag frames above this edge blur sigma (px)", flag="--max-blur")
    max_saturated_fraction: float = option(0.01, "flag above this clipped fraction", flag="--max-saturated")
    min_signal: float = option(0.02, "flag frames darker than this (99.9th pct)")
    supersample: int = option(0, "warp supersampling (0 = automatic, area-correct)")
    max_supersample: int = option(6, "cap of the automatic supersampling", cli=False)
    margin_mm: float = option(0.0, "extra border around the sample in the output (mm each side)", cli=False)

    def to_dict(self) -> dict:
        return asdict(self)

    def check(self) -> "RectifyParams":
        if self.method not in METHODS:
            raise InputError("method", "'auto', 'markers' or 'hough'", repr(self.method))
        if self.refine not in REFINES:
            raise InputError("refine", "'lines', 'subpix' or 'none'", repr(self.refine))
        if self.ransac not in RANSACS:
            raise InputError("ransac", "'magsac', 'ransac', 'lmeds' or 'none'", repr(self.ransac))
        if not (isinstance(self.size, (int, np.integer)) and 4 <= self.size <= 16384):
            raise InputError("size", "an output size between 4 and 16384 px", repr(self.size))
        return self
