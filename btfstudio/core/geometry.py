"""Direction geometry: conventions, samplings, local frames, hemisphere triangulation, interpolation.

Conventions (design.md)
-----------------------
* θ is the polar angle from the sample normal (0 = head-on), φ the azimuth counter-clockwise from
  the sample's +x axis seen from above. Degrees in files, UI and CLI; radians inside numerics.
  Unit vector: (sin θ cos φ, sin θ sin φ, cos θ).
* Sample frame: +x = increasing image column, +y = decreasing image row (up), +z = out of the sample.

Functions whose names end in ``_deg`` take or return degrees; all others work in radians.

Interpolation policy beyond the sampled cap
-------------------------------------------
A :class:`HemisphereTriangulation` covers the convex hull of the sample directions in the azimuthal
equidistant projection (polar radius = θ). Inside that cap the weights are the barycentric coordinates
of the projected point: exact at the samples, non-negative, summing to one and continuous.
A direction outside the cap (θ beyond the outermost ring, 75° for bonn81, or between two ring vertices
outside the polygon, or below the horizon) is *clamped radially*: it keeps its azimuth and is moved
towards the pole onto the cap boundary, so it takes the weights of the boundary point with the same
azimuth (a blend of at most two outer-ring samples). Nothing is extrapolated, so weights stay in
[0, 1]; :meth:`HemisphereTriangulation.weights` reports which queries were clamped. The thesis
(sec. 8.2.5) observes that interpolation past θ = 75° darkens renderings; clamping is the
conservative choice, and callers that want extrapolation must do it explicitly.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial import Delaunay

from .errors import InputError

__all__ = [
    "sph_to_vec", "vec_to_sph", "sph_to_vec_deg", "vec_to_sph_deg", "angular_distance",
    "Sampling", "bonn81", "sparse", "sampling", "SAMPLINGS",
    "triangle_frames", "local_angles", "tangent_frames", "frame_angles", "HemisphereTriangulation",
    "pair_weights",
]


# --------------------------------------------------------------------------- directions

def sph_to_vec(theta, phi) -> np.ndarray:
    """Unit vectors (..., 3) from polar angle ``theta`` and azimuth ``phi`` in radians."""
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def vec_to_sph(v) -> tuple[np.ndarray, np.ndarray]:
    """(θ, φ) in radians of vectors (..., 3); vectors need not be unit length.

    θ ∈ [0, π] uses atan2 (accurate near the pole and the horizon); φ ∈ [0, 2π), and 0 at the pole.
    """
    v = np.asarray(v, dtype=np.float64)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    rxy = np.hypot(x, y)
    theta = np.arctan2(rxy, z)
    phi = np.mod(np.arctan2(y, x), 2 * np.pi)
    phi = np.where(rxy == 0, 0.0, phi)
    return theta, phi


def sph_to_vec_deg(theta_deg, phi_deg) -> np.ndarray:
    return sph_to_vec(np.radians(theta_deg), np.radians(phi_deg))


def vec_to_sph_deg(v) -> tuple[np.ndarray, np.ndarray]:
    t, p = vec_to_sph(v)
    return np.degrees(t), np.degrees(p)


def angular_distance(a, b) -> np.ndarray:
    """Angle in radians between direction arrays ``a`` and ``b`` (..., 3), via atan2."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


# --------------------------------------------------------------------------- samplings

