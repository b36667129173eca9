"""Reflectance models: LM fitter, PLM, PLM-C, PCA baseline, evaluation, storage, synthesis, CLI."""
import json

import numpy as np
import pytest

from btfstudio.core.errors import InputError
from btfstudio.core.geometry import Sampling, bonn81
from btfstudio.core.models.reflectance import lafortune as lf
from btfstudio.core.models.reflectance import plm, plmc
from btfstudio.core.models.reflectance.evaluate import codes8, compression_ratio, mae_image, mae_images, raw_bytes
from btfstudio.core.models.reflectance.pca import components_for_bytes, pca_bytes, pca_field

U = bonn81().vectors


def _random_lobes(rng, n, n_lo=0.5, n_hi=20.0):
    D = np.stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n), rng.uniform(0.6, 1.4, n)], 1)
    return np.concatenate([rng.uniform(0.05, 1.0, (n, 1)), D, rng.uniform(n_lo, n_hi, (n, 1))], 1)


def test_fitter_recovers_known_lobes(rng):
    P = _random_lobes(rng, 400)
    Y = lf.lafortune_eval(P, U).T.astype(np.float64)
    p, cost, it, _ = lf.fit_samples(Y, U)
    assert np.isfinite(p).all() and np.isfinite(cost).all()
    fit = lf.lafortune_eval(p, U).T
    rms = np.sqrt(np.mean((fit - Y) ** 2, axis=1))
    assert np.percentile(rms, 99) < 2e-3
    # scale degeneracy removed: max over the lights of D·u is 1
    s = p[:, 1:4] @ U.T
    assert np.allclose(s.max(axis=1), 1.0, atol=1e-6)
    # the exponent is identifiable once the scale is fixed
    s_true = P[:, 1:4] @ U.T
    P_norm_n = P[:, 4]
    good = rms < 1e-4
    assert np.median(np.abs(p[good, 4] - P_norm_n[good]) / P_norm_n[good]) < 1e-2
    assert (s_true.max(axis=1) > 0).all()


def test_fitter_noisy_matches_or_beats_scipy(rng):
    from scipy.optimize import least_squares
    P = _random_lobes(rng, 12)
    Y = lf.lafortune_eval(P, U).T.astype(np.float64) + rng.normal(0, 0.01, (12, len(U)))
    starts = np.stack([lf._peak_start_py(y, U) for y in Y])
    p, cost, _ = lf.fit_lafortune(Y, U, start=starts)
    for k in range(len(Y)):
        def fun(q, y=Y[k]):
            return lf.lafortune_eval(q, U) - y
        r = least_squares(fun, p[k] * [1, 1, 1, 1, 1.01], method="lm")
        assert cost[k] <= 2 * r.cost * (1 + 1e-3) + 1e-9  # we are at (or below) scipy's minimum nearby


def test_black_constant_and_missing_abrdfs():
    L = len(U)
    Y = np.stack([np.zeros(L), np.full(L, 0.4), np.full(L, 1e-6), np.full(L, np.nan)])
    Y2 = np.full(L, 0.3)
    Y2[::3] = np.nan
    Y = np.vstack([Y, Y2, np.where(np.arange(L) % 2, np.inf, 0.2)])
    p, cost, _, _ = lf.fit_samples(Y, U)
    assert np.isfinite(p).all() and np.isfinite(cost).all()
    fit = lf.lafortune_eval(p, U).T
    assert np.allclose(fit[0], 0) and p[0, 0] == 0
    assert np.allclose(fit[1], 0.4, atol=2e-3)  # constant ABRDF: n -> small
    assert np.allclose(fit[4], 0.3, atol=2e-3)  # missing samples ignored
    assert np.allclose(fit[5], 0.2, atol=2e-3)  # inf treated as missing


