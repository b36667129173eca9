"""The scene viewport (issue 15): meshes, scenes, the per-fragment angle pass, the direction lookup, the
sources on GL against their CPU reference, and the bad-input errors. llvmpipe renders stay ≤ 128²."""
import json

import numpy as np
import pytest

from btfstudio.core.errors import InputError
from btfstudio.core.geometry import HemisphereTriangulation, bonn81, sampling, sparse, sph_to_vec
from btfstudio.render import mesh as M
from btfstudio.render.scene import Camera, Light, Material, Scene, SceneObject


# --------------------------------------------------------------------------- fixtures

def _synthetic_btf(path, views, lights, H=32, W=32, seed=3):
    """A small dataset whose images depend strongly on both directions (so wrong weights show)."""
    from btfstudio.core.store import create_dataset
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W] / H
    alb = 0.35 + 0.25 * np.sin(2 * np.pi * (2 * xx + yy))[..., None] * np.array([1.0, 0.7, 0.4]) \
        + 0.1 * rng.standard_normal((H, W, 3)) ** 2
    hx = 0.6 * np.cos(2 * np.pi * 3 * xx)
    hy = 0.6 * np.sin(2 * np.pi * 2 * yy)
    n = np.stack([-hx, -hy, np.ones_like(hx)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    ds = create_dataset(path, views, lights, H, W, material="synthetic")
    for v in range(len(views)):
        dv = views.vectors[v]
        for l in range(len(lights)):
            dl = lights.vectors[l]
            shade = 0.1 + np.maximum(n @ dl, 0)
            spec = np.maximum(n @ ((dv + dl) / np.linalg.norm(dv + dl)), 0) ** 12
            tint = np.array([1.0 + 0.3 * dv[0], 1.0 + 0.3 * dl[1], 1.0 - 0.2 * dv[2]])
            ds.write_image(v, l, (alb * shade[..., None] * tint + 0.3 * spec[..., None]).astype(np.float32))
    ds.flush()
    ds.close()
    return path


@pytest.fixture(scope="module")
def btf(tmp_path_factory):
    root = tmp_path_factory.mktemp("viewport")
    return _synthetic_btf(root / "synthetic.btfd", sparse(), sparse())


@pytest.fixture(scope="module")
def renderer():
    from btfstudio.render import Renderer
    r = Renderer()
    yield r
    r.release()


def _display_diff(a, b):
    from btfstudio.render.renderer import _encode
    return np.abs(_encode(a) - _encode(b)).max(-1) * 255


# --------------------------------------------------------------------------- meshes and scenes

@pytest.mark.parametrize("name", sorted(M.SHAPES))
def test_shapes_have_frames_and_mm_uvs(name):
    m = M.SHAPES[name]()
    assert m.n_faces > 0 and np.isfinite(m.positions).all()
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(m.tangents[:, :3], axis=1), 1, atol=1e-5)
    assert np.abs(np.sum(m.tangents[:, :3] * m.normals, 1)).max() < 1e-4
    p = m.positions.astype(float)
    f = m.faces.astype(int)
    fn = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    assert (np.sum(fn * m.normals[f].mean(1), 1) >= 0).mean() > 0.999   # counter-clockwise from outside
    # the tangent follows increasing u and n × t increasing v (per face, where the UVs are not degenerate)
    t = m.uvs.astype(float)
    e1, e2 = p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]
    d1, d2 = t[f[:, 1]] - t[f[:, 0]], t[f[:, 2]] - t[f[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = (np.abs(det) > 1e-6) & (np.linalg.norm(np.cross(e1, e2), axis=1) > 1e-6)
    du = (d2[ok, 1:2] * e1[ok] - d1[ok, 1:2] * e2[ok]) / det[ok, None]
    assert (np.sum(du * m.tangents[f[ok], :3].mean(1), 1) > 0).mean() > 0.99


def test_uvs_are_true_scale():
    s = M.sphere(radius=40.0)
    assert s.uvs[:, 0].max() == pytest.approx(2 * np.pi * 40, rel=1e-5)   # equator length
    assert s.uvs[:, 1].max() == pytest.approx(np.pi * 40, rel=1e-5)       # meridian length
    a = M.armrest(length=280.0)
    spine = a.uvs[:, 0].max()
    assert 280.0 < spine < 300.0                                           # arc length of a curved spine
    p = M.plane(80.0, 60.0)
    assert tuple(p.uvs.max(0)) == (80.0, 60.0)


def test_armrest_curvature_varies():
    a = M.armrest()
    top = a.positions[np.argsort(-a.positions[:, 2])]
    z = a.positions.reshape(a.source["rings"] + 1, a.source["segments"] + 1, 3)[..., 2].max(0)
    curv = np.diff(z, 2)
    assert curv.max() > 0 and curv.min() < 0 and np.ptp(curv) > 0.1   # bends both ways, unevenly
    assert top.shape[0] == a.n_vertices


def test_mesh_files_through_trimesh(tmp_path):
    obj = tmp_path / "quad.obj"
    obj.write_text("v 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                   "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
    m = M.load_mesh(obj)
    assert m.n_faces == 2 and m.source["uvs"] == "file"
    np.testing.assert_allclose(m.tangents[:, :3], [[1, 0, 0]] * m.n_vertices, atol=1e-6)
    assert m.uvs.max() == pytest.approx(10.0)     # unit UVs scaled to the mesh's extent
    ply = tmp_path / "tet.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
                   "element face 4\nproperty list uchar int vertex_indices\nend_header\n"
                   "0 0 0\n20 0 0\n0 20 0\n0 0 20\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")
    t = M.load_mesh(ply)
    assert t.source["uvs"] == "box" and t.n_faces == 4 and np.isfinite(t.tangents).all()
    import trimesh
    glb = tmp_path / "box.glb"
    trimesh.creation.box(extents=(30, 20, 10)).export(glb)
    b = M.load_mesh(glb, unit_mm=2.0)
    assert b.n_faces == 12 and np.ptp(b.positions[:, 0]) == pytest.approx(60.0)
    assert np.isfinite(b.uvs).all() and np.isfinite(b.tangents).all()


def test_bad_mesh_files_name_the_file(tmp_path):
    nofaces = tmp_path / "points.obj"
    nofaces.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(InputError, match="points.obj.*triangular faces.*no faces"):
        M.load_mesh(nofaces)
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError, match="nan.obj.*finite vertex.*1 of 3"):
        M.load_mesh(nan)
    with pytest.raises(InputError, match="missing.obj.*no such file"):
        M.load_mesh(tmp_path / "missing.obj")
    with pytest.raises(InputError, match="mesh"):
        M.make_mesh("teapot")


def test_scene_json_round_trip(tmp_path, btf):
    sc = Scene([SceneObject("armrest", "orig"), SceneObject({"kind": "sphere", "radius": 30.0}, "orig",
                                                            position=(100.0, 0.0, 0.0))],
               {"orig": Material("original", "synthetic.btfd", {"tiles": 2})},
               Camera(60, 200, 500, fov_deg=25), Light(30, 45, 700, 2.0, True), exposure=1.5)
    p = sc.save(tmp_path / "a.scene.json")
    d = json.loads(p.read_text())
    assert d["format"] == "btfstudio-scene" and d["light"]["directional"] is True
    back = Scene.load(p)
    assert back.to_dict() == sc.to_dict()
    assert back.resolve("synthetic.btfd") == tmp_path / "synthetic.btfd"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "btfstudio-scene", "objects": [{"mesh": "sphere", "material": "nope"}]}))
    with pytest.raises(InputError, match="nope"):
        Scene.load(bad)
    with pytest.raises(InputError, match="source"):
        Material("photo")


