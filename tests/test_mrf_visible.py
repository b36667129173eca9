"""Tests of issue 19, "MRF synthesis that keeps what people see" (thesis 7.3, 7.4.2).

* physically valid synthesis: no negative pixel, for every preset and scikit-image's brick, grass and
  gravel, for every kind; the marginal histogram and the mean of the original;
* structure: the spectral peaks and the dominant orientation of the synthesis (or of the tiled fallback)
  on a synthetic near-regular weave and on the presets; the calibration of the check on disjoint crops;
  the number of pyramid levels from the correlation length; the scan frames;
* models from a single photograph: ``btfstudio import image``, ``fit`` and ``synth`` on a bundled
  scikit-image texture, no negative value in the output.

Images are small (64² for the every-kind sweep, 128² for the structure of periodic textures); every random
step has a seed.
"""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from btfstudio.core.errors import NumericalWarning
from btfstudio.core.models.mrf.marginals import histogram_distance, match_plane, quantiles
from btfstudio.core.models.mrf.structure import (correlation_length, levels_for, near_regular_weave, spectral_peaks,
                                                 structure_check)
from btfstudio.core.models.mrf.subspace import KINDS, SubspaceModel, dihedral, fit_subspace, undihedral

SKI = ("brick", "grass", "gravel")


def _down(a, f):
    n = a.shape[0] // f
    return a[: n * f, : n * f].reshape(n, f, n, f).mean(axis=(1, 3))