def test_saturated_samples_are_one_sided(rng):
    P = np.array([[2.0, 0.2, 0.1, 1.0, 8.0]])
    truth = lf.lafortune_eval(P, U).T[0].astype(np.float64)
    clipped = np.minimum(truth, 1.0)
    assert (truth > 1.0).sum() >= 3
    p_naive, _, _, _ = lf.fit_samples(clipped[None], U)
    p_sat, _, _, _ = lf.fit_samples(clipped[None], U, saturation=1.0)
    err_naive = np.abs(lf.lafortune_eval(p_naive, U).T[0] - truth).max()
    err_sat = np.abs(lf.lafortune_eval(p_sat, U).T[0] - truth).max()
    assert err_sat < 0.05 < err_naive


def test_grazing_lights_and_huge_exponents(rng):
    grazing = Sampling.from_rings("grazing", ((0, 1), (45, 8), (80, 12), (89, 16), (89.9, 16)))
    Ug = grazing.vectors
    P = np.array([[0.8, 0.0, 0.0, 1.0, 500.0], [0.5, 0.3, 0.0, 1.0, 3000.0], [0.6, 0.9, 0.1, 0.05, 40.0],
                  [1.0, -1.0, 0.0, 0.02, 2.0]])
    Y = lf.lafortune_eval(P, Ug).T.astype(np.float64)
    for mode in lf.START_MODES:
        p, cost, _, _ = lf.fit_samples(Y, Ug, start_mode=mode, n_max=1e4)
        assert np.isfinite(p).all() and np.isfinite(cost).all()
        assert (p[:, 4] <= 1e4).all() and (p[:, 0] >= 0).all()
    p, cost, _, _ = lf.fit_samples(Y, Ug)
    fit = lf.lafortune_eval(p, Ug).T
    assert np.abs(fit - Y).max() < 0.02
    # exponents beyond n_max are clamped but stay finite
    p2, c2, _, _ = lf.fit_samples(Y[:2], Ug, n_max=50.0)
    assert np.isfinite(p2).all() and (p2[:, 4] <= 50.0).all()


def test_fitter_bad_input():
    with pytest.raises(InputError):
        lf.fit_lafortune(np.zeros((3, 10)), U)
    with pytest.raises(InputError):
        lf.fit_samples(np.zeros((3, len(U))), U, start_mode="nope")


def test_alg4_mapping_identity_and_tone_curve(rng):
    a = rng.integers(0, 256, (40, 40))
    m, h = plm.match_mapping(a, a)
    occ = h > 0
    assert np.abs(m[occ] - np.arange(256)[occ]).max() <= 1
    # the original is a monotone tone curve of the LM estimate: PLM recovers it
    lm = rng.uniform(0.01, 0.8, (1, 32, 32, 3)).astype(np.float32)
    orig = (lm ** 1.6) * 1.1
    coef = plm.fit_mappings_field(lm, orig, degree=5)
    out = plm.apply_mappings_field(lm, coef)
    assert mae_images(orig, out).max() < 2.5 / 255
    assert mae_images(orig, lm).max() > 10 / 255


def test_identity_guard_and_regression_mapping(rng):
    orig = rng.uniform(0.05, 0.6, (2, 16, 16, 3)).astype(np.float32)
    lm = orig.copy()  # a perfect LM: no mapping may make it worse
    for mapping in ("histogram", "regression"):
        coef = plm.fit_mappings_field(lm, orig, mapping=mapping)
        assert plm.is_identity(coef).all()
        assert np.array_equal(plm.apply_mappings_field(lm, coef), lm)  # exactly LM, no round trip
    noisy = np.clip(orig ** 1.4 + rng.normal(0, 0.02, orig.shape), 0, 1).astype(np.float32)
    c_h = plm.fit_mappings_field(orig, noisy, mapping="histogram")
    c_r = plm.fit_mappings_field(orig, noisy, mapping="regression")
    e_h = mae_images(noisy, plm.apply_mappings_field(orig, c_h)).mean()
    e_r = mae_images(noisy, plm.apply_mappings_field(orig, c_r)).mean()
    assert e_r <= e_h + 0.5 / 255 and e_r < mae_images(noisy, orig).mean()
    with pytest.raises(InputError):
        plm.fit_mappings_field(lm, orig, mapping="nope")


