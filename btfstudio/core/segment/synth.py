"""Synthetic BTFs made of known appearance groups, for testing and benchmarking the segmentation.

Each group has its own texture (smooth noise of its own correlation length and contrast) and its own
colour. Every (view, light) image is drawn from one group: the group texture, cut at a random offset
(so no two images are pixel-registered, as in measured data, thesis 6.1.1), scaled by a shading that
varies smoothly with the light and view elevation, with a per-image gain jitter, an optional
specular term near the mirror direction and sensor noise. The true group of every image is returned,
so a segmentation can be scored against it (adjusted Rand index).
"""
from __future__ import annotations

import numpy as np

from ..geometry import Sampling

__all__ = ["group_textures", "group_assignment", "GroupBTF"]


def group_textures(n_groups: int = 4, size: int = 64, *, margin: int = 8, seed: int = 0) -> np.ndarray:
    """Base textures of the groups, float32 (G, size + margin, size + margin, 3), linear RGB.

    Group g has a hue spread over the colour circle, a brightness and a texture contrast and
    correlation length of its own (two groups may share a mean colour but not their histograms).
    """
    from scipy.ndimage import gaussian_filter
    rng = np.random.default_rng(seed)
    S = size + margin
    out = np.empty((n_groups, S, S, 3), np.float32)
    for g in range(n_groups):
        hue = 2 * np.pi * g / n_groups + 0.3
        base = 0.28 + 0.12 * np.array([np.cos(hue), np.cos(hue - 2.094), np.cos(hue + 2.094)])
        base *= 0.7 + 0.6 * ((g * 0.618) % 1.0)
        sigma = 1.0 + 2.5 * ((g * 0.377) % 1.0)
        contrast = 0.15 + 0.35 * ((g * 0.731 + 0.2) % 1.0)
        n = gaussian_filter(rng.standard_normal((S, S)), sigma, mode="wrap")
        n /= n.std() + 1e-12
        out[g] = np.clip(base[None, None, :] * (1.0 + contrast * n[..., None]), 0.0, None)
    return out


def group_assignment(n_views: int, n_lights: int, n_groups: int = 4, *, mode: str = "random",
                     lights: Sampling | None = None, seed: int = 0) -> np.ndarray:
    """True group of every (view, light), int32 (V, L).

    ``mode='random'``: uniformly at random (every group present); ``'light-rings'``: by light
    elevation ring (as the horizontal stripes of thesis fig. 6.3), ring r in group r mod G.
    """
    rng = np.random.default_rng(seed)
    if mode == "random":
        g = rng.integers(0, n_groups, size=(n_views, n_lights)).astype(np.int32)
        flat = g.ravel()
        flat[rng.permutation(flat.size)[:n_groups]] = np.arange(n_groups)  # all groups present
        return flat.reshape(n_views, n_lights)
    if mode == "light-rings":
        if lights is None:
            raise ValueError("light-rings assignment needs the light sampling")
        th = np.round(lights.angles_deg[:, 0], 6)
        ring = np.searchsorted(np.unique(th), th)
        return np.broadcast_to((ring % n_groups).astype(np.int32), (n_views, n_lights)).copy()
    raise ValueError(f"unknown assignment mode {mode!r}")


