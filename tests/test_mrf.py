"""Tests of the probabilistic BTF models (issue 9, thesis 7.3-7.5).

Pyramid and K-L invertibility, CAR/GMRF parameter recovery and support-set selection on fields
synthesised from known models, synthesis reproducing the fitted statistics, the similarity measure
on scikit-image's real textures and on material presets, stability, degenerate input, storage and the
BTF model on a tiny simulated dataset. Every random step has a fixed seed.
"""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from btfstudio.core.errors import NumericalWarning
from btfstudio.core.models.mrf.car import CARModel, causal_neighbourhood, fit_car, stabilise, synthesize_car
from btfstudio.core.models.mrf.gmrf import GMRFModel, fit_gmrf, synthesize_gmrf
from btfstudio.core.models.mrf.subspace import KINDS, SubspaceModel, fit_subspace
from btfstudio.core.models.pyramid import collapse, kl_fit, laplacian_pyramid
from btfstudio.core.models.texsim import autocovariance_check, texture_similarity

SKI_TEXTURES = ("brick", "grass", "gravel")


def _down(a, f):
    n = a.shape[0] // f
    return a[: n * f, : n * f].reshape(n, f, n, f).mean(axis=(1, 3))


@pytest.fixture(scope="module")
def ski():
    """scikit-image's bundled real textures, 512² reduced to 128² (box filter), in [0, 1]."""
    import skimage.data as data
    return {n: _down(getattr(data, n)().astype(np.float64) / 255.0, 4) for n in SKI_TEXTURES}


# --------------------------------------------------------------------------- pyramid and K-L

@pytest.mark.parametrize("shape,levels", [((37, 53), 3), ((45, 31, 3), 3), ((64, 64, 3), 4), ((33, 70, 2), 2),
                                          ((17, 19), 1)])
def test_pyramid_exactly_invertible(shape, levels):
    x = np.random.default_rng(sum(shape)).standard_normal(shape) * 3.0 + 1.0
    pyr = laplacian_pyramid(x, levels)
    assert pyr.n_levels == levels
    assert pyr.levels[0].shape == x.shape
    np.testing.assert_allclose(collapse(pyr), x, rtol=0, atol=1e-12)


def test_pyramid_levels_are_band_pass():
    # a constant image lives in the top (Gaussian) level only; the Laplacian levels are zero
    pyr = laplacian_pyramid(np.full((32, 48), 0.7), 3)
    for lap in pyr.levels[:-1]:
        assert np.abs(lap).max() < 1e-12
    np.testing.assert_allclose(pyr.levels[-1], 0.7, atol=1e-12)


@pytest.mark.parametrize("shape", [(31, 45, 3), (20, 17, 4)])
def test_kl_exactly_invertible_and_decorrelating(shape):
    rng = np.random.default_rng(5)
    mix = rng.standard_normal((shape[2], shape[2]))
    x = rng.standard_normal(shape) @ mix + 0.3
    kl = kl_fit(x)
    np.testing.assert_allclose(kl.T @ kl.T.T, np.eye(shape[2]), atol=1e-12)
    y = kl.forward(x)
    np.testing.assert_allclose(kl.inverse(y), x, rtol=0, atol=1e-12)
    cov = np.cov(y.reshape(-1, shape[2]).T, bias=True)
    assert np.abs(cov - np.diag(np.diag(cov))).max() < 1e-10 * np.abs(cov).max()
    assert np.all(np.diff(kl.eigenvalues) <= 0)
    np.testing.assert_allclose(np.diag(cov), kl.eigenvalues, rtol=1e-9)


# --------------------------------------------------------------------------- known models

@pytest.mark.parametrize("order,theta", [(1, [0.45, 0.4]), (2, [0.4, 0.35, -0.1, 0.05]),
                                         (3, [0.3, 0.3, -0.08, 0.06, 0.12, 0.1])])
def test_car2d_recovers_known_parameters_and_order(order, theta):
    offs = causal_neighbourhood(order)
    true = CARModel(offs, np.array([theta]), np.array([[0.8]]), np.array([2.0]))
    y = synthesize_car(true, (256, 256), seed=order)
    m = fit_car(y, orders=(1, 2, 3, 4), seed=0)
    assert m.eta == len(offs) and np.array_equal(m.offsets, offs), m.candidates
    np.testing.assert_allclose(m.theta[0], theta, atol=0.025)
    assert abs(m.sigma[0, 0] / 0.8 - 1) < 0.05
    assert abs(m.mean[0] - 2.0) < 0.3
    assert not m.regularised
    # the chosen candidate has the largest posterior statistic D_j (all ψ = 1)
    assert max(c[2] for c in m.candidates) == pytest.approx(m.statistic)


