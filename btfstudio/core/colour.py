"""Colour conversions: sRGB transfer, 8-bit encoding, CIE Lab (D65)."""
from __future__ import annotations

import numpy as np


def srgb_to_linear(v) -> np.ndarray:
    """sRGB-encoded values in [0, 1] to linear (IEC 61966-2-1)."""
    v = np.asarray(v, dtype=np.float32)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(v) -> np.ndarray:
    """Linear values to sRGB encoding; clipped to [0, 1]."""
    v = np.clip(np.asarray(v, dtype=np.float32), 0.0, 1.0)
    return np.where(v <= 0.0031308, v * 12.92, 1.055 * np.power(v, 1 / 2.4) - 0.055).astype(np.float32)


def to_srgb8(v, exposure: float = 1.0) -> np.ndarray:
    """Linear radiance to 8-bit sRGB (rounded)."""
    return np.round(linear_to_srgb(np.asarray(v, np.float32) * exposure) * 255.0).astype(np.uint8)


def srgb8_to_linear(v) -> np.ndarray:
    return srgb_to_linear(np.asarray(v, dtype=np.float32) / 255.0)


_M_RGB2XYZ = np.array([[0.4124564, 0.3575761, 0.1804375],
                       [0.2126729, 0.7151522, 0.0721750],
                       [0.0193339, 0.1191920, 0.9503041]])
_WHITE_D65 = np.array([0.95047, 1.0, 1.08883])


def linear_rgb_to_lab(rgb) -> np.ndarray:
    """Linear sRGB-primaries RGB (..., 3) to CIE L*a*b* under D65."""
    rgb = np.asarray(rgb, dtype=np.float64)
    xyz = rgb @ _M_RGB2XYZ.T / _WHITE_D65
    eps = (6 / 29) ** 3
    f = np.where(xyz > eps, np.cbrt(np.maximum(xyz, eps)), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    L = 116 * f[..., 1] - 16
    a = 500 * (f[..., 0] - f[..., 1])
    b = 200 * (f[..., 1] - f[..., 2])
    return np.stack([L, a, b], axis=-1)


def lab_to_linear_rgb(lab) -> np.ndarray:
    """CIE L*a*b* (D65) back to linear sRGB-primaries RGB (..., 3): the inverse of :func:`linear_rgb_to_lab`."""
    lab = np.asarray(lab, dtype=np.float64)
    fy = (lab[..., 0] + 16) / 116
    fx = fy + lab[..., 1] / 500
    fz = fy - lab[..., 2] / 200
    d = 6 / 29
    f = np.stack([fx, fy, fz], axis=-1)
    xyz = np.where(f > d, f ** 3, 3 * d * d * (f - 4 / 29)) * _WHITE_D65
    return xyz @ np.linalg.inv(_M_RGB2XYZ).T


def delta_e76(lab_a, lab_b) -> np.ndarray:
    """CIE 1976 colour difference ΔE*ab (Euclidean distance in L*a*b*) of two arrays (..., 3)."""
    return np.sqrt(np.sum((np.asarray(lab_a, np.float64) - np.asarray(lab_b, np.float64)) ** 2, axis=-1))


def luminance(rgb) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=np.float32)
    return rgb[..., 0] * 0.2126 + rgb[..., 1] * 0.7152 + rgb[..., 2] * 0.0722
