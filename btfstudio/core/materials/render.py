"""The ground-truth BTF renderer: rectified images of a virtual material for any (light, view).

What one image contains (thesis ch. 2: masking, shadowing, inter-reflection, subsurface scattering)
---------------------------------------------------------------------------------------------------
* **Masking and parallax** (thesis fig. 2.6). The camera is orthographic and the image is rectified
  onto the reference plane z = 0: pixel p shows the first surface point met by the view ray
  through (p, 0) coming from the camera, found by marching the height field along the view
  direction (step ``step_px`` pixels, then linear refinement of the crossing). A point at height z
  therefore appears displaced by z·tan θv away from the viewer, and valleys behind ridges are
  hidden at grazing views, so a pixel no longer shows the same surface point in every image.
* **Cast shadows**: from the visible point, the height field is marched towards the light; the
  penetration depth of the light ray gives a shadow softened over ``shadow_softness_px`` pixels
  of height (anti-aliased shadow edges).
* **Shading** with the local BRDF (:mod:`.brdf`) on the normals of the height field, in the local
  frame of the tangent map (anisotropic lobes).
* **Subsurface scattering** for translucent presets: the diffuse irradiance is blurred with a
  per-channel Gaussian (red travels furthest) before it meets the albedo, so light bleeds into
  shadows and across fibres.
* **Inter-reflection**: a cavity term, irradiance k·(1 - openness)·ρd·cos θi, where the openness is
  the cosine-weighted visible sky fraction of the point (horizon-based, 8 azimuths); it brightens
  and saturates the colour of concave regions.

Units: reflectance-factor radiance, value = π · L / E (L the radiance, E the irradiance of the
collimated light on a plane facing it), so a white Lambertian lit head-on reads 1 and in general
a flat Lambertian reads ρd · cos θi. Output is linear float32 RGB (H, W, 3), row 0 at the top.

Implementation: numba, ``cache=True``; each kernel is compiled serial for images below 256² and
``parallel=True`` over image rows for larger ones (see :func:`set_threads`); per view the ray march
and attribute look-ups are done once and reused for all lights (:func:`render_images` groups by
view). One 256² image at a grazing view (θv = 75°) takes about 0.1-0.2 s on the shared 2-core
development machine (load ≈ 5), a 128² image of a bonn81 dataset about 7 ms on average
(``btfstudio bench simulate``).
"""
from __future__ import annotations

import math
import types

import numba
import numpy as np
from numba import njit, prange
from scipy.ndimage import gaussian_filter

from ..errors import InputError
from ..geometry import sph_to_vec_deg
from .brdf import MIN_ROUGHNESS, ggx_lobe
from .material import Material

__all__ = ["render_image", "render_images", "ViewCache", "prepare_view", "openness_map", "set_threads"]

# packed attribute channels
_DIFF = 0      # 0..2 effective diffuse colour (1-ρs)(1-m)ρd
_SPEC = 3      # 3..5 specular colour ρs((1-m) + m ρd)
_AX, _AY = 6, 7
_TC, _TS = 8, 9
_NX, _NY, _NZ = 10, 11, 12
_OPEN = 13
_NCH = 14

_MAX_THETA_DEG = 89.0
#: smallest cos(normal, view) of a visible point (see _shade)
_MIN_NDV = 0.05

#: thread policy: None = automatic (one thread below PARALLEL_MIN_PIXELS, all numba threads above)
_THREADS = None
#: images with fewer pixels render on one thread: the parallel launch and barrier cost more than
#: they save on small images, badly so on a loaded machine (measured: 128², load 8: 1.4 ms on one
#: thread vs 5.5 ms on two)
PARALLEL_MIN_PIXELS = 256 * 256


def set_threads(n: int | None = None) -> None:
    """Threads of the renderer's kernels: None (automatic: serial below PARALLEL_MIN_PIXELS, all numba
    threads above), 1 (always serial) or n ≥ 2 (always the parallel kernels on n threads)."""
    global _THREADS
    _THREADS = None if n is None else max(1, int(n))


