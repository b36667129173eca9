"""Photometric stereo: normal and albedo maps from images of one view under known lights (thesis 5.2.3, 7.2).

Model
-----
A Lambertian surface seen from a fixed view under a distant light ``l`` (unit vector, sample frame of
:mod:`btfstudio.core.geometry`) gives the reading ``I_c = ρ_c max(0, n · l)`` per colour channel ``c``.
With ``n`` readings the scaled normal ``g = ρ n`` solves ``L g = I`` in the least-squares sense
(thesis eq. 5.13 with the pseudo-inverse ``L⁺ = (LᵀL)⁻¹Lᵀ``).

* :func:`photometric_stereo` with ``robust=False`` (plain least squares) solves it for every pixel on
  the grey value (mean of the channels) for the normal, and gives the albedo per channel as the
  least-squares scale ``ρ_c = Σ s_i I_ci / Σ s_i²`` of the shading ``s_i = n · l_i`` (the normals
  per channel are returned too with ``per_channel=True``).
* ``robust=True`` rejects, per pixel, the readings the Lambertian model cannot explain: cast and attached
  shadows (too dark) and specular highlights (too bright). It starts from a trimmed fit (the darkest
  readings below ``shadow_fraction`` of the pixel's brightest and the brightest ``trim_high`` fraction
  are left out), then iterates a reweighted least squares with Tukey's biweight on the residuals scaled
  by their per-pixel median absolute deviation, and drops readings whose predicted shading
  ``n · l`` is not positive (attached shadow: the model is clipped there). A pixel keeps at least
  ``min_inliers`` readings; a pixel where that is impossible falls back to the plain fit and is flagged.

Everything is vectorised over pixels: one batched 3×3 solve per iteration.

Numerical care (each gives finite output and a :class:`~btfstudio.core.errors.NumericalWarning`):
grazing light sets (ill-conditioned ``L``), black pixels (no light reflected: normal set to +z,
albedo 0), saturated readings (excluded), pixels without shading variation (constant images: the
normal is the least-squares one, flagged invalid), normals turning away from the viewer (clamped).
Degenerate light sets (fewer than three lights, or coplanar directions) raise
:class:`~btfstudio.core.errors.InputError`.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, NumericalWarning
from ..geometry import Sampling, sph_to_vec_deg
from ..progress import report
from .options import RangeMapOptions

_D = RangeMapOptions()

__all__ = ["PSResult", "light_vectors", "check_lights", "photometric_stereo", "angular_error_deg",
           "render_lambertian"]


@dataclass
class PSResult:
    """Result of :func:`photometric_stereo`.

    Attributes
    ----------
    normals : float32 (H, W, 3)
        Unit normals in the sample frame, ``n_z > 0``.
    albedo : float32 (H, W, C)
        Albedo per channel (the Lambertian ``ρ``; reflectance factor, 1 = white).
    valid : bool (H, W)
        False where the pixel was black, had fewer than three usable readings or no shading variation.
    inliers : int16 (H, W)
        Number of readings used for the pixel's final fit.
    residual : float32 (H, W)
        RMS residual of the grey readings used, relative to the pixel's albedo.
    normals_channel : float32 (H, W, C, 3) or None
        Normals fitted per channel (``per_channel=True``).
    specular : bool (H, W) or None
        Pixels whose normal came from the specular (half-vector) fallback (robust with a ``view``).
    params : dict
        The knobs used (for provenance).
    warnings : list of str
        The numerical warnings raised.
    """

    normals: np.ndarray
    albedo: np.ndarray
    valid: np.ndarray
    inliers: np.ndarray
    residual: np.ndarray
    normals_channel: np.ndarray | None = None
    specular: np.ndarray | None = None
    params: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)


# --------------------------------------------------------------------------- lights

def light_vectors(lights) -> np.ndarray:
    """Unit light vectors (N, 3) from a :class:`Sampling`, (N, 2) (θ, φ) in degrees, or (N, 3) vectors."""
    if isinstance(lights, Sampling):
        return np.asarray(lights.vectors, dtype=np.float64)
    a = np.asarray(lights, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise InputError("light directions", "a Sampling, (N, 2) angles in degrees or (N, 3) vectors",
                         f"an array of shape {a.shape}")
    if a.shape[1] == 2:
        return sph_to_vec_deg(a[:, 0], a[:, 1])
    nrm = np.linalg.norm(a, axis=1, keepdims=True)
    if not np.all(np.isfinite(a)) or np.any(nrm < 1e-12):
        raise InputError("light directions", "finite, non-zero vectors", "a zero or non-finite vector")
    return a / nrm


def check_lights(L, *, source: str = "light set", min_lights: int = 3, rank_tol: float = 1e-3,
                 cond_warn: float = 4.0, grazing_deg: float = 75.0) -> dict:
    """Check that a light set determines normals; warn when it is ill-conditioned.

    Parameters
    ----------
    L : array (N, 3)
        Unit light vectors.
    source : str
        Named in messages.
    min_lights : int, default 3
    rank_tol : float, default 1e-3
        Lights are *coplanar* (degenerate) when the smallest singular value of ``L`` is below
        ``rank_tol`` times the largest.
    cond_warn : float, default 4.0
        A :class:`NumericalWarning` is raised when the condition number ``σ_max/σ_min`` of ``L``
        exceeds this. For three lights spread evenly in azimuth it is 3.9 at θ = 20°, 1.4 at 45°, 2.6 at
        75°, 4.0 at 80°, 40 at 89° (1.12 for bonn81, 1.41 for the sparse sampling).
    grazing_deg : float, default 75.0
        Lights at or beyond this polar angle count as grazing; a set where more than half are grazing
        always gets a :class:`NumericalWarning`.

    Returns
    -------
    dict with ``condition``, ``n_lights``, ``n_grazing``.
    """
    L = np.asarray(L, dtype=np.float64)
    n = L.shape[0]
    if n < min_lights:
        raise InputError(source, f"at least {min_lights} light directions for photometric stereo", f"{n}")
    theta = np.degrees(np.arccos(np.clip(L[:, 2], -1, 1)))
    if np.any(theta > 90.0 + 1e-9):
        raise InputError(source, "light directions on the upper hemisphere (θ ≤ 90°)",
                         f"{int(np.sum(theta > 90))} below the horizon (θ up to {theta.max():.1f}°)")
    s = np.linalg.svd(L, compute_uv=False)
    if s[-1] < rank_tol * s[0]:
        raise InputError(source, "non-coplanar light directions (three independent ones)",
                         f"coplanar directions (singular values {np.array2string(s, precision=3)})")
    cond = float(s[0] / s[-1])
    n_graz = int(np.sum(theta >= grazing_deg - 1e-9))
    if n_graz > n / 2:
        warnings.warn(f"{source}: {n_graz}/{n} lights at grazing angles (θ ≥ {grazing_deg:g}°, up to "
                      f"{theta.max():.1f}°): shading there is dominated by shadows and masking and the normals "
                      f"are unreliable (condition number {cond:.2f})", NumericalWarning, stacklevel=3)
    elif cond > cond_warn:
        where = "near the horizon" if np.mean(theta) > 45 else "near the zenith"
        warnings.warn(f"{source}: ill-conditioned for photometric stereo (condition number {cond:.2f}, lights "
                      f"clustered {where}); the normals and albedo amplify noise by about {cond:.1f}x",
                      NumericalWarning, stacklevel=3)
    return {"condition": cond, "n_lights": n, "n_grazing": n_graz}


# --------------------------------------------------------------------------- helpers

def _weighted_solve(L, Y, W, ridge=1e-9):
    """Batched weighted least squares: g (P, 3) minimising Σ_i W_pi (l_i·g - Y_pi)²; and a rank flag."""
    LL = (L[:, :, None] * L[:, None, :]).reshape(-1, 9)     # (N, 9) outer products
    A = (W @ LL).reshape(-1, 3, 3)
    b = (W * Y) @ L
    tr = np.trace(A, axis1=1, axis2=2)
    # rank check from the eigenvalues of the symmetric 3×3 normal matrices
    ev = np.linalg.eigvalsh(A)
    ok = (ev[:, 0] > 1e-6 * np.maximum(ev[:, 2], 1e-300)) & (tr > 0)
    A = A + (ridge * np.maximum(tr, 1e-12))[:, None, None] * np.eye(3)
    g = np.linalg.solve(A, b[..., None])[..., 0]
    return g, ok


def _albedo(L, Yc, W, n):
    """Per-channel least-squares scale of the shading s = L n over the weighted readings."""
    s = np.maximum(n @ L.T, 0.0)                          # (P, N)
    ws = W * s
    den = np.sum(ws * s, axis=1)
    num = np.einsum("pi,pic->pc", ws, Yc)
    return num / np.maximum(den, 1e-12)[:, None]


def _masked_median(a, m):
    """Row-wise median of ``a`` over the True entries of ``m`` (0 for empty rows); faster than nanmedian."""
    srt = np.sort(np.where(m, a, np.inf), axis=1)
    k = m.sum(axis=1)
    lo = np.clip((k - 1) // 2, 0, a.shape[1] - 1)
    hi = np.clip(k // 2, 0, a.shape[1] - 1)
    rows = np.arange(a.shape[0])
    med = 0.5 * (srt[rows, lo] + srt[rows, hi])
    return np.where(k > 0, med, 0.0)


def _tukey(u):
    w = (1.0 - u ** 2) ** 2
    return np.where(np.abs(u) < 1.0, w, 0.0)


def _solve_block(Yc, finite, usable, L, *, robust, per_channel, black_level, shadow_fraction, trim_high,
                 iterations, tukey_c, noise_floor, min_inliers, min_nz, min_variation, half_vectors=None,
                 specular_ratio=20.0, specular_power=2.0):
    """Photometric stereo for a block of pixels: Yc (P, N, C) readings, finite/usable (P, N) masks."""
    N = L.shape[0]
    Yc = Yc.astype(np.float64)
    Y = Yc.mean(axis=2)                                                    # grey, (P, N)
    neg = usable & (Y < 0)
    if neg.any():
        Y = np.maximum(Y, 0.0)
        Yc = np.maximum(Yc, 0.0)
    P = Y.shape[0]

    # ---- pixel classes (from all finite readings, saturated ones included)
    Yf = np.where(finite, Y, 0.0)
    fmax = Yf.max(axis=1) if N else np.zeros(P)
    fmin = np.where(finite, Y, np.inf).min(axis=1)
    ymax = np.where(usable, Y, 0.0).max(axis=1) if N else np.zeros(P)
    n_use = usable.sum(axis=1)
    black = fmax <= black_level
    flat = ~black & ((fmax - fmin) <= min_variation * fmax)
    few = (n_use < 3) & ~black

    # ---- plain least squares on all usable readings
    Wls = usable.astype(np.float64)
    g, ok = _weighted_solve(L, Y, Wls)
    Wfinal = Wls

    if robust:
        mi = max(3, int(min_inliers))
        # trimmed start: drop shadows and the brightest readings
        start = usable & (Y > shadow_fraction * ymax[:, None])
        if trim_high > 0:
            k = np.maximum(np.floor(trim_high * n_use).astype(int), 0)
            order = np.argsort(np.where(usable, Y, -np.inf), axis=1)          # ascending, unusable first
            rank = np.empty_like(order)
            np.put_along_axis(rank, order, np.arange(N)[None, :].repeat(P, 0), axis=1)
            start &= rank < (N - k)[:, None]
        enough = start.sum(axis=1) >= mi
        Wr = np.where(enough[:, None], start, usable).astype(np.float64)
        gr, okr = _weighted_solve(L, Y, Wr)
        for _ in range(int(iterations)):
            rho = np.linalg.norm(gr, axis=1)
            nrm = gr / np.maximum(rho, 1e-12)[:, None]
            shade = nrm @ L.T                                                # (P, N)
            pred = np.maximum(gr @ L.T, 0.0)
            r = Y - pred
            inl = Wr > 0
            mad = _masked_median(np.abs(r), inl)
            scale = np.maximum(1.4826 * mad, noise_floor * np.maximum(rho, black_level))
            Wn = _tukey(r / (tukey_c * scale[:, None])) * usable * (shade > 1e-3)
            keep = (Wn > 0).sum(axis=1) >= mi
            Wn = np.where(keep[:, None], Wn, Wr)
            gn, okn = _weighted_solve(L, Y, Wn)
            upd = okn
            gr = np.where(upd[:, None], gn, gr)
            Wr = np.where(upd[:, None], Wn, Wr)
            okr = okr | okn
        use_r = okr & ((Wr > 0).sum(axis=1) >= 3)
        g = np.where(use_r[:, None], gr, g)
        Wfinal = np.where(use_r[:, None], Wr, Wls)
        ok = ok | use_r

    # ---- fallback for pixels without a determined fit: least squares on every finite reading
    if not ok.all():
        Wf = finite.astype(np.float64)
        gf, okf = _weighted_solve(L, Y, Wf)
        fb = ~ok & okf
        g = np.where(fb[:, None], gf, g)
        Wfinal = np.where(fb[:, None], Wf, Wfinal)
        ok = ok | fb

    # ---- normals, clamping, fallbacks
    rho_g = np.linalg.norm(g, axis=1)
    nrm = g / np.maximum(rho_g, 1e-300)[:, None]
    bad = ~np.isfinite(nrm).all(axis=1) | (rho_g <= 0) | ~ok
    spec = np.zeros(P, bool)
    if half_vectors is not None:
        med = _masked_median(Y, usable)
        spec = usable.any(axis=1) & ~black & (ymax > specular_ratio * np.maximum(med, black_level))
        if spec.any():
            w = np.where(usable[spec], Y[spec], 0.0) ** specular_power
            hs = w @ half_vectors
            hn = np.linalg.norm(hs, axis=1)
            good = hn > 0
            idx = np.flatnonzero(spec)[good]
            nrm[idx] = hs[good] / hn[good, None]
            bad[idx] = False
            spec[np.flatnonzero(spec)[~good]] = False
    nrm[bad] = (0.0, 0.0, 1.0)
    low = (nrm[:, 2] < min_nz) & ~black
    if low.any():
        xy = nrm[low, :2]
        r = np.linalg.norm(xy, axis=1, keepdims=True)
        xy = xy / np.maximum(r, 1e-12) * np.sqrt(1 - min_nz ** 2)
        nrm[low] = np.column_stack([xy, np.full(int(low.sum()), min_nz)])
    nrm[black] = (0.0, 0.0, 1.0)
    alb = _albedo(L, Yc, Wfinal, nrm)
    alb[black] = 0.0
    alb = np.where(np.isfinite(alb), alb, 0.0)
    pred = np.maximum(nrm @ L.T, 0.0) * alb.mean(axis=1, keepdims=True)
    wb = Wfinal > 0
    res = np.sqrt(np.sum(np.where(wb, (Y - pred) ** 2, 0.0), axis=1) / np.maximum(wb.sum(axis=1), 1))
    res = res / np.maximum(alb.mean(axis=1), 1e-12)
    res[black] = 0.0

    nch = None
    if per_channel:
        nch = np.zeros((P, Yc.shape[2], 3))
        for c in range(Yc.shape[2]):
            gc, okc = _weighted_solve(L, Yc[:, :, c], Wfinal)
            nc = gc / np.maximum(np.linalg.norm(gc, axis=1), 1e-300)[:, None]
            nc[~(okc & np.isfinite(nc).all(axis=1))] = (0.0, 0.0, 1.0)
            nch[:, c] = nc
    return {"nrm": nrm, "alb": alb, "valid": None, "inl": wb.sum(axis=1), "res": res, "black": black,
            "few": few, "flat": flat, "bad": bad, "low": low, "nch": nch, "spec": spec}


# --------------------------------------------------------------------------- main entry

def photometric_stereo(images, lights, *, robust: bool = _D.robust, mask=None, per_channel: bool = False,
                       saturation=_D.saturation, black_level: float = 1e-6, shadow_fraction: float = 0.05,
                       trim_high: float = 0.1, iterations: int = _D.iterations, tukey_c: float = 4.685,
                       noise_floor: float = 0.01, min_inliers: int = 4, min_nz: float = 1e-2,
                       min_variation: float = 1e-3, cond_warn: float = 4.0, grazing_deg: float = 75.0,
                       view=None, specular_ratio: float = 20.0, specular_power: float = 2.0,
                       chunk_pixels: int = 65536, progress=None, source: str = "images") -> PSResult:
    """Normals and albedo per pixel from ``N ≥ 3`` images of one view under known lights.

    Parameters
    ----------
    images : array (N, H, W, C) or (N, H, W)
        Linear radiance images, one per light. NaN readings (missing images) are not used.
    lights : Sampling, array (N, 2) of (θ, φ) in degrees, or (N, 3) unit vectors
        The light directions in the sample frame.
    robust : bool, default False
        Reject shadowed and specular readings per pixel (see the module docstring).
    mask : bool array (H, W), optional
        Pixels to solve; the others get the +z normal, zero albedo and ``valid = False``.
    per_channel : bool, default False
        Also fit one normal per colour channel (``PSResult.normals_channel``).
    saturation : float, None or "auto", default "auto"
        Readings at or above this value (in any channel) are clipped and not used. "auto" takes the
        images' maximum when at least 1% of the readings sit exactly on it in images that also hold
        lower values (the plateaus of a clipped sensor; an image that is entirely at the maximum, such
        as a flat sample under a head-on light, is not taken for clipping); None disables the test.
    black_level : float, default 1e-6
        A pixel whose brightest usable grey reading is at or below this is black: normal +z, albedo 0.
    shadow_fraction : float, default 0.05
        Robust start: readings darker than this fraction of the pixel's brightest are shadowed.
    trim_high : float, default 0.1
        Robust start: the brightest fraction of a pixel's readings left out of the first fit.
    iterations : int, default 6
        Robust reweighting passes (speed vs accuracy).
    tukey_c : float, default 4.685
        Tukey biweight cut-off, in robust standard deviations.
    noise_floor : float, default 0.01
        Lower bound of the robust residual scale, relative to the pixel's albedo (keeps noiseless
        data from rejecting everything).
    min_inliers : int, default 4
        A robust fit keeps at least this many readings (at least 3).
    min_nz : float, default 1e-2
        Normals are clamped to ``n_z ≥ min_nz`` (a height field faces the viewer).
    min_variation : float, default 1e-3
        A pixel whose readings vary by less than this fraction of their maximum has no shading
        information (constant or fully saturated images): flagged invalid with a warning when such
        pixels are more than 1% of the image or have fewer than 3 unsaturated readings (isolated ones
        are consistent with a normal along the light set's axis and are kept).
    cond_warn, grazing_deg : float
        See :func:`check_lights`.
    view : (θ, φ) in degrees or a 3-vector, optional
        The view direction. With ``robust`` it enables the specular fallback: a pixel whose brightest
        reading exceeds ``specular_ratio`` times its median reading is dominated by a mirror-like lobe
        (metals, varnish) where the Lambertian model fails; its normal is taken as the half vector
        ``normalize(Σ_i w_i h_i)`` of the half vectors ``h_i = normalize(l_i + v)`` weighted by
        ``w_i = I_i ** specular_power`` (the lobe peaks where ``n = h``; Ikeuchi 1981). Those pixels are
        reported in ``PSResult.specular``.
    specular_ratio : float, default 20.0
        Peak-to-median ratio above which a pixel counts as specular (a Lambertian pixel under the bonn81
        lights has about 2, a glossy dielectric about 6, a polished metal over 100).
    specular_power : float, default 2.0
        Weight exponent of the half-vector estimate.
    chunk_pixels : int, default 65536
        Pixels solved at a time (memory vs overhead).
    progress : Progress, optional
        Updated per chunk; may cancel.
    source : str
        Named in messages.

    Returns
    -------
    PSResult
    """
    L = light_vectors(lights)
    imgs = np.asarray(images, dtype=np.float32)
    if imgs.ndim == 3:
        imgs = imgs[..., None]
    if imgs.ndim != 4:
        raise InputError(source, "images of shape (N, H, W, C) or (N, H, W)", f"shape {np.shape(images)}")
    N, H, W, C = imgs.shape
    if N != L.shape[0]:
        raise InputError(source, f"one image per light ({L.shape[0]} lights)", f"{N} images")
    caught: list[str] = []

    def warn(msg):
        caught.append(msg)
        warnings.warn(f"{source}: {msg}", NumericalWarning, stacklevel=3)

    with warnings.catch_warnings(record=True) as wl:
        warnings.simplefilter("always", NumericalWarning)
        info = check_lights(L, source=f"{source}: light set", cond_warn=cond_warn, grazing_deg=grazing_deg)
    for w_ in wl:
        caught.append(str(w_.message))
        warnings.warn(w_.message, NumericalWarning, stacklevel=2)

    sel = np.ones((H, W), bool) if mask is None else np.asarray(mask, bool)
    if sel.shape != (H, W):
        raise InputError(f"{source}: mask", f"a boolean array of shape {(H, W)}", f"shape {sel.shape}")
    pix = np.flatnonzero(sel.reshape(-1))
    Yc = np.moveaxis(imgs.reshape(N, H * W, C)[:, pix, :], 0, 1)                      # (P, N, C) float32
    finite = np.isfinite(Yc).all(axis=2)
    Yc = np.where(np.isfinite(Yc), Yc, 0.0)

    sat_level = None
    if saturation == "auto":
        top = float(np.max(Yc)) if Yc.size else 0.0
        if top > 0:
            # clipping leaves plateaus at the top value *inside* images that also hold lower values;
            # an image entirely at the top (a flat sample under a head-on light) is not clipped
            cnt = (Yc == top).any(axis=2).sum(axis=0)                    # per light
            partial = (cnt > 0) & (cnt < Yc.shape[0])
            if cnt[partial].sum() >= 1e-2 * Yc.shape[0] * N:
                sat_level = top
    elif saturation is not None:
        sat_level = float(saturation)
    usable = finite.copy()
    if sat_level is not None:
        sat = (Yc >= sat_level).any(axis=2) & finite
        if sat.any():
            usable &= ~sat
            warn(f"{int(sat.sum())} saturated reading(s) (≥ {sat_level:.4g}) in "
                 f"{int(sat.any(axis=1).sum())} pixel(s) left out")
    # a light whose image holds no usable reading (missing, or saturated everywhere) does not count
    light_ok = usable.any(axis=0) if usable.size else np.zeros(N, bool)
    if int(light_ok.sum()) < N and pix.size:
        Lu = L[light_ok]
        if Lu.shape[0] < 3:
            raise InputError(source, "at least 3 usable images (finite and not saturated) for photometric stereo",
                             f"{int(light_ok.sum())} of {N}")
        s_ = np.linalg.svd(Lu, compute_uv=False)
        if s_[-1] < 1e-3 * s_[0]:
            raise InputError(source, "usable images under non-coplanar light directions",
                             f"the {Lu.shape[0]} usable lights are coplanar")
        warn(f"{N - int(light_ok.sum())} image(s) without any usable reading (missing or saturated) left out")
    Hv = None
    if robust and view is not None:
        v = np.asarray(view, dtype=np.float64).reshape(-1)
        v = sph_to_vec_deg(v[0], v[1]) if v.size == 2 else v / np.linalg.norm(v)
        Hv = L + v[None, :]
        Hv /= np.maximum(np.linalg.norm(Hv, axis=1, keepdims=True), 1e-12)
    P = pix.size
    chunk = max(1, int(chunk_pixels))
    out = {k: [] for k in ("nrm", "alb", "valid", "inl", "res", "black", "few", "flat", "bad", "low", "nch",
                           "spec")}
    for c0 in range(0, max(P, 1), chunk):
        if P == 0:
            break
        report(progress, c0, P, "photometric stereo")
        blk = _solve_block(Yc[c0:c0 + chunk], finite[c0:c0 + chunk], usable[c0:c0 + chunk], L, robust=robust,
                           per_channel=per_channel, black_level=black_level, shadow_fraction=shadow_fraction,
                           trim_high=trim_high, iterations=iterations, tukey_c=tukey_c,
                           noise_floor=noise_floor, min_inliers=min_inliers, min_nz=min_nz,
                           min_variation=min_variation, half_vectors=Hv, specular_ratio=specular_ratio,
                           specular_power=specular_power)
        for k in out:
            out[k].append(blk[k])
    report(progress, P, P, "photometric stereo")
    cat = {k: (np.concatenate(v) if v and v[0] is not None else None) for k, v in out.items()}
    if P == 0:
        cat = {"nrm": np.zeros((0, 3)), "alb": np.zeros((0, C)), "valid": np.zeros(0, bool),
               "inl": np.zeros(0, int), "res": np.zeros(0), "black": np.zeros(0, bool),
               "few": np.zeros(0, bool), "flat": np.zeros(0, bool), "bad": np.zeros(0, bool),
               "low": np.zeros(0, bool), "nch": None, "spec": np.zeros(0, bool)}
    black, few, flat, bad, low = (cat[k] for k in ("black", "few", "flat", "bad", "low"))
    # isolated pixels whose readings coincide are consistent with a normal along the light set's axis;
    # many of them mean constant (or fully saturated) images without shading information
    n_use = usable.sum(axis=1)
    if flat.size and flat.mean() <= 0.01 and not (n_use[flat] < 3).any():
        flat = np.zeros_like(flat)
    few = few & ~flat

    if black.any():
        warn(f"{int(black.sum())} black pixel(s) (no reading above {black_level:g}): normal set to +z, albedo 0")
    if few.any():
        warn(f"{int(few.sum())} pixel(s) with fewer than 3 usable readings: least squares on all readings, "
             f"flagged invalid")
    if flat.any():
        warn(f"{int(flat.sum())} pixel(s) without shading variation (constant or saturated images): "
             f"normals undetermined, flagged invalid")
    nbad = int((bad & ~black).sum())
    if nbad:
        warn(f"{nbad} pixel(s) with a singular fit: normal set to +z, flagged invalid")
    if low.any():
        warn(f"{int(low.sum())} normal(s) turned away from the viewer clamped to n_z = {min_nz:g}")

    valid_p = ~(black | few | flat | bad)
    normals = np.zeros((H * W, 3), np.float32); normals[:, 2] = 1.0
    normals[pix] = cat["nrm"]
    albedo = np.zeros((H * W, C), np.float32); albedo[pix] = cat["alb"]
    valid = np.zeros(H * W, bool); valid[pix] = valid_p
    inliers = np.zeros(H * W, np.int16); inliers[pix] = cat["inl"]
    residual = np.zeros(H * W, np.float32); residual[pix] = cat["res"]
    specular = np.zeros(H * W, bool); specular[pix] = cat["spec"]

    nch = None
    if per_channel:
        nch = np.zeros((H * W, C, 3), np.float32); nch[..., 2] = 1.0
        nch[pix] = cat["nch"]
        nch = nch.reshape(H, W, C, 3)

    params = {"robust": bool(robust), "n_lights": int(N), "saturation": sat_level, "black_level": black_level,
              "shadow_fraction": shadow_fraction, "trim_high": trim_high, "iterations": int(iterations),
              "tukey_c": tukey_c, "noise_floor": noise_floor, "min_inliers": int(min_inliers),
              "min_nz": min_nz, "light_condition": info["condition"], "n_grazing": info["n_grazing"],
              "view": None if view is None else np.asarray(view, float).tolist(),
              "specular_ratio": specular_ratio, "specular_power": specular_power,
              "n_specular": int(specular.sum())}
    return PSResult(normals.reshape(H, W, 3), albedo.reshape(H, W, C), valid.reshape(H, W),
                    inliers.reshape(H, W), residual.reshape(H, W), nch, specular.reshape(H, W), params, caught)


# --------------------------------------------------------------------------- evaluation and synthesis

def angular_error_deg(normals, normals_true, mask=None) -> np.ndarray:
    """Per-pixel angle in degrees between two normal maps (H, W, 3); NaN outside ``mask``."""
    a = np.asarray(normals, dtype=np.float64)
    b = np.asarray(normals_true, dtype=np.float64)
    a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-300)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-300)
    # atan2 of |a×b| and a·b is accurate for small angles, unlike arccos
    e = np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))
    if mask is not None:
        e = np.where(np.asarray(mask, bool), e, np.nan)
    return e


def render_lambertian(normals, albedo, lights) -> np.ndarray:
    """Images (N, H, W, C) of a Lambertian normal map under distant lights, without shadows.

    A reference renderer for tests and benchmarks on analytic surfaces: ``I = ρ max(0, n·l)``.
    """
    L = light_vectors(lights)
    n = np.asarray(normals, dtype=np.float64)
    a = np.asarray(albedo, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    s = np.maximum(np.einsum("hwk,nk->nhw", n, L), 0.0)
    return (s[..., None] * a[None]).astype(np.float32)
