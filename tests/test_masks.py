"""Masks honoured by segmentation and model fits: what lies outside the mask changes nothing."""
import json

import numpy as np
import pytest

from btfstudio.cli import main
from btfstudio.core.materials import simulate_dataset
from btfstudio.core.masks import attach_mask, resolve_mask
from btfstudio.core.store import create_dataset, open_dataset


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """A small virtual material and a copy whose pixels outside a disc are replaced by noise."""
    root = tmp_path_factory.mktemp("masks")
    a = root / "a.btfd"
    simulate_dataset("leather", 16, "sparse", "sparse", a, seed=2)
    yy, xx = np.mgrid[0:16, 0:16]
    mask = (xx - 7.5) ** 2 + (yy - 7.5) ** 2 < 6 ** 2
    np.save(root / "mask.npy", mask)
    rng = np.random.default_rng(0)
    b = root / "b.btfd"
    with open_dataset(a) as src, create_dataset(b, src.views, src.lights, 16, 16) as dst:
        for v, l, img in src.iter_images():
            img = img.copy()
            img[~mask] = rng.uniform(0, 1, (int((~mask).sum()), 3))
            dst.write_image(v, l, img)
    for p in (a, b):
        with open_dataset(p, "a") as ds:
            attach_mask(ds, root / "mask.npy")
    return a, b, mask, root


def test_resolve_mask(pair):
    a, _, mask, root = pair
    with open_dataset(a) as ds:
        m, src = resolve_mask(ds)
        assert np.array_equal(m, mask) and "derived/mask" in src
        assert resolve_mask(ds, "none") == (None, "none")
        assert np.array_equal(resolve_mask(ds, str(root / "mask.npy"))[0], mask)


def test_segmentation_counts_only_the_pixels_inside(pair, capsys):
    a, b, mask, _ = pair
    outs = []
    for p in (a, b):
        assert main(["segment", str(p), "--clusters", "3", "--json", "--no-cache"]) == 0
        outs.append(json.loads(capsys.readouterr().out.strip().splitlines()[-1]))
    assert outs[0]["path"].endswith("derived/segmentation/001")
    with open_dataset(a) as da, open_dataset(b) as db:
        sa, sb = da.load_derived("segmentation"), db.load_derived("segmentation")
        assert np.array_equal(sa.array("index"), sb.array("index"))
        assert np.allclose(sa.array("features"), sb.array("features"))
    assert main(["segment", str(b), "--clusters", "3", "--json", "--no-cache", "--mask", "none", "--dry-run"]) == 0
    with open_dataset(b) as db:
        f_masked = db.load_derived("segmentation").array("features")
    from btfstudio.core.segment import dataset_features
    with open_dataset(b) as db:
        f_all = dataset_features(db, cache=False).features
    assert not np.allclose(f_all, f_masked)          # the noise outside does count without the mask


def test_fit_fits_only_the_pixels_inside(pair):
    from btfstudio.core.models.reflectance.fitting import fit_model
    a, b, mask, _ = pair
    res = []
    for p in (a, b):
        with open_dataset(p, "a") as ds:
            res.append(fit_model(ds, "lm", views=[0], max_iter=10, init_sample=256))
    ra, rb = res
    assert ra["mask_pixels"] == int(mask.sum()) and ra["fits"] == int(mask.sum()) * 3
    pa, pb = ra["model"].arrays["params"], rb["model"].arrays["params"]
    assert pa.shape[1:3] == (16, 16)
    assert np.all(pa[0][~mask] == 0) and np.abs(pa[0][mask]).sum() > 0
    assert np.allclose(pa, pb) and ra["mae"] == pytest.approx(rb["mae"])
    assert ra["path"].endswith("derived/model-lm/001")