def _textures(size):
    """The presets (head-on view, light 45°/0°) and scikit-image's brick, grass and gravel (sRGB decoded,
    box-reduced from 512²), linear RGB at ``size``²."""
    import skimage.data as data
    from btfstudio.core import materials
    out = {p: materials.render_image(materials.make_material(p, size, 0), 45.0, 0.0, 0.0, 0.0).astype(np.float64)
           for p in materials.PRESETS}
    for n in SKI:
        g = _down(getattr(data, n)().astype(np.float64) / 255.0, 512 // size) ** 2.2
        out[n] = np.repeat(g[..., None], 3, axis=2)
    return out


@pytest.fixture(scope="module")
def textures64():
    return _textures(64)


@pytest.fixture(scope="module")
def fitted64(textures64):
    """Every kind fitted with the defaults to every texture at 64² (structure check and fallback on)."""
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        for name, img in textures64.items():
            for kind in KINDS:
                out[name, kind] = fit_subspace(img, kind, "auto", seed=0)
    return out


# --------------------------------------------------------------------------- physically valid synthesis

def test_no_negative_pixels_and_the_originals_histogram_for_every_texture_and_kind(textures64, fitted64):
    report = {}
    for (name, kind), m in fitted64.items():
        img = textures64[name]
        y = m.synthesize((96, 80), seed=3)                      # another size than the training one
        assert y.shape == (96, 80, 3) and np.all(np.isfinite(y))
        assert int((y < 0).sum()) == 0, (name, kind, float(y.min()))
        hd = histogram_distance(img, y)
        report[name, kind] = round(hd, 3)
        # the marginal histogram: total-variation distance of 64-bin histograms (two disjoint 32x64 halves
        # of one preset image are 0.02-0.06 apart)
        assert hd < 0.1, (name, kind, hd)
        np.testing.assert_allclose(y.reshape(-1, 3).mean(axis=0), img.reshape(-1, 3).mean(axis=0), rtol=2e-3)
    print("histogram distance (TV, 64 bins):", report)


def test_without_matching_the_gaussian_synthesis_is_negative_somewhere(textures64):
    """The failure the matching removes: the same model without it has negative radiance on foil."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        m = fit_subspace(textures64["foil"], "car2d", 3, match="none", structure="off", seed=0)
    assert (m.synthesize((64, 64), seed=3) < 0).mean() > 0.05


def test_histogram_matching_is_exact_on_large_planes_and_monotone():
    rng = np.random.default_rng(0)
    target = rng.gamma(0.7, 2.0, 300_000)             # skewed, non-negative
    q = quantiles(target, 257)
    y = rng.standard_normal((512, 512))
    out = match_plane(y, q)
    assert out.min() >= q[0] and out.max() <= q[-1]
    order = np.argsort(y.ravel())
    assert np.all(np.diff(out.ravel()[order]) >= -1e-9)   # monotone in the synthesis's values
    np.testing.assert_allclose(np.quantile(out, [0.1, 0.5, 0.9]), np.quantile(target, [0.1, 0.5, 0.9]), rtol=0.02)


def test_log_domain_keeps_the_range(textures64):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        m = fit_subspace(textures64["foil"], "car2d", 3, domain="log", match="none", structure="off", seed=0)
    y = m.synthesize((64, 64), seed=3)
    eps = m.eps
    assert np.all(y >= -eps - 1e-6)                   # exp(·) − ε: never more than ε below zero
    a = SubspaceModel.unpack(m.pack())
    assert a.domain == "log" and np.allclose(a.eps, eps, rtol=1e-6)


# --------------------------------------------------------------------------- structure

def test_structure_check_passes_disjoint_crops_of_stationary_textures_and_fails_diagonal_stripes():
    w = near_regular_weave(256, 12.0, seed=1)
    assert structure_check(w[:128, :128], w[128:, 128:]).ok
    # the same weave's stripes turned by 45°: the failure of the causal scan the issue reports
    y, x = np.mgrid[0:128, 0:128]
    diag = (0.5 + 0.4 * np.sin(2 * np.pi * (x + y) / (12.0 * np.sqrt(2))))[..., None] * np.ones(3)
    c = structure_check(w[:128, :128], diag)
    assert not c.ok and not c.orientation_ok and c.reasons
    assert c.badness > 0


def test_spectral_peaks_of_the_weave_are_its_thread_frequency():
    w = near_regular_weave(128, 12.0, seed=0)
    pk = spectral_peaks(w, 4)
    assert len(pk) >= 3
    # threads of half a period (6 px): 128 / 6 = 21.3 bins, along both axes
    f = np.sort(np.abs(pk.bins[:3]).max(axis=1))
    np.testing.assert_allclose(f, 128 / 6.0, atol=1.0)


@pytest.mark.parametrize("kind", KINDS)
def test_weave_keeps_its_spectral_peaks_and_orientation(kind):
    """A near-regular square weave: the model (or its tiled fallback) keeps the first four spectral peaks
    within one frequency bin and the dominant orientation within 5°, on fresh seeds; where it is tiled its
    description says so and why."""
    img = near_regular_weave(128, 12.0, seed=0).astype(np.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        m = fit_subspace(img, kind, "auto", seed=0)
    for seed in (11, 12):
        c = structure_check(img, m.synthesize((128, 128), seed=seed))
        assert c.ok, (kind, m.describe(), c.as_dict())
        assert max(c.peak_errors_bins) <= 1.0 and c.orientation_error_deg <= 5.0
    if m.tiled:
        assert "keeps its structure" in m.fallback and "tiled" in m.describe()


def test_presets_keep_their_spectral_peaks_and_orientation():
    """Every preset at 128², car2d with the defaults (tiled where no MRF keeps the structure): the fresh
    synthesis passes the structure check wherever two disjoint crops of the original (a 256² rendering)
    pass it against each other. Where they do not (wood's grain and the knit of wool are not stationary:
    their crops differ by 2-3 bins, the measured floor), the figures are printed."""
    from btfstudio.core import materials
    failures, floor, passed = [], [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        for p in materials.PRESETS:
            big = materials.render_image(materials.make_material(p, 256, 0), 45.0, 0.0, 0.0, 0.0).astype(np.float64)
            own = structure_check(big[:128, :128], big[128:, 128:])
            img = materials.render_image(materials.make_material(p, 128, 0), 45.0, 0.0, 0.0, 0.0).astype(np.float64)
            m = fit_subspace(img, "car2d", "auto", seed=0)
            c = structure_check(img, m.synthesize((128, 128), seed=21))
            row = (p, m.describe(), c.peak_errors_bins, round(c.orientation_error_deg, 1), c.reasons)
            if own.ok:
                (passed if c.ok else failures).append(row)
            else:
                floor.append(row + (("crops of the original:", own.reasons),))
    print("structure kept:", passed, "\nfloor (the original's own crops fail):", floor)
    assert not failures, failures
    assert len(passed) >= 4, (passed, floor)


def test_levels_follow_the_correlation_length():
    fine = np.random.default_rng(0).standard_normal((128, 128))
    coarse = near_regular_weave(128, 32.0, seed=0)
    lf, lc = correlation_length(fine)["length"], correlation_length(coarse)["length"]
    assert lf < 2.5 and lc > 10
    assert levels_for((128, 128), lf, radius=3) == 2
    assert levels_for((128, 128), lc, radius=3) >= 4
    assert levels_for((32, 32), 100.0, radius=3) == 2            # the coarsest level keeps 16 pixels


@pytest.mark.parametrize("k", range(8))
def test_scan_frames_invert(k):
    a = np.arange(5 * 7 * 3).reshape(5, 7, 3)
    assert np.array_equal(undihedral(dihedral(a, k), k), a)


def _streaks(angle_deg, seed=0):
    """Stochastic streaks (noise blurred along one direction) turned by ``angle_deg``, 128² grey in RGB."""
    from scipy import ndimage
    x = ndimage.gaussian_filter(np.random.default_rng(seed).standard_normal((256, 256)), (0.8, 6), mode="wrap")
    x = ndimage.rotate(x, angle_deg, reshape=False, mode="wrap")[64:192, 64:192]
    return np.repeat((0.5 + 0.15 * x / x.std())[..., None], 3, axis=2)


def test_a_direction_biased_scan_is_detected_and_another_scan_frame_fixes_it():
    """Streaks at 30°: a small causal neighbourhood (orders 1-3) scanned row by row turns them by ~50°
    (the direction bias of the causal scan); the structure check sees it and another scan frame keeps
    the orientation within 5°."""
    img = _streaks(30.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        row = fit_subspace(img, "car2d", 3, orders=(1, 2, 3), structure="off", seed=0)
        m = fit_subspace(img, "car2d", 3, orders=(1, 2, 3), structure="check", seed=0)
    biased = structure_check(img, row.synthesize((128, 128), seed=1))
    assert biased.oriented and biased.orientation_error_deg > 20, biased.as_dict()
    assert m.scan != 0 and any("scan frame" in n for n in m.notes)
    for seed in (1, 2):
        c = structure_check(img, m.synthesize((128, 128), seed=seed))
        assert c.orientation_error_deg <= 5.0, (seed, c.as_dict())


def test_tiled_subspace_round_trips_through_the_btf_model_arrays(textures64, fitted64):
    from btfstudio.core.models.mrf.model import ProbabilisticBTFModel
    tiled = [(n, k) for (n, k), m in fitted64.items() if m.tiled]
    assert tiled, "some periodic preset falls back to tiles at 64²"
    m = fitted64[tiled[0]]
    mixed = [m, fitted64["gravel", "car2d"]]
    model = ProbabilisticBTFModel([m.kind, "car2d"], mixed, np.array([[0, 1]]), np.array([[0.0, 0.0]]),
                                  np.array([[0.0, 0.0], [45.0, 0.0]]), None,
                                  {"kinds": [m.kind, "car2d"], "tiled_why": {"0": m.fallback}})
    arrays = model.to_arrays()
    assert arrays["texture_tiles"].dtype == np.float16
    back = ProbabilisticBTFModel.from_arrays(arrays, model.attrs)
    assert back.subspaces[0].tiled and not back.subspaces[1].tiled
    assert back.subspaces[0].fallback == m.fallback and back.info()["tiled"] == [0]
    a, b = m.synthesize((70, 90), seed=4), back.subspaces[0].synthesize((70, 90), seed=4)
    assert np.abs(a - b).max() <= 6e-3 * np.abs(a).max()       # float16 tiles (2^-11), then the rank matching
    assert b.min() >= 0


# --------------------------------------------------------------------------- a single photograph

@pytest.fixture(scope="module")
def photo(tmp_path_factory):
    """scikit-image's gravel, 64², as an 8-bit sRGB PNG."""
    import cv2
    import skimage.data as data
    p = tmp_path_factory.mktemp("photo") / "gravel.png"
    g = cv2.resize(data.gravel(), (64, 64), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(p), g)
    return p


def test_import_image_makes_a_one_image_dataset(photo, tmp_path):
    from btfstudio.core.formats import import_dataset
    from btfstudio.core.store import open_dataset
    res = import_dataset("image", photo, tmp_path / "ds.btfd", light=(30.0, 90.0))
    assert res["views"] == 1 and res["lights"] == 1 and res["height"] == 64
    with open_dataset(tmp_path / "ds.btfd") as ds:
        assert ds.written.all() and np.allclose(ds.lights.angles_deg, [[30.0, 90.0]])
        img = ds.read_image(0, 0)
    assert img.min() >= 0 and 0 < img.mean() < 1


def test_import_image_bad_input(photo, tmp_path):
    from btfstudio.core.errors import FormatError, InputError
    from btfstudio.core.formats import import_dataset
    bad = tmp_path / "not.png"
    bad.write_bytes(b"not an image")
    with pytest.raises(FormatError, match="not.png"):
        import_dataset("image", bad, tmp_path / "a.btfd")
    with pytest.raises(InputError, match="θ"):
        import_dataset("image", photo, tmp_path / "b.btfd", light=(95.0, 0.0))
    with pytest.raises(InputError, match="one light direction per photograph"):
        import_dataset("image", [photo, photo], tmp_path / "c.btfd", light=(0.0, 0.0))
    assert not (tmp_path / "a.btfd").exists() and not (tmp_path / "b.btfd").exists()


@pytest.mark.parametrize("kind", KINDS)
def test_single_photograph_cli_fit_and_synth_for_a_new_light(photo, tmp_path, kind, capsys):
    """``btfstudio import image PHOTO --light 0,0``, ``fit KIND``, ``synth --light 30,90 --size 256``: a
    range map from shape from shading relights the one image; no negative value in s.npy."""
    from btfstudio.cli import main
    ds = tmp_path / "ds.btfd"
    assert main(["import", "image", str(photo), "--light", "0,0", "--out", str(ds), "--json"]) in (0, None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        assert main(["fit", kind, str(ds), "--quiet", "--json"]) in (0, None)
    fit = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert fit["kind"] == kind and fit["subspaces"] == 1
    out = tmp_path / "s.npy"
    assert main(["synth", str(ds / "derived" / f"model-{kind}"), "--view", "0,0", "--light", "30,90",
                 "--size", "256", "--out", str(out), "--json"]) in (0, None)
    s = np.load(out)
    assert s.shape == (256, 256, 3) and np.all(np.isfinite(s)) and s.min() >= 0 and s.mean() > 0
    from btfstudio.core.models.mrf.model import load_btf_model
    from btfstudio.core.store import open_dataset
    m = load_btf_model(sorted((ds / "derived" / f"model-{kind}").iterdir())[-1])
    assert m.attrs["sparse"] and m.range_tiles is not None
    with open_dataset(ds) as d:
        assert d.load_derived("range_map").attrs["method"] == "sfs"
    # the range map relights: another light azimuth gives another image, with the same mean brightness
    a = m.render(30, 90, 0, 0, 64, seed=1)
    b = m.render(30, 270, 0, 0, 64, seed=1)
    assert not np.allclose(a, b) and abs(a.mean() / b.mean() - 1) < 0.05


def test_sparse_set_of_two_photographs(photo, tmp_path):
    """Two photographs under two lights: two subspaces, each (view, light) through the nearest photograph."""
    from btfstudio.core.formats import import_dataset
    from btfstudio.core.models.mrf.model import fit_btf_model
    import_dataset("image", [photo, photo], tmp_path / "two.btfd", light=[(20.0, 0.0), (50.0, 180.0)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        m = fit_btf_model(tmp_path / "two.btfd", "gmrf", seed=0)
    assert m.n_subspaces == 2
    assert m.subspace_weights((0, 0), (25, 10)) == {0: 1.0}
    assert m.subspace_weights((0, 0), (55, 170)) == {1: 1.0}
    assert m.render(40, 45, 10, 0, 48, seed=0).min() >= 0
