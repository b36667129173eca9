import json
import os
import subprocess
import sys

import numpy as np
import pytest

from btfstudio.core import geometry as g
from btfstudio.core import store
from btfstudio.core.errors import DatasetError


def _img(v, l, h=8, w=6):
    y, x = np.mgrid[0:h, 0:w]
    base = (v * 1000 + l) + 0.01 * (y * w + x)
    return np.stack([base, base + 0.1, base + 0.2], axis=-1).astype(np.float32)


@pytest.fixture
def ds_path(tmp_path):
    p = tmp_path / "a.btfd"
    ds = store.create_dataset(p, g.sparse(), g.sampling("rings:0/1,45/4"), 8, 6, material="test")
    for v in range(ds.n_views):
        for l in range(ds.n_lights):
            ds.write_image(v, l, _img(v, l))
    ds.close()
    return p


def test_three_reads_agree(ds_path):
    ds = store.open_dataset(ds_path)
    assert ds.shape == (15, 5, 8, 6, 3)
    np.testing.assert_array_equal(ds.read_image(3, 2), _img(3, 2))
    rf = ds.read_reflectance_field(7)
    for l in range(5):
        np.testing.assert_array_equal(rf[l], _img(7, l))
    ab = ds.read_abrdf(4, 5)
    for v in range(15):
        for l in range(5):
            np.testing.assert_array_equal(ab[v, l], _img(v, l)[4, 5])
    win = ds.read_window(1, 3, 2, 5, views=[2, 4], lights=[1])
    np.testing.assert_array_equal(win[1, 0], _img(4, 1)[1:3, 2:5])


def test_metadata_and_info(ds_path):
    ds = store.open_dataset(ds_path)
    info = ds.info()
    assert info["views"] == 15 and info["lights"] == 5 and info["height"] == 8 and info["width"] == 6
    assert info["dtype"] == "float32" and info["colour_space"] == "linear-rgb"
    assert info["bytes"] == 15 * 5 * 8 * 6 * 3 * 4
    np.testing.assert_allclose(ds.views.angles_deg, g.sparse().angles_deg)
    assert ds.material == "test"


def test_missing_images_and_partial_write(tmp_path):
    ds = store.create_dataset(tmp_path / "p.btfd", g.sparse(), g.sparse(), 4, 4)
    ds.write_image(0, 0, np.ones((4, 4, 3), np.float32))
    ds.close()
    ds = store.open_dataset(tmp_path / "p.btfd")
    assert ds.written.sum() == 1
    with pytest.raises(DatasetError, match="missing"):
        ds.read_image(0, 1)
    assert np.isnan(ds.read_image(0, 1, allow_missing=True)).all()
    rf = ds.read_reflectance_field(0, allow_missing=True)
    assert np.isfinite(rf[0]).all() and np.isnan(rf[1:]).all()


def test_bad_writes_rejected(tmp_path):
    ds = store.create_dataset(tmp_path / "b.btfd", g.sparse(), g.sparse(), 4, 4)
    with pytest.raises(DatasetError, match="shape"):
        ds.write_image(0, 0, np.ones((5, 4, 3)))
    with pytest.raises(DatasetError, match="finite"):
        ds.write_image(0, 0, np.full((4, 4, 3), np.nan))
    with pytest.raises(DatasetError, match="view index"):
        ds.write_image(99, 0, np.ones((4, 4, 3)))
    assert ds.written.sum() == 0
    ds.close()
    ro = store.open_dataset(tmp_path / "b.btfd")
    with pytest.raises(DatasetError, match="read-only"):
        ro.write_image(0, 0, np.ones((4, 4, 3)))


def test_open_errors_name_the_file(tmp_path):
    with pytest.raises(DatasetError, match="no such folder"):
        store.open_dataset(tmp_path / "none")
    p = tmp_path / "x.btfd"
    store.create_dataset(p, g.sparse(), g.sparse(), 4, 4).close()
    (p / "images.raw").write_bytes(b"short")
    with pytest.raises(DatasetError, match="images.raw"):
        store.open_dataset(p)
    (p / "btf.json").write_text("{not json")
    with pytest.raises(DatasetError, match="btf.json"):
        store.open_dataset(p)
    q = tmp_path / "nonempty"
    q.mkdir()
    (q / "keep.txt").write_text("precious")
    with pytest.raises(DatasetError, match="non-empty"):
        store.create_dataset(q, g.sparse(), g.sparse(), 4, 4)
    assert (q / "keep.txt").read_text() == "precious"


