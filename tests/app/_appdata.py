"""Test data of the GUI tests (importable by the test modules; the fixtures are in conftest.py)."""
from __future__ import annotations

import numpy as np


def pixel_value(v, l, y, x, c):
    """The value the tiny dataset holds at [view v, light l, row y, col x, channel c]."""
    return np.float32(0.01 * v + 0.001 * l + 1e-5 * (y * 16 + x) + 0.1 * c)


def bumpy_dataset(path, size: int = 48, seed: int = 7):
    """A small shaded height-field BTF (sparse × sparse) that looks like a material, for screenshots.

    Lambertian plus a Blinn-Phong lobe over a random bumpy surface seen orthographically; deterministic
    for a seed. Only test data: the real renderer is :mod:`btfstudio.core.materials`.
    """
    from btfstudio.core.geometry import sparse
    from btfstudio.core.store import create_dataset
    rng = np.random.default_rng(seed)
    vs, ls = sparse(), sparse()
    n = size
    yy, xx = np.mgrid[0:n, 0:n] / n
    h = np.zeros((n, n))
    for _ in range(14):
        cx, cy, r = rng.random(), rng.random(), 0.06 + 0.1 * rng.random()
        h += np.exp(-(((xx - cx) ** 2 + (yy - cy) ** 2) / r ** 2))
    gy, gx = np.gradient(h * 6.0 / n * n / 8)
    normal = np.stack([-gx, gy, np.ones_like(h)], axis=-1)     # +y up = decreasing row
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    albedo = np.stack([0.55 + 0.2 * h / h.max(), 0.35 + 0.1 * np.sin(9 * xx), 0.25 + 0 * h], -1)
    with create_dataset(path, vs, ls, n, n, material="bumpy (test)") as ds:
        for v in range(len(vs)):
            for l in range(len(ls)):
                wl, wv = ls.vectors[l], vs.vectors[v]
                hv = (wl + wv) / np.linalg.norm(wl + wv)
                nl = np.clip(normal @ wl, 0, None)
                spec = 0.6 * np.clip(normal @ hv, 0, None) ** 40
                img = albedo * nl[..., None] + spec[..., None]
                ds.write_image(v, l, img.astype(np.float32))
    return path


def shot_path(name: str):
    """Where a GUI test saves its screenshot: docs/screenshots/NAME when BTF_UPDATE_SCREENSHOTS=1 (to refresh
    the committed pictures), else a scratch folder, so that a test run never rewrites tracked files."""
    import os
    import tempfile
    from pathlib import Path
    if os.environ.get("BTF_UPDATE_SCREENSHOTS") == "1":
        d = Path(__file__).resolve().parents[2] / "docs" / "screenshots"
    else:
        d = Path(tempfile.gettempdir()) / "btfstudio-screenshots"
    d.mkdir(parents=True, exist_ok=True)
    return d / name
