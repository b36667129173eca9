"""Evaluation of reflectance models: MAE (thesis eqs 8.14, 8.15), storage size and compression ratio.

MAE. Both the original and the model image are encoded as 8-bit sRGB (``round(255·srgb(v/white))``,
as the thesis measures its 8-bit Bonn images), and eq. 8.14 is evaluated averaged over the spectral
channels too (Table 8.1 reports "the average of E_v for all reflectance fields and spectral
channels"): MAE = mean over pixels and channels of |Y − Ŷ| / 255. Eq. 8.15 averages over the
images of a reflectance field, and the dataset figure averages over the reflectance fields.

Storage. The size on disk of a stored model is the sum of its files' sizes; the raw size is the
8-bit size Bonn distributes, views × lights × H × W × 3 bytes, at the same resolution; the
compression ratio is raw / model.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .plm import encode

__all__ = ["codes8", "mae_image", "mae_images", "mae_field", "disk_bytes", "raw_bytes", "compression_ratio"]


def codes8(v, white: float = 1.0) -> np.ndarray:
    """8-bit sRGB codes (uint8) of linear values (NaN counts as 0)."""
    return np.round(encode(np.nan_to_num(np.asarray(v, np.float32), nan=0.0), white) * 255.0).astype(np.uint8)


def mae_image(original, model, white: float = 1.0) -> float:
    """Eq. 8.14 (averaged over channels) of one image (H, W, C) linear."""
    a = codes8(original, white).astype(np.int16)
    b = codes8(model, white).astype(np.int16)
    return float(np.mean(np.abs(a - b)) / 255.0)


def mae_images(original, model, white: float = 1.0) -> np.ndarray:
    """Eq. 8.14 for a stack of images (..., H, W, C) -> (...)."""
    a = codes8(original, white).astype(np.int16)
    b = codes8(model, white).astype(np.int16)
    return np.mean(np.abs(a - b), axis=(-3, -2, -1)) / 255.0


def mae_field(original_field, model_field, white: float = 1.0) -> float:
    """Eq. 8.15: mean of eq. 8.14 over the images (L, H, W, C) of a reflectance field."""
    return float(np.mean(mae_images(original_field, model_field, white)))


def disk_bytes(path) -> int:
    """Total size of the files under ``path`` (a file or folder)."""
    p = Path(path)
    if p.is_file():
        return p.stat().st_size
    total = 0
    for root, _dirs, files in os.walk(p):
        for f in files:
            total += os.path.getsize(os.path.join(root, f))
    return total


def raw_bytes(n_views: int, n_lights: int, height: int, width: int) -> int:
    """The raw 8-bit size views × lights × H × W × 3 bytes."""
    return int(n_views) * int(n_lights) * int(height) * int(width) * 3


def compression_ratio(model_bytes: int, n_views: int, n_lights: int, height: int, width: int) -> float:
    return raw_bytes(n_views, n_lights, height, width) / max(int(model_bytes), 1)
