"""Normal integration: from a normal map (or surface gradients) to a range map (thesis 5.2.3).

Conventions
-----------
Normals are unit vectors (H, W, 3) in the sample frame of :mod:`btfstudio.core.geometry`: +x is the
increasing image column, +y is *up* (decreasing image row), +z out of the sample. A height field
z(x, y) has the outward normal ``n ∝ (-p, -q, 1)`` with the slopes ``p = ∂z/∂x`` and ``q = ∂z/∂y``
(again y up), so ``p = -n_x / n_z`` and ``q = -n_y / n_z``. Heights are in the units of the pixel
pitch times ``spacing``. Heights from gradients are defined up to a constant: every integrator
returns a height map of zero mean over its domain (the ``mask``), and NaN outside it.

Methods
-------
``local``
    The thesis's four-scan local method (eqs 5.14-5.16, after Klette & Schlüns): four raster scans
    from the four corners, each propagating heights from the two already visited neighbours with the
    normal averaged over the 2×2 contextual neighbourhood; the four results (each of zero mean) are
    averaged. Fast, but errors propagate along the scans (slanted artefacts, thesis Fig. 5.5-b).
``fc``
    Frankot-Chellappa global integration: the least-squares projection of the gradient field on the
    integrable Fourier basis, with the angular frequencies ``ω = 2π k / N`` (the 2π matters: without it
    the heights are scaled by 2π). It assumes the surface is *periodic*: a non-periodic surface (a
    slope, a bowl) is bent at the borders.
``dct``
    Poisson solver with Neumann (natural) boundary conditions, diagonalised by the type-II DCT
    (Simchony, Chellappa & Shao 1990). It is the exact least-squares solution of the finite-difference
    model ``z[i, j+1] - z[i, j] = (p[i, j] + p[i, j+1]) / 2`` (and the same along rows), so a
    non-periodic surface is recovered without border artefacts. With a mask that is not the whole
    image the same least-squares problem is solved on the masked grid graph with a sparse solver.
"""
from __future__ import annotations

import functools
import warnings

import numpy as np
import scipy.fft as sfft
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

from ..errors import InputError, NumericalWarning

__all__ = ["normals_to_gradients", "gradients_to_normals", "heights_to_gradients", "frankot_chellappa",
           "fc_project", "FC_KERNELS", "dct_poisson", "poisson_masked", "local_integration", "integrate", "height_rmse",
           "METHODS"]

from .options import FC_KERNELS, METHODS, RangeMapOptions  # noqa: E402,F401  (one definition, light for the CLI)


# --------------------------------------------------------------------------- conversions

def normals_to_gradients(normals, *, min_nz: float = 1e-3):
    """Slopes ``(p, q) = (∂z/∂x, ∂z/∂y)`` (y up) of a normal map.

    Parameters
    ----------
    normals : array (H, W, 3)
        Normals in the sample frame (need not be unit length).
    min_nz : float, default 1e-3
        Normals with ``n_z`` below this (grazing or pointing into the sample) are clamped to it, which
        bounds the slopes at about ``1/min_nz``; a :class:`NumericalWarning` says how many.

    Returns
    -------
    p, q : arrays (H, W), float64
    """
    n = np.asarray(normals, dtype=np.float64)
    if n.ndim != 3 or n.shape[-1] != 3:
        raise InputError("normal map", "an array of shape (H, W, 3)", f"shape {n.shape}")
    nz = n[..., 2]
    bad = ~(nz >= min_nz) | ~np.isfinite(n).all(axis=-1)
    if bad.any():
        warnings.warn(f"normal map: {int(bad.sum())} normal(s) grazing, inverted or not finite "
                      f"(n_z < {min_nz}); slopes clamped", NumericalWarning, stacklevel=2)
        n = np.where(np.isfinite(n), n, 0.0)
        nz = np.maximum(n[..., 2], min_nz)
    return -n[..., 0] / nz, -n[..., 1] / nz


