"""Statistics of pairwise judgements: exact binomial intervals, Thurstone Case V scaling to JOD units
(batched maximum likelihood, bootstrap over observers) and Bradley–Terry scores (``choix``).

JOD units (just-objectionable differences, as Pérez-Ortiz and Mantiuk's ``pwcmp``): under Thurstone's
Case V an observer prefers condition i over j with probability Φ((s_i − s_j)/σ), and σ is chosen so
that a difference of 1 JOD is preferred by 75 % of the population: σ = 1/Φ⁻¹(0.75) ≈ 1.4826. The scale
is anchored: the anchor condition (the original) is 0 JOD.

Every fit is batched: ``counts`` may carry any leading axes (bootstrap replicates, simulated
sessions), all fitted together by Newton's method on the concave log-likelihood, so 200 sessions × 500
bootstrap replicates cost one vectorised solve per iteration.
"""
from __future__ import annotations

import numpy as np
from scipy import special, stats

from ..errors import InputError

__all__ = ["SIGMA_JOD", "corrected_percentiles", "clopper_pearson", "binomial_p_greater", "binomial_p_less", "thurstone_fit",
           "thurstone_probability", "bootstrap_observers", "bradley_terry", "LOGIT_75"]

#: σ of Thurstone Case V in JOD units: Φ(1/σ) = 0.75
SIGMA_JOD = float(1.0 / special.ndtri(0.75))
#: log-odds of 75 %: a Bradley–Terry log-strength difference of LOGIT_75 is 1 JOD-equivalent
LOGIT_75 = float(np.log(3.0))


def clopper_pearson(k, n, level: float = 0.95):
    """Exact (Clopper–Pearson) binomial interval for k successes in n trials (arrays broadcast).

    Returns (lower, upper); for n = 0 the interval is (0, 1)."""
    k = np.asarray(k, float)
    n = np.asarray(n, float)
    a = (1.0 - level) / 2.0
    with np.errstate(invalid="ignore", divide="ignore"):
        lo = np.where(k > 0, stats.beta.ppf(a, k, n - k + 1), 0.0)
        hi = np.where(k < n, stats.beta.ppf(1 - a, k + 1, n - k), 1.0)
    lo = np.where(n > 0, lo, 0.0)
    hi = np.where(n > 0, hi, 1.0)
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


def binomial_p_greater(k, n, p0: float) -> float:
    """One-sided exact p-value of k or more successes in n trials when the rate is p0."""
    if n <= 0:
        return 1.0
    return float(stats.binom.sf(int(k) - 1, int(n), p0))


def binomial_p_less(k, n, p0: float) -> float:
    """One-sided exact p-value of k or fewer successes in n trials when the rate is p0."""
    if n <= 0:
        return 1.0
    return float(stats.binom.cdf(int(k), int(n), p0))


def thurstone_probability(diff_jod, noise: float = 1.0):
    """P(prefer a over b) for a scale difference s_a − s_b in JOD, for an observer whose noise is
    ``noise`` times the population's (Case V)."""
    return special.ndtr(np.asarray(diff_jod, float) / (SIGMA_JOD * noise))


def _ratio(z):
    """φ(z)/Φ(z), stable for very negative z."""
    return np.exp(-0.5 * z * z - 0.5 * np.log(2 * np.pi) - special.log_ndtr(z))


def thurstone_fit(counts, anchor: int = 0, *, prior_sd: float = 8.0, max_iter: int = 50, tol: float = 1e-9,
                  return_cov: bool = False):
    """Maximum-likelihood Thurstone Case V scale in JOD from a count matrix.

    Parameters
    ----------
    counts : array (..., n, n)
        ``counts[..., i, j]`` = times condition i was preferred over j (the diagonal is ignored).
        Leading axes are independent problems, all fitted together.
    anchor : int
        The condition fixed at 0 JOD.
    prior_sd : float
        A weak zero-mean Gaussian prior (in JOD) on every free scale value: it keeps a unanimous pair
        or a condition that was never compared finite (the same role as pwcmp's prior); 8 JOD changes
        an estimate from 80 comparisons by less than 0.01 JOD.
    return_cov : bool
        Also return the Laplace covariance (..., n, n) of the scale (zero row and column at the anchor).

    Returns
    -------
    scale : array (..., n), ``scale[..., anchor] == 0``; with ``return_cov``, (scale, cov).
    """
    C = np.asarray(counts, float)
    if C.ndim < 2 or C.shape[-1] != C.shape[-2]:
        raise InputError("counts", "a square count matrix (..., n, n)", f"shape {C.shape}")
    if np.any(C < 0) or not np.all(np.isfinite(C)):
        raise InputError("counts", "non-negative finite counts", "negative or non-finite values")
    n = C.shape[-1]
    if not 0 <= anchor < n:
        raise InputError("anchor", f"a condition index in [0, {n})", repr(anchor))
    lead = C.shape[:-2]
    C = C.reshape((-1, n, n)).copy()
    idx = np.arange(n)
    C[:, idx, idx] = 0.0
    B = C.shape[0]
    free = np.array([k for k in range(n) if k != anchor], int)
    s = np.zeros((B, n))
    lam = 1.0 / prior_sd ** 2 if prior_sd else 0.0
    sig = SIGMA_JOD
    active = np.ones(B, bool)
    for _ in range(max_iter):
        a = np.flatnonzero(active)
        if a.size == 0:
            break
        sa = s[a]
        Z = (sa[:, :, None] - sa[:, None, :]) / sig          # z_ij
        Ca = C[a]
        R = _ratio(Z)                                          # φ/Φ at z_ij
        # gradient of L wrt s_i: Σ_j C_ij r(z_ij)/σ − Σ_j C_ji r(z_ji)/σ
        CR = Ca * R
        G = (CR.sum(axis=2) - CR.sum(axis=1)) / sig - lam * sa
        Hz = R * (Z + R)                                       # −d² log Φ / dz² > 0
        W = Ca * Hz
        Sym = W + W.transpose(0, 2, 1)
        A = (Sym.sum(axis=2)[:, :, None] * np.eye(n) - Sym) / sig ** 2 + lam * np.eye(n)
        Af = A[:, free[:, None], free[None, :]]
        step = np.linalg.solve(Af, G[:, free, None])[..., 0]
        step = np.clip(step, -3.0, 3.0)
        sa[:, free] += step
        s[a] = sa
        done = np.max(np.abs(step), axis=1) < tol
        active[a[done]] = False
    s[:, anchor] = 0.0
    scale = s.reshape(lead + (n,))
    if not return_cov:
        return scale
    Z = (s[:, :, None] - s[:, None, :]) / sig
    R = _ratio(Z)
    W = C * (R * (Z + R))
    Sym = W + W.transpose(0, 2, 1)
    A = (Sym.sum(axis=2)[:, :, None] * np.eye(n) - Sym) / sig ** 2 + lam * np.eye(n)
    cov = np.zeros((B, n, n))
    cov[:, free[:, None], free[None, :]] = np.linalg.inv(A[:, free[:, None], free[None, :]])
    return scale, cov.reshape(lead + (n, n))