def test_car3d_recovers_known_parameters_and_order():
    offs = causal_neighbourhood(1)
    A = np.array([[0.3, 0.1, 0.0, 0.3, 0.0, 0.1],
                  [0.05, 0.4, 0.0, 0.0, 0.3, 0.0],
                  [0.0, 0.0, 0.35, 0.1, 0.0, 0.3]])
    S = np.array([[1.0, 0.3, 0.1], [0.3, 1.0, 0.2], [0.1, 0.2, 1.0]])
    y = synthesize_car(CARModel(offs, A, S, np.zeros(3)), (192, 192), seed=2)
    assert y.shape == (192, 192, 3)
    m = fit_car(y, orders=(1, 2, 3))
    assert np.array_equal(m.offsets, offs), m.candidates
    assert np.abs(m.theta - A).max() < 0.03
    assert np.abs(m.sigma - S).max() < 0.05


def test_forgetting_factor_candidates_are_ranked():
    # a stationary field: the plain sums (ψ = 1) see the most history and win over strong forgetting
    offs = causal_neighbourhood(1)
    y = synthesize_car(CARModel(offs, np.array([[0.5, 0.3]]), np.eye(1), np.zeros(1)), (128, 128), seed=4)
    m = fit_car(y, orders=(1, 2), psis=(0.99, 1.0))
    assert len(m.candidates) == 4 and {c[1] for c in m.candidates} == {0.99, 1.0}
    assert m.psi == 1.0 and m.eta == 2
    with pytest.raises(Exception):
        fit_car(y, orders=(1,), psis=(1.5,))


def test_forgetting_factor_wins_on_a_nonstationary_field():
    # the texture changes half way down: adaptive estimates (ψ < 1) predict the second half better
    offs = causal_neighbourhood(1)
    a = synthesize_car(CARModel(offs, np.array([[0.7, 0.2]]), np.eye(1), np.zeros(1)), (64, 128), seed=1)
    b = synthesize_car(CARModel(offs, np.array([[-0.3, 0.6]]), np.eye(1), np.zeros(1)), (64, 128), seed=2)
    m = fit_car(np.concatenate([a, b]), orders=(1,), psis=(0.995, 1.0))
    assert m.psi == 0.995


def test_gmrf_recovers_known_parameters_on_torus():
    true = GMRFModel(np.array([[0, 1], [1, 0], [1, 1]]), np.array([0.2, 0.15, 0.05]), 1.0, 0.5)
    y = synthesize_gmrf(true, (256, 256), seed=3)
    m = fit_gmrf(y, radius=2)
    got = {tuple(l): a for l, a in zip(m.lags.tolist(), m.a)}
    assert set(got) >= {(0, 1), (1, 0), (1, 1)}
    for lag, a in zip(true.lags.tolist(), true.a):
        assert abs(got[tuple(lag)] - a) < 0.02
    for lag, a in got.items():  # any extra lag has a negligible coefficient
        if lag not in {(0, 1), (1, 0), (1, 1)}:
            assert abs(a) < 0.02
    assert abs(m.sigma2 - 1.0) < 0.03 and abs(m.mean - 0.5) < 0.2 and not m.regularised


def test_gmrf_fft_synthesis_is_exact_on_torus():
    # the FFT synthesis has the model's spectrum: empirical periodic autocovariance -> theory
    m = GMRFModel(np.array([[0, 1], [1, 0]]), np.array([0.22, 0.2]), 0.5, 0.0)
    H = W = 128
    acc = np.zeros((H, W))
    for s in range(8):
        y = synthesize_gmrf(m, (H, W), seed=s)
        F = np.fft.fft2(y)
        acc += np.real(np.fft.ifft2(np.abs(F) ** 2)) / y.size
    acc /= 8
    wy = 2 * np.pi * np.fft.fftfreq(H)[:, None]
    wx = 2 * np.pi * np.fft.fftfreq(W)[None, :]
    S = 0.5 / (1 - 2 * (0.22 * np.cos(wx) + 0.2 * np.cos(wy)))
    theory = np.real(np.fft.ifft2(S))
    for dy, dx in [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0)]:
        assert abs(acc[dy, dx] - theory[dy, dx]) < 0.06 * theory[0, 0]


def test_synthesis_is_seeded():
    offs = causal_neighbourhood(2)
    m = CARModel(offs, np.array([[0.4, 0.3, -0.1, 0.1]]), np.eye(1), np.zeros(1))
    assert np.array_equal(synthesize_car(m, (40, 50), seed=9), synthesize_car(m, (40, 50), seed=9))
    assert not np.array_equal(synthesize_car(m, (40, 50), seed=9), synthesize_car(m, (40, 50), seed=10))
    sm = fit_subspace(np.random.default_rng(1).random((32, 32, 3)), "car2d", 2)
    assert np.array_equal(sm.synthesize((30, 30), seed=4), sm.synthesize((30, 30), seed=4))


