"""Causal auto-regressive (CAR) random fields: 2D (thesis 7.3.6) and 3D (7.3.5).

Model: Y_r = Θ X_r + e_r, with X_r the stacked values at the causal contextual neighbourhood I_r^c
(offsets before r in row-scan order) and e_r Gaussian white noise with covariance Σ (σ² in 2D).

Estimation is the Bayesian one with a normal-Wishart (normal-gamma in 2D) prior (eqs 7.17–7.23,
7.27–7.31):  Θ̂ᵀ = V_XX⁻¹ V_XY,  Σ̂ = λ/β,  λ = V_YY − V_XYᵀ V_XX⁻¹ V_XY,  V = Ṽ + V(0),
β(r) = β(0) + r − 1, with the exponential forgetting factor ψ of eq. 7.11 (weights ψ^(n−k) in scan
order; ψ = 1 gives the plain sums of eq. 7.10). The contextual neighbourhood and ψ are chosen among
candidates by the posterior statistic D_j of eq. 7.16 (the maximum a-posteriori model). When candidates
differ in ψ, D_j (a log evidence of differently weighted histories) is not comparable between them, and
all candidates are ranked by their prequential log-likelihood (the product of one-step-ahead predictive
densities in scan order, computed recursively with the forgetting factor), which equals the evidence
for ψ = 1.

Synthesis generates the field in scan order from the model equation (numba, ``nogil`` so several fields
run on threads) driven by seeded ziggurat white noise, after a burn-in margin on the top, left and right
so the crop does not show the zero start. A stability check synthesises a small probe field and watches its growth; a diverging model is
regularised by shrinking Θ towards zero until the probe is stable, and this is reported in the
returned :class:`CARModel` (``regularised``, ``shrink``) and by a :class:`NumericalWarning`.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numba
import numpy as np
from scipy.special import gammaln

from ...errors import InputError, NumericalWarning
from .noise import white_noise


# --------------------------------------------------------------------------- neighbourhoods

def causal_offsets(radius: int = 4) -> list[tuple[int, int]]:
    """All causal offsets (dy, dx) with dy < 0, or dy == 0 and dx < 0, within ``radius``,
    sorted by distance (then angle), i.e. the hierarchical causal neighbourhood order."""
    offs = []
    for dy in range(-radius, 1):
        for dx in range(-radius, radius + 1):
            if dy < 0 or (dy == 0 and dx < 0):
                if dy * dy + dx * dx <= radius * radius:
                    offs.append((dy, dx))
    offs.sort(key=lambda o: (o[0] ** 2 + o[1] ** 2, math.atan2(o[0], o[1])))
    return offs


def causal_neighbourhood(order: int) -> np.ndarray:
    """The causal neighbourhood of a given order: all causal offsets within the ``order``-th distinct
    distance. Order 1: the left and upper pixels (η = 2); order 2 adds the two upper diagonals (η = 4);
    order 3 adds distance 2 (η = 6, the thesis's usual six support pixels); ..."""
    if order < 1:
        raise InputError("CAR neighbourhood", "order ≥ 1", str(order))
    offs = causal_offsets(radius=max(2, order + 1))
    dists = sorted({o[0] ** 2 + o[1] ** 2 for o in offs})
    limit = dists[min(order, len(dists)) - 1]
    return np.array([o for o in offs if o[0] ** 2 + o[1] ** 2 <= limit], dtype=np.int64)


def _design(planes: np.ndarray, offsets: np.ndarray, margins=None):
    """Data vectors of all pixels whose whole causal neighbourhood lies inside the image.

    planes: (H, W, d). Returns Y (n, d) and X (n, d·η) in scan order, X blocks ordered by offset.
    ``margins`` (my, mx) fixes the excluded border, so that candidate neighbourhoods are compared on
    the same pixels."""
    H, W, d = planes.shape
    my = int(-offsets[:, 0].min())
    mx = int(np.abs(offsets[:, 1]).max())
    if margins is not None:
        my, mx = max(my, margins[0]), max(mx, margins[1])
    if H <= my + 1 or W <= 2 * mx + 1:
        raise InputError("CAR estimation", f"an image larger than the neighbourhood ({my + 2}x{2 * mx + 2})",
                         f"{H}x{W}")
    core = planes[my:, mx:W - mx]
    Y = core.reshape(-1, d)
    cols = []
    for dy, dx in offsets:
        cols.append(planes[my + dy:H + dy, mx + dx:W - mx + dx].reshape(-1, d))
    X = np.concatenate(cols, axis=1)
    return Y, X


@dataclass
class CARModel:
    """A fitted CAR model of one (multi)spectral plane (d = 1 for 2D CAR)."""

    offsets: np.ndarray          # (η, 2) causal offsets (dy, dx)
    theta: np.ndarray            # (d, d·η) parameter matrix Θ = [A_1 ... A_η]
    sigma: np.ndarray            # (d, d) noise covariance Σ
    mean: np.ndarray             # (d,) removed before fitting
    psi: float = 1.0             # forgetting factor
    statistic: float = 0.0       # D_j of the chosen model
    candidates: list = field(default_factory=list)   # (order, ψ, D_j) of all candidates tried
    regularised: bool = False
    shrink: float = 1.0
    train_var: np.ndarray | None = None  # (d,) variance of the training plane (divergence monitor)

    @property
    def d(self) -> int:
        return self.theta.shape[0]

    @property
    def eta(self) -> int:
        return len(self.offsets)


def _statistics(Y, X, psi, prior):
    n = len(Y)
    if psi < 1.0:
        w = psi ** np.arange(n - 1, -1, -1, dtype=np.float64)
        Xw = X * w[:, None]
        count = float(w.sum())
    else:
        Xw = X
        count = float(n)
    Vxx = Xw.T @ X
    Vxy = Xw.T @ Y
    Vyy = (Y * (w[:, None] if psi < 1.0 else 1.0)).T @ Y
    scale = max(np.trace(Vxx) / max(1, Vxx.shape[0]), 1e-300)
    Vxx = Vxx + prior * scale * np.eye(Vxx.shape[0])
    Vyy = Vyy + prior * scale * np.eye(Vyy.shape[0])
    return Vxx, Vxy, Vyy, count


def _raw_statistics(Y, X, psi):
    """Σ w X Xᵀ, Σ w X Yᵀ, Σ w Y Yᵀ and Σ w (w = ψ^(n−k), 1 for ψ = 1), without the prior."""
    n = len(Y)
    if psi < 1.0:
        w = psi ** np.arange(n - 1, -1, -1, dtype=np.float64)
        Xw = X * w[:, None]
        return Xw.T @ X, Xw.T @ Y, (Y * w[:, None]).T @ Y, float(w.sum())
    return X.T @ X, X.T @ Y, Y.T @ Y, float(n)


def _block(raw, m):
    Vxx, Vxy, Vyy, count = raw
    return Vxx[:m, :m], Vxy[:m], Vyy, count


def _prior_statistics(Vxx, Vxy, Vyy, count, prior):
    """The sums with the normal-Wishart prior V(0) = prior · mean diag(Ṽ_XX) · I added (as :func:`_statistics`)."""
    scale = max(np.trace(Vxx) / max(1, Vxx.shape[0]), 1e-300)
    return (Vxx + prior * scale * np.eye(Vxx.shape[0]), Vxy, Vyy + prior * scale * np.eye(Vyy.shape[0]), count)


def decision_statistic(Vxx, lam, beta, beta0, d, eta) -> float:
    """D_j of eq. 7.16 (up to the common constant k)."""
    s1, logdet_xx = np.linalg.slogdet(Vxx)
    s2, logdet_lam = np.linalg.slogdet(lam)
    if s1 <= 0 or s2 <= 0:
        return -np.inf
    D = -d / 2 * logdet_xx - (beta - d * eta + d + 1) / 2 * logdet_lam + d * d * eta / 2 * np.log(np.pi)
    for i in range(1, d + 1):
        D += gammaln((beta - d * eta + d + 2 - i) / 2) - gammaln((beta0 - d * eta + d + 2 - i) / 2)
    return float(D)


@numba.njit(cache=True, nogil=True)
def _prequential(Y, X, psi, prior_scale):
    n, d = Y.shape
    m = X.shape[1]
    P = np.eye(m) / prior_scale          # V_XX^-1 with the prior
    B = np.zeros((m, d))                  # Θ^T = V_XX^-1 V_XY
    lam = np.eye(d) * prior_scale         # λ
    beta = 1.0 * (m + 1)
    total = 0.0
    Px = np.empty(m)
    for t in range(n):
        x = X[t]
        for a in range(m):
            acc = 0.0
            for b in range(m):
                acc += P[a, b] * x[b]
            Px[a] = acc
        q = 0.0
        for a in range(m):
            q += x[a] * Px[a]
        # prediction error and its variance (λ/β)(1 + q/ψ) under the forgetting-weighted history
        s = 1.0 + q / psi
        ll = 0.0
        e = np.empty(d)
        for c in range(d):
            pred = 0.0
            for a in range(m):
                pred += B[a, c] * x[a]
            e[c] = Y[t, c] - pred
        if t > 2 * m:
            for c in range(d):
                var = lam[c, c] / beta * s
                ll += -0.5 * (np.log(2 * np.pi * var) + e[c] * e[c] / var)
            total += ll
        # recursive least squares with forgetting: V ← ψ V + x xᵀ
        denom = psi + q
        for a in range(m):
            for b in range(m):
                P[a, b] = (P[a, b] - Px[a] * Px[b] / denom) / psi
        for a in range(m):
            k = Px[a] / denom
            for c in range(d):
                B[a, c] += k * e[c]
        for c in range(d):
            for c2 in range(d):
                lam[c, c2] = psi * lam[c, c2] + e[c] * e[c2] * psi / denom
        beta = psi * beta + 1.0
    return total


def prequential_loglik(Y, X, psi: float = 1.0, prior: float = 1e-6) -> float:
    """Sum of one-step-ahead Gaussian predictive log-densities of the rows of Y (scan order) given X,
    with parameters re-estimated recursively (RLS) under forgetting factor ψ. Diagonal of Σ only."""
    scale = max(float(np.mean(np.sum(X * X, axis=0))), 1e-300) * prior + 1e-300
    return float(_prequential(np.ascontiguousarray(Y, np.float64), np.ascontiguousarray(X, np.float64),
                              float(psi), scale))


def fit_car(planes, orders=(1, 2, 3), psis=(1.0,), prior: float = 1e-6, check_stability: bool = True,
            seed: int = 0, stable_selection: bool = True) -> CARModel:
    """Fit a CAR model to ``planes`` (H, W) for 2D CAR or (H, W, d) for 3D CAR.

    Parameters
    ----------
    orders : candidate causal neighbourhood orders (see :func:`causal_neighbourhood`).
    psis : candidate forgetting factors ψ ∈ (0, 1].
    prior : strength of the normal-Wishart prior V(0) = prior · mean diag(Ṽ) · I (regularises
        near-singular estimates, e.g. constant images).
    check_stability : probe the synthesis and regularise a diverging model (reported).
    stable_selection : with ``check_stability``, the chosen model is the candidate of the highest D_j (or
        prequential likelihood) among those whose synthesis is stable, as the thesis does by inspecting
        the syntheses (7.4.1: "using the set of model parameters producing stable synthesis"); only when no
        candidate is stable is the best one shrunk. Without it the best candidate is always taken and
        shrunk when it diverges.
    """
    a = np.asarray(planes, np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if not np.all(np.isfinite(a)):
        raise InputError("CAR estimation", "finite pixel values", "NaN or inf")
    mean = a.reshape(-1, a.shape[2]).mean(axis=0)
    c = a - mean
    d = c.shape[2]
    found = []
    cands = []
    for psi in psis:
        if not 0 < psi <= 1:
            raise InputError("CAR estimation", "forgetting factor 0 < ψ ≤ 1", str(psi))
    all_offs = np.concatenate([causal_neighbourhood(o) for o in orders])
    margins = (int(-all_offs[:, 0].min()), int(np.abs(all_offs[:, 1]).max()))
    # hierarchical neighbourhoods are nested: each order's offsets are a prefix of the largest one's (sorted
    # by distance, then angle), so one design matrix and one set of sums serve every candidate
    big = causal_neighbourhood(max(orders))
    Yb, Xb = _design(c, big, margins)
    sums = {psi: _raw_statistics(Yb, Xb, psi) for psi in psis}
    for order in orders:
        offs = causal_neighbourhood(order)
        if not np.array_equal(offs, big[:len(offs)]):       # not nested (cannot happen for these orders)
            Y, X = _design(c, offs, margins)
            sub = None
        else:
            sub = d * len(offs)
            Y, X = Yb, Xb[:, :sub]
        eta = len(offs)
        beta0 = d * eta + 1.0
        for psi in psis:
            if sub is not None:
                Vxx, Vxy, Vyy, count = _prior_statistics(*(a for a in _block(sums[psi], sub)), prior)
            else:
                Vxx, Vxy, Vyy, count = _statistics(Y, X, psi, prior)
            thetaT = np.linalg.solve(Vxx, Vxy)            # (dη, d)
            lam = Vyy - Vxy.T @ thetaT
            lam = 0.5 * (lam + lam.T)
            beta = beta0 + count - 1
            D = decision_statistic(Vxx, lam, beta, beta0, d, eta)
            sigma = lam / beta
            # With one ψ the candidates are ranked by D_j (eq. 7.16). Candidates with another ψ see
            # another amount of history, so D_j is not comparable; then every candidate is ranked by its
            # prequential log-likelihood: the sum of one-step-ahead predictive log-densities of all
            # pixels in scan order, each predicted from the forgetting-weighted history before it.
            # For ψ = 1 that is the log evidence D_j estimates; for ψ < 1 it is its adaptive analogue.
            score = D if len(psis) == 1 else prequential_loglik(Y, X, psi, prior)
            cands.append((int(order), float(psi), D))
            found.append((score, len(found), offs, thetaT.T.copy(), sigma, psi, D))
    found.sort(key=lambda f: (-f[0], f[1]))
    # constant or near-constant planes: a tiny noise floor keeps the synthesis well defined
    floor = 1e-12 * max(1.0, float(np.abs(mean).max()) ** 2)
    tv = np.maximum(c.reshape(-1, d).var(axis=0), floor)

    def make(f):
        _, _, offs, theta, sigma, psi, D = f
        return CARModel(offs, theta, sigma + floor * np.eye(d), mean, psi=psi, statistic=D, candidates=cands,
                        train_var=tv)
    # the probe: four times the plane's size (a divergence shows within a few hundred rows), 128 to 320 a side
    probe = int(np.clip(4 * max(c.shape[:2]), 128, 320))
    if check_stability and stable_selection and len(found) > 1:
        for f in found:
            m = make(f)
            if _probe_ok(m, tv, seed, (probe, probe)):
                return m
    model = make(found[0])
    if check_stability:
        stabilise(model, reference_var=tv, seed=seed, probe=(probe, probe))
    return model


def synthesize_car_checked(model: CARModel, shape, seed: int = 0) -> np.ndarray:
    """:func:`synthesize_car` with a divergence monitor: a field that blows up at this size (which the
    probe of :func:`stabilise` may miss for very slow divergence) is regularised further (Θ shrunk)
    and synthesised again; this is reported by a NumericalWarning and the model's ``regularised``."""
    y = synthesize_car(model, shape, seed=seed)
    ref = model.train_var if model.train_var is not None else np.diag(model.sigma) * 10.0
    tries = 0
    while diverged(y - model.mean if model.d > 1 else y - model.mean[0], ref) and tries < 40:
        model.theta = model.theta * 0.95
        model.shrink *= 0.95
        model.regularised = True
        tries += 1
        y = synthesize_car(model, shape, seed=seed)
    if tries:
        warnings.warn(f"CAR synthesis at {tuple(shape)} diverged; parameters shrunk to {model.shrink:.3f} of the "
                      f"estimate to keep it bounded", NumericalWarning, stacklevel=2)
    return y


# --------------------------------------------------------------------------- synthesis

@numba.njit(cache=True, nogil=True)
def _synth2d_fused(gamma, dy, dx, noise, scale, mean, margin, H, W):
    """The 2D recursion driven by float32 unit noise; returns the (H, W) crop plus the mean (float32).

    Each row is done in two passes: first the noise and every term from earlier rows (independent
    across the row, so the compiler vectorises it), then, in scan order, the terms from the same row
    (dy = 0), which are the only serial dependency."""
    Ht, Wt = noise.shape
    eta = dy.shape[0]
    Y = np.zeros((Ht, Wt))
    base = np.empty(Wt)
    n_same = 0
    for k in range(eta):
        if dy[k] == 0:
            n_same += 1
    ks = np.empty(n_same, np.int64)
    kp = np.empty(eta - n_same, np.int64)
    a = 0
    b = 0
    for k in range(eta):
        if dy[k] == 0:
            ks[a] = k
            a += 1
        else:
            kp[b] = k
            b += 1
    for i in range(Ht):
        for j in range(Wt):
            base[j] = scale * noise[i, j]
        for q in range(kp.shape[0]):
            k = kp[q]
            ii = i + dy[k]
            if ii < 0:
                continue
            g = gamma[k]
            off = dx[k]
            lo = max(0, -off)
            hi = min(Wt, Wt - off)
            row = Y[ii]
            for j in range(lo, hi):
                base[j] += g * row[j + off]
        yrow = Y[i]
        for j in range(Wt):
            acc = base[j]
            for q in range(ks.shape[0]):
                k = ks[q]
                jj = j + dx[k]
                if jj >= 0:
                    acc += gamma[k] * yrow[jj]
            yrow[j] = acc
    out = np.empty((H, W), np.float32)
    for i in range(H):
        for j in range(W):
            out[i, j] = Y[i + margin, j + margin] + mean
    return out


@numba.njit(cache=True, nogil=True)
def _synth3d_fused(theta, dy, dx, noise, chol, mean, margin, H, W):
    """Vector recursion Y_r = Σ_k A_k Y_{r+s_k} + L e_r driven by float32 unit noise; returns the crop + mean."""
    Ht, Wt, d = noise.shape
    eta = dy.shape[0]
    my = 0
    mx = 0
    for k in range(eta):
        my = max(my, -dy[k])
        mx = max(mx, abs(dx[k]))
    Y = np.empty((Ht, Wt, d))
    acc = np.empty(d)
    for i in range(Ht):
        inner = i >= my
        for j in range(Wt):
            for a in range(d):
                v = 0.0
                for b in range(a + 1):
                    v += chol[a, b] * noise[i, j, b]
                acc[a] = v
            fast = inner and j >= mx and j < Wt - mx
            for k in range(eta):
                ii = i + dy[k]
                jj = j + dx[k]
                if fast or (ii >= 0 and jj >= 0 and jj < Wt):
                    for a in range(d):
                        v = 0.0
                        for b in range(d):
                            v += theta[a, k * d + b] * Y[ii, jj, b]
                        acc[a] += v
            for a in range(d):
                Y[i, j, a] = acc[a]
    out = np.empty((H, W, d), np.float32)
    for i in range(H):
        for j in range(W):
            for a in range(d):
                out[i, j, a] = Y[i + margin, j + margin, a] + mean[a]
    return out


def default_margin(model: "CARModel") -> int:
    """Burn-in rows/columns synthesised and discarded around the output (the field starts from zeros)."""
    return int(max(16, 4 * np.abs(model.offsets).max()))


def synthesize_car(model: CARModel, shape, seed: int = 0, margin: int | None = None, rng=None) -> np.ndarray:
    """Synthesise a field of ``shape`` (H, W) from ``model``; returns float32 (H, W) for d = 1, else (H, W, d)
    (the recursion itself runs in float64).

    The white noise is the cached seeded texture of :func:`btfstudio.core.models.mrf.noise.white_noise` (or
    drawn from ``rng`` when given), the recursion runs in a numba kernel.
    """
    H, W = int(shape[0]), int(shape[1])
    if margin is None:
        margin = default_margin(model)
    d = model.d
    ev = np.linalg.eigvalsh(model.sigma)
    chol = np.linalg.cholesky(model.sigma) if np.all(ev > 0) else np.diag(np.sqrt(np.maximum(np.diag(model.sigma), 0)))
    Ht, Wt = H + margin, W + 2 * margin
    dy = np.ascontiguousarray(model.offsets[:, 0])
    dx = np.ascontiguousarray(model.offsets[:, 1])
    if d == 1:
        noise = rng.standard_normal((Ht, Wt), dtype=np.float32) if rng is not None else white_noise(seed, (Ht, Wt))
        return _synth2d_fused(np.ascontiguousarray(model.theta[0]), dy, dx, noise, float(chol[0, 0]),
                              float(model.mean[0]), margin, H, W)
    e = rng.standard_normal((Ht, Wt, d), dtype=np.float32) if rng is not None else white_noise(seed, (Ht, Wt, d))
    return _synth3d_fused(np.ascontiguousarray(model.theta), dy, dx, e, np.ascontiguousarray(chol),
                          np.ascontiguousarray(model.mean, np.float64), margin, H, W)


def stabilise(model: CARModel, reference_var, seed: int = 0, probe=(320, 320), max_steps: int = 80) -> CARModel:
    """Detect a diverging CAR synthesis and regularise it by shrinking Θ; report what was done."""
    ref = np.asarray(reference_var, np.float64)
    ok = _probe_ok(model, ref, seed, probe)
    if ok:
        return model
    theta0 = model.theta.copy()
    shrink = 1.0
    for _ in range(max_steps):
        shrink *= 0.97
        model.theta = theta0 * shrink
        if _probe_ok(model, ref, seed, probe):
            break
    model.regularised = True
    model.shrink = shrink
    warnings.warn(f"CAR model (η={model.eta}, ψ={model.psi}) diverged in synthesis; parameters shrunk by "
                  f"{shrink:.3f} to stabilise it", NumericalWarning, stacklevel=2)
    return model


def _probe_ok(model, ref_var, seed, probe):
    """Synthesise a probe field; a stable model's variance levels off after the burn-in, a diverging
    one keeps growing (geometrically) from one block of rows (or columns) to the next."""
    rows, cols = (probe, probe) if np.isscalar(probe) else probe
    mean = model.mean
    model.mean = np.zeros_like(mean)
    try:
        y = synthesize_car(model, (rows, cols), seed=seed, margin=32).astype(np.float64)
    finally:
        model.mean = mean
    if not np.all(np.isfinite(y)) or np.abs(y).max() > 1e30:
        return False
    y = y.reshape(rows, cols, -1)
    growing = exploded = False
    for f in (y, y.transpose(1, 0, 2)):
        q = f.shape[0] // 4
        b2 = f[2 * q:3 * q].reshape(-1, f.shape[2]).var(axis=0)
        b3 = f[3 * q:].reshape(-1, f.shape[2]).var(axis=0)
        growing |= bool(np.any(b3 > 1.5 * np.maximum(b2, 1e-300)))
        exploded |= bool(np.any(b3 > 25.0 * np.maximum(ref_var, 1e-300)))
    return not (growing or exploded)


@numba.njit(cache=True, nogil=True)
def _quarter_stats(f):
    """One pass over (H, W, d): any non-finite or huge value, and per-channel variance of the first and
    last quarter of the rows."""
    H, W, d = f.shape
    q = max(1, H // 4)
    s = np.zeros((2, d))
    s2 = np.zeros((2, d))
    bad = False
    for part in range(2):
        r0 = 0 if part == 0 else H - q
        for i in range(r0, r0 + q):
            for j in range(W):
                for c in range(d):
                    v = f[i, j, c]
                    if not (abs(v) <= 1e30):
                        bad = True
                    s[part, c] += v
                    s2[part, c] += v * v
    n = q * W
    var = s2 / n - (s / n) ** 2
    return bad, var[0], var[1]


def diverged(field, reference_var) -> bool:
    """Whether a synthesised field has blown up (non-finite, or far above the model's variance)."""
    f = np.asarray(field)
    if f.ndim == 2:
        f = f[..., None]
    bad, top, bottom = _quarter_stats(np.ascontiguousarray(f))
    if bad:
        return True
    ref = np.maximum(np.asarray(reference_var, np.float64), 1e-300)
    return bool(np.any(bottom > 25.0 * ref) or np.any(bottom > 8.0 * np.maximum(top, 1e-300)))


def model_autocorrelation(model: CARModel, lags, grid: int = 256) -> np.ndarray:
    """The autocorrelation the model itself implies at ``lags`` (dy, dx), per channel: (n_lags, d).

    From the spectral density of the causal AR field, S(ω) = A(ω)⁻¹ Σ A(ω)⁻ᴴ with
    A(ω) = I − Σ_k A_k e^{iω·s_k}, inverse-transformed on a ``grid``² torus (exact up to the
    wrap-around of correlations longer than the grid)."""
    d = model.d
    wy = 2 * np.pi * np.fft.fftfreq(grid)[:, None, None, None]
    wx = 2 * np.pi * np.fft.fftfreq(grid)[None, :, None, None]
    A = np.broadcast_to(np.eye(d, dtype=complex), (grid, grid, d, d)).copy()
    for k, (dy, dx) in enumerate(model.offsets):
        Ak = model.theta[:, k * d:(k + 1) * d]
        A = A - Ak[None, None] * np.exp(1j * (wy * dy + wx * dx))
    Ainv = np.linalg.inv(A)
    S = Ainv @ model.sigma @ np.conj(np.swapaxes(Ainv, -1, -2))
    diag = np.real(np.stack([S[..., c, c] for c in range(d)], axis=-1))   # (grid, grid, d)
    ac = np.real(np.fft.ifft2(diag, axes=(0, 1)))
    var = ac[0, 0]
    lags = np.asarray(lags, int).reshape(-1, 2)
    # ac[(dy, dx)] = E[Y_r Y_{r+(dy,dx)}]; correlation is symmetric under lag negation
    return np.stack([ac[dy % grid, dx % grid] / var for dy, dx in lags])