def test_derived_versions_and_provenance(ds_path):
    ds = store.open_dataset(ds_path, "a")
    d1 = ds.save_derived("rangemap", {"height": np.arange(48.).reshape(8, 6)}, {"method": "dct"},
                         store.provenance_step("rangemap", {"method": "dct"}, [str(ds_path)]))
    d2 = ds.save_derived("rangemap", {"height": np.zeros((8, 6))}, {"method": "fc"})
    gt = ds.save_derived("ground_truth", {"normals": np.zeros((8, 6, 3))}, ground_truth=True)
    assert (d1.version, d2.version) == (1, 2)
    assert ds.derived_names() == ["ground_truth", "rangemap"]
    assert ds.load_derived("rangemap").attrs["method"] == "fc"
    old = ds.load_derived("rangemap", 1)
    np.testing.assert_array_equal(old["height"], np.arange(48.).reshape(8, 6))
    assert old.provenance[0]["step"] == "rangemap" and "btfstudio" in old.provenance[0]["software"]
    assert ds.load_derived("ground_truth").ground_truth
    with pytest.raises(DatasetError):
        ds.load_derived("nothing")
    with pytest.raises(DatasetError):
        ds.save_derived("../evil", {"a": np.zeros(1)})
    # no temporary folders are left behind
    assert not [p for p in (ds_path / "derived").rglob(".*tmp")]


def test_unchanged_arrays_of_a_new_version_share_the_file(ds_path):
    """A new version that repeats an array byte for byte hard-links the earlier file (no second copy);
    changed and small arrays get their own files, and removing one version keeps the other whole."""
    import os
    import shutil
    ds = store.open_dataset(ds_path, "a")
    big = np.arange(40_000, dtype=np.float32).reshape(200, 200)
    d1 = ds.save_derived("seg", {"features": big, "index": np.zeros((4, 4), np.uint8)})
    d2 = ds.save_derived("seg", {"features": big.copy(), "index": np.ones((4, 4), np.uint8)})
    d3 = ds.save_derived("seg", {"features": big + 1, "index": np.ones((4, 4), np.uint8)})
    f1, f2, f3 = (d.path / "features.npy" for d in (d1, d2, d3))
    assert os.path.samefile(f1, f2) and f1.stat().st_nlink == 2
    assert not os.path.samefile(f2, f3)
    assert not os.path.samefile(d2.path / "index.npy", d3.path / "index.npy")      # small: not worth a link
    np.testing.assert_array_equal(ds.load_derived("seg", 2)["features"], big)
    np.testing.assert_array_equal(ds.load_derived("seg", 3)["features"], big + 1)
    assert not [p for p in d2.path.iterdir() if p.name.endswith(".link")]
    shutil.rmtree(d1.path)                                   # the shared file lives on in version 2
    np.testing.assert_array_equal(ds.load_derived("seg", 2)["features"], big)
    assert f2.stat().st_nlink == 1


def test_float16_storage(tmp_path):
    ds = store.create_dataset(tmp_path / "h.btfd", g.sparse(), g.sparse(), 4, 4, dtype="float16")
    ds.write_image(1, 2, np.full((4, 4, 3), 0.3, np.float32))
    ds.close()
    ds = store.open_dataset(tmp_path / "h.btfd")
    np.testing.assert_allclose(ds.read_image(1, 2), 0.3, rtol=1e-3)
    # 4x4 images are padded to one 16x16 tile per image
    assert os.path.getsize(tmp_path / "h.btfd" / "images.raw") == ds.file_bytes == 15 * 15 * 16 * 16 * 3 * 2


