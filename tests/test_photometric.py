"""Photometric stereo: accuracy against analytic ground truth, robustness, degenerate and extreme inputs."""
import warnings

import numpy as np
import pytest

from btfstudio.core.rangemap import integrate as I
from btfstudio.core.rangemap import photometric as PS
from btfstudio.core.errors import InputError, NumericalWarning
from btfstudio.core.geometry import bonn81, sparse, sph_to_vec_deg


def _surface(n=32):
    y, x = np.mgrid[0:n, 0:n].astype(float)
    z = 2.0 * np.sin(2 * np.pi * x / 16) * np.cos(2 * np.pi * y / 11)
    p, q = I.heights_to_gradients(z)
    return z, I.gradients_to_normals(p, q)


ALB = np.array([0.8, 0.5, 0.3])


def _glossy(normals, lights, ks=0.6, shininess=40.0):
    """Lambertian plus a Blinn-Phong highlight for a head-on viewer (a glossy analytic material)."""
    L = PS.light_vectors(lights)
    hv = L + np.array([0, 0, 1.0])
    hv /= np.linalg.norm(hv, axis=1, keepdims=True)
    nl = np.maximum(np.einsum("hwk,nk->nhw", normals, L), 0)
    nh = np.maximum(np.einsum("hwk,nk->nhw", normals, hv), 0)
    return (nl[..., None] * ALB + ks * (nl > 0)[..., None] * nh[..., None] ** shininess).astype(np.float32)


def test_least_squares_exact_without_shadows():
    _, n = _surface()
    lights = np.array([[20, 0], [20, 120], [20, 240], [35, 60], [35, 300]], float)
    imgs = PS.render_lambertian(n, np.broadcast_to(ALB, n.shape), lights)
    r = PS.photometric_stereo(imgs, lights, per_channel=True)
    assert np.nanmax(PS.angular_error_deg(r.normals, n)) < 1e-3
    assert np.allclose(r.albedo, ALB, atol=1e-5)
    assert r.valid.all()
    assert np.nanmax(PS.angular_error_deg(r.normals_channel[:, :, 2], n)) < 1e-3


def test_three_images_thesis_eq_5_13():
    _, n = _surface(16)
    lights = np.array([[30, 0], [30, 120], [30, 240]], float)
    imgs = PS.render_lambertian(n, np.ones(n.shape[:2]), lights)[..., 0]
    r = PS.photometric_stereo(imgs, lights)
    assert r.albedo.shape == (16, 16, 1)
    assert np.nanmean(PS.angular_error_deg(r.normals, n)) < 1e-3


def test_noise_one_percent_under_one_degree():
    _, n = _surface()
    S = bonn81()
    imgs = PS.render_lambertian(n, np.broadcast_to(ALB, n.shape), S)
    rng = np.random.default_rng(3)
    imgs = imgs + 0.01 * imgs.max() * rng.standard_normal(imgs.shape).astype(np.float32)
    r = PS.photometric_stereo(imgs, S, robust=True)
    assert np.mean(PS.angular_error_deg(r.normals, n)) < 1.0


def test_robust_beats_least_squares_on_glossy():
    _, n = _surface()
    S = bonn81()
    imgs = _glossy(n, S)
    e_ls = np.mean(PS.angular_error_deg(PS.photometric_stereo(imgs, S).normals, n))
    r = PS.photometric_stereo(imgs, S, robust=True)
    e_rob = np.mean(PS.angular_error_deg(r.normals, n))
    assert e_rob < 0.5 * e_ls
    assert e_rob < 1.0
    assert np.allclose(np.median(r.albedo.reshape(-1, 3), axis=0), ALB, rtol=0.05)