def test_camera_conventions():
    c = Camera(0.0, 270.0, 100.0)
    r, u, b = c.basis()
    np.testing.assert_allclose([r, u, b], np.eye(3), atol=1e-12)   # head-on: +x right, +y up
    c = Camera(60.0, 30.0, 100.0)
    np.testing.assert_allclose(c.position, 100 * sph_to_vec(np.radians(60), np.radians(30)))
    V = c.view_matrix()
    np.testing.assert_allclose(V @ np.r_[c.target, 1.0], [0, 0, -100, 1], atol=1e-9)


# --------------------------------------------------------------------------- the direction lookup (no GL)

@pytest.mark.parametrize("name", ["bonn81", "sparse", "rings:0/1,30/3,60/3"])
def test_lookup_equals_pair_weights(name):
    from btfstudio.render.lookup import DirectionLookup
    s = sampling(name)
    tri = HemisphereTriangulation(s.vectors)
    lut = DirectionLookup(tri, 256)
    rng = np.random.default_rng(5)
    n = 40000
    th = np.concatenate([np.arccos(1 - rng.uniform(0, 1.3, n)), np.radians(s.theta_deg), np.full(500, np.radians(89.5))])
    ph = np.concatenate([rng.uniform(0, 2 * np.pi, n), np.radians(s.phi_deg), rng.uniform(0, 2 * np.pi, 500)])
    d = sph_to_vec(th, ph)
    i1, w1 = tri.weights(d)
    i2, w2, steps = lut.weights(d, return_steps=True)
    def dense(i, w):
        out = np.zeros((len(i), len(tri)))
        for k in range(3):
            np.add.at(out, (np.arange(len(i)), i[:, k]), w[:, k])
        return out
    err = np.abs(dense(i1, w1) - dense(i2, w2)).max(1)
    assert err.max() < 2e-5, (name, err.max())
    assert steps.mean() < 0.05 and steps.max() <= 6   # a lookup, not a search
    # exact at the sample directions
    idx, w = lut.weights(s.vectors)
    assert np.all(w.max(1) == 1.0) and np.all(idx[np.arange(len(s)), w.argmax(1)] == np.arange(len(s)))


