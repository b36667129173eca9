"""CPU reference of the viewport (numpy, the core functions), held against the GL images by the tests.

* :func:`reference_angles`: per covered pixel, the ray through the pixel centre hits the triangle GL
  rasterised there; the hit's barycentric coordinates interpolate the vertex normal and tangent,
  :func:`~btfstudio.core.geometry.tangent_frames` builds the frame and
  :func:`~btfstudio.core.geometry.frame_angles` gives (θv, φv, θl, φl). Only the *coverage* (which
  triangle) is taken from GL; the angles are computed independently.
* :func:`reference_image`: each object's source evaluated per pixel by :meth:`Source.shade_cpu` at
  the fragment data of the GL pass (directions, uv, level of detail), times the light factor.
"""
from __future__ import annotations

import numpy as np

from ..core.geometry import frame_angles, tangent_frames

__all__ = ["light_factor", "reference_image", "reference_angles", "pixel_rays"]


def light_factor(scene, pos, theta_l) -> np.ndarray:
    """The light's radiance factor at world positions ``pos`` (n, 3): intensity, × (distance / r)² for a
    point light, 0 where the light is below the local horizon (θl ≥ 90°)."""
    L = scene.light
    if L.directional:
        f = np.full(len(pos), float(L.intensity))
    else:
        r = np.linalg.norm(L.position(scene.camera.target)[None] - pos, axis=1)
        f = float(L.intensity) * (float(L.distance) / r) ** 2
    return np.where(np.asarray(theta_l) < np.pi / 2, f, 0.0)


def reference_image(renderer, scene, source, fd):
    """(image (H, W, 3) linear float64, mask (H, W)) evaluated on the CPU at ``fd``."""
    H, W = fd.shape
    img = np.zeros((H * W, 3))
    for i, o in enumerate(scene.objects):
        sel = np.flatnonzero(fd.mask & (fd.obj == i))
        if sel.size == 0:
            continue
        src = renderer.source(scene, source if source is not None else o.material)
        att = light_factor(scene, fd.pos[sel], fd.theta_l[sel])
        lit = sel[att > 0]
        if lit.size:
            img[lit] = src.shade_cpu(fd, lit) * att[att > 0, None]
    return img.reshape(H, W, 3), fd.mask.reshape(H, W)


def pixel_rays(renderer, scene, size, rows, cols):
    """World-space ray origins and unit directions through the centres of pixels (rows from the top)."""
    W, H = size
    near, far = renderer._depth_range(scene)
    cam = scene.camera
    VP = cam.projection_matrix(W / H, near, far) @ cam.view_matrix()
    inv = np.linalg.inv(VP)
    x = 2 * (np.asarray(cols) + 0.5) / W - 1
    y = 2 * ((H - 1 - np.asarray(rows)) + 0.5) / H - 1

    def unproject(z):
        p = np.stack([x, y, np.full(len(x), z), np.ones(len(x))], 1) @ inv.T
        return p[:, :3] / p[:, 3:4]
    a, b = unproject(-1.0), unproject(1.0)
    d = b - a
    return a, d / np.linalg.norm(d, axis=1, keepdims=True)


def reference_angles(renderer, scene, fd):
    """(θv, φv, θl, φl) (radians, flat arrays over the covered pixels) and the covered pixel indices."""
    H, W = fd.shape
    sel = np.flatnonzero(fd.mask)
    rows, cols = np.divmod(sel, W)
    org, dirs = pixel_rays(renderer, scene, (W, H), rows, cols)
    out = [np.zeros(len(sel)) for _ in range(4)]
    cam = scene.camera
    for i, o in enumerate(scene.objects):
        k = np.flatnonzero(fd.obj[sel] == i)
        if k.size == 0:
            continue
        m = renderer.mesh(o.mesh)
        M = o.model_matrix()
        Mn = np.linalg.inv(M[:3, :3]).T
        f = m.faces[fd.prim[sel[k]]].astype(np.int64)
        P = m.positions.astype(np.float64) @ M[:3, :3].T + M[:3, 3]
        v0, v1, v2 = P[f[:, 0]], P[f[:, 1]], P[f[:, 2]]
        # Möller–Trumbore: the ray's hit in barycentric coordinates
        e1, e2 = v1 - v0, v2 - v0
        d = dirs[k]
        pv = np.cross(d, e2)
        det = np.sum(e1 * pv, 1)
        tv = org[k] - v0
        b1 = np.sum(tv * pv, 1) / det
        qv = np.cross(tv, e1)
        b2 = np.sum(d * qv, 1) / det
        b0 = 1 - b1 - b2
        bary = np.stack([b0, b1, b2], 1)[:, :, None]
        hit = np.sum(bary * np.stack([v0, v1, v2], 1), 1)
        N = m.normals.astype(np.float64) @ Mn.T
        T = m.tangents[:, :3].astype(np.float64) @ M[:3, :3].T
        n = np.sum(bary * N[f], 1)
        t = np.sum(bary * T[f], 1)
        hand = np.where(np.sum(bary[:, :, 0] * m.tangents[f, 3], 1) < 0, -1.0, 1.0)
        nn, x, y = tangent_frames(n, t, hand)
        view = np.broadcast_to(cam.direction, hit.shape) if cam.ortho else cam.position[None] - hit
        L = scene.light
        light = np.broadcast_to(L.direction, hit.shape) if L.directional else L.position(cam.target)[None] - hit
        tvv, pvv = frame_angles(view, nn, x, y)
        tl, pl = frame_angles(light, nn, x, y)
        for a, val in zip(out, (tvv, pvv, tl, pl)):
            a[k] = val
    return tuple(out), sel