@pytest.mark.parametrize("h,w,tile", [(20, 37, 16), (33, 16, 8), (5, 7, 1)])
def test_tiled_layout_any_size(tmp_path, h, w, tile, rng):
    views, lights = g.sampling("rings:0/1,40/3"), g.sampling("rings:0/1,50/4")
    ds = store.create_dataset(tmp_path / "t.btfd", views, lights, h, w, tile=tile)
    imgs = rng.random((4, 5, h, w, 3)).astype(np.float32)
    for v in range(4):
        for l in range(5):
            ds.write_image(v, l, imgs[v, l])
    ds.close()
    ds = store.open_dataset(tmp_path / "t.btfd")
    np.testing.assert_array_equal(ds.read_image(2, 3), imgs[2, 3])
    np.testing.assert_array_equal(ds.read_reflectance_field(1), imgs[1])
    for y, x in ((0, 0), (h - 1, w - 1), (h // 2, w // 3)):
        np.testing.assert_array_equal(ds.read_abrdf(y, x), imgs[:, :, y, x])
    np.testing.assert_array_equal(ds.read_window(1, h, 2, w, views=[3], lights=[0, 4]), imgs[[3]][:, [0, 4], 1:, 2:])


def test_killed_writer_keeps_flushed_images(tmp_path):
    """A writer killed mid-run leaves a dataset whose mask only lists images whose bytes are on disk."""
    p = tmp_path / "k.btfd"
    code = f"""
import numpy as np, os, signal
from btfstudio.core import store, geometry as g
ds = store.create_dataset({str(p)!r}, g.sparse(), g.sparse(), 4, 4)
ds.flush_interval = 0.0
for i in range(40):
    ds.write_image(i // 15, i % 15, np.full((4, 4, 3), i + 1.0, np.float32))
os.kill(os.getpid(), signal.SIGKILL)
"""
    r = subprocess.run([sys.executable, "-c", code])
    assert r.returncode != 0
    ds = store.open_dataset(p)
    m = ds.written
    assert 39 <= m.sum() <= 40
    for v, l, img in ds.iter_images():
        assert np.all(img == v * 15 + l + 1.0)


def test_cli_info_json(ds_path):
    r = subprocess.run([sys.executable, "-m", "btfstudio", "info", str(ds_path), "--json"],
                       capture_output=True, text=True, check=True)
    info = json.loads(r.stdout.strip().splitlines()[-1])
    for k in ("views", "lights", "height", "width", "dtype", "colour_space", "bytes", "derived"):
        assert k in info
    assert info["views"] == 15
    r = subprocess.run([sys.executable, "-m", "btfstudio", "info", str(ds_path / "nope"), "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "nope" in r.stderr


def test_view_block_write_parts_mode_and_mark(tmp_path):
    """A view written in one pwrite equals the same view written image by image; mode 'p' writes bytes
    but neither the mask nor btf.json, and mark_written marks them."""
    from btfstudio.core.geometry import sparse
    from btfstudio.core.store import create_dataset, open_dataset
    vs = sparse()
    rng = np.random.default_rng(3)
    F = rng.random((len(vs), len(vs), 20, 18, 3), dtype=np.float32)
    with create_dataset(tmp_path / "a.btfd", vs, vs, 20, 18) as a:
        for v in range(len(vs)):
            for l in range(len(vs)):
                a.write_image(v, l, F[v, l])
    create_dataset(tmp_path / "b.btfd", vs, vs, 20, 18).close()
    meta_before = (tmp_path / "b.btfd" / "btf.json").read_bytes()
    p = open_dataset(tmp_path / "b.btfd", "p")
    for v in range(len(vs)):
        p.write_reflectance_field(v, F[v])
    with pytest.raises(DatasetError):
        p.save_derived("x", {"a": np.zeros(2)})
    p.close()
    assert (tmp_path / "b.btfd" / "btf.json").read_bytes() == meta_before
    assert open_dataset(tmp_path / "b.btfd").written.sum() == 0
    with open_dataset(tmp_path / "b.btfd", "a") as b:
        b.mark_written(np.ones((len(vs), len(vs)), bool))
    assert (tmp_path / "a.btfd" / "images.raw").read_bytes() == (tmp_path / "b.btfd" / "images.raw").read_bytes()
    b = open_dataset(tmp_path / "b.btfd")
    assert b.complete and np.array_equal(b.read_reflectance_field(4), F[4])
    with pytest.raises(DatasetError, match="shape"):
        open_dataset(tmp_path / "b.btfd", "a").write_reflectance_field(0, F[0, :3])


def test_write_npz_is_byte_deterministic(tmp_path):
    from btfstudio.core import atomic
    arrays = {"b": np.arange(7.0), "a": np.array('{"x": 1}'), "c": np.ones((3, 2), np.int16)}
    atomic.write_npz(tmp_path / "1.npz", arrays)
    import time
    time.sleep(2.1)   # zip time stamps have 2 s resolution: numpy.savez would differ now
    atomic.write_npz(tmp_path / "2.npz", dict(reversed(list(arrays.items()))))
    assert (tmp_path / "1.npz").read_bytes() == (tmp_path / "2.npz").read_bytes()
    with np.load(tmp_path / "1.npz") as z:
        assert sorted(z.files) == ["a", "b", "c"] and str(z["a"]) == '{"x": 1}' and z["c"].dtype == np.int16


def test_errors_pickle_whole():
    import pickle
    from btfstudio.core.errors import DeviceError
    e = pickle.loads(pickle.dumps(DatasetError("/data/x.btfd/images.raw", "an image file of 10 bytes", "4 bytes")))
    assert isinstance(e, DatasetError) and e.source.endswith("images.raw") and e.found == "4 bytes"
    assert str(e) == "/data/x.btfd/images.raw: expected an image file of 10 bytes, found 4 bytes"
    d = pickle.loads(pickle.dumps(DeviceError("camera", "a frame", "timeout")))
    assert d.device == "camera" and str(d) == "camera: expected a frame, found timeout"