def bootstrap_observers(observer_counts, anchor: int = 0, *, n_boot: int = 500, seed: int = 0,
                        level: float = 0.95, prior_sd: float = 8.0):
    """Bootstrap over observers: resample observers with replacement, refit, percentile intervals.

    Parameters
    ----------
    observer_counts : array (..., O, n, n)
        Count matrices of each observer; leading axes are independent sessions (fitted together).

    Returns
    -------
    dict with ``scale`` (..., n) the fit to all observers, ``lower``, ``upper`` (..., n) the
    percentile interval (:func:`corrected_percentiles`) and ``samples`` (..., n_boot, n).
    """
    X = np.asarray(observer_counts, float)
    if X.ndim < 3:
        raise InputError("observer_counts", "per-observer count matrices (..., O, n, n)", f"shape {X.shape}")
    lead, O, n = X.shape[:-3], X.shape[-3], X.shape[-1]
    Xf = X.reshape((-1, O, n * n))
    S = Xf.shape[0]
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, O, size=(S, n_boot, O))
    # multiplicity of each observer in each replicate: (S, B, O); replicate counts = M @ X
    M = np.zeros((S, n_boot, O))
    np.add.at(M, (np.arange(S)[:, None, None], np.arange(n_boot)[None, :, None], pick), 1.0)
    Cb = np.einsum("sbo,sok->sbk", M, Xf).reshape(S, n_boot, n, n)
    samples = thurstone_fit(Cb, anchor, prior_sd=prior_sd)
    full = thurstone_fit(Xf.sum(axis=1).reshape(S, n, n), anchor, prior_sd=prior_sd)
    lo, hi = corrected_percentiles(samples, full, O, level)
    return {"scale": full.reshape(lead + (n,)), "lower": lo.reshape(lead + (n,)), "upper": hi.reshape(lead + (n,)),
            "samples": samples.reshape(lead + (n_boot, n))}


def corrected_percentiles(samples, estimate, n_units: int, level: float = 0.95):
    """Percentile interval of bootstrap ``samples`` (S, B, n) around ``estimate`` (S, n), its deviations
    from the estimate widened by √(N/(N−1)) for N resampled units: resampling N of N units gives a
    bootstrap variance (N−1)/N of the sampling variance (Efron & Tibshirani 1993, ch. 5), which matters
    with the 10–30 observers of a session."""
    a = (1.0 - level) / 2.0
    q_lo, q_hi = np.quantile(samples, [a, 1.0 - a], axis=-2)
    f = np.sqrt(n_units / (n_units - 1.0)) if n_units > 1 else 1.0
    return estimate + f * (q_lo - estimate), estimate + f * (q_hi - estimate)


def bradley_terry(counts, anchor: int = 0, alpha: float = 0.01) -> np.ndarray:
    """Bradley–Terry log-strengths by ``choix`` (I-LSR, a small ridge ``alpha`` for unanimous pairs), as
    JOD-equivalents: divided by log 3 so that a difference of 1 is 75 % preference, anchored at 0."""
    import choix
    C = np.asarray(counts, float)
    n = C.shape[0]
    data = []
    for i in range(n):
        for j in range(n):
            if i != j and C[i, j] > 0:
                data.extend([(i, j)] * int(round(C[i, j])))
    if not data:
        return np.zeros(n)
    params = choix.ilsr_pairwise(n, data, alpha=alpha)
    return (params - params[anchor]) / LOGIT_75