def test_mae_definition():
    a = np.zeros((4, 4, 3), np.float32)
    b = np.zeros((4, 4, 3), np.float32)
    b[0, 0, 0] = 1.0
    assert mae_image(a, b) == pytest.approx(255 / 255 / 48)
    assert codes8(np.array([1.0, 0.0, 2.0])).tolist() == [255, 0, 255]
    assert raw_bytes(81, 81, 10, 10) == 81 * 81 * 300
    assert compression_ratio(300, 1, 1, 10, 10) == 1.0


def test_jeffrey_subset_and_kmeans(rng):
    P = rng.random((3, 256))
    P /= P.sum(1, keepdims=True)
    assert plmc.jeffrey_divergence(P[0], P[0]) == pytest.approx(0.0, abs=1e-9)
    assert plmc.jeffrey_divergence(P[0], P[1]) == pytest.approx(plmc.jeffrey_divergence(P[1], P[0]))
    assert plmc.jeffrey_divergence(P[0], P[1]) > 0
    S = Sampling.from_rings("s", ((0, 1), (30, 4), (60, 6)))
    field = np.stack([np.full((8, 8, 3), 0.1 * (i % 4) + 0.05, np.float32) for i in range(len(S))])
    field[0] = 0.9
    sub = plmc.choose_subset(field, S.angles_deg, 4)
    assert sub[0] == 0 and len(set(sub.tolist())) == len(sub)
    X = np.concatenate([rng.normal(0, 0.01, (20, 2)), rng.normal(5, 0.01, (20, 2))]).astype(np.float32)
    lab1, _ = plmc.kmeans(X, 2, seed=3)
    lab2, _ = plmc.kmeans(X, 2, seed=3)
    assert (lab1 == lab2).all() and len(set(lab1[:20])) == 1 and lab1[0] != lab1[-1]


@pytest.mark.parametrize("features", ["subset", "pca"])
def test_plmc_reproduces_few_distinct_abrdfs(rng, features):
    lobes = _random_lobes(rng, 6, 1.0, 10.0)
    lab = rng.integers(0, 6, (12, 12))
    params = np.stack([lobes[lab]] * 3, axis=2)  # (H, W, 3, 5), all channels alike
    params[..., 1, 0] *= 0.7
    field = lf.lafortune_eval(params, U)
    idx, table, coef, sub = plmc.fit_plmc_field(field, bonn81().angles_deg, clusters=8, features=features)
    assert idx.dtype == np.uint8 and idx.shape == (12, 12) and table.shape[1:] == (3, 5)
    t32 = table.astype(np.float32)
    lm = lf.lafortune_eval(t32[idx.astype(int)], U)
    out = plm.apply_mappings_field(lm, coef.astype(np.float32))
    assert mae_images(field, out).mean() < 1.5 / 255


def test_pca_baseline(rng):
    F = rng.uniform(0, 1, (10, 6, 6, 3)).astype(np.float32)
    assert mae_images(F, pca_field(F, 10)).max() < 1 / 255  # all components: exact
    assert mae_images(F, pca_field(F, 2)).mean() > mae_images(F, pca_field(F, 8)).mean()
    k = components_for_bytes(pca_bytes(3, 6, 6, 10), 6, 6, 10)
    assert k == 3


# ----------------------------------------------------------------------------- dataset level

