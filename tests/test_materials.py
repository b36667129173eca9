"""Physical checks of the virtual materials and their renderer (issue 3 "Must show")."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from btfstudio.core.errors import DatasetError, InputError
from btfstudio.core.geometry import sampling, sph_to_vec_deg
from btfstudio.core.materials import PRESETS, Material, directional_albedo, eval_brdf, ground_truth, make_material, material_from_dataset, render_image, render_images, simulate_dataset
from btfstudio.core.store import open_dataset


def _random_dirs(rng, n):
    """Uniform directions on the upper hemisphere, away from the exact horizon."""
    z = rng.uniform(0.02, 1.0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)


# --------------------------------------------------------------------------- the BRDF kernel

def test_kernel_reciprocity():
    rng = np.random.default_rng(1)
    n = 2000
    l, v = _random_dirs(rng, n), _random_dirs(rng, n)
    alb = rng.uniform(0, 1, (n, 3))
    rs = rng.uniform(0, 1, n)
    ax, ay = rng.uniform(0.02, 1, n), rng.uniform(0.02, 1, n)
    m = rng.uniform(0, 1, n)
    a = eval_brdf(l, v, alb, rs, ax, ay, m)
    b = eval_brdf(v, l, alb, rs, ax, ay, m)
    assert np.all(a > 0)
    assert np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-12)) < 1e-6
    # anisotropic: rotating the view about the normal changes the value (the test can fail)
    rot = v.copy()
    rot[:, 0], rot[:, 1] = -v[:, 1], v[:, 0]
    c = eval_brdf(l, rot, alb, rs, ax, ay, m)
    assert np.max(np.abs(a - c) / a) > 0.1


def test_rendered_image_reciprocity_without_shadowing():
    """Per pixel, image(l, v) / cosθv_local == image(v, l) / cosθl_local when nothing occludes."""
    mat = make_material("wood", 32, seed=3)
    opts = dict(shadows=False, masking=False, subsurface=False, interreflection=0.0)
    a = render_image(mat, 50, 20, 35, 200, **opts).astype(np.float64)
    b = render_image(mat, 35, 200, 50, 20, **opts).astype(np.float64)
    n = mat.normals.astype(np.float64)
    cl = np.clip(n @ sph_to_vec_deg(50, 20), 0, None)[..., None]
    cv = np.clip(n @ sph_to_vec_deg(35, 200), 0, None)[..., None]
    ok = (cl[..., 0] > 0.05) & (cv[..., 0] > 0.05)
    assert ok.mean() > 0.9
    fa, fb = (a / cl)[ok], (b / cv)[ok]
    assert np.max(np.abs(fa - fb) / np.maximum(fa, 1e-9)) < 1e-4  # float32 images
    # with shadowing and masking the apparent BRDF is no longer reciprocal (thesis sec. 2.3.2)
    rough = make_material("wool", 32, seed=3)
    n = rough.normals.astype(np.float64)
    cl = np.clip(n @ sph_to_vec_deg(70, 20), 0, None)[..., None]
    cv = np.clip(n @ sph_to_vec_deg(35, 200), 0, None)[..., None]
    sh = dict(masking=False, subsurface=False, interreflection=0.0)
    a = render_image(rough, 70, 20, 35, 200, **sh).astype(np.float64) * cv
    b = render_image(rough, 35, 200, 70, 20, **sh).astype(np.float64) * cl
    a0 = render_image(rough, 70, 20, 35, 200, shadows=False, **sh).astype(np.float64) * cv
    b0 = render_image(rough, 35, 200, 70, 20, shadows=False, **sh).astype(np.float64) * cl
    assert np.max(np.abs(a0 - b0)) < 1e-4 * np.max(a0)
    differ = np.abs(a - b)[..., 1] > 0.1 * np.maximum(a, b)[..., 1]
    assert differ.mean() > 0.03


def test_quadrature_is_accurate():
    """The albedo integrator itself: a white Lambertian integrates to 1, a narrow metal lobe near 1."""
    for vz in (1.0, 0.5, 0.1):
        v = np.array([math.sqrt(1 - vz * vz), 0, vz])
        w = directional_albedo(v, np.ones(3), 0.0, 0.5, 0.5, 0.0, n_theta=128, n_phi=128)
        assert np.allclose(w, 1.0, atol=2e-3)
    g = directional_albedo([0, 0, 1], np.ones(3), 1.0, 0.05, 0.05, 1.0, n_theta=128, n_phi=128)
    assert 0.97 < g[0] <= 1.0


@pytest.mark.parametrize("preset", PRESETS)
def test_energy_conservation(preset):
    """Directional albedo ≤ 1 at 200 random view directions for the preset's extreme parameters."""
    mat = make_material(preset, 32, seed=0)
    p = mat.params
    bound = p["specular"] + (1 - p["specular"]) * (1 - p["metallic"]) * mat.albedo.max(axis=2)
    rough = np.minimum(p["roughness_x"], p["roughness_y"])
    picks = {int(np.argmax(bound)), int(np.argmin(rough)), int(np.argmax(mat.albedo.sum(2)))}
    rng = np.random.default_rng(7)
    views = _random_dirs(rng, 200)
    worst = 0.0
    for k in picks:
        i, j = divmod(k, mat.size)
        args = (mat.albedo[i, j].astype(np.float64), float(p["specular"][i, j]), float(p["roughness_x"][i, j]),
                float(p["roughness_y"][i, j]), float(p["metallic"][i, j]))
        for v in views:
            worst = max(worst, float(directional_albedo(v, *args, n_theta=96, n_phi=96).max()))
    assert 0.05 < worst <= 1.0


