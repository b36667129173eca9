"""GPU rendering of reflectance models (shaders/plm.*) on a standalone EGL context, against the CPU model."""
import numpy as np
import pytest

from btfstudio.core.geometry import Sampling, bonn81
from btfstudio.core.models.reflectance import lafortune as lf

pytestmark = pytest.mark.gl


@pytest.fixture(scope="module")
def ctx():
    from btfstudio.render.reflectance import standalone_context
    c = standalone_context()
    yield c
    c.release()


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """LM, PLM and PLM-C fitted to a small dataset of shadowed, tone-mapped lobes (non-trivial mappings)."""
    from btfstudio.core.models.reflectance.fitting import fit_model
    from btfstudio.core.store import create_dataset, open_dataset
    rng = np.random.default_rng(11)
    root = tmp_path_factory.mktemp("gl")
    views = Sampling.from_rings("v", ((0, 1), (45, 3)))
    lights = bonn81()
    H, W = 12, 10  # not square: rows and columns must not be swapped
    path = root / "lobes.btfd"
    ds = create_dataset(path, views, lights, H, W, material="lobes")
    for v in range(len(views)):
        D = np.stack([rng.uniform(-0.5, 0.5, (H, W, 3)), rng.uniform(-0.5, 0.5, (H, W, 3)),
                      rng.uniform(0.6, 1.4, (H, W, 3))], -1)
        P = np.concatenate([rng.uniform(0.05, 1.0, (H, W, 3, 1)), D, rng.uniform(1, 30, (H, W, 3, 1))], -1)
        f = lf.lafortune_eval(P, lights.vectors)
        f = f * np.where(lights.angles_deg[:, 0, None, None] > rng.uniform(40, 80, (H, W)), 0.3, 1.0)[..., None]
        f = f / (1 + f)
        for l in range(len(lights)):
            ds.write_image(v, l, f[l])
    ds.flush()
    ds.close()
    out = {}
    with open_dataset(path, "a") as ds:
        for kind in ("lm", "plm", "plmc"):
            out[kind] = fit_model(ds, kind, **({"clusters": 16} if kind == "plmc" else {}))["model"]
    return out


DIRECTIONS = [(0.0, 0.0, 0.0, 0.0), (30.0, 50.0, 45.0, 120.0), (75.0, 200.0, 20.0, 300.0),
              (89.0, 10.0, 70.0, 33.0), (52.0, 300.0, 80.0, 250.0)]


@pytest.mark.parametrize("kind", ["lm", "plm", "plmc"])
def test_gpu_render_equals_cpu_model(ctx, models, kind):
    from btfstudio.render.reflectance import GLReflectanceRenderer
    m = models[kind]
    r = GLReflectanceRenderer(m, ctx)
    try:
        if kind != "lm":
            assert not np.all(m.arrays["coef"][..., 2:] == 0)  # real mappings are exercised
        for tl, pl, tv, pv in DIRECTIONS:
            cpu = m.render(tl, pl, tv, pv)
            gpu = r.render(tl, pl, tv, pv)
            assert gpu.shape == cpu.shape == (12, 10, 3)
            assert np.isfinite(gpu).all()
            np.testing.assert_allclose(gpu, cpu, rtol=2e-3, atol=2e-5, err_msg=f"{kind} at {(tl, pl, tv, pv)}")
        v1 = r.render_view(1, 40.0, 80.0)
        np.testing.assert_allclose(v1, m.render_view(1, 40.0, 80.0), rtol=2e-3, atol=2e-5)
        assert v1.max() > 0.05  # not an empty frame
    finally:
        r.release()


def test_gl_model_tiles_like_the_cpu(ctx, models):
    from btfstudio.render.reflectance import GLModel, GLReflectanceRenderer
    from btfstudio.core.models.reflectance.synth import synthesize
    m = models["plm"]
    g = GLModel(m, GLReflectanceRenderer(m, ctx))
    a = synthesize(m, 30.0, 40.0, 45.0, 100.0, size=24, tiles=2, seed=3)
    b = synthesize(g, 30.0, 40.0, 45.0, 100.0, size=24, tiles=2, seed=3)
    assert a.shape == b.shape == (24, 24, 3)
    np.testing.assert_allclose(b, a, rtol=2e-3, atol=2e-5)
    g.renderer.release()


def test_cli_synth_gpu_matches_cpu(models, tmp_path):
    from btfstudio.cli import main
    d = str(models["plmc"].path)
    args = ["synth", d, "--view", "45,120", "--light", "30,50", "--size", "20", "--tiles", "2"]
    assert main(args + ["--out", str(tmp_path / "cpu.npy")]) in (0, None)
    assert main(args + ["--gpu", "--out", str(tmp_path / "gpu.npy")]) in (0, None)
    a, b = np.load(tmp_path / "cpu.npy"), np.load(tmp_path / "gpu.npy")
    assert a.shape == b.shape == (20, 20, 3)
    np.testing.assert_allclose(b, a, rtol=2e-3, atol=2e-5)
