"""BTF segmentation (core/segment.py): features, dimensionality, clustering, storage and review."""
from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from btfstudio.core import segment as S
from btfstudio.core.errors import DatasetError, InputError
from btfstudio.core.geometry import sparse
from btfstudio.core.segment.synth import GroupBTF
from btfstudio.core.store import create_dataset


@pytest.fixture(scope="module")
def groups4():
    """A 15 × 15 BTF drawn from 4 known appearance groups (random cells), 24² images."""
    return GroupBTF(sparse(), sparse(), 24, n_groups=4, assignment="random", gain_jitter=0.1,
                    shading=0.3, specular=0.1, noise=0.01, seed=5)


@pytest.fixture(scope="module")
def feats4(groups4):
    return S.features_from_fields(groups4.fields(), groups4.shape, pca_window=12)


@pytest.fixture()
def ds4(tmp_path, groups4):
    ds = groups4.write(tmp_path / "g4.btfd")
    yield ds
    ds.close()


# ------------------------------------------------------------------ features
def test_kernel_matches_numpy_definition():
    rng = np.random.default_rng(0)
    imgs = (rng.random((5, 20, 18, 3)) * 1.3).astype(np.float32)
    imgs[0] = 0.0  # black image: everything in the first L bin
    for kw in ({}, {"bins": 32, "window": (2, 17, 3, 15), "step": 2},
               {"bins": 64, "scale": 0.5, "ranges": ((0, 100), (-60, 60), (-80, 80))}):
        fast = S.lab_cumulative_histograms(imgs, **kw)
        ref = S.lab_cumulative_histograms_reference(imgs, **kw)
        n = ref.shape[1] // 3
        assert fast.shape == ref.shape == (5, 3 * n)
        # the cube-root table may move a value sitting on a bin edge: at most one pixel in a few
        assert np.abs(fast - ref).max() <= 2.0 / (imgs.shape[1] * imgs.shape[2] / kw.get("step", 1) ** 2)
        assert np.mean(np.abs(fast - ref)) < 1e-4
    f = S.lab_cumulative_histograms(imgs)
    assert f.shape == (5, 768)
    c = f.reshape(5, 3, 256)
    assert np.all(np.diff(c, axis=-1) >= 0) and np.allclose(c[..., -1], 1.0)
    assert np.allclose(c[0, 0], 1.0)  # L* = 0 everywhere


def test_mean_lab_matches_colour_module():
    from btfstudio.core.colour import linear_rgb_to_lab
    rng = np.random.default_rng(1)
    imgs = rng.random((3, 10, 10, 3)).astype(np.float32)
    _, m = S.lab_cumulative_histograms(imgs, return_mean_lab=True)
    ref = linear_rgb_to_lab(imgs).reshape(3, -1, 3).mean(axis=1)
    assert np.allclose(m, ref, atol=1e-3)


def test_feature_input_errors():
    img = np.zeros((8, 8, 3), np.float32)
    with pytest.raises(InputError, match="window"):
        S.lab_cumulative_histograms(img, window=(0, 9, 0, 8))
    with pytest.raises(InputError, match="bins"):
        S.lab_cumulative_histograms(img, bins=1)
    with pytest.raises(InputError, match="shape"):
        S.lab_cumulative_histograms(np.zeros((8, 8)))


# ------------------------------------------------------------------ dimensionality and clustering
def test_pca_dimensionality_recovers_rank():
    rng = np.random.default_rng(2)
    basis = rng.standard_normal((5, 300))
    scales = np.array([10.0, 8.0, 6.0, 4.0, 3.0])
    X = (rng.standard_normal((400, 5)) * scales) @ basis
    D, ev = S.pca_dimensionality(X, energy=0.999)
    assert D == 5 and np.all(np.diff(ev) <= 1e-6 * ev[0])
    D90, _ = S.pca_dimensionality(X, energy=0.5)
    assert 1 <= D90 < 5
    with pytest.raises(InputError):
        S.pca_dimensionality(X, energy=1.5)


