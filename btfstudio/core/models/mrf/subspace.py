"""Multiscale multispectral subspace models (thesis 7.3.2–7.3.7).

A subspace image is modelled as

* ``car2d``: K-L colour decorrelation, a Gaussian–Laplacian pyramid per decorrelated plane, and one
  2D CAR model per plane and level (fig. 7.4);
* ``car3d``: a Gaussian–Laplacian pyramid of the colour image and one 3D CAR model per level,
  modelling the spectral correlation directly (fig. 7.3);
* ``gmrf``: K-L decorrelation, pyramid, and one toroidal GMRF per plane and level.

Synthesis of any size generates every pyramid plane at its size, collapses the pyramid and inverts
the K-L transform (eq. 7.32).

What people see (issue "MRF synthesis that keeps what people see")
-------------------------------------------------------------------
* **Marginals** (:mod:`.marginals`): with ``match='levels'`` (the default, chosen by measurement, see
  ``docs/mrf.md``) every synthesised pyramid plane is mapped onto the original plane's marginal and the
  final colour channels onto the original's marginals, then given its mean exactly: no negative radiance,
  the original's histogram (65 stored quantiles per plane). ``match='final'`` matches only the colour
  channels, ``'none'`` nothing; ``domain='log'`` models log(x + ε) instead.
* **Neighbourhoods**: the CAR support set is chosen by D_j per plane and level among hierarchical causal
  neighbourhoods up to order 8 (η = 22), among the candidates whose synthesis is stable; the GMRF estimate
  is the constrained exact likelihood (always a valid GMRF); ``n_levels='auto'`` takes the number of
  pyramid levels from the texture's correlation length (:func:`.structure.levels_for`).
* **Structure** (:mod:`.structure`): with ``structure='check'`` or ``'fallback'`` the fit synthesises the
  model at the training size and checks that its first four spectral peaks and its dominant orientation
  are the original's. A causal model that fails is refitted with the causal scan transposed and/or
  mirrored (a direction bias of the row scan shows as a wrong orientation; the scan that keeps the
  structure best is kept, ``scan``). With ``'fallback'``, a subspace that no MRF reproduces is represented by
  seamless minimum-error tiles of its image (:mod:`btfstudio.core.models.tiling`, thesis 8.3.1, Table
  10.1), their size a multiple of the texture's period where it has one (and then one tile, repeated as the
  texture repeats itself); ``fallback`` says why.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from scipy import ndimage

from ...errors import InputError, NumericalWarning
from ..pyramid import KLTransform, Pyramid, collapse, kl_fit, laplacian_pyramid, level_shapes
from .car import CARModel, fit_car, synthesize_car_checked
from .gmrf import GMRFModel, fit_gmrf, synthesize_gmrf
from .marginals import DEFAULT_QUANTILES, domain_offset, from_domain, match_channels, match_plane, quantiles, to_domain
from .options import DEFAULT_ORDERS, DOMAINS, MATCHES, STRUCTURE_MODES, MRFOptions
from .structure import correlation_length, levels_for, structure_check

_D = MRFOptions()

KINDS = ("car2d", "car3d", "gmrf")
_PACK_V2 = -2.0


def dihedral(img, k: int):
    """The causal scan's frame: bit 0 transposes, bit 1 mirrors the columns, bit 2 mirrors the rows."""
    a = img
    if k & 1:
        a = np.swapaxes(a, 0, 1)
    if k & 2:
        a = a[:, ::-1]
    if k & 4:
        a = a[::-1]
    return np.ascontiguousarray(a)


def undihedral(img, k: int):
    """The inverse of :func:`dihedral`."""
    a = img
    if k & 4:
        a = a[::-1]
    if k & 2:
        a = a[:, ::-1]
    if k & 1:
        a = np.swapaxes(a, 0, 1)
    return np.ascontiguousarray(a)


