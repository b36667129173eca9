"""Polynomial extension of the one-lobe Lafortune model (PLM, thesis 8.2.2, eqs 8.12–8.13, Alg. 4).

For every image (view v, light i) and colour channel, the grey levels of the LM estimate are mapped
onto those of the original by cumulative-histogram matching (Alg. 4), and the mapping is fitted by a
polynomial of degree ``degree`` (the thesis's n_p, default 5: coefficients a_0..a_5 of eq. 8.12).

Domain. The thesis works on 8-bit images; so do we: values are encoded as sRGB of
``value / white`` in [0, 1] (``white`` = 1 for reflectance-factor data), the histograms have
``levels`` bins (256), and the polynomial maps encoded LM levels to encoded original levels. The
polynomial is expressed in the Chebyshev basis on x = 2·s − 1 (well conditioned, unlike monomials
of degree 5 on [0, 1]); the stored coefficients are Chebyshev coefficients. The mapped value is
clipped to [0, 1] and decoded back to linear radiance (× white).

The least-squares fit is weighted by the LM histogram (levels that occur in the image matter, in
proportion to their pixel count) plus a small floor over all levels (where Alg. 4's mapping is
still defined, flat across empty levels), so the polynomial stays bounded and sensible between
and beyond the occupied levels, also when the LM image has only a few distinct levels (PLM-C).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numpy.polynomial import chebyshev as C

from ...colour import linear_to_srgb, srgb_to_linear
from .choices import MAPPINGS

__all__ = ["encode", "decode", "match_mapping", "fit_mapping", "fit_mapping_regression", "identity_coef",
           "apply_mapping", "fit_mappings_field", "apply_mappings_field", "mapped_codes8"]


@nb.njit(cache=True, parallel=True)
def _encode_kernel(x, white, out):
    """The float32 arithmetic of ``linear_to_srgb(x / white)`` (NaN stays NaN), in parallel."""
    a = np.float32(1.055)
    b = np.float32(0.055)
    c = np.float32(12.92)
    e = np.float32(1 / 2.4)
    for i in nb.prange(x.size):
        v = x[i] / white
        if v != v:
            out[i] = v
            continue
        if v < np.float32(0.0):
            v = np.float32(0.0)
        elif v > np.float32(1.0):
            v = np.float32(1.0)
        if v <= np.float32(0.0031308):
            out[i] = v * c
        else:
            out[i] = a * v ** e - b


def encode(v, white: float = 1.0) -> np.ndarray:
    """Linear values to encoded [0, 1] (sRGB of v / white, clipped; a fused parallel pass for large arrays,
    the same float32 arithmetic as :func:`~btfstudio.core.colour.linear_to_srgb`)."""
    a = np.asarray(v, np.float32)
    if a.size < 65536:
        return linear_to_srgb(a / np.float32(white))
    out = np.empty(a.shape, np.float32)
    _encode_kernel(np.ascontiguousarray(a).reshape(-1), np.float32(white), out.reshape(-1))
    return out


def decode(s, white: float = 1.0) -> np.ndarray:
    """Encoded [0, 1] values back to linear (× white)."""
    return srgb_to_linear(np.clip(s, 0.0, 1.0)) * np.float32(white)


def match_mapping(lm_codes, orig_codes, levels: int = 256):
    """Alg. 4: mapping M[i] of LM grey levels to original grey levels by cumulative-histogram matching.

    Parameters
    ----------
    lm_codes, orig_codes : int arrays (any shape) of grey levels in [0, levels).

    Returns
    -------
    mapping : float64 (levels,) original level for each LM level; hist_lm : float64 (levels,) pixel counts.
    """
    h_lm = np.bincount(np.ravel(lm_codes), minlength=levels)[:levels].astype(np.float64)
    h_or = np.bincount(np.ravel(orig_codes), minlength=levels)[:levels].astype(np.float64)
    c_lm = np.cumsum(h_lm) / max(h_lm.sum(), 1.0)
    c_or = np.cumsum(h_or) / max(h_or.sum(), 1.0)
    # Alg. 4: M[i] = the first j with histCumLM[i] <= histCumOrig[j]; use the mid-rank of level i's
    # pixels so that a level holding many pixels maps to the centre of its matched range.
    mid = c_lm - 0.5 * h_lm / max(h_lm.sum(), 1.0)
    j = np.searchsorted(c_or, mid - 1e-12, side="left")
    mapping = np.clip(j, 0, levels - 1).astype(np.float64)
    return mapping, h_lm


def fit_mapping(lm_codes, orig_codes, *, degree: int = 5, levels: int = 256, floor: float = 1e-3) -> np.ndarray:
    """Chebyshev coefficients (degree + 1,) of the polynomial mapping encoded LM → encoded original."""
    mapping, h = match_mapping(lm_codes, orig_codes, levels)
    x = np.arange(levels) / (levels - 1.0)
    t = mapping / (levels - 1.0)
    occ = np.flatnonzero(h > 0)
    if occ.size == 0:
        return np.zeros(degree + 1)
    w = h / h.sum() + floor / levels
    sel = w > 0
    if occ.size <= degree:  # too few distinct levels: a low-degree fit
        deg = max(0, occ.size - 1)
    else:
        deg = degree
    coef = C.chebfit(2 * x[sel] - 1, t[sel], deg, w=np.sqrt(w[sel]))
    out = np.zeros(degree + 1)
    out[:deg + 1] = coef
    return out


def apply_mapping(coef, s) -> np.ndarray:
    """Evaluate Chebyshev mapping coefficients (..., degree+1) on encoded values s (broadcast), clipped."""
    coef = np.asarray(coef, np.float64)
    s = np.asarray(s, np.float64)
    x = 2 * s - 1
    # Clenshaw recurrence vectorised over a leading coefficient axis layout (..., K)
    K = coef.shape[-1]
    b1 = np.zeros(np.broadcast_shapes(coef.shape[:-1], x.shape))
    b2 = np.zeros_like(b1)
    for k in range(K - 1, 0, -1):
        b1, b2 = 2 * x * b1 - b2 + coef[..., k], b1
    y = x * b1 - b2 + coef[..., 0]
    return np.clip(y, 0.0, 1.0).astype(np.float32)


IDENTITY = (0.5, 0.5)  # Chebyshev coefficients of s -> s on x = 2s - 1


def identity_coef(degree: int = 5) -> np.ndarray:
    c = np.zeros(degree + 1)
    c[:2] = IDENTITY
    return c


def fit_mapping_regression(lm_s, orig_s, *, degree: int = 5, sample: int = 20000, irls: int = 4,
                           seed: int = 0) -> np.ndarray:
    """Chebyshev coefficients of the polynomial that best predicts the encoded original from the encoded
    LM value, pixel by pixel (least absolute deviations by iteratively reweighted least squares)."""
    a = np.ravel(lm_s).astype(np.float64)
    b = np.ravel(orig_s).astype(np.float64)
    if a.size > sample:
        idx = np.random.default_rng(seed).choice(a.size, sample, replace=False)
        a, b = a[idx], b[idx]
    V = C.chebvander(2 * a - 1, degree)
    # a light ridge towards the identity keeps the polynomial bounded where no pixel lies
    lam = 1e-6 * len(a)
    prior = identity_coef(degree)
    w = np.ones_like(a)
    coef = prior
    for _ in range(max(1, irls)):
        Vw = V * w[:, None]
        A = V.T @ Vw + lam * np.eye(degree + 1)
        coef = np.linalg.solve(A, Vw.T @ b + lam * prior)
        r = np.abs(V @ coef - b)
        w = 1.0 / np.maximum(r, 1.0 / 255)
    return coef


def fit_mappings_field(lm_images, orig_images, *, degree: int = 5, levels: int = 256, white: float = 1.0,
                       mapping: str = "histogram", keep_identity: bool = True):
    """Mapping coefficients for every image and channel of a reflectance field.

    Parameters
    ----------
    lm_images, orig_images : (L, H, W, C) linear LM estimate and original.
    mapping : 'histogram' (Alg. 4, the thesis), 'regression' (per-pixel least absolute deviations of
        the encoded original on the encoded LM value) or 'best' (both, and per image and channel the one
        with the lower 8-bit MAE).
    keep_identity : per image and channel, keep the identity mapping when the fitted one does not lower
        that image's 8-bit MAE (so PLM is never worse than LM on the data it was fitted to).

    Returns
    -------
    coef : float32 (L, C, degree + 1)
    """
    if mapping not in MAPPINGS:
        from ...errors import InputError
        raise InputError("mapping", "'histogram', 'regression' or 'best'", repr(mapping))
    L, H, W, Cn = np.shape(lm_images)
    q = levels - 1
    sa = encode(lm_images, white)
    sb = encode(np.nan_to_num(orig_images, nan=0.0), white)
    a = np.round(sa * q).astype(np.int64)
    b = np.round(sb * q).astype(np.int64)
    fits = {}
    for kind in (("histogram", "regression") if mapping == "best" else (mapping,)):
        cf = np.zeros((L, Cn, degree + 1), np.float32)
        for i in range(L):
            for c in range(Cn):
                if kind == "histogram":
                    cf[i, c] = fit_mapping(a[i, ..., c], b[i, ..., c], degree=degree, levels=levels)
                else:
                    cf[i, c] = fit_mapping_regression(sa[i, ..., c], sb[i, ..., c], degree=degree, seed=i * Cn + c)
        fits[kind] = cf
    if mapping == "best":  # per image and channel, the estimate with the lower 8-bit MAE
        errs = [np.abs(np.round(mapped_codes8(lm_images, cf, white=white) * (q / 255.0)) - b).mean(axis=(1, 2))
                for cf in fits.values()]
        coef = np.where((errs[1] < errs[0])[..., None], fits["regression"], fits["histogram"]).astype(np.float32)
    else:
        coef = fits[mapping]
    if keep_identity:
        # per image and channel, the identity wherever the fitted mapping does not lower the 8-bit MAE
        mapped = mapped_codes8(lm_images, coef, white=white) * (q / 255.0)
        err_map = np.abs(np.round(mapped) - b).mean(axis=(1, 2))  # (L, C)
        err_id = np.abs(a - b).mean(axis=(1, 2))
        coef[err_map >= err_id] = identity_coef(degree)
    return coef


def is_identity(coef) -> np.ndarray:
    """(...) bool: which mapping coefficients (..., K) are exactly the identity."""
    c = np.asarray(coef, np.float64)
    ident = identity_coef(c.shape[-1] - 1)
    return np.all(c == ident, axis=-1)


@nb.njit(cache=True, parallel=True)
def _map_field(lm, coef, ident, white, codes_out, out):
    """Fused encode → Chebyshev mapping (Clenshaw) → decode (or 8-bit code) over (L, N, C) values."""
    L, N, Cn = lm.shape
    K = coef.shape[2]
    for i in nb.prange(L):
        for c in range(Cn):
            for n in range(N):
                v = lm[i, n, c] / white
                if not (v > 0.0):  # also NaN
                    v = 0.0
                elif v > 1.0:
                    v = 1.0
                if v <= 0.0031308:
                    s = v * 12.92
                else:
                    s = 1.055 * v ** (1.0 / 2.4) - 0.055
                if ident[i, c]:
                    y = s
                else:
                    x = 2.0 * s - 1.0
                    b1 = 0.0
                    b2 = 0.0
                    for k in range(K - 1, 0, -1):
                        t = 2.0 * x * b1 - b2 + coef[i, c, k]
                        b2 = b1
                        b1 = t
                    y = x * b1 - b2 + coef[i, c, 0]
                    if y < 0.0:
                        y = 0.0
                    elif y > 1.0:
                        y = 1.0
                if codes_out:
                    out[i, n, c] = np.floor(y * 255.0 + 0.5)
                elif ident[i, c]:
                    out[i, n, c] = lm[i, n, c]
                elif y <= 0.04045:
                    out[i, n, c] = y / 12.92 * white
                else:
                    out[i, n, c] = ((y + 0.055) / 1.055) ** 2.4 * white


def _map(lm_images, coef, white, codes_out):
    lm = np.asarray(lm_images, np.float32)
    L, C = lm.shape[0], lm.shape[-1]
    flat = np.ascontiguousarray(lm.reshape(L, -1, C))
    cf = np.ascontiguousarray(np.asarray(coef, np.float64))
    out = np.empty(flat.shape, np.float32)
    _map_field(flat, cf, np.ascontiguousarray(is_identity(cf)), float(white), bool(codes_out), out)
    return out.reshape(lm.shape)


def apply_mappings_field(lm_images, coef, *, white: float = 1.0) -> np.ndarray:
    """PLM images (L, H, W, C) linear from LM images (L, H, W, C) and coefficients (L, C, K).

    Identity mappings pass the LM values through unchanged (no encode/decode round trip). One fused
    numba pass per value (encode, Clenshaw, clip, decode); :func:`apply_mapping` is the same
    arithmetic in numpy."""
    return _map(lm_images, coef, white, False)


def mapped_codes8(lm_images, coef, *, white: float = 1.0) -> np.ndarray:
    """8-bit codes (float32 0..255) of the PLM images, without the round trip through linear values."""
    return _map(lm_images, coef, white, True)