def _twin(fn, suffix: str):
    """A copy of a Python function under another name (own numba cache entry)."""
    f = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + suffix, fn.__defaults__, fn.__closure__)
    f.__qualname__ = fn.__qualname__ + suffix
    f.__doc__ = fn.__doc__
    return f


class _Kernel:
    """A kernel compiled twice, lazily: serial for small images, ``parallel=True`` for large ones.

    Both are cached on disk (``cache=True``); the parallel variant is compiled only when first
    needed (an image of ≥ PARALLEL_MIN_PIXELS, or :func:`set_threads` with n ≥ 2), which keeps the
    first-use compile time low.
    """

    def __init__(self, fn):
        self.fn = fn
        self.serial = njit(cache=True)(fn)
        self._parallel = None

    @property
    def parallel(self):
        if self._parallel is None:
            self._parallel = njit(cache=True, parallel=True)(_twin(self.fn, "_parallel"))
        return self._parallel

    def __call__(self, n_pixels: int, *args):
        if _THREADS == 1 or (_THREADS is None and n_pixels < PARALLEL_MIN_PIXELS):
            return self.serial(*args)
        if _THREADS is None:
            return self.parallel(*args)
        old = numba.get_num_threads()
        numba.set_num_threads(min(_THREADS, numba.config.NUMBA_NUM_THREADS))
        try:
            return self.parallel(*args)
        finally:
            numba.set_num_threads(old)


# --------------------------------------------------------------------------- numba kernels

@njit(cache=True, inline="always")
def _bilinear_h(h, c, r):
    H, W = h.shape
    c0 = math.floor(c)
    r0 = math.floor(r)
    fc = c - c0
    fr = r - r0
    c0i = int(c0) % W
    r0i = int(r0) % H
    c1i = (c0i + 1) % W
    r1i = (r0i + 1) % H
    return ((h[r0i, c0i] * (1.0 - fc) + h[r0i, c1i] * fc) * (1.0 - fr)
            + (h[r1i, c0i] * (1.0 - fc) + h[r1i, c1i] * fc) * fr)


def _view_march(h, dc, dr, tan_t, hmin, hmax, step, masking, out_c, out_r, out_z):
    """Visible point of every rectified pixel: first crossing of the view ray with the height field.

    All lengths in pixels; ``h`` is the height in pixels, (dc, dr) the unit horizontal view
    direction in (column, row) coordinates, ``tan_t`` = tan θv.
    """
    H, W = h.shape
    for i in prange(H):
        for j in range(W):
            if (not masking) or tan_t < 1e-9:
                out_c[i, j] = j
                out_r[i, j] = i
                out_z[i, j] = h[i, j]
                continue
            s_top = hmax * tan_t
            s_bot = hmin * tan_t
            s = s_top
            prev = _bilinear_h(h, j + s * dc, i + s * dr) - s / tan_t
            s_hit = s_bot
            if prev >= 0.0:
                s_hit = s
            else:
                while s > s_bot:
                    s_new = s - step
                    if s_new < s_bot:
                        s_new = s_bot
                    cur = _bilinear_h(h, j + s_new * dc, i + s_new * dr) - s_new / tan_t
                    if cur >= 0.0:
                        s_hit = s + (s_new - s) * prev / (prev - cur)
                        break
                    s = s_new
                    prev = cur
            out_c[i, j] = j + s_hit * dc
            out_r[i, j] = i + s_hit * dr
            out_z[i, j] = s_hit / tan_t