def gradients_to_normals(p, q) -> np.ndarray:
    """Unit normals (H, W, 3) of the slopes ``p = ∂z/∂x``, ``q = ∂z/∂y`` (y up)."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    n = np.stack([-p, -q, np.ones_like(p)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def heights_to_gradients(z, *, spacing: float = 1.0):
    """Central-difference slopes ``(p, q)`` (y up) of a height map (one-sided at the borders)."""
    z = np.asarray(z, dtype=np.float64)
    d_row, d_col = np.gradient(z, spacing)
    return d_col, -d_row


def _check_pq(p, q, mask):
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if p.ndim != 2 or p.shape != q.shape:
        raise InputError("gradient field", "two 2-D arrays p, q of one shape", f"shapes {p.shape} and {q.shape}")
    if mask is None:
        m = np.ones(p.shape, bool)
    else:
        m = np.asarray(mask, bool)
        if m.shape != p.shape:
            raise InputError("integration mask", f"a boolean array of shape {p.shape}", f"shape {m.shape}")
        if not m.any():
            raise InputError("integration mask", "at least one pixel inside the domain", "an empty mask")
    bad = ~(np.isfinite(p) & np.isfinite(q))
    if bad.any():
        warnings.warn(f"gradient field: {int(bad.sum())} non-finite slope(s) treated as outside the domain",
                      NumericalWarning, stacklevel=3)
        m = m & ~bad
        p = np.where(bad, 0.0, p)
        q = np.where(bad, 0.0, q)
        if not m.any():
            raise InputError("gradient field", "at least one finite slope", "none")
    return p, q, m


def _finish(z, m):
    if m.all():
        z -= z.mean()
        return z
    z = z - z[m].mean()
    z[~m] = np.nan
    return z


# --------------------------------------------------------------------------- Frankot-Chellappa



@functools.lru_cache(maxsize=16)
def _fc_freqs(h: int, w: int, kernel: str = "spectral"):
    wx = 2.0 * np.pi * sfft.fftfreq(w)[None, :]         # radians per pixel, along columns (x)
    wr = 2.0 * np.pi * sfft.fftfreq(h)[:, None]         # along rows (downwards)
    if kernel == "central":                              # the transfer function of central differences
        wx, wr = np.sin(wx), np.sin(wr)
    den = wx ** 2 + wr ** 2
    den[den < 1e-12] = np.inf                            # DC (and, for central, the Nyquist lines)
    return wx, wr, den


def fc_project(p, q, *, spacing: float = 1.0, kernel: str = "spectral", slopes: bool = True):
    """Frankot-Chellappa projection of a gradient field on the integrable subspace.

    Returns the height ``z`` (zero mean, periodic) and its integrable slopes ``(p̃, q̃)``
    (thesis eqs 5.7-5.10, with the correct ``2π`` frequency scaling).

    ``kernel`` is the derivative the slopes are assumed to be: ``"spectral"`` (the true derivative,
    ``iω`` with ``ω = 2πk/N``; Frankot and Chellappa's choice) or ``"central"`` (central differences,
    ``i sin ω``: exact for normal maps computed from a sampled height field by central differences,
    such as the virtual materials' ground truth; the Nyquist frequencies, which central differences
    cannot see, are set to zero). With ``slopes=False`` only the height is computed (``p̃, q̃`` are None).
    """
    if kernel not in FC_KERNELS:
        raise InputError("Frankot-Chellappa kernel", f"one of {FC_KERNELS}", repr(kernel))
    p = np.asarray(p, dtype=np.float64) * spacing
    q = np.asarray(q, dtype=np.float64) * spacing
    h, w = p.shape
    wx, wr, den = _fc_freqs(h, w, kernel)
    P = sfft.fft2(p)
    G = sfft.fft2(-q)                                     # ∂z/∂row = -∂z/∂y
    Z = (-1j * wx * P - 1j * wr * G) / den
    z = sfft.ifft2(Z).real
    if not slopes:
        return z, None, None
    pt = sfft.ifft2(1j * wx * Z).real / spacing
    qt = -sfft.ifft2(1j * wr * Z).real / spacing
    return z, pt, qt


def frankot_chellappa(p, q, *, mask=None, spacing: float = 1.0, kernel: str = "spectral") -> np.ndarray:
    """Frankot-Chellappa integration (periodic surfaces).

    Parameters
    ----------
    p, q : arrays (H, W)
        Slopes ``∂z/∂x`` and ``∂z/∂y`` (y up), per pixel pitch.
    mask : bool array (H, W), optional
        The domain; slopes outside it are set to zero (a flat continuation) before the projection.
    spacing : float, default 1.0
        Pixel pitch in height units.
    kernel : {"spectral", "central"}, default "spectral"
        The derivative model (see :func:`fc_project`).

    Returns
    -------
    z : array (H, W), zero mean on the mask, NaN outside.
    """
    p, q, m = _check_pq(p, q, mask)
    p = np.where(m, p, 0.0)
    q = np.where(m, q, 0.0)
    z, _, _ = fc_project(p, q, spacing=spacing, kernel=kernel, slopes=False)
    return _finish(z, m)


# --------------------------------------------------------------------------- DCT Poisson (Neumann)

@functools.lru_cache(maxsize=16)
def _dct_den(h: int, w: int, dtype: str = "float64"):
    """Minus the eigenvalues of the Neumann graph Laplacian (1 at DC, which is zeroed anyway)."""
    kx = 2.0 - 2.0 * np.cos(np.pi * np.arange(w) / w)
    kr = 2.0 - 2.0 * np.cos(np.pi * np.arange(h) / h)
    den = kr[:, None] + kx[None, :]
    den[0, 0] = 1.0
    return den.astype(dtype)


PRECISIONS = ("float32", "float64")


@njit(cache=True)
def _divergence_kernel(p, q, spacing):
    h, w = p.shape
    f = np.zeros((h, w))
    for i in range(h):
        for j in range(w - 1):
            g = 0.5 * (p[i, j] + p[i, j + 1]) * spacing        # z[i, j+1] - z[i, j]
            f[i, j] -= g
            f[i, j + 1] += g
    for i in range(h - 1):
        for j in range(w):
            g = -0.5 * (q[i, j] + q[i + 1, j]) * spacing       # z[i+1, j] - z[i, j] (rows go down)
            f[i, j] -= g
            f[i + 1, j] += g
    return f


def _divergence(p, q, spacing):
    """Right-hand side ``Dᵀg`` of the least-squares normal equations ``DᵀD z = Dᵀg``.

    ``g`` are the edge slopes (means of the two pixel slopes) and ``D`` the forward differences of the
    grid graph; ``DᵀD`` is the graph Laplacian with natural (Neumann) boundaries.
    """
    return _divergence_kernel(np.ascontiguousarray(p, dtype=np.float64),
                              np.ascontiguousarray(q, dtype=np.float64), float(spacing))


def dct_poisson(p, q, *, mask=None, spacing: float = 1.0, precision: str = "float32",
                workers: int | None = None) -> np.ndarray:
    """Least-squares integration by a Poisson solver with Neumann boundary conditions (DCT-II).

    Parameters
    ----------
    p, q : arrays (H, W)
        Slopes ``∂z/∂x`` and ``∂z/∂y`` (y up), per pixel pitch.
    mask : bool array (H, W), optional
        The domain. When it is not the whole image the problem is solved on the masked grid graph by
        :func:`poisson_masked` (DCT-preconditioned conjugate gradients), still least squares with natural
        boundaries.
    spacing : float, default 1.0
        Pixel pitch in height units.
    precision : {"float32", "float64"}, default "float32"
        Precision of the transforms. float32 is about twice as fast (memory bound) and its relative
        error, about 1e-6 of the height range, is far below any photometric error (range maps are
        stored as float32); float64 for reference work.
    workers : int, optional
        Threads for :func:`scipy.fft.dctn`.

    Returns
    -------
    z : array (H, W), zero mean on the mask, NaN outside.
    """
    p, q, m = _check_pq(p, q, mask)
    if not m.all():
        return poisson_masked(p, q, m, spacing=spacing)
    if precision not in PRECISIONS:
        raise InputError("DCT precision", f"one of {PRECISIONS}", repr(precision))
    f = _divergence(p, q, spacing).astype(precision, copy=False)
    # The graph Laplacian of the path graph is diagonalised by DCT-II: eigenvalues 2cos(πk/N) - 2.
    F = sfft.dctn(f, type=2, norm="ortho", workers=workers, overwrite_x=True)   # f, F are temporaries
    F /= _dct_den(p.shape[0], p.shape[1], precision)
    F[0, 0] = 0.0
    z = sfft.idctn(F, type=2, norm="ortho", workers=workers, overwrite_x=True)
    return _finish(z, m)


def poisson_masked(p, q, mask, *, spacing: float = 1.0, solver: str = "cg", tol: float = 1e-8,
                   maxiter: int = 1000) -> np.ndarray:
    """Least-squares integration on an arbitrary domain (the grid graph restricted to ``mask``).

    Each edge between two 4-neighbours inside the mask contributes one equation
    ``z_b - z_a = mean slope along the edge``; the normal equations (a graph Laplacian with natural
    boundaries along the mask's border) are solved, and each connected component is set to zero mean.

    Parameters
    ----------
    solver : {"cg", "direct"}, default "cg"
        ``cg``: conjugate gradients preconditioned by the whole-image DCT Poisson solver (a few tens
        of iterations; 512² with holes in about 3 s); falls back to ``direct`` (sparse LU, exact but
        about 4× slower and memory hungry) if it does not converge.
    tol : float, default 1e-8
        Relative residual of ``cg``.
    maxiter : int, default 1000
    """
    p, q, m = _check_pq(p, q, mask)
    h, w = p.shape
    idx = -np.ones((h, w), np.int64)
    idx[m] = np.arange(int(m.sum()))
    n = int(m.sum())
    rows_a, rows_b, vals = [], [], []
    ex = m[:, 1:] & m[:, :-1]                            # horizontal edges
    if ex.any():
        rows_a.append(idx[:, :-1][ex]); rows_b.append(idx[:, 1:][ex])
        vals.append((0.5 * (p[:, 1:] + p[:, :-1]) * spacing)[ex])
    er = m[1:, :] & m[:-1, :]                            # vertical edges (downwards)
    if er.any():
        rows_a.append(idx[:-1, :][er]); rows_b.append(idx[1:, :][er])
        vals.append((-0.5 * (q[1:, :] + q[:-1, :]) * spacing)[er])
    z = np.zeros((h, w))
    if not rows_a:
        z[~m] = np.nan
        return z
    a = np.concatenate(rows_a); b = np.concatenate(rows_b); g = np.concatenate(vals)
    ne = a.size
    D = sp.csr_matrix((np.concatenate([-np.ones(ne), np.ones(ne)]),
                       (np.concatenate([np.arange(ne)] * 2), np.concatenate([a, b]))), shape=(ne, n))
    L = (D.T @ D).tocsr()
    rhs = D.T @ g                                        # sums to 0 on every component: consistent
    ncomp, labels = sp.csgraph.connected_components(L, directed=False)
    sol = None
    if solver == "cg":
        den = _dct_den(h, w, "float64")

        def precondition(r):
            full = np.zeros((h, w))
            full[m] = r
            F = sfft.dctn(full, type=2, norm="ortho")
            F /= den
            F[0, 0] = 0.0
            return sfft.idctn(F, type=2, norm="ortho")[m]

        M = spla.LinearOperator((n, n), matvec=precondition, dtype=np.float64)
        x, info = spla.cg(L, rhs, M=M, rtol=tol, atol=0.0, maxiter=int(maxiter))
        if info == 0 and np.all(np.isfinite(x)):
            sol = x
        else:
            warnings.warn(f"masked integration: conjugate gradients did not converge in {maxiter} "
                          f"iterations; using the direct solver", NumericalWarning, stacklevel=2)
    elif solver != "direct":
        raise InputError("masked integration solver", "'cg' or 'direct'", repr(solver))
    if sol is None:
        # fix the free constant of every connected component: one anchored node each
        first = np.unique(labels, return_index=True)[1]
        anchor = sp.csc_matrix((np.ones(first.size), (first, first)), shape=(n, n))
        sol = spla.spsolve((L + anchor).tocsc(), rhs)
    for c in range(ncomp):
        sel = labels == c
        sol[sel] -= sol[sel].mean()
    z[m] = sol
    z[~m] = np.nan
    return z


# --------------------------------------------------------------------------- local four-scan method

@njit(cache=True)
def _scan(nx, ny, nz, m, flip_r, flip_c, spacing):
    """One scan of the local method (eqs 5.14-5.16) from the corner chosen by the flips.

    In the scan's own orientation d is the current pixel, c the previous pixel in its row, b the pixel
    in the previous row and a the diagonal one; the normals of the 2×2 neighbourhood {a, b, c, d} that
    lie in the domain are averaged (5.15), re-normalised (5.14) and give the height increments (5.16).
    """
    h, w = nx.shape
    z = np.zeros((h, w))
    done = np.zeros((h, w), np.bool_)
    sx = -1.0 if flip_c else 1.0                         # column step direction in x
    sr = -1.0 if flip_r else 1.0                         # row step direction (rows go down: y = -row)
    for ii in range(h):
        i = h - 1 - ii if flip_r else ii
        ib = i + 1 if flip_r else i - 1
        for jj in range(w):
            j = w - 1 - jj if flip_c else jj
            if not m[i, j]:
                continue
            jc = j + 1 if flip_c else j - 1
            hasb = 0 <= ib < h and m[ib, j] and done[ib, j]
            hasc = 0 <= jc < w and m[i, jc] and done[i, jc]
            if not hasb and not hasc:
                z[i, j] = 0.0
                done[i, j] = True
                continue
            ax = nx[i, j]; ay = ny[i, j]; cnt = 1.0
            if hasb:
                ax += nx[ib, j]; ay += ny[ib, j]; cnt += 1.0
            if hasc:
                ax += nx[i, jc]; ay += ny[i, jc]; cnt += 1.0
            if hasb and hasc and m[ib, jc]:
                ax += nx[ib, jc]; ay += ny[ib, jc]; cnt += 1.0
            ax /= cnt; ay /= cnt
            r2 = ax * ax + ay * ay
            if r2 > 0.999999:
                s = 0.999999 / np.sqrt(r2)
                ax *= s; ay *= s; r2 = 0.999999
            az = np.sqrt(1.0 - r2)
            px = -ax / az * spacing                      # ∂z/∂x
            qy = -ay / az * spacing                      # ∂z/∂y (up)
            acc = 0.0; k = 0.0
            if hasc:                                     # from c to d: Δx = sx
                acc += z[i, jc] + sx * px; k += 1.0
            if hasb:                                     # from b to d: Δrow = sr, Δy = -sr
                acc += z[ib, j] - sr * qy; k += 1.0
            z[i, j] = acc / k
            done[i, j] = True
    return z


def local_integration(normals, *, mask=None, spacing: float = 1.0) -> np.ndarray:
    """The thesis's four-scan local integration (eqs 5.14-5.16).

    Parameters
    ----------
    normals : array (H, W, 3)
        Normal map in the sample frame (normalised here, eq. 5.14).
    mask : bool array (H, W), optional
        The domain: neighbours outside it are not used; a pixel with no visited neighbour starts
        a new patch at height 0.
    spacing : float, default 1.0
        Pixel pitch in height units.

    Returns
    -------
    z : array (H, W): the average of the four scans (each of zero mean), NaN outside the mask.
    """
    n = np.asarray(normals, dtype=np.float64)
    if n.ndim != 3 or n.shape[-1] != 3:
        raise InputError("normal map", "an array of shape (H, W, 3)", f"shape {n.shape}")
    m = np.ones(n.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    if m.shape != n.shape[:2]:
        raise InputError("integration mask", f"a boolean array of shape {n.shape[:2]}", f"shape {m.shape}")
    fin = np.isfinite(n).all(axis=-1)
    if not fin.all():
        warnings.warn(f"normal map: {int((~fin).sum())} non-finite normal(s) treated as outside the domain",
                      NumericalWarning, stacklevel=2)
        m = m & fin
        n = np.where(fin[..., None], n, 0.0)
    if not m.any():
        raise InputError("integration mask", "at least one pixel inside the domain", "an empty mask")
    nn = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    if (nn[..., 2][m] < 1e-3).any():
        warnings.warn("normal map: grazing or inverted normals (n_z < 1e-3); slopes clamped",
                      NumericalWarning, stacklevel=2)
    nx = np.ascontiguousarray(nn[..., 0]); ny = np.ascontiguousarray(nn[..., 1]); nz = np.ascontiguousarray(nn[..., 2])
    mm = np.ascontiguousarray(m)
    acc = np.zeros(m.shape)
    for fr in (False, True):
        for fc in (False, True):
            z = _scan(nx, ny, nz, mm, fr, fc, float(spacing))
            acc += z - z[m].mean()
    return _finish(acc / 4.0, m)


# --------------------------------------------------------------------------- front door

def integrate(normals=None, *, p=None, q=None, method: str = RangeMapOptions.method, mask=None, spacing: float = 1.0,
              min_nz: float = 1e-3, fc_kernel: str = RangeMapOptions.fc_kernel, precision: str = "float32") -> np.ndarray:
    """Range map from a normal map (or from slopes ``p``, ``q``) by ``method`` in :data:`METHODS`.

    See the module docstring for the methods; all return zero-mean heights (NaN outside ``mask``).
    ``fc_kernel`` is the derivative model of ``fc`` (see :func:`fc_project`), ``precision`` that of
    ``dct`` (see :func:`dct_poisson`).
    """
    if method not in METHODS:
        raise InputError("integration method", f"one of {METHODS}", repr(method))
    if normals is None and (p is None or q is None):
        raise InputError("integrate", "a normal map or both slopes p and q", "neither")
    if method == "local":
        if normals is None:
            normals = gradients_to_normals(p, q)
        return local_integration(normals, mask=mask, spacing=spacing)
    if normals is not None:
        p, q = normals_to_gradients(normals, min_nz=min_nz)
    if method == "fc":
        return frankot_chellappa(p, q, mask=mask, spacing=spacing, kernel=fc_kernel)
    return dct_poisson(p, q, mask=mask, spacing=spacing, precision=precision)


def height_rmse(z, z_true, mask=None) -> float:
    """RMS height error after removing the free constant (both means) over ``mask`` and finite pixels."""
    z = np.asarray(z, dtype=np.float64)
    t = np.asarray(z_true, dtype=np.float64)
    m = np.isfinite(z) & np.isfinite(t)
    if mask is not None:
        m &= np.asarray(mask, bool)
    d = (z[m] - z[m].mean()) - (t[m] - t[m].mean())
    return float(np.sqrt(np.mean(d ** 2)))
