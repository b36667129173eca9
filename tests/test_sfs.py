"""Shape from shading (thesis Alg. 2) on an analytic Lambertian surface."""
import numpy as np
import pytest

from btfstudio.core.rangemap import integrate as I
from btfstudio.core.rangemap import photometric as PS
from btfstudio.core.errors import InputError, NumericalWarning
from btfstudio.core.rangemap.sfs import reflectance_map, shape_from_shading


def _scene(n=48, light=(45.0, 30.0)):
    y, x = np.mgrid[0:n, 0:n].astype(float)
    z = 3 * np.sin(2 * np.pi * x / 24) * np.cos(2 * np.pi * y / 24)
    normals = I.gradients_to_normals(*I.heights_to_gradients(z))
    img = PS.render_lambertian(normals, np.full((n, n), 0.7), np.array([light]))[0, ..., 0]
    return z, img


def test_reflectance_map_derivatives():
    from btfstudio.core.geometry import sph_to_vec_deg
    l = sph_to_vec_deg(40, 70)
    p, q = np.array([0.3, -0.2]), np.array([0.1, 0.5])
    R, Rp, Rq = reflectance_map(p, q, l)
    n = I.gradients_to_normals(p[None], q[None])[0]
    assert np.allclose(R, n @ l)
    e = 1e-6
    assert np.allclose(Rp, (reflectance_map(p + e, q, l)[0] - reflectance_map(p - e, q, l)[0]) / (2 * e), atol=1e-6)
    assert np.allclose(Rq, (reflectance_map(p, q + e, l)[0] - reflectance_map(p, q - e, l)[0]) / (2 * e), atol=1e-6)


def test_sfs_recovers_shape():
    z, img = _scene()
    r = shape_from_shading(img, (45, 30), albedo=0.7, lam=0.5)
    assert r.converged and np.isfinite(r.height).all()
    assert np.corrcoef(r.height.ravel(), z.ravel())[0, 1] > 0.95
    assert I.height_rmse(r.height, z) < 0.3 * z.std()
    # the flat start is much worse: the iterations did the work
    assert I.height_rmse(np.zeros_like(z), z) > 3 * I.height_rmse(r.height, z)
    assert len(r.distance) == r.iterations


def test_sfs_lambda_trades_speed_for_smoothing():
    z, img = _scene(32)
    a = shape_from_shading(img, (45, 30), albedo=0.7, lam=0.5, max_iter=1, tol=0)
    b = shape_from_shading(img, (45, 30), albedo=0.7, lam=5.0, max_iter=1, tol=0)
    # the first pass from flat slopes moves them by (E - R) R_p / λ: 10x the λ, 100x less squared change
    assert np.isclose(a.change[0] / b.change[0], 100.0, rtol=1e-6)
    c = shape_from_shading(img, (45, 30), albedo=0.7, lam=5.0)
    assert c.iterations > shape_from_shading(img, (45, 30), albedo=0.7, lam=0.5).iterations


def test_sfs_extremes():
    with pytest.raises(InputError):
        shape_from_shading(np.zeros((8, 8)), (95, 0))
    with pytest.raises(InputError):
        shape_from_shading(np.zeros((8, 8)), (30, 0), lam=0)
    with pytest.warns(NumericalWarning, match="black"):
        r = shape_from_shading(np.zeros((8, 8)), (30, 0), max_iter=5)
    assert np.isfinite(r.height).all()
    with pytest.warns(NumericalWarning, match="constant"):
        r = shape_from_shading(np.full((8, 8), 0.5), (30, 0), max_iter=5)
    assert np.isfinite(r.height).all()
    z, img = _scene(16, light=(85.0, 0.0))
    with pytest.warns(NumericalWarning, match="grazing"):
        r = shape_from_shading(img, (85, 0), max_iter=20)
    assert np.isfinite(r.height).all()