def _gather(attrs, cc, rr, out):
    """Bilinear look-up (periodic) of packed attributes at the visible points; renormalises n, t."""
    H, W, C = attrs.shape
    for i in prange(cc.shape[0]):
        for j in range(cc.shape[1]):
            c = cc[i, j]
            r = rr[i, j]
            c0 = math.floor(c)
            r0 = math.floor(r)
            fc = c - c0
            fr = r - r0
            c0i = int(c0) % W
            r0i = int(r0) % H
            c1i = (c0i + 1) % W
            r1i = (r0i + 1) % H
            w00 = (1.0 - fc) * (1.0 - fr)
            w01 = fc * (1.0 - fr)
            w10 = (1.0 - fc) * fr
            w11 = fc * fr
            for k in range(C):
                out[i, j, k] = (attrs[r0i, c0i, k] * w00 + attrs[r0i, c1i, k] * w01
                                + attrs[r1i, c0i, k] * w10 + attrs[r1i, c1i, k] * w11)
            nn = math.sqrt(out[i, j, _NX] ** 2 + out[i, j, _NY] ** 2 + out[i, j, _NZ] ** 2)
            if nn > 0:
                out[i, j, _NX] /= nn
                out[i, j, _NY] /= nn
                out[i, j, _NZ] /= nn
            # tangents are axes (t ≡ -t): interpolated as doubled angles, halved back here
            half = 0.5 * math.atan2(out[i, j, _TS], out[i, j, _TC])
            out[i, j, _TC] = math.cos(half)
            out[i, j, _TS] = math.sin(half)


def _shade(h, hmax, cc, rr, zz, g, lx, ly, lz, vx, vy, vz, dlc, dlr, tan_l, step, shadows, softness,
           kir, bend, out_irr, out):
    """Per pixel: shadow march toward the light, then the BRDF on the local frame.

    out_irr: cos θi · visibility (local, ≥ 0);
    out: ρd_eff · (out_irr + kir · (1 - openness) · ρd_eff) + π · f_spec · cos θi · visibility (RGB),
    i.e. the finished image without subsurface blur (kir = inter-reflection strength · cos θi of
    the mean plane).
    """
    H, W = cc.shape
    for i in prange(H):
        for j in range(W):
            nx = g[i, j, _NX]
            ny = g[i, j, _NY]
            nz = g[i, j, _NZ]
            ndv = nx * vx + ny * vy + nz * vz
            if bend and ndv < _MIN_NDV:
                # a visible point must face the camera; the pixel normals (central differences)
                # can disagree with the interpolated surface the view ray hit: bend them just enough
                # (only with masking: without it, back-facing points are self-masked and black)
                b = _MIN_NDV - ndv
                nx += b * vx
                ny += b * vy
                nz += b * vz
                nn = math.sqrt(nx * nx + ny * ny + nz * nz)
                nx /= nn
                ny /= nn
                nz /= nn
                ndv = nx * vx + ny * vy + nz * vz
            ndl = nx * lx + ny * ly + nz * lz
            cav = kir * (1.0 - g[i, j, _OPEN])
            if ndl <= 0.0 or ndv <= 0.0:
                out_irr[i, j] = 0.0
                for c in range(3):
                    d = g[i, j, _DIFF + c]
                    out[i, j, c] = d * cav * d
                continue
            vis = 1.0
            if shadows and tan_l > 1e-9:
                z0 = zz[i, j]
                s_max = (hmax - z0) * tan_l
                s = step
                pen = 0.0
                while s <= s_max + step:
                    d = _bilinear_h(h, cc[i, j] + s * dlc, rr[i, j] + s * dlr) - (z0 + s / tan_l)
                    if d > pen:
                        pen = d
                        if pen >= softness:
                            break
                    s += step
                if pen > 0.0:
                    vis = 1.0 - pen / softness
                    if vis < 0.0:
                        vis = 0.0
            if vis <= 0.0:
                out_irr[i, j] = 0.0
                for c in range(3):
                    d = g[i, j, _DIFF + c]
                    out[i, j, c] = d * cav * d
                continue
            # local frame: tangent projected onto the tangent plane
            tx = g[i, j, _TC]
            ty = g[i, j, _TS]
            tz = 0.0
            tdn = tx * nx + ty * ny + tz * nz
            tx -= tdn * nx
            ty -= tdn * ny
            tz -= tdn * nz
            tn = math.sqrt(tx * tx + ty * ty + tz * tz)
            if tn < 1e-9:
                tx, ty, tz = 1.0 - nx * nx, -nx * ny, -nx * nz
                tn = math.sqrt(tx * tx + ty * ty + tz * tz) + 1e-12
            tx /= tn
            ty /= tn
            tz /= tn
            bx = ny * tz - nz * ty
            by = nz * tx - nx * tz
            bz = nx * ty - ny * tx
            llx = lx * tx + ly * ty + lz * tz
            lly = lx * bx + ly * by + lz * bz
            vvx = vx * tx + vy * ty + vz * tz
            vvy = vx * bx + vy * by + vz * bz
            ax = g[i, j, _AX]
            ay = g[i, j, _AY]
            if ax < 0.02:
                ax = 0.02
            if ay < 0.02:
                ay = 0.02
            lobe = ggx_lobe(llx, lly, ndl, vvx, vvy, ndv, ax, ay)
            k = math.pi * lobe * ndl * vis
            e = ndl * vis
            out_irr[i, j] = e
            for c in range(3):
                d = g[i, j, _DIFF + c]
                out[i, j, c] = d * (e + cav * d) + g[i, j, _SPEC + c] * k