@dataclass(frozen=True)
class Sampling:
    """An ordered set of directions on the hemisphere, in degrees."""

    name: str
    theta_deg: np.ndarray
    phi_deg: np.ndarray
    rings: tuple = field(default=(), compare=False)

    def __post_init__(self):
        t = np.asarray(self.theta_deg, dtype=np.float64).reshape(-1)
        p = np.asarray(self.phi_deg, dtype=np.float64).reshape(-1)
        if t.shape != p.shape:
            raise InputError(f"sampling {self.name!r}", "equal numbers of θ and φ", f"{t.size} and {p.size}")
        object.__setattr__(self, "theta_deg", t)
        object.__setattr__(self, "phi_deg", p)

    def __len__(self) -> int:
        return int(self.theta_deg.size)

    @property
    def angles_deg(self) -> np.ndarray:
        """(N, 2) array of (θ, φ) in degrees."""
        return np.stack([self.theta_deg, self.phi_deg], axis=1)

    @cached_property
    def vectors(self) -> np.ndarray:
        return sph_to_vec_deg(self.theta_deg, self.phi_deg)

    def nearest(self, theta_deg, phi_deg) -> np.ndarray:
        """Index of the nearest sample direction for each query direction (degrees)."""
        q = sph_to_vec_deg(theta_deg, phi_deg)
        return np.argmax(q @ self.vectors.T, axis=-1)

    def index_of(self, theta_deg: float, phi_deg: float, tol_deg: float = 1e-6) -> int:
        i = int(self.nearest(theta_deg, phi_deg))
        d = np.degrees(angular_distance(self.vectors[i], sph_to_vec_deg(theta_deg, phi_deg)))
        if d > tol_deg:
            raise InputError(f"sampling {self.name!r}", f"a direction of the sampling",
                             f"θ={theta_deg}, φ={phi_deg} ({d:.3g}° from the nearest)")
        return i

    @classmethod
    def from_angles(cls, name: str, angles_deg) -> "Sampling":
        a = np.asarray(angles_deg, dtype=np.float64).reshape(-1, 2)
        return cls(name, a[:, 0], a[:, 1])

    @classmethod
    def from_rings(cls, name: str, rings) -> "Sampling":
        """Rings given as [(θ_deg, n_azimuths), ...]; azimuths evenly spaced from φ = 0."""
        t, p = [], []
        for theta, n in rings:
            for k in range(int(n)):
                t.append(float(theta))
                p.append(360.0 * k / int(n))
        return cls(name, np.array(t), np.array(p), rings=tuple((float(a), int(b)) for a, b in rings))


BONN81_RINGS = ((0, 1), (15, 6), (30, 12), (45, 18), (60, 20), (75, 24))
SPARSE_RINGS = ((0, 1), (30, 6), (60, 8))
MEDIUM_RINGS = ((0, 1), (20, 6), (40, 10), (60, 12), (75, 12))


def bonn81() -> Sampling:
    """The Bonn 81-direction sampling: θ ∈ {0,15,30,45,60,75} with {1,6,12,18,20,24} azimuths."""
    return Sampling.from_rings("bonn81", BONN81_RINGS)


def sparse() -> Sampling:
    """A 15-direction sampling for quick demos and tests: θ ∈ {0,30,60} with {1,6,8} azimuths."""
    return Sampling.from_rings("sparse", SPARSE_RINGS)


def medium() -> Sampling:
    """A 41-direction sampling: θ ∈ {0,20,40,60,75} with {1,6,10,12,12} azimuths."""
    return Sampling.from_rings("medium", MEDIUM_RINGS)


SAMPLINGS = {"bonn81": bonn81, "sparse": sparse, "medium": medium}


def sampling(name: str) -> Sampling:
    """A named sampling (``bonn81``, ``sparse``, ``medium``) or ``rings:θ/n,θ/n,...``."""
    if name in SAMPLINGS:
        return SAMPLINGS[name]()
    if name.startswith("rings:"):
        try:
            rings = [tuple(float(x) for x in item.split("/")) for item in name[6:].split(",") if item]
            return Sampling.from_rings(name, [(t, int(n)) for t, n in rings])
        except ValueError:
            pass
    raise InputError("direction sampling", f"one of {sorted(SAMPLINGS)} or 'rings:θ/n,...'", repr(name))


# --------------------------------------------------------------------------- local frames (thesis 4.1)

def triangle_frames(v1, v2, v3, t1, t2, t3):
    """Local texture frames of triangles (thesis eqs 4.1, 4.6–4.9).

    Parameters
    ----------
    v1, v2, v3 : (..., 3) world positions of the vertices.
    t1, t2, t3 : (..., 2) texture coordinates (u, v) of the vertices, v increasing upwards.

    Returns
    -------
    n, x, y : (..., 3) unit normal (eq. 4.1, (v1−v2)×(v3−v2)), the unit texture x axis (direction of
        increasing u, made orthogonal to n) and y = n × x. Degenerate triangles or texture
        mappings give a zero frame.
    """
    v1, v2, v3 = (np.asarray(a, dtype=np.float64) for a in (v1, v2, v3))
    t1, t2, t3 = (np.asarray(a, dtype=np.float64) for a in (t1, t2, t3))
    n = np.cross(v1 - v2, v3 - v2)
    n = _normalise(n)
    e1, e2 = v2 - v1, v3 - v1
    du1, dv1 = t2[..., 0] - t1[..., 0], t2[..., 1] - t1[..., 1]
    du2, dv2 = t3[..., 0] - t1[..., 0], t3[..., 1] - t1[..., 1]
    det = du1 * dv2 - du2 * dv1
    with np.errstate(divide="ignore", invalid="ignore"):
        # dP/du: the 3D image of the texture vector (1, 0) (eq. 4.8), solved analytically.
        tx = (dv2[..., None] * e1 - dv1[..., None] * e2) / det[..., None]
    tx = np.where(np.isfinite(tx), tx, 0.0)
    x = _normalise(tx - np.sum(tx * n, axis=-1, keepdims=True) * n)
    y = np.cross(n, x)
    return n, x, y