# --------------------------------------------------------------------------- model statistics

@pytest.mark.parametrize("name", ["grass", "gravel"])
def test_car2d_synthesis_reproduces_support_autocorrelation(ski, name):
    img = ski[name]
    m = fit_car(img, orders=(1, 2, 3, 4, 5))
    y = synthesize_car(m, (256, 256), seed=1)
    r = autocovariance_check(y, img, m.offsets)
    assert r["ok"], r
    assert r["max_abs_error"] < 0.03


@pytest.mark.parametrize("name", SKI_TEXTURES)
def test_finest_level_synthesis_reproduces_support_autocorrelation(ski, name):
    """The finest band-pass level of the pyramid (the plane the fine structure comes from)."""
    band = laplacian_pyramid(ski[name], 2).levels[0]
    m = fit_car(band, orders=(1, 2, 3, 4, 5))
    y = synthesize_car(m, (256, 256), seed=1)
    r = autocovariance_check(y, band, m.offsets)
    assert r["ok"], r


@pytest.mark.xfail(strict=True, reason="brick at 128² is non-stationary (illumination gradient): the single-level "
                   "2D CAR synthesis misses its support autocorrelation by 0.12 (measured)")
def test_car2d_whole_brick_reproduces_support_autocorrelation(ski):
    m = fit_car(ski["brick"], orders=(1, 2, 3, 4, 5))
    r = autocovariance_check(synthesize_car(m, (256, 256), seed=1), ski["brick"], m.offsets)
    assert r["ok"], r


def test_gmrf_synthesis_reproduces_support_autocorrelation(ski):
    band = laplacian_pyramid(ski["grass"], 2).levels[0]
    m = fit_gmrf(band)
    assert not m.regularised
    r = autocovariance_check(synthesize_gmrf(m, (256, 256), seed=1), band, m.lags)
    assert r["ok"], r


