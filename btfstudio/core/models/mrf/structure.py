"""What people see in a texture's structure, measured: spectral peaks, dominant orientation, correlation length.

A stochastic model can keep a texture's colour and its short-range statistics and still lose what a viewer
notices first: the period of a weave, the direction of its threads. This module measures those from the
power spectrum, so that a synthesis can be checked against its original (:func:`structure_check`) and a
subspace that no MRF reproduces can fall back to tiles (:mod:`btfstudio.core.models.mrf.subspace`).

* :func:`power_spectrum`: the periodogram of the image's *periodic component* (Moisan's periodic plus smooth
  decomposition), so that the image border does not put a cross of leakage through the spectrum; luminance
  of colour images; mean removed; ``fftshift``-ed, DC at (H//2, W//2).
* :func:`spectral_peaks`: local maxima of the (3×3 box-smoothed) power spectrum on one half-plane, outside
  the lowest ``min_radius`` bins, that stand ``prominence`` times above the spectrum's smooth background
  (the largest of a wide median of the log spectrum, the median over the ring of the same frequency and
  the median along the radial line through it): the periodic structure, not a ridge of an oriented one. A stochastic texture has none (its
  periodogram's largest smoothed spikes stay within ~3× its background), a weave has its fundamentals
  and harmonics. Ordered by power; at most ``n``.
* :func:`orientation_histogram`, :func:`dominant_orientation`: spectral energy per orientation of the
  *structure* (the direction of the stripes, 90° from the spectral direction), 1° bins over [0°, 180°),
  smoothed circularly by 3°. The dominant orientation is its maximum; ``anisotropy`` = max / mean says
  whether there is one (1 for an isotropic texture).
* :func:`correlation_length`: the lag (pixels) at which the envelope of the radially averaged
  autocorrelation falls below 1/e, and the wavelength of the strongest spectral peak: the scales
  :func:`levels_for` turns into a number of pyramid levels.
* :func:`structure_check`: does a synthesis keep the original's first four spectral peaks (within one
  frequency bin) and its dominant orientation (within 5°)? Returns the figures and the verdict.
* :func:`near_regular_weave`: a seeded synthetic plain weave with jittered threads, the test pattern of
  the structure check (a square weave that a causal model must not turn into diagonal stripes).

Directions: angles are in degrees, counter-clockwise from the image's +x axis (columns) with +y up
(decreasing row), the design's sample frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from ...errors import InputError

__all__ = ["periodic_component", "power_spectrum", "spectral_peaks", "orientation_histogram",
           "dominant_orientation", "correlation_length", "levels_for", "structure_check", "StructureCheck",
           "near_regular_weave", "luminance"]


def luminance(image) -> np.ndarray:
    """Mean over channels of an (H, W[, C]) image, float64."""
    a = np.asarray(image, np.float64)
    if a.ndim == 3:
        a = a.mean(axis=2)
    if a.ndim != 2:
        raise InputError("structure analysis", "an image (H, W) or (H, W, C)", f"shape {np.shape(image)}")
    return a


def periodic_component(img) -> np.ndarray:
    """Moisan's periodic component of a 2D image (periodic plus smooth decomposition): the image minus the
    smooth field whose Laplacian is the jump across the image border, so its FFT has no border cross."""
    u = np.asarray(img, np.float64)
    H, W = u.shape
    v = np.zeros_like(u)
    v[0, :] += u[-1, :] - u[0, :]
    v[-1, :] += u[0, :] - u[-1, :]
    v[:, 0] += u[:, -1] - u[:, 0]
    v[:, -1] += u[:, 0] - u[:, -1]
    V = np.fft.fft2(v)
    q = np.arange(H)[:, None]
    r = np.arange(W)[None, :]
    den = 2 * np.cos(2 * np.pi * q / H) + 2 * np.cos(2 * np.pi * r / W) - 4
    den[0, 0] = 1.0
    S = V / den
    S[0, 0] = 0.0
    return u - np.real(np.fft.ifft2(S))


def power_spectrum(image) -> np.ndarray:
    """Periodogram (H, W) of the mean-removed periodic component of the luminance, DC at the centre."""
    y = periodic_component(luminance(image))
    y = y - y.mean()
    P = np.abs(np.fft.fft2(y)) ** 2 / y.size
    return np.fft.fftshift(P)


def _freq_grid(shape):
    H, W = shape
    ky = np.arange(H)[:, None] - H // 2        # row frequency (bins), +ky = down the rows
    kx = np.arange(W)[None, :] - W // 2
    return np.broadcast_to(ky, shape), np.broadcast_to(kx, shape)


@dataclass
class Peaks:
    """Spectral peaks, strongest first: ``bins`` (n, 2) as (ky, kx) frequency bins (half-plane ky ≤ 0 with
    kx > 0 on ky = 0), ``power``, ``prominence`` (power over background) and ``shape`` of the spectrum."""

    bins: np.ndarray             # float: sub-bin positions (power centroid of the 3×3 bins at the peak)
    power: np.ndarray
    prominence: np.ndarray
    shape: tuple

    def __len__(self) -> int:
        return len(self.bins)

    @property
    def wavelengths(self) -> np.ndarray:
        """Wavelength in pixels of every peak."""
        H, W = self.shape
        f = np.hypot(self.bins[:, 0] / H, self.bins[:, 1] / W)
        return 1.0 / np.maximum(f, 1e-12)


def spectral_peaks(image, n: int = 4, *, min_radius: float = 3.0, prominence: float = 6.0,
                   background_size: int | None = None, spectrum=None) -> Peaks:
    """The ``n`` strongest prominent peaks of the power spectrum (see the module docstring)."""
    P = power_spectrum(image) if spectrum is None else np.asarray(spectrum, np.float64)
    H, W = P.shape
    Ps = ndimage.uniform_filter(P, 3, mode="wrap")
    size = background_size or max(9, (min(H, W) // 8) | 1)
    # the background: a median of the log spectrum over size² bins, computed on every f-th bin (f = 2 up to
    # 128², N/64 above: f² fewer bins, an f-times smaller window) and repeated back
    ls = np.log(Ps + 1e-30)
    f = max(2, min(H, W) // 64)
    small = ndimage.median_filter(ls[::f, ::f], size=max(3, (size // f) | 1), mode="wrap")
    bg = np.exp(np.repeat(np.repeat(small, f, axis=0), f, axis=1)[:H, :W])
    ky, kx = _freq_grid(P.shape)
    r = np.hypot(ky, kx)
    # and at least the median over the ring of the same frequency: near DC the spectrum falls steeply and a
    # square window's median lies below the local level (a stochastic texture would show "peaks" there)
    ri = np.rint(r).astype(np.int64)
    order = np.argsort(ri.ravel(), kind="stable")
    rs = ri.ravel()[order]
    starts = np.searchsorted(rs, np.arange(rs.max() + 2))
    vals = Ps.ravel()[order]
    ring = np.array([np.median(vals[starts[k]:starts[k + 1]]) if starts[k + 1] > starts[k] else 0.0
                     for k in range(rs.max() + 1)])
    bg = np.maximum(bg, ring[ri])
    # and at least the median along the radial line through the bin (9 bins): a point on a ridge of the
    # spectrum (an oriented stochastic texture: energy along one direction at all frequencies) stands above
    # its ring and its square window, but not above the ridge itself; a periodic peak stands above all three
    bg = np.maximum(bg, _radial_median(Ps, ky, kx, r))
    half = (ky < 0) | ((ky == 0) & (kx > 0))
    local_max = Ps >= ndimage.maximum_filter(Ps, size=3, mode="wrap")
    prom = Ps / np.maximum(bg, 1e-300)
    cand = half & local_max & (r >= min_radius) & (prom >= prominence) & (Ps > 0)
    idx = np.flatnonzero(cand.ravel())
    order = idx[np.argsort(-Ps.ravel()[idx], kind="stable")]
    chosen = []
    for i in order:
        y, x = divmod(int(i), W)
        b = (int(ky[y, x]), int(kx[y, x]))
        if any(max(abs(b[0] - c[0]), abs(b[1] - c[1])) <= 2 for c in chosen):
            continue   # a plateau or a split top of the smoothed spectrum: one peak
        chosen.append(b)
        if len(chosen) == n:
            break
    sel = [(c[0] + H // 2, c[1] + W // 2) for c in chosen]
    pw = np.array([Ps[s] for s in sel]) if sel else np.zeros(0)
    pr = np.array([prom[s] for s in sel]) if sel else np.zeros(0)
    # sub-bin position: the power centroid of the 3×3 bins around the maximum
    pos = []
    for (cy, cx), (sy, sx) in zip(chosen, sel):
        ys = (sy + np.arange(-1, 2)) % H
        xs = (sx + np.arange(-1, 2)) % W
        w = P[np.ix_(ys, xs)]
        tot = float(w.sum())
        dy = float((w.sum(axis=1) * np.arange(-1, 2)).sum() / tot) if tot > 0 else 0.0
        dx = float((w.sum(axis=0) * np.arange(-1, 2)).sum() / tot) if tot > 0 else 0.0
        pos.append((cy + dy, cx + dx))
    return Peaks(np.array(pos, np.float64).reshape(-1, 2), pw, pr, (H, W))


def _radial_median(Ps, ky, kx, r, length: int = 9, n_angles: int = 360):
    """Median of the (DC-centred) spectrum ``Ps`` along the radial line through every bin, ``length`` samples."""
    H, W = Ps.shape
    R = int(np.ceil(r.max())) + 1
    th = np.linspace(0.0, 2 * np.pi, n_angles, endpoint=False)
    rr = np.arange(R, dtype=np.float64)
    yy = H // 2 + rr[:, None] * -np.sin(th)[None, :]
    xx = W // 2 + rr[:, None] * np.cos(th)[None, :]
    polar = ndimage.map_coordinates(np.log(Ps + 1e-30), [yy, xx], order=1, mode="grid-wrap")
    polar = ndimage.median_filter(polar, size=(length, 1), mode="nearest")
    ang = np.mod(np.arctan2(-ky, kx), 2 * np.pi)
    ai = np.rint(ang / (2 * np.pi) * n_angles).astype(np.int64) % n_angles
    return np.exp(polar[np.minimum(np.rint(r).astype(np.int64), R - 1), ai])


def orientation_histogram(image, *, min_radius: float = 3.0, smooth_deg: float = 3.0, spectrum=None) -> np.ndarray:
    """Spectral energy (excluding the lowest ``min_radius`` bins) per structure orientation, 180 bins of 1°
    over [0°, 180°), normalised to mean 1, circularly smoothed by ``smooth_deg``."""
    P = power_spectrum(image) if spectrum is None else np.asarray(spectrum, np.float64)
    H, W = P.shape
    ky, kx = _freq_grid(P.shape)
    fy, fx = -ky / H, kx / W                      # cycles per pixel, +y up
    r = np.hypot(ky, kx)
    m = r >= min_radius
    # the stripes of a frequency (fx, fy) run perpendicular to it
    ang = (np.degrees(np.arctan2(fy[m], fx[m])) + 90.0) % 180.0
    h = np.bincount(np.minimum((ang).astype(int), 179), weights=P[m], minlength=180)
    if smooth_deg > 0:
        h = ndimage.gaussian_filter1d(h, smooth_deg, mode="wrap")
    mean = h.mean()
    return h / mean if mean > 0 else np.ones(180)


def dominant_orientation(image=None, *, hist=None, **kw) -> tuple[float, float]:
    """(orientation in degrees in [0, 180), anisotropy = max / mean of the orientation histogram)."""
    h = orientation_histogram(image, **kw) if hist is None else hist
    k = int(np.argmax(h))
    # sub-degree: parabola through the maximum and its neighbours
    a, b, c = h[(k - 1) % 180], h[k], h[(k + 1) % 180]
    den = a - 2 * b + c
    off = 0.5 * (a - c) / den if den < 0 else 0.0
    return float((k + 0.5 + off) % 180.0), float(h.max())


def _angle_diff(a, b) -> float:
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def _radial_autocorrelation(y, rmax):
    y = periodic_component(y)
    y = y - y.mean()
    v = float(np.mean(y * y))
    if v <= 1e-30:
        return np.zeros(rmax + 1)
    F = np.fft.fft2(y)
    ac = np.real(np.fft.ifft2(np.abs(F) ** 2)) / y.size / v
    ac = np.fft.fftshift(ac)
    ky, kx = _freq_grid(ac.shape)
    r = np.rint(np.hypot(ky, kx)).astype(int).ravel()
    keep = r <= rmax
    s = np.bincount(r[keep], weights=ac.ravel()[keep], minlength=rmax + 1)
    c = np.bincount(r[keep], minlength=rmax + 1)
    return s / np.maximum(c, 1)


def correlation_length(image, rmax: int | None = None) -> dict:
    """Scales of a texture in pixels: ``decay`` (the lag where the running maximum from the far end, i.e. the
    envelope, of the radially averaged |autocorrelation| falls below 1/e), ``period`` (the wavelength of the
    strongest prominent spectral peak, 0 when there is none) and ``length`` = the larger of the two."""
    y = luminance(image)
    rmax = int(rmax or max(2, min(y.shape) // 4))
    rho = np.abs(_radial_autocorrelation(y, rmax))
    env = np.maximum.accumulate(rho[::-1])[::-1]
    below = np.flatnonzero(env < np.exp(-1.0))
    decay = float(below[0]) if below.size else float(rmax)
    pk = spectral_peaks(y, 1)
    period = float(pk.wavelengths[0]) if len(pk) else 0.0
    return {"decay": decay, "period": period, "length": max(decay, period)}


def levels_for(shape, length: float, *, radius: float = 2.0, min_levels: int = 2, max_levels: int = 5,
               min_top: int = 16) -> int:
    """Pyramid levels for a texture of correlation ``length`` (pixels): enough that a neighbourhood of
    ``radius`` pixels on the coarsest level spans the length (level k has pixels 2^k apart), no more than
    leave the coarsest level ``min_top`` pixels a side."""
    want = 1 + int(np.ceil(np.log2(max(1.0, float(length) / radius))))
    fit = 1 + int(np.floor(np.log2(max(1.0, min(shape[:2]) / min_top))))
    return int(max(1, min(max(min_levels, want), max_levels, fit)))


@dataclass
class StructureCheck:
    """Figures of :func:`structure_check`."""

    ok: bool
    peaks_ok: bool
    orientation_ok: bool
    original_peaks: list             # (ky, kx) sub-bin positions
    synthesis_peaks: list
    peak_errors_bins: list          # per original peak: Chebyshev distance (bins) to the nearest synthesis peak
    original_orientation: float
    synthesis_orientation: float
    orientation_error_deg: float
    anisotropy: float
    oriented: bool                   # whether the original has a dominant orientation at all
    reasons: list = field(default_factory=list)
    spurious_errors_bins: list = field(default_factory=list)   # per synthesis peak: distance to the original's
    peak_tol: float = 1.0
    angle_tol: float = 5.0

    @property
    def badness(self) -> float:
        """0 when the check passes; else how far it is from passing: the bins beyond the tolerance of every
        lost or spurious peak (at most 10 each) plus the orientation error in tolerances beyond the first."""
        b = sum(max(0.0, min(float(e), 10.0) - self.peak_tol) for e in self.peak_errors_bins)
        b += sum(max(0.0, min(float(e), 10.0) - self.peak_tol) for e in self.spurious_errors_bins)
        if self.oriented:
            b += max(0.0, self.orientation_error_deg - self.angle_tol) / self.angle_tol
        return float(b)

    def as_dict(self) -> dict:
        return {"ok": self.ok, "peaks_ok": self.peaks_ok, "orientation_ok": self.orientation_ok,
                "original_peaks": self.original_peaks, "synthesis_peaks": self.synthesis_peaks,
                "peak_errors_bins": self.peak_errors_bins,
                "original_orientation_deg": round(self.original_orientation, 2),
                "synthesis_orientation_deg": round(self.synthesis_orientation, 2),
                "orientation_error_deg": round(self.orientation_error_deg, 2),
                "anisotropy": round(self.anisotropy, 3), "oriented": self.oriented, "reasons": self.reasons,
                "spurious_errors_bins": self.spurious_errors_bins, "badness": round(self.badness, 3)}


def _peak_distance(a, b) -> float:
    """Chebyshev distance in bins between two half-plane peaks, allowing the conjugate (k ≡ −k)."""
    d1 = max(abs(a[0] - b[0]), abs(a[1] - b[1]))
    d2 = max(abs(a[0] + b[0]), abs(a[1] + b[1]))
    return float(min(d1, d2))


def structure_check(original, synthesis, *, n_peaks: int = 4, peak_tol: float = 1.0, angle_tol: float = 5.0,
                    min_anisotropy: float = 2.5, prominence: float = 6.0, weak_prominence: float = 3.0,
                    n_candidates: int = 16) -> StructureCheck:
    """Whether ``synthesis`` keeps ``original``'s structure (both images of one size, so that the frequency
    bins are the same frequencies).

    * Peaks: each of the original's first ``n_peaks`` prominent peaks (prominence ≥ ``prominence``) lies
      within ``peak_tol`` bins (Chebyshev, conjugates alike) of one of the synthesis's first
      ``n_candidates`` peaks of prominence ≥ ``weak_prominence``, and each of the synthesis's first
      ``n_peaks`` prominent peaks likewise near one of the original's (no structure the original lacks,
      such as diagonal stripes). The weaker bar and the longer list on the other side keep two peaks of
      nearly equal power from failing the check by swapping places.
    * Orientation: when the original has a dominant orientation (anisotropy ≥ ``min_anisotropy``), the
      synthesis's dominant orientation is within ``angle_tol`` degrees of one of the original's
      orientation maxima that reach 60 % of its maximum (a square weave has two), and vice versa.

    Calibrated on two disjoint crops of each preset and of scikit-image's textures (tests/test_mrf.py):
    crops of one texture pass where the texture is stationary."""
    o, s = luminance(original), luminance(synthesis)
    if o.shape != s.shape:
        raise InputError("structure check", f"a synthesis of the original's size {o.shape}", f"{s.shape}")
    Po, Ps = power_spectrum(o), power_spectrum(s)
    po = spectral_peaks(o, n_peaks, prominence=prominence, spectrum=Po)
    ps = spectral_peaks(s, n_peaks, prominence=prominence, spectrum=Ps)
    po_w = spectral_peaks(o, n_candidates, prominence=weak_prominence, spectrum=Po)
    ps_w = spectral_peaks(s, n_candidates, prominence=weak_prominence, spectrum=Ps)

    def nearest(a, others):
        return min((_peak_distance(tuple(a), tuple(b)) for b in others), default=10**6)
    errs = [nearest(a, ps_w.bins) for a in po.bins]
    spurious = [(tuple(round(float(v), 1) for v in b), nearest(b, po_w.bins)) for b in ps.bins]
    peaks_ok = all(e <= peak_tol for e in errs) and all(e <= peak_tol for _, e in spurious)
    ho, hs = orientation_histogram(o, spectrum=Po), orientation_histogram(s, spectrum=Ps)
    ang_o, aniso = dominant_orientation(hist=ho)
    ang_s, _ = dominant_orientation(hist=hs)
    oriented = aniso >= min_anisotropy
    reasons = []

    def modes(h):
        out = []
        for k in np.flatnonzero((h >= np.roll(h, 1)) & (h >= np.roll(h, -1)) & (h >= 0.6 * h.max())):
            a, b, c = h[(k - 1) % 180], h[k], h[(k + 1) % 180]
            den = a - 2 * b + c
            out.append((k + 0.5 + (0.5 * (a - c) / den if den < 0 else 0.0)) % 180.0)
        return out or [dominant_orientation(hist=h)[0]]
    if oriented:
        mo, ms = modes(ho), modes(hs)
        err = max(min(_angle_diff(ang_s, m) for m in mo), min(_angle_diff(ang_o, m) for m in ms))
        orientation_ok = err <= angle_tol
        if not orientation_ok:
            reasons.append(f"dominant orientation {ang_s:.1f}° against the original's {ang_o:.1f}° "
                           f"(error {err:.1f}° > {angle_tol:g}°)")
    else:
        err = _angle_diff(ang_s, ang_o)
        orientation_ok = True
    if not peaks_ok:
        lost = [(tuple(round(float(v), 1) for v in a), e) for a, e in zip(po.bins, errs) if e > peak_tol]
        if lost:
            reasons.append("spectral peaks lost: " + ", ".join(
                f"(ky,kx)={b} (nearest synthesis peak {'none' if e >= 10**6 else f'{e:.1f} bins away'})" for b, e in lost))
        extra = [(b, e) for b, e in spurious if e > peak_tol]
        if extra:
            reasons.append("spectral peaks the original lacks: " + ", ".join(f"(ky,kx)={b}" for b, _ in extra))
    return StructureCheck(bool(peaks_ok and orientation_ok), bool(peaks_ok), bool(orientation_ok),
                          np.round(po.bins, 2).tolist(), np.round(ps.bins, 2).tolist(),
                          [round(float(e), 2) for e in errs], ang_o, ang_s, float(err),
                          aniso, bool(oriented), reasons, [round(float(e), 2) for _, e in spurious],
                          float(peak_tol), float(angle_tol))


def near_regular_weave(size: int = 128, period: float = 12.0, *, jitter: float = 0.06, noise: float = 0.04,
                       seed: int = 0, colours=((0.55, 0.45, 0.3), (0.25, 0.3, 0.55))) -> np.ndarray:
    """A seeded near-regular plain (square) weave, linear RGB (H, W, 3), all values positive.

    Warp threads run vertically, weft horizontally, ``period`` pixels per thread pair; over-under
    alternates per crossing. Thread positions wander by ``jitter`` of a period (smooth random phase), each
    thread is shaded across its width (a rounded yarn), and ``noise`` adds fine fibre texture."""
    rng = np.random.default_rng(seed)
    N = int(size)
    y, x = np.mgrid[0:N, 0:N].astype(np.float64)

    def wander(n):
        w = ndimage.gaussian_filter1d(rng.standard_normal(n), n / 16, mode="wrap")
        return jitter * period * w / max(np.abs(w).max(), 1e-9)
    u = (x + wander(N)[None, :]) / (period / 2)      # warp coordinate (threads of half a period)
    v = (y + wander(N)[:, None]) / (period / 2)
    iu, iv = np.floor(u), np.floor(v)
    fu, fv = u - iu, v - iv
    warp_on_top = ((iu + iv) % 2) == 0
    prof_u = np.sin(np.pi * fu) ** 0.7                 # brightness across a warp thread
    prof_v = np.sin(np.pi * fv) ** 0.7
    along_u = 0.75 + 0.25 * np.sin(np.pi * fv)         # a thread dips where it goes under
    along_v = 0.75 + 0.25 * np.sin(np.pi * fu)
    shade = np.where(warp_on_top, prof_u * along_u, prof_v * along_v)
    fibre = ndimage.gaussian_filter(rng.standard_normal((N, N)), 0.7)
    fibre /= max(fibre.std(), 1e-9)
    shade = np.clip(0.08 + 0.92 * shade * (1 + noise * fibre), 0.02, None)
    c0, c1 = np.asarray(colours[0]), np.asarray(colours[1])
    col = np.where(warp_on_top[..., None], c0, c1)
    return (shade[..., None] * col).astype(np.float32)