@dataclass
class SubspaceModel:
    kind: str
    n_levels: int
    alpha: float
    channels: int
    kl: KLTransform | None
    levels: list              # per level: list of per-plane models (car2d/gmrf) or [CARModel] (car3d)
    train_shape: tuple
    notes: list = field(default_factory=list)
    domain: str = "linear"    # 'linear' or 'log' (log(x + eps) is modelled)
    eps: np.ndarray | None = None
    match: str = "none"       # 'none', 'final' or 'levels'
    level_q: list | None = None       # per level: (channels, Q) quantiles of the modelled planes
    final_q: np.ndarray | None = None  # (channels, Q) quantiles of the original's channels
    final_mean: np.ndarray | None = None
    scan: int = 0             # causal scan frame (see dihedral)
    tiles: np.ndarray | None = None   # (T, t, t, C) the fallback's seamless tiles, when tiled
    fallback: str = ""        # why the subspace is tiled ('' when it is not)
    structure: dict = field(default_factory=dict)   # structure-check figures of the fit (not stored)

    @property
    def tiled(self) -> bool:
        return self.tiles is not None

    @property
    def regularised(self) -> bool:
        return any(getattr(m, "regularised", False) for lv in self.levels for m in lv)

    def n_parameters(self) -> int:
        n = 0
        for lv in self.levels:
            for m in lv:
                if isinstance(m, CARModel):
                    n += m.theta.size + m.sigma.size + m.mean.size
                else:
                    n += m.a.size + 2
        if self.kl is not None:
            n += self.kl.T.size + self.kl.mean.size
        for q in (self.level_q or []):
            n += np.size(q)
        if self.final_q is not None:
            n += self.final_q.size + self.final_mean.size
        return n

    def describe(self) -> str:
        """One line: what represents this subspace, and why when it is tiled."""
        if self.tiled:
            t = self.tiles
            return (f"tiled ({len(t)} seamless tile(s) of {t.shape[1]}², instead of {self.kind}): {self.fallback}")
        etas = "/".join(str(getattr(m, "eta", len(getattr(m, "a", [])))) for m in self.levels[0]) if self.levels else ""
        return (f"{self.kind}, {self.n_levels} levels, support {etas} (finest level), match {self.match}, "
                f"domain {self.domain}" + (f", scan frame {self.scan}" if self.scan else ""))

    def synthesize(self, shape, seed: int = 0) -> np.ndarray:
        """A field of ``shape`` (H, W) with this model's statistics: (H, W, C) float32.

        The pyramid is synthesised at the next size divisible by 2^(levels−1) (so every expand step
        doubles exactly and the periodic pyramid has no seam) and cropped to ``shape``."""
        H, W = int(shape[0]), int(shape[1])
        if self.tiled:
            out = _tile_layout(self.tiles, (H, W), seed)
            return match_channels(out, self.final_q, self.final_mean) if self.final_q is not None else out
        if self.scan & 1:
            H, W = W, H
        out = self._synthesize_frame((H, W), seed)
        if self.match != "none":
            out = match_channels(out, self.final_q, self.final_mean)
        return undihedral(out, self.scan) if self.scan else out

    def _synthesize_frame(self, shape, seed):
        H, W = shape
        f = 2 ** (self.n_levels - 1)
        full = (-(-H // f) * f, -(-W // f) * f)
        if full != (H, W):
            return np.ascontiguousarray(self._synthesize_frame(full, seed)[:H, :W])
        shapes = level_shapes(shape, self.n_levels)
        ss = np.random.SeedSequence(int(seed))
        seeds = ss.generate_state(self.n_levels * max(1, self.channels))
        lvq = self.level_q if self.match == "levels" else None
        if self.kind == "car3d":
            planes = [synthesize_car_checked(lv[0], shapes[k], seed=int(seeds[k])) for k, lv in enumerate(self.levels)]
            planes = [p if p.ndim == 3 else p[..., None] for p in planes]
            if lvq is not None:
                planes = [match_channels(p, lvq[k]) for k, p in enumerate(planes)]
            out = collapse(Pyramid(planes, self.alpha))
        else:
            out = np.empty(tuple(shape[:2]) + (self.channels,), np.float32)
            for c in range(self.channels):
                lv_planes = []
                for k, lv in enumerate(self.levels):
                    m = lv[c]
                    sd = int(seeds[k * self.channels + c])
                    p = (synthesize_car_checked(m, shapes[k], seed=sd) if isinstance(m, CARModel)
                         else synthesize_gmrf(m, shapes[k], seed=sd))
                    lv_planes.append(match_plane(p, lvq[k][c]) if lvq is not None else p)
                out[..., c] = collapse(Pyramid(lv_planes, self.alpha))
            out = self.kl.inverse(out) if self.kl is not None else out
        out = np.asarray(out, np.float32)
        if self.domain != "linear":
            out = from_domain(out, self.domain, self.eps)
        return out

    # ---------------------------------------------------------------- serialisation
    def pack(self) -> np.ndarray:
        """All parameters as one flat float32 vector (the compact on-disk form; a tiled subspace's tiles
        are stored beside it, see :meth:`ProbabilisticBTFModel.to_arrays`)."""
        nq = 0 if self.final_q is None else int(self.final_q.shape[1])
        head = [_PACK_V2, KINDS.index(self.kind), self.n_levels, self.alpha, self.channels,
                self.train_shape[0], self.train_shape[1], 1.0 if self.kl is not None else 0.0,
                DOMAINS.index(self.domain), MATCHES.index(self.match), nq, self.scan,
                1.0 if self.tiled else 0.0]
        parts = [np.array(head, np.float64)]
        if self.domain != "linear" and not self.tiled:
            parts.append(np.ravel(self.eps))
        if nq:
            parts += [self.final_q.ravel(), np.ravel(self.final_mean)]
            if self.match == "levels" and not self.tiled:
                parts += [np.ravel(q) for q in self.level_q]
        if self.kl is not None:
            parts += [self.kl.T.ravel(), self.kl.mean.ravel()]
        for lv in self.levels:
            for m in lv:
                parts.append(_pack_component(m))
        return np.concatenate(parts).astype(np.float32)

    @classmethod
    def unpack(cls, vec, tiles=None) -> "SubspaceModel":
        v = np.asarray(vec, np.float64)
        if v[0] != _PACK_V2:
            return cls._unpack_v1(v)
        kind = KINDS[int(v[1])]
        n_levels, alpha, C = int(v[2]), float(np.float32(v[3])), int(v[4])
        shape = (int(v[5]), int(v[6]))
        has_kl, domain, match = v[7] > 0, DOMAINS[int(v[8])], MATCHES[int(v[9])]
        nq, scan, tiled = int(v[10]), int(v[11]), v[12] > 0
        pos = 13
        eps = None
        if domain != "linear" and not tiled:
            eps = v[pos:pos + C].copy(); pos += C
        final_q = final_mean = level_q = None
        if nq:
            final_q = v[pos:pos + C * nq].reshape(C, nq).copy(); pos += C * nq
            final_mean = v[pos:pos + C].copy(); pos += C
        if tiled:
            return cls(kind, n_levels, alpha, C, None, [], shape, domain=domain, match=match, scan=scan,
                       final_q=final_q, final_mean=final_mean,
                       tiles=None if tiles is None else np.asarray(tiles, np.float32), fallback="(stored)")
        if nq:
            if match == "levels":
                level_q = []
                for _ in range(n_levels):
                    level_q.append(v[pos:pos + C * nq].reshape(C, nq).copy()); pos += C * nq
        kl = None
        if has_kl:
            T = v[pos:pos + C * C].reshape(C, C); pos += C * C
            kl = KLTransform(v[pos:pos + C].copy(), T, np.zeros(C)); pos += C
        levels = cls._unpack_levels(v, pos, kind, n_levels, C)
        return cls(kind, n_levels, alpha, C, kl, levels, shape, domain=domain, eps=eps, match=match,
                   level_q=level_q, final_q=final_q, final_mean=final_mean, scan=scan)

    @staticmethod
    def _unpack_levels(v, pos, kind, n_levels, C):
        per = 1 if kind == "car3d" else C
        levels = []
        for _ in range(n_levels):
            lv = []
            for _ in range(per):
                m, pos = _unpack_component(v, pos)
                lv.append(m)
            levels.append(lv)
        return levels

    @classmethod
    def _unpack_v1(cls, v) -> "SubspaceModel":
        """Models stored before marginal matching (no quantiles; their synthesis is clipped at zero)."""
        kind = KINDS[int(v[0])]
        n_levels, alpha, C = int(v[1]), float(v[2]), int(v[3])
        shape = (int(v[4]), int(v[5]))
        pos = 7
        kl = None
        if v[6] > 0:
            T = v[pos:pos + C * C].reshape(C, C)
            pos += C * C
            kl = KLTransform(v[pos:pos + C].copy(), T, np.zeros(C))
            pos += C
        levels = cls._unpack_levels(v, pos, kind, n_levels, C)
        return cls(kind, n_levels, float(np.float32(alpha)), C, kl, levels, shape)


def _tile_layout(tiles, shape, seed):
    """A seeded arrangement of seamless tiles (T, t, t, C) cropped to ``shape``."""
    T = np.asarray(tiles, np.float32)
    H, W = shape
    t = T.shape[1]
    lay = np.random.default_rng(int(seed)).integers(0, len(T), size=(-(-H // t), -(-W // t)))
    return np.ascontiguousarray(np.concatenate([np.concatenate([T[k] for k in row], axis=1) for row in lay],
                                               axis=0)[:H, :W])


def _fit_frame(img, kind, n_levels, *, orders, psis, gmrf_radius, gmrf_max_lags, gmrf_method, alpha, seed,
               domain, match, n_quantiles, scan):
    """The MRF of one scan frame (``img`` already cropped to whole pyramid steps)."""
    C = img.shape[2]
    x = dihedral(img, scan) if scan else img
    eps = domain_offset(x) if domain != "linear" else None
    xd = to_domain(x, domain, eps)
    level_q = [] if match == "levels" else None
    if kind == "car3d":
        pyr = laplacian_pyramid(xd, n_levels, alpha)
        levels = [[fit_car(p, orders=orders, psis=psis, seed=seed + k)] for k, p in enumerate(pyr.levels)]
        if level_q is not None:
            level_q = [np.stack([quantiles(p[..., c], n_quantiles) for c in range(C)]) for p in pyr.levels]
        kl = None
    else:
        kl = kl_fit(xd)
        dec = kl.forward(xd)
        levels = [[] for _ in range(n_levels)]
        per_level_q = [[] for _ in range(n_levels)]
        for c in range(C):
            pyr = laplacian_pyramid(dec[..., c], n_levels, alpha)
            for k, p in enumerate(pyr.levels):
                levels[k].append(fit_car(p, orders=orders, psis=psis, seed=seed + 7 * k + c) if kind == "car2d"
                                 else fit_gmrf(p, radius=gmrf_radius, max_lags=gmrf_max_lags, method=gmrf_method))
                if level_q is not None:
                    per_level_q[k].append(quantiles(p, n_quantiles))
        if level_q is not None:
            level_q = [np.stack(q) for q in per_level_q]
    final_q = final_mean = None
    if match != "none":
        final_q = np.stack([quantiles(img[..., c], n_quantiles) for c in range(C)])
        final_mean = img.reshape(-1, C).mean(axis=0)
    return SubspaceModel(kind, n_levels, alpha, C, kl, levels, img.shape[:2], [], domain=domain, eps=eps,
                         match=match, level_q=level_q, final_q=final_q, final_mean=final_mean, scan=scan)


def _badness(chk) -> float:
    return float(chk.get("badness", 0.0))


def fit_subspace(image, kind: str = "car2d", n_levels=_D.n_levels, *, orders=_D.orders, psis=_D.psis,
                 gmrf_radius: int = _D.gmrf_radius, gmrf_max_lags: int = 12, gmrf_method: str = _D.gmrf_method,
                 alpha: float = 0.4, seed: int = _D.seed, domain: str = _D.domain, match: str = _D.match,
                 n_quantiles: int = DEFAULT_QUANTILES, structure: str = _D.structure, scans=(0, 1, 2, 3),
                 tiles: int = 4) -> SubspaceModel:
    """Fit a multiscale model of ``kind`` to a subspace image (H, W, C) or (H, W).

    Parameters
    ----------
    n_levels : pyramid levels, or 'auto' (from the correlation length, :func:`.structure.levels_for`).
    orders, psis : CAR candidate neighbourhood orders and forgetting factors (D_j chooses, per plane and level).
    gmrf_radius, gmrf_max_lags, gmrf_method : GMRF candidate lags and estimator ('ml' or 'ls').
    domain : 'linear' or 'log' (the domain the MRF models).
    match : 'levels', 'final' or 'none' (marginal matching after synthesis, see :mod:`.marginals`).
    n_quantiles : stored quantiles per plane for the matching.
    structure : 'off', 'check' (measure the synthesis's spectral peaks and orientation; try the other causal
        scan frames of ``scans`` when it fails) or 'fallback' (and tile a subspace no MRF reproduces).
    tiles : tiles of the fallback.
    """
    if kind not in KINDS:
        raise InputError("subspace model", f"one of {KINDS}", repr(kind))
    if domain not in DOMAINS:
        raise InputError("subspace model domain", f"one of {DOMAINS}", repr(domain))
    if match not in MATCHES:
        raise InputError("subspace model marginal matching", f"one of {MATCHES}", repr(match))
    if structure not in STRUCTURE_MODES:
        raise InputError("subspace model structure", f"one of {STRUCTURE_MODES}", repr(structure))
    img = np.asarray(image, np.float64)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or not np.all(np.isfinite(img)):
        raise InputError("subspace model", "a finite image (H, W[, C])", f"shape {img.shape}")
    notes = []
    if n_levels == "auto":
        cl = correlation_length(img)
        n_levels = levels_for(img.shape, cl["length"], radius=3.0)
        notes.append(f"{n_levels} pyramid levels for a correlation length of {cl['length']:.1f} px "
                     f"(decay {cl['decay']:.0f} px, period {cl['period']:.1f} px)")
    n_levels = int(n_levels)
    f = 2 ** (n_levels - 1)
    Hc, Wc = (img.shape[0] // f) * f, (img.shape[1] // f) * f
    if Hc < 2 * f or Wc < 2 * f:
        raise InputError("subspace model", f"an image of at least {2 * f} pixels a side for {n_levels} levels",
                         f"{img.shape[:2]}")
    if (Hc, Wc) != img.shape[:2]:
        img = img[:Hc, :Wc]   # whole pyramid steps: a periodic pyramid of odd sizes has a seam
    if float(img.std()) < 1e-12:
        notes.append("constant image: the model reproduces its mean with negligible noise")
    kw = dict(orders=orders, psis=psis, gmrf_radius=gmrf_radius, gmrf_max_lags=gmrf_max_lags,
              gmrf_method=gmrf_method, alpha=alpha, seed=seed, domain=domain, match=match,
              n_quantiles=n_quantiles)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", NumericalWarning)
        model = _fit_frame(img, kind, n_levels, scan=0, **kw)
        if structure != "off" and float(img.std()) >= 1e-12:
            model = _check_structure(model, img, kind, n_levels, structure, scans, tiles, seed, kw, notes)
    for w in caught:
        notes.append(str(w.message))
        warnings.warn(w.message, NumericalWarning, stacklevel=2)
    model.notes = notes + model.notes
    return model


def _check(img, model, seed, n_seeds: int = 2):
    """The structure check of ``model``'s syntheses at the training size: the worst of ``n_seeds`` seeds (a
    stochastic synthesis that keeps the structure only now and then does not keep it)."""
    worst = None
    for k in range(n_seeds):
        chk = structure_check(img, model.synthesize(img.shape[:2], seed=seed + 1009 + 7919 * k))
        if worst is None or chk.badness > worst.badness or (worst.ok and not chk.ok):
            worst = chk
    d = worst.as_dict()
    d["badness"] = worst.badness
    return d


def _check_structure(model, img, kind, n_levels, mode, scans, n_tiles, seed, kw, notes):
    chk = _check(img, model, seed)
    model.structure = dict(chk, scan=0)
    if chk["ok"]:
        return model
    best, best_chk = model, chk
    # another scan frame can remove a direction bias of the row scan (a wrong orientation, a few spurious or
    # shifted peaks); it does not bring back a lost period, so it is tried only where the row scan is close
    if kind in ("car2d", "car3d") and (not chk["orientation_ok"] or _badness(chk) < 4.0):
        for scan in scans:
            if scan == 0:
                continue
            m = _fit_frame(img, kind, n_levels, scan=int(scan), **kw)
            c = _check(img, m, seed)
            if _badness(c) < _badness(best_chk):
                best, best_chk = m, c
            if c["ok"]:
                break
        if best is not model:
            notes.append(f"causal scan frame {best.scan} (transposed/mirrored) instead of the row scan: "
                         f"structure {'kept' if best_chk['ok'] else 'closer'} ({'; '.join(chk['reasons'])} with "
                         f"the row scan)")
    best.structure = dict(best_chk, scan=best.scan)
    if best_chk["ok"] or mode != "fallback":
        return best
    tiled, tchk = _tile_fallback(img, best, n_tiles, seed)
    why = "; ".join(best_chk["reasons"]) or "structure not kept"
    if tiled is not None and _badness(tchk) < _badness(best_chk):
        tiled.fallback = f"no {kind} model keeps its structure ({why})" + (
            "" if tchk["ok"] else f"; the tiles do not fully either ({'; '.join(tchk['reasons'])})")
        tiled.structure = dict(tchk, mrf=best_chk)
        notes.append(f"tiled: {tiled.fallback}")
        return tiled
    notes.append(f"structure not kept by {kind} ({why}); tiles did no better, the MRF is kept")
    return best


def period_tile_size(img, lo: float = 0.5, hi: float = 0.8) -> int:
    """The tile size in [lo, hi] of the smaller side whose toroidal wrap fits the image best: the smallest
    mean difference between a band of rows (columns) and the band ``t`` rows (columns) further on, over all
    positions. For a periodic texture it is a multiple of the period, so tiles repeat without a seam."""
    a = np.asarray(img, np.float64)
    if a.ndim == 2:
        a = a[..., None]
    a = a / max(float(a.std()), 1e-12)
    N = min(a.shape[:2])
    best = None
    ov = max(2, N // 32)
    for t in range(max(4, int(lo * N)), max(5, int(hi * N)) + 1):
        dr = np.abs(a[t:] - a[:-t]).sum(axis=2)            # (H - t, W)
        dc = np.abs(a[:, t:] - a[:, :-t]).sum(axis=2)      # (H, W - t)
        er = ndimage.uniform_filter(dr, size=(ov, t), mode="nearest")
        ec = ndimage.uniform_filter(dc, size=(t, ov), mode="nearest")
        h = min(er.shape[0], ec.shape[0])
        w = min(er.shape[1], ec.shape[1])
        score = float((er[:h, :w] + ec[:h, :w]).min())
        if best is None or score < best[0] - 1e-12:
            best = (score, t)
    return int(best[1])


def _tile_fallback(img, model, n_tiles, seed):
    from ..tiling import make_tiles
    from .structure import spectral_peaks
    try:
        t = period_tile_size(img)
        best = None
        # a periodic texture (prominent spectral peaks) repeats one seamless tile of a multiple of its period
        # exactly as it repeats itself; further tiles patch the template with pieces of another phase
        periodic = len(spectral_peaks(img, 1)) > 0
        for n in ((1, n_tiles) if periodic else (n_tiles, 1)):
            ts = make_tiles(img, n, tile_size=t, seed=seed)
            tiles = np.asarray(ts.apply(img), np.float32)
            if tiles.ndim == 3:
                tiles = tiles[..., None]
            m = SubspaceModel(model.kind, 0, model.alpha, img.shape[2], None, [], img.shape[:2], [],
                              match=model.match, final_q=model.final_q, final_mean=model.final_mean,
                              tiles=np.maximum(tiles, 0.0))
            c = _check(img, m, seed)
            if best is None or _badness(c) < _badness(best[1]):
                best = (m, c)
            if c["ok"]:
                break
        return best
    except InputError:
        return None, {"badness": np.inf}



def _pack_component(m) -> np.ndarray:
    if isinstance(m, CARModel):
        head = [0, m.d, m.eta, m.psi, m.statistic, float(m.regularised), m.shrink]
        tv = m.train_var if m.train_var is not None else np.diag(m.sigma) * 10.0
        return np.concatenate([head, m.offsets.ravel(), m.theta.ravel(), m.sigma.ravel(), m.mean.ravel(),
                               np.ravel(tv)])
    head = [1, len(m.a), m.sigma2, m.mean, float(m.regularised), m.shrink]
    return np.concatenate([head, m.lags.ravel(), m.a.ravel()])


def _unpack_component(v, pos):
    if int(v[pos]) == 0:
        d, eta = int(v[pos + 1]), int(v[pos + 2])
        psi, stat, reg, shrink = v[pos + 3], v[pos + 4], bool(v[pos + 5]), v[pos + 6]
        pos += 7
        offs = np.rint(v[pos:pos + 2 * eta]).astype(np.int64).reshape(eta, 2); pos += 2 * eta
        theta = v[pos:pos + d * d * eta].reshape(d, d * eta).copy(); pos += d * d * eta
        sigma = v[pos:pos + d * d].reshape(d, d).copy(); pos += d * d
        mean = v[pos:pos + d].copy(); pos += d
        tv = v[pos:pos + d].copy(); pos += d
        return CARModel(offs, theta, sigma, mean, psi=float(psi), statistic=float(stat), regularised=reg,
                        shrink=float(shrink), train_var=tv), pos
    k = int(v[pos + 1])
    sigma2, mean, reg, shrink = v[pos + 2], v[pos + 3], bool(v[pos + 4]), v[pos + 5]
    pos += 6
    lags = np.rint(v[pos:pos + 2 * k]).astype(np.int64).reshape(k, 2); pos += 2 * k
    a = v[pos:pos + k].copy(); pos += k
    return GMRFModel(lags, a, float(sigma2), float(mean), reg, float(shrink)), pos