def test_constrained_gmrf_estimate_is_valid_and_reproduces_support_autocorrelation(ski):
    """Gravel's finest band: the thesis's pseudo-likelihood estimate is not a valid GMRF, and the shrinkage
    that makes it valid changes its autocorrelation (error 0.18 measured before); the constrained exact
    likelihood is valid as estimated and keeps the autocorrelation at the support lags."""
    band = laplacian_pyramid(ski["gravel"], 2).levels[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        ls = fit_gmrf(band, method="ls")
    assert ls.regularised and ls.shrink < 1
    m = fit_gmrf(band)
    assert not m.regularised and m.shrink == 1.0 and m.denominator((256, 256)).min() > 0
    r = autocovariance_check(synthesize_gmrf(m, (256, 256), seed=1), band, m.lags)
    assert r["ok"], r


def test_constrained_gmrf_estimates_are_valid_on_real_planes(ski):
    """Every plane and level of brick, grass and gravel: the constrained estimate is never shrunk, while the
    pseudo-likelihood one mostly is."""
    from btfstudio.core.models.pyramid import kl_fit
    n = shrunk_ls = shrunk_ml = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        for img in ski.values():
            for band in laplacian_pyramid(img, 3).levels:
                n += 1
                shrunk_ls += fit_gmrf(band, method="ls").regularised
                shrunk_ml += fit_gmrf(band).regularised
    assert shrunk_ml == 0 and shrunk_ls >= n // 2, (n, shrunk_ls, shrunk_ml)


@pytest.mark.parametrize("preset", ["fabric", "leather"])
def test_car3d_synthesis_reproduces_the_models_own_autocorrelation_on_presets(preset):
    """The synthesised field has the autocorrelation the fitted model implies (its spectral density),
    at the support lags; the model's fit to the training image is checked more loosely (fabric's
    regular weave is only approximated by a six-pixel CAR)."""
    from btfstudio.core import materials
    from btfstudio.core.models.mrf.car import model_autocorrelation
    img = materials.render_image(materials.make_material(preset, 64, 0), 45.0, 0.0, 0.0, 0.0).astype(np.float64)
    m = fit_car(img, orders=(1, 2, 3))
    y = synthesize_car(m, (256, 256), seed=1)
    implied = model_autocorrelation(m, m.offsets)
    for c in range(3):
        r = autocovariance_check(y[..., c], img[..., c], m.offsets)
        assert np.abs(np.array(r["field"]) - implied[:, c]).max() < 0.04, (r["field"], implied[:, c])
        assert np.abs(implied[:, c] - np.array(r["reference"])).max() < 0.2


# --------------------------------------------------------------------------- similarity

@pytest.fixture(scope="module")
def ski_syntheses(ski):
    """car2d, 4 pyramid levels, orders 1-5, fitted to the whole 128² texture; synthesised at 128²."""
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        for n, img in ski.items():
            m = fit_subspace(img, "car2d", 4, orders=(1, 2, 3, 4, 5), seed=0)
            out[n] = m.synthesize((128, 128), seed=1)[..., 0]
    return out


@pytest.mark.parametrize("name", SKI_TEXTURES)
def test_similarity_ranks_right_model_first_on_real_textures(ski, ski_syntheses, name):
    sims = {q: texture_similarity(ski[name], ski_syntheses[q]) for q in SKI_TEXTURES}
    right = sims.pop(name)
    assert right > max(sims.values()), (name, right, sims)


def test_similarity_basic_properties(ski):
    a = ski["grass"]
    assert texture_similarity(a, a) == pytest.approx(1.0)
    assert texture_similarity(a, 2.5 * a) == pytest.approx(1.0)       # exposure invariant
    assert 0 < texture_similarity(a, ski["brick"]) < texture_similarity(a, a[::-1, ::-1])


PRESETS_RANKED = ("fabric", "wood", "plaster", "foil", "wool", "lambertian")


@pytest.fixture(scope="module")
def preset_syntheses():
    """car2d (3 levels) fitted to one 64² quadrant of a 128² head-on image lit from 45°; the reference
    is the opposite quadrant (no pixel correspondence with the synthesis)."""
    from btfstudio.core import materials
    ref, syn = {}, {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        for p in PRESETS_RANKED + ("leather",):
            img = materials.render_image(materials.make_material(p, 128, 0), 45.0, 0.0, 0.0, 0.0)
            ref[p] = img[64:, 64:]
            m = fit_subspace(img[:64, :64], "car2d", 4, seed=0)
            syn[p] = np.maximum(m.synthesize((64, 64), seed=1), 0)
    return ref, syn


@pytest.mark.parametrize("preset", PRESETS_RANKED)
def test_similarity_ranks_right_model_first_on_presets(preset_syntheses, preset):
    ref, syn = preset_syntheses
    right = texture_similarity(ref[preset], syn[preset])
    wrong = {q: texture_similarity(ref[preset], syn[q]) for q in syn if q != preset}
    assert right > max(wrong.values()), (preset, right, wrong)


def test_similarity_ranks_right_model_first_on_leather(preset_syntheses):
    ref, syn = preset_syntheses
    right = texture_similarity(ref["leather"], syn["leather"])
    assert right > max(texture_similarity(ref["leather"], syn[q]) for q in syn if q != "leather")


# --------------------------------------------------------------------------- stability

@pytest.mark.parametrize("kind,name", [("car2d", "grass"), ("car2d", "gravel"),
                                       ("car2d", "brick"),
                                       ("car3d", "brick"), ("gmrf", "brick")])
def test_2048_synthesis_stays_bounded(ski, kind, name):
    img = ski[name] if kind != "car3d" else np.stack([ski["brick"], ski["gravel"], ski["grass"]], -1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        m = fit_subspace(img, kind, 4, orders=(1, 2, 3, 4, 5) if kind == "car2d" else (1, 2, 3), seed=0)
    y = m.synthesize((2048, 2048), seed=2)
    assert y.shape == (2048, 2048, img.shape[2] if img.ndim == 3 else 1)
    assert np.all(np.isfinite(y))
    train_var = img.reshape(-1, y.shape[2]).var(axis=0)
    for part in (y[:512, :512], y[-512:, -512:], y):
        v = part.reshape(-1, y.shape[2]).var(axis=0)
        assert np.all(v < 4.0 * train_var) and np.all(v > 0.1 * train_var), (v, train_var)
    mean_diff = np.abs(y.reshape(-1, y.shape[2]).mean(axis=0) - img.reshape(-1, y.shape[2]).mean(axis=0))
    assert np.all(mean_diff < 3 * np.sqrt(train_var))


def test_unstable_car_model_is_detected_and_regularised():
    offs = causal_neighbourhood(1)
    m = CARModel(offs, np.array([[0.6, 0.6]]), np.eye(1), np.zeros(1))   # Σθ > 1: explodes
    assert not np.all(np.isfinite(synthesize_car(m, (256, 256), seed=0))) or \
        np.abs(synthesize_car(m, (256, 256), seed=0)).max() > 1e6
    with pytest.warns(NumericalWarning, match="diverged"):
        stabilise(m, reference_var=np.array([4.0]))
    assert m.regularised and m.shrink < 1.0
    np.testing.assert_allclose(m.theta, np.array([[0.6, 0.6]]) * m.shrink)
    y = synthesize_car(m, (1024, 1024), seed=1)
    assert np.all(np.isfinite(y)) and y.var() < 100 * 4.0


def test_unstable_estimate_from_data_is_regularised_and_reported():
    # a field grown by an explosive recursion: the estimate reproduces the explosion and must be caught
    offs = causal_neighbourhood(1)
    y = synthesize_car(CARModel(offs, np.array([[0.52, 0.52]]), np.eye(1), np.zeros(1)), (40, 40), seed=3)
    assert np.all(np.isfinite(y))
    with pytest.warns(NumericalWarning, match="diverged"):
        m = fit_car(y, orders=(1,))
    assert m.regularised and 0 < m.shrink < 1
    assert np.all(np.isfinite(synthesize_car(m, (512, 512), seed=0)))
    # a subspace model notes it too
    with pytest.warns(NumericalWarning):
        sm = fit_subspace(y, "car3d", 1, orders=(1,))
    assert sm.regularised and any("diverged" in n for n in sm.notes)


def test_unstable_gmrf_estimate_is_made_valid_and_reported():
    # an invalid GMRF (non-positive spectrum): the fit shrinks it and says so
    from btfstudio.core.models.mrf.gmrf import _make_valid
    m = GMRFModel(np.array([[0, 1], [1, 0]]), np.array([0.4, 0.3]), 1.0, 0.0)
    with pytest.warns(NumericalWarning, match="not a valid GMRF"):
        _make_valid(m, (64, 64), 1e-4)
    assert m.regularised and m.shrink < 1 and m.denominator((64, 64)).min() > 0
    assert np.all(np.isfinite(synthesize_gmrf(m, (128, 128), seed=0)))


# --------------------------------------------------------------------------- degenerate input

@pytest.mark.parametrize("kind", KINDS)
def test_constant_image_gives_a_clear_result(kind):
    img = np.full((32, 32, 3), 0.3)
    m = fit_subspace(img, kind, 3)
    assert any("constant image" in n for n in m.notes)
    assert np.all(np.isfinite(m.pack()))
    y = m.synthesize((64, 64), seed=0)
    assert np.all(np.isfinite(y)) and np.abs(y - 0.3).max() < 1e-4


def test_constant_image_at_odd_output_size_car3d():
    m = fit_subspace(np.full((32, 32, 3), 0.3), "car3d", 3)
    y = m.synthesize((40, 50), seed=0)
    assert np.abs(y - 0.3).max() < 1e-4


@pytest.mark.parametrize("kind", ["car2d", "gmrf"])
def test_constant_image_at_odd_output_size_kl_kinds(kind):
    m = fit_subspace(np.full((32, 32, 3), 0.3), kind, 3)
    y = m.synthesize((40, 50), seed=0)
    assert np.abs(y - 0.3).max() < 1e-4


def test_nearly_constant_image_is_finite():
    img = 0.5 + 1e-9 * np.random.default_rng(0).standard_normal((48, 48))
    for kind in KINDS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NumericalWarning)
            m = fit_subspace(img, kind, 3)
        assert np.all(np.isfinite(m.pack()))
        y = m.synthesize((64, 64), seed=0)
        assert np.all(np.isfinite(y)) and np.abs(y - 0.5).max() < 1e-5


@pytest.mark.parametrize("kind", KINDS)
def test_collinear_channels_give_finite_results(kind):
    g = np.random.default_rng(0).random((48, 48))
    img = np.stack([g, 0.5 * g, 0.25 * g], -1)          # rank-one colour: two K-L planes are zero
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", NumericalWarning)
        m = fit_subspace(img, kind, 3)
    assert np.all(np.isfinite(m.pack()))
    # a warning (if any) is also in the notes: nothing is said only once
    assert len(m.notes) >= len([w for w in caught if issubclass(w.category, NumericalWarning)])
    y = m.synthesize((64, 64), seed=0)
    assert np.all(np.isfinite(y))
    # the synthesis keeps the colour direction (channel ratios 2 and 4)
    yc = y.reshape(-1, 3) - y.reshape(-1, 3).mean(axis=0)
    _, s, vt = np.linalg.svd(yc, full_matrices=False)
    assert s[1] < 0.05 * s[0]
    d = np.abs(vt[0]) / np.abs(vt[0]).max()
    np.testing.assert_allclose(d, [1, 0.5, 0.25], atol=0.03)


def test_bad_input_raises_our_error():
    from btfstudio.core.errors import InputError
    with pytest.raises(InputError):
        fit_subspace(np.zeros((16, 16)), "markov", 2)
    with pytest.raises(InputError):
        fit_car(np.full((20, 20), np.nan))
    with pytest.raises(InputError):
        fit_gmrf(np.zeros((8, 8, 3)))
    with pytest.raises(InputError):
        laplacian_pyramid(np.zeros((6, 6)), 4)


# --------------------------------------------------------------------------- storage

@pytest.mark.parametrize("kind", KINDS)
def test_subspace_pack_and_arrays_round_trip(kind):
    img = np.random.default_rng(3).random((32, 32, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        m = fit_subspace(img, kind, 3)
    a = SubspaceModel.unpack(m.pack())
    b = SubspaceModel.unpack(a.pack())
    assert a.kind == kind and a.n_levels == 3 and a.channels == 3
    assert np.array_equal(a.synthesize((40, 40), seed=2), b.synthesize((40, 40), seed=2))
    # the stored parameters are float32: the synthesis agrees to float32 rounding, except where the rounding
    # swaps two nearly equal values of a plane before its marginal matching (a rank map): those pixels
    # trade the two neighbouring quantiles (and a swap on a coarse level reaches the pixels it expands to)
    y0, y1 = m.synthesize((40, 40), seed=2), a.synthesize((40, 40), seed=2)
    err = np.abs(y0 - y1) / max(1.0, np.abs(y0).max())
    assert np.quantile(err, 0.9) < 1e-4 and err.max() < 1e-2, (np.quantile(err, 0.9), err.max())


# --------------------------------------------------------------------------- BTF model

@pytest.fixture(scope="module")
def tiny_btf(tmp_path_factory):
    """A 15 × 15 leather dataset of 32², with a hand-made 3-subspace segmentation (by light elevation,
    so the test does not spend its time in K-means)."""
    from btfstudio.core import geometry, materials, segment
    from btfstudio.core.store import open_dataset
    path = tmp_path_factory.mktemp("mrf") / "leather.btfd"
    materials.simulate_dataset("leather", 32, geometry.sparse(), geometry.sparse(), path, seed=0).close()
    with open_dataset(path, "a") as ds:
        th = ds.lights.angles_deg[:, 0]
        group = np.digitize(th, [20.0, 50.0])
        index = np.repeat(group[None, :], ds.n_views, axis=0).astype(np.int32)
        reps = np.array([[0, int(np.flatnonzero(group == g)[0])] for g in range(3)], np.int32)
        segment.save_segmentation(ds, segment.Segmentation(index=index, representatives=reps))
    return path


@pytest.fixture(scope="module")
def tiny_model(tiny_btf):
    from btfstudio.core.models.mrf.model import fit_btf_model
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        return fit_btf_model(tiny_btf, ["car2d", "car3d", "gmrf"], seed=0)


def test_fit_btf_model_attrs_and_storage(tiny_btf, tiny_model):
    m = tiny_model
    a = m.attrs
    assert m.kind == "mrf" and m.kinds == ["car2d", "car3d", "gmrf"] and m.n_subspaces == 3
    assert a["raw_bytes_8bit"] == 15 * 15 * 32 * 32 * 3
    files = [f for f in m.path.iterdir() if f.is_file()]
    on_disk = sum(f.stat().st_size for f in files)
    # model_bytes is the folder's exact size, meta.json (which records it) included
    assert on_disk == a["model_bytes"], (on_disk, a["model_bytes"])
    from btfstudio.core.models.mrf.model import load_btf_model
    assert load_btf_model(m.path).attrs["model_bytes"] == on_disk
    assert a["compression"] == pytest.approx(a["raw_bytes_8bit"] / a["model_bytes"])
    assert a["range_map_version"] is not None and m.range_tiles is not None
    # only parameters (and the range tile) are stored, no image
    meta = json.loads((m.path / "meta.json").read_text())
    assert set(meta["arrays"]) <= {"params", "params_offsets", "index", "views", "lights", "range_tiles"}
    assert m.path.parent.name == "model-mrf"
    info = m.info()
    assert info["model_bytes"] == a["model_bytes"] and info["subspaces"] == 3


@pytest.mark.parametrize("relight", ["none", "bump", "displacement"])
def test_render_any_direction_and_size(tiny_model, relight):
    m = tiny_model
    for (tl, pl, tv, pv), size in [((45, 0, 0, 0), (32, 32)), ((37.5, 123.0, 22.0, 300.0), (40, 56)),
                                   ((70, 200, 60, 10), 96)]:
        img = m.render(tl, pl, tv, pv, size, seed=3, relight=relight)
        exp = size if isinstance(size, tuple) else (size, size)
        assert img.shape == exp + (3,) and img.dtype == np.float32
        assert np.all(np.isfinite(img)) and img.min() >= 0 and img.mean() > 0
    w = m.subspace_weights((22.0, 300.0), (37.5, 123.0))
    assert sum(w.values()) == pytest.approx(1.0) and set(w) <= {0, 1, 2}


def test_relighting_follows_the_light(tiny_model):
    m = tiny_model
    a = m.render(45, 0, 0, 0, 64, seed=1, relight="bump")
    b = m.render(45, 180, 0, 0, 64, seed=1, relight="bump")
    c = m.render(45, 0, 0, 0, 64, seed=1, relight="none")
    assert not np.allclose(a, b)                         # the shading moves with the light azimuth
    assert abs(a.mean() / c.mean() - 1) < 0.1           # the bump filter keeps the brightness


def test_model_save_load_round_trip(tiny_model):
    from btfstudio.core.models.mrf.model import load_btf_model
    m2 = load_btf_model(tiny_model.path)
    assert m2.kinds == tiny_model.kinds and np.array_equal(m2.index, tiny_model.index)
    for args in [(45, 0, 0, 0, (32, 32)), (37, 123, 22, 300, (40, 56))]:
        a = tiny_model.render(*args[:4], args[4], seed=3)
        b = m2.render(*args[:4], args[4], seed=3)
        # the file stores float32 parameters; rounding them moves the render by < 5e-4 of its range, but
        # where it swaps two nearly equal values before a marginal (rank) matching
        err = np.abs(a - b) / np.abs(a).max()
        assert np.quantile(err, 0.9) <= 5e-4 and err.max() < 2e-2, (np.quantile(err, 0.9), err.max())
    # what is loaded from disk is exactly what was stored (float32 parameters, no further loss)
    from btfstudio.core.models.mrf.model import ProbabilisticBTFModel
    mem = ProbabilisticBTFModel.from_arrays(tiny_model.to_arrays(), tiny_model.attrs)
    for args in [(45, 0, 0, 0, (32, 32)), (37, 123, 22, 300, (40, 56))]:
        np.testing.assert_array_equal(mem.render(*args[:4], args[4], seed=3), m2.render(*args[:4], args[4], seed=3))
    m3 = load_btf_model(tiny_model.path)
    assert np.array_equal(m2.render(45, 0, 0, 0, 48, seed=5), m3.render(45, 0, 0, 0, 48, seed=5))


def test_subspace_cache_is_bounded_in_bytes(tiny_model, monkeypatch):
    """Paging through many sizes and seeds keeps at most the cache bound, newest first, and a
    cached image is the same (read-only) array as a fresh synthesis."""
    from btfstudio.core.lru import ArrayLRU
    m = tiny_model
    one = m.subspace_image(0, (48, 48), seed=0)
    monkeypatch.setattr(m, "_cache", ArrayLRU(3 * one.nbytes))
    for seed in range(10):
        a = m.subspace_image(0, (48, 48), seed=seed)
        assert m.subspace_image(0, (48, 48), seed=seed) is a and not a.flags.writeable
    assert len(m._cache) == 3 and m._cache.nbytes <= 3 * one.nbytes
    assert (0, (48, 48), 9) in m._cache and (0, (48, 48), 0) not in m._cache
    np.testing.assert_array_equal(m.subspace_image(0, (48, 48), seed=0), one)


def test_array_lru_order_and_oversized_entry():
    from btfstudio.core.lru import ArrayLRU
    c = ArrayLRU(200)
    for k in "abc":
        c.get(k, lambda: np.zeros(10))          # 80 bytes each: 'a' goes when 'c' comes
    assert "a" not in c and "b" in c and "c" in c and c.nbytes == 160
    c.get("b", lambda: pytest.fail("b is cached"))   # touching 'b' makes 'c' the oldest
    c.get("d", lambda: np.zeros(10))
    assert "c" not in c and "b" in c and "d" in c
    big = c.get("e", lambda: np.zeros(100))   # alone over the bound: kept, everything else goes
    assert len(c) == 1 and c.get("e", lambda: None) is big
    c.clear()
    assert len(c) == 0 and c.nbytes == 0
    with pytest.raises(ValueError):
        ArrayLRU(-1)


def test_fit_kind_validation(tiny_btf):
    from btfstudio.core.errors import InputError
    from btfstudio.core.models.mrf.model import fit_btf_model
    with pytest.raises(InputError):
        fit_btf_model(tiny_btf, ["car2d", "car2d"], save=False)      # 3 subspaces
    with pytest.raises(InputError):
        fit_btf_model(tiny_btf, "ising", save=False)


def test_save_btf_model_stores_the_preview_and_refits_only_edited_kinds(tiny_btf):
    """Accepting a preview stores it as it is; subspaces whose kind was edited since are fitted again, and
    the result equals fitting the whole model with the edited kinds (the fit is deterministic)."""
    from btfstudio.core.errors import InputError
    from btfstudio.core.models.mrf.model import fit_btf_model, load_btf_model, save_btf_model
    from btfstudio.core.store import open_dataset
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        preview = fit_btf_model(tiny_btf, "car2d", n_levels=2, seed=3, save=False)
        assert preview.path is None and preview.fit_options.seed == 3
        with open_dataset(tiny_btf) as ds:
            before = ds.derived_versions("model-car2d") if ds.has_derived("model-car2d") else []
        same = save_btf_model(tiny_btf, preview)
        assert same.path is not None and same.path.parent.name == "model-car2d" and preview.path is None
        assert all(a is b for a, b in zip(same.subspaces, preview.subspaces))     # stored as it is
        stored = load_btf_model(same.path)
        for a, b in zip(stored.subspaces, preview.subspaces):
            np.testing.assert_allclose(a.pack(), b.pack(), rtol=1e-6)
        assert stored.attrs["model_bytes"] == sum(f.stat().st_size for f in same.path.iterdir() if f.is_file())
        edited = save_btf_model(tiny_btf, preview, ["car2d", "gmrf", "car2d"])
        full = fit_btf_model(tiny_btf, ["car2d", "gmrf", "car2d"], n_levels=2, seed=3, save=False)
    assert edited.path.parent.name == "model-mrf" and edited.kinds == ["car2d", "gmrf", "car2d"]
    assert edited.subspaces[0] is preview.subspaces[0] and edited.subspaces[2] is preview.subspaces[2]
    assert edited.subspaces[1].kind == "gmrf" and preview.kinds == ["car2d"] * 3     # the preview is unchanged
    for a, b in zip(edited.subspaces, full.subspaces):
        np.testing.assert_array_equal(a.pack(), b.pack())
    with open_dataset(tiny_btf) as ds:
        assert len(ds.derived_versions("model-car2d")) == len(before) + 1
    with pytest.raises(InputError):
        save_btf_model(tiny_btf, stored, ["gmrf", "car2d", "car2d"])       # a loaded model has no fit settings
    with pytest.raises(InputError):
        save_btf_model(tiny_btf, preview, ["car2d", "car2d"])


def test_load_rejects_non_model(tmp_path):
    from btfstudio.core.errors import InputError
    from btfstudio.core.models.mrf.model import load_btf_model
    with pytest.raises(InputError):
        load_btf_model(tmp_path)


def test_fit_cli_for_mrf_kind(tiny_btf, capsys):
    from btfstudio.cli import main
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        rc = main(["fit", "car2d", str(tiny_btf), "--quiet", "--levels", "2", "--json"])
    assert rc in (0, None)
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["kind"] == "car2d" and out["subspaces"] == 3 and out["model_bytes"] > 0


def test_synth_cli_for_mrf_kind(tiny_btf, tiny_model, tmp_path, capsys):
    from btfstudio.cli import main
    out_png = tmp_path / "s.png"
    rc = main(["synth", str(tiny_model.path), "--view", "30,0", "--light", "45,90", "--size", "48",
               "--out", str(out_png), "--json"])
    assert rc in (0, None) and out_png.exists()


@pytest.mark.parametrize("name", ["brick", "grass", "gravel"])
@pytest.mark.parametrize("kind", ["car2d", "gmrf"])
def test_synthesis_reproduces_each_plane_models_own_autocorrelation_on_real_textures(ski, name, kind):
    """Every pyramid plane's synthesis has the autocorrelation its fitted model implies (CAR: the AR
    spectral density; GMRF: its power spectrum), at the model's support lags, on scikit-image textures."""
    from btfstudio.core.models.mrf import car as car_mod, gmrf as gmrf_mod
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        m = fit_subspace(ski[name], kind, 3, seed=0)
    for k, level in enumerate(m.levels):
        pm = level[0]
        y = (car_mod.synthesize_car(pm, (256, 256), seed=5 + k) if kind == "car2d"
             else gmrf_mod.synthesize_gmrf(pm, (256, 256), seed=5 + k)).astype(np.float64)
        lags = pm.offsets if kind == "car2d" else pm.lags
        if len(lags) == 0:
            continue
        implied = (car_mod.model_autocorrelation(pm, lags)[:, 0] if kind == "car2d"
                   else gmrf_mod.model_autocorrelation(pm, lags))
        got = np.array(autocovariance_check(y, y, lags)["field"])
        assert np.abs(got - implied).max() < 0.05, (k, got, implied)