def test_specular_fallback_with_view():
    # a polished metal: no diffuse term, a narrow lobe; the Lambertian fit fails, the half vector does not
    _, n = _surface()
    S = bonn81()
    L = PS.light_vectors(S)
    h = L + np.array([0, 0, 1.0])
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    nh = np.maximum(np.einsum("hwk,nk->nhw", n, h), 0)
    nl = np.einsum("hwk,nk->nhw", n, L) > 0
    imgs = (nl * nh ** 200.0)[..., None].repeat(3, -1).astype(np.float32) + 1e-4
    e_ls = np.mean(PS.angular_error_deg(PS.photometric_stereo(imgs, S).normals, n))
    r = PS.photometric_stereo(imgs, S, robust=True, view=(0.0, 0.0))
    e_sp = np.mean(PS.angular_error_deg(r.normals, n))
    assert r.specular.mean() > 0.9
    assert e_sp < 2.0 and e_sp < 0.25 * e_ls
    # a Lambertian surface never takes the specular path
    lamb = PS.render_lambertian(n, np.full(n.shape[:2], 0.5), S)
    assert not PS.photometric_stereo(lamb, S, robust=True, view=(0.0, 0.0)).specular.any()


def test_robust_rejects_cast_shadows():
    _, n = _surface()
    S = bonn81()
    imgs = PS.render_lambertian(n, np.broadcast_to(ALB, n.shape), S)
    rng = np.random.default_rng(1)
    shadow = rng.random(imgs.shape[:3]) < 0.15               # 15% of readings in cast shadow
    imgs = np.where(shadow[..., None], 0.02 * imgs, imgs)
    e_ls = np.mean(PS.angular_error_deg(PS.photometric_stereo(imgs, S).normals, n))
    e_rob = np.mean(PS.angular_error_deg(PS.photometric_stereo(imgs, S, robust=True).normals, n))
    assert e_rob < 0.2 * e_ls and e_rob < 0.5


def test_degenerate_light_sets_raise():
    imgs = np.ones((3, 4, 4, 3), np.float32)
    coplanar = np.array([[60, 0], [60, 180], [0, 0]], float)   # all in the x-z plane
    with pytest.raises(InputError, match="coplanar"):
        PS.photometric_stereo(imgs, coplanar)
    with pytest.raises(InputError, match="at least 3"):
        PS.photometric_stereo(imgs[:2], np.array([[30, 0], [30, 90]], float))
    with pytest.raises(InputError, match="one image per light"):
        PS.photometric_stereo(imgs, np.array([[30, 0], [30, 90], [30, 200], [10, 0]], float))
    with pytest.raises(InputError, match="horizon"):
        PS.photometric_stereo(imgs, np.array([[30, 0], [30, 90], [120, 200]], float))


def test_fewer_than_three_usable_images_raise():
    _, n = _surface(8)
    lights = np.array([[30, 0], [30, 120], [30, 240], [45, 60]], float)
    imgs = PS.render_lambertian(n, np.full(n.shape[:2], 0.5), lights)
    imgs[0] = np.nan                                         # a missing image
    imgs[1] = np.nan
    with pytest.raises(InputError, match="usable"):
        PS.photometric_stereo(imgs, lights)
    imgs = PS.render_lambertian(n, np.full(n.shape[:2], 0.5), lights)
    imgs[3] = np.nan                                         # three usable images remain: fine, with a warning
    with pytest.warns(NumericalWarning, match="without any usable reading"):
        r = PS.photometric_stereo(imgs, lights)
    assert np.nanmean(PS.angular_error_deg(r.normals, n)) < 1e-3


def test_grazing_lights_warn_and_stay_finite():
    _, n = _surface(16)
    thetas = np.array([75, 78, 81, 84, 87, 89, 76, 86.0])
    lights = np.stack([thetas, np.arange(8) * 45.0], 1)
    imgs = PS.render_lambertian(n, np.full(n.shape[:2], 0.5), lights)
    for robust in (False, True):
        with pytest.warns(NumericalWarning, match="grazing"):
            r = PS.photometric_stereo(imgs, lights, robust=robust)
        assert np.isfinite(r.normals).all() and np.isfinite(r.albedo).all()
        assert np.all(r.normals[..., 2] > 0)


