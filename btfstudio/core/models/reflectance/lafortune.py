"""One-lobe Lafortune model of reflectance fields, fitted by a batched Levenberg–Marquardt solver.

Model (thesis eq. 8.11), for one pixel and colour channel of a reflectance field R_v::

    Y(u) = ρ · (Dx ux + Dy uy + Dz uz)^n        (0 where D·u ≤ 0)

with u the unit light vector in the sample frame (θ from the normal, design.md; the thesis's
elevation convention of eq. 8.1 is converted, not copied). Parameters are stored in the order
``(ρ, Dx, Dy, Dz, n)``.

Scale degeneracy
----------------
ρ (cD·u)^n = ρ c^n (D·u)^n: the five parameters are defined up to one scale. After every accepted
step the solver normalises D so that max over the sampled lights of D·u is exactly 1 (and rescales
ρ by c^n), so ρ is the lobe's peak value over the measured lights, (D·u)^n never overflows however
large n becomes, and medians of parameters over pixels (the thesis's two-stage initialisation) are
meaningful. The null direction left in JᵀJ is handled by the Marquardt damping.

Solver
------
Each fit is a tiny problem (5 parameters, L ≈ 81 samples); millions are solved in a numba
``prange`` loop. Per fit: analytic Jacobian, 5×5 normal equations (JᵀJ + λ·(diag JᵀJ + ε)) solved
in registers by Cholesky, a fixed iteration budget with early exit when the relative decrease of
the cost falls below ``tol``. ρ ≥ 0 and n ∈ [n_min, n_max] are enforced by projection. Samples
that are NaN (missing) are ignored; samples at or above ``saturation`` are one-sided (the model is
only penalised when it predicts less than the clipped value). Results are always finite.

Two-stage initialisation (thesis 8.2.1)
---------------------------------------
Stage 1 fits a subset of the pixels (``init_sample`` of them, drawn with ``seed``; all when
``init_sample`` is None) from the fixed start ``D = (0, 0, 1), n = 1``; stage 2 fits every pixel
from the median (per channel) of the stage-1 parameters. In both stages ρ starts at its
closed-form least-squares value for the starting lobe.
"""
from __future__ import annotations

import numpy as np
import numba as nb

from ...errors import InputError

__all__ = ["PARAMS", "fit_lafortune", "fit_reflectance_field", "lafortune_eval", "lafortune_image",
           "light_vectors", "default_start", "fit_samples", "two_stage_start", "START_MODES"]

PARAMS = ("rho", "Dx", "Dy", "Dz", "n")
_EPS_S = 1e-9


def default_start() -> np.ndarray:
    """The fixed stage-1 start (ρ is replaced by its closed-form value per fit)."""
    return np.array([1.0, 0.0, 0.0, 1.0, 1.0])


# --------------------------------------------------------------------------- numba kernels

@nb.njit(cache=True, fastmath=False, inline="always")
def _resid(f, y, sat):
    if y != y:  # NaN: missing sample
        return 0.0
    if y >= sat:
        return f - sat if f < sat else 0.0
    return f - y


@nb.njit(cache=True)
def _evaluate(p, y, w, U, sat, g, ls, sv):
    """Weighted cost (Σ w r²) of parameters p; fills g = (D·u)^n, ls = ln(D·u) and sv = D·u (0 where D·u ≤ 0).
    Returns (cost, max s)."""
    L = y.shape[0]
    rho, dx, dy, dz, n = p[0], p[1], p[2], p[3], p[4]
    cost = 0.0
    smax = -1.0
    for l in range(L):
        s = dx * U[l, 0] + dy * U[l, 1] + dz * U[l, 2]
        if s > smax:
            smax = s
        if s > _EPS_S:
            lg = np.log(s)
            e = n * lg
            if e > 80.0:
                e = 80.0
            gl = np.exp(e)
            sv[l] = s
        else:
            lg = 0.0
            gl = 0.0
            sv[l] = 0.0
        g[l] = gl
        ls[l] = lg
        r = _resid(rho * gl, y[l], sat)
        cost += w[l] * r * r
    return cost, smax