def local_angles(v1, v2, v3, t1, t2, t3, light_pos, camera_pos, *, directional_light: bool = False):
    """(θi, φi, θv, φv) in radians of the light and the camera in each triangle's texture frame.

    The vectors point from the triangle centre (eq. 4.2) to the light and camera positions (eq. 4.3);
    with ``directional_light`` the light is a direction. Angles use atan2 on the frame components,
    not chains of arccos (eqs 4.4, 4.10), so they stay accurate near the pole and for φ > 180°.
    """
    n, x, y = triangle_frames(v1, v2, v3, t1, t2, t3)
    centre = (np.asarray(v1, float) + np.asarray(v2, float) + np.asarray(v3, float)) / 3.0
    light_pos = np.asarray(light_pos, dtype=np.float64)
    camera_pos = np.asarray(camera_pos, dtype=np.float64)
    i = light_pos if directional_light else light_pos - centre
    v = camera_pos - centre
    return frame_angles(i, n, x, y) + frame_angles(v, n, x, y)


def tangent_frames(normal, tangent, handedness=1.0):
    """Per-point texture frames from interpolated vertex normals and tangents (per fragment, not per polygon).

    Parameters
    ----------
    normal : (..., 3) surface normals (need not be unit length).
    tangent : (..., 3) directions of increasing texture u (need not be unit or orthogonal to the normal).
    handedness : (...) +1 or -1: the sign of the bitangent, so that y follows increasing texture v
        also on mirrored mappings.

    Returns
    -------
    n, x, y : (..., 3) the unit normal, the tangent made orthogonal to it (Gram–Schmidt) and
        y = handedness · (n × x). Degenerate inputs give zero vectors.
    """
    n = _normalise(np.asarray(normal, dtype=np.float64))
    t = np.asarray(tangent, dtype=np.float64)
    x = _normalise(t - np.sum(t * n, axis=-1, keepdims=True) * n)
    y = np.asarray(handedness, dtype=np.float64)[..., None] * np.cross(n, x)
    return n, x, y


def frame_angles(direction, n, x, y):
    """(θ, φ) in radians of world directions (..., 3) in the frames (n, x, y) (eqs 4.4, 4.10 by atan2)."""
    d = np.broadcast_to(np.asarray(direction, dtype=np.float64), np.broadcast_shapes(np.shape(direction), np.shape(n)))
    loc = np.stack([np.sum(d * x, -1), np.sum(d * y, -1), np.sum(d * n, -1)], axis=-1)
    return vec_to_sph(loc)


def _normalise(v):
    nrm = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = v / nrm
    return np.where(nrm > 0, u, 0.0)


# --------------------------------------------------------------------------- triangulation (thesis 4.2)

def _project(theta, phi):
    """Azimuthal equidistant projection of the hemisphere: polar radius θ (radians)."""
    return np.stack([theta * np.cos(phi), theta * np.sin(phi)], axis=-1)


