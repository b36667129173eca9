"""Fixtures of the GUI tests: display check, isolated settings, tiny datasets.

GUI tests (``@pytest.mark.gui``) are skipped only when there is no display at all; CI runs them
under ``xvfb-run`` (``./bootstrap test``), where they must run.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from _appdata import pixel_value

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