def _openness(h, n_dir, max_px, step):
    """Cosine-weighted visible-sky fraction per pixel (horizon-based, ``n_dir`` azimuths)."""
    H, W = h.shape
    out = np.empty((H, W), np.float32)
    for i in prange(H):
        for j in range(W):
            acc = 0.0
            for a in range(n_dir):
                ang = 2.0 * math.pi * a / n_dir
                dc = math.cos(ang)
                dr = -math.sin(ang)
                best = 0.0  # tan of the horizon elevation
                s = step
                while s <= max_px:
                    t = (_bilinear_h(h, j + s * dc, i + s * dr) - h[i, j]) / s
                    if t > best:
                        best = t
                    s += step
                # cos² of the horizon elevation = 1 / (1 + tan²)
                acc += 1.0 / (1.0 + best * best)
            out[i, j] = acc / n_dir
    return out


_view_march_k = _Kernel(_view_march)
_gather_k = _Kernel(_gather)
_shade_k = _Kernel(_shade)
_openness_k = _Kernel(_openness)


# --------------------------------------------------------------------------- per-material data

def _height_px(material: Material) -> np.ndarray:
    return material.cached("height_px", lambda: np.ascontiguousarray(
        material.height.astype(np.float64) * material.height.shape[1], np.float64))


def openness_map(material: Material, *, radius: float = 0.06, n_directions: int = 8) -> np.ndarray:
    """Cosine-weighted sky openness (H, W) in [0, 1]: 1 on an open plane, lower in cavities.

    ``radius`` is the search distance in sample widths.
    """
    def make():
        hp = _height_px(material)
        max_px = max(2.0, radius * hp.shape[1])
        return _openness_k(hp.size, hp, int(n_directions), float(max_px), max(1.0, max_px / 24.0))
    return material.cached(("openness", radius, n_directions), make)


def _packed(material: Material) -> np.ndarray:
    def make():
        p = material.params
        H, W = material.shape
        a = np.empty((H, W, _NCH), np.float32)
        rd = material.albedo.astype(np.float32)
        rs = p["specular"][..., None]
        m = p["metallic"][..., None]
        a[..., _DIFF:_DIFF + 3] = (1 - rs) * (1 - m) * rd
        a[..., _SPEC:_SPEC + 3] = rs * ((1 - m) + m * rd)
        a[..., _AX] = np.maximum(p["roughness_x"], MIN_ROUGHNESS)
        a[..., _AY] = np.maximum(p["roughness_y"], MIN_ROUGHNESS)
        t = np.radians(p["tangent_deg"].astype(np.float64))
        # tangents are axes (t ≡ -t): store the doubled angle so interpolation is orientation-free
        a[..., _TC] = np.cos(2 * t)
        a[..., _TS] = np.sin(2 * t)
        a[..., _NX:_NZ + 1] = material.normals
        a[..., _OPEN] = openness_map(material) if material.interreflection > 0 else 1.0
        return np.ascontiguousarray(a)
    return material.cached("packed", make)


