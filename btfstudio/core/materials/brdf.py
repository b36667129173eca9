"""The local reflectance kernel of the virtual materials (the BRDF at one surface point).

Model
-----
A Lambertian base under a single anisotropic microfacet lobe (GGX / Trowbridge-Reitz normal
distribution with the height-correlated Smith masking-shadowing term), the physically derived
successor of the Ward and Lafortune lobes the thesis discusses (sec. 2.1.4)::

    f(ωi, ωv) = (1 - ρs) (1 - m) ρd / π  +  Fs · D(h) · G2(ωi, ωv) / (4 |n·ωi| |n·ωv|)

    Fs = ρs · ((1 - m) · 1 + m · ρd)          specular colour (dielectric: white, metal: tinted)
    D(h) = 1 / (π αx αy ((hx/αx)² + (hy/αy)² + hz²)²)
    G2 = 1 / (1 + Λ(ωi) + Λ(ωv)),  Λ(ω) = (-1 + sqrt(1 + (αx² ωx² + αy² ωy²) / ωz²)) / 2

with ρd the diffuse albedo (RGB), ρs the specular albedo, m the metallic weight, αx and αy the
roughness along the tangent t (at angle ψ in the sample plane) and the bitangent n × t.

Physical properties (tested in tests/test_materials.py)
-------------------------------------------------------
* **Reciprocity**: every term is symmetric in ωi and ωv (h, D, G2 and the denominator are).
* **Energy conservation**: with the height-correlated G2 ≤ G1(ωv), the lobe's directional albedo
  is at most ∫ D G1 (ωv·h)/(n·ωv) dωh = 1 times Fs ≤ ρs, and the diffuse term adds at most
  (1-ρs)(1-m)ρd, so the total is ≤ ρs + (1-ρs) ≤ 1 for ρd, ρs, m ∈ [0, 1]. The Fresnel factor is
  taken constant (no Schlick term) precisely so that this bound is exact.

Directions are given in the local shading frame (t, b, n) of the point; images elsewhere are in
*reflectance-factor units*: value = π · f · cos θi, so a white Lambertian lit head-on reads 1.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["ggx_lobe", "brdf_local", "eval_brdf", "directional_albedo", "MIN_ROUGHNESS"]

#: roughness floor: keeps the lobe representable at pixel resolution and the quadrature exact.
MIN_ROUGHNESS = 0.02


@njit(cache=True, fastmath=False, inline="always")
def _lambda(wx, wy, wz, ax, ay):
    z2 = wz * wz
    if z2 <= 0.0:
        return 1e30
    return 0.5 * (-1.0 + math.sqrt(1.0 + (ax * ax * wx * wx + ay * ay * wy * wy) / z2))


@njit(cache=True, fastmath=False)
def ggx_lobe(lx, ly, lz, vx, vy, vz, ax, ay):
    """D·G2 / (4 |n·l| |n·v|) of the anisotropic GGX lobe in the local frame (1/sr); 0 below the horizon."""
    if lz <= 0.0 or vz <= 0.0:
        return 0.0
    hx = lx + vx
    hy = ly + vy
    hz = lz + vz
    hn = math.sqrt(hx * hx + hy * hy + hz * hz)
    if hn <= 0.0:
        return 0.0
    hx /= hn
    hy /= hn
    hz /= hn
    a = (hx / ax) ** 2 + (hy / ay) ** 2 + hz * hz
    d = 1.0 / (math.pi * ax * ay * a * a)
    g2 = 1.0 / (1.0 + _lambda(lx, ly, lz, ax, ay) + _lambda(vx, vy, vz, ax, ay))
    return d * g2 / (4.0 * lz * vz)


@njit(cache=True, fastmath=False)
def brdf_local(lx, ly, lz, vx, vy, vz, rd, rs, ax, ay, metal):
    """The full kernel f (1/sr) for one colour channel, local frame, no shadowing or masking.

    ``rd`` is this channel's diffuse albedo (also the metal tint), ``rs`` the specular albedo.
    """
    if lz <= 0.0 or vz <= 0.0:
        return 0.0
    fs = rs * ((1.0 - metal) + metal * rd)
    return (1.0 - rs) * (1.0 - metal) * rd / math.pi + fs * ggx_lobe(lx, ly, lz, vx, vy, vz, ax, ay)


def eval_brdf(light_dirs, view_dirs, albedo, specular, roughness_x, roughness_y, metallic=0.0):
    """Vectorised kernel f (1/sr) for arrays of local directions.

    Parameters
    ----------
    light_dirs, view_dirs : (N, 3) unit vectors in the local shading frame (t, b, n).
    albedo : (N, 3) or (3,) diffuse albedo ρd.
    specular, roughness_x, roughness_y, metallic : (N,) or scalars.

    Returns
    -------
    (N, 3) float64 BRDF values; zero when either direction is below the local horizon.
    """
    l = np.atleast_2d(np.asarray(light_dirs, np.float64))
    v = np.atleast_2d(np.asarray(view_dirs, np.float64))
    n = max(len(l), len(v))
    l = np.broadcast_to(l, (n, 3))
    v = np.broadcast_to(v, (n, 3))
    rd = np.broadcast_to(np.asarray(albedo, np.float64), (n, 3))
    rs = np.broadcast_to(np.asarray(specular, np.float64), (n,))
    ax = np.broadcast_to(np.maximum(np.asarray(roughness_x, np.float64), MIN_ROUGHNESS), (n,))
    ay = np.broadcast_to(np.maximum(np.asarray(roughness_y, np.float64), MIN_ROUGHNESS), (n,))
    m = np.broadcast_to(np.asarray(metallic, np.float64), (n,))
    return _eval_many(np.ascontiguousarray(l), np.ascontiguousarray(v), np.ascontiguousarray(rd),
                      np.ascontiguousarray(rs), np.ascontiguousarray(ax), np.ascontiguousarray(ay),
                      np.ascontiguousarray(m))


@njit(cache=True)
def _eval_many(l, v, rd, rs, ax, ay, m):
    n = l.shape[0]
    out = np.zeros((n, 3))
    for k in range(n):
        for c in range(3):
            out[k, c] = brdf_local(l[k, 0], l[k, 1], l[k, 2], v[k, 0], v[k, 1], v[k, 2],
                                   rd[k, c], rs[k], ax[k], ay[k], m[k])
    return out


@njit(cache=True)
def _albedo_quadrature(v, rd, rs, ax, ay, m, n_theta, n_phi):
    """∫ f(l, v) cos θl dωl by a product rule in half-vector space (dωl = 4 (v·h) dωh).

    θh uses the substitution θh = (π/2) u² (dense near the lobe peak) with the midpoint rule in u
    and φh, so narrow lobes are resolved; directions l below the horizon contribute nothing.
    """
    out = np.zeros(3)
    du = 1.0 / n_theta
    dphi = 2.0 * math.pi / n_phi
    for a in range(n_theta):
        u = (a + 0.5) * du
        th = 0.5 * math.pi * u * u
        dth = math.pi * u * du
        st = math.sin(th)
        ct = math.cos(th)
        for b in range(n_phi):
            ph = (b + 0.5) * dphi
            hx = st * math.cos(ph)
            hy = st * math.sin(ph)
            hz = ct
            vh = v[0] * hx + v[1] * hy + v[2] * hz
            if vh <= 0.0:
                continue
            lx = 2.0 * vh * hx - v[0]
            ly = 2.0 * vh * hy - v[1]
            lz = 2.0 * vh * hz - v[2]
            if lz <= 0.0:
                continue
            w = lz * 4.0 * vh * st * dth * dphi
            for c in range(3):
                out[c] += w * brdf_local(lx, ly, lz, v[0], v[1], v[2], rd[c], rs, ax, ay, m)
    return out


def directional_albedo(view_dir, albedo, specular, roughness_x, roughness_y, metallic=0.0,
                       *, n_theta: int = 256, n_phi: int = 256) -> np.ndarray:
    """Directional-hemispherical albedo ∫ f(ωi, ωv) cos θi dωi of the kernel for one view (RGB).

    Parameters
    ----------
    view_dir : (3,) unit vector in the local frame.
    albedo : (3,) diffuse albedo; specular, roughness_x, roughness_y, metallic : scalars.
    n_theta, n_phi : quadrature resolution in half-vector space (accuracy vs speed).
    """
    v = np.asarray(view_dir, np.float64)
    v = v / np.linalg.norm(v)
    return _albedo_quadrature(v, np.asarray(albedo, np.float64), float(specular),
                              max(float(roughness_x), MIN_ROUGHNESS), max(float(roughness_y), MIN_ROUGHNESS),
                              float(metallic), int(n_theta), int(n_phi))