@nb.njit(cache=True)
def _normal_eq(p, y, w, U, sat, g, ls, sv, A, b):
    """JᵀWJ (A, upper triangle filled symmetrically) and JᵀWr (b) at p, from g and ls of _evaluate."""
    L = y.shape[0]
    rho, n = p[0], p[4]
    for i in range(5):
        b[i] = 0.0
        for j in range(5):
            A[i, j] = 0.0
    j0 = 0.0
    for l in range(L):
        gl = g[l]
        if gl <= 0.0:
            continue
        f = rho * gl
        r = _resid(f, y[l], sat)
        yl = y[l]
        if yl != yl or (yl >= sat and f >= sat):
            continue
        s = sv[l]
        if s < 1e-6:
            s = 1e-6
        c = rho * n * gl / s
        j0 = gl
        j1 = c * U[l, 0]
        j2 = c * U[l, 1]
        j3 = c * U[l, 2]
        j4 = f * ls[l]
        if w[l] != 1.0:  # weighted: scale residual and Jacobian row by √w
            sw = np.sqrt(w[l])
            r *= sw; j0 *= sw; j1 *= sw; j2 *= sw; j3 *= sw; j4 *= sw
        A[0, 0] += j0 * j0; A[0, 1] += j0 * j1; A[0, 2] += j0 * j2; A[0, 3] += j0 * j3; A[0, 4] += j0 * j4
        A[1, 1] += j1 * j1; A[1, 2] += j1 * j2; A[1, 3] += j1 * j3; A[1, 4] += j1 * j4
        A[2, 2] += j2 * j2; A[2, 3] += j2 * j3; A[2, 4] += j2 * j4
        A[3, 3] += j3 * j3; A[3, 4] += j3 * j4
        A[4, 4] += j4 * j4
        b[0] += j0 * r; b[1] += j1 * r; b[2] += j2 * r; b[3] += j3 * r; b[4] += j4 * r
    for i in range(5):
        for j in range(i):
            A[i, j] = A[j, i]


@nb.njit(cache=True)
def _solve5(A, lam, b, M, x):
    """Solve (A + lam·(diag A + eps)) x = -b by Cholesky. Returns False if not positive definite."""
    scale = 0.0
    for i in range(5):
        scale += A[i, i]
    eps = 1e-12 * scale + 1e-30
    for i in range(5):
        for j in range(5):
            M[i, j] = A[i, j]
        M[i, i] = A[i, i] + lam * (A[i, i] + eps) + eps
    # Cholesky in place (lower)
    for j in range(5):
        d = M[j, j]
        for k in range(j):
            d -= M[j, k] * M[j, k]
        if not (d > 0.0):
            return False
        d = np.sqrt(d)
        M[j, j] = d
        for i in range(j + 1, 5):
            v = M[i, j]
            for k in range(j):
                v -= M[i, k] * M[j, k]
            M[i, j] = v / d
    for i in range(5):
        v = -b[i]
        for k in range(i):
            v -= M[i, k] * x[k]
        x[i] = v / M[i, i]
    for i in range(4, -1, -1):
        v = x[i]
        for k in range(i + 1, 5):
            v -= M[k, i] * x[k]
        x[i] = v / M[i, i]
    return True


@nb.njit(cache=True)
def _normalise(p, smax, g, ls, sv):
    """Rescale D so that max s = 1 and ρ by smax^n; update g and ls consistently."""
    if smax > _EPS_S and smax != 1.0:
        lm = np.log(smax)
        e = p[4] * lm
        if e > 700.0:
            e = 700.0
        fac = np.exp(e)
        p[0] = p[0] * fac
        p[1] /= smax; p[2] /= smax; p[3] /= smax
        for l in range(g.shape[0]):
            if g[l] > 0.0:
                g[l] = g[l] / fac
                ls[l] = ls[l] - lm
                sv[l] = sv[l] / smax


@nb.njit(cache=True)
def _closed_form_rho(y, w, sat, g):
    num = 0.0
    den = 0.0
    for l in range(y.shape[0]):
        yl = y[l]
        if yl != yl:
            continue
        if yl > sat:
            yl = sat
        num += w[l] * yl * g[l]
        den += w[l] * g[l] * g[l]
    if den > 0.0 and num > 0.0:
        return num / den
    return 0.0


