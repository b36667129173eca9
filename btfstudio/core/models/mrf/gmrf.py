"""Gaussian–Markov random field (GMRF) on a torus (thesis 7.3.7).

Model: Ỹ_r = Σ_{s ∈ I_r} a_s Ỹ_{r−s} + e_r with a symmetric non-causal neighbourhood (s ∈ I ⇒ −s ∈ I,
a_s = a_−s) and correlated noise (eq. 7.38). The support set is chosen by the correlation method: candidate
lags ranked by their sample autocorrelation, added while the criterion n·ln σ² + k·ln n (BIC; with the exact
likelihood for ``method='ml'``) improves. Synthesis is the exact non-iterative FFT method on the torus
(eq. 7.42): the power spectrum S(ω) = σ² / (1 − 2 Σ_s a_s cos(ω·s)) must be positive.

Two estimators:

* ``method='ml'`` (default): the exact Gaussian likelihood on the torus (of the plane's periodic
  component, so that the jump across the border does not become stripes), maximised under the validity
  constraint (on a grid twice as fine as the plane's for planes under 128², with the model's spectral density at most four times
  the largest smoothed periodogram value, so that no zero of d(ω) hides between the grid's frequencies). On a toroidal lattice the likelihood is Σ_ω ½[ln(τ·d(ω)) − I(ω)·τ·d(ω)] with I the
  periodogram, d(ω) = 1 − 2 Σ a_s cos(ω·s) and τ = 1/σ²; in θ = (τ, τ·a) it is concave, and it tends to −∞
  as d(ω) → 0, so its maximum (found by Newton's method with a backtracking line search that keeps d > 0)
  is always a valid GMRF. As an exponential family, the maximum reproduces the sample autocovariance at
  the support lags exactly. The support lags are tried in correlation order, each warm-started from the
  previous solution.
* ``method='ls'``: the thesis's pseudo-likelihood (least-squares) estimate of eqs 7.39–7.41. It can give a
  non-valid GMRF (on real photographs it usually does); the estimate is then shrunk until it is valid, σ²
  rescaled so the field keeps the sample variance, and this is reported (``regularised``, ``shrink`` and a
  NumericalWarning).

An ML estimate is checked on a fine frequency grid as well (the constraint holds on the training grid);
should it dip below zero between the grid points it is shrunk and reported the same way.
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


def _periodogram_half(c):
    """Periodogram of a centred plane on the rfft2 grid, with the weights that make sums over it sums over
    the full grid (2 for the columns with a conjugate twin)."""
    H, W = c.shape
    F = np.fft.rfft2(c)
    I = (np.abs(F) ** 2) / c.size
    w = np.full(F.shape[1], 2.0)
    w[0] = 1.0
    if W % 2 == 0:
        w[-1] = 1.0
    wy = 2 * np.pi * np.fft.fftfreq(H)[:, None]
    wx = 2 * np.pi * np.fft.rfftfreq(W)[None, :]
    return I.ravel(), np.broadcast_to(w[None, :], F.shape).ravel(), wy, wx


def _basis(lags, wy, wx, cache=None):
    """(n_freq, 1 + k) features φ(ω) = (1, −2cos(ω·s_1), ..., −2cos(ω·s_k)); columns kept in ``cache``."""
    def col(dy, dx):
        key = (int(dy), int(dx))
        if cache is not None and key in cache:
            return cache[key]
        v = (-2.0 * np.cos(wy * dy + wx * dx)).ravel()
        if cache is not None:
            cache[key] = v
        return v
    cols = [np.ones(wy.shape[0] * wx.shape[1])] + [col(dy, dx) for dy, dx in lags]
    return np.stack(cols, axis=1)


def _ml(Phi, I, w, theta0, C=None, floor: float = 1e-3, max_iter: int = 60, tol: float = 1e-10):
    """Maximise g(θ) = Σ w [ln(φᵀθ) − I φᵀθ] over φᵀθ > 0 (Newton, backtracking). Returns θ, g(θ).

    ``C`` (m, 1 + k): the features on a finer frequency grid where the spectrum must stay valid too:
    every step keeps Cθ ≥ ``floor``, i.e. the model's spectral density 1/(φᵀθ) (in units of the sample
    variance) stays below 1/floor between the training grid's frequencies as well."""
    theta = np.asarray(theta0, np.float64).copy()
    lin = Phi @ theta
    if np.any(lin <= 0):
        raise ValueError("start point is not valid")
    cl = None if C is None else C @ theta
    g = float(np.sum(w * (np.log(lin) - I * lin)))
    b = (w * I) @ Phi
    for _ in range(max_iter):
        inv = w / lin
        grad = inv @ Phi - b
        Hm = (Phi * (inv / lin)[:, None]).T @ Phi
        try:
            step = np.linalg.solve(Hm + 1e-12 * np.trace(Hm) * np.eye(len(theta)), grad)
        except np.linalg.LinAlgError:
            break
        dec = float(grad @ step)
        if dec < tol * max(1.0, abs(g)):
            break
        t = 1.0
        dl = Phi @ step
        neg = dl < 0
        if np.any(neg):
            t = min(1.0, 0.99 * float(np.min(-lin[neg] / dl[neg])))
        if cl is not None:
            # the fine-grid constraint is linear in the step: C(θ + t·s) ≥ floor up to t_max
            dc = C @ step
            down = dc < 0
            if np.any(down):
                t = min(t, float(np.min((cl[down] - floor) / -dc[down])))
            if t <= 0:
                break
        while t > 1e-12:
            new_lin = lin + t * dl
            if np.all(new_lin > 0):
                gn = float(np.sum(w * (np.log(new_lin) - I * new_lin)))
                if gn >= g + 1e-4 * t * dec:
                    break
            t *= 0.5
        else:
            break
        theta = theta + t * step
        lin = lin + t * dl
        if cl is not None:
            cl = cl + t * dc
        g = gn
    return theta, g