def test_lookup_needs_the_pole_inside():
    from btfstudio.render.lookup import DirectionLookup
    ring = sph_to_vec(np.radians([30, 30, 30]), np.radians([0, 120, 240]))
    outside = sph_to_vec(np.radians([40, 60, 50]), np.radians([10, 20, 40]))
    DirectionLookup(ring, 64)
    with pytest.raises(InputError, match="normal"):
        DirectionLookup(outside, 64)


# --------------------------------------------------------------------------- GL: context, angles

pytestgl = pytest.mark.gl


@pytestgl
def test_missing_context_names_the_backend(monkeypatch):
    import moderngl
    from btfstudio.render import Renderer
    from btfstudio.render.renderer import require_context

    def boom(*a, **k):
        raise Exception("eglGetDisplay failed")
    monkeypatch.setattr(moderngl, "create_standalone_context", boom)
    with pytest.raises(InputError, match=r"OpenGL \(EGL standalone context\).*eglGetDisplay failed"):
        Renderer()
    with pytest.raises(InputError, match="OpenGL context.*moderngl.Context.*None"):
        require_context(None)


@pytestgl
@pytest.mark.parametrize("mesh,cam,light", [
    ("sphere", Camera(50, 250, 300), Light(40, 130, 400)),
    ("armrest", Camera(55, 250, 500), Light(60, 30, 500)),
    ("armrest", Camera(75, 200, 380), Light(30, 300, 300, directional=True)),
])
def test_fragment_angles_match_core_geometry(renderer, mesh, cam, light):
    from btfstudio.render.cpu import reference_angles
    sc = Scene([SceneObject(mesh, "x")], {}, cam, light)
    fd = renderer.fragment_data(sc, (112, 84))
    (tv, pv, tl, pl), sel = reference_angles(renderer, sc, fd)
    assert sel.size > 1500
    gl = [fd.theta_v[sel], fd.phi_v[sel], fd.theta_l[sel], fd.phi_l[sel]]

    def dphi(a, b):
        d = np.abs(a - b) % (2 * np.pi)
        return np.minimum(d, 2 * np.pi - d)
    err_t = np.degrees(np.maximum(np.abs(gl[0] - tv), np.abs(gl[2] - tl)))
    err_p = np.degrees(np.maximum(np.where(tv > np.radians(0.5), dphi(gl[1], pv), 0),
                                  np.where(tl > np.radians(0.5), dphi(gl[3], pl), 0)))
    assert err_t.max() <= 0.05 and err_p.max() <= 0.05, (err_t.max(), err_p.max())
    assert np.ptp(np.degrees(tv)) > 40 and np.ptp(np.degrees(tl)) > 40   # the directions really vary
    # uv in mm and a level of detail per fragment
    assert np.isfinite(fd.lod_mm[sel]).all() and fd.u[sel].max() > 50


# --------------------------------------------------------------------------- GL: the original source

def _covered_agreement(renderer, sc, source=None, size=(96, 72)):
    img, mask = renderer.read_linear(sc, source, size)
    ref, rmask, fd = renderer.reference(sc, source, size)
    both = mask & rmask
    assert both.sum() > 0.9 * max(mask.sum(), 1) and both.sum() > 500
    d = _display_diff(img, ref)[both]
    return d, img, ref, both


@pytestgl
@pytest.mark.parametrize("mesh", ["sphere", "armrest"])
def test_original_gl_equals_cpu_reference(renderer, btf, mesh):
    sc = Scene([SceneObject(mesh, "o")], {"o": Material("original", str(btf))}, Camera(55, 240, 320 if mesh == "sphere" else 520),
               Light(35, 150, 400), exposure=1.0)
    d, img, ref, both = _covered_agreement(renderer, sc)
    assert np.mean(d <= 1.0) >= 0.999, np.percentile(d, [50, 99, 99.9, 100])
    assert img[both].std() > 0.02          # a real picture
    # a wrong blend (nearest image only) would not pass: the check can fail
    src = renderer.source(sc, "o")
    fd = renderer.fragment_data(sc, (96, 72))
    sel = np.flatnonzero(fd.mask)
    from btfstudio.render.cpu import light_factor
    vi, vw = src.view_tri.weights(fd.view_vectors(sel))
    li, lw = src.light_tri.weights(fd.light_vectors(sel))
    nearest = src.atlas.sample(vi[np.arange(len(sel)), vw.argmax(1)] * src.n_lights + li[np.arange(len(sel)), lw.argmax(1)],
                               np.stack([fd.u[sel], fd.v[sel]], 1) * src.tpm, fd.lod_mm[sel] + np.log2(src.tpm))[:, :3]
    nearest *= light_factor(sc, fd.pos[sel], fd.theta_l[sel])[:, None]
    dn = _display_diff(nearest, img.reshape(-1, 3)[sel])
    assert np.mean(dn <= 1.0) < 0.9