@nb.njit(cache=True)
def _fit_one(y, w, U, p0, max_iter, tol, sat, n_min, n_max, lam0, p, g, ls, sv, A, b, M, x, pt, gt, lst, svt):
    """Fit one ABRDF sample vector y (L,). Writes parameters to p; returns (cost, iterations)."""
    L = y.shape[0]
    ysum = 0.0
    nvalid = 0
    for l in range(L):
        yl = y[l]
        if yl == yl:
            nvalid += 1
            if yl > 0.0:
                ysum += yl
    for i in range(5):
        p[i] = p0[i]
    if p[4] < n_min:
        p[4] = n_min
    if p[4] > n_max:
        p[4] = n_max
    if nvalid == 0 or ysum <= 0.0:  # black or empty ABRDF: the model is exactly 0
        c, smax = _evaluate(p, y, w, U, sat, g, ls, sv)
        _normalise(p, smax, g, ls, sv)
        p[0] = 0.0
        return 0.0, 0
    c, smax = _evaluate(p, y, w, U, sat, g, ls, sv)
    if smax <= _EPS_S:  # start lobe sees no light: fall back to the normal lobe
        p[1] = 0.0; p[2] = 0.0; p[3] = 1.0
        c, smax = _evaluate(p, y, w, U, sat, g, ls, sv)
    _normalise(p, smax, g, ls, sv)
    p[0] = _closed_form_rho(y, w, sat, g)
    c, smax = _evaluate(p, y, w, U, sat, g, ls, sv)
    _normal_eq(p, y, w, U, sat, g, ls, sv, A, b)
    lam = lam0
    it = 0
    while it < max_iter:
        it += 1
        if not _solve5(A, lam, b, M, x):
            lam *= 10.0
            if lam > 1e12:
                break
            continue
        for i in range(5):
            pt[i] = p[i] + x[i]
        if pt[0] < 0.0:
            pt[0] = 0.0
        if pt[4] < n_min:
            pt[4] = n_min
        if pt[4] > n_max:
            pt[4] = n_max
        ct, smt = _evaluate(pt, y, w, U, sat, gt, lst, svt)
        if ct < c and smt > _EPS_S and ct == ct:
            rel = (c - ct) / (c + 1e-300)
            for i in range(5):
                p[i] = pt[i]
            for l in range(L):
                g[l] = gt[l]
                ls[l] = lst[l]
                sv[l] = svt[l]
            _normalise(p, smt, g, ls, sv)
            c = ct
            if rel < tol:
                break
            _normal_eq(p, y, w, U, sat, g, ls, sv, A, b)
            lam *= 0.3
            if lam < 1e-9:
                lam = 1e-9
        else:
            lam *= 10.0
            if lam > 1e12:
                break
    # finite guarantee
    for i in range(5):
        if not np.isfinite(p[i]):
            p[0] = 0.0; p[1] = 0.0; p[2] = 0.0; p[3] = 1.0; p[4] = 1.0
            c = 0.0
            for l in range(L):
                if y[l] == y[l]:
                    c += w[l] * y[l] * y[l]
            break
    return c, it


