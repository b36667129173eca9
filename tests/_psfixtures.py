"""Photometric-stereo fixture folders written by the tests themselves (DiLiGenT, Seitz, CSV layouts).

The scene: a spherical cap (radius 1.5× the disc it covers, so no normal tilts beyond 42°) on a flat
ground, seen head-on, under ``n`` lights within 45° of the view (no attached shadows on the cap), with
a per-channel albedo pattern and per-light RGB intensities. Everything is known: normals, heights,
mask, radiance per unit light.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def scene(h: int = 40, w: int = 44, n: int = 12, seed: int = 0, max_theta: float = 45.0):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    r = 0.4 * min(h, w)
    X = (xx - (w - 1) / 2) / r
    Y = -(yy - (h - 1) / 2) / r                        # y up
    d2 = X ** 2 + Y ** 2
    mask = d2 < 1.0
    R = 1.5
    nz = np.sqrt(np.maximum(R * R - d2, 1e-9))
    normals = np.where(mask[..., None], np.stack([X, Y, nz], -1) / R, [0.0, 0.0, 1.0])
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    height = np.where(mask, (nz - np.sqrt(R * R - 1.0)) * r, 0.0)       # pixel units
    albedo = np.stack([0.75 + 0.1 * np.sin(xx / 5), 0.55 + 0.1 * np.cos(yy / 4), np.full((h, w), 0.4)], -1)
    th = np.radians(rng.uniform(10.0, max_theta, n))
    ph = rng.uniform(0, 2 * np.pi, n)
    L = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], 1)
    inten = rng.uniform(0.6, 1.4, (n, 3))
    shade = np.maximum(np.einsum("hwk,nk->nhw", normals, L), 0.0)
    radiance = shade[..., None] * albedo[None]                            # per unit light
    return {"normals": normals, "mask": mask, "height": height, "lights": L, "intensities": inten,
            "radiance": radiance, "albedo": albedo}


def _png16(path: Path, rgb01: np.ndarray) -> None:
    q = np.round(np.clip(rgb01, 0, 1) * 65535).astype(np.uint16)
    cv2.imwrite(str(path), cv2.cvtColor(q, cv2.COLOR_RGB2BGR))


def _png_srgb8(path: Path, rgb01: np.ndarray) -> None:
    from btfstudio.core.colour import to_srgb8
    cv2.imwrite(str(path), cv2.cvtColor(to_srgb8(rgb01), cv2.COLOR_RGB2BGR))


def observed(sc, scale: float = 0.8):
    """The images as a camera records them (radiance × intensity), scaled so the brightest is ``scale``."""
    I = sc["radiance"] * sc["intensities"][:, None, None, :]
    s = scale / I.max()
    return I * s, sc["intensities"] * s


def write_diligent(folder: Path, sc, *, normals_as: str = "mat", bits: int = 16) -> Path:
    import scipy.io as sio
    folder.mkdir(parents=True)
    imgs, inten = observed(sc)
    names = [f"{k + 1:03d}.png" for k in range(len(imgs))]
    for k, nm in enumerate(names):
        (_png16 if bits == 16 else _png_srgb8)(folder / nm, imgs[k])
    (folder / "filenames.txt").write_text("\n".join(names) + "\n")
    (folder / "light_directions.txt").write_text("".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in sc["lights"]))
    (folder / "light_intensities.txt").write_text("".join(f"{r!r} {g!r} {b!r}\n" for r, g, b in inten.tolist()))
    cv2.imwrite(str(folder / "mask.png"), sc["mask"].astype(np.uint8) * 255)
    gt = np.where(sc["mask"][..., None], sc["normals"], 0.0)
    if normals_as == "mat":
        sio.savemat(str(folder / "Normal_gt.mat"), {"Normal_gt": gt})
    else:
        np.savetxt(folder / "normal.txt", gt.reshape(-1, 3))
    return folder


def write_seitz(root: Path, sc, name: str = "cap") -> Path:
    """psmImages layout: root/lights.txt (count line, then vectors scaled by the grey intensity),
    root/NAME/NAME.k.tga (8-bit sRGB) and NAME.mask.tga."""
    from PIL import Image

    from btfstudio.core.colour import to_srgb8
    folder = root / name
    folder.mkdir(parents=True)
    grey = sc["intensities"].mean(axis=1)
    I = sc["radiance"] * grey[:, None, None, None]
    s = 0.8 / I.max()
    for k in range(len(I)):
        Image.fromarray(to_srgb8(I[k] * s)).save(folder / f"{name}.{k}.tga")
    Image.fromarray(sc["mask"].astype(np.uint8) * 255).save(folder / f"{name}.mask.tga")
    v = sc["lights"] * (grey * s)[:, None]          # length = the intensity as recorded
    (root / "lights.txt").write_text(f"{len(v)}\n" + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in v.tolist()))
    return folder


def write_csv(folder: Path, sc) -> Path:
    folder.mkdir(parents=True)
    imgs, inten = observed(sc)
    rows = ["file,x,y,z,r,g,b"]
    for k in range(len(imgs)):
        nm = f"img_{k:02d}.png"
        _png16(folder / nm, imgs[k])
        x, y, z = sc["lights"][k].tolist()
        r, g, b = inten[k].tolist()
        rows.append(f"{nm},{x!r},{y!r},{z!r},{r!r},{g!r},{b!r}")
    (folder / "lights.csv").write_text("\n".join(rows) + "\n")
    cv2.imwrite(str(folder / "mask.png"), sc["mask"].astype(np.uint8) * 255)
    np.save(folder / "normals.npy", np.where(sc["mask"][..., None], sc["normals"], 0.0))
    return folder
