"""Precomputed direction lookup: barycentric weights of any direction without a search (thesis 4.2, 7.5.2).

:func:`btfstudio.core.geometry.pair_weights` triangulates the sample directions in the azimuthal
equidistant projection p = θ (cos φ, sin φ) and takes the planar barycentric coordinates of p; outside
the sampled cap a direction is clamped radially onto its boundary. Inside one triangle the weights are
*affine* in p, so a fragment needs only the triangle's affine map, not the triangle's vertices.

The lookup is a 2-D table over the square [−π/2, π/2]² of the projection (``size`` × ``size`` texels;
texture ``lut0`` and ``lut1``, RGBA32UI). Each texel holds the *cell* that contains its centre:

* a triangle: ``lut0`` = the 2 × 2 matrix A, ``lut1`` = (c, packed vertex indices, cell id), with
  weights (w0, w1) = A p + c, w2 = 1 − w0 − w1;
* a boundary *wedge* (outside the cap): ``lut0`` = the ends a, b of the boundary edge the radial clamp
  lands on; the weights are (1 − t, t) with a + t (b − a) on the ray through p.

Two fetches give the weights. A fragment whose p lies in another cell than its texel's centre (within
a texel of a cell boundary) walks to the neighbour across the edge with the most negative weight
(``cells`` table: the same two texels per cell plus the neighbours), which makes the weights exact
(to float32) everywhere: no per-fragment search, and at most a step or two near cell boundaries.
:meth:`DirectionLookup.weights` is the same arithmetic in numpy (the CPU emulation tested against
``pair_weights``); ``shaders/dirlut.glsl`` is the GPU side.

Vertex indices are packed in 10 bits each (at most 1024 directions); the cell id of the final cell is
returned too, so per-(view, light-cell) tables (PLM mappings, MRF cluster index) need one fetch per view.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import InputError
from ..core.geometry import HemisphereTriangulation, vec_to_sph

__all__ = ["DirectionLookup", "MAX_WALK", "project"]

MAX_WALK = 6
WEDGE = np.uint32(0x80000000)
NONE = np.uint32(0xFFFFFFFF)
EPS_TRI = 1e-5
EPS_SIDE = 1e-6


def project(d) -> np.ndarray:
    """The projection p = min(θ, π/2) (cos φ, sin φ) of directions (..., 3) (as the shader computes it)."""
    d = np.asarray(d, np.float64)
    th, ph = vec_to_sph(d)
    th = np.minimum(th, np.pi / 2)
    return np.stack([th * np.cos(ph), th * np.sin(ph)], -1)


def _f2u(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, np.float32)).view(np.uint32)


class DirectionLookup:
    """The lookup tables of one set of sample directions.

    Parameters
    ----------
    triangulation : :class:`~btfstudio.core.geometry.HemisphereTriangulation` (or (N, 3) directions).
    size : texels per side of the table (512: a texel is 0.35° of the projection).
    """

    def __init__(self, triangulation, size: int = 512):
        tri = triangulation if isinstance(triangulation, HemisphereTriangulation) else HemisphereTriangulation(triangulation)
        if len(tri) > 1024:
            raise InputError("sample directions", "at most 1024 directions for the GL lookup", f"{len(tri)}")
        D = tri._tri
        pts = tri.points
        ring = 1e-6 * np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], 1)
        if np.any(D.find_simplex(np.concatenate([np.zeros((1, 2)), ring])) < 0):
            raise InputError("sample directions", "a sampled cap that contains the normal (θ = 0) strictly inside",
                             "directions that leave the pole outside or on the edge of their triangulation")
        self.triangulation = tri
        self.size = int(size)
        simp = D.simplices.astype(np.int64)
        nt = len(simp)
        # boundary edges, oriented counter-clockwise (the interior on the left)
        hull = np.asarray(D.convex_hull, np.int64)
        a, b = pts[hull[:, 0]], pts[hull[:, 1]]
        flip = (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) < 0
        hull[flip] = hull[flip][:, ::-1]
        order = np.argsort(np.arctan2(*(0.5 * (pts[hull[:, 0]] + pts[hull[:, 1]]))[:, ::-1].T))
        hull = hull[order]
        nb_ = len(hull)
        start = {int(e[0]): k for k, e in enumerate(hull)}
        end = {int(e[1]): k for k, e in enumerate(hull)}
        edge_id = {(int(e[0]), int(e[1])): k for k, e in enumerate(hull)}
        n_cells = nt + nb_
        self.n_triangles, self.n_wedges, self.n_cells = nt, nb_, n_cells
        # cell vertices (wedges: (a, b, a))
        cell_idx = np.zeros((n_cells, 3), np.int64)
        cell_idx[:nt] = simp
        cell_idx[nt:] = np.stack([hull[:, 0], hull[:, 1], hull[:, 0]], 1)
        self.cell_vertices = cell_idx
        # texel A and B of every cell, neighbours
        A = np.zeros((n_cells, 4), np.float64)
        C = np.zeros((n_cells, 2), np.float64)
        nbr = np.full((n_cells, 4), NONE, np.uint32)
        T = D.transform  # (nt, 3, 2): T[:, :2] matrix, T[:, 2] the offset vertex
        A[:nt] = T[:, :2].reshape(nt, 4)
        C[:nt] = -np.einsum("nij,nj->ni", T[:, :2], T[:, 2])
        inward = np.zeros(nb_, np.int64)
        for s in range(nt):
            for k in range(3):
                o = D.neighbors[s, k]
                if o >= 0:
                    nbr[s, k] = o
                else:
                    e = [int(v) for j, v in enumerate(simp[s]) if j != k]
                    key = (e[0], e[1]) if (e[0], e[1]) in edge_id else (e[1], e[0])
                    w = edge_id[key]
                    nbr[s, k] = nt + w
                    inward[w] = s
        for w, (ia, ib) in enumerate(hull):
            A[nt + w] = [pts[ia, 0], pts[ia, 1], pts[ib, 0], pts[ib, 1]]
            nbr[nt + w, 0] = nt + end[int(ia)]     # the edge ending at a: before this one
            nbr[nt + w, 1] = nt + start[int(ib)]   # the edge starting at b: after this one
            nbr[nt + w, 2] = inward[w]
        packed = (cell_idx[:, 0] | (cell_idx[:, 1] << 10) | (cell_idx[:, 2] << 20)).astype(np.uint32)
        info = np.arange(n_cells, dtype=np.uint32)
        info[nt:] |= WEDGE
        self.cells_a = _f2u(A)                                   # (n_cells, 4) uint32 (float bits)
        self.cells_b = np.stack([_f2u(C[:, 0]), _f2u(C[:, 1]), packed, info], 1)
        self.cells_n = nbr
        self._A, self._C = A.astype(np.float32), C.astype(np.float32)
        # the table: the cell containing each texel centre
        h = np.pi / self.size
        c = -np.pi / 2 + (np.arange(self.size) + 0.5) * h
        X, Y = np.meshgrid(c, c)  # row = y index
        P = np.stack([X.ravel(), Y.ravel()], 1)
        cell = D.find_simplex(P).astype(np.int64)
        out = cell < 0
        if out.any():
            q = P[out]
            pa, pb = pts[hull[:, 0]], pts[hull[:, 1]]
            # the boundary edge whose angular sector holds the ray through q
            ca = q[:, None, 0] * pa[None, :, 1] - q[:, None, 1] * pa[None, :, 0]   # cross(q, a)
            cb = q[:, None, 0] * pb[None, :, 1] - q[:, None, 1] * pb[None, :, 0]   # cross(q, b)
            inside = (ca <= 1e-12) & (cb >= -1e-12)
            cell[out] = nt + np.argmax(inside, axis=1)
        self.table = cell.reshape(self.size, self.size)

    # ------------------------------------------------------------------ GPU data
    def textures(self, ctx) -> dict:
        """moderngl textures: ``lut0``, ``lut1`` (size², RGBA32UI) and ``cells`` (3 × n_cells, RGBA32UI)."""
        import moderngl
        t = self.table
        lut0 = np.ascontiguousarray(self.cells_a[t])
        lut1 = np.ascontiguousarray(self.cells_b[t])
        cells = np.ascontiguousarray(np.stack([self.cells_a, self.cells_b, self.cells_n], 1))  # (n, 3, 4)
        out = {"lut0": ctx.texture((self.size, self.size), 4, lut0.tobytes(), dtype="u4"),
               "lut1": ctx.texture((self.size, self.size), 4, lut1.tobytes(), dtype="u4"),
               "cells": ctx.texture((3, self.n_cells), 4, cells.tobytes(), dtype="u4")}
        for tex in out.values():
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        return out

    # ------------------------------------------------------------------ CPU emulation
    def weights(self, directions, *, return_cells: bool = False, return_steps: bool = False):
        """The shader's arithmetic in numpy: (idx (..., 3), w (..., 3)) for directions (..., 3)."""
        d = np.asarray(directions, np.float64)
        shape = d.shape[:-1]
        p = project(d.reshape(-1, 3)).astype(np.float32).astype(np.float64)
        n = len(p)
        ij = np.clip(np.floor((p / np.pi + 0.5) * self.size).astype(np.int64), 0, self.size - 1)
        cell = self.table[ij[:, 1], ij[:, 0]].copy()
        w = np.zeros((n, 3))
        steps = np.zeros(n, np.int64)
        active = np.ones(n, bool)
        nt = self.n_triangles
        for it in range(MAX_WALK + 1):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            c = cell[idx]
            pp = p[idx]
            nxt = np.full(idx.size, -1, np.int64)
            tri = c < nt
            if tri.any():
                A, C = self._A[c[tri]].astype(np.float64), self._C[c[tri]].astype(np.float64)
                q = pp[tri]
                w0 = A[:, 0] * q[:, 0] + A[:, 1] * q[:, 1] + C[:, 0]
                w1 = A[:, 2] * q[:, 0] + A[:, 3] * q[:, 1] + C[:, 1]
                ww = np.stack([w0, w1, 1 - w0 - w1], 1)
                w[idx[tri]] = ww
                m = ww.min(1)
                k = np.argmin(ww, 1)
                go = m < -EPS_TRI
                nn = self.cells_n[c[tri], k].astype(np.int64)
                nxt[np.flatnonzero(tri)[go]] = nn[go]
            wed = ~tri
            if wed.any():
                A = self._A[c[wed]].astype(np.float64)
                q = pp[wed]
                pa, pb = A[:, 0:2], A[:, 2:4]
                side = (pb[:, 0] - pa[:, 0]) * (q[:, 1] - pa[:, 1]) - (pb[:, 1] - pa[:, 1]) * (q[:, 0] - pa[:, 0])
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = (pa[:, 0] * q[:, 1] - pa[:, 1] * q[:, 0]) / ((pa[:, 0] - pb[:, 0]) * q[:, 1] - (pa[:, 1] - pb[:, 1]) * q[:, 0])
                which = np.where(side > EPS_SIDE, 2, np.where(t < -EPS_SIDE, 0, np.where(t > 1 + EPS_SIDE, 1, -1)))
                nn = np.where(which >= 0, self.cells_n[c[wed], np.maximum(which, 0)].astype(np.int64), -1)
                nxt[np.flatnonzero(wed)] = nn
                t = np.clip(np.nan_to_num(t), 0, 1)
                w[idx[wed]] = np.stack([1 - t, t, np.zeros_like(t)], 1)
            move = (nxt >= 0) & (it < MAX_WALK)
            cell[idx[move]] = nxt[move]
            steps[idx[move]] += 1
            active[idx[~move]] = False
        w = np.maximum(w, 0)
        w /= w.sum(1, keepdims=True)
        one = w > 1 - 1e-5
        rows = one.any(1)
        w[rows] = one[rows].astype(np.float64)
        idx = self.cell_vertices[cell]
        out = [idx.reshape(shape + (3,)), w.reshape(shape + (3,))]
        if return_cells:
            out.append(cell.reshape(shape))
        if return_steps:
            out.append(steps.reshape(shape))
        return tuple(out)