@nb.njit(cache=True)
def _peak_start(y, w, U, n0, out):
    """Data-driven start: D along the y⁴-weighted mean light direction; n from a y²-weighted log-linear
    regression ln y = ln ρ + n ln(D·u) over the bright samples (``n0`` when ``n0`` > 0 is given, or
    when the regression is degenerate). Samples of weight w = 0 are ignored."""
    sx = 0.0; sy = 0.0; sz = 0.0
    ymax = 0.0
    for l in range(y.shape[0]):
        yl = y[l]
        if yl == yl and yl > 0.0 and w[l] > 0.0:
            q = yl * yl
            q = q * q
            sx += q * U[l, 0]; sy += q * U[l, 1]; sz += q * U[l, 2]
            if yl > ymax:
                ymax = yl
    nr = np.sqrt(sx * sx + sy * sy + sz * sz)
    out[0] = 1.0
    if nr > 0.0:
        out[1] = sx / nr; out[2] = sy / nr; out[3] = sz / nr
    else:
        out[1] = 0.0; out[2] = 0.0; out[3] = 1.0
    out[4] = 1.0 if n0 <= 0.0 else n0
    if n0 > 0.0 or ymax <= 0.0:
        return
    sw = 0.0; sa = 0.0; sb = 0.0; saa = 0.0; sab = 0.0
    for l in range(y.shape[0]):
        yl = y[l]
        if not (yl == yl) or yl <= 1e-3 * ymax or not (w[l] > 0.0):
            continue
        s = out[1] * U[l, 0] + out[2] * U[l, 1] + out[3] * U[l, 2]
        if s <= 1e-3:
            continue
        a = np.log(s)
        b = np.log(yl)
        q = yl * yl
        sw += q; sa += q * a; sb += q * b; saa += q * a * a; sab += q * a * b
    den = sw * saa - sa * sa
    if sw > 0.0 and den > 1e-12 * sw * sw:
        n = (sw * sab - sa * sb) / den
        if n == n:
            out[4] = min(max(n, 0.05), 200.0)


@nb.njit(cache=True, parallel=True)
def _fit_batch(Y, Wt, U, P0, use_peak, n_peak, retry_rel, max_iter, tol, sat, n_min, n_max, lam0, out, cost, iters):
    N, L = Y.shape
    nchunk = min(N, 256)
    per = (N + nchunk - 1) // nchunk
    per_fit_start = P0.shape[0] == N
    per_fit_w = Wt.shape[0] == N
    for ch in nb.prange(nchunk):
        lo = ch * per
        hi = min(N, lo + per)
        if lo >= hi:
            continue
        p = np.empty(5); pt = np.empty(5); x = np.empty(5); b = np.empty(5); q = np.empty(5)
        A = np.empty((5, 5)); M = np.empty((5, 5))
        g = np.empty(L); ls = np.empty(L); gt = np.empty(L); lst = np.empty(L)
        sv = np.empty(L); svt = np.empty(L)
        y = np.empty(L)
        for k in range(lo, hi):
            w = Wt[k] if per_fit_w else Wt[0]
            yy = 0.0
            for l in range(L):
                y[l] = Y[k, l]
                if y[l] == y[l]:
                    yy += w[l] * y[l] * y[l]
            p0 = P0[k] if per_fit_start else P0[0]
            if use_peak:
                _peak_start(y, w, U, n_peak, q)
                c, it = _fit_one(y, w, U, q, max_iter, tol, sat, n_min, n_max, lam0, p, g, ls, sv, A, b, M, x, pt, gt, lst, svt)
                # retry the thesis's start only on the failure mode of a bad local minimum: a high
                # residual with the exponent collapsed (a step-like lobe) or the budget exhausted
                if retry_rel >= 0.0 and c > retry_rel * yy and (p[4] < 0.1 or it >= max_iter):
                    for i in range(5):
                        q[i] = p[i]
                    c2, it2 = _fit_one(y, w, U, p0, max_iter, tol, sat, n_min, n_max, lam0, p, g, ls, sv, A, b, M, x,
                                       pt, gt, lst, svt)
                    it += it2
                    if c2 < c:
                        c = c2
                    else:
                        for i in range(5):
                            p[i] = q[i]
            else:
                c, it = _fit_one(y, w, U, p0, max_iter, tol, sat, n_min, n_max, lam0, p, g, ls, sv, A, b, M, x, pt, gt, lst, svt)
            for i in range(5):
                out[k, i] = p[i]
            cost[k] = c
            iters[k] = it


# --------------------------------------------------------------------------- public API

