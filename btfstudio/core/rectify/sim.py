"""Synthetic raw frames of the holder with known homographies: the ground truth for rectification.

A pinhole camera at distance ``distance_mm`` looks at the holder from the view direction (θv, φv) (the
sample rotates under the camera, so the holder turns in the image with φv); a small random pose error
(``jitter_mm``, ``jitter_deg``) makes the true homography differ from the nominal one, like a real rig.
Frames are rendered from a :func:`~btfstudio.core.rectify.holder.render_holder` texture, pre-filtered for the
frame's minification (no texture aliasing), supersampled and box-averaged (pixel area integration),
blurred by the lens PSF and given shot and read noise.

Used by the rectification benchmark, tests and demo; the hardware simulator has its own camera.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from .. import atomic
from .holder import HolderSpec, render_holder

__all__ = ["camera_homography", "render_frame", "write_session", "read_journal", "camera_matrix"]


def camera_matrix(width: int = 2000, height: int = 1500, focal_px: float = 4200.0) -> np.ndarray:
    """The synthetic camera's intrinsics K (the ones :func:`camera_homography` uses)."""
    return np.array([[focal_px, 0, width / 2 - 0.5], [0, focal_px, height / 2 - 0.5], [0, 0, 1]])


def camera_homography(theta_v_deg: float, phi_v_deg: float, *, width: int = 2000, height: int = 1500,
                      focal_px: float = 4200.0, distance_mm: float = 700.0, jitter_mm: float = 0.0,
                      jitter_deg: float = 0.0, seed: int | None = 0) -> np.ndarray:
    """Holder mm -> raw px homography of the synthetic camera (3x3, H[2,2] = 1)."""
    rng = np.random.default_rng(seed)
    th, ph = math.radians(theta_v_deg), math.radians(phi_v_deg)
    v = np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
    C = distance_mm * v + (rng.normal(0, jitter_mm, 3) if jitter_mm > 0 else 0)
    target = np.zeros(3) + (np.r_[rng.normal(0, jitter_mm, 2), 0] if jitter_mm > 0 else 0)
    f = target - C
    f /= np.linalg.norm(f)
    r0 = np.array([-math.sin(ph), math.cos(ph), 0.0])
    r = r0 - (r0 @ f) * f
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    R = np.stack([r, d, f])          # rows: camera x (right), y (down), z (forward)
    if jitter_deg > 0:
        a = np.radians(rng.normal(0, jitter_deg, 3))
        Rx = cv2.Rodrigues(a)[0]
        R = Rx @ R
    K = np.array([[focal_px, 0, width / 2 - 0.5], [0, focal_px, height / 2 - 0.5], [0, 0, 1]])
    H = K @ np.column_stack([R[:, 0], R[:, 1], -R @ C])
    return H / H[2, 2]