def test_four_groups_are_recovered(groups4, feats4):
    truth = groups4.groups.ravel()
    seg = S.segment(feats4.features, feats4.shape, 4, patches=feats4.patches, mean_lab=feats4.mean_lab, seed=0)
    ari = adjusted_rand_score(truth, seg.labels)
    assert ari >= 0.95, ari
    # every representative belongs to its cluster and is its member nearest the centre
    C = seg.centres()
    for c, (v, l) in enumerate(seg.representatives):
        assert seg.index[v, l] == c
        m = np.flatnonzero(seg.labels == c)
        d = np.linalg.norm(seg.features[m] - C[c], axis=1)
        assert np.isclose(np.linalg.norm(seg.features[v * 15 + l] - C[c]), d.min())
    # 'auto' by splitting finds the 4 groups by itself; the PCA estimate is reported too
    auto = S.segment(feats4.features, feats4.shape, "auto", patches=feats4.patches, seed=0)
    assert auto.clusters_split == 4 and auto.n_clusters == 4
    assert adjusted_rand_score(truth, auto.labels) >= 0.95
    assert isinstance(auto.clusters_pca, int) and auto.clusters_pca >= 1
    hist = auto.attrs["split_history"]
    assert [h["clusters"] for h in hist] == [1, 2, 3, 4] and hist[-1]["max_inner_variance"] <= 0.05


def test_light_ring_groups(tmp_path):
    g = GroupBTF(sparse(), sparse(), 16, n_groups=3, assignment="light-rings", seed=1)
    df = S.features_from_fields(g.fields(), g.shape, pca_window=None)
    seg = S.segment(df.features, df.shape, "auto", seed=0)
    assert seg.params["pca_on"] == "features"
    # splitting may cut a ring group further (its gain spread), but never mixes two rings
    from sklearn.metrics import homogeneity_score
    assert homogeneity_score(g.groups.ravel(), seg.labels) >= 0.95
    assert 3 <= seg.n_clusters <= 8


def test_split_thresholds():
    rng = np.random.default_rng(3)
    X = rng.random((200, 6)).astype(np.float32)
    lab, cen, hist = S.split_clustering(X, max_size=30, variance_fraction=0.0, k_max=50, seed=0)
    assert np.bincount(lab).max() <= 30 and hist[-2]["max_size"] > 30
    lab, cen, hist = S.split_clustering(X, variance_fraction=0.0, k_max=7, seed=0)
    assert len(cen) == 7
    J = S.inner_variance(X, lab, cen)
    assert np.isclose(J.sum(), np.linalg.norm(X - cen[lab], axis=1).sum(), rtol=1e-5)


def test_same_seed_same_result(feats4):
    a = S.segment(feats4.features, feats4.shape, 6, seed=7)
    b = S.segment(feats4.features, feats4.shape, 6, seed=7)
    assert a.index.tobytes() == b.index.tobytes()
    assert a.representatives.tobytes() == b.representatives.tobytes()


# ------------------------------------------------------------------ dataset, storage, CLI
def test_segment_dataset_saves_versions(ds4, groups4):
    seg, d = S.segment_dataset(ds4, 4, pca_window=12)
    assert d.version == 1 and d.name == "segmentation"
    assert adjusted_rand_score(groups4.groups.ravel(), seg.labels) >= 0.95
    assert d.provenance[0]["step"] == "segment" and d.attrs["clusters"] == 4
    loaded, d1 = S.load_segmentation(ds4)
    assert np.array_equal(loaded.index, seg.index) and loaded.n_clusters == 4
    assert np.array_equal(loaded.features, seg.features)
    st = loaded.statistics()
    assert st["size"].sum() == 225 and np.all(st["representative_distance"] <= st["max_distance"] + 1e-6)
    _, d2 = S.segment_dataset(ds4, 5, pca_window=12)
    assert d2.version == 2 and ds4.derived_versions("segmentation") == [1, 2]


def test_incomplete_dataset_is_refused(tmp_path):
    ds = create_dataset(tmp_path / "x.btfd", sparse(), sparse(), 8, 8)
    ds.write_image(0, 0, np.ones((8, 8, 3), np.float32))
    with pytest.raises(DatasetError, match="complete"):
        S.segment_dataset(ds, 3)
    ds.close()


