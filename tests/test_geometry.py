import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from btfstudio.core import geometry as g
from btfstudio.core.errors import InputError


def test_bonn81_layout():
    s = g.bonn81()
    assert len(s) == 81
    rings = {t: int(np.sum(s.theta_deg == t)) for t in np.unique(s.theta_deg)}
    assert rings == {0: 1, 15: 6, 30: 12, 45: 18, 60: 20, 75: 24}
    # azimuths evenly spaced from 0 on each ring
    for t, n in rings.items():
        phis = np.sort(s.phi_deg[s.theta_deg == t])
        assert phis[0] == 0
        np.testing.assert_allclose(np.diff(phis), 360 / n)


def test_vector_round_trip(rng):
    th = rng.uniform(0, np.pi / 2, 1000)
    ph = rng.uniform(0, 2 * np.pi, 1000)
    v = g.sph_to_vec(th, ph)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1, atol=1e-15)
    t2, p2 = g.vec_to_sph(v)
    np.testing.assert_allclose(t2, th, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (p2 - ph))), 0, atol=1e-12)


def test_convention_axes():
    np.testing.assert_allclose(g.sph_to_vec_deg(90, 0), [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(g.sph_to_vec_deg(90, 90), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(g.sph_to_vec_deg(0, 123), [0, 0, 1], atol=1e-15)
    t, p = g.vec_to_sph_deg([0, 0, 1])
    assert t == 0 and p == 0


def test_local_angles_flat_triangle_matches_world():
    # a triangle in the z=0 plane with texture u along +x and v along +y: local angles = world angles
    v1, v2, v3 = np.array([0., 0, 0]), np.array([1., 0, 0]), np.array([0., 1, 0])
    t1, t2, t3 = np.array([0., 0]), np.array([1., 0]), np.array([0., 1])
    # eq. 4.1 normal (v1-v2)x(v3-v2) points along -z for this winding; flip winding to get +z
    n, x, y = g.triangle_frames(v1, v3, v2, t1, t3, t2)
    np.testing.assert_allclose(n, [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(x, [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(y, [0, 1, 0], atol=1e-15)
    c = (v1 + v2 + v3) / 3
    light = c + 5 * g.sph_to_vec_deg(40, 250)
    cam = c + 3 * g.sph_to_vec_deg(70, 10)
    ti, pi, tv, pv = g.local_angles(v1, v3, v2, t1, t3, t2, light, cam)
    np.testing.assert_allclose(np.degrees([ti, pi, tv, pv]), [40, 250, 70, 10], atol=1e-10)


def test_local_angles_rotated_triangle(rng):
    # rotate the whole configuration rigidly: local angles must not change
    from scipy.spatial.transform import Rotation
    R = Rotation.random(random_state=3).as_matrix()
    v = np.array([[0., 0, 0], [0, 1, 0], [1, 0, 0]])
    t = np.array([[0., 0], [0, 1], [1, 0]])
    light = np.array([0.3, 0.2, 2.0])
    cam = np.array([-1.0, 0.5, 1.5])
    a = g.local_angles(*v, *t, light, cam)
    b = g.local_angles(*(v @ R.T), *t, light @ R.T, cam @ R.T)
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_local_angles_vectorised():
    n = 5
    v1 = np.zeros((n, 3)); v2 = np.tile([0., 1, 0], (n, 1)); v3 = np.tile([1., 0, 0], (n, 1))
    t1 = np.zeros((n, 2)); t2 = np.tile([0., 1], (n, 1)); t3 = np.tile([1., 0], (n, 1))
    lights = g.sph_to_vec_deg(np.linspace(0, 80, n), np.linspace(0, 300, n))
    out = g.local_angles(v1, v2, v3, t1, t2, t3, lights, np.array([0, 0, 10.]), directional_light=True)
    np.testing.assert_allclose(np.degrees(out[0]), np.linspace(0, 80, n), atol=1e-10)
    np.testing.assert_allclose(np.degrees(out[1])[1:], np.linspace(0, 300, n)[1:], atol=1e-10)


@pytest.fixture(scope="module")
def tri():
    return g.HemisphereTriangulation(g.bonn81().vectors)


def test_weights_exact_at_samples(tri):
    s = g.bonn81()
    idx, w = tri.weights(s.vectors)
    for k in range(81):
        d = dict(zip(idx[k], w[k]))
        assert d[k] == 1.0
        assert sum(v for i, v in d.items() if i != k) == 0.0


def test_weights_sum_and_sign(tri, rng):
    q = g.sph_to_vec(rng.uniform(0, np.radians(89.9), 5000), rng.uniform(0, 2 * np.pi, 5000))
    idx, w, clamped = tri.weights(q, return_clamped=True)
    assert np.all(np.abs(w.sum(axis=1) - 1) < 1e-12)
    assert np.all(w >= 0)
    th = np.degrees(g.vec_to_sph(q)[0])
    assert not clamped[th < 74].any()  # inside the cap: never clamped
    assert clamped[th > 75.01].all()


def test_interpolation_reproduces_linear_function_in_projection(tri, rng):
    # barycentric weights reproduce any affine function of the projected coordinates inside the cap
    th = rng.uniform(0, np.radians(70), 200)
    ph = rng.uniform(0, 2 * np.pi, 200)
    idx, w = tri.weights(g.sph_to_vec(th, ph))
    pts = tri.points
    est = np.einsum("nk,nkd->nd", w, pts[idx])
    np.testing.assert_allclose(est, np.stack([th * np.cos(ph), th * np.sin(ph)], 1), atol=1e-12)


def test_policy_beyond_outer_ring(tri):
    # beyond θ=75 a direction is clamped radially: it takes the boundary weights of the same azimuth
    i80, w80, c80 = tri.weights(g.sph_to_vec_deg(85, 7.5), return_clamped=True)
    assert c80
    i75, w75 = tri.weights(g.sph_to_vec_deg(75, 7.5))
    d80 = dict(zip(i80.tolist(), w80.tolist())); d75 = dict(zip(i75.tolist(), w75.tolist()))
    for k in set(d80) | set(d75):
        assert abs(d80.get(k, 0) - d75.get(k, 0)) < 1e-6
    # midway between ring samples 0° and 15° on θ=75: two outer samples share the weight
    nz = {k: v for k, v in d75.items() if v > 1e-9}
    s = g.bonn81()
    assert set(s.theta_deg[list(nz)]) == {75.0}
    np.testing.assert_allclose(sorted(nz.values()), [0.5, 0.5], atol=1e-6)


@settings(max_examples=200, deadline=None)
@given(theta=st.floats(0.0, 74.0), phi=st.floats(0.0, 360.0), dt=st.floats(-1e-7, 1e-7), dp=st.floats(-1e-7, 1e-7))
def test_weights_continuous(theta, phi, dt, dp):
    """The interpolated dense weight vector is continuous: tiny moves give tiny changes (across edges too)."""
    tri = _TRI
    a = tri.dense_weights(g.sph_to_vec_deg(theta, phi))
    b = tri.dense_weights(g.sph_to_vec_deg(theta + dt, phi + dp))
    # piecewise-linear in the projection with bounded gradient: |Δw| ≤ C |Δθ|
    assert np.abs(a - b).max() < 1e-4
    assert abs(a.sum() - 1) < 1e-12 and a.min() >= 0


@settings(max_examples=100, deadline=None)
@given(k=st.integers(0, 80), j=st.integers(0, 80), t=st.floats(0.0, 1.0))
def test_weights_continuous_along_paths_between_samples(k, j, t):
    """Moving along a path between two samples, the weights change by at most a Lipschitz bound."""
    tri = _TRI
    s = g.bonn81()
    a, b = s.vectors[k], s.vectors[j]
    if np.dot(a, b) < -0.9:
        return
    p0 = a * (1 - t) + b * t
    p1 = a * (1 - t - 1e-6) + b * (t + 1e-6)
    w0 = tri.dense_weights(p0)
    w1 = tri.dense_weights(p1)
    assert np.abs(w0 - w1).max() < 1e-3


_TRI = g.HemisphereTriangulation(g.bonn81().vectors)


def test_pair_weights_nine(tri):
    vi, li, w = g.pair_weights(tri, tri, g.sph_to_vec_deg(20, 33), g.sph_to_vec_deg(50, 100))
    assert vi.shape == (9,) and li.shape == (9,) and w.shape == (9,)
    assert abs(w.sum() - 1) < 1e-12 and (w >= 0).all()
    s = g.bonn81()
    vi, li, w = g.pair_weights(tri, tri, s.vectors[5], s.vectors[40])
    k = int(np.argmax(w))
    assert (vi[k], li[k], w[k]) == (5, 40, 1.0)


def test_degenerate_direction_sets():
    with pytest.raises(InputError):
        g.HemisphereTriangulation(g.sph_to_vec_deg([10, 20], [0, 0]))
    with pytest.raises(InputError):
        g.HemisphereTriangulation(g.sph_to_vec_deg([10, 20, 30], [0, 0, 0]))  # collinear in projection
    with pytest.raises(InputError):
        g.sampling("nope")


def test_named_and_ring_samplings():
    assert len(g.sampling("sparse")) == 15
    s = g.sampling("rings:0/1,45/8")
    assert len(s) == 9
    assert s.index_of(45, 90) == 3
    with pytest.raises(InputError):
        s.index_of(44, 90)


def _interior_edges(tri):
    from collections import Counter
    c = Counter()
    for s in tri.simplices:
        for a, b in ((s[0], s[1]), (s[1], s[2]), (s[0], s[2])):
            c[tuple(sorted((int(a), int(b))))] += 1
    return sorted(e for e, n in c.items() if n == 2)


_EDGES = _interior_edges(_TRI)


@settings(max_examples=300, deadline=None)
@given(e=st.integers(0, len(_EDGES) - 1), t=st.floats(0.02, 0.98), eps=st.floats(1e-9, 1e-6))
def test_weights_continuous_across_triangle_edges(e, t, eps):
    """Points just either side of a shared triangle edge get (almost) the same dense weights."""
    tri = _TRI
    a, b = _EDGES[e]
    pa, pb = tri.points[a], tri.points[b]
    p = pa * (1 - t) + pb * t
    d = pb - pa
    nrm = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    sides = []
    for sgn in (-1, 1):
        q = p + sgn * eps * nrm
        r = np.hypot(*q)
        sides.append(tri.dense_weights(g.sph_to_vec(r, np.arctan2(q[1], q[0]))))
    # the two points lie in different triangles, yet the weights agree to O(eps)
    assert np.abs(sides[0] - sides[1]).max() < 1e-4
    # and on the edge itself only the two edge vertices carry weight
    r = np.hypot(*p)
    w = tri.dense_weights(g.sph_to_vec(r, np.arctan2(p[1], p[0])))
    assert w[[a, b]].sum() > 1 - 1e-6
