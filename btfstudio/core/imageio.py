"""Image file helpers: PNG/EXR/TIFF reading and writing with BTF Studio's conventions.

Images in memory are float32 linear RGB (H, W, 3), row 0 at the top. 8-bit files are sRGB.
All writes are atomic.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from . import atomic
from .colour import srgb8_to_linear, to_srgb8
from .errors import InputError


def write_png_srgb(path, image, exposure: float = 1.0) -> Path:
    """Write linear float RGB (or gray) as 8-bit sRGB PNG."""
    a = to_srgb8(image, exposure)
    return write_png8(path, a)


def write_png8(path, array) -> Path:
    """Write uint8 RGB (H, W, 3) or gray (H, W) as PNG, atomically."""
    atomic.write_bytes(path, encode_png8(array, path), durable=False)
    return Path(path)


def encode_png8(array, name="<image>") -> bytes:
    """PNG bytes of uint8/uint16 RGB (H, W, 3) or gray (H, W) pixels."""
    a = np.asarray(array)
    if a.dtype != np.uint8 and a.dtype != np.uint16:
        raise InputError(name, "uint8 or uint16 pixels", str(a.dtype))
    if a.ndim == 3:
        a = cv2.cvtColor(np.ascontiguousarray(a[..., :3]), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", a)
    if not ok:
        raise InputError(name, "an image OpenCV can encode as PNG", f"shape {a.shape}")
    return buf.tobytes()


def encode_png_srgb(image, exposure: float = 1.0) -> bytes:
    a = to_srgb8(image, exposure)
    if a.ndim == 3:
        a = cv2.cvtColor(a, cv2.COLOR_RGB2BGR)
    return cv2.imencode(".png", a)[1].tobytes()


def read_image_linear(path) -> np.ndarray:
    """Read PNG/JPEG (sRGB, linearised), 16-bit PNG/TIFF (linear) or EXR (linear) to float32 RGB."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "an image file", "no such file")
    flags = cv2.IMREAD_UNCHANGED
    a = cv2.imread(str(path), flags)
    if a is None:
        raise InputError(path, "a readable PNG, JPEG, TIFF or EXR image", "undecodable content")
    return _to_linear_rgb(a, path)


def decode_image_linear(data: bytes, name: str = "<bytes>") -> np.ndarray:
    a = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if a is None:
        raise InputError(name, "a decodable PNG or JPEG image", f"{len(data)} undecodable bytes")
    return _to_linear_rgb(a, name)


def _to_linear_rgb(a, name) -> np.ndarray:
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    elif a.shape[2] == 4:
        a = cv2.cvtColor(a, cv2.COLOR_BGRA2RGB)
    elif a.shape[2] == 3:
        a = cv2.cvtColor(a, cv2.COLOR_BGR2RGB)
    else:
        raise InputError(name, "1, 3 or 4 channels", f"{a.shape[2]}")
    if a.dtype == np.uint8:
        return srgb8_to_linear(a)
    if a.dtype == np.uint16:
        return (a.astype(np.float32) / 65535.0)
    return a.astype(np.float32)