class HemisphereTriangulation:
    """Triangulation of a set of sample directions on the hemisphere, with barycentric weights.

    The directions are projected with the azimuthal equidistant map (radius = θ), which keeps the
    azimuthal periodicity and makes the pole an ordinary interior point, and triangulated by Delaunay.
    Weights are the planar barycentric coordinates in that map (the area ratios of eq. 4.11).
    """

    def __init__(self, directions):
        d = np.asarray(directions, dtype=np.float64)
        if isinstance(directions, Sampling):
            d = directions.vectors
        if d.ndim != 2 or d.shape[1] != 3 or len(d) < 3:
            raise InputError("sample directions", "at least 3 direction vectors (N, 3)", f"shape {d.shape}")
        self.directions = _normalise(d)
        th, ph = vec_to_sph(self.directions)
        if np.any(th > np.pi / 2 + 1e-9):
            raise InputError("sample directions", "directions on the upper hemisphere (θ ≤ 90°)",
                             f"θ up to {np.degrees(th.max()):.3g}°")
        self.points = _project(th, ph)
        try:
            self._tri = Delaunay(self.points)
        except Exception as exc:  # QhullError for collinear sets
            raise InputError("sample directions", "directions that span an area of the hemisphere",
                             f"a degenerate set ({exc.__class__.__name__})") from exc
        self.simplices = self._tri.simplices
        self.theta_max = float(th.max())

    def __len__(self):
        return len(self.directions)

    def _barycentric(self, p, simplex):
        T = self._tri.transform[simplex]
        b = np.einsum("nij,nj->ni", T[:, :2], p - T[:, 2])
        return np.concatenate([b, 1 - b.sum(axis=1, keepdims=True)], axis=1)

    def weights(self, query, *, return_clamped: bool = False):
        """Barycentric weights of query directions.

        Parameters
        ----------
        query : (..., 3) direction vectors (need not be unit length).

        Returns
        -------
        idx : (..., 3) int indices into the sample directions.
        w : (..., 3) float64 weights, non-negative, summing to 1. At a sample direction the weight of
            that sample is exactly 1.
        clamped : (...) bool, only with ``return_clamped``: the query lay outside the sampled cap and
            was clamped radially onto its boundary (see the module docstring).
        """
        q = np.asarray(query, dtype=np.float64)
        shape = q.shape[:-1]
        q = q.reshape(-1, 3)
        th, ph = vec_to_sph(q)
        p = _project(np.minimum(th, np.pi / 2), ph)
        s = self._tri.find_simplex(p)
        clamped = s < 0
        if np.any(clamped):
            p[clamped] = self._clamp(p[clamped])
            s[clamped] = self._tri.find_simplex(p[clamped], tol=1e-9)
            bad = s < 0
            if np.any(bad):  # numerical corner case: fall back to the nearest triangle
                s[bad] = self._nearest_simplex(p[bad])
        b = self._barycentric(p, s)
        b = np.clip(b, 0.0, None)
        b /= b.sum(axis=1, keepdims=True)
        idx = self.simplices[s].copy()
        # exact at the samples
        dist = np.linalg.norm(self.points[idx] - p[:, None, :], axis=2)
        hit = dist < 1e-12
        rows = np.any(hit, axis=1)
        if np.any(rows):
            b[rows] = np.where(hit[rows], 1.0, 0.0)
            b[rows] /= b[rows].sum(axis=1, keepdims=True)
        idx = idx.reshape(shape + (3,))
        b = b.reshape(shape + (3,))
        if return_clamped:
            return idx, b, clamped.reshape(shape)
        return idx, b

    def weights_deg(self, theta_deg, phi_deg, **kw):
        return self.weights(sph_to_vec_deg(theta_deg, phi_deg), **kw)

    def dense_weights(self, query) -> np.ndarray:
        """(..., N) weight of every sample for each query direction."""
        idx, w = self.weights(query)
        out = np.zeros(idx.shape[:-1] + (len(self),))
        flat = out.reshape(-1, len(self))
        ii = idx.reshape(-1, 3)
        ww = w.reshape(-1, 3)
        for k in range(3):
            np.add.at(flat, (np.arange(len(flat)), ii[:, k]), ww[:, k])
        return out

    def _clamp(self, p):
        """Move points radially towards the pole until they lie in the triangulated cap (bisection)."""
        lo = np.zeros(len(p))
        hi = np.ones(len(p))
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            inside = self._tri.find_simplex(p * mid[:, None]) >= 0
            lo = np.where(inside, mid, lo)
            hi = np.where(inside, hi, mid)
        return p * lo[:, None]

    def _nearest_simplex(self, p):
        centres = self.points[self.simplices].mean(axis=1)
        return np.argmin(np.linalg.norm(centres[None] - p[:, None], axis=2), axis=1)


def pair_weights(view_tri: HemisphereTriangulation, light_tri: HemisphereTriangulation, view_dir, light_dir):
    """The nine image weights of a (view, light) pair (thesis eq. 4.14: w_{i,v} = w_i w_v).

    Returns
    -------
    view_idx, light_idx : (..., 9) int; weight : (..., 9) float, summing to 1.
    """
    vi, vw = view_tri.weights(view_dir)
    li, lw = light_tri.weights(light_dir)
    shape = vi.shape[:-1]
    view_idx = np.repeat(vi, 3, axis=-1)
    light_idx = np.tile(li, (1,) * len(shape) + (3,))
    w = (vw[..., :, None] * lw[..., None, :]).reshape(shape + (9,))
    return view_idx, light_idx, w