def test_flat_lambertian_cosine_law():
    mat = make_material("lambertian", 32, seed=0, relief=0.0)
    assert np.allclose(mat.normals[..., 2], 1.0)
    for tl in (0, 15, 30, 45, 60, 75):
        for (tv, pv) in ((0, 0), (45, 120), (75, 300)):
            img = render_image(mat, tl, 37.0, tv, pv)
            np.testing.assert_allclose(img, mat.albedo * math.cos(math.radians(tl)), rtol=1e-5, atol=1e-6)


# --------------------------------------------------------------------------- shadows and parallax

def _step_material(n=128, h0=0.05):
    x = (np.arange(n) + 0.5) / n
    row = np.where((x >= 0.25) & (x < 0.5), h0, 0.0)
    return Material.from_maps(np.tile(row, (n, 1)), 0.8)


@pytest.mark.parametrize("theta_l", [60.0, 45.0])
@pytest.mark.parametrize("phi_l", [0.0, 180.0, 90.0])
def test_step_shadow_length(theta_l, phi_l):
    """A plateau of height h0 casts a shadow h0·tan θl long onto the ground beside it.

    The renderer's surface is the bilinear interpolant of the pixel-centre heights, so the top
    edge of the step lies at the centre of the plateau's first pixel; the shadow tip must lie
    h0·tan θl (in pixels) from it, and pixel-centre sampling places the first shadowed pixel
    within one pixel beyond the exact tip.
    """
    n, h0 = 128, 0.05
    mat = _step_material(n, h0)
    if phi_l == 90.0:  # the same step turned by 90°: light from +y (up), shadow down the image
        mat = Material.from_maps(np.rot90(mat.height, 1).copy(), 0.8)
    img = render_image(mat, theta_l, phi_l, 0, 0).astype(np.float64)
    lit = render_image(mat, theta_l, phi_l, 0, 0, shadows=False).astype(np.float64)
    if phi_l == 90.0:
        img, lit = np.rot90(img, -1), np.rot90(lit, -1)   # back to a step along x
    img, lit = img[n // 2, :, 1], lit[n // 2, :, 1]
    frac = np.where(lit > 0, 1 - img / np.maximum(lit, 1e-12), 0.0)
    shadow_px = h0 * n * math.tan(math.radians(theta_l))
    if phi_l in (0.0, 90.0):   # light from +x: shadow to the left of the plateau's first pixel (32)
        edge, ground = 32, np.arange(0, 31)
        first = ground[frac[ground] > 1e-6].min()
        tip = edge - shadow_px
        assert tip <= first < tip + 1, (first, tip)
        body = np.arange(first + 1, 31)
    else:                      # light from -x: shadow to the right of the last plateau pixel (63)
        edge, ground = 63, np.arange(65, n)
        last = ground[frac[ground] > 1e-6].max()
        tip = edge + shadow_px
        assert tip - 1 < last <= tip, (last, tip)
        body = np.arange(65, last)
    assert np.all(frac[body] > 0.999)                     # the shadow is solid up to its tip
    lo, hi = int(math.floor(min(body.min(), tip))) - 2, int(math.ceil(max(body.max(), tip))) + 2
    far = ground[(ground < lo) | (ground > hi)]
    assert len(far) > 10
    assert np.all(frac[far] < 1e-6)                       # and nothing beyond it is shadowed
    assert np.all(frac[33:63] < 1e-6)                     # the plateau top is lit


def test_raised_feature_parallax():
    n, h0 = 128, 0.04
    x = (np.arange(n) + 0.5) / n
    inside = (np.abs(x - 0.5) < 0.08)
    block = inside[None, :] & inside[:, None]
    h = np.where(block, h0, 0.0)
    mat = Material.from_maps(h, np.where(block[..., None], 0.9, 0.1))  # a white block on dark ground
    top0 = render_image(mat, 0, 0, 0, 0)[..., 1] > 0.5
    top60 = render_image(mat, 0, 0, 60, 0)[..., 1] > 0.5
    cols = np.arange(n)
    c0 = (top0 * cols).sum() / top0.sum()
    c60 = (top60 * cols).sum() / top60.sum()
    expected_px = -h0 * math.tan(math.radians(60)) * n   # away from a viewer on the +x side
    assert abs((c60 - c0) - expected_px) < 0.5, (c60 - c0, expected_px)
    assert abs(top60.sum() - top0.sum()) <= 2 * n * 0.16 * n * 0.02 + 4
    # without masking there is no parallax
    flat = render_image(mat, 0, 0, 60, 0, masking=False)[..., 1] > 0.5
    assert abs((flat * cols).sum() / flat.sum() - c0) < 1e-6
    # a viewer at φ = 90° (+y, up in the image) shifts it down the image (increasing rows)
    top_up = render_image(mat, 0, 0, 60, 90)[..., 1] > 0.5
    r0 = (top0 * cols[:, None]).sum() / top0.sum()
    rup = (top_up * cols[:, None]).sum() / top_up.sum()
    assert abs((rup - r0) + expected_px) < 0.5


# --------------------------------------------------------------------------- materials and datasets

def test_presets_deterministic_and_scale_consistent():
    a = make_material("leather", 32, seed=5)
    b = make_material("leather", 32, seed=5)
    c = make_material("leather", 32, seed=6)
    assert a.height.tobytes() == b.height.tobytes() and a.albedo.tobytes() == b.albedo.tobytes()
    assert not np.array_equal(a.height, c.height)
    # the same surface at another sampling: 4×4 pixel means of the 128² maps are the 32² maps
    for p in PRESETS:
        small, big = make_material(p, 32, seed=5), make_material(p, 128, seed=5)
        down = big.height.reshape(32, 4, 32, 4).mean(axis=(1, 3))
        assert np.corrcoef(down.ravel(), small.height.ravel())[0, 1] > 0.99, p
        alb = big.albedo.reshape(32, 4, 32, 4, 3).mean(axis=(1, 3))
        assert np.abs(alb - small.albedo).max() < 0.02, p
    img1 = render_image(a, 30, 10, 20, 200)
    img2 = render_image(b, 30, 10, 20, 200)
    assert img1.tobytes() == img2.tobytes()


def test_all_presets_render_finite_and_plausible():
    for p in PRESETS:
        mat = make_material(p, 24, seed=0)
        assert mat.height.shape == (24, 24) and mat.albedo.shape == (24, 24, 3)
        assert np.allclose(np.linalg.norm(mat.normals, axis=-1), 1, atol=1e-5)
        imgs = render_images(mat, [[30, 0], [60, 90]], [[0, 0], [45, 180]])
        assert imgs.shape == (2, 24, 24, 3) and imgs.dtype == np.float32
        assert np.all(np.isfinite(imgs)) and imgs.min() >= 0
    assert make_material("wool", 16).translucent and not make_material("lambertian", 16).translucent
    assert float(make_material("lambertian", 16).params["specular"].max()) == 0.0


def test_subsurface_bleeds_light_into_shadows():
    mat = make_material("wool", 64, seed=0)
    off = render_image(mat, 70, 0, 0, 0, subsurface=False)
    on = render_image(mat, 70, 0, 0, 0, subsurface=True)
    dark = off[..., 0] < np.percentile(off[..., 0], 10)
    assert on[..., 0][dark].mean() > off[..., 0][dark].mean() * 1.2
    # the blur keeps the total diffuse energy (mean over the periodic sample) nearly unchanged
    assert abs(on.mean() - off.mean()) < 0.03 * off.mean()


def test_bad_input_errors():
    with pytest.raises(InputError, match="preset"):
        make_material("velvet", 32)
    mat = make_material("plaster", 16)
    with pytest.raises(InputError, match="polar angle"):
        render_image(mat, 120, 0, 0, 0)
    with pytest.raises(InputError, match="azimuth"):
        render_image(mat, 30, 0, 10, float("nan"))
    with pytest.raises(InputError, match="albedo"):
        Material.from_maps(np.zeros((8, 8)), np.ones((4, 3)))


def test_simulate_dataset_ground_truth_and_resume(tmp_path):
    out = tmp_path / "leather.btfd"
    views = sampling("rings:0/1,45/2")
    lights = sampling("rings:0/1,60/3")
    ds = simulate_dataset("leather", 24, views, lights, out, seed=2)
    assert ds.complete and ds.shape == (3, 4, 24, 24, 3)
    gt = ds.load_derived("ground_truth")
    assert gt.ground_truth
    mat = make_material("leather", 24, seed=2)
    for k, v in ground_truth(mat).items():
        np.testing.assert_array_equal(gt[k], v)
    assert {"height", "normals", "albedo", "specular", "roughness_x", "tangent_deg"} <= set(gt.array_names)
    np.testing.assert_allclose(ds.read_image(1, 2), render_image(mat, 60, 120, 45, 0), rtol=1e-6, atol=1e-7)
    again = material_from_dataset(ds)
    assert again.preset == "leather" and again.interreflection == mat.interreflection
    np.testing.assert_allclose(render_image(again, 60, 120, 45, 0), ds.read_image(1, 2), rtol=1e-5, atol=1e-6)
    # resume: forget two images and run again; only those are rendered back, bit-identical
    before = ds.read_image(2, 3)
    ds.close()
    mask = np.load(out / "written.npy")
    mask[2, 3] = mask[0, 0] = False
    np.save(out / "written.npy", mask)
    ds2 = simulate_dataset("leather", 24, views, lights, out, seed=2)
    assert ds2.complete and ds2.read_image(2, 3).tobytes() == before.tobytes()
    assert len(ds2.derived_versions("ground_truth")) == 1
    # a different simulation into the same folder is refused, the dataset is untouched
    with pytest.raises(DatasetError, match="same parameters"):
        simulate_dataset("wool", 24, views, lights, out, seed=2)
    with pytest.raises(DatasetError, match="same parameters"):   # same preset, another surface
        simulate_dataset(make_material("leather", 24, seed=2, relief=2.0), 24, views, lights, out)
    assert open_dataset(out).complete


def test_cli_list_and_simulate(tmp_path, capsys):
    from btfstudio.cli import main
    assert main(["simulate", "--list", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(out["presets"]) == set(PRESETS) and {"leather", "fabric", "wool", "wood", "plaster",
                                                      "foil", "lambertian"} <= set(out["presets"])
    dest = tmp_path / "f.btfd"
    assert main(["simulate", "--preset", "fabric", "--size", "16", "--directions", "rings:0/1,30/2",
                 "--seed", "1", "--out", str(dest), "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["images"] == 9 and "ground_truth" in res["derived"]
    assert main(["simulate", "--preset", "nope", "--out", str(tmp_path / "x"), "--json"]) == 2