class GroupBTF:
    """A procedural BTF of known appearance groups, generated image by image (nothing stored).

    Parameters
    ----------
    views, lights : Sampling
        Directions.
    size : int
        Image side.
    n_groups : int
        Number of appearance groups.
    assignment : {'random', 'light-rings'} or int array (V, L)
        Which group each image is drawn from.
    gain_jitter : float
        Relative per-image gain spread (uniform ±).
    shading : float
        Strength of the smooth elevation-dependent shading inside a group (0 = none).
    specular : float
        Strength of a specular lobe near the mirror direction (0 = none).
    noise : float
        Standard deviation of additive sensor noise (linear units).
    seed : int
        Same seed, same bytes.
    """

    def __init__(self, views: Sampling, lights: Sampling, size: int = 64, *, n_groups: int = 4,
                 assignment="random", gain_jitter: float = 0.08, shading: float = 0.25,
                 specular: float = 0.0, noise: float = 0.005, seed: int = 0):
        self.views, self.lights, self.size = views, lights, int(size)
        self.n_groups = int(n_groups)
        self.margin = 8
        self.textures = group_textures(n_groups, size, margin=self.margin, seed=seed)
        if isinstance(assignment, str):
            self.groups = group_assignment(len(views), len(lights), n_groups, mode=assignment, lights=lights,
                                           seed=seed + 1)
        else:
            self.groups = np.asarray(assignment, np.int32)
        rng = np.random.default_rng(seed + 2)
        V, L = len(views), len(lights)
        self.offsets = rng.integers(0, self.margin + 1, size=(V, L, 2))
        self.gains = 1.0 + gain_jitter * rng.uniform(-1, 1, size=(V, L))
        cl = np.cos(np.radians(lights.angles_deg[:, 0]))
        cv = np.cos(np.radians(views.angles_deg[:, 0]))
        self.shade = (1.0 - shading) + shading * (0.7 * cl[None, :] + 0.3 * cv[:, None])
        vv, lv = views.vectors, lights.vectors
        mirror = lv * np.array([-1.0, -1.0, 1.0])
        cosm = np.clip(vv @ mirror.T, 0, 1)
        self.spec = specular * cosm ** 40
        self.noise = float(noise)
        self.seed = int(seed)
        # sensor noise: crops of a small bank of noise tiles (cheap, deterministic, unregistered)
        nrng = np.random.default_rng(seed + 3)
        S = self.size + 2 * self.margin
        self._noise_bank = (nrng.standard_normal((4, S, S, 3)) * self.noise).astype(np.float32)
        self._noise_pick = nrng.integers(0, 4, size=(V, L))
        self._noise_off = nrng.integers(0, 2 * self.margin + 1, size=(V, L, 2))

    @property
    def shape(self) -> tuple:
        return (len(self.views), len(self.lights))

    def image(self, v: int, l: int) -> np.ndarray:
        """Image (view v, light l), float32 (size, size, 3)."""
        oy, ox = self.offsets[v, l]
        s = self.size
        tex = self.textures[self.groups[v, l], oy:oy + s, ox:ox + s]
        img = tex * np.float32(self.gains[v, l] * self.shade[v, l])
        if self.spec[v, l] > 1e-4:
            img = img + np.float32(self.spec[v, l])
        if self.noise > 0:
            ny, nx = self._noise_off[v, l]
            img = img + self._noise_bank[self._noise_pick[v, l], ny:ny + s, nx:nx + s]
        return np.maximum(img, 0.0, out=img)

    def field(self, v: int) -> np.ndarray:
        """All lights of view v, float32 (L, size, size, 3)."""
        out = np.empty((len(self.lights), self.size, self.size, 3), np.float32)
        for l in range(len(self.lights)):
            out[l] = self.image(v, l)
        return out

    def fields(self):
        for v in range(len(self.views)):
            yield self.field(v)

    def write(self, path, *, dtype: str = "float32", material: str = "synthetic-groups"):
        """Write the BTF as a dataset; returns it open for appending."""
        from ..store import create_dataset, provenance_step
        ds = create_dataset(path, self.views, self.lights, self.size, self.size, dtype=dtype, material=material,
                            attrs={"synthetic_groups": self.n_groups},
                            provenance=provenance_step("synthetic-groups", {"n_groups": self.n_groups,
                                                                            "seed": self.seed}))
        for v in range(len(self.views)):
            f = self.field(v)
            for l in range(len(self.lights)):
                ds.write_image(v, l, f[l])
        ds.flush()
        ds.save_derived("segmentation_truth", {"groups": self.groups}, {"n_groups": self.n_groups},
                        provenance_step("synthetic-groups", {"seed": self.seed}), ground_truth=True)
        return ds
