"""Normal integration: local four-scan, Frankot-Chellappa, DCT Poisson, masks."""
import numpy as np
import pytest

from btfstudio.core.rangemap import integrate as I
from btfstudio.core.errors import InputError, NumericalWarning


def _nonperiodic(h=48, w=64):
    y, x = np.mgrid[0:h, 0:w].astype(float)
    yu = h - 1 - y                                     # y up
    g = np.exp(-((x - 40) ** 2 + (y - 20) ** 2) / 60.0)
    z = 0.3 * x + 0.2 * yu + 0.003 * (x - 20) ** 2 + 4 * g
    p = 0.3 + 0.006 * (x - 20) + 4 * g * (-2 * (x - 40) / 60.0)
    q = 0.2 + 4 * g * (2 * (y - 20) / 60.0)            # ∂/∂y_up = -∂/∂row
    return z, p, q


def _periodic(h=48, w=64):
    y, x = np.mgrid[0:h, 0:w].astype(float)
    kx, ky = 2 * np.pi * 2 / w, 2 * np.pi * 3 / h
    z = np.sin(kx * x) * np.cos(ky * y)
    p = kx * np.cos(kx * x) * np.cos(ky * y)
    q = ky * np.sin(kx * x) * np.sin(ky * y)           # -(∂z/∂row)
    return z, p, q


def test_gradient_normal_roundtrip():
    z, p, q = _nonperiodic()
    n = I.gradients_to_normals(p, q)
    assert np.allclose(np.linalg.norm(n, axis=-1), 1)
    p2, q2 = I.normals_to_gradients(n)
    assert np.allclose(p, p2) and np.allclose(q, q2)


def test_dct_exact_on_nonperiodic_and_beats_fc():
    z, p, q = _nonperiodic()
    e_dct = I.height_rmse(I.dct_poisson(p, q), z)
    e_fc = I.height_rmse(I.frankot_chellappa(p, q), z)
    assert e_dct < 0.01 * z.std()
    assert e_dct <= 0.25 * e_fc


def test_fc_scaling_on_periodic_surface():
    # with the 2π frequency scaling the heights come out at the right amplitude
    z, p, q = _periodic()
    zf = I.frankot_chellappa(p, q)
    assert I.height_rmse(zf, z) < 1e-6
    assert np.isclose(zf.std(), z.std(), rtol=1e-6)


def test_local_four_scan_recovers_surface():
    z, p, q = _nonperiodic()
    zl = I.integrate(I.gradients_to_normals(p, q), method="local")
    assert I.height_rmse(zl, z) < 0.02 * z.std()
    # the sign convention (y up) matters: a flipped q would be far off
    zbad = I.integrate(I.gradients_to_normals(p, -q), method="local")
    assert I.height_rmse(zbad, z) > 10 * I.height_rmse(zl, z)


@pytest.mark.parametrize("method", ["dct", "fc", "local"])
def test_spacing_scales_heights(method):
    z, p, q = _periodic()
    a = I.integrate(p=p, q=q, method=method)
    b = I.integrate(p=p, q=q, method=method, spacing=2.0)
    assert np.allclose(b, 2 * a, atol=1e-9)


def test_masked_domain_dct_and_local():
    z, p, q = _nonperiodic()
    m = np.ones(z.shape, bool)
    m[10:30, 25:45] = False                            # a hole
    m[:, :3] = False
    # garbage slopes outside the domain must not matter
    p2, q2 = p.copy(), q.copy()
    p2[~m] = 100.0
    q2[~m] = -100.0
    zd = I.integrate(p=p2, q=q2, method="dct", mask=m)
    assert np.isnan(zd[~m]).all() and np.isfinite(zd[m]).all()
    assert abs(np.nanmean(zd)) < 1e-9
    assert I.height_rmse(zd, z, m) < 0.01 * z.std()
    zl = I.integrate(I.gradients_to_normals(p2, q2), method="local", mask=m)
    assert I.height_rmse(zl, z, m) < 0.05 * z.std()


@pytest.mark.parametrize("solver", ["cg", "direct"])
def test_masked_two_components_each_zero_mean(solver):
    z, p, q = _periodic()
    m = np.zeros(z.shape, bool)
    m[:, :20] = True
    m[:, 30:] = True
    zd = I.poisson_masked(p, q, m, solver=solver)
    assert abs(np.nanmean(zd[:, :20])) < 1e-9 and abs(np.nanmean(zd[:, 30:])) < 1e-9
    assert I.height_rmse(zd[:, :20], z[:, :20]) < 0.02 * z.std()      # discretisation error only
    assert I.height_rmse(zd[:, 30:], z[:, 30:]) < 0.02 * z.std()


def test_masked_cg_matches_direct():
    z, p, q = _nonperiodic()
    m = np.ones(z.shape, bool)
    m[5:25, 10:30] = False
    a = I.poisson_masked(p, q, m, solver="cg", tol=1e-12)
    b = I.poisson_masked(p, q, m, solver="direct")
    assert np.nanmax(np.abs(a - b)) < 1e-6 * z.std()


def test_bad_input_errors_and_warnings():
    with pytest.raises(InputError):
        I.integrate(p=np.zeros((4, 4)), q=np.zeros((4, 5)))
    with pytest.raises(InputError):
        I.integrate(p=np.zeros((4, 4)), q=np.zeros((4, 4)), method="nope")
    with pytest.raises(InputError):
        I.dct_poisson(np.zeros((4, 4)), np.zeros((4, 4)), mask=np.zeros((4, 4), bool))
    n = np.zeros((8, 8, 3))
    n[..., 2] = 1
    n[2, 3] = (1, 0, 0)                                 # grazing normal
    n[4, 4] = np.nan
    with pytest.warns(NumericalWarning):
        z = I.integrate(n, method="dct")
    assert np.isfinite(z[np.isfinite(z)]).all() and np.isfinite(z[0, 0])
    with pytest.warns(NumericalWarning):
        z = I.integrate(n, method="local")
    assert np.isfinite(z[0, 0])
