"""Marginal distributions of the MRF models: stored quantiles, fast histogram matching, range-keeping domains.

A Gaussian MRF synthesis has Gaussian marginals: symmetric, unbounded, and so negative somewhere whenever
the texture is dark or high in contrast (5–32 % of the pixels on foil, fabric and brick), while the
original's ridges and crevices live in the skewed, heavy tails of its band marginals. Two remedies, chosen
between by measurement (``docs/mrf.md``, ``btfstudio bench mrf``):

* **Histogram matching** (:func:`match_plane`): after synthesis each plane is mapped monotonically onto the
  original's marginal, described by ``n`` stored quantiles at probabilities 0, 1/(n−1), …, 1 (the minimum
  and the maximum included). Applied per pyramid plane (``match='levels'``: each band gets the original
  band's skewness and kurtosis back, as in Heeger–Bergen) and to the final colour channels
  (``match='final'`` and ``'levels'``): the output lies in the original's range, so it is never negative
  when the original is not, and has its marginal histogram; the mean is then restored exactly by a gain.
  The map is the synthesis's own empirical CDF (planes of 128² and more: a histogram of at least 16 pixels a
  bin, 4096 bins from 256² up, between its minimum and maximum, linear within a bin; smaller planes: exact
  mid-ranks) followed by the original's quantile function: two passes over the plane (numba,
  ``nogil``), no sort, for the large planes.
* **A range-keeping domain** (:func:`to_domain`, :func:`from_domain`): the model is fitted to
  log(x + ε) (ε = 1 % of the channel mean), so its synthesis exp(y) − ε cannot fall far below zero;
  whatever does (less than ε) is reported and clipped.
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["DEFAULT_QUANTILES", "quantiles", "match_plane", "match_channels", "histogram_distance", "to_domain",
           "from_domain", "DOMAINS", "MATCHES"]

DEFAULT_QUANTILES = 65
from .options import DOMAINS, MATCHES  # noqa: E402  (the names live with the options, which import nothing heavy)
_BINS = 4096
_EXACT_BELOW = 16384


def quantiles(x, n: int = DEFAULT_QUANTILES) -> np.ndarray:
    """``n`` quantiles of the values of ``x`` at probabilities linspace(0, 1, n) (min and max included)."""
    v = np.asarray(x, np.float64).ravel()
    return np.quantile(v, np.linspace(0.0, 1.0, int(n)))


@numba.njit(cache=True, nogil=True)
def _match(y, q, nbins):
    n = y.size
    out = np.empty(n, y.dtype)
    lo = np.inf
    hi = -np.inf
    for i in range(n):
        v = y[i]
        if v < lo:
            lo = v
        if v > hi:
            hi = v
    m = q.size
    if not hi > lo:
        mid = q[m // 2]
        for i in range(n):
            out[i] = mid
        return out
    scale = nbins / (hi - lo)
    hist = np.zeros(nbins, np.float64)
    for i in range(n):
        b = int((y[i] - lo) * scale)
        if b >= nbins:
            b = nbins - 1
        hist[b] += 1.0
    # CDF at the bin edges, as mid-rank probabilities in [0, 1]
    edge_p = np.empty(nbins + 1)
    acc = 0.0
    edge_p[0] = 0.0
    for b in range(nbins):
        acc += hist[b]
        edge_p[b + 1] = acc / n
    # quantile function of the target at those probabilities (piecewise linear in p)
    lut = np.empty(nbins + 1)
    for e in range(nbins + 1):
        t = edge_p[e] * (m - 1)
        k = int(t)
        if k >= m - 1:
            lut[e] = q[m - 1]
        else:
            f = t - k
            lut[e] = q[k] + f * (q[k + 1] - q[k])
    for i in range(n):
        t = (y[i] - lo) * scale
        b = int(t)
        if b >= nbins:
            b = nbins - 1
        f = t - b
        out[i] = lut[b] + f * (lut[b + 1] - lut[b])
    return out


def match_plane(plane, q) -> np.ndarray:
    """``plane`` mapped monotonically onto the marginal given by the quantiles ``q`` (same shape and dtype)."""
    a = np.asarray(plane)
    dt = a.dtype if a.dtype in (np.float32, np.float64) else np.float64
    flat = np.ascontiguousarray(a, dt).ravel()
    q = np.ascontiguousarray(q, np.float64)
    if flat.size < _EXACT_BELOW:
        # small planes (below 128²): exact mid-ranks (a sort), so that a small change of the synthesis (float32 parameters)
        # moves a pixel by at most the step between neighbouring ranks; a histogram CDF would move every
        # pixel of a bin by 1/n whenever one value crosses a bin edge
        order = np.argsort(flat, kind="stable")
        p = np.empty(flat.size)
        p[order] = (np.arange(flat.size) + 0.5) / flat.size
        return np.interp(p, np.linspace(0.0, 1.0, q.size), q).astype(dt).reshape(a.shape)
    # at least 16 pixels a bin (4096 bins from 256² up): a crossing of a bin edge moves the CDF by 1/n only
    return _match(flat, q, int(min(_BINS, flat.size // 16))).reshape(a.shape)


def match_channels(image, qs, means=None) -> np.ndarray:
    """Every channel c of ``image`` (H, W, C) matched to quantiles ``qs[c]``; with ``means`` each channel is
    then scaled to that mean exactly (a gain: non-negative values stay non-negative)."""
    img = np.asarray(image)
    out = np.empty_like(img)
    for c in range(img.shape[2]):
        ch = match_plane(img[..., c], qs[c])
        if means is not None:
            m = float(ch.mean(dtype=np.float64))
            if abs(m) > 1e-30 and means[c] > 0 and m > 0:
                ch *= ch.dtype.type(means[c] / m)
        out[..., c] = ch
    return out


def histogram_distance(a, b, bins: int = 64) -> float:
    """Distance between the marginal histograms of two images, per channel, averaged: the L1 distance
    between the two normalised histograms over common bins spanning both ranges, halved (the total
    variation distance: 0 for identical histograms, 1 for disjoint ones)."""
    x = np.asarray(a, np.float64)
    y = np.asarray(b, np.float64)
    if x.ndim == 2:
        x = x[..., None]
    if y.ndim == 2:
        y = y[..., None]
    d = []
    for c in range(x.shape[2]):
        lo = min(x[..., c].min(), y[..., c].min())
        hi = max(x[..., c].max(), y[..., c].max())
        if not hi > lo:
            d.append(0.0)
            continue
        hx, _ = np.histogram(x[..., c], bins=bins, range=(lo, hi))
        hy, _ = np.histogram(y[..., c], bins=bins, range=(lo, hi))
        d.append(0.5 * float(np.abs(hx / hx.sum() - hy / hy.sum()).sum()))
    return float(np.mean(d))


def domain_offset(image) -> np.ndarray:
    """ε per channel for the log domain: 1 % of the channel mean (at least 1e-6)."""
    img = np.asarray(image, np.float64)
    m = img.reshape(-1, img.shape[-1]).mean(axis=0)
    return np.maximum(0.01 * np.abs(m), 1e-6)


def to_domain(image, domain: str, eps=None) -> np.ndarray:
    if domain == "linear":
        return np.asarray(image, np.float64)
    img = np.asarray(image, np.float64)
    return np.log(np.maximum(img, 0.0) + eps)


def from_domain(image, domain: str, eps=None) -> np.ndarray:
    if domain == "linear":
        return image
    return (np.exp(image) - np.asarray(eps, image.dtype)).astype(image.dtype, copy=False)