@pytestgl
def test_plane_head_on_shows_the_head_on_image_exactly(renderer, btf):
    from btfstudio.core.colour import to_srgb8
    from btfstudio.core.store import open_dataset
    with open_dataset(btf) as ds:
        H, W = ds.height, ds.width
        v0, l0 = ds.views.index_of(0, 0), ds.lights.index_of(0, 0)
        head_on = ds.read_image(v0, l0)
    mm = 50.0
    sc = Scene([SceneObject({"kind": "plane", "width": mm, "height": mm}, "o")],
               {"o": Material("original", str(btf), {"tiles": 0, "sample_mm": mm, "precision": "f32"})},
               Camera(0.0, 270.0, 200.0, ortho=True, ortho_height=mm), Light(0.0, 0.0, 1000.0, 1.0, directional=True))
    img, mask = renderer.read_linear(sc, None, (W, H))
    assert mask.all()
    np.testing.assert_array_equal(to_srgb8(img), to_srgb8(head_on))
    np.testing.assert_allclose(img, head_on, rtol=1e-4, atol=1e-5)


@pytestgl
def test_halfway_direction_blends_with_pair_weights(renderer, btf):
    from btfstudio.core.geometry import pair_weights
    from btfstudio.core.store import open_dataset
    mm = 50.0
    with open_dataset(btf) as ds:
        H, W = ds.height, ds.width
        vt, lt = ds.view_triangulation(), ds.light_triangulation()
        # halfway between the head-on light and the first light of the 30° ring; view head-on
        a, b = ds.lights.vectors[0], ds.lights.vectors[1]
        half = (a + b) / np.linalg.norm(a + b)
        vi, li, w = pair_weights(vt, lt, np.array([0.0, 0.0, 1.0]), half)
        expect = sum(w[k] * ds.read_image(int(vi[k]), int(li[k])) for k in range(9) if w[k] > 0)
        ends = [ds.read_image(0, 0), ds.read_image(0, 1)]
    assert np.sort(w)[-2:] == pytest.approx([0.5, 0.5], abs=1e-9)   # two measured lights, half each
    th, ph = np.degrees(np.arccos(half[2])), np.degrees(np.arctan2(half[1], half[0])) % 360
    sc = Scene([SceneObject({"kind": "plane", "width": mm}, "o")],
               {"o": Material("original", str(btf), {"tiles": 0, "sample_mm": mm})},
               Camera(0.0, 270.0, 200.0, ortho=True, ortho_height=mm), Light(th, ph, 1000.0, 1.0, directional=True))
    img, mask = renderer.read_linear(sc, None, (W, H))
    np.testing.assert_allclose(img, expect, rtol=1e-4, atol=1e-5)
    assert min(np.abs(img - e).max() for e in ends) > 0.02     # really a blend, not one of the two


@pytestgl
def test_two_objects_wear_their_own_materials(renderer, btf):
    sc = Scene([SceneObject({"kind": "sphere", "radius": 35.0}, "a", position=(-45.0, 0.0, 0.0)),
                SceneObject({"kind": "torus", "major": 30.0, "minor": 12.0}, "b", position=(50.0, 0.0, 0.0),
                            rotation_deg=(60.0, 0.0, 0.0))],
               {"a": Material("original", str(btf)), "b": Material("original", str(btf), {"tiles": 0})},
               Camera(60, 250, 420), Light(40, 120, 500))
    d, img, ref, both = _covered_agreement(renderer, sc, size=(112, 64))
    assert np.mean(d <= 1.0) >= 0.999
    fd = renderer.fragment_data(sc, (112, 64))
    assert set(np.unique(fd.obj[fd.mask])) == {0, 1}
    assert renderer.source(sc, "a") is not renderer.source(sc, "b")


# --------------------------------------------------------------------------- models (made directly, not fitted)