def test_cli_json(tmp_path, groups4, capsys):
    from btfstudio.cli import main
    ds = groups4.write(tmp_path / "c.btfd")
    ds.close()
    assert main(["segment", str(tmp_path / "c.btfd"), "--clusters", "4", "--pca-window", "8", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["clusters"] == 4 and out["version"] == 1 and sum(out["sizes"]) == 225
    assert {"clusters_pca", "clusters_split", "representatives"} <= set(out)
    assert out["features_cached"] is False
    assert main(["segment", str(tmp_path / "c.btfd"), "--clusters", "3", "--pca-window", "8", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["features_cached"] is True and out["version"] == 2 and out["clusters"] == 3
    assert main(["segment", str(tmp_path / "c.btfd"), "--clusters", "zero", "--json"]) == 2
    assert "InputError" in capsys.readouterr().out


# ------------------------------------------------------------------ review model
def _review(seg, version=1):
    return S.SegmentationReview(seg, base_version=version)


def test_review_edits_undo_redo(feats4):
    seg = S.segment(feats4.features, feats4.shape, 4, seed=0)
    r = _review(seg)
    calls = []
    r.listeners.append(lambda rv: calls.append(rv.n_clusters))
    idx0 = r.index
    # reassign two cells to cluster 1
    cells = [(0, 0), (3, 4)]
    target = 1 if seg.index[0, 0] != 1 else 2
    r.reassign(cells, target)
    assert r.index[0, 0] == target and r.index[3, 4] == target and r.can_undo
    # reassign to a new cluster
    new = r.reassign([(5, 5)], r.n_clusters)
    assert r.n_clusters == 5 and new == 4 and tuple(r.representatives[4]) == (5, 5)
    # merge it back
    merged = r.merge(target, 4)
    assert r.n_clusters == 4 and merged == target and r.index[5, 5] == target
    # split cluster 0 in three
    ids = r.split(0, 3, seed=1)
    assert len(ids) == 3 and r.n_clusters == 6
    for c in range(r.n_clusters):
        v, l = r.representatives[c]
        assert r.index[v, l] == c
    # choose a representative
    v, l = np.argwhere(r.index == 2)[-1]
    r.set_representative(2, (v, l))
    assert tuple(r.representatives[2]) == (v, l)
    with pytest.raises(InputError, match="cluster"):
        r.set_representative(2, tuple(np.argwhere(r.index != 2)[0]))
    assert len(r.edits) == 5 and calls == [4, 5, 4, 6, 6]
    # undo everything, then redo it all
    after = r.index
    while r.undo():
        pass
    assert np.array_equal(r.index, idx0) and r.edits == [] and not r.can_undo
    while r.redo():
        pass
    assert np.array_equal(r.index, after) and len(r.edits) == 5
    r.undo()
    r.reassign([(0, 1)], 0)  # a new edit clears the redo stack
    assert not r.can_redo


def test_review_empty_cluster_is_removed(feats4):
    seg = S.segment(feats4.features, feats4.shape, 4, seed=0)
    r = _review(seg)
    members = np.argwhere(r.index == 3)
    r.reassign(members, 0)
    assert r.n_clusters == 3 and r.sizes().sum() == 225
    r.undo()
    assert r.n_clusters == 4
    members = np.argwhere(r.index == 0)
    before = r.index
    cid = r.reassign(members, 2)
    assert r.n_clusters == 3 and cid == 2  # 0 emptied: the last cluster (3) takes id 0
    assert np.array_equal(r.index == 0, before == 3) and np.array_equal(r.index == 1, before == 1)
    r.undo()
    cid = r.merge(3, 1)  # the last cluster absorbs 1 and takes its id
    assert cid == 1 and r.n_clusters == 3
    assert np.array_equal(r.index == 1, (before == 1) | (before == 3))


def test_review_save_keeps_history(ds4):
    seg, d1 = S.segment_dataset(ds4, 4, pca_window=12)
    before = (d1.path / "index.npy").read_bytes()
    r = S.SegmentationReview(seg, base_version=d1.version)
    r.merge(0, 1)
    r.note = "0 and 1 are the same leather"
    with pytest.raises(InputError, match="reviewer"):
        r.save(ds4, "  ")
    d2 = r.save(ds4, "Ada")
    assert d2.version == 2 and (d1.path / "index.npy").read_bytes() == before
    # the review changes the index, not the features: the new version shares the features file
    import os
    assert os.path.samefile(d1.path / "features.npy", d2.path / "features.npy")
    assert d2.attrs["reviewed"] and d2.attrs["reviewer"] == "Ada" and d2.attrs["based_on"] == 1
    assert d2.attrs["note"] == "0 and 1 are the same leather" and d2.attrs["review_time"]
    assert [p["step"] for p in d2.provenance] == ["segment", "segment-review"]
    seg2, _ = S.load_segmentation(ds4, 2)
    assert seg2.n_clusters == 3
    # a second review on top keeps the first one in the history
    r2 = S.SegmentationReview(seg2, base_version=2)
    r2.split(0, 2, seed=0)
    d3 = r2.save(ds4, "Grace", note="split again")
    hist = d3.attrs["history"]
    assert [h["reviewer"] for h in hist] == ["Ada", "Grace"] and hist[0]["edits"][0]["op"] == "merge"
    assert ds4.derived_versions("segmentation") == [1, 2, 3]
    assert S.load_segmentation(ds4, 1)[0].n_clusters == 4


# ------------------------------------------------------------------ demo stage and pictures
def test_index_image_and_demo_stage(tmp_path, groups4):
    from btfstudio.demo.report import Report
    from btfstudio.demo import DemoContext
    from btfstudio.demo import stage_40_segment as stage
    idx = np.array([[0, 1], [2, 0], [1, 1]])
    img = S.index_image(idx, 3)
    assert img.shape == (6, 9, 3) and img.dtype == np.uint8
    cols = S.cluster_colours(25)
    assert len({tuple(c) for c in cols}) == 25
    assert np.array_equal(img[0, 3], cols[2]) and np.array_equal(S.index_image(idx, 1, lights_down=False)[1, 0], cols[2])
    ds = groups4.write(tmp_path / "d.btfd")
    ds.close()
    ctx = DemoContext(out=tmp_path, work=tmp_path, quick=True)
    ctx.state["dataset"] = str(tmp_path / "d.btfd")
    rep = Report(tmp_path / "rep")
    sec = rep.section(stage.TITLE)
    stage.run(ctx, sec)
    assert ctx.state["segmentation"]["version"] == 1
    assert sec.figures["clusters"] == 4 and sec.figures["ari_vs_truth"] >= 0.95
    assert len(list((tmp_path / "rep" / "img").glob("*.png"))) == 2


def test_bench_runs_small():
    """The benchmark's figures are all there (tiny settings; speed is never checked here)."""
    import argparse
    from btfstudio.benches import segment as bench
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    out = bench.run(p.parse_args(["--directions", "sparse", "--size", "16", "--groups", "3", "--baseline-images", "4"]))
    assert {"images", "image_size", "seconds", "clusters_pca", "clusters_split"} <= set(out)
    assert out["images"] == 225 and out["image_size"] == [16, 16] and out["true_groups"] == 3
    assert out["kernel_vs_reference_max_abs"] <= 2 / 256


def test_exposure_scale_and_cancel(groups4):
    from btfstudio.core.errors import Cancelled
    from btfstudio.core.progress import Progress
    f = groups4.field(0)
    assert S.estimate_scale(f) == 1.0  # LDR data is left alone
    hdr = f * 40.0
    s = S.estimate_scale(hdr)
    assert 0 < s < 1 and s * float(np.percentile(hdr[..., 1], 99.5)) < 1.2
    # features of HDR data with its scale equal those of the same data scaled by hand
    assert np.allclose(S.lab_cumulative_histograms(hdr, scale=s), S.lab_cumulative_histograms(hdr * s), atol=1e-3)
    prog = Progress()
    seen = []

    def fields():
        for v in range(groups4.shape[0]):
            if v == 3:
                prog.cancel.cancel()
            seen.append(v)
            yield groups4.field(v)
    with pytest.raises(Cancelled):
        S.features_from_fields(fields(), groups4.shape, progress=prog)
    assert len(seen) == 4


def test_feature_cache_and_resume(tmp_path, groups4):
    from btfstudio.core.errors import Cancelled
    from btfstudio.core.progress import Progress
    ds = groups4.write(tmp_path / "r.btfd")
    ref = S.dataset_features(ds, pca_window=8, cache=False)
    # an interrupted pass leaves a checkpoint ...
    prog = Progress(lambda frac, msg, eta: prog.cancel.cancel() if frac >= 6 / 15 else None)
    with pytest.raises(Cancelled):
        S.dataset_features(ds, pca_window=8, checkpoint_s=0.0, progress=prog)
    cache = ds.path / "derived" / ".segment_cache"
    assert len(list(cache.glob("*.partial.npz"))) == 1
    # ... the next pass resumes from it and gives the same features
    res = S.dataset_features(ds, pca_window=8)
    # cancel requested while reporting view 6, raised at the next report, after view 7's checkpoint
    assert res.resumed_from == 7 and not res.cached
    assert np.array_equal(res.features, ref.features) and np.array_equal(res.patches, ref.patches)
    assert not list(cache.glob("*.partial.npz")) and len(list(cache.glob("*.npz"))) == 1
    # the same settings reuse the finished pass; other settings do not
    again = S.dataset_features(ds, pca_window=8)
    assert again.cached and np.array_equal(again.features, ref.features)
    other = S.dataset_features(ds, pca_window=8, bins=64)
    assert not other.cached and other.features.shape[1] == 192
    # rewriting an image invalidates the cache
    import time
    time.sleep(0.01)
    ds.write_image(0, 0, np.zeros((24, 24, 3), np.float32))
    ds.flush()
    fresh = S.dataset_features(ds, pca_window=8)
    assert not fresh.cached and not np.array_equal(fresh.features[0], ref.features[0])
    assert "segmentation" not in ds.derived_names() and ".segment_cache" not in ds.derived_names()
    ds.close()
