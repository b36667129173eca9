"""A minimal DNG writer for Bayer raw frames (tifffile), readable by LibRaw (rawpy) and tifffile.

One IFD holds the full-resolution CFA image, uncompressed, 16 bits per sample with the sensor's values
(12-bit range by default) and the DNG tags a raw converter needs: ``DNGVersion``, ``CFARepeatPatternDim``,
``CFAPattern``, ``BlackLevel``, ``WhiteLevel``, ``ColorMatrix1`` (XYZ -> camera, D65), ``AsShotNeutral``,
plus ``ExposureTime``, ``ISOSpeedRatings`` and an ``ImageDescription`` (free text; the simulator puts the
frame's JSON metadata there).
"""
from __future__ import annotations

import io
from fractions import Fraction

import numpy as np
import tifffile

__all__ = ["write_dng", "dng_bytes", "CFA_CODES"]

CFA_CODES = {"R": 0, "G": 1, "B": 2}

# linear sRGB (D65) -> XYZ
SRGB_TO_XYZ = np.array([[0.4124564, 0.3575761, 0.1804375],
                        [0.2126729, 0.7151522, 0.0721750],
                        [0.0193339, 0.1191920, 0.9503041]])


def _rational(x: float, denom: int = 10000) -> tuple[int, int]:
    f = Fraction(float(x)).limit_denominator(denom * 100)
    return f.numerator, f.denominator


def colour_matrix(channel_gains) -> np.ndarray:
    """XYZ -> camera matrix of a sensor whose native RGB is ``diag(channel_gains) @ linear sRGB``,
    scaled as DNG expects (D65 white maps to a camera value with maximum 1)."""
    cam_from_xyz = np.diag(np.asarray(channel_gains, float)) @ np.linalg.inv(SRGB_TO_XYZ)
    white = cam_from_xyz @ (SRGB_TO_XYZ @ np.ones(3))
    return cam_from_xyz / white.max()


def dng_bytes(mosaic, *, cfa: str = "RGGB", black_level: int = 256, white_level: int = 4095,
              channel_gains=(0.55, 1.0, 0.75), exposure_s: float = 0.1, iso: int = 100,
              description: str = "", make: str = "BTF Studio", model: str = "Simulated DCS") -> bytes:
    """The DNG file for a Bayer ``mosaic`` (H, W) of integer sensor values, as bytes.

    Parameters
    ----------
    mosaic : (H, W) uint16 array
        Raw values including the black level, at most ``white_level``.
    cfa : str
        The 2x2 pattern, row by row (``"RGGB"``).
    black_level, white_level : int
        Sensor levels.
    channel_gains : 3 floats
        Relative sensitivities of the R, G, B filters to linear sRGB (the neutral is their ratio).
    exposure_s, iso : float, int
        Written as ExposureTime and ISOSpeedRatings.
    description : str
        ASCII text for ImageDescription.
    """
    m = np.ascontiguousarray(np.asarray(mosaic), dtype=np.uint16)
    if m.ndim != 2 or m.shape[0] % 2 or m.shape[1] % 2:
        raise ValueError(f"mosaic must be 2-D with even sides, got shape {m.shape}")
    if len(cfa) != 4 or any(c not in CFA_CODES for c in cfa):
        raise ValueError(f"CFA pattern must be 4 letters of R, G, B, got {cfa!r}")
    cm = colour_matrix(channel_gains)
    g = np.asarray(channel_gains, float)
    neutral = g / g.max()
    srat = []
    for v in cm.ravel():
        n, d = _rational(v)
        srat += [n, d]
    rat = []
    for v in neutral:
        n, d = _rational(v)
        rat += [n, d]
    en, ed = _rational(exposure_s, 1000000)
    tags = [
        (254, 4, 1, 0, True),                                  # NewSubfileType: main image
        (271, 2, 0, make, True),
        (272, 2, 0, model, True),
        (274, 3, 1, 1, True),                                  # Orientation
        (33421, 3, 2, (2, 2), True),                           # CFARepeatPatternDim
        (33422, 1, 4, tuple(CFA_CODES[c] for c in cfa), True),  # CFAPattern
        (33434, 5, 1, (en, ed), True),                         # ExposureTime
        (34855, 3, 1, int(iso), True),                         # ISOSpeedRatings
        (50706, 1, 4, (1, 4, 0, 0), True),                     # DNGVersion
        (50707, 1, 4, (1, 1, 0, 0), True),                     # DNGBackwardVersion
        (50708, 2, 0, f"{make} {model}", True),                # UniqueCameraModel
        (50710, 1, 3, (0, 1, 2), True),                        # CFAPlaneColor
        (50711, 3, 1, 1, True),                                # CFALayout: rectangular
        (50714, 4, 1, int(black_level), True),                 # BlackLevel
        (50717, 4, 1, int(white_level), True),                 # WhiteLevel
        (50721, 10, 9, tuple(srat), True),                     # ColorMatrix1 (SRATIONAL)
        (50728, 5, 3, tuple(rat), True),                       # AsShotNeutral
        (50778, 3, 1, 21, True),                               # CalibrationIlluminant1: D65
    ]
    buf = io.BytesIO()
    tifffile.imwrite(buf, m, photometric=32803, planarconfig=None, compression=None,
                     description=description or None, software="btfstudio", extratags=tags,
                     metadata=None)
    return buf.getvalue()


def write_dng(path, mosaic, **kwargs) -> None:
    """Write :func:`dng_bytes` to ``path`` atomically."""
    from ...core.atomic import write_bytes
    write_bytes(path, dng_bytes(mosaic, **kwargs))