def _save_models(path, seed=7, K=6):
    """LM, PLM, PLM-C and an MRF (car2d) model of the dataset at ``path``, with random but plausible
    parameters (non-trivial mappings, some identities), stored as derived products like fitted ones."""
    import warnings
    from btfstudio.core.models.mrf.model import ProbabilisticBTFModel, range_map_tiles
    from btfstudio.core.models.mrf.subspace import fit_subspace
    from btfstudio.core.models.reflectance.plm import identity_coef
    from btfstudio.core.store import open_dataset
    rng = np.random.default_rng(seed)
    out = {}
    with open_dataset(path, "a") as ds:
        V, L, H, W = ds.n_views, ds.n_lights, ds.height, ds.width
        yy, xx = np.mgrid[0:H, 0:W] / H
        smooth = lambda a, b: a + (b - a) * (0.5 + 0.5 * np.sin(2 * np.pi * (xx * rng.integers(1, 4) + yy * rng.integers(1, 4)) + rng.uniform(0, 6)))
        P = np.zeros((V, H, W, 3, 5), np.float32)
        for v in range(V):
            for c in range(3):
                P[v, ..., c, 0] = smooth(0.05, 0.6)
                P[v, ..., c, 1] = smooth(-0.4, 0.4)
                P[v, ..., c, 2] = smooth(-0.4, 0.4)
                P[v, ..., c, 3] = smooth(0.8, 1.3)
                P[v, ..., c, 4] = smooth(1.0, 6.0)
        coef = np.tile(identity_coef(K - 1), (V, L, 3, 1))
        coef[..., 0] += rng.uniform(-0.05, 0.05, (V, L, 3))
        coef[..., 1] *= rng.uniform(0.8, 1.2, (V, L, 3))
        coef[..., 2] += rng.uniform(-0.08, 0.08, (V, L, 3))
        coef[..., 3] += rng.uniform(-0.03, 0.03, (V, L, 3))
        coef[rng.uniform(size=(V, L, 3)) < 0.3] = identity_coef(K - 1)
        base = {"views": ds.views.angles_deg.tolist(), "lights": ds.lights.angles_deg.tolist(), "white": 1.0,
                "degree": K - 1}
        for kind, arrays in (("lm", {"params": P}), ("plm", {"params": P, "coef": coef.astype(np.float32)})):
            out[kind] = ds.save_derived(f"model-{kind}", arrays, {"kind": kind, **base}).path
        M_ = 8
        table = np.stack([P[v].reshape(-1, 3, 5)[rng.choice(H * W, M_, replace=False)] for v in range(V)])
        index = rng.integers(0, M_, (V, H, W)).astype(np.uint8)
        out["plmc"] = ds.save_derived("model-plmc", {"index": index, "table": table, "coef": coef.astype(np.float16)},
                                      {"kind": "plmc", **base}).path
        lt = ds.lights.theta_deg
        reps = [(0, int(np.flatnonzero(lt == t)[0])) for t in (0, 30, 60)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            subs = [fit_subspace(ds.read_image(v, l), "car2d", 2, orders=(1,), seed=k) for k, (v, l) in enumerate(reps)]
        index = np.tile(np.searchsorted([0, 30, 60], lt)[None], (V, 1))
        index[ds.views.theta_deg >= 60] = (index[ds.views.theta_deg >= 60] + 1) % 3
        h = 1.5 * np.sin(2 * np.pi * 3 * xx) + 1.2 * np.cos(2 * np.pi * 2 * yy)
        attrs = {"kind": "car2d", "kinds": ["car2d"] * 3, "subspaces": 3, "n_levels": 2, "relight": "bump",
                 "relight_strength": 1.0, "train_size": [H, W]}
        m = ProbabilisticBTFModel(["car2d"] * 3, subs, index, ds.views.angles_deg, ds.lights.angles_deg,
                                  range_map_tiles(h, 2, 16, seed=0), attrs)
        out["mrf"] = ds.save_derived("model-car2d", m.to_arrays(), attrs).path
    return out


@pytest.fixture(scope="module")
def models(btf):
    return _save_models(btf)


SCENES = {"sphere": (Camera(50, 250, 300), Light(40, 130, 400)),
          "armrest": (Camera(55, 250, 500), Light(60, 30, 500))}


@pytestgl
@pytest.mark.parametrize("kind", ["lm", "plm", "plmc"])
@pytest.mark.parametrize("mesh", ["sphere", "armrest"])
def test_reflectance_gl_equals_cpu_reference(renderer, btf, models, kind, mesh):
    cam, light = SCENES[mesh]
    sc = Scene([SceneObject(mesh, "m")], {"m": Material(kind, str(btf))}, cam, light)
    d, img, ref, both = _covered_agreement(renderer, sc)
    assert np.mean(d <= 1.0) >= 0.999, np.percentile(d, [50, 99, 99.9, 100])
    assert img[both].std() > 0.01
    src = renderer.source(sc, "m")
    assert src.kind == kind and src.path == models[kind]
    assert src.fetches == (16 if kind == "lm" else 25)
    if kind != "lm":   # the mappings matter: without them the picture differs
        lm = renderer.read_linear(Scene(sc.objects, {"m": Material("lm", str(btf))}, cam, light), None, (96, 72))[0]
        assert np.mean(_display_diff(lm, img)[both] > 1.0) > 0.2


@pytestgl
@pytest.mark.parametrize("relight", ["parallax", "bump", "displacement", "none"])
def test_mrf_gl_equals_cpu_reference(renderer, btf, models, relight):
    for mesh in ("sphere", "armrest"):
        cam, light = SCENES[mesh]
        sc = Scene([SceneObject(mesh, "m")], {"m": Material("mrf", str(btf), {"relight": relight})}, cam, light)
        d, img, ref, both = _covered_agreement(renderer, sc)
        assert np.mean(d <= 1.0) >= 0.999, (mesh, np.percentile(d, [50, 99, 99.9, 100]))
        assert img[both].std() > 0.01


@pytestgl
def test_mrf_relighting_changes_the_picture(renderer, btf, models):
    cam, light = SCENES["armrest"]
    pics = {}
    for relight in ("none", "bump", "parallax"):
        sc = Scene([SceneObject("armrest", "m")], {"m": Material("mrf", str(btf), {"relight": relight})}, cam, light)
        pics[relight], mask = renderer.read_linear(sc, None, (96, 72))
    assert np.mean(_display_diff(pics["none"], pics["bump"])[mask] > 1) > 0.3
    assert np.mean(_display_diff(pics["bump"], pics["parallax"])[mask] > 1) > 0.05


@pytestgl
def test_model_of_another_dataset_size_is_refused(renderer, btf, models, tmp_path):
    other = _synthetic_btf(tmp_path / "other.btfd", sparse(), sparse(), H=24, W=24)
    for kind in ("plm", "mrf"):
        with pytest.raises(InputError, match=r"model-.*expected a model of .*other.btfd's size 24x24, found a model of 32x32"):
            renderer.source(None, Material(kind, str(models[kind]), {"dataset": str(other)}))
    renderer.source(None, Material("plm", str(models["plm"]), {"dataset": str(btf)}))   # the right one is fine


# --------------------------------------------------------------------------- presentation (what the panel shows)

@pytestgl
def test_present_split_and_difference(renderer, btf, models):
    from btfstudio.core.colour import to_srgb8
    from btfstudio.render.renderer import colormap
    cam, light = SCENES["armrest"]
    sc = Scene([SceneObject("armrest", "o")], {"o": Material("original", str(btf)), "p": Material("plm", str(btf))},
               cam, light, background=(0.0, 0.0, 0.0))
    a = renderer.draw(sc, "o", (96, 64))
    b = renderer.draw(sc, "p", (96, 64))
    la, ma = a.read()
    lb, mb = b.read()
    assert a.texture is not b.texture                               # each frame keeps its own pixels
    assert np.mean(_display_diff(la, lb)[ma & mb] > 1) > 0.2        # two different sources (the checks can fail)
    pa = renderer.present(a, background=(0, 0, 0))
    assert pa.shape == (64, 96, 3) and pa.dtype == np.uint8
    assert np.abs(pa[ma].astype(int) - to_srgb8(la[ma]).astype(int)).max() <= 1
    assert np.all(pa[~ma] == 0)
    sp = renderer.present_split(a, b, 0.5, background=(0, 0, 0))
    pb = renderer.present(b, background=(0, 0, 0))
    assert np.array_equal(sp[:, :40], pa[:, :40]) and np.array_equal(sp[:, 56:], pb[:, 56:])
    assert np.all(sp[:, 47:49].max(axis=(0, 2)) == 255)         # the split line
    gain = 4.0
    df = renderer.present_difference(a, b, gain, background=(0, 0, 0), colorbar=False)
    both = ma & mb
    enc = lambda x: np.clip(to_srgb8(x).astype(float) / 255, 0, 1)
    d = np.clip(np.abs(enc(la) - enc(lb)).max(-1) * gain, 0, 1)
    cm = colormap(256).astype(float)
    expect = cm[np.round(d * 255).astype(int)]
    assert np.percentile(np.abs(df[both] - expect[both]).max(-1), 99) <= 6
    assert np.all(df[~both] == 0)
    same = renderer.present_difference(a, a, gain, background=(0, 0, 0), colorbar=True)
    assert np.all(same[both & (np.arange(96) < 80)[None, :]] == cm[0].astype(np.uint8))
    assert np.abs(same[:, -8:].astype(int) - cm[np.linspace(255, 0, 64).round().astype(int)][:, None]).max() <= 12


@pytestgl
def test_present_into_a_caller_framebuffer_upsamples(renderer, btf):
    ctx = renderer.ctx
    cam, light = SCENES["sphere"]
    sc = Scene([SceneObject("sphere", "o")], {"o": Material("original", str(btf))}, cam, light)
    full = renderer.render(sc, "o", (96, 96))
    col = ctx.texture((96, 96), 4)
    fbo = ctx.framebuffer([col])
    fbo.clear(1.0, 0.0, 0.0, 1.0)
    small = renderer.draw(sc, "o", (96, 96), scale=0.5)
    assert small.size == (48, 48) and small.ms > 0
    assert renderer.present(small, fbo, (0, 0, 96, 96), background=sc.background) is None
    up = np.frombuffer(col.read(), np.uint8).reshape(96, 96, 4)[::-1, :, :3]
    assert not np.any(np.all(up == [255, 0, 0], -1))              # the whole viewport was drawn
    assert np.mean(np.abs(up.astype(int) - full.astype(int))) < 12   # the same picture at half resolution
    fbo.release(); col.release()


@pytestgl
@pytest.mark.parametrize("kind,options", [("original", {}), ("lm", {}), ("plm", {}), ("plmc", {}),
                                          ("mrf", {"relight": "parallax"}), ("mrf", {"relight": "displacement"})])
def test_deferred_path_equals_the_forward_pass(renderer, btf, models, kind, options):
    """The interactive (deferred, G-buffer) path shades the same fragments to the same values."""
    cam, light = SCENES["armrest"]
    sc = Scene([SceneObject("armrest", "m")], {"m": Material(kind, str(btf), options)}, cam, light)
    fw = renderer.draw(sc, None, (96, 72), deferred=False)
    df = renderer.draw(sc, None, (96, 72), deferred=True)
    assert df.deferred and not fw.deferred and renderer.timings["deferred"]
    (a, ma), (b, mb) = fw.read(), df.read()
    assert ma.sum() > 800 and np.mean(ma == mb) > 0.999
    both = ma & mb
    assert np.mean(_display_diff(a, b)[both] <= 1.0) >= 0.999, np.percentile(_display_diff(a, b)[both], [50, 99, 100])
    assert np.percentile(np.abs(a - b).max(-1)[both], 99) < 1e-4
    # a scaled frame takes the deferred path by default, the full-size one the forward pass
    assert renderer.draw(sc, None, (96, 72), scale=0.5).deferred and not renderer.draw(sc, None, (96, 72)).deferred


@pytestgl
def test_deferred_panes_share_the_gbuffer_and_objects_keep_their_sources(renderer, btf, models):
    cam, light = SCENES["armrest"]
    mats = {k: Material(k, str(btf)) for k in ("original", "plm", "mrf")}
    sc = Scene([SceneObject("armrest", "original")], mats, cam, light)
    frames = {}
    for i, k in enumerate(("original", "plm", "mrf")):
        frames[k] = renderer.draw(sc, k, (96, 72), scale=0.5)
        assert renderer.timings["gbuffer_reused"] == (i > 0), k     # one rasterisation for the three panes
    imgs = {k: f.read() for k, f in frames.items()}
    assert np.mean(_display_diff(imgs["original"][0], imgs["plm"][0])[imgs["plm"][1]] > 1) > 0.2
    sc.camera = cam.orbit(dphi=5.0)
    renderer.draw(sc, "plm", (96, 72), scale=0.5)
    assert not renderer.timings["gbuffer_reused"]                   # the camera moved: a new G-buffer
    for k in ("original", "plm"):                                   # each equals its own forward render
        fw = renderer.draw(sc, k, (96, 72), deferred=False).read()
        df = renderer.draw(sc, k, (96, 72), deferred=True).read()
        assert np.mean(_display_diff(fw[0], df[0])[fw[1] & df[1]] <= 1.0) >= 0.999
    # two objects wearing different sources: one G-buffer, one shading pass per source
    two = Scene([SceneObject({"kind": "sphere", "radius": 35.0}, "original", position=(-45.0, 0.0, 0.0)),
                 SceneObject({"kind": "torus", "major": 30.0, "minor": 12.0}, "plm", position=(50.0, 0.0, 0.0),
                             rotation_deg=(60.0, 0.0, 0.0))], mats, Camera(60, 250, 420), Light(40, 120, 500))
    fw, mf = renderer.draw(two, None, (112, 64), deferred=False).read()
    df, md = renderer.draw(two, None, (112, 64), deferred=True).read()
    assert renderer.draw(two, None, (112, 64), deferred=True).source == "original+plm"
    assert np.mean(mf == md) > 0.999 and np.mean(_display_diff(fw, df)[mf & md] <= 1.0) >= 0.999


@pytestgl
def test_frames_keep_their_texture_until_released(renderer, btf):
    cam, light = SCENES["sphere"]
    sc = Scene([SceneObject("sphere", "o")], {"o": Material("original", str(btf))}, cam, light)
    a = renderer.draw(sc, "o", (40, 30))
    before = a.read()[0].copy()
    b = renderer.draw(sc.__class__(sc.objects, sc.materials, cam.orbit(dphi=40.0), light), "o", (40, 30))
    assert b.texture is not a.texture and np.array_equal(a.read()[0], before)
    tex = a.texture
    a.release()
    c = renderer.draw(sc, "o", (40, 30))
    assert c.texture is tex                                         # a released frame's texture is reused
    del b, c


@pytestgl
def test_reduced_scale_frames_draw_coarser_shapes(renderer, btf):
    from btfstudio.render.renderer import lod_factor
    cam, light = SCENES["armrest"]
    sc = Scene([SceneObject("armrest", "o")], {"o": Material("original", str(btf))}, cam, light)
    full = renderer.mesh("armrest").n_faces
    renderer.draw(sc, "o", (320, 240), scale=0.125)
    assert lod_factor(0.125) == 4 and renderer.timings["triangles"] < full / 8
    coarse = renderer.draw(sc, "o", (320, 240), scale=0.125).read()
    renderer.lod = False
    try:
        fine = renderer.draw(sc, "o", (320, 240), scale=0.125).read()
        assert renderer.timings["triangles"] == full
    finally:
        renderer.lod = True
    assert np.mean(coarse[1] == fine[1]) > 0.98                     # the same silhouette within a pixel
    renderer.draw(sc, "o", (320, 240), scale=1.0)
    assert renderer.timings["triangles"] == full                    # still frames: the mesh itself
    assert M.coarser(M.plane(), 4).n_faces == 2                     # nothing to coarsen


def test_adaptive_resolution_meets_the_budget():
    from btfstudio.render.renderer import AdaptiveResolution
    ar = AdaptiveResolution(target_ms=80.0, min_scale=0.2)
    cost = lambda s: 2.0 + 400.0 * s * s          # a 400 ms full-resolution frame
    s = ar.scale(True)
    for _ in range(6):
        ar.update(cost(s), s, fixed_ms=2.0)
        s = ar.scale(True)
    assert cost(s) <= 85.0 and s > 0.4
    assert ar.scale(False) == 1.0


# --------------------------------------------------------------------------- the command line

@pytestgl
def test_cli_render_png_carries_its_scene(btf, models, tmp_path):
    from btfstudio.cli import main
    from btfstudio.render.snapshot import read_png_metadata, read_png_scene
    out = tmp_path / "a.png"
    args = ["render", str(btf), "--source", "plm", "--mesh", "sphere", "--camera", "50,240", "--light", "40,120,400",
            "--size", "96x72", "--out", str(out), "--save-scene", str(tmp_path / "a.json"), "--json"]
    assert main(args) == 0
    meta = read_png_metadata(out)
    assert meta["btfstudio-render"]["source"] == "plm" and meta["btfstudio-render"]["fetches"] == {"plm": 25}
    sc = read_png_scene(out)
    assert sc.camera.theta == 50.0 and sc.light.distance == 400.0
    assert sc.materials["plm"].options["dataset"] == str(btf.resolve())
    from PIL import Image
    a = np.asarray(Image.open(out))
    assert a.shape == (72, 96, 3) and a.std() > 5
    # the snapshot renders again, identically
    out2 = tmp_path / "b.png"
    assert main(["render", "--scene", str(out), "--size", "96x72", "--out", str(out2)]) == 0
    assert np.array_equal(np.asarray(Image.open(out2)), a)
    assert main(["render", "--scene", str(tmp_path / "a.json"), "--size", "96x72", "--out", str(tmp_path / "c.png")]) == 0
    assert np.array_equal(np.asarray(Image.open(tmp_path / "c.png")), a)


@pytestgl
def test_cli_render_bad_inputs_are_named(btf, models, tmp_path, capsys):
    from btfstudio.cli import main
    nofaces = tmp_path / "empty.obj"
    nofaces.write_text("v 0 0 0\nv 1 0 0\n")
    assert main(["render", str(btf), "--mesh", str(nofaces), "--size", "32x32", "--out", str(tmp_path / "x.png")]) == 2
    assert "empty.obj" in capsys.readouterr().err
    other = _synthetic_btf(tmp_path / "small.btfd", sparse(), sparse(), H=16, W=16)
    assert main(["render", str(other), "--source", "plm", "--model", str(models["plm"]), "--size", "32x32",
                 "--out", str(tmp_path / "y.png")]) == 2
    err = capsys.readouterr().err
    assert "model-plm" in err and "small.btfd's size 16x16" in err and "32x32" in err
    assert main(["render", str(btf), "--camera", "abc", "--out", str(tmp_path / "z.png")]) == 2
    assert "--camera" in capsys.readouterr().err
