"""Fixtures of the GUI tests: display check, isolated settings, tiny datasets.

GUI tests (``@pytest.mark.gui``) are skipped only when there is no display at all; CI runs them
under ``xvfb-run`` (``./bootstrap test``), where they must run.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

HAVE_DISPLAY = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) \
    or os.environ.get("QT_QPA_PLATFORM") in ("offscreen", "minimal")
if os.environ.get("DISPLAY"):
    os.environ.setdefault("QT_QPA_PLATFORM", "xcb")


def pytest_runtest_setup(item):
    if item.get_closest_marker("gui") is not None and not HAVE_DISPLAY:
        pytest.skip("no display: run the GUI tests under xvfb-run (./bootstrap test does)")


@pytest.fixture(autouse=True)
def _isolated_qsettings(tmp_path_factory, monkeypatch):
    """Every QSettings made with the default format lands in a temporary folder, not the user's config."""
    from PySide6.QtCore import QSettings
    root = tmp_path_factory.mktemp("qsettings")
    QSettings.setDefaultFormat(QSettings.IniFormat)
    QSettings.setPath(QSettings.IniFormat, QSettings.UserScope, str(root))
    QSettings.setPath(QSettings.IniFormat, QSettings.SystemScope, str(root / "system"))
    yield root


@pytest.fixture
def settings(tmp_path):
    from PySide6.QtCore import QSettings
    return QSettings(str(tmp_path / "btfstudio.ini"), QSettings.IniFormat)


@pytest.fixture
def ctx(qapp, settings):
    from btfstudio.app.context import AppContext
    c = AppContext(settings=settings)
    yield c
    c.shutdown()


def pixel_value(v, l, y, x, c):
    """The value the tiny dataset holds at [view v, light l, row y, col x, channel c]."""
    return np.float32(0.01 * v + 0.001 * l + 1e-5 * (y * 16 + x) + 0.1 * c)


@pytest.fixture
def tiny_dataset(tmp_path):
    """A sparse × sparse (15 × 15) dataset of 6 × 8 images whose values encode their indices."""
    from btfstudio.core.geometry import sparse
    from btfstudio.core.store import create_dataset
    path = tmp_path / "tiny.btfds"
    vs, ls = sparse(), sparse()
    H, W = 6, 8
    yy, xx = np.mgrid[0:H, 0:W]
    with create_dataset(path, vs, ls, H, W, material="tiny-test") as ds:
        for v in range(len(vs)):
            for l in range(len(ls)):
                img = np.stack([pixel_value(v, l, yy, xx, c) for c in range(3)], axis=-1).astype(np.float32)
                ds.write_image(v, l, img)
    return path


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