def light_vectors(lights) -> np.ndarray:
    """(L, 3) float64 unit light vectors from a Sampling, (L, 2) angles in degrees or (L, 3) vectors."""
    from ...geometry import Sampling, sph_to_vec_deg
    if isinstance(lights, Sampling):
        return np.ascontiguousarray(lights.vectors, dtype=np.float64)
    a = np.asarray(lights, dtype=np.float64)
    if a.ndim == 2 and a.shape[1] == 2:
        return np.ascontiguousarray(sph_to_vec_deg(a[:, 0], a[:, 1]))
    if a.ndim == 2 and a.shape[1] == 3:
        nrm = np.linalg.norm(a, axis=1, keepdims=True)
        return np.ascontiguousarray(a / np.where(nrm > 0, nrm, 1.0))
    raise InputError("light directions", "a Sampling, (L, 2) angles or (L, 3) vectors", f"shape {a.shape}")


def fit_lafortune(samples, lights, *, start=None, peak_start: bool = False, n_peak: float = 1.0,
                  retry_rel: float = -1.0, max_iter: int = 40, tol: float = 1e-6,
                  saturation: float | None = None, n_min: float = 1e-3, n_max: float = 1e4,
                  lambda0: float = 1e-3, weights=None):
    """Fit one Lafortune lobe to each row of ``samples``.

    Parameters
    ----------
    samples : array (N, L)
        Reflectance values of N independent fits (pixel × channel) at L lights. NaN = missing.
    lights : Sampling, (L, 2) degrees or (L, 3) vectors
        Light directions in the sample frame.
    start : array (5,) or (N, 5), optional
        Starting parameters (ρ is replaced by its closed-form value). Default :func:`default_start`.
    peak_start : bool
        Start each fit from its own data: D along the y⁴-weighted mean light direction, n = ``n_peak``
        (``n_peak`` ≤ 0: n from a log-linear regression on the bright samples). ``start`` is then the
        fallback start (see ``retry_rel``).
    retry_rel : float
        With ``peak_start``: fits whose final cost exceeds ``retry_rel · Σy²`` with the exponent
        collapsed below 0.1 or the iteration budget used up are refitted from ``start`` and the
        better result is kept (negative: never).
    max_iter : int
        Iteration budget per fit (speed vs accuracy).
    tol : float
        Early exit when an accepted step lowers the cost by less than this relative amount.
    saturation : float, optional
        Samples ≥ this value are treated as clipped (one-sided residual). None: no clipping.
    n_min, n_max : float
        Bounds of the exponent.
    lambda0 : float
        Initial Marquardt damping.
    weights : array (L,) or (N, L), optional
        Per-sample weights w ≥ 0 of the squared residuals (cost Σ w (f − y)²); None: all 1. PLM's
        refinement uses them to fit in the 8-bit encoded domain (see :mod:`.refine`).

    Returns
    -------
    params : float64 (N, 5)
        (ρ, Dx, Dy, Dz, n), normalised so that max over the lights of D·u is 1. Always finite.
    cost : float64 (N,)
        Final (weighted) sum of squared residuals.
    iterations : int32 (N,)
    """
    Y = np.ascontiguousarray(np.asarray(samples, dtype=np.float64))
    if Y.ndim != 2:
        raise InputError("samples", "a 2-D array (fits, lights)", f"shape {Y.shape}")
    U = light_vectors(lights)
    if U.shape[0] != Y.shape[1]:
        raise InputError("samples", f"{U.shape[0]} light samples per fit", f"{Y.shape[1]}")
    Y = np.where(np.isinf(Y), np.nan, Y)
    P0 = default_start()[None] if start is None else np.asarray(start, dtype=np.float64).reshape(-1, 5)
    if P0.shape[0] not in (1, Y.shape[0]):
        raise InputError("start", f"(5,) or ({Y.shape[0]}, 5) parameters", f"shape {P0.shape}")
    P0 = np.ascontiguousarray(np.nan_to_num(P0, nan=1.0, posinf=1.0, neginf=0.0))
    N = Y.shape[0]
    if weights is None:
        Wt = np.ones((1, Y.shape[1]))
    else:
        Wt = np.asarray(weights, dtype=np.float64)
        Wt = Wt.reshape(1, -1) if Wt.ndim == 1 else Wt
        if Wt.ndim != 2 or Wt.shape[1] != Y.shape[1] or Wt.shape[0] not in (1, N):
            raise InputError("weights", f"({Y.shape[1]},) or ({N}, {Y.shape[1]}) sample weights", f"shape {Wt.shape}")
        Wt = np.ascontiguousarray(np.clip(np.nan_to_num(Wt, nan=0.0, posinf=0.0, neginf=0.0), 0.0, None))
    out = np.empty((N, 5))
    cost = np.empty(N)
    iters = np.empty(N, np.int32)
    if N:
        sat = np.inf if saturation is None else float(saturation)
        _fit_batch(Y, Wt, U, P0, bool(peak_start), float(n_peak), float(retry_rel), int(max_iter), float(tol), sat,
                   float(n_min), float(n_max), float(lambda0), out, cost, iters)
    return out, cost, iters


