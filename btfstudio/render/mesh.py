"""Meshes for the scene viewport: procedural shapes and files (OBJ, PLY, glTF through trimesh).

Every mesh carries what the BTF needs per vertex (thesis 4.1, 4.3.1):

* positions in millimetres (a file's units are taken as millimetres unless ``unit_mm`` says otherwise);
* unit normals;
* texture coordinates **in millimetres of the sample** (u along the surface's first direction, v along
  the second), so that a material whose sample is ``sample_mm`` wide appears at its true scale;
* tangent frames: the direction of increasing u, orthogonal to the normal, and a handedness sign
  (+1 when n × t points along increasing v). The fragment shader rebuilds the per-fragment frame from
  the interpolated normal and tangent exactly as :func:`btfstudio.core.geometry.tangent_frames` does.

The procedural shapes are the plane, the sphere, the cylinder, the torus and an armrest: a rounded,
tapering profile swept along a curved spine whose curvature changes along its length, like the car
armrest of the thesis's figures 7.13–7.16.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import InputError

__all__ = ["Mesh", "plane", "sphere", "cylinder", "torus", "armrest", "load_mesh", "make_mesh", "SHAPES",
           "vertex_tangents", "vertex_normals", "box_uvs", "coarser"]


@dataclass
class Mesh:
    """A triangle mesh with per-vertex normals, tangents (xyz + handedness) and UVs in millimetres."""

    positions: np.ndarray   # (N, 3) float32, mm
    normals: np.ndarray     # (N, 3) float32, unit
    tangents: np.ndarray    # (N, 4) float32: unit tangent (increasing u) and handedness ±1
    uvs: np.ndarray         # (N, 2) float32, mm of the sample
    faces: np.ndarray       # (M, 3) uint32, counter-clockwise seen from outside
    name: str = "mesh"
    source: dict = field(default_factory=dict)  # how it was made (for scene files)

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, np.float32)
        self.normals = np.ascontiguousarray(self.normals, np.float32)
        self.tangents = np.ascontiguousarray(self.tangents, np.float32)
        self.uvs = np.ascontiguousarray(self.uvs, np.float32)
        self.faces = np.ascontiguousarray(self.faces, np.uint32)
        validate(self.positions, self.faces, self.name)

    @property
    def n_vertices(self) -> int:
        return int(len(self.positions))

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))

    def bounds(self) -> np.ndarray:
        """(2, 3) minimum and maximum corner."""
        return np.stack([self.positions.min(0), self.positions.max(0)])

    def radius(self) -> float:
        """Radius of the bounding sphere about the bounding-box centre."""
        b = self.bounds()
        c = b.mean(0)
        return float(np.sqrt(((self.positions - c) ** 2).sum(1).max()))

    def interleaved(self) -> np.ndarray:
        """(N, 12) float32 rows (position, normal, tangent, uv) for one vertex buffer."""
        return np.ascontiguousarray(np.concatenate([self.positions, self.normals, self.tangents, self.uvs], 1))


def validate(positions, faces, name) -> None:
    """Raise :class:`InputError` naming ``name`` for a mesh without faces or with non-finite vertices."""
    positions = np.asarray(positions)
    faces = np.asarray(faces)
    if faces.size == 0:
        raise InputError(name, "a mesh with triangular faces", f"no faces ({len(positions)} vertices)")
    if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
        raise InputError(name, "a mesh with vertices (N, 3)", f"vertex array of shape {positions.shape}")
    bad = ~np.isfinite(positions).all(axis=1)
    if bad.any():
        raise InputError(name, "finite vertex coordinates",
                         f"{int(bad.sum())} of {len(positions)} vertices with NaN or infinite coordinates "
                         f"(first at index {int(np.flatnonzero(bad)[0])})")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(name, "a mesh with triangular faces", f"faces of shape {faces.shape}")
    if faces.max() >= len(positions):
        raise InputError(name, f"face indices below the vertex count {len(positions)}", f"index {int(faces.max())}")


# --------------------------------------------------------------------------- frames

def _normalise(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = v / n
    return np.where(n > 1e-20, u, 0.0)


def vertex_normals(positions, faces) -> np.ndarray:
    """Area-weighted vertex normals."""
    p = np.asarray(positions, np.float64)
    f = np.asarray(faces, np.int64)
    fn = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    n = np.zeros_like(p)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return _normalise(n)


def vertex_tangents(positions, normals, uvs, faces) -> np.ndarray:
    """Per-vertex tangents (N, 4): dP/du accumulated over the faces (area weighted, thesis eq. 4.8),
    made orthogonal to the vertex normal, with the handedness of dP/dv against n × t."""
    p = np.asarray(positions, np.float64)
    n = np.asarray(normals, np.float64)
    t = np.asarray(uvs, np.float64)
    f = np.asarray(faces, np.int64)
    e1, e2 = p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]
    d1, d2 = t[f[:, 1]] - t[f[:, 0]], t[f[:, 2]] - t[f[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)[:, None]
    # dP/du and dP/dv of each face (the sign of det carries the mapping's orientation)
    du = (d2[:, 1:2] * e1 - d1[:, 1:2] * e2) * inv
    dv = (d1[:, 0:1] * e2 - d2[:, 0:1] * e1) * inv
    du = _normalise(du) * area
    dv = _normalise(dv) * area
    T = np.zeros_like(p)
    B = np.zeros_like(p)
    for k in range(3):
        np.add.at(T, f[:, k], du)
        np.add.at(B, f[:, k], dv)
    T = _normalise(T - np.sum(T * n, 1, keepdims=True) * n)
    # vertices whose faces give no tangent (degenerate UVs): any vector orthogonal to the normal
    bad = np.linalg.norm(T, axis=1) < 0.5
    if bad.any():
        ref = np.where(np.abs(n[bad, 0:1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        T[bad] = _normalise(ref - np.sum(ref * n[bad], 1, keepdims=True) * n[bad])
    w = np.where(np.sum(np.cross(n, T) * B, 1) < 0, -1.0, 1.0)
    return np.concatenate([T, w[:, None]], 1)


def _finish(name, positions, faces, uvs, normals=None, tangents=None, source=None) -> Mesh:
    positions = np.asarray(positions, np.float64)
    if normals is None:
        normals = vertex_normals(positions, faces)
    normals = _normalise(np.asarray(normals, np.float64))
    zero = np.linalg.norm(normals, axis=1) < 0.5
    if zero.any():  # vertices whose faces are all degenerate (a collapsed tip): share coincident vertices' normals
        key = np.unique(np.round(positions / max(float(np.ptp(positions)), 1e-9) * 1e6), axis=0, return_inverse=True)[1]
        acc = np.zeros((int(key.max()) + 1, 3))
        np.add.at(acc, key.ravel(), normals)
        normals = np.where(zero[:, None], _normalise(acc[key.ravel()]), normals)
        normals[np.linalg.norm(normals, axis=1) < 0.5] = [0.0, 0.0, 1.0]
    if tangents is None:
        tangents = vertex_tangents(positions, normals, uvs, faces)
    return Mesh(positions, normals, tangents, uvs, faces, name, dict(source or {"kind": name}))


def _grid_faces(nu: int, nv: int) -> np.ndarray:
    """Faces of a (nv+1) × (nu+1) vertex grid (row-major in v), counter-clockwise in (u, v)."""
    i = np.arange(nv)[:, None] * (nu + 1) + np.arange(nu)[None, :]
    a, b, c, d = i, i + 1, i + nu + 2, i + nu + 1
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])


# --------------------------------------------------------------------------- shapes

def plane(width: float = 100.0, height: float | None = None, segments: int = 1) -> Mesh:
    """A plane in z = 0 centred on the origin, normal +z; u along +x and v along +y from the lower left
    corner, so the sample frame equals the world frame (camera θ, φ = the view direction θv, φv)."""
    height = width if height is None else height
    s = max(1, int(segments))
    u, v = np.meshgrid(np.linspace(0, width, s + 1), np.linspace(0, height, s + 1))
    pos = np.stack([u - width / 2, v - height / 2, np.zeros_like(u)], -1).reshape(-1, 3)
    uv = np.stack([u, v], -1).reshape(-1, 2)
    n = np.tile([0.0, 0.0, 1.0], (len(pos), 1))
    t = np.tile([1.0, 0.0, 0.0, 1.0], (len(pos), 1))
    return _finish("plane", pos, _grid_faces(s, s), uv, n, t,
                   {"kind": "plane", "width": width, "height": height, "segments": s})


def sphere(radius: float = 50.0, segments: int = 72, rings: int = 36) -> Mesh:
    """A UV sphere; u = radius · longitude (true scale on the equator), v = radius · latitude from the
    south pole (true scale along meridians). Tangents are the analytic dP/du (east)."""
    nu, nv = max(3, int(segments)), max(2, int(rings))
    lon = np.linspace(0, 2 * np.pi, nu + 1)
    lat = np.linspace(0, np.pi, nv + 1)  # 0 = south pole
    L, A = np.meshgrid(lon, lat)
    st = np.sin(A)
    n = np.stack([st * np.cos(L), st * np.sin(L), -np.cos(A)], -1).reshape(-1, 3)
    pos = radius * n
    uv = np.stack([radius * L, radius * A], -1).reshape(-1, 2)
    t = np.stack([-np.sin(L), np.cos(L), np.zeros_like(L), np.ones_like(L)], -1).reshape(-1, 4)
    return _finish("sphere", pos, _grid_faces(nu, nv), uv, n, t,
                   {"kind": "sphere", "radius": radius, "segments": nu, "rings": nv})


def cylinder(radius: float = 40.0, height: float = 120.0, segments: int = 96, caps: bool = True) -> Mesh:
    """A cylinder about the z axis (side: u = radius · angle, v = z from the bottom), with planar caps."""
    nu = max(3, int(segments))
    ang = np.linspace(0, 2 * np.pi, nu + 1)
    zs = np.linspace(0, height, 2)
    A, Z = np.meshgrid(ang, zs)
    n = np.stack([np.cos(A), np.sin(A), np.zeros_like(A)], -1).reshape(-1, 3)
    pos = np.stack([radius * np.cos(A), radius * np.sin(A), Z - height / 2], -1).reshape(-1, 3)
    uv = np.stack([radius * A, Z], -1).reshape(-1, 2)
    t = np.stack([-np.sin(A), np.cos(A), np.zeros_like(A), np.ones_like(A)], -1).reshape(-1, 4)
    parts = [(pos, n, t, uv, _grid_faces(nu, 1))]
    if caps:
        for sgn in (-1.0, 1.0):
            ring = np.stack([radius * np.cos(ang[:-1]), radius * np.sin(ang[:-1]), np.full(nu, sgn * height / 2)], -1)
            cp = np.concatenate([[[0, 0, sgn * height / 2]], ring])
            cuv = cp[:, :2] * [1, sgn] + radius  # seen from outside: mirror the bottom so u, v stay right-handed
            cn = np.tile([0, 0, sgn], (nu + 1, 1))
            ct = np.tile([1.0, 0, 0, 1.0], (nu + 1, 1))
            k = np.arange(nu)
            f = np.stack([np.zeros(nu, int), 1 + k, 1 + (k + 1) % nu], -1)
            if sgn < 0:
                f = f[:, [0, 2, 1]]
            parts.append((cp, cn, ct, cuv, f))
    return _merge("cylinder", parts, {"kind": "cylinder", "radius": radius, "height": height, "segments": nu,
                                      "caps": bool(caps)})


def _merge(name, parts, source) -> Mesh:
    P, N, T, U, F = [], [], [], [], []
    off = 0
    for p, n, t, u, f in parts:
        P.append(p); N.append(n); T.append(t); U.append(u); F.append(np.asarray(f) + off)
        off += len(p)
    return _finish(name, np.concatenate(P), np.concatenate(F), np.concatenate(U), np.concatenate(N),
                   np.concatenate(T), source)


def torus(major: float = 50.0, minor: float = 18.0, segments: int = 96, rings: int = 48) -> Mesh:
    """A torus about the z axis; u = major · angle about z, v = minor · angle about the tube."""
    nu, nv = max(3, int(segments)), max(3, int(rings))
    a = np.linspace(0, 2 * np.pi, nu + 1)
    b = np.linspace(0, 2 * np.pi, nv + 1)
    Aa, Bb = np.meshgrid(a, b)
    n = np.stack([np.cos(Bb) * np.cos(Aa), np.cos(Bb) * np.sin(Aa), np.sin(Bb)], -1)
    ring = np.stack([np.cos(Aa), np.sin(Aa), np.zeros_like(Aa)], -1)
    pos = (major * ring + minor * n).reshape(-1, 3)
    uv = np.stack([major * Aa, minor * Bb], -1).reshape(-1, 2)
    t = np.stack([-np.sin(Aa), np.cos(Aa), np.zeros_like(Aa), np.ones_like(Aa)], -1).reshape(-1, 4)
    return _finish("torus", pos, _grid_faces(nu, nv), uv, n.reshape(-1, 3), t,
                   {"kind": "torus", "major": major, "minor": minor, "segments": nu, "rings": nv})


def armrest(length: float = 280.0, width: float = 70.0, height: float = 45.0, segments: int = 112,
            rings: int = 36) -> Mesh:
    """A car-armrest-like part: a rounded (superelliptic) profile swept along a curved spine.

    The spine runs along x in the x–z plane and bends up at the front (a grip) and slightly down at the
    back, so its curvature changes sign and magnitude along the length; the profile tapers towards both
    ends, which are closed and rounded. u is the arc length along the spine, v the arc length around the
    profile (both in mm, so the texture keeps roughly its true scale); tangents come from the UV gradients.
    """
    ns, na = max(8, int(segments)), max(8, int(rings))
    s = np.linspace(0.0, 1.0, ns + 1)
    # spine: a gentle S whose curvature varies (grip bend at the front)
    x = (s - 0.5) * length
    z = height * (0.6 * np.exp(-((s - 0.8) / 0.16) ** 2) - 0.25 * np.exp(-((s - 0.25) / 0.2) ** 2))
    C = np.stack([x, np.zeros_like(x), z], -1)
    dC = np.gradient(C, axis=0)
    Tn = _normalise(dC)
    side = np.array([0.0, 1.0, 0.0])
    Nn = _normalise(np.cross(Tn, side))  # up in the spine's plane... pointing outward-up
    Nn = np.where(Nn[:, 2:3] < 0, -Nn, Nn)
    # rounded ends: taper of the profile, 0 at both tips
    e = np.clip(1.0 - np.abs(2.0 * s - 1.0) ** 6, 0.0, 1.0) ** (1.0 / 3.0)
    w = 0.5 * width * e * (1.0 - 0.15 * s)
    h = 0.5 * height * e * (0.85 + 0.3 * s)
    alpha = np.linspace(2 * np.pi, 0, na + 1)  # clockwise seen from +x: v runs so that n × t = +dP/dv
    p_exp = 2.0 / 3.5  # superellipse exponent: a rounded rectangle
    ca, sa = np.cos(alpha), np.sin(alpha)
    py = np.sign(ca) * np.abs(ca) ** p_exp
    pz = np.sign(sa) * np.abs(sa) ** p_exp
    P = (C[:, None, :] + w[:, None, None] * py[None, :, None] * side[None, None, :]
         + h[:, None, None] * pz[None, :, None] * Nn[:, None, :])  # (ns+1, na+1, 3)
    P[:, -1] = P[:, 0]
    # u: spine arc length; v: cumulative profile arc length at each station (tips: the mean profile)
    u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(C, axis=0), axis=1))])
    seg = np.linalg.norm(np.diff(P, axis=1), axis=2)
    v = np.concatenate([np.zeros((ns + 1, 1)), np.cumsum(seg, axis=1)], 1)
    # where the profile collapses (the tips) keep the neighbouring station's v, so UVs do not collapse
    ok = np.flatnonzero(v[:, -1] > 1e-6 * v[:, -1].max())
    for i in np.flatnonzero(v[:, -1] <= 1e-6 * v[:, -1].max()):
        v[i] = v[ok[np.argmin(np.abs(ok - i))]]
    U = np.broadcast_to(u[:, None], (ns + 1, na + 1))
    pos = P.transpose(1, 0, 2).reshape(-1, 3)        # rows: profile index (v), columns: spine (u)
    uv = np.stack([U.T, v.T], -1).reshape(-1, 2)
    faces = _grid_faces(ns, na)
    # orientation: the normals must point outwards
    m = _finish("armrest", pos, faces, uv, source={"kind": "armrest", "length": length, "width": width,
                                                    "height": height, "segments": ns, "rings": na})
    centre = np.repeat(C[None], na + 1, axis=0).reshape(-1, 3)
    if np.sum(np.sum((m.positions - centre) * m.normals, 1)) < 0:
        faces = faces[:, [0, 2, 1]]
        m = _finish("armrest", pos, faces, uv, source=m.source)
    return m


SHAPES = {"plane": plane, "sphere": sphere, "cylinder": cylinder, "torus": torus, "armrest": armrest}


def coarser(mesh: Mesh, factor: int, floor: int = 12) -> Mesh:
    """The same procedural shape with its resolution (``segments``, ``rings``) divided by ``factor`` (never
    below ``floor``, never above the original): the level of detail of reduced-scale interactive frames,
    where a software rasteriser's cost per triangle, not per pixel, dominates. Meshes from files, and
    shapes already coarse, come back unchanged."""
    src = dict(mesh.source or {})
    kind = src.pop("kind", None)
    if kind not in SHAPES or int(factor) <= 1:
        return mesh
    changed = False
    for k in ("segments", "rings"):
        if k in src:
            n = int(src[k])
            m = min(n, max(int(floor), n // int(factor)))
            changed |= m != n
            src[k] = m
    return SHAPES[kind](**src) if changed else mesh


# --------------------------------------------------------------------------- files

def box_uvs(positions, faces, normals=None):
    """Box-projected UVs in mm for a mesh that has none: each face is projected along the axis its normal
    is closest to, and vertices are split where faces of different projections meet.

    Returns positions, faces, uvs (new arrays; vertices duplicated per projection)."""
    p = np.asarray(positions, np.float64)
    f = np.asarray(faces, np.int64)
    fn = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    axis = np.argmax(np.abs(fn), axis=1)
    sign = np.sign(fn[np.arange(len(f)), axis])
    key = axis * 2 + (sign > 0)
    lo = p.min(0)
    new_p, new_uv, new_f = [], [], np.empty_like(f)
    off = 0
    for k in np.unique(key):
        sel = np.flatnonzero(key == k)
        verts, inv = np.unique(f[sel].ravel(), return_inverse=True)
        a = k // 2
        s = 1.0 if k % 2 else -1.0
        # (u, v) axes seen from outside along +/- axis a, right-handed with the outward normal
        ua, va = [(1, 2), (2, 0), (0, 1)][a]
        q = p[verts] - lo
        uv = np.stack([q[:, ua] * s, q[:, va]], 1)
        new_p.append(p[verts]); new_uv.append(uv)
        new_f[sel] = (inv.reshape(-1, 3) + off)
        off += len(verts)
    return np.concatenate(new_p), new_f, np.concatenate(new_uv)


def load_mesh(path, *, unit_mm: float = 1.0) -> Mesh:
    """A mesh from an OBJ, PLY, glTF/GLB (or any format trimesh reads), positions × ``unit_mm``.

    Texture coordinates of the file are taken as sample millimetres after scaling by ``unit_mm``
    (a file's UVs are usually in [0, 1]: they are multiplied by the mesh's largest extent so a unit
    square covers the object); a file without UVs gets box-projected ones (:func:`box_uvs`).
    Raises :class:`InputError` naming the file for a missing or unreadable file, a mesh without faces
    or one with NaN/infinite vertices.
    """
    import trimesh
    path = Path(path)
    if not path.exists():
        raise InputError(path, "a mesh file (OBJ, PLY, glTF)", "no such file")
    try:
        loaded = trimesh.load(str(path), process=False)
        if not isinstance(loaded, trimesh.Trimesh):
            n_points = len(getattr(loaded, "vertices", ()))
            if isinstance(loaded, trimesh.PointCloud) or n_points and not len(getattr(loaded, "faces", ())):
                raise InputError(path, "a mesh with triangular faces", f"no faces ({n_points} vertices)")
            loaded = trimesh.load(str(path), force="mesh", process=False)
    except InputError:
        raise
    except Exception as exc:  # trimesh raises many types for bad files
        raise InputError(path, "a mesh file trimesh can read (OBJ, PLY, glTF)", f"{type(exc).__name__}: {exc}") from exc
    verts = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), np.int64).reshape(-1, 3) \
        if np.size(getattr(loaded, "faces", [])) else np.zeros((0, 3), np.int64)
    validate(verts, faces, str(path))
    verts = verts * float(unit_mm)
    uv = None
    vis = getattr(loaded, "visual", None)
    if vis is not None and getattr(vis, "uv", None) is not None and len(vis.uv) == len(verts):
        uv = np.asarray(vis.uv, np.float64)
        if not np.isfinite(uv).all():
            uv = None
    if uv is None:
        verts, faces, uv = box_uvs(verts, faces)
        normals = None
        how = "box"
    else:
        ext = float(np.ptp(verts, axis=0).max()) or 1.0
        uv = uv * ext if np.ptp(uv) <= 2.0 else uv * float(unit_mm)
        normals = None
        how = "file"
    m = _finish(path.stem, verts, faces, uv, normals, None,
                {"kind": "file", "path": str(path), "unit_mm": float(unit_mm), "uvs": how})
    return m


def make_mesh(spec) -> Mesh:
    """A mesh from a shape name ('armrest', 'sphere', ...), a dict ``{"kind": name, **params}`` or
    ``{"kind": "file", "path": ..., "unit_mm": ...}``, or a file path."""
    if isinstance(spec, Mesh):
        return spec
    if isinstance(spec, (str, Path)):
        s = str(spec)
        if s in SHAPES:
            return SHAPES[s]()
        if Path(s).suffix:
            return load_mesh(s)
        raise InputError("mesh", f"one of {sorted(SHAPES)} or a mesh file", repr(s))
    if isinstance(spec, dict):
        d = dict(spec)
        kind = d.pop("kind", None)
        if kind == "file":
            return load_mesh(d.pop("path"), unit_mm=float(d.pop("unit_mm", 1.0)))
        if kind in SHAPES:
            try:
                return SHAPES[kind](**d)
            except TypeError as exc:
                raise InputError(f"mesh {kind!r}", "the shape's parameters", str(exc)) from exc
        raise InputError("mesh", f"a kind among {sorted(SHAPES) + ['file']}", repr(kind))
    raise InputError("mesh", "a shape name, a dict or a file path", type(spec).__name__)
