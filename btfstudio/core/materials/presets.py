"""The procedural presets: each a periodic height field with albedo and reflectance maps.

Every map is a function of the continuous sample position (see :mod:`.noise`), so a preset is the
same surface at any size; analytic patterns are supersampled and box-filtered to the pixel grid.
Heights are in sample widths (think of a 5 cm sample: 0.01 is 0.5 mm).
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from .material import Material
from .noise import box_down, grid, smoothstep, spectral_noise, voronoi

__all__ = ["PRESETS", "DESCRIPTIONS", "make_material"]


def _ss(size: int) -> int:
    """Supersampling factor for analytic patterns (≥ 256 samples per sample width)."""
    return int(min(8, max(1, math.ceil(256 / max(int(size), 1)))))


def _fract(a):
    return a - np.floor(a)


def _mix(a, b, t):
    t = np.asarray(t)[..., None] if np.ndim(t) == 2 else t
    return np.asarray(a) * (1 - t) + np.asarray(b) * t


# --------------------------------------------------------------------------- presets

def _leather(N, seed):
    s = _ss(N)
    M = N * s
    n_cells = 260
    cell = 1.0 / math.sqrt(n_cells)
    f1, f2, idx, vals = voronoi(N, seed, 11, n_cells, supersample=s, jitter=1.0)
    edge = f2 - f1
    plateau = smoothstep(0.0, 0.35 * cell, edge) ** 0.6
    dome = np.sqrt(np.clip(1.0 - (f1 / (1.1 * cell)) ** 2, 0.0, 1.0))
    # coarse crease network (the large-scale grain of hides), meandering
    wig = spectral_noise(M, seed, 16, beta=2.0, f_min=4, f_max=30)
    g1, g2, _, _ = voronoi(N, seed, 14, 30, supersample=s)
    crease = 1.0 - smoothstep(0.0, 0.025, g2 - g1 + 0.006 * wig)
    wrinkle = spectral_noise(M, seed, 12, beta=3.0, f_min=2, f_max=20)
    fine = spectral_noise(M, seed, 13, beta=1.0, f_min=40, f_max=200)
    h = (0.0060 * plateau * (0.8 + 0.2 * vals[idx]) + 0.0016 * dome * plateau
         - 0.0045 * crease + 0.0014 * wrinkle + 0.00012 * fine)
    mottle = spectral_noise(M, seed, 15, beta=2.5, f_min=1, f_max=30)
    base = np.array([0.155, 0.068, 0.030])  # tan-brown aniline leather
    shade = ((0.72 + 0.28 * plateau) * (1.0 - 0.3 * crease) * (1 + 0.10 * mottle)
             * (0.93 + 0.14 * vals[idx]))
    albedo = np.clip(base * shade[..., None], 0, 1)
    spec = 0.025 + 0.03 * plateau * (1 - crease)
    rough = 0.6 - 0.22 * plateau
    return dict(height=box_down(h, s), albedo=box_down(albedo, s), specular=box_down(spec, s),
                roughness=box_down(rough, s), tangent_deg=0.0)


def _fabric(N, seed):
    s = _ss(N)
    M = N * s
    x, y = grid(N, s)
    n = 14  # threads per sample width (even: the weave repeat is two threads)
    u, v = x * n, y * n
    iu, iv = np.floor(u), np.floor(v)
    fu, fv = _fract(u) - 0.5, _fract(v) - 0.5
    par_u = np.where(np.mod(iu, 2) == 0, 1.0, -1.0)
    par_v = np.where(np.mod(iv, 2) == 0, 1.0, -1.0)
    half = 0.44
    r = 0.009   # yarn half-thickness (height)
    a = 0.008   # undulation amplitude of the yarn centre line
    pw = np.sqrt(np.clip(1 - (fu / half) ** 2, 0, 1))
    pf = np.sqrt(np.clip(1 - (fv / half) ** 2, 0, 1))
    zw = a * np.cos(np.pi * (v - 0.5)) * par_u
    zf = -a * np.cos(np.pi * (u - 0.5)) * par_v
    # twisted yarn: diagonal striations and fuzz
    tw = np.sin(2 * np.pi * (v * 4.0 + fu * 1.6))
    tf = np.sin(2 * np.pi * (u * 4.0 - fv * 1.6))
    fuzz = spectral_noise(M, seed, 21, beta=1.0, f_min=60, f_max=220)
    top_w = np.where(pw > 0, zw + r * pw + 0.0007 * tw * pw, -1.0)
    top_f = np.where(pf > 0, zf + r * pf + 0.0007 * tf * pf, -1.0)
    # fibres: fine streaks along each yarn
    fib_w = spectral_noise(M, seed, 23, beta=1.0, f_min=30, f_max=220, stretch=(1.0, 6.0))
    fib_f = spectral_noise(M, seed, 24, beta=1.0, f_min=30, f_max=220, stretch=(6.0, 1.0))
    floor = -0.016
    warp_on = top_w >= top_f
    h = np.maximum(np.maximum(top_w, top_f), floor) + 0.0003 * fuzz
    gap = (pw <= 0) & (pf <= 0)
    # colours: indigo warp, ecru weft, with yarn-to-yarn dye variation
    rng = np.random.default_rng([seed, 22])
    dye_w = 0.85 + 0.3 * rng.random(n)
    dye_f = 0.9 + 0.2 * rng.random(n)
    warp_col = np.array([0.035, 0.06, 0.19])[None, None, :] * dye_w[iu.astype(int) % n][..., None]
    weft_col = np.array([0.62, 0.56, 0.44])[None, None, :] * dye_f[iv.astype(int) % n][..., None]
    stri_w = (1 + 0.15 * tw + 0.12 * fib_w)[..., None]
    stri_f = (1 + 0.10 * tf + 0.08 * fib_f)[..., None]
    col = np.where(warp_on[..., None], warp_col * stri_w, weft_col * stri_f)
    col = np.where(gap[..., None], 0.015, col)
    albedo = np.clip(col, 0, 1)
    tangent = np.where(warp_on, 90.0, 0.0)
    # tangent as doubled-angle vector for box filtering, then back
    t2c = box_down(np.cos(np.radians(2 * tangent)), s)
    t2s = box_down(np.sin(np.radians(2 * tangent)), s)
    tangent_deg = np.degrees(0.5 * np.arctan2(t2s, t2c))
    return dict(height=box_down(h, s), albedo=box_down(albedo, s), specular=0.05,
                roughness=0.22, roughness_y=0.6, tangent_deg=tangent_deg,
                description="plain-weave cotton: indigo warp over ecru weft, twisted yarns")


def _wool(N, seed):
    s = _ss(N)
    M = N * s
    x, y = grid(N, s)
    nc, nr = 7, 9   # stitches per sample width (wales, courses)
    cw, ch = 1.0 / nc, 1.0 / nr
    cx, cy = np.floor(x / cw), np.floor(y / ch)
    lx, ly = (x / cw - cx - 0.5) * cw, (y / ch - cy - 0.5) * ch  # position in the cell, sample units
    hmax = np.full(x.shape, -1.0)
    ang_best = np.zeros(x.shape)
    a_len = 0.60 * ch
    b_wid = 0.25 * cw
    lean = math.atan2(ch, 0.45 * cw)  # leg direction angle from +x (right leg)
    rng = np.random.default_rng([seed, 31])
    jit = rng.normal(0, 0.04, size=(nr, nc, 2, 2))
    for dv in (-1, 0, 1):
        for du in (-1, 0, 1):
            for side, (ox, ang) in enumerate(((-0.22 * cw, math.pi - lean), (0.22 * cw, lean))):
                ci = (cx + du).astype(int) % nc
                ri = (cy + dv).astype(int) % nr
                jx = jit[ri, ci, side, 0] * cw
                jy = jit[ri, ci, side, 1] * ch
                px = lx - (du * cw + ox + jx)
                py = ly - (dv * ch + 0.08 * ch + jy)
                ca, sa = math.cos(ang), math.sin(ang)
                along = px * ca + py * sa
                across = -px * sa + py * ca
                rho2 = (along / a_len) ** 2 + (across / b_wid) ** 2
                prof = np.sqrt(np.clip(1 - rho2, 0, 1)) ** 0.7
                ply = np.sin(2 * np.pi * (along / a_len * 2.6 + across / b_wid * 0.9))
                z = np.where(rho2 < 1, 0.024 * prof + 0.0012 * ply * prof, -1.0)
                better = z > hmax
                hmax = np.where(better, z, hmax)
                ang_best = np.where(better, ang, ang_best)
    floor = -0.004
    core = hmax > floor
    h = np.maximum(hmax, floor)
    fuzz = spectral_noise(M, seed, 32, beta=1.2, f_min=40, f_max=220)
    halo = spectral_noise(M, seed, 33, beta=2.0, f_min=8, f_max=60)
    h = h + 0.0012 * fuzz + 0.0006 * halo
    mottle = spectral_noise(M, seed, 34, beta=2.5, f_min=1, f_max=12)
    base = np.array([0.30, 0.026, 0.022])  # madder red
    yarn = (0.85 + 0.15 * np.clip(hmax, 0, None) / 0.024) * (1 + 0.08 * mottle) * (1 + 0.05 * fuzz)
    albedo = np.clip(base * yarn[..., None], 0, 1)
    albedo = np.where(core[..., None], albedo, base * 0.35)
    tdeg = np.degrees(ang_best)
    t2c = box_down(np.cos(np.radians(2 * tdeg)), s)
    t2s = box_down(np.sin(np.radians(2 * tdeg)), s)
    return dict(height=box_down(h, s), albedo=box_down(albedo, s), specular=0.02, roughness=0.45,
                roughness_y=0.85, tangent_deg=np.degrees(0.5 * np.arctan2(t2s, t2c)),
                translucent=True, subsurface_radius=(0.012, 0.007, 0.005), translucency=0.55,
                description="hand-knitted wool, stockinette stitch: V-shaped loops of fuzzy, translucent yarn")


def _wood(N, seed):
    s = _ss(N)
    M = N * s
    x, y = grid(N, s)
    n_rings = 9
    warp = spectral_noise(M, seed, 41, beta=3.0, f_min=1, f_max=6, stretch=(4.0, 1.0))
    g = y * n_rings + 0.45 * warp + 0.25 * np.sin(2 * np.pi * x + 0.7 * warp) + 0.1 * np.sin(4 * np.pi * x + 1.0)
    ring = _fract(g)
    late = smoothstep(0.50, 0.82, ring) * (1 - smoothstep(0.93, 1.0, ring))
    streak = spectral_noise(M, seed, 42, beta=1.5, f_min=8, f_max=160, stretch=(10.0, 1.0))
    pores_n = spectral_noise(M, seed, 43, beta=0.0, f_min=40, f_max=220, stretch=(7.0, 1.0))
    pores = smoothstep(1.1, 1.9, pores_n) * (1 - 0.6 * late)
    early_c = np.array([0.62, 0.38, 0.19])
    late_c = np.array([0.30, 0.135, 0.055])
    col = _mix(early_c, late_c, late) * (1 + 0.09 * streak)[..., None]
    col = col * (1 - 0.55 * pores)[..., None]
    albedo = np.clip(col, 0, 1)
    h = 0.0005 * late - 0.0014 * pores + 0.00015 * streak
    # grain direction: along the iso-lines of the ring function
    H = M
    gy_, gx_ = np.gradient(g)            # per sample, rows then columns
    dgdx, dgdy = gx_ * H, -gy_ * H       # +y is up
    tangent = np.degrees(np.arctan2(-dgdx, dgdy))  # perpendicular to ∇g
    t2c = box_down(np.cos(np.radians(2 * tangent)), s)
    t2s = box_down(np.sin(np.radians(2 * tangent)), s)
    tangent_deg = np.degrees(0.5 * np.arctan2(t2s, t2c))
    spec = 0.06 * (1 - 0.5 * box_down(pores, s))
    return dict(height=box_down(h, s), albedo=box_down(albedo, s), specular=spec, roughness=0.09,
                roughness_y=0.22, tangent_deg=tangent_deg,
                description="lacquered oak: growth rings and pores under a glossy, grain-aligned coat")


def _plaster(N, seed):
    s = _ss(N)
    M = N * s
    base_n = spectral_noise(M, seed, 51, beta=2.4, f_min=2, f_max=220)
    splat_n = spectral_noise(M, seed, 52, beta=3.0, f_min=3, f_max=30)
    splat = smoothstep(0.15, 0.55, splat_n)
    f1, f2, idx, vals = voronoi(N, seed, 53, 300, supersample=s)
    rp = 0.012
    pit = np.where(vals[idx] < 0.35, np.clip(1 - (f1 / rp) ** 2, 0, 1), 0.0)
    grit = spectral_noise(M, seed, 54, beta=0.5, f_min=80, f_max=240)
    h = 0.0045 * base_n + 0.006 * splat - 0.005 * pit + 0.0003 * grit
    tone = spectral_noise(M, seed, 55, beta=2.0, f_min=1, f_max=20)
    col = np.array([0.80, 0.775, 0.725]) * ((1 + 0.04 * tone) * (1 - 0.25 * pit) * (1 + 0.03 * grit))[..., None]
    return dict(height=box_down(h, s), albedo=box_down(np.clip(col, 0, 1), s), specular=0.015,
                roughness=0.9, tangent_deg=0.0,
                description="trowelled lime plaster: stochastic relief with knock-down splats and pits")


def _foil(N, seed):
    s = _ss(N)
    M = N * s
    x, y = grid(N, s)
    n = 9
    a = _fract(x * n + y * n) - 0.5
    b = _fract(x * n - y * n) - 0.5
    d = np.maximum(np.abs(a), np.abs(b))            # 0 at a diamond's centre, 0.5 on its rim
    pillow = np.cos(np.pi * np.clip(d, 0, 0.5)) ** 0.8  # rounded quilt: slopes steepest at the rim
    dot = np.clip(1 - (np.hypot(a, b) / 0.13) ** 2, 0, 1) ** 0.5
    crinkle = 1 - np.abs(spectral_noise(M, seed, 61, beta=2.2, f_min=4, f_max=90))
    h = 0.011 * pillow - 0.004 * dot + 0.0016 * crinkle
    col = np.array([0.91, 0.90, 0.86])
    albedo = np.broadcast_to(col, x.shape + (3,))
    return dict(height=box_down(h, s), albedo=box_down(albedo, s), specular=0.95, roughness=0.10,
                roughness_y=0.17, tangent_deg=0.0, metallic=1.0,
                description="embossed aluminium foil: quilted diamonds with crinkles, glossy metal")


def _lambertian(N, seed):
    s = _ss(N)
    M = N * s
    bumps = spectral_noise(M, seed, 71, beta=3.0, f_min=2, f_max=40)
    rough = spectral_noise(M, seed, 72, beta=1.5, f_min=20, f_max=120)
    h = 0.004 * bumps + 0.0006 * rough
    tone = spectral_noise(M, seed, 73, beta=2.0, f_min=1, f_max=16)
    tint = spectral_noise(M, seed, 74, beta=2.0, f_min=1, f_max=8)
    col = np.stack([0.62 + 0.10 * tone + 0.04 * tint, 0.60 + 0.10 * tone, 0.56 + 0.10 * tone - 0.04 * tint], -1)
    return dict(height=box_down(h, s), albedo=box_down(np.clip(col, 0.05, 0.95), s), specular=0.0,
                roughness=1.0, tangent_deg=0.0, interreflection=0.0,
                description="matte Lambertian test surface: rough diffuse relief, no specular lobe")


_BUILDERS = {"leather": _leather, "fabric": _fabric, "wool": _wool, "wood": _wood, "plaster": _plaster,
             "foil": _foil, "lambertian": _lambertian}

PRESETS = tuple(_BUILDERS)

#: one line per preset saying what it imitates
DESCRIPTIONS = {
    "leather": "full-grain leather: polished cells of grain between dark creases",
    "fabric": "plain-weave cotton: indigo warp over ecru weft, twisted yarns",
    "wool": "hand-knitted wool, stockinette stitch: V-shaped loops of fuzzy, translucent yarn",
    "wood": "lacquered oak: growth rings and pores under a glossy, grain-aligned coat",
    "plaster": "trowelled lime plaster: stochastic relief with knock-down splats and pits",
    "foil": "embossed aluminium foil: quilted diamonds with crinkles, glossy metal",
    "lambertian": "matte Lambertian test surface: rough diffuse relief, no specular lobe",
}


def make_material(preset: str, size: int = 128, seed: int = 0, *, relief: float = 1.0) -> Material:
    """A preset material at ``size``×``size`` pixels, deterministic in (preset, seed, size).

    Parameters
    ----------
    preset : one of :data:`PRESETS`.
    size : pixels per sample width (8 ... 4096). The same (preset, seed) at another size is the
        same surface at another sampling.
    seed : random seed of the stochastic parts.
    relief : height multiplier (0 gives a flat sample with the same reflectance maps).
    """
    if preset not in _BUILDERS:
        raise InputError("material preset", f"one of {', '.join(PRESETS)}", repr(preset))
    size = int(size)
    if not 8 <= size <= 4096:
        raise InputError("material size", "8 ... 4096 pixels", str(size))
    d = dict(_BUILDERS[preset](size, int(seed)))
    d["height"] = np.asarray(d["height"], np.float64) * float(relief)
    d["height"] -= d["height"].mean()  # the reference plane z = 0 is the mean surface
    desc = d.pop("description", DESCRIPTIONS[preset])
    mat = Material.from_maps(d.pop("height"), np.clip(d.pop("albedo"), 0, 1), preset=preset, seed=seed,
                             description=desc, interreflection=d.pop("interreflection", 1.0), **d)
    return mat