def test_black_saturated_and_constant_pixels():
    _, n = _surface(16)
    S = sparse()
    imgs = PS.render_lambertian(n, np.full(n.shape[:2] + (3,), 0.7), S) * 2.0
    imgs[:, 0:3, 0:3] = 0.0                                  # black
    imgs = np.minimum(imgs, 1.0)                             # a clipped sensor: saturated readings
    imgs[:, 10:12, 10:12] = 0.42                             # constant over lights
    for robust in (False, True):
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            r = PS.photometric_stereo(imgs, S, robust=robust)
        msgs = " ".join(str(w.message) for w in rec if issubclass(w.category, NumericalWarning))
        assert "black" in msgs and "saturated" in msgs and "shading variation" in msgs
        assert np.isfinite(r.normals).all() and np.isfinite(r.albedo).all()
        assert not r.valid[0:3, 0:3].any() and not r.valid[10:12, 10:12].any()
        assert np.allclose(r.normals[0, 0], (0, 0, 1)) and np.all(r.albedo[0:3, 0:3] == 0)
        # pixels away from the special ones remain accurate despite the saturated readings left out
        ok = r.valid.copy()
        assert ok.sum() > 200
        assert np.median(PS.angular_error_deg(r.normals, n)[ok]) < 2.0


def test_constant_images_everywhere():
    S = sparse()
    imgs = np.full((len(S), 8, 8, 3), 0.3, np.float32)
    with pytest.warns(NumericalWarning, match="shading variation"):
        r = PS.photometric_stereo(imgs, S, robust=True)
    assert np.isfinite(r.normals).all() and not r.valid.any()


def test_missing_readings_and_mask():
    _, n = _surface(16)
    S = bonn81()
    imgs = PS.render_lambertian(n, np.full(n.shape[:2], 0.5), S)
    imgs[5] = np.nan                                         # one image missing
    m = np.zeros((16, 16), bool)
    m[4:12, 4:12] = True
    with pytest.warns(NumericalWarning, match="without any usable reading"):
        r = PS.photometric_stereo(imgs, S, robust=True, mask=m)
    assert not r.valid[~m].any() and r.valid[m].all()
    assert np.mean(PS.angular_error_deg(r.normals, n, m)[m]) < 0.1


def test_light_vector_inputs_agree():
    S = sparse()
    a = PS.light_vectors(S)
    b = PS.light_vectors(S.angles_deg)
    c = PS.light_vectors(sph_to_vec_deg(S.theta_deg, S.phi_deg) * 3.0)
    assert np.allclose(a, b) and np.allclose(a, c)
    with pytest.raises(InputError):
        PS.light_vectors(np.zeros((4, 5)))


@pytest.fixture(scope="module")
def _rendered():
    """Virtual materials at 32² under the 81 bonn81 lights, head-on view, shadows and masking on."""
    from btfstudio.core.materials import make_material, render_images
    S = bonn81()
    out = {}
    for k, name in enumerate(("lambertian", "leather", "foil")):
        m = make_material(name, 32, 0)
        clean = render_images(m, S.angles_deg, np.array([[0.0, 0.0]]))
        rng = np.random.default_rng([7, k])
        out[name] = (m, clean * (1 + 0.01 * rng.standard_normal(clean.shape)).astype(np.float32))
    return S, out


def test_lambertian_preset_one_percent_noise(_rendered):
    S, data = _rendered
    m, imgs = data["lambertian"]
    for robust in (False, True):
        r = PS.photometric_stereo(imgs, S, robust=robust, view=(0, 0))
        assert np.mean(PS.angular_error_deg(r.normals, m.normals)) <= 1.0     # all pixels, shadows included


@pytest.mark.parametrize("preset", ["leather", "foil"])
def test_glossy_presets_robust_beats_least_squares(_rendered, preset):
    S, data = _rendered
    m, imgs = data[preset]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        e_ls = np.mean(PS.angular_error_deg(PS.photometric_stereo(imgs, S).normals, m.normals))
        e_rob = np.mean(PS.angular_error_deg(PS.photometric_stereo(imgs, S, robust=True, view=(0, 0)).normals,
                                             m.normals))
    assert e_rob < e_ls


def test_flat_sample_head_on_is_not_taken_for_saturation():
    # a flat sample under a head-on light gives an image entirely at the maximum: not clipping
    n = np.zeros((8, 8, 3))
    n[..., 2] = 1
    S = sparse()
    imgs = PS.render_lambertian(n, np.full((8, 8), 0.5), S)
    with warnings.catch_warnings():
        warnings.simplefilter("error", NumericalWarning)
        r = PS.photometric_stereo(imgs, S)
    assert r.params["saturation"] is None and r.valid.all()
