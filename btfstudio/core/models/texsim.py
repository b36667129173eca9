"""Texture similarity without pixel correspondence.

Stochastic synthesis cannot be compared pixel by pixel with its original. This measure compares
*statistics*, in the spirit of Portilla & Simoncelli's texture model: for the luminance and the two
K-L colour planes, over a Gaussian–Laplacian pyramid,

* marginal statistics of every band (log variance, skewness, kurtosis) and of the image (mean colour
  as log chromaticity, colour covariance);
* the normalised autocorrelation of every band in a (2r+1)² window (the second-order structure that
  CAR and GMRF models reproduce);
* oriented energy: the share of gradient energy in 4 orientations per band (the structure that
  distinguishes, e.g., brick from gravel), and the correlation of gradient magnitudes between
  neighbouring scales;

and, on the luminance, the higher-order statistics that second-order models cannot hold, from a complex
steerable pyramid (:mod:`btfstudio.core.models.steerable`, 4 orientations):

* ``pixel``: skewness, kurtosis, and the z-scored minimum and maximum of the luminance;
* ``band_kurtosis``: the kurtosis of every oriented band (edges and ridges are heavy tails);
* ``mag_orient``: the correlation of the coefficient magnitudes of every two orientations at one scale;
* ``mag_scale``: the correlation of the magnitudes of every orientation with those of every orientation one
  scale coarser (an edge has energy at all scales in the same place);
* ``phase``: the correlation of every band's real part with the real and imaginary parts of the band one
  scale coarser with its phase doubled (Portilla & Simoncelli's cross-scale phase statistic: whether
  features are lines or edges, dark or bright);
* ``mag_autocorr``: the autocorrelation of every band's magnitude in a 5×5 window (how energy clusters
  along a structure).

A phase-scrambled copy of a texture has its power spectrum, so the same second-order statistics, but not
these; nor does white noise shaped to the spectrum, nor a Gaussian MRF synthesis.

Each group gives a distance (the RMS difference of its statistics over a group-specific scale);
:func:`texture_scores` returns them all, :func:`texture_distance` their weighted mean, and the similarity
is exp(−distance) ∈ (0, 1], 1 for identical statistics. The weights and scales were set on the presets and
validated on triplets of the presets and scikit-image's textures (disjoint crops of one texture against a
crop of another, a phase-scrambled copy and spectrally shaped noise; ``tests/test_texsim.py``,
``docs/mrf.md``). :func:`autocovariance_check` is the separate check that a synthesised field reproduces
a fitted model's own statistics at the support lags.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .mrf.structure import periodic_component
from .pyramid import kl_fit, laplacian_pyramid
from .steerable import steerable_pyramid, upsample_complex

GROUP_WEIGHTS = {"marginal": 1.0, "colour": 0.5, "chroma": 1.0, "autocorr": 2.0, "orientation": 1.0,
                 "scale_corr": 0.5, "pixel": 1.0, "band_kurtosis": 1.0, "mag_orient": 1.0, "mag_scale": 1.0,
                 "phase": 1.0, "mag_autocorr": 1.0}
#: the second-order groups of the measure before the higher-order ones were added
SECOND_ORDER_GROUPS = ("marginal", "colour", "chroma", "autocorr", "orientation", "scale_corr")
HIGHER_ORDER_GROUPS = ("pixel", "band_kurtosis", "mag_orient", "mag_scale", "phase", "mag_autocorr")


def _autocorr(band: np.ndarray, r: int) -> np.ndarray:
    b = band - band.mean()
    v = float(np.mean(b * b))
    if v <= 1e-20:
        return np.zeros((2 * r + 1) ** 2 // 2)
    F = np.fft.rfft2(b)
    ac = np.fft.irfft2(np.abs(F) ** 2, s=b.shape) / b.size / v
    ac = np.fft.fftshift(ac)
    cy, cx = b.shape[0] // 2, b.shape[1] // 2
    win = ac[cy - r:cy + r + 1, cx - r:cx + r + 1].ravel()
    return win[: win.size // 2]  # the window is point-symmetric: keep one half (without the centre 1)


def _orientation(band: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    gy, gx = np.gradient(band)
    mag2 = gx * gx + gy * gy
    ang = np.mod(np.arctan2(gy, gx), np.pi)
    bins = np.minimum((ang / (np.pi / 4)).astype(int), 3)
    e = np.bincount(bins.ravel(), weights=mag2.ravel(), minlength=4)
    tot = e.sum()
    return (e / tot if tot > 0 else np.full(4, 0.25)), np.sqrt(mag2)


def _moments(x: np.ndarray) -> np.ndarray:
    x = x.ravel()
    m = x.mean()
    c = x - m
    v = float(np.mean(c * c))
    if v <= 1e-20:
        return np.array([np.log(1e-20), 0.0, 3.0])
    s = float(np.mean(c ** 3)) / v ** 1.5
    k = float(np.mean(c ** 4)) / v ** 2
    return np.array([np.log(v), np.clip(s, -10, 10), np.clip(np.log(k), -5, 5)])


def _corr(a, b) -> float:
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt(np.mean(a * a) * np.mean(b * b))
    return float(np.mean(a * b) / den) if den > 1e-30 else 0.0


def _logkurt(x) -> float:
    c = x - x.mean()
    v = float(np.mean(c * c))
    if v <= 1e-30:
        return float(np.log(3.0))
    return float(np.clip(np.log(np.mean(c ** 4) / v ** 2), -5, 5))


def higher_order_statistics(plane, n_scales: int | None = None, n_orientations: int = 4, radius: int = 2) -> dict:
    """The higher-order groups of the module docstring for one plane (H, W): {group: vector}."""
    y = np.asarray(plane, np.float64)
    if n_scales is None:
        n_scales = int(np.clip(np.floor(np.log2(min(y.shape) / 8.0)) - 1, 1, 4))
    f = 2 ** n_scales
    H, W = (y.shape[0] // f) * f, (y.shape[1] // f) * f
    if H < 2 * f or W < 2 * f:
        raise InputError("texture statistics", f"an image of at least {2 * f} pixels a side", f"{y.shape}")
    y = periodic_component(y[:H, :W])
    y = y - y.mean()
    sd = float(y.std())
    y = y / sd if sd > 1e-30 else y
    c3 = float(np.mean(y ** 3)) if sd > 1e-30 else 0.0
    pixel = np.array([np.clip(c3, -10, 10), _logkurt(y), np.clip(y.min(), -10, 0), np.clip(y.max(), 0, 10)])
    pyr = steerable_pyramid(y, n_scales, n_orientations)
    K = n_orientations

    def z(a):
        a = a.ravel() - a.mean()
        sd = float(np.sqrt(np.mean(a * a)))
        return a / sd if sd > 1e-30 else a * 0.0
    kurt, morient, mscale, phase, mac = [], [], [], [], []
    iu = np.triu_indices(K, 1)
    for s_, sc in enumerate(pyr.bands):
        mags = [np.abs(b) for b in sc]
        n = mags[0].size
        Zm = np.stack([z(m) for m in mags])                       # (K, n)
        morient.extend((Zm @ Zm.T / n)[iu])
        for k in range(K):
            kurt.append(_logkurt(np.real(sc[k])))
            mac.append(_autocorr(mags[k], radius))
        if s_ + 1 < len(pyr.bands):
            coarse = [upsample_complex(b, sc[0].shape) for b in pyr.bands[s_ + 1]]
            cm = [np.abs(c) for c in coarse]
            Zc = np.stack([z(m) for m in cm])
            mscale.extend((Zm @ Zc.T / n).ravel())
            dbl = [c * c / np.maximum(m, 1e-12) for c, m in zip(coarse, cm)]
            Zd = np.stack([z(np.real(d)) for d in dbl] + [z(np.imag(d)) for d in dbl])   # (2K, n)
            Zr = np.stack([z(np.real(b)) for b in sc])
            P = Zr @ Zd.T / n                                      # (K, 2K): real, then imaginary parts
            phase.extend(np.stack([P[:, :K], P[:, K:]], axis=-1).ravel())
    return {"pixel": pixel, "band_kurtosis": np.array(kurt), "mag_orient": np.array(morient),
            "mag_scale": np.array(mscale), "phase": np.array(phase), "mag_autocorr": np.array(mac)}


@dataclass
class TextureStatistics:
    groups: dict

    def vector(self) -> np.ndarray:
        return np.concatenate([np.ravel(v) for v in self.groups.values()])


def texture_statistics(image, n_levels: int = 4, radius: int = 3, higher_order: bool = True) -> TextureStatistics:
    """The statistics of an image (H, W) or (H, W, C), linear or display values alike (``higher_order``:
    with the steerable-pyramid groups)."""
    img = np.asarray(image, np.float64)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or not np.all(np.isfinite(img)):
        raise InputError("texture statistics", "a finite image (H, W[, C])", f"shape {img.shape}")
    # every band must hold the (2r+1)² autocorrelation window: cap the levels for small images
    fit = int(np.floor(np.log2(max(1.0, min(img.shape[:2]) / (2 * radius + 2))))) + 1
    n_levels = max(1, min(n_levels, fit))
    if min(img.shape[:2]) < 2 * radius + 2:
        raise InputError("texture statistics", f"an image of at least {2 * radius + 2} pixels a side",
                         f"{img.shape[:2]}")
    C = img.shape[2]
    scale = float(np.abs(img).mean()) or 1.0
    x = img / scale  # statistics are invariant to an overall gain (exposure)
    if C > 1:
        kl = kl_fit(x)
        planes = kl.forward(x)
        cov = np.cov(x.reshape(-1, C).T)
        colour = np.concatenate([np.log(np.maximum(kl.eigenvalues, 1e-12)),
                                 (cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)) + 1e-20))[np.triu_indices(C, 1)]])
        m = np.maximum(np.abs(x.reshape(-1, C).mean(axis=0)), 1e-6)
        chroma = np.log(m / m.mean())   # mean colour, independent of the overall gain
    else:
        planes = x - x.mean()
        colour = np.zeros(0)
        chroma = np.zeros(0)
    marg, acs, ors, scs = [], [], [], []
    total = float(np.mean(planes[..., 0] ** 2)) if C > 1 else 1.0
    for c in range(min(C, 3)):
        plane = planes[..., c]
        if C > 1 and c > 0 and float(np.mean(plane ** 2)) <= 1e-12 * max(total, 1e-300):
            plane = np.zeros_like(plane)   # a degenerate colour plane (a grey image): rounding noise, no texture
        pyr = laplacian_pyramid(plane, n_levels)
        prev_mag = None
        for k, band in enumerate(pyr.levels):
            marg.append(_moments(band))
            acs.append(_autocorr(band, radius))
            o, mag = _orientation(band)
            ors.append(o)
            if prev_mag is not None:
                up = np.kron(mag, np.ones((2, 2)))[: prev_mag.shape[0], : prev_mag.shape[1]]
                a, b = prev_mag - prev_mag.mean(), up - up.mean()
                den = np.sqrt(np.mean(a * a) * np.mean(b * b))
                scs.append(np.mean(a * b) / den if den > 0 else 0.0)
            prev_mag = mag
    groups = {"marginal": np.array(marg), "colour": colour, "chroma": chroma, "autocorr": np.array(acs),
              "orientation": np.array(ors), "scale_corr": np.array(scs)}
    if higher_order:
        groups.update(higher_order_statistics(planes[..., 0]))
    return TextureStatistics(groups)


_GROUP_SCALES = {"marginal": 1.0, "colour": 1.0, "chroma": 0.1, "autocorr": 0.1, "orientation": 0.05, "scale_corr": 0.2,
                 "pixel": 0.5, "band_kurtosis": 0.3, "mag_orient": 0.1, "mag_scale": 0.1, "phase": 0.1,
                 "mag_autocorr": 0.1}


def texture_scores(a, b, n_levels: int = 4, radius: int = 3, groups=None) -> dict:
    """Per-group distances between two textures (images or :class:`TextureStatistics`): {group: distance}
    with the RMS difference of each group's statistics over its scale, plus ``distance`` (their weighted
    mean over ``groups``, default all) and ``similarity`` (exp(−distance))."""
    sa = a if isinstance(a, TextureStatistics) else texture_statistics(a, n_levels, radius)
    sb = b if isinstance(b, TextureStatistics) else texture_statistics(b, n_levels, radius)
    use = tuple(GROUP_WEIGHTS) if groups is None else tuple(groups)
    out: dict = {}
    num, den = 0.0, 0.0
    for g in GROUP_WEIGHTS:
        if g not in sa.groups or g not in sb.groups:
            continue
        x, y = np.ravel(sa.groups[g]), np.ravel(sb.groups[g])
        if x.size == 0 or x.size != y.size:
            continue
        d = float(np.sqrt(np.mean((x - y) ** 2))) / _GROUP_SCALES[g]
        out[g] = d
        if g in use:
            num += GROUP_WEIGHTS[g] * d
            den += GROUP_WEIGHTS[g]
    out["distance"] = num / den if den else 0.0
    out["similarity"] = float(np.exp(-out["distance"]))
    return out


def texture_distance(a, b, n_levels: int = 4, radius: int = 3, groups=None) -> float:
    """Distance between the statistics of two textures (images or :class:`TextureStatistics`): the weighted
    mean of :func:`texture_scores` over ``groups`` (default all)."""
    return texture_scores(a, b, n_levels, radius, groups)["distance"]


def texture_similarity(a, b, **kw) -> float:
    """exp(−distance): 1 for identical statistics, towards 0 for unrelated textures."""
    return float(np.exp(-texture_distance(a, b, **kw)))


def autocovariance_check(field, reference, lags, rtol: float = 0.1, atol: float = 0.05) -> dict:
    """Compare the normalised autocorrelation of ``field`` with ``reference`` at ``lags`` (dy, dx).

    Returns {"lags", "field", "reference", "max_abs_error", "ok"}: ``ok`` when every lag agrees within
    ``atol + rtol·|reference|``.
    """
    def rho(x, dy, dx):
        x = np.asarray(x, np.float64)
        x = x - x.mean()
        v = float(np.mean(x * x))
        if v <= 1e-30:
            return 0.0
        H, W = x.shape
        a = x[max(0, dy):H + min(0, dy), max(0, dx):W + min(0, dx)]
        b = x[max(0, -dy):H + min(0, -dy), max(0, -dx):W + min(0, -dx)]
        return float(np.mean(a * b)) / v

    lags = np.asarray(lags, int).reshape(-1, 2)
    f = np.array([rho(field, int(dy), int(dx)) for dy, dx in lags])
    r = np.array([rho(reference, int(dy), int(dx)) for dy, dx in lags])
    err = np.abs(f - r)
    return {"lags": lags.tolist(), "field": f.round(4).tolist(), "reference": r.round(4).tolist(),
            "max_abs_error": float(err.max()) if err.size else 0.0,
            "ok": bool(np.all(err <= atol + rtol * np.abs(r)))}


# --------------------------------------------------------------------------- validation

def phase_scramble(image, seed: int = 0) -> np.ndarray:
    """A copy of ``image`` with the same power spectrum (every channel's Fourier amplitudes) and random
    phases, one random phase field shared by the channels (so the colour correlations stay); mean kept."""
    img = np.asarray(image, np.float64)
    x = img if img.ndim == 3 else img[..., None]
    H, W = x.shape[:2]
    ph = np.angle(np.fft.fft2(np.random.default_rng(seed).standard_normal((H, W))))
    out = np.empty_like(x)
    for c in range(x.shape[2]):
        F = np.fft.fft2(x[..., c] - x[..., c].mean())
        out[..., c] = np.real(np.fft.ifft2(np.abs(F) * np.exp(1j * ph))) + x[..., c].mean()
    return out if img.ndim == 3 else out[..., 0]


def spectral_noise(image, seed: int = 0) -> np.ndarray:
    """White Gaussian noise shaped to ``image``'s amplitude spectrum (per channel, one noise field shared
    by the channels), with its mean: a synthesis known to lose all structure beyond second order."""
    img = np.asarray(image, np.float64)
    x = img if img.ndim == 3 else img[..., None]
    H, W = x.shape[:2]
    N = np.fft.fft2(np.random.default_rng(seed).standard_normal((H, W)))
    out = np.empty_like(x)
    for c in range(x.shape[2]):
        F = np.fft.fft2(x[..., c] - x[..., c].mean())
        out[..., c] = np.real(np.fft.ifft2(np.abs(F) * N)) / np.sqrt(H * W) + x[..., c].mean()
    return out if img.ndim == 3 else out[..., 0]


def visible_structure(image) -> dict:
    """Whether a texture has structure beyond its power spectrum that a viewer sees: heavy-tailed bands
    (edges, ridges, crevices: the largest log-kurtosis of the luminance's Laplacian bands above ln 4.5) or
    periodic structure (a prominent spectral peak, :func:`btfstudio.core.models.mrf.structure.spectral_peaks`).
    A phase-scrambled copy of a texture without either looks the same, so triplet (b) is only asked of
    textures with visible structure."""
    from .mrf.structure import luminance, spectral_peaks
    y = luminance(image)
    lk = max(_logkurt(b) for b in laplacian_pyramid(y, 3).levels[:2])
    peaks = len(spectral_peaks(y, 4))
    return {"band_log_kurtosis": round(lk, 3), "peaks": int(peaks),
            "structured": bool(lk > np.log(4.5) or peaks > 0)}


def validation_triplets(textures: dict, crop: int | None = None, seed: int = 0, scramble_all: bool = False) -> list:
    """Triplets (reference, better, worse, kind, names) from a dict of texture images (each at least 2·crop
    a side): the reference is a crop, ``better`` the disjoint diagonal crop of the same texture, and
    ``worse`` (a) the same crop of every other texture, (b) a phase-scrambled copy of the reference (textures
    with :func:`visible_structure` only), (c) spectrally shaped noise of the reference. Four reference crops
    (the quadrants) per texture; ``scramble_all`` asks (b) of every texture."""
    out = []
    names = list(textures)
    for n in names:
        img = np.asarray(textures[n], np.float64)
        c = crop or min(img.shape[:2]) // 2
        quads = [img[:c, :c], img[:c, -c:], img[-c:, -c:], img[-c:, :c]]
        structured = scramble_all or visible_structure(img)["structured"]
        for q in range(4):
            ref, other = quads[q], quads[(q + 2) % 4]
            for m in names:
                if m == n:
                    continue
                o = np.asarray(textures[m], np.float64)
                oq = [o[:c, :c], o[:c, -c:], o[-c:, -c:], o[-c:, :c]][q]
                out.append((ref, other, oq, "a", f"{n}|{m}|q{q}"))
            if structured:
                out.append((ref, other, phase_scramble(ref, seed + q), "b", f"{n}|scrambled|q{q}"))
            out.append((ref, other, spectral_noise(ref, seed + 17 + q), "c", f"{n}|noise|q{q}"))
    return out