@pytest.fixture
def lobe_dataset(tmp_path, rng):
    """A tiny dataset whose every reflectance field is exactly a per-pixel Lafortune lobe."""
    from btfstudio.core.store import create_dataset
    views = Sampling.from_rings("v", ((0, 1), (45, 3)))
    lights = bonn81()
    H = W = 8
    ds = create_dataset(tmp_path / "lobes.btfd", views, lights, H, W, material="lobes")
    base = _random_lobes(rng, H * W, 1.0, 12.0).reshape(H, W, 5)
    for v in range(len(views)):
        P = np.stack([base, base, base], axis=2).copy()
        P[..., 0] *= np.array([1.0, 0.8, 0.6])[None, None, :, None][..., 0] * (1 - 0.1 * v)
        imgs = lf.lafortune_eval(P, lights.vectors)
        for l in range(len(lights)):
            ds.write_image(v, l, imgs[l])
    ds.flush()
    ds.close()
    return tmp_path / "lobes.btfd"


def test_fit_model_store_load_render(lobe_dataset):
    from btfstudio.core.models.reflectance.fitting import fit_model
    from btfstudio.core.models.reflectance.model import load_model
    from btfstudio.core.store import open_dataset
    with open_dataset(lobe_dataset, "a") as ds:
        r_lm = fit_model(ds, "lm")
        r = fit_model(ds, "plm")
        rc = fit_model(ds, "plmc", clusters=64)
        f0 = ds.read_reflectance_field(2)
    assert r_lm["mae"] < 1 / 255 and r["mae"] < 1.5 / 255 and rc["mae"] < 3 / 255
    assert rc["compression"] > r["compression"] > 1
    assert len(r["mae_curve"]) == 4
    m = load_model(lobe_dataset, "plm")
    assert m.kind == "plm" and m.info()["views"] == 4
    # render at a sampled direction equals the model image there
    li = 30
    tl, pl = bonn81().angles_deg[li]
    img = m.render(tl, pl, 45.0, 120.0)
    assert np.abs(img - m.image(2, li)).max() < 1e-4
    assert mae_image(f0[li], img) < 2 / 255
    # any direction: finite, between the neighbours
    img2 = m.render(37.0, 11.0, 20.0, 200.0)
    assert img2.shape == (8, 8, 3) and np.isfinite(img2).all()
    mc = load_model(lobe_dataset)  # latest preferred kind: plmc
    assert mc.kind == "plmc" and mc.view_params(1).shape == (8, 8, 3, 5)


def test_fit_model_resumes_from_checkpoint(lobe_dataset, monkeypatch):
    from btfstudio.core.errors import Cancelled
    from btfstudio.core.progress import Progress
    from btfstudio.core.models.reflectance import fitting
    from btfstudio.core.store import open_dataset
    calls = []
    real = fitting.fit_view

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)
    monkeypatch.setattr(fitting, "fit_view", counting)

    class StopAt(Progress):
        def update(self, done, total, message=""):
            if done >= 2:
                raise Cancelled("test")
    with open_dataset(lobe_dataset, "a") as ds:
        with pytest.raises(Cancelled):
            fitting.fit_model(ds, "lm", progress=StopAt())
        assert len(calls) == 2
        r = fitting.fit_model(ds, "lm")
    assert len(calls) == 4  # views 0 and 1 came from the checkpoint
    assert not (lobe_dataset / "derived" / ".partial-model-lm").exists()
    assert r["mae"] < 1 / 255


