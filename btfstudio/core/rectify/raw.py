"""Raw frame decoding to linear float radiance.

What a decoded frame is
-----------------------
* **Linear.** No gamma curve, no tone curve, no auto-brightness. For a raw (DNG and other camera raws
  read with rawpy/LibRaw) the value is ``(raw - black) / (white - black)`` per CFA channel, using the
  file's own black level(s) and white level, so 0 = black level and 1 = sensor saturation.
* **Colour.** ``colour="raw"`` (default) keeps the *camera's native RGB* (the CFA filters' responses, no
  white balance, no colour matrix): what a BTF measurement wants, since every frame goes through the
  same filters and the values stay proportional to the scene radiance weighted by the filter responses.
  ``colour="wb"`` additionally multiplies by the as-shot white-balance multipliers (normalised to
  green = 1). No colour-matrix conversion is applied: it would mix channels and may produce negative
  values; do it downstream if a calibrated colour space is needed.
* **Demosaicing.** ``demosaic="bilinear"`` (default, full resolution, our own float implementation: exact
  on constant and linear ramps, never clips) or ``"half"`` (each 2x2 CFA cell becomes one pixel: no
  interpolation at all, half the resolution, pixel centres at the cell centres).
* **Radiometric normalisation.** :func:`normalise` (also applied by :func:`decode_frame` when asked) makes
  values proportional to radiance: ``(value - dark) / flat / (exposure_s * gain)``, where ``flat`` is a
  flat-field (response) image normalised to mean 1 and ``gain = ISO / 100``.

Non-raw inputs: 16-bit TIFF and 16-bit PNG (linear, ``value / 65535``, or divided by ``white_level``),
float TIFF (taken as linear as is). 8-bit images are display-encoded, not raw, and are refused unless
``allow_8bit=True`` (then linearised from sRGB).

Every bad input (missing, truncated, not an image, 8-bit, wrong shape) raises
:class:`~btfstudio.core.errors.InputError` naming the file.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError

__all__ = ["RawFrame", "decode_frame", "read_raw", "demosaic_bilinear", "demosaic_half", "normalise",
           "load_flat_field", "RAW_EXTENSIONS"]

RAW_EXTENSIONS = {".dng", ".nef", ".cr2", ".cr3", ".arw", ".orf", ".rw2", ".raf", ".pef", ".srw", ".raw"}
_IMAGE_EXTENSIONS = {".tif", ".tiff", ".png"}


@dataclass
class RawFrame:
    """A decoded frame.

    Attributes
    ----------
    image : float32 (H, W, 3)
        Linear camera RGB, 1.0 = white level (before :func:`normalise`; after it, relative radiance).
    saturated : bool (H, W)
        Pixels where any contributing sensor value reached ``saturation_fraction`` of the white level.
    source : str
        The file.
    black_level, white_level : float
        Levels used (raw units), or 0 / 65535 for 16-bit images.
    exposure_s, gain : float or None
        From the file's EXIF (ExposureTime, ISO / 100) when present.
    colour : str
        ``"raw"`` or ``"wb"`` (see the module docstring); ``"linear-rgb"`` for TIFF/PNG input.
    cfa : str
        CFA pattern such as ``"RGGB"``, or ``""`` for non-mosaic input.
    normalised : bool
        Whether :func:`normalise` was applied.
    """

    image: np.ndarray
    saturated: np.ndarray
    source: str
    black_level: float = 0.0
    white_level: float = 65535.0
    exposure_s: float | None = None
    gain: float | None = None
    colour: str = "raw"
    cfa: str = ""
    normalised: bool = False
    meta: dict = field(default_factory=dict)

    @property
    def shape(self):
        return self.image.shape

    @property
    def saturated_fraction(self) -> float:
        return float(self.saturated.mean()) if self.saturated.size else 0.0


# ----------------------------------------------------------------------------- demosaicing

_K_RB = np.array([[1, 2, 1], [2, 4, 2], [1, 2, 1]], np.float32) / 4.0
_K_G = np.array([[0, 1, 0], [1, 4, 1], [0, 1, 0]], np.float32) / 4.0


def demosaic_bilinear(mosaic: np.ndarray, colors: np.ndarray) -> np.ndarray:
    """Bilinear demosaic of a float CFA image.

    Parameters
    ----------
    mosaic : float32 (H, W)
        Black-subtracted, white-normalised sensor values.
    colors : int (H, W) or (2, 2)
        Colour index per photosite: 0 = R, 1 = G, 2 = B, 3 = second G (LibRaw's ``raw_colors``).

    Returns
    -------
    float32 (H, W, 3)
        Exact where the scene is constant or linear; a measured photosite keeps its value. Borders use
        mirrored neighbours of the same colour (``BORDER_REFLECT_101`` keeps the CFA phase).
    """
    m = np.asarray(mosaic, np.float32)
    c = np.asarray(colors)
    if c.shape == (2, 2):
        c = np.tile(c, ((m.shape[0] + 1) // 2, (m.shape[1] + 1) // 2))[: m.shape[0], : m.shape[1]]
    c = np.where(c == 3, 1, c)
    out = np.empty(m.shape + (3,), np.float32)
    for ch, k in ((0, _K_RB), (1, _K_G), (2, _K_RB)):
        mask = (c == ch).astype(np.float32)
        num = cv2.filter2D(m * mask, -1, k, borderType=cv2.BORDER_REFLECT_101)
        den = cv2.filter2D(mask, -1, k, borderType=cv2.BORDER_REFLECT_101)
        out[..., ch] = num / np.maximum(den, 1e-6)
    return out


def demosaic_half(mosaic: np.ndarray, colors: np.ndarray) -> np.ndarray:
    """2x2 superpixel demosaic (no interpolation): (H//2, W//2, 3), the two greens averaged."""
    m = np.asarray(mosaic, np.float32)
    c = np.asarray(colors)
    h2, w2 = m.shape[0] // 2, m.shape[1] // 2
    m = m[: 2 * h2, : 2 * w2]
    c = c[:2, :2] if c.shape != (2, 2) else c
    out = np.zeros((h2, w2, 3), np.float32)
    cnt = np.zeros(3)
    for dy in range(2):
        for dx in range(2):
            ch = 1 if c[dy, dx] == 3 else int(c[dy, dx])
            out[..., ch] += m[dy::2, dx::2]
            cnt[ch] += 1
    return out / cnt.astype(np.float32)


# ----------------------------------------------------------------------------- validation helpers

def _check_tiff_complete(path: Path) -> None:
    """Raise InputError if a TIFF-based file (DNG, TIFF) has image data beyond its end (truncated)."""
    import tifffile
    size = path.stat().st_size
    try:
        with tifffile.TiffFile(str(path)) as tf:
            pages = list(tf.pages)
            for page in pages:
                offs = getattr(page, "dataoffsets", ()) or ()
                cnts = getattr(page, "databytecounts", ()) or ()
                for o, n in zip(offs, cnts):
                    if o + n > size:
                        raise InputError(path, "a complete file", f"image data to byte {o + n} but the file "
                                         f"ends at {size} (truncated)")
    except InputError:
        raise
    except Exception as exc:  # tifffile's own parse errors
        raise InputError(path, "a readable TIFF/DNG structure", f"{type(exc).__name__}: {exc}") from exc


def _exif_exposure(path: Path) -> tuple[float | None, float | None]:
    """(ExposureTime s, ISO/100) from a TIFF/DNG's tags, or None where absent."""
    try:
        import tifffile
        with tifffile.TiffFile(str(path)) as tf:
            tags = {}
            for page in tf.pages[:1]:
                for t in page.tags.values():
                    tags[t.code] = t.value
                exif = tags.get(34665)
                if isinstance(exif, dict):
                    for k, v in exif.items():
                        tags.setdefault({"ExposureTime": 33434, "ISOSpeedRatings": 34855}.get(k, k), v)
    except Exception:
        return None, None

    def _num(v):
        if v is None:
            return None
        if isinstance(v, (tuple, list)):
            if len(v) == 2 and v[1]:
                return float(v[0]) / float(v[1])
            return float(v[0]) if v else None
        return float(v)

    exp = _num(tags.get(33434))
    iso = _num(tags.get(34855))
    return exp, (iso / 100.0 if iso else None)


# ----------------------------------------------------------------------------- decoding

def read_raw(path, *, demosaic: str = "bilinear", colour: str = "raw",
             saturation_fraction: float = 0.98) -> RawFrame:
    """Decode a camera raw file (DNG, NEF, CR2, ...) with rawpy to linear float camera RGB.

    Parameters
    ----------
    path : path-like
        The raw file.
    demosaic : {"bilinear", "half"}
        Full-resolution bilinear or 2x2 superpixel (see the module docstring).
    colour : {"raw", "wb"}
        Native camera RGB, or with the as-shot white balance applied.
    saturation_fraction : float
        A photosite at or above this fraction of the white level is saturated.
    """
    import rawpy
    path = Path(path)
    if not path.exists():
        raise InputError(path, "a raw image file", "no such file")
    if path.stat().st_size == 0:
        raise InputError(path, "a raw image file", "an empty file")
    if path.suffix.lower() in {".dng", ".tif", ".tiff"} or path.read_bytes()[:2] in (b"II", b"MM"):
        _check_tiff_complete(path)
    try:
        with rawpy.imread(str(path)) as rp:
            if rp.raw_type != rawpy.RawType.Flat:
                raise InputError(path, "a single-plane mosaic (Bayer) raw", f"raw type {rp.raw_type}")
            sensor = rp.raw_image_visible.astype(np.float32)
            colors = rp.raw_colors_visible.copy()
            pattern_desc = rp.color_desc.decode("ascii", "replace")
            pat = rp.raw_pattern
            black = np.array(rp.black_level_per_channel, np.float32)
            white = float(rp.white_level)
            wb = np.array(rp.camera_whitebalance[:3], np.float64)
    except InputError:
        raise
    except Exception as exc:
        raise InputError(path, "a raw image LibRaw can decode (DNG or camera raw)",
                         f"{type(exc).__name__}: {exc}") from exc
    if sensor.size == 0:
        raise InputError(path, "raw image data", "an empty image")
    if not white > black.max():
        raise InputError(path, "a white level above the black level", f"white {white}, black {black.tolist()}")
    blk = black[np.clip(colors, 0, 3)]
    sat = sensor >= saturation_fraction * white
    mosaic = (sensor - blk) / (white - blk)
    cfa = "".join(pattern_desc[int(i)] for i in pat.ravel()[:4]) if pat is not None else ""
    if demosaic == "bilinear":
        img = demosaic_bilinear(mosaic, colors)
        satm = cv2.dilate(sat.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    elif demosaic == "half":
        img = demosaic_half(mosaic, colors)
        h2, w2 = img.shape[:2]
        satm = sat[: 2 * h2, : 2 * w2].reshape(h2, 2, w2, 2).any(axis=(1, 3))
    else:
        raise InputError("demosaic", "'bilinear' or 'half'", repr(demosaic))
    if colour == "wb":
        if not np.all(wb > 0):
            raise InputError(path, "as-shot white-balance multipliers", f"{wb.tolist()}")
        img *= (wb / wb[1]).astype(np.float32)
    elif colour != "raw":
        raise InputError("colour", "'raw' or 'wb'", repr(colour))
    exp, gain = _exif_exposure(path)
    return RawFrame(image=img, saturated=satm, source=str(path), black_level=float(black.mean()),
                    white_level=white, exposure_s=exp, gain=gain, colour=colour, cfa=cfa,
                    meta={"black_levels": black.tolist(), "wb": wb.tolist(), "demosaic": demosaic})


def _read_image_file(path: Path, *, white_level: float | None, allow_8bit: bool,
                     saturation_fraction: float) -> RawFrame:
    ext = path.suffix.lower()
    if ext in {".tif", ".tiff"}:
        _check_tiff_complete(path)
        import tifffile
        try:
            a = tifffile.imread(str(path))
        except Exception as exc:
            raise InputError(path, "a readable 16-bit or float TIFF", f"{type(exc).__name__}: {exc}") from exc
    else:
        data = path.read_bytes()
        if data[:8] != b"\x89PNG\r\n\x1a\n":
            raise InputError(path, "a PNG file", "no PNG signature")
        if b"IEND" not in data[-16:]:
            raise InputError(path, "a complete PNG file", "no IEND chunk at the end (truncated)")
        a = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if a is None:
            raise InputError(path, "a decodable PNG", "undecodable content")
        if a.ndim == 3:
            a = cv2.cvtColor(a, cv2.COLOR_BGRA2RGB if a.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    a = np.asarray(a)
    if a.ndim == 3 and a.shape[0] in (3, 4) and a.shape[2] not in (3, 4):
        a = np.moveaxis(a, 0, -1)  # planar TIFF
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4) or a.shape[0] < 2 or a.shape[1] < 2:
        raise InputError(path, "an (H, W), (H, W, 3) or (H, W, 4) image", f"shape {a.shape}")
    a = a[..., :3]
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    if a.dtype == np.uint16:
        wl = float(white_level or 65535.0)
        img = a.astype(np.float32) / wl
        sat = (a >= saturation_fraction * wl).any(axis=2)
        colour = "linear-rgb"
    elif a.dtype == np.uint8:
        if not allow_8bit:
            raise InputError(path, "a 16-bit (linear) or raw image", "an 8-bit display-encoded image")
        from ..colour import srgb8_to_linear
        img = srgb8_to_linear(a)
        sat = (a >= 254).any(axis=2)
        wl, colour = 255.0, "srgb-linearised"
    elif a.dtype in (np.float32, np.float64, np.float16):
        img = a.astype(np.float32)
        if not np.all(np.isfinite(img)):
            raise InputError(path, "finite pixel values", "NaN or inf")
        wl = float(white_level or 1.0)
        img = img / wl
        sat = (img >= saturation_fraction).any(axis=2)
        colour = "linear-rgb"
    else:
        raise InputError(path, "16-bit integer or float pixels", str(a.dtype))
    exp, gain = _exif_exposure(path) if ext in {".tif", ".tiff"} else (None, None)
    return RawFrame(image=np.ascontiguousarray(img), saturated=sat, source=str(path), black_level=0.0,
                    white_level=wl, exposure_s=exp, gain=gain, colour=colour)


def decode_frame(path, *, demosaic: str = "bilinear", colour: str = "raw", white_level: float | None = None,
                 allow_8bit: bool = False, saturation_fraction: float = 0.98, flat=None, dark=None,
                 exposure_s: float | None = None, gain: float | None = None,
                 normalise_exposure: bool = False) -> RawFrame:
    """Decode a raw (DNG, camera raw), 16-bit TIFF or 16-bit PNG frame to linear float RGB.

    Parameters
    ----------
    path : path-like
        The frame file; the type is chosen by extension (raw extensions go to rawpy).
    demosaic, colour, saturation_fraction
        See :func:`read_raw`.
    white_level : float, optional
        For TIFF/PNG: the value meaning full scale (default 65535 for 16-bit, 1.0 for float).
    allow_8bit : bool
        Accept 8-bit (sRGB) images, linearised (they are not raw; refused by default).
    flat : array (H, W) or (H, W, 3), optional
        Flat-field response, normalised to mean 1 (see :func:`load_flat_field`).
    dark : array, optional
        Dark frame (same units as the decoded image) subtracted before the flat-field division.
    exposure_s, gain : float, optional
        Override the file's exposure time and gain (ISO/100).
    normalise_exposure : bool
        Divide by ``exposure_s * gain`` (missing values count as 1) so that frames taken with different
        exposures are comparable.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "a frame file", "no such file")
    ext = path.suffix.lower()
    if ext in RAW_EXTENSIONS:
        fr = read_raw(path, demosaic=demosaic, colour=colour, saturation_fraction=saturation_fraction)
    elif ext in _IMAGE_EXTENSIONS:
        if path.stat().st_size == 0:
            raise InputError(path, "an image file", "an empty file")
        fr = _read_image_file(path, white_level=white_level, allow_8bit=allow_8bit,
                              saturation_fraction=saturation_fraction)
    else:
        raise InputError(path, f"a raw ({', '.join(sorted(RAW_EXTENSIONS))}), TIFF or PNG frame",
                         f"extension {ext or '(none)'!r}")
    if exposure_s is not None:
        fr.exposure_s = float(exposure_s)
    if gain is not None:
        fr.gain = float(gain)
    if flat is not None or dark is not None or normalise_exposure:
        fr.image = normalise(fr.image, flat=flat, dark=dark,
                             exposure_s=fr.exposure_s if normalise_exposure else None,
                             gain=fr.gain if normalise_exposure else None, source=fr.source)
        fr.normalised = True
    return fr


def normalise(image, *, flat=None, dark=None, exposure_s: float | None = None, gain: float | None = None,
              source: str = "image") -> np.ndarray:
    """Radiometric normalisation: ``(image - dark) / flat / (exposure_s * gain)``.

    Parameters
    ----------
    image : float (H, W, 3)
    flat : (H, W) or (H, W, 3), optional
        Relative response of each pixel (mean about 1). Values <= 0 are refused.
    dark : (H, W) or (H, W, 3), optional
    exposure_s, gain : float, optional
        Missing = 1.
    """
    img = np.asarray(image, np.float32)
    if dark is not None:
        d = np.asarray(dark, np.float32)
        if d.shape[:2] != img.shape[:2]:
            raise InputError(source, f"a dark frame of size {img.shape[:2]}", f"size {d.shape[:2]}")
        img = img - (d[..., None] if d.ndim == 2 else d)
    if flat is not None:
        f = np.asarray(flat, np.float32)
        if f.shape[:2] != img.shape[:2]:
            raise InputError(source, f"a flat field of size {img.shape[:2]}", f"size {f.shape[:2]}")
        if not np.all(f > 0):
            raise InputError(source, "a strictly positive flat field", f"min {float(f.min())}")
        img = img / (f[..., None] if f.ndim == 2 else f)
    scale = float(exposure_s or 1.0) * float(gain or 1.0)
    if not scale > 0:
        raise InputError(source, "a positive exposure time and gain", f"{exposure_s} s, gain {gain}")
    return (img / scale).astype(np.float32)


def load_flat_field(path_or_array, *, blur_px: float = 0.0, **decode_kw) -> np.ndarray:
    """A flat-field response image normalised to mean 1 (per channel), from a frame of a uniform target.

    ``blur_px`` > 0 smooths it (Gaussian sigma) so that sensor noise in the flat is not imprinted.
    """
    if isinstance(path_or_array, (str, os.PathLike)):
        a = decode_frame(path_or_array, **decode_kw).image
        src = str(path_or_array)
    else:
        a = np.asarray(path_or_array, np.float32)
        src = "flat field"
    if a.ndim == 2:
        a = a[..., None]
    if blur_px > 0:
        a = cv2.GaussianBlur(a, (0, 0), blur_px)
        if a.ndim == 2:
            a = a[..., None]
    m = a.reshape(-1, a.shape[-1]).mean(axis=0)
    if not np.all(m > 0):
        raise InputError(src, "a flat-field frame with positive mean", f"means {m.tolist()}")
    return (a / m).astype(np.float32)