# --------------------------------------------------------------------------- public API

class ViewCache:
    """The light-independent part of one view: visible points and their attributes."""

    def __init__(self, theta_v: float, phi_v: float, v: np.ndarray, cc, rr, zz, g, masking: bool = True):
        self.theta_v, self.phi_v, self.v = theta_v, phi_v, v
        self.cc, self.rr, self.zz, self.g = cc, rr, zz, g
        self.masking = bool(masking)


def _check_angle(name, theta, phi=0.0):
    if not np.isfinite(theta) or theta < 0 or theta > 90:
        raise InputError(f"render {name}", "a polar angle θ in [0°, 90°] (degrees)", f"{theta!r}")
    if not np.isfinite(phi):
        raise InputError(f"render {name}", "a finite azimuth φ (degrees)", f"{phi!r}")
    return min(float(theta), _MAX_THETA_DEG)


def prepare_view(material: Material, theta_v: float, phi_v: float, *, masking: bool = True,
                 step_px: float = 0.5) -> ViewCache:
    """Ray-march the view and gather attributes at the visible points (reusable for all lights).

    Parameters
    ----------
    theta_v, phi_v : view direction in degrees.
    masking : cast view rays through the height field (masking and parallax); False shades every
        pixel at its own surface point (a plain bump-mapped BRDF texture).
    step_px : march step in pixels (smaller: more exact crossings, slower).
    """
    tv = _check_angle("view", theta_v, phi_v)
    v = sph_to_vec_deg(tv, phi_v)
    hp = _height_px(material)
    H, W = hp.shape
    cc = np.empty((H, W), np.float64)
    rr = np.empty((H, W), np.float64)
    zz = np.empty((H, W), np.float64)
    rxy = math.hypot(v[0], v[1])
    dc, dr = (v[0] / rxy, -v[1] / rxy) if rxy > 1e-12 else (1.0, 0.0)
    tan_t = math.tan(math.radians(tv))
    attrs = _packed(material)
    g = np.empty((H, W, _NCH), np.float32)
    _view_march_k(H * W, hp, dc, dr, tan_t, float(hp.min()), float(hp.max()), float(step_px), bool(masking),
                  cc, rr, zz)
    _gather_k(H * W, attrs, cc, rr, g)
    return ViewCache(float(theta_v), float(phi_v), v, cc, rr, zz, g, masking)


def _shade_view(material: Material, vc: ViewCache, theta_l: float, phi_l: float, *, shadows: bool,
                subsurface, interreflection, step_px: float, shadow_softness_px: float) -> np.ndarray:
    tl = _check_angle("light", theta_l, phi_l)
    l = sph_to_vec_deg(tl, phi_l)
    hp = _height_px(material)
    H, W = hp.shape
    rxy = math.hypot(l[0], l[1])
    dlc, dlr = (l[0] / rxy, -l[1] / rxy) if rxy > 1e-12 else (1.0, 0.0)
    tan_l = math.tan(math.radians(tl))
    irr = np.empty((H, W), np.float32)
    out = np.empty((H, W, 3), np.float32)
    v = vc.v
    k = material.interreflection if interreflection is None else float(interreflection)
    kir = k * float(l[2]) if (k > 0 and l[2] > 0) else 0.0
    _shade_k(H * W, hp, float(hp.max()), vc.cc, vc.rr, vc.zz, vc.g, float(l[0]), float(l[1]), float(l[2]),
             float(v[0]), float(v[1]), float(v[2]), dlc, dlr, tan_l, float(step_px), bool(shadows),
             float(max(shadow_softness_px, 1e-3)), kir, bool(vc.masking), irr, out)
    use_sss = material.translucent if subsurface is None else bool(subsurface)
    if use_sss and material.translucency > 0 and max(material.subsurface_radius) > 0:
        # light entering the surface re-emerges blurred: replace the direct irradiance by its mix
        # with a per-channel Gaussian of it (red travels furthest), before it meets the albedo
        t = float(material.translucency)
        diff = vc.g[..., _DIFF:_DIFF + 3]
        for c in range(3):
            sig = material.subsurface_radius[c] * W
            if sig > 0:
                blurred = gaussian_filter(irr, sig, mode="wrap")
                out[..., c] += diff[..., c] * (t * (blurred - irr))
    return out.astype(np.float32, copy=False)