def test_cli_fit_and_synth(lobe_dataset, tmp_path, capsys):
    from btfstudio.cli import main
    assert main(["fit", "plm", str(lobe_dataset), "--json", "--quiet", "--views", "0,2"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["kind"] == "plm" and len(out["mae_curve"]) == 2 and out["bytes"] > 0
    png = tmp_path / "s.png"
    assert main(["synth", str(lobe_dataset), "--view", "10,20", "--light", "40,90", "--size", "20",
                 "--out", str(png), "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert png.exists() and res["width"] == 20 and res["kind"] == "plm"
    assert main(["synth", str(lobe_dataset), "--view", "10", "--light", "40,90", "--out", str(png)]) == 2
    capsys.readouterr()
    assert main(["info", res["model"], "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["kind"] == "plm" and info["views"] == 2 and info["bytes"] > 0 and info["compression"] > 1
    assert main(["fit", "lm", str(tmp_path / "missing"), "--quiet"]) == 2


def test_registry_is_extensible():
    """A kind registered with an options dataclass appears in `btfstudio fit`, its flags built from the fields."""
    import argparse
    from dataclasses import dataclass
    from btfstudio.core.models import registry as reg
    from btfstudio.core.options import option
    from btfstudio.commands import fit as fitcmd

    @dataclass(frozen=True)
    class DummyOptions:
        x: int = option(3, "a number")
        fast: bool = option(False, "go fast")

    reg.register_kind("dummy-test", help="a test kind", options=DummyOptions,
                      fit=lambda path, options, run, progress=None: {"x": options.x, "fast": options.fast, "path": path},
                      load=lambda d: None)
    try:
        p = argparse.ArgumentParser()
        fitcmd.register(p.add_subparsers(dest="command"))
        args = p.parse_args(["fit", "dummy-test", "DS", "--x", "7", "--quiet"])
        assert args.func(args) == {"x": 7, "fast": False, "path": "DS"}
        args = p.parse_args(["fit", "dummy-test", "DS", "--fast", "--quiet"])
        assert args.func(args) == {"x": 3, "fast": True, "path": "DS"}
        assert reg.kind_of_meta({"attrs": {"kind": "dummy-test"}}).name == "dummy-test"
    finally:
        reg._KINDS.pop("dummy-test", None)


def test_mapping_bound_is_a_lower_bound_and_exact_for_monotone_distortions():
    from btfstudio.core.models.reflectance.evaluate import mapping_bound_images, mae_images
    from btfstudio.core.models.reflectance.plm import apply_mappings_field, fit_mappings_field
    rng = np.random.default_rng(3)
    orig = rng.uniform(0.02, 0.9, (4, 24, 24, 3)).astype(np.float32)
    # an estimate that is a monotone distortion of the original: some mapping undoes it (bound ~0)
    est = (orig ** 1.7 * 0.6).astype(np.float32)
    assert np.all(mapping_bound_images(orig, est) < 0.5 / 255)
    # a noisy estimate: the bound is positive and no fitted mapping (PLM) beats it
    noisy = np.clip(orig * rng.uniform(0.7, 1.3, orig.shape), 0, 1).astype(np.float32)
    bound = mapping_bound_images(orig, noisy)
    assert np.all(bound > 1.0 / 255)
    for mapping in ("histogram", "regression"):
        coef = fit_mappings_field(noisy, orig, mapping=mapping)
        plm = mae_images(orig, apply_mappings_field(noisy, coef))
        assert np.all(plm >= bound - 1e-12), (mapping, plm, bound)
    # the identity mapping is one of the candidates, so the bound never exceeds the estimate's own MAE
    assert np.all(bound <= mae_images(orig, noisy) + 1e-12)


def test_vq_floor_is_zero_for_few_distinct_abrdfs_and_falls_with_clusters():
    from btfstudio.core.models.reflectance.evaluate import vq_floor_field
    rng = np.random.default_rng(5)
    proto = rng.uniform(0.05, 0.8, (6, 9, 3)).astype(np.float32)  # 6 distinct ABRDFs over 9 lights
    lab = rng.integers(0, 6, (20, 20))
    field = np.moveaxis(proto[lab], 2, 0)  # (9, 20, 20, 3)
    assert vq_floor_field(field, 6, seed=0) == 0.0
    noisy = np.clip(field * rng.uniform(0.8, 1.2, field.shape), 0, 1).astype(np.float32)
    e2, e6, e50 = (vq_floor_field(noisy, k, seed=0) for k in (2, 6, 50))
    assert e2 > e6 > e50 > 0


def _shadowed_field(rng, H=16, W=16):
    """Lobes with a per-pixel cast-shadow pattern and a tone curve: one lobe cannot fit it, PLM partly can."""
    lights = bonn81()
    P = _random_lobes(rng, H * W * 3, 1.0, 10.0).reshape(H, W, 3, 5)
    f = lf.lafortune_eval(P, lights.vectors)  # (L, H, W, 3)
    th = lights.angles_deg[:, 0]
    shade = rng.uniform(40, 80, (H, W))  # a pixel is shadowed beyond its own horizon
    f = f * np.where(th[:, None, None] > shade[None], 0.25, 1.0)[..., None]
    return (f / (1 + f)).astype(np.float32), lights  # a global tone curve


def test_invert_mappings_round_trip(rng):
    from btfstudio.core.models.reflectance.refine import invert_mappings
    s = rng.uniform(0, 1, (3, 50, 2)).astype(np.float32)
    ident = np.broadcast_to(plm.identity_coef(5), (3, 2, 6)).copy()
    assert np.abs(invert_mappings(ident, s) - s).max() < 1e-3
    # a monotone curve s -> s^2 (fitted as Chebyshev coefficients): apply(invert(t)) ~ t
    x = np.linspace(0, 1, 200)
    c = np.polynomial.chebyshev.chebfit(2 * x - 1, x ** 2, 5)
    coef = np.broadcast_to(c, (3, 2, 6)).copy()
    back = invert_mappings(coef, s)
    t = np.stack([plm.apply_mapping(coef[i, 0], back[i, :, 0]) for i in range(3)])
    assert np.abs(t - s[..., 0]).max() < 2e-3
    # a constant mapping carries nothing back: values pass through
    const = np.zeros((3, 2, 6))
    assert np.array_equal(invert_mappings(const, s), s)


def test_refine_plm_lowers_the_error_and_never_raises_it(rng):
    from btfstudio.core.models.reflectance.refine import refine_plm
    F, lights = _shadowed_field(rng)
    P, _, _ = lf.fit_reflectance_field(F, lights.angles_deg)
    lm = lf.lafortune_eval(P, lights.vectors)
    coef = plm.fit_mappings_field(lm, F)
    first = mae_images(F, plm.apply_mappings_field(lm, coef)).mean()
    P2, c2, hist = refine_plm(F, lights.angles_deg, P, coef, iterations=3)
    assert hist[0] == pytest.approx(first, abs=2e-5)
    after = mae_images(F, plm.apply_mappings_field(lf.lafortune_eval(P2, lights.vectors), c2)).mean()
    assert after == pytest.approx(min(hist), abs=2e-5)
    assert after < 0.9 * first, (first, after, hist)
    assert np.isfinite(P2).all() and np.isfinite(c2).all()
    # zero rounds: the input comes back unchanged
    P3, c3, h3 = refine_plm(F, lights.angles_deg, P, coef, iterations=0)
    assert np.array_equal(P3, P) and np.array_equal(c3, coef) and len(h3) == 1


def test_refine_plm_black_saturated_and_missing_samples(rng):
    from btfstudio.core.models.reflectance.refine import refine_plm
    F, lights = _shadowed_field(rng, 8, 8)
    F[:, 0, 0] = 0.0  # a black pixel
    F[:, 1, 1] = 1.0  # a saturated one
    F[::7, 2, 2] = np.nan  # missing samples
    P, _, _ = lf.fit_reflectance_field(F, lights.angles_deg)
    lm = lf.lafortune_eval(P, lights.vectors)
    coef = plm.fit_mappings_field(lm, F)
    P2, c2, hist = refine_plm(F, lights.angles_deg, P, coef, iterations=2)
    assert np.isfinite(P2).all() and np.isfinite(c2).all() and np.isfinite(hist).all()
    after = mae_images(F, plm.apply_mappings_field(lf.lafortune_eval(P2, lights.vectors), c2)).mean()
    assert after <= hist[0] + 2e-5  # the best round is kept: never worse than the first pass


@pytest.mark.parametrize("index_mode", ["rgb", "channel"])
def test_refine_plmc_keeps_layout_and_lowers_the_error(rng, index_mode):
    from btfstudio.core.models.reflectance.refine import refine_plmc
    F, lights = _shadowed_field(rng)
    idx, table, coef, _ = plmc.fit_plmc_field(F, lights.angles_deg, clusters=12, index_mode=index_mode)

    def err(idx, table, coef):
        t = table.astype(np.float32)
        par = t[idx.astype(np.int64)] if idx.ndim == 2 else np.stack(
            [t[idx[..., c].astype(np.int64), c] for c in range(3)], axis=2)
        return mae_images(F, plm.apply_mappings_field(lf.lafortune_eval(par, lights.vectors),
                                                      coef.astype(np.float32))).mean()
    first = err(idx, table, coef)
    i2, t2, c2, hist = refine_plmc(F, lights.angles_deg, idx, table, coef, iterations=3)
    assert i2.shape == idx.shape and i2.dtype == idx.dtype and t2.dtype == table.dtype == c2.dtype
    assert hist[0] == pytest.approx(first, abs=2e-5)
    assert err(i2, t2, c2) == pytest.approx(min(hist), abs=2e-5)
    assert min(hist) < first
    assert int(i2.max()) < table.shape[0] and np.isfinite(t2.astype(np.float32)).all()


def test_fitter_weights(rng):
    """Unit weights change nothing; a zero weight removes a sample exactly as a missing one does."""
    lights = bonn81()
    P = _random_lobes(rng, 200, 1.0, 10.0)
    Y = lf.lafortune_eval(P, lights.vectors).T.astype(np.float64)
    Y = Y * rng.uniform(0.9, 1.1, Y.shape)
    a, ca, _ = lf.fit_lafortune(Y, lights.vectors, peak_start=True)
    b, cb, _ = lf.fit_lafortune(Y, lights.vectors, peak_start=True, weights=np.ones(Y.shape[1]))
    assert np.array_equal(a, b) and np.array_equal(ca, cb)
    w = np.ones_like(Y)
    w[:, ::5] = 0.0
    Yo = Y.copy()
    Yo[:, ::5] = 50.0  # outliers where the weight is 0
    Yn = Y.copy()
    Yn[:, ::5] = np.nan
    c, cc, _ = lf.fit_lafortune(Yo, lights.vectors, peak_start=True, weights=w)
    d, cd, _ = lf.fit_lafortune(Yn, lights.vectors, peak_start=True)
    assert np.allclose(c, d, rtol=1e-6, atol=1e-9) and np.allclose(cc, cd, rtol=1e-6, atol=1e-12)
    # a weight of 4 on every sample scales the cost by 4 and leaves the parameters
    e, ce, _ = lf.fit_lafortune(Y, lights.vectors, peak_start=True, weights=np.full(Y.shape, 4.0))
    assert np.allclose(e, a, rtol=1e-6, atol=1e-9) and np.allclose(ce, 4 * ca, rtol=1e-6)
    with pytest.raises(InputError, match="weights"):
        lf.fit_lafortune(Y, lights.vectors, weights=np.ones((3, Y.shape[1])))
    # NaN / inf / negative weights are treated as 0, and the result stays finite
    bad = rng.uniform(0, 1, Y.shape)
    bad[:, 0] = np.nan
    bad[:, 1] = np.inf
    bad[:, 2] = -1.0
    f, cf, _ = lf.fit_lafortune(Y, lights.vectors, weights=bad)
    assert np.isfinite(f).all() and np.isfinite(cf).all()


def test_encoded_weights_follow_the_srgb_slope():
    from btfstudio.core.models.reflectance.refine import encoded_weights
    y = np.array([0.0, 0.002, 0.01, 0.2, 1.0, 3.0])
    w = encoded_weights(y, 1.0, domain="encoded")
    slope = np.array([12.92, 12.92, (1.055 / 2.4) * 0.01 ** (1 / 2.4 - 1), (1.055 / 2.4) * 0.2 ** (1 / 2.4 - 1),
                      1.055 / 2.4, 1.055 / 2.4])
    assert np.allclose(w / w[0], (slope / slope[0]) ** 2)
    assert encoded_weights(y, domain="linear") is None
    # encoded-l1 divides by the 8-bit residual of the current model (at least half a code)
    w1 = encoded_weights(y[:4], 1.0, domain="encoded-l1", model=y[:4] * np.array([1, 1, 1, 1.5]))
    assert w1[3] < 0.1 * w1[2]
    with pytest.raises(InputError, match="refinement domain"):
        encoded_weights(y, domain="log")


@pytest.mark.parametrize("domain", ["encoded", "encoded-l1", "both"])
def test_refine_plm_domains(rng, domain):
    """Every refinement domain keeps the best round; 'both' is at least as good as its two candidates."""
    from btfstudio.core.models.reflectance.refine import refine_plm
    F, lights = _shadowed_field(rng)
    F[:, 0, 0] = 0.0
    F[:, 1, 1] = 1.0
    P, _, _ = lf.fit_reflectance_field(F, lights.angles_deg)
    coef = plm.fit_mappings_field(lf.lafortune_eval(P, lights.vectors), F)
    P2, c2, hist = refine_plm(F, lights.angles_deg, P, coef, iterations=2, domain=domain)
    after = mae_images(F, plm.apply_mappings_field(lf.lafortune_eval(P2, lights.vectors), c2)).mean()
    assert np.isfinite(P2).all() and after == pytest.approx(min(hist), abs=2e-5) and after < hist[0]
    if domain == "both":
        for one in ("linear", "encoded-l1"):
            _, _, h1 = refine_plm(F, lights.angles_deg, P, coef, iterations=1, domain=one)
            _, _, hb = refine_plm(F, lights.angles_deg, P, coef, iterations=1, domain="both")
            assert hb[1] <= h1[1] + 2e-5, (one, h1, hb)


def test_refine_domain_setting_is_checked():
    from btfstudio.core.models.reflectance.fitting import settings_for
    assert settings_for("plm")["refine_domain"] == "both"
    assert settings_for("plmc", refine_domain="linear")["refine_domain"] == "linear"
    with pytest.raises(InputError, match="refine_domain"):
        settings_for("plm", refine_domain="log")


def test_best_mapping_is_the_better_of_both_per_image(rng):
    F, lights = _shadowed_field(rng)
    P, _, _ = lf.fit_reflectance_field(F, lights.angles_deg)
    lm = lf.lafortune_eval(P, lights.vectors)
    errs = {m: mae_images(F, plm.apply_mappings_field(lm, plm.fit_mappings_field(lm, F, mapping=m)))
            for m in ("histogram", "regression", "best")}
    assert np.all(errs["best"] <= np.minimum(errs["histogram"], errs["regression"]) + 1e-6)
    assert errs["best"].mean() <= min(errs["histogram"].mean(), errs["regression"].mean()) + 1e-9
    with pytest.raises(InputError, match="mapping"):
        plm.fit_mappings_field(lm, F, mapping="spline")


@pytest.mark.parametrize("kind", ["plm", "plmc"])
def test_refine_with_best_mapping_is_no_worse_than_alg4(rng, kind):
    """'best' refines with Alg. 4 mappings and chooses per image at the end: never worse than Alg. 4."""
    from btfstudio.core.models.reflectance.fitting import fit_view, settings_for
    F, lights = _shadowed_field(rng, 12, 12)
    e = {}
    for m in ("histogram", "best"):
        s = settings_for(kind, mapping=m, refine=2, **({"clusters": 16} if kind == "plmc" else {}))
        out = fit_view(F, lights.angles_deg, kind, s, seed=0)
        e[m] = float(out["mae"].mean())
        assert float(out["mae"].mean()) == pytest.approx(min(out["refine_history"]), abs=2e-4)
    assert e["best"] <= e["histogram"] + 1e-6, e