START_MODES = ("fixed", "median", "peak", "peak+median")


def two_stage_start(samples, lights, *, channels=None, init_sample: int | None = 4096, seed: int = 0,
                    **kw) -> np.ndarray:
    """The thesis's stage 1: per-channel median of parameters fitted from the fixed start.

    Parameters
    ----------
    samples : (N, L) array; channels : (N,) int channel of each row (None: one group).
    init_sample : int or None
        Number of rows per channel fitted in stage 1 (None: all of them).
    seed : int
        Seed of the stage-1 subset.

    Returns
    -------
    start : (N, 5) starting parameters for stage 2.
    """
    Y = np.asarray(samples)
    N = Y.shape[0]
    ch = np.zeros(N, np.int64) if channels is None else np.asarray(channels)
    start = np.tile(default_start(), (N, 1))
    rng = np.random.default_rng(seed)
    kw = {k: v for k, v in kw.items() if k not in ("peak_start", "retry_rel", "n_peak")}
    for c in np.unique(ch):
        rows = np.flatnonzero(ch == c)
        if init_sample is not None and rows.size > init_sample:
            rows_s = np.sort(rng.choice(rows, init_sample, replace=False))
        else:
            rows_s = rows
        p, _, _ = fit_lafortune(Y[rows_s], lights, **kw)
        ok = p[:, 0] > 0
        med = np.median(p[ok], axis=0) if ok.any() else default_start()
        start[rows] = med
    return start


def fit_samples(samples, lights, *, channels=None, start_mode: str = "peak+median", init_sample: int | None = 4096,
                seed: int = 0, retry_rel: float = 0.3, n_peak: float = 0.0, **kw):
    """Fit rows of ``samples`` with one of the start strategies.

    Parameters
    ----------
    start_mode : {'fixed', 'median', 'peak', 'peak+median'}
        'fixed': one stage from :func:`default_start`. 'median': the thesis's two stages (stage 1 on
        ``init_sample`` rows per channel from the fixed start, stage 2 from the median). 'peak': each
        fit starts from its data (:func:`fit_lafortune` ``peak_start``; ``n_peak`` ≤ 0: exponent from a
        log-linear regression). 'peak+median' (default): 'peak', and fits that end in the bad-minimum
        failure mode (see ``retry_rel`` of :func:`fit_lafortune`) are refitted from the thesis's median
        start, keeping the better.
    **kw : passed to :func:`fit_lafortune`.

    Returns
    -------
    params (N, 5), cost (N,), iterations (N,) (stage-1 fits are not included), stage1_fits : int
    """
    if start_mode not in START_MODES:
        raise InputError("start_mode", f"one of {START_MODES}", repr(start_mode))
    Y = np.asarray(samples)
    stage1 = 0
    start = None
    if start_mode in ("median", "peak+median"):
        start = two_stage_start(Y, lights, channels=channels, init_sample=init_sample, seed=seed, **kw)
        ch = np.zeros(len(Y)) if channels is None else np.asarray(channels)
        stage1 = int(sum(min(int((ch == c).sum()), init_sample or 10 ** 18) for c in np.unique(ch)))
    peak = start_mode in ("peak", "peak+median")
    p, c, it = fit_lafortune(Y, lights, start=start, peak_start=peak, n_peak=n_peak,
                             retry_rel=retry_rel if start_mode == "peak+median" else -1.0, **kw)
    return p, c, it, stage1


