"""Gaussian–Markov random field (GMRF) on a torus (thesis 7.3.7).

Model: Ỹ_r = Σ_{s ∈ I_r} a_s Ỹ_{r−s} + e_r with a symmetric non-causal neighbourhood (s ∈ I ⇒ −s ∈ I,
a_s = a_−s) and correlated noise (eq. 7.38). Parameters are the pseudo-likelihood (least-squares)
estimates of eqs 7.39–7.41 on the toroidal lattice. The support set is chosen by the correlation
method: candidate lags ranked by their sample autocorrelation, added while the pseudo-likelihood
criterion n·ln σ² + k·ln n (BIC) improves. Synthesis is the exact non-iterative FFT method on the
torus (eq. 7.42): the power spectrum S(ω) = σ² / (1 − 2 Σ_s a_s cos(ω·s)) must be positive; an
estimate that violates it (a non-valid GMRF) is shrunk until it holds, σ² is then rescaled so the field keeps
the sample variance, and this is reported (``regularised``, ``shrink`` and a NumericalWarning).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft

from ...errors import InputError, NumericalWarning
from .noise import white_spectrum


def half_plane_lags(radius: int = 3) -> np.ndarray:
    """One representative (dy, dx) of each symmetric lag pair ±s within ``radius``, sorted by distance."""
    lags = []
    for dy in range(0, radius + 1):
        for dx in range(-radius, radius + 1):
            if (dy > 0 or dx > 0) and dy * dy + dx * dx <= radius * radius:
                lags.append((dy, dx))
    lags.sort(key=lambda o: (o[0] ** 2 + o[1] ** 2, o))
    return np.array(lags, dtype=np.int64)


@dataclass
class GMRFModel:
    lags: np.ndarray     # (k, 2) one lag of each symmetric pair
    a: np.ndarray        # (k,) coefficients a_s = a_-s
    sigma2: float
    mean: float
    regularised: bool = False
    shrink: float = 1.0

    def denominator(self, shape) -> np.ndarray:
        """1 − 2 Σ a_s cos(ω·s) on the rfft2 frequency grid of ``shape``."""
        H, W = shape
        wy = 2 * np.pi * np.fft.fftfreq(H)
        wx = 2 * np.pi * np.fft.rfftfreq(W)
        if len(self.a) == 0:
            return np.ones((H, W // 2 + 1))
        dy = self.lags[:, 0].astype(np.float64)
        dx = self.lags[:, 1].astype(np.float64)
        # cos(ωy dy + ωx dx) = cos·cos − sin·sin, summed over lags as two small matrix products
        ay = np.outer(wy, dy)
        ax = np.outer(dx, wx)
        a = np.asarray(self.a, np.float64)
        den = 1.0 - 2.0 * ((np.cos(ay) * a) @ np.cos(ax) - (np.sin(ay) * a) @ np.sin(ax))
        return den


def _pair_sums(c, lags):
    return np.stack([np.roll(c, (dy, dx), (0, 1)) + np.roll(c, (-dy, -dx), (0, 1)) for dy, dx in lags], axis=-1)


def _ls(c, lags, prior):
    X = _pair_sums(c, lags).reshape(-1, len(lags))
    y = c.reshape(-1)
    G = X.T @ X
    G += prior * max(np.trace(G) / len(lags), 1e-300) * np.eye(len(lags))
    a = np.linalg.solve(G, X.T @ y)
    r = y - X @ a
    return a, float(np.mean(r * r))


def fit_gmrf(plane, radius: int = 3, max_lags: int = 12, prior: float = 1e-6, min_positive: float = 1e-4) -> GMRFModel:
    """Fit a GMRF to one monospectral plane (H, W)."""
    y = np.asarray(plane, np.float64)
    if y.ndim != 2:
        raise InputError("GMRF estimation", "a monospectral plane (H, W)", f"shape {y.shape}")
    if not np.all(np.isfinite(y)):
        raise InputError("GMRF estimation", "finite pixel values", "NaN or inf")
    mean = float(y.mean())
    c = y - mean
    var = float(np.mean(c * c))
    n = c.size
    if var <= 1e-30:  # constant plane: a white field of negligible variance reproduces it
        return GMRFModel(half_plane_lags(1)[:0], np.zeros(0), 0.0, mean)
    cand = half_plane_lags(radius)
    rho = np.array([np.mean(c * np.roll(c, (dy, dx), (0, 1))) / var for dy, dx in cand])
    order = np.argsort(-np.abs(rho), kind="stable")
    chosen = []
    best_bic = n * np.log(var)
    best = (np.zeros(0), var)
    for idx in order[:max_lags]:
        trial = chosen + [int(idx)]
        a, s2 = _ls(c, cand[trial], prior)
        bic = n * np.log(max(s2, 1e-300)) + len(trial) * np.log(n)
        if bic < best_bic - 1e-9:
            chosen, best_bic, best = trial, bic, (a, s2)
        else:
            break
    model = GMRFModel(cand[chosen].reshape(-1, 2), best[0], best[1], mean)
    _make_valid(model, c.shape, min_positive)
    if model.regularised:
        # shrinking the coefficients removes low-frequency power; give the field back its sample variance
        implied = model.sigma2 * float(np.mean(1.0 / _full_denominator(model, c.shape)))
        model.sigma2 *= var / max(implied, 1e-300)
    return model


def _full_denominator(model, shape):
    H, W = shape
    wy = 2 * np.pi * np.fft.fftfreq(H)[:, None]
    wx = 2 * np.pi * np.fft.fftfreq(W)[None, :]
    den = np.ones((H, W))
    for (dy, dx), a in zip(model.lags, model.a):
        den -= 2 * a * np.cos(wy * dy + wx * dx)
    return den


def _make_valid(model: GMRFModel, shape, min_positive):
    if len(model.a) == 0:
        return
    def valid():
        return model.denominator((64, 64)).min() > min_positive and model.denominator(shape).min() > min_positive

    if valid():
        return
    a0 = model.a.copy()
    s = 1.0
    for _ in range(200):
        s *= 0.98
        model.a = a0 * s
        if valid():
            break
    model.regularised, model.shrink = True, s
    warnings.warn(f"GMRF estimate is not a valid GMRF (non-positive power spectrum); coefficients shrunk by "
                  f"{s:.3f}", NumericalWarning, stacklevel=3)


def synthesize_gmrf(model: GMRFModel, shape, seed: int = 0, rng=None) -> np.ndarray:
    """Exact FFT synthesis on the torus of size ``shape`` (eq. 7.42): the spectrum of seeded white noise
    (cached, :func:`btfstudio.core.models.mrf.noise.white_spectrum`) shaped by √S(ω), one inverse FFT."""
    H, W = int(shape[0]), int(shape[1])
    if model.sigma2 <= 0:
        return np.full((H, W), model.mean, np.float32)
    if rng is not None:
        spec = sfft.rfft2(rng.standard_normal((H, W)).astype(np.float32), workers=1)
    else:
        spec = white_spectrum(seed, (H, W))
    den = np.maximum(model.denominator((H, W)), 1e-6)
    amp = np.sqrt(model.sigma2 / den).astype(np.float32)
    y = sfft.irfft2(spec * amp, s=(H, W), workers=1)
    y += np.float32(model.mean)
    return y


def model_autocorrelation(model: GMRFModel, lags, grid: int = 256) -> np.ndarray:
    """The autocorrelation the GMRF itself implies at ``lags`` (dy, dx): the inverse FFT of its power
    spectrum σ²/(1 − 2 Σ a_s cos(ω·s)) on a ``grid``² torus, normalised at lag 0."""
    S = model.sigma2 / np.maximum(_full_denominator(model, (grid, grid)), 1e-6)
    ac = np.real(np.fft.ifft2(S))
    lags = np.asarray(lags, int).reshape(-1, 2)
    return np.array([ac[dy % grid, dx % grid] / ac[0, 0] for dy, dx in lags])