def render_image(material: Material, theta_l: float, phi_l: float, theta_v: float, phi_v: float, *,
                 shadows: bool = True, masking: bool = True, subsurface: bool | None = None,
                 interreflection: float | None = None, step_px: float = 0.5,
                 shadow_softness_px: float = 0.35) -> np.ndarray:
    """One rectified BTF image of ``material`` (linear float32 (H, W, 3), reflectance-factor units).

    Parameters
    ----------
    material : a :class:`Material` (see :func:`make_material`).
    theta_l, phi_l, theta_v, phi_v : light and view directions in degrees (θ ≤ 90°; values above
        89° are treated as 89°).
    shadows : cast shadows by marching the height field toward the light.
    masking : masking and parallax by casting view rays (False: every pixel shows its own point).
    subsurface : subsurface blur; None uses the material's default (on for translucent presets).
    interreflection : cavity inter-reflection strength; None uses the material's default.
    step_px : ray-march step in pixels (accuracy vs speed).
    shadow_softness_px : light-ray penetration depth (pixels of height) over which a shadow
        fades in; anti-aliases shadow edges (→0 gives hard binary shadows).
    """
    vc = prepare_view(material, theta_v, phi_v, masking=masking, step_px=step_px)
    return _shade_view(material, vc, theta_l, phi_l, shadows=shadows, subsurface=subsurface,
                       interreflection=interreflection, step_px=step_px, shadow_softness_px=shadow_softness_px)


def render_images(material: Material, light_angles_deg, view_angles_deg, *, shadows: bool = True,
                  masking: bool = True, subsurface: bool | None = None, interreflection: float | None = None,
                  step_px: float = 0.5, shadow_softness_px: float = 0.35, progress=None) -> np.ndarray:
    """A batch of images, one per (light, view) row: float32 (N, H, W, 3).

    ``light_angles_deg`` and ``view_angles_deg`` are (N, 2) arrays of (θ, φ) in degrees (one row
    of either may be broadcast). Pairs sharing a view reuse that view's ray march. Other options
    as :func:`render_image`; ``progress`` (a :class:`~btfstudio.core.progress.Progress`) is updated
    per image and may cancel.
    """
    la = np.atleast_2d(np.asarray(light_angles_deg, np.float64))
    va = np.atleast_2d(np.asarray(view_angles_deg, np.float64))
    if la.shape[-1] != 2 or va.shape[-1] != 2:
        raise InputError("render_images", "(N, 2) arrays of (θ, φ) in degrees",
                         f"shapes {la.shape} and {va.shape}")
    n = max(len(la), len(va))
    if len(la) not in (1, n) or len(va) not in (1, n):
        raise InputError("render_images", "equal numbers of light and view directions",
                         f"{len(la)} lights and {len(va)} views")
    la = np.broadcast_to(la, (n, 2))
    va = np.broadcast_to(va, (n, 2))
    H, W = material.shape
    out = np.empty((n, H, W, 3), np.float32)
    keys = [tuple(r) for r in va]
    order = sorted(range(n), key=lambda k: keys[k])
    vc = None
    done = 0
    for k in order:
        if vc is None or (vc.theta_v, vc.phi_v) != keys[k]:
            vc = prepare_view(material, keys[k][0], keys[k][1], masking=masking, step_px=step_px)
        out[k] = _shade_view(material, vc, la[k, 0], la[k, 1], shadows=shadows, subsurface=subsurface,
                             interreflection=interreflection, step_px=step_px,
                             shadow_softness_px=shadow_softness_px)
        done += 1
        if progress is not None:
            progress.update(done, n, "rendering")
    return out
