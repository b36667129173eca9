"""Range maps of datasets: the core workflow step, its derived products and the CLI."""
import json

import numpy as np
import pytest

from btfstudio.cli import main
from btfstudio.core.rangemap import integrate as I
from btfstudio.core.rangemap import photometric as PS
from btfstudio.core.errors import DatasetError
from btfstudio.core.geometry import sparse
from btfstudio.core.rangemap import compare_methods, estimate_range_map, range_map_from_dataset
from btfstudio.core.store import create_dataset, open_dataset


@pytest.fixture(scope="module")
def analytic_dataset(tmp_path_factory):
    """A dataset of a known Lambertian height field (pixel units), rendered without shadows."""
    path = tmp_path_factory.mktemp("rm") / "analytic.btfd"
    n = 24
    y, x = np.mgrid[0:n, 0:n].astype(float)
    z = 1.5 * np.sin(2 * np.pi * x / 12) * np.cos(2 * np.pi * y / 8) + 0.2 * x
    normals = I.gradients_to_normals(*I.heights_to_gradients(z))
    S = sparse()
    views = np.array([[0.0, 0.0], [30.0, 0.0]])
    imgs = PS.render_lambertian(normals, np.full((n, n, 3), 0.6), S)
    with create_dataset(path, views, S, n, n, material="analytic") as ds:
        for v in range(2):
            for l in range(len(S)):
                ds.write_image(v, l, imgs[l])
        ds.save_derived("ground_truth", {"height": z.astype(np.float32), "normals": normals.astype(np.float32),
                                         "albedo": np.full((n, n, 3), 0.6, np.float32)}, ground_truth=True)
    return path, z, normals


def test_range_map_from_dataset_stores_products(analytic_dataset):
    path, z, normals = analytic_dataset
    res = range_map_from_dataset(path, view=(0, 0), method="dct", robust=True)
    assert res.view_index == 0 and res.units == "pixels"
    assert res.errors["mean_angular_error_deg"] < 0.5
    assert res.errors["height_rmse_relative"] < 0.1
    with open_dataset(path) as ds:
        assert {"normal_map", "albedo", "range_map"} <= set(ds.derived_names())
        rm = ds.load_derived("range_map")
        assert rm.version == res.saved["range_map"]
        assert rm.provenance[0]["step"] == "rangemap" and rm.provenance[0]["params"]["robust"] is True
        assert rm["height"].shape == z.shape and np.isfinite(rm["height"]).all()
        nm = ds.load_derived("normal_map")
        assert nm["normals"].shape == z.shape + (3,) and nm["valid"].dtype == bool
        assert np.allclose(ds.load_derived("albedo")["albedo"], 0.6, atol=0.02)
    res2 = range_map_from_dataset(path, method="local")
    assert res2.saved["range_map"] == res.saved["range_map"] + 1


def test_lights_selection_and_errors(analytic_dataset):
    path, z, _ = analytic_dataset
    res = range_map_from_dataset(path, lights=[1, 2, 3, 4, 5, 6], save=False)
    assert res.light_indices == [1, 2, 3, 4, 5, 6] and not res.saved
    assert res.errors["mean_angular_error_deg"] < 0.5
    with pytest.raises(DatasetError):
        range_map_from_dataset(path, lights=[0, 1], save=False)
    with pytest.raises(DatasetError):
        range_map_from_dataset(path, lights=[0, 1, 99], save=False)
    with pytest.raises(DatasetError):
        range_map_from_dataset(path, max_theta=0.0, save=False)


def test_compare_methods_on_truth(analytic_dataset):
    _, z, normals = analytic_dataset
    r = compare_methods(normals, true_height=z)
    assert set(r) == {"dct", "fc", "local"}
    assert r["dct"]["rmse"] < r["fc"]["rmse"]             # the surface has a slope: not periodic


def test_estimate_on_arrays_masked():
    n = 16
    y, x = np.mgrid[0:n, 0:n].astype(float)
    z = 0.05 * (x - 8) ** 2
    normals = I.gradients_to_normals(*I.heights_to_gradients(z))
    S = sparse()
    imgs = PS.render_lambertian(normals, np.full((n, n), 0.5), S)
    m = np.ones((n, n), bool)
    m[:, :4] = False
    res = estimate_range_map(imgs, S, mask=m, method="dct")
    assert np.isnan(res.height[~m]).all()
    assert I.height_rmse(res.height, z, m) < 0.05 * z[m].std()


def test_cli_json(analytic_dataset, capsys):
    path, _, _ = analytic_dataset
    code = main(["rangemap", str(path), "--view", "30,0", "--method", "fc", "--robust", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["view_index"] == 1 and out["method"] == "fc" and out["robust"] is True
    assert out["errors"]["mean_angular_error_deg"] < 1.0
    assert main(["rangemap", str(path / "nope"), "--json"]) == 2
    err = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert err["type"] == "DatasetError"
    assert main(["rangemap", str(path), "--view", "x", "--json"]) == 2


def test_sfs_from_dataset_and_cli(analytic_dataset, capsys):
    from btfstudio.core.rangemap import sfs_from_dataset
    path, z, _ = analytic_dataset
    res = sfs_from_dataset(path, light=(60.0, 45.0), save=False)
    assert res.method == "sfs" and res.light_indices and np.isfinite(res.height).all()
    assert res.lights_deg[0][0] == 60.0
    assert "height_rmse" in res.errors and res.errors["sfs_iterations"] >= 1
    # the periodic part of the surface is recovered (the slope 0.2 x is not: SFS is periodic)
    zp = z - 0.2 * np.arange(z.shape[1])[None, :]
    assert np.corrcoef(res.height.ravel(), zp.ravel())[0, 1] > 0.5
    assert main(["rangemap", str(path), "--sfs", "60,45", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["method"] == "sfs" and out["saved"]["range_map"] >= 1
