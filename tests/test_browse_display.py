"""core.browse (ABRDF image, labels, rings) and core.display (exposure, sRGB picture, missing pixels)."""
from __future__ import annotations

import numpy as np
import pytest

from btfstudio.core import browse, display
from btfstudio.core.colour import linear_to_srgb, luminance
from btfstudio.core.errors import InputError
from btfstudio.core.geometry import bonn81, sparse
from btfstudio.core.store import create_dataset


@pytest.fixture
def coded(tmp_path):
    """sparse × sparse, 3 × 4 px; value = 100 v + l + 0.01 (4 y + x), channel c adds 1000 c."""
    vs, ls = sparse(), sparse()
    yy, xx = np.mgrid[0:3, 0:4]
    with create_dataset(tmp_path / "c", vs, ls, 3, 4) as ds:
        for v in range(len(vs)):
            for l in range(len(ls)):
                if (v, l) == (2, 5):
                    continue                         # one image never written
                base = 100 * v + l + 0.01 * (4 * yy + xx)
                ds.write_image(v, l, np.stack([base + 1000 * c for c in range(3)], -1).astype(np.float32))
    return ds


def test_abrdf_image_is_light_rows_by_view_columns(coded):
    a = browse.abrdf_image(coded, 2, 1)
    assert a.shape == (15, 15, 3) and a.dtype == np.float32
    l, v = 4, 9                                      # row = light, column = view (thesis fig. 2.4)
    np.testing.assert_allclose(a[l, v], [100 * v + l + 0.09 + 1000 * c for c in range(3)], rtol=1e-6)
    assert np.isnan(a[5, 2]).all() and np.isfinite(np.delete(a.reshape(-1, 3), 5 * 15 + 2, 0)).all()
    big = browse.abrdf_image(coded, 2, 1, cell=3)
    assert big.shape == (45, 45, 3)
    np.testing.assert_array_equal(big[3 * l:3 * l + 3, 3 * v:3 * v + 3], np.broadcast_to(a[l, v], (3, 3, 3)))
    with pytest.raises(InputError):
        browse.abrdf_image(coded, 0, 0, cell=0)


def test_labels_and_rings():
    s = bonn81()
    labels = browse.direction_labels(s)
    assert len(labels) == 81 and labels[0] == "0: θ 0° φ 0°"
    assert labels[1].startswith("1: θ 15° φ 0°")
    assert browse.ring_boundaries(s) == [1, 7, 19, 37, 57]
    assert browse.direction_label(3, 30.04, 7.5) == "3: θ 30° φ 7.5°"


def test_to_display_exposure_and_missing():
    img = np.array([[[0.0, 0.25, 1.0], [np.nan, 0.5, 0.5]]], np.float32)
    pic = display.to_display(img, stops=1.0)
    assert pic.dtype == np.uint8 and pic.shape == (1, 2, 3) and pic.flags.c_contiguous
    expect = np.round(linear_to_srgb(np.array([0.0, 0.5, 1.0])) * 255)
    np.testing.assert_array_equal(pic[0, 0], expect)         # ×2, clipped at 1
    np.testing.assert_array_equal(pic[0, 1], display.MISSING_RGB8)
    grey = display.to_display(np.full((2, 2), 0.18), stops=0)
    assert grey.shape == (2, 2, 3) and len(set(grey.reshape(-1).tolist())) == 1
    with pytest.raises(ValueError):
        display.to_display(np.zeros((2, 2, 4)))


def test_auto_exposure_places_percentile(rng):
    img = rng.random((32, 32, 3)).astype(np.float32) * 0.01
    img[0, 0] = np.nan
    stops = display.auto_exposure(img, percentile=99.0, target=0.9)
    lum = luminance(img * 2.0 ** stops)
    assert np.nanpercentile(lum, 99.0) == pytest.approx(0.9, rel=1e-4)
    assert display.auto_exposure(np.zeros((4, 4, 3))) == 0.0
    assert display.auto_exposure(np.full((4, 4, 3), np.nan)) == 0.0


def test_pixel_stats():
    img = np.array([[[1, 2, 3], [np.nan, 0, 0]], [[0, 0, 0], [5, 5, 5]]], np.float32)
    st = display.pixel_stats(img)
    assert st == {"min": 0.0, "max": 5.0, "mean": pytest.approx(21 / 9), "missing": 0.25}
    assert display.pixel_stats(np.full((2, 2, 3), np.nan))["missing"] == 1.0