def render_frame(texture: np.ndarray, T: np.ndarray, H: np.ndarray, *, width: int = 2000, height: int = 1500,
                 supersample: int = 2, psf_px: float = 0.5, read_noise: float = 0.002, full_well: float = 4000.0,
                 illumination: float = 1.0, background: float = 0.02, seed: int = 0, cfa: bool = False,
                 channel_gains=(0.55, 1.0, 0.75), lens=None) -> np.ndarray:
    """Render one raw frame (H, W, 3) float32 in [0, 1] (clipped at 1 = saturation).

    Parameters
    ----------
    texture, T : from :func:`render_holder` (texture (N, N, 3) or (N, N); T: holder mm -> texture px)
    H : holder mm -> raw px
    supersample : int
        Sub-pixels per raw pixel side (pixel-area integration).
    psf_px : float
        Gaussian lens blur sigma in raw px.
    read_noise : float
        Gaussian read noise sigma (in units of the white level).
    full_well : float
        Electrons at the white level (shot noise: Poisson with this scale); 0 = no shot noise.
    illumination : float
        Scene radiance scale.
    background : float
        Radiance of what surrounds the holder.
    cfa : bool
        Sample through an RGGB Bayer mosaic with ``channel_gains`` (noise per photosite) and demosaic it
        again with :func:`btfstudio.core.rectify.raw.demosaic_bilinear`, as a decoded raw frame would be.
    lens : LensModel, optional
        Radial and tangential lens distortion (:mod:`btfstudio.core.rectify.lens`): ``H`` maps to the
        ideal pinhole pixels, and each raw pixel shows what the ideal camera sees at its undistorted
        position (the holder's straight edges come out bent).
    """
    rng = np.random.default_rng(seed)
    tex = np.asarray(texture, np.float32)
    # render only the holder's bounding box at a supersampling fine enough for its worst minification
    n_tex = tex.shape[0]
    Tinv = np.linalg.inv(T)
    edge = np.array([[-0.5, -0.5], [n_tex - 0.5, -0.5], [n_tex - 0.5, n_tex - 0.5], [-0.5, n_tex - 0.5]])
    from .frame import apply_h
    quad = apply_h(H @ Tinv, edge)
    distorted = lens is not None and not lens.identity
    if distorted:   # the bounding box of the bent outline: distort points along the texture's edges
        t = np.linspace(0, 1, 33)[:, None]
        ring = np.concatenate([edge[i] + t * (edge[(i + 1) % 4] - edge[i]) for i in range(4)])
        quad = lens.distort_points(apply_h(H @ Tinv, ring))
    x0 = int(max(0, math.floor(quad[:, 0].min()) - 4))
    y0 = int(max(0, math.floor(quad[:, 1].min()) - 4))
    x1 = int(min(width, math.ceil(quad[:, 0].max()) + 5))
    y1 = int(min(height, math.ceil(quad[:, 1].max()) + 5))
    img = np.full((height, width) + tex.shape[2:], background, np.float32)
    if x1 > x0 and y1 > y0:
        bw, bh = x1 - x0, y1 - y0
        Mraw = T @ np.linalg.inv(H) @ np.array([[1.0, 0, x0], [0, 1.0, y0], [0, 0, 1]])   # bbox px -> tex px
        g = np.linspace(0, 1, 9)
        pts = np.array([[x, y] for x in g for y in g]) * [bw - 1, bh - 1]
        from .frame import _jacobian_at
        scale = float(np.max(_jacobian_at(Mraw, pts)))
        ss = int(np.clip(math.ceil(scale / 1.5), max(1, int(supersample)), 8))
        S = np.array([[1.0 / ss, 0, 0.5 / ss - 0.5], [0, 1.0 / ss, 0.5 / ss - 0.5], [0, 0, 1]])
        M = Mraw @ S
        minif = scale / ss
        if minif > 1.0:
            tex = cv2.GaussianBlur(tex, (0, 0), 0.5 * math.sqrt(minif ** 2 - 1))
        if distorted:
            from .lens import distorted_sample_map
            mx, my = distorted_sample_map(lens, x0, y0, bw, bh, ss)
            # ideal raw px -> texture px
            Mt = T @ np.linalg.inv(H)
            den = Mt[2, 0] * mx + Mt[2, 1] * my + Mt[2, 2]
            tx = ((Mt[0, 0] * mx + Mt[0, 1] * my + Mt[0, 2]) / den).astype(np.float32)
            ty = ((Mt[1, 0] * mx + Mt[1, 1] * my + Mt[1, 2]) / den).astype(np.float32)
            big = cv2.remap(tex, tx, ty, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                            borderValue=(background,) * 4)
        else:
            big = cv2.warpPerspective(tex, M, (bw * ss, bh * ss), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                      borderMode=cv2.BORDER_CONSTANT, borderValue=(background,) * 4)
        img[y0:y1, x0:x1] = cv2.resize(big, (bw, bh), interpolation=cv2.INTER_AREA) if ss > 1 else big
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[2] == 1:
        img = np.repeat(img, 3, axis=2)
    img = img * np.float32(illumination)
    if psf_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), psf_px)
    img = np.clip(img, 0, None)
    if cfa:
        from .raw import demosaic_bilinear
        hh, ww = img.shape[:2]
        pat = np.array([[0, 1], [3, 2]])
        colors = np.tile(pat, ((hh + 1) // 2, (ww + 1) // 2))[:hh, :ww]
        ch = np.where(colors == 3, 1, colors)
        g = np.asarray(channel_gains, np.float32)
        m = np.take_along_axis(img, ch[..., None], axis=2)[..., 0] * g[ch]
        if full_well > 0:
            m = rng.poisson(m * full_well).astype(np.float32) / np.float32(full_well)
        if read_noise > 0:
            m = m + rng.normal(0, read_noise, m.shape).astype(np.float32)
        m = np.clip(m, 0, 1)
        return np.clip(demosaic_bilinear(m, colors), 0, 1).astype(np.float32)
    if full_well > 0:
        img = rng.poisson(img * full_well).astype(np.float32) / np.float32(full_well)
    if read_noise > 0:
        img = img + rng.normal(0, read_noise, img.shape).astype(np.float32)
    return np.clip(img, 0, 1).astype(np.float32)


def write_session(path, views_deg, *, lights_deg=((0.0, 0.0),), spec: HolderSpec = HolderSpec(),
                  sample_image=None, markers: bool = True, width: int = 1000, height: int = 750,
                  focal_px: float = 2100.0, px_per_mm: float = 8.0, jitter_mm: float = 1.0,
                  jitter_deg: float = 0.3, seed: int = 0, fmt: str = "tiff", progress=None, **render_kw) -> Path:
    """Write a synthetic capture session: ``frames/NNNNN.tiff`` (16-bit linear) and ``journal.jsonl``.

    Each journal line is a frame record ``{"index", "theta_v", "phi_v", "theta_l", "phi_l", "file",
    "truth": {"homography": [[...]]}, "nominal_homography": [[...]]}`` in the shape of the capture
    engine's records. ``session.json`` holds the view and light angle lists and the holder spec.
    """
    from ..imageio import write_png8
    path = Path(path)
    (path / "frames").mkdir(parents=True, exist_ok=True)
    tex, T = render_holder(spec, sample_image, px_per_mm, markers=markers)
    tex = tex.mean(axis=2) if sample_image is None else tex
    views = np.asarray(views_deg, float).reshape(-1, 2)
    lights = np.asarray(lights_deg, float).reshape(-1, 2)
    atomic.write_json(path / "session.json", {"views": views.tolist(), "lights": lights.tolist(),
                                              "holder": spec.to_dict(), "synthetic": True})
    lines = []
    idx = 0
    n = len(views) * len(lights)
    for vi, (tv, pv) in enumerate(views):
        Hn = camera_homography(tv, pv, width=width, height=height, focal_px=focal_px)
        Ht = camera_homography(tv, pv, width=width, height=height, focal_px=focal_px, jitter_mm=jitter_mm,
                               jitter_deg=jitter_deg, seed=seed * 100003 + vi)
        for li, (tl, pl) in enumerate(lights):
            illum = render_kw.pop("illumination", None)
            shade = 0.3 + 0.7 * math.cos(math.radians(tl))
            img = render_frame(tex, T, Ht, width=width, height=height, illumination=shade if illum is None else illum,
                               seed=seed * 7919 + idx, **render_kw)
            name = f"frames/{idx:05d}.{'tiff' if fmt == 'tiff' else 'png'}"
            q = np.round(np.clip(img, 0, 1) * 65535).astype(np.uint16)
            if fmt == "tiff":
                import tifffile
                with atomic.atomic_path(path / name, durable=False) as tmp:
                    tifffile.imwrite(str(tmp), q, photometric="rgb")
            else:
                write_png8(path / name, q)
            rec = {"index": idx, "theta_v": float(tv), "phi_v": float(pv), "theta_l": float(tl), "phi_l": float(pl),
                   "file": name, "truth": {"homography": Ht.tolist()}, "nominal_homography": Hn.tolist()}
            lines.append(json.dumps(rec))
            idx += 1
            if progress is not None:
                progress.update(idx, n, f"frame {idx}/{n}")
    atomic.write_text(path / "journal.jsonl", "\n".join(lines) + "\n")
    return path


def read_journal(path) -> list[dict]:
    """Frame records of a session folder's ``journal.jsonl`` (one JSON object per line; a torn last line
    from a capture still being written is ignored)."""
    from ..errors import InputError
    f = Path(path) / "journal.jsonl"
    if not f.exists():
        raise InputError(path, "a capture session folder with journal.jsonl", "no journal.jsonl")
    out = []
    lines = f.read_text().splitlines()
    for k, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except ValueError:
            if k == len(lines) - 1:
                break
            raise InputError(f, "one JSON object per line", f"line {k + 1} unparsable")
        if isinstance(rec, dict) and "file" in rec:
            out.append(rec)
    return out
