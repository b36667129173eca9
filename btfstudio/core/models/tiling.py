"""Tiling of stacks of planes with minimum-error boundary cuts (thesis 8.3.1; Somol & Haindl's stitching).

Everything here works on a *stack of planes* (H, W, C): Lafortune parametric planes, model images of
a few directions, range maps... The result of tiling is a :class:`TileSet`: per tile, two source
pixel index maps and a blend weight, so the *same cuts* are applied to any other stack of the same
size (all the parametric planes of all views, range maps) with :meth:`TileSet.apply`, and to any
output size with :meth:`TileSet.layout` / :meth:`TileSet.synthesize`.

Pieces
------
* :func:`error_map`: per-pixel Euclidean distance between two overlapping regions (eq. 8.20), with
  the planes normalised by their spread so that parameters of different units weigh alike.
* :func:`path_cost`: the criterion of eq. 8.23 for control points c (one per row) with the
  complementary points of eq. 8.22 (μ_j = min(c_{j−1}+1, c_{j+1}+1, c_j), path i = μ_j..c_j).
* :func:`min_cut_dp`: the exact minimum of Σ E over 8-connected vertical paths (|c_j − c_{j−1}| ≤ 1),
  by dynamic programming (image quilting's minimum error boundary cut).
* :func:`min_cut_oscillating`: the oscillating search of 8.3.1: starting from the straight path,
  shifts (±1 … ±``max_shift``) of single control points and of blocks of them, the block size
  oscillating up and down, are accepted while they lower eq. 8.23, until no move helps; it can be
  stopped at any sweep with a valid path.
* :func:`make_tiles`: a template tile made toroidally seamless by cutting its opposite borders
  into each other, and further tiles that copy the template and cover its inner area with a patch
  from another place of the source, stitched along four minimum-error cuts with **adaptive boundary
  blending** (the blend is widened where the cut's error is high and stays a hard cut where it is
  low). All tiles share the template's borders, so any arrangement of them is seamless.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter

from ..errors import InputError

__all__ = ["error_map", "path_cost", "min_cut_dp", "min_cut_oscillating", "min_cut", "TileSet", "make_tiles",
           "tile_planes"]


def _normalise_stack(planes):
    P = np.asarray(planes, np.float64)
    if P.ndim == 2:
        P = P[..., None]
    if P.ndim != 3:
        raise InputError("planes", "a stack (H, W) or (H, W, C)", f"shape {P.shape}")
    P = np.nan_to_num(P, nan=0.0, posinf=0.0, neginf=0.0)
    sd = P.reshape(-1, P.shape[-1]).std(axis=0)
    return P / np.where(sd > 1e-12, sd, 1.0)


def error_map(a, b) -> np.ndarray:
    """Eq. 8.20: Euclidean distance per pixel between two equally sized stacks (h, w, C)."""
    return np.sqrt(np.sum((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2, axis=-1))


def _path_lo(c):
    c = np.asarray(c, np.int64)
    lo = c.copy()
    if len(c) > 1:
        lo[1:] = np.minimum(lo[1:], c[:-1] + 1)
        lo[:-1] = np.minimum(lo[:-1], c[1:] + 1)
    return np.clip(np.minimum(lo, c), 0, None)


def path_cost(E, c) -> float:
    """Eq. 8.23 with the complementary points of eq. 8.22 for control points c (h,) of error map E (h, w)."""
    E = np.asarray(E, np.float64)
    c = np.asarray(c, np.int64)
    cs = np.concatenate([np.zeros((E.shape[0], 1)), np.cumsum(E, axis=1)], axis=1)
    lo = _path_lo(c)
    rows = np.arange(len(c))
    return float(np.sum(cs[rows, c + 1] - cs[rows, lo]))


def min_cut_dp(E) -> np.ndarray:
    """Exact minimum-error 8-connected vertical path through E (h, w): column per row (h,)."""
    E = np.asarray(E, np.float64)
    h, w = E.shape
    cost = E.copy()
    back = np.zeros((h, w), np.int64)
    for j in range(1, h):
        prev = cost[j - 1]
        left = np.concatenate([[np.inf], prev[:-1]])
        right = np.concatenate([prev[1:], [np.inf]])
        stack = np.stack([left, prev, right])
        k = np.argmin(stack, axis=0)
        cost[j] += stack[k, np.arange(w)]
        back[j] = np.arange(w) + k - 1
    c = np.empty(h, np.int64)
    c[-1] = int(np.argmin(cost[-1]))
    for j in range(h - 1, 0, -1):
        c[j - 1] = back[j, c[j]]
    return c


def min_cut_oscillating(E, *, max_shift: int = 2, max_sweeps: int = 20, start=None) -> np.ndarray:
    """Oscillating search (8.3.1) for control points minimising eq. 8.23; returns c (h,).

    Moves are shifts by ±1 … ±``max_shift`` columns of blocks of consecutive control points; the
    block size oscillates 1, 2, 4, … up to the path length and back down, and a move is kept when
    it lowers the criterion. Sweeps repeat until none helps (or ``max_sweeps``); every sweep leaves
    a valid path, so the search can be stopped at any moment.
    """
    E = np.asarray(E, np.float64)
    h, w = E.shape
    c = np.full(h, w // 2, np.int64) if start is None else np.clip(np.asarray(start, np.int64), 0, w - 1)
    best = path_cost(E, c)
    sizes = [1]
    while sizes[-1] < h:
        sizes.append(min(h, sizes[-1] * 2))
    schedule = sizes + sizes[-2::-1]
    for _ in range(max_sweeps):
        improved = False
        for size in schedule:
            step = max(1, size // 2)
            for j0 in range(0, h - size + 1, step):
                for d in range(1, max_shift + 1):
                    for sgn in (-d, d):
                        block = c[j0:j0 + size] + sgn
                        if block.min() < 0 or block.max() >= w:
                            continue
                        trial = c.copy()
                        trial[j0:j0 + size] = block
                        val = path_cost(E, trial)
                        if val < best - 1e-12:
                            c, best, improved = trial, val, True
        if not improved:
            break
    return c


def min_cut(E, method: str = "dp", **kw) -> np.ndarray:
    if method == "dp":
        return min_cut_dp(E)
    if method == "oscillating":
        return min_cut_oscillating(E, **kw)
    raise InputError("cut method", "'dp' or 'oscillating'", repr(method))


@dataclass
class TileSet:
    """Tiles as source-pixel index maps: tile k pixel = (1 − w)·P[a] + w·P[b] for flat indices a, b."""

    source_shape: tuple
    a: np.ndarray   # (T, t, t) int64 flat source indices
    b: np.ndarray   # (T, t, t)
    w: np.ndarray   # (T, t, t) float32 blend weight of b

    @property
    def n_tiles(self) -> int:
        return int(self.a.shape[0])

    @property
    def tile_size(self) -> int:
        return int(self.a.shape[1])

    def apply(self, planes) -> np.ndarray:
        """The tiles (T, t, t, C) of another stack (H, W, C) of the source size, cut the same way."""
        P = np.asarray(planes)
        squeeze = P.ndim == 2
        if squeeze:
            P = P[..., None]
        if P.shape[:2] != tuple(self.source_shape):
            raise InputError("planes", f"a stack of size {tuple(self.source_shape)}", f"{P.shape[:2]}")
        flat = P.reshape(-1, P.shape[-1]).astype(np.float32)
        out = flat[self.a] * (1 - self.w[..., None]) + flat[self.b] * self.w[..., None]
        return out[..., 0] if squeeze else out

    def layout(self, height: int, width: int, seed: int = 0) -> np.ndarray:
        """(rows, cols) tile choice for an output of height × width (seeded)."""
        t = self.tile_size
        rng = np.random.default_rng(seed)
        return rng.integers(0, self.n_tiles, size=(-(-height // t), -(-width // t)))

    def index_maps(self, height: int, width: int, seed: int = 0):
        """Output-size maps (a, b, w) of source indices and weights for any size."""
        t = self.tile_size
        lay = self.layout(height, width, seed)
        A = np.concatenate([np.concatenate(list(self.a[r]), axis=1) for r in lay], axis=0)[:height, :width]
        B = np.concatenate([np.concatenate(list(self.b[r]), axis=1) for r in lay], axis=0)[:height, :width]
        W = np.concatenate([np.concatenate(list(self.w[r]), axis=1) for r in lay], axis=0)[:height, :width]
        return A, B, W

    def synthesize(self, planes, height: int, width: int | None = None, seed: int = 0) -> np.ndarray:
        """Any stack of the source size enlarged to (height, width, C) by a seeded arrangement of the tiles."""
        width = height if width is None else width
        P = np.asarray(planes)
        squeeze = P.ndim == 2
        if squeeze:
            P = P[..., None]
        if P.shape[:2] != tuple(self.source_shape):
            raise InputError("planes", f"a stack of size {tuple(self.source_shape)}", f"{P.shape[:2]}")
        A, B, W = self.index_maps(height, width, seed)
        flat = P.reshape(-1, P.shape[-1]).astype(np.float32)
        out = flat[A] * (1 - W[..., None]) + flat[B] * W[..., None]
        return out[..., 0] if squeeze else out


def _wrap_tile(P, y0, x0, t, ov, method):
    """Index map of a (t, t) tile starting at (y0, x0) made toroidally seamless by min-error cuts."""
    H, W, _ = P.shape
    ys = (y0 + np.arange(t + ov)) % H
    xs = (x0 + np.arange(t + ov)) % W
    idx = ys[:, None] * W + xs[None, :]  # (t+ov, t+ov)
    flat = P.reshape(-1, P.shape[-1])
    # horizontal wrap: columns t..t+ov (continuation beyond the right edge) against 0..ov
    E = error_map(flat[idx[:, t:t + ov]], flat[idx[:, :ov]])  # (t+ov, ov)
    c = min_cut(E, method)
    left = idx[:, :ov].copy()
    for j in range(t + ov):
        left[j, :c[j]] = idx[j, t:t + c[j]]  # left of the cut: the continuation, so col t-1 -> col 0 matches
    idx[:, :ov] = left
    idx = idx[:, :t]
    # vertical wrap, the same on the transposed strips
    E = error_map(flat[idx[t:t + ov, :]], flat[idx[:ov, :]]).T  # (t, ov)
    c = min_cut(E, method)
    top = idx[:ov, :].copy()
    for i in range(t):
        top[:c[i], i] = idx[t:t + c[i], i]
    idx[:ov, :] = top
    return idx[:t, :t]


def _border_score(P, y0, x0, t):
    H, W, _ = P.shape
    ys = (y0 + np.arange(t)) % H
    xs = (x0 + np.arange(t)) % W
    top, bot = P[ys[0]][xs], P[ys[-1]][xs]
    lef, rig = P[ys][:, xs[0]], P[ys][:, xs[-1]]
    return float(error_map(top, bot).mean() + error_map(lef, rig).mean())


def make_tiles(planes, n_tiles: int = 4, *, tile_size: int | None = None, overlap: int | None = None,
               method: str = "dp", blend: float = 2.0, seed: int = 0, search_step: int | None = None) -> TileSet:
    """Cut ``n_tiles`` (1–10) mutually seamless tiles from a stack of planes (H, W, C).

    Parameters
    ----------
    planes : (H, W) or (H, W, C) stack that decides the cuts (e.g. parametric planes of a few views).
    n_tiles : number of tiles, 1 to 10.
    tile_size : tile edge in pixels (default 3/4 of the smaller source side).
    overlap : width of the stitching overlaps (default tile_size // 6, at least 2).
    method : 'dp' (exact) or 'oscillating' (fast suboptimal search) for every cut.
    blend : maximum half-width in pixels of the adaptive boundary blend (0: hard cuts).
    seed : seed of the patch positions.
    search_step : stride of the search for the template position (default tile_size // 8).
    """
    P = _normalise_stack(planes)
    H, W, _ = P.shape
    if not 1 <= int(n_tiles) <= 10:
        raise InputError("n_tiles", "1 to 10 tiles", str(n_tiles))
    t = int(tile_size or max(4, (3 * min(H, W)) // 4))
    ov = int(overlap or max(2, min(t // 6, max(1, (min(H, W) - t)))))
    if t + ov > min(H, W) + t // 2 or t < 4 or ov >= t // 2:
        raise InputError("tiling", f"a tile size ≥ 4 with overlap < tile/2 fitting a {H}x{W} source",
                         f"tile {t}, overlap {ov}")
    step = int(search_step or max(1, t // 8))
    rng = np.random.default_rng(seed)
    best = None
    # positions that need no wrap-around (sources need not be periodic); wrap only when unavoidable
    ry = range(0, H - (t + ov) + 1, step) if H >= t + ov else range(0, H, step)
    rx = range(0, W - (t + ov) + 1, step) if W >= t + ov else range(0, W, step)
    for y0 in ry:
        for x0 in rx:
            s = _border_score(P, y0, x0, t + ov)
            if best is None or s < best[0]:
                best = (s, y0, x0)
    template = _wrap_tile(P, best[1], best[2], t, ov, method)
    flat = P.reshape(-1, P.shape[-1])
    A = [template]
    B = [template]
    Wt = [np.zeros((t, t), np.float32)]
    m = ov  # keep the template border of width ov
    p = t - 2 * m
    for k in range(1, int(n_tiles)):
        if p < 2 * ov + 2:
            A.append(template); B.append(template); Wt.append(np.zeros((t, t), np.float32))
            continue
        y0 = int(rng.integers(0, H - p + 1)) if H >= p else int(rng.integers(0, H))
        x0 = int(rng.integers(0, W - p + 1)) if W >= p else int(rng.integers(0, W))
        ys = (y0 + np.arange(p)) % H
        xs = (x0 + np.arange(p)) % W
        patch = ys[:, None] * W + xs[None, :]
        inner = template[m:m + p, m:m + p]
        E = error_map(flat[patch], flat[inner])  # (p, p)
        mask = np.ones((p, p), bool)
        edge = np.zeros((p, p), np.float64)
        # left and right bands: vertical cuts; top and bottom: horizontal cuts
        cl = min_cut(E[:, :ov], method)
        cr = min_cut(E[:, p - ov:][:, ::-1], method)
        ct = min_cut(E[:ov, :].T, method)
        cb = min_cut(E[p - ov:, :][::-1].T, method)
        cols = np.arange(p)
        for j in range(p):
            mask[j, :cl[j]] = False
            mask[j, p - cr[j]:] = False
            mask[:ct[j], j] = False
            mask[p - cb[j]:, j] = False
        for j in range(p):
            edge[j, cl[j]] = E[j, cl[j]]
            edge[j, p - 1 - cr[j]] = E[j, p - 1 - cr[j]]
            edge[ct[j], j] = max(edge[ct[j], j], E[ct[j], j])
            edge[p - 1 - cb[j], j] = max(edge[p - 1 - cb[j], j], E[p - 1 - cb[j], j])
        wgt = mask.astype(np.float64)
        if blend > 0:
            # adaptive boundary blending: blur the mask with a width that grows with the local cut error
            e = edge[edge > 0]
            scale = np.median(e) if e.size else 1.0
            soft = np.zeros_like(wgt)
            norm = np.zeros_like(wgt)
            for r in range(1, int(np.ceil(blend)) + 1):
                soft += uniform_filter(wgt, size=2 * r + 1, mode="nearest")
                norm += 1
            soft /= norm
            local = uniform_filter(edge, size=2 * int(np.ceil(blend)) + 1, mode="constant")
            local_w = np.clip(local / (scale * 1e-9 + scale) if scale > 0 else 0, 0, 1)
            wgt = wgt * (1 - local_w) + soft * local_w
            # never blend across the template border
            wgt[0, :] = np.minimum(wgt[0, :], mask[0, :])
            wgt[-1, :] = np.minimum(wgt[-1, :], mask[-1, :])
            wgt[:, 0] = np.minimum(wgt[:, 0], mask[:, 0])
            wgt[:, -1] = np.minimum(wgt[:, -1], mask[:, -1])
        a = template.copy()
        b = template.copy()
        b[m:m + p, m:m + p] = patch
        w = np.zeros((t, t), np.float32)
        w[m:m + p, m:m + p] = wgt
        A.append(a); B.append(b); Wt.append(w)
    return TileSet((H, W), np.stack(A), np.stack(B), np.stack(Wt).astype(np.float32))


def tile_planes(planes, out_height: int, out_width: int | None = None, *, n_tiles: int = 4, seed: int = 0,
                **kw) -> np.ndarray:
    """One call: cut tiles from ``planes`` and synthesise an output of any size from them."""
    ts = make_tiles(planes, n_tiles, seed=seed, **kw)
    return ts.synthesize(planes, out_height, out_width, seed=seed)
