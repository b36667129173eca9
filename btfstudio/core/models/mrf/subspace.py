"""Multiscale multispectral subspace models (thesis 7.3.2–7.3.7).

A subspace image is modelled as

* ``car2d``: K-L colour decorrelation, a Gaussian–Laplacian pyramid per decorrelated plane, and one
  2D CAR model per plane and level (fig. 7.4);
* ``car3d``: a Gaussian–Laplacian pyramid of the colour image and one 3D CAR model per level,
  modelling the spectral correlation directly (fig. 7.3);
* ``gmrf``: K-L decorrelation, pyramid, and one toroidal GMRF per plane and level.

Synthesis of any size generates every pyramid plane at its size, collapses the pyramid and inverts
the K-L transform (eq. 7.32).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ...errors import InputError, NumericalWarning
from ..pyramid import KLTransform, Pyramid, collapse, kl_fit, laplacian_pyramid, level_shapes
from .car import CARModel, fit_car, synthesize_car_checked
from .gmrf import GMRFModel, fit_gmrf, synthesize_gmrf
from .options import MRFOptions

_D = MRFOptions()

KINDS = ("car2d", "car3d", "gmrf")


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
        return n

    def synthesize(self, shape, seed: int = 0) -> np.ndarray:
        """A field of ``shape`` (H, W) with this model's statistics: (H, W, C) float32.

        The pyramid is synthesised at the next size divisible by 2^(levels−1) (so every expand step
        doubles exactly and the periodic pyramid has no seam) and cropped to ``shape``."""
        H, W = int(shape[0]), int(shape[1])
        f = 2 ** (self.n_levels - 1)
        full = (-(-H // f) * f, -(-W // f) * f)
        if full != (H, W):
            return self.synthesize(full, seed)[:H, :W]
        shapes = level_shapes(shape, self.n_levels)
        ss = np.random.SeedSequence(int(seed))
        seeds = ss.generate_state(self.n_levels * max(1, self.channels))
        if self.kind == "car3d":
            planes = [synthesize_car_checked(lv[0], shapes[k], seed=int(seeds[k])) for k, lv in enumerate(self.levels)]
            planes = [p if p.ndim == 3 else p[..., None] for p in planes]
            return collapse(Pyramid(planes, self.alpha))
        out = np.empty(tuple(shape[:2]) + (self.channels,), np.float32)
        for c in range(self.channels):
            lv_planes = []
            for k, lv in enumerate(self.levels):
                m = lv[c]
                sd = int(seeds[k * self.channels + c])
                lv_planes.append(synthesize_car_checked(m, shapes[k], seed=sd) if isinstance(m, CARModel)
                                 else synthesize_gmrf(m, shapes[k], seed=sd))
            out[..., c] = collapse(Pyramid(lv_planes, self.alpha))
        return self.kl.inverse(out) if self.kl is not None else out

    # ---------------------------------------------------------------- serialisation
    def pack(self) -> np.ndarray:
        """All parameters as one flat float32 vector (the compact on-disk form)."""
        head = [KINDS.index(self.kind), self.n_levels, self.alpha, self.channels,
                self.train_shape[0], self.train_shape[1], 1.0 if self.kl is not None else 0.0]
        parts = [np.array(head, np.float64)]
        if self.kl is not None:
            parts += [self.kl.T.ravel(), self.kl.mean.ravel()]
        for lv in self.levels:
            for m in lv:
                parts.append(_pack_component(m))
        return np.concatenate(parts).astype(np.float32)

    @classmethod
    def unpack(cls, vec) -> "SubspaceModel":
        v = np.asarray(vec, np.float64)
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
        per = 1 if kind == "car3d" else C
        levels = []
        for _ in range(n_levels):
            lv = []
            for _ in range(per):
                m, pos = _unpack_component(v, pos)
                lv.append(m)
            levels.append(lv)
        return cls(kind, n_levels, float(np.float32(alpha)), C, kl, levels, shape)


def fit_subspace(image, kind: str = "car2d", n_levels: int = _D.n_levels, *, orders=_D.orders, psis=_D.psis,
                 gmrf_radius: int = _D.gmrf_radius, gmrf_max_lags: int = 12, alpha: float = 0.4,
                 seed: int = _D.seed) -> SubspaceModel:
    """Fit a multiscale model of ``kind`` to a subspace image (H, W, C) or (H, W)."""
    if kind not in KINDS:
        raise InputError("subspace model", f"one of {KINDS}", repr(kind))
    img = np.asarray(image, np.float64)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or not np.all(np.isfinite(img)):
        raise InputError("subspace model", "a finite image (H, W[, C])", f"shape {img.shape}")
    f = 2 ** (n_levels - 1)
    Hc, Wc = (img.shape[0] // f) * f, (img.shape[1] // f) * f
    if (Hc, Wc) != img.shape[:2]:
        img = img[:Hc, :Wc]   # whole pyramid steps: a periodic pyramid of odd sizes has a seam
    C = img.shape[2]
    notes = []
    if float(img.std()) < 1e-12:
        notes.append("constant image: the model reproduces its mean with negligible noise")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", NumericalWarning)
        if kind == "car3d":
            pyr = laplacian_pyramid(img, n_levels, alpha)
            levels = [[fit_car(p, orders=orders, psis=psis, seed=seed + k)] for k, p in enumerate(pyr.levels)]
            kl = None
        else:
            kl = kl_fit(img)
            dec = kl.forward(img)
            levels = [[] for _ in range(n_levels)]
            for c in range(C):
                pyr = laplacian_pyramid(dec[..., c], n_levels, alpha)
                for k, p in enumerate(pyr.levels):
                    levels[k].append(fit_car(p, orders=orders, psis=psis, seed=seed + 7 * k + c) if kind == "car2d"
                                     else fit_gmrf(p, radius=gmrf_radius, max_lags=gmrf_max_lags))
    for w in caught:
        notes.append(str(w.message))
        warnings.warn(w.message, NumericalWarning, stacklevel=2)
    return SubspaceModel(kind, n_levels, alpha, C, kl, levels, img.shape[:2], notes)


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