def fit_gmrf(plane, radius: int = 3, max_lags: int = 12, prior: float = 1e-6, min_positive: float = 1e-4,
             method: str = "ml") -> GMRFModel:
    """Fit a GMRF to one monospectral plane (H, W); ``method`` 'ml' (constrained exact likelihood, default)
    or 'ls' (the thesis's pseudo-likelihood, shrunk to validity when needed)."""
    y = np.asarray(plane, np.float64)
    if y.ndim != 2:
        raise InputError("GMRF estimation", "a monospectral plane (H, W)", f"shape {y.shape}")
    if not np.all(np.isfinite(y)):
        raise InputError("GMRF estimation", "finite pixel values", "NaN or inf")
    if method not in ("ml", "ls"):
        raise InputError("GMRF estimation method", "'ml' or 'ls'", repr(method))
    mean = float(y.mean())
    c = y - mean
    var = float(np.mean(c * c))
    n = c.size
    if var <= 1e-30:  # constant plane: a white field of negligible variance reproduces it
        return GMRFModel(half_plane_lags(1)[:0], np.zeros(0), 0.0, mean)
    cand = half_plane_lags(radius)
    rho = np.array([np.mean(c * np.roll(c, (dy, dx), (0, 1))) / var for dy, dx in cand])
    order = np.argsort(-np.abs(rho), kind="stable")
    if method == "ml":
        return _fit_ml(c, cand, order[:max_lags], mean, var, min_positive)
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


def _fit_ml(c, cand, order, mean, var, min_positive):
    n = c.size
    # the periodogram of the plane's periodic component (Moisan): a photograph is not periodic, and the jump
    # across its border would put a cross of power along both frequency axes that a toroidal model then
    # reproduces as stripes along the image axes
    from .structure import periodic_component
    c = periodic_component(c)
    c = c - c.mean()
    I, w, wy, wx = _periodogram_half(c)
    w = np.ascontiguousarray(w)
    scale = 1.0 / var
    Iu = I * scale                              # work in units of the sample variance
    theta = np.array([1.0])
    g = float(np.sum(w * (np.log(1.0) - Iu)))
    best_bic = -2.0 * g
    chosen: list = []
    # validity between the training grid's frequencies: for planes under 128² a grid twice as fine (at least
    # 64²; larger planes' grids are fine enough for a trig polynomial of degree ≤ 3), where the
    # model's spectral density may not exceed 4× the largest (3×3-smoothed) periodogram value: without the
    # bound the optimum can park a zero of d(ω) between two grid frequencies, a spectral spike that the
    # synthesis shows as a sinusoid the texture does not have
    Hc, Wc = (max(2 * c.shape[0], 64), max(2 * c.shape[1], 64)) if min(c.shape) < 128 else c.shape
    Ifull = np.abs(np.fft.fft2(c)) ** 2 / c.size / var
    from scipy import ndimage
    floor = 1.0 / (4.0 * float(ndimage.uniform_filter(Ifull, 3, mode="wrap").max()))
    cy = 2 * np.pi * np.fft.fftfreq(Hc)[:, None]
    cx = 2 * np.pi * np.fft.rfftfreq(Wc)[None, :]
    train_cols, fine_cols = {}, {}
    for idx in order:
        trial = chosen + [int(idx)]
        Phi = _basis(cand[trial], wy, wx, train_cols)
        th, gt = _ml(Phi, Iu, w, np.concatenate([theta, [0.0]]), C=_basis(cand[trial], cy, cx, fine_cols),
                     floor=floor)
        bic = -2.0 * gt + len(trial) * np.log(n)
        if bic < best_bic - 1e-9:
            chosen, theta, g, best_bic = trial, th, gt, bic
        else:
            break
    # φᵀθ = θ_0 (1 − 2 Σ (θ_s/θ_0) cos(ω·s)) in units of the sample variance: a_s = θ_s/θ_0, σ² = var/θ_0
    a = theta[1:] / theta[0]
    model = GMRFModel(cand[chosen].reshape(-1, 2), np.asarray(a, np.float64), float(var / theta[0]), mean)
    _make_valid(model, (max(2 * c.shape[0], 128), max(2 * c.shape[1], 128)), min_positive * 0.5)
    if model.regularised:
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