def fit_reflectance_field(field, lights, *, start_mode: str = "peak+median", init_sample: int | None = 4096,
                          seed: int = 0, **kw):
    """Fit LM parameters to every pixel and channel of one reflectance field.

    Parameters
    ----------
    field : array (L, H, W, C)
        All lights of one view (linear values).
    lights : light directions (see :func:`fit_lafortune`).
    start_mode, init_sample, seed : see :func:`fit_samples`.
    **kw : passed to :func:`fit_lafortune`.

    Returns
    -------
    params : float32 (H, W, C, 5); cost : float32 (H, W, C); iterations : int32 (H, W, C)
    """
    F = np.asarray(field)
    if F.ndim != 4:
        raise InputError("reflectance field", "an array (lights, H, W, channels)", f"shape {F.shape}")
    L, H, W, C = F.shape
    Y = np.ascontiguousarray(np.moveaxis(F, 0, -1).reshape(H * W * C, L), dtype=np.float64)
    channels = np.tile(np.arange(C), H * W)
    p, c, it, _ = fit_samples(Y, lights, channels=channels, start_mode=start_mode, init_sample=init_sample,
                              seed=seed, **kw)
    return (p.reshape(H, W, C, 5).astype(np.float32), c.reshape(H, W, C).astype(np.float32),
            it.reshape(H, W, C))


def _peak_start_py(y, U, n0: float = 1.0) -> np.ndarray:
    """The data-driven start of :func:`fit_lafortune` (``peak_start``) for one sample vector."""
    out = np.empty(5)
    _peak_start(np.ascontiguousarray(y, np.float64), np.ones(len(y)), np.ascontiguousarray(U, np.float64), float(n0),
                out)
    return out


@nb.njit(cache=True, parallel=True)
def _eval_kernel(P, U, out):
    """out[l, k] = ρ_k (max(D_k·u_l, 0))^n_k (the arithmetic of :func:`_lafortune_eval_np`), over (N, 5) lobes."""
    N = P.shape[0]
    L = U.shape[0]
    for k in nb.prange(N):
        rho, dx, dy, dz, n = P[k, 0], P[k, 1], P[k, 2], P[k, 3], P[k, 4]
        for l in range(L):
            s = dx * U[l, 0] + dy * U[l, 1] + dz * U[l, 2]
            if s > _EPS_S:
                e = n * np.log(s)
                if e > 80.0:
                    e = 80.0
                out[l, k] = np.float32(rho * np.exp(e))
            else:
                out[l, k] = np.float32(rho * 0.0)


def _lafortune_eval_np(P, U):
    s = np.einsum("...k,lk->l...", P[..., 1:4], U)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ln = np.log(np.where(s > _EPS_S, s, 1.0))
        g = np.where(s > _EPS_S, np.exp(np.minimum(P[..., 4] * ln, 80.0)), 0.0)
    return (P[..., 0] * g).astype(np.float32)


def lafortune_eval(params, lights) -> np.ndarray:
    """Evaluate LM parameters (..., 5) at lights (L, ...) -> values (L, ...), float32.

    ``lights`` as in :func:`fit_lafortune`, or a single (3,) vector / (θ, φ) pair in degrees. One fused
    numba pass over the lobes (parallel); tiny inputs and non-finite parameters take the numpy path.
    """
    P = np.asarray(params, dtype=np.float64)
    a = np.asarray(lights, dtype=np.float64)
    if a.ndim == 1:
        a = a[None]
    U = light_vectors(a)
    lead = P.shape[:-1]
    flat = np.ascontiguousarray(P.reshape(-1, 5))
    if flat.shape[0] * U.shape[0] < 4096 or not np.isfinite(flat).all():
        return _lafortune_eval_np(P, U)
    out = np.empty((U.shape[0], flat.shape[0]), np.float32)
    _eval_kernel(flat, U, out)
    return out.reshape((U.shape[0],) + lead)


def lafortune_image(params, light) -> np.ndarray:
    """One image (H, W, C) from parameters (H, W, C, 5) at one light (a (3,) vector or (θ, φ) degrees)."""
    return lafortune_eval(params, light)[0]
