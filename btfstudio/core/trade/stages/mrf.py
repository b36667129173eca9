"""Trade stage ``mrf``: the probabilistic texture models (2D/3D CAR, GMRF) against held-out texture.

Each point fits :func:`btfstudio.core.models.mrf.subspace.fit_subspace` (the model of one subspace, what
``btfstudio fit car2d|car3d|gmrf`` fits per subspace) to the top-left quadrant of one image of the dataset
(head-on view, the light nearest θ 45°, φ 0°) and synthesises a texture of the quadrant's size. There is no
pixel correspondence, so the errors are statistical, against the *opposite* quadrant of the same image:
``texture_error`` = 1 − :func:`~btfstudio.core.models.texsim.texture_similarity` and ``autocorr_error``, the
largest difference of the normalised luminance autocorrelation at the lags of a 7 × 7 window
(:func:`~btfstudio.core.models.texsim.autocovariance_check`). ``bytes``: the packed parameters (float32).
Time: the fit plus the synthesis.
"""
from __future__ import annotations

import numpy as np

from ..sweep import PointOutput, Stage, register

LAGS = [(dy, dx) for dy in range(0, 4) for dx in range(-3, 4) if (dy, dx) > (0, 0)]


def grid(quick: bool) -> list[dict]:
    if quick:
        return [{"kind": "car2d", "levels": 2, "orders": [1, 2, 3]}, {"kind": "car2d", "levels": 3, "orders": [1]},
                {"kind": "car3d", "levels": 3, "orders": [1]}, {"kind": "gmrf", "levels": 3, "gmrf_radius": 2}]
    g = []
    for lv in (2, 3, 4):
        for o in ([1], [1, 2, 3]):
            g.append({"kind": "car2d", "levels": lv, "orders": o})
            g.append({"kind": "car3d", "levels": lv, "orders": o})
        for r in (2, 3):
            g.append({"kind": "gmrf", "levels": lv, "gmrf_radius": r})
    return g


def label(s: dict) -> str:
    extra = f"orders {','.join(map(str, s['orders']))}" if "orders" in s else f"radius {s['gmrf_radius']}"
    return f"{s['kind']}, {s['levels']} levels, {extra}"


class Inputs:
    def __init__(self, image, seed):
        h, w = image.shape[0] // 2, image.shape[1] // 2
        self.train = np.ascontiguousarray(image[:h, :w])
        self.reference = np.ascontiguousarray(image[h:2 * h, w:2 * w])
        self.seed = seed


def prepare(ds, quick, seed):
    v = int(ds.views.nearest(0.0, 0.0))
    l = int(ds.lights.nearest(45.0, 0.0))
    return Inputs(ds.read_image(v, l), seed)


def _luma(img):
    from ...colour import luminance
    return luminance(np.maximum(np.asarray(img, np.float64), 0.0))


def _fit_synth(train, s, seed):
    from ...models.mrf.subspace import fit_subspace
    kw = {"orders": tuple(s["orders"])} if "orders" in s else {"gmrf_radius": int(s["gmrf_radius"])}
    model = fit_subspace(train, s["kind"], int(s["levels"]), seed=seed, **kw)
    synth = model.synthesize(train.shape[:2], seed=seed + 1)
    return model, synth


def _errors(reference, synth) -> dict:
    from ...models.texsim import autocovariance_check, texture_similarity
    sim = texture_similarity(reference, np.maximum(synth, 0.0))
    ac = autocovariance_check(_luma(synth), _luma(reference), LAGS)
    return {"texture_error": 1.0 - float(sim), "texture_similarity": float(sim),
            "autocorr_error": float(ac["max_abs_error"])}


def point(inp: Inputs, s: dict) -> PointOutput:
    from ..measure import metered
    (model, synth), meter, msgs = metered(_fit_synth, inp.train, s, inp.seed)
    m = _errors(inp.reference, synth)
    m.update(bytes=int(model.pack().nbytes), wall_s=meter["wall_s"], cpu_s=meter["cpu_s"], peak_mb=meter["peak_mb"])
    return PointOutput(m, [synth, model.pack()], list(model.notes) + msgs)


def extremes(quick: bool, seed: int) -> dict:
    from ...materials import make_material, render_image
    rng = np.random.default_rng(seed)
    n = 32
    tex = rng.uniform(0.2, 0.8, (n, n, 1))
    mat = make_material("leather", 2 * n, seed)
    return {
        "black": np.zeros((2 * n, 2 * n, 3), np.float32),
        "saturated": np.ones((2 * n, 2 * n, 3), np.float32),
        "constant": np.full((2 * n, 2 * n, 3), 0.5, np.float32),
        "near_singular": np.repeat(np.tile(0.4 + 1e-6 * tex, (2, 2, 1)), 3, axis=2).astype(np.float32),
        "grazing": render_image(mat, 89.0, 0.0, 89.0, 180.0).astype(np.float32),
    }


def extreme_point(image, s: dict) -> PointOutput:
    inp = Inputs(image, 0)
    model, synth = _fit_synth(inp.train, s, 0)
    m = _errors(inp.reference, synth)
    return PointOutput(m, [synth, model.pack()], list(model.notes))


STAGE = register(Stage(
    name="mrf", title="MRF texture models: CAR 2D/3D and GMRF",
    errors=("texture_error", "autocorr_error"),
    error_labels={"texture_error": "1 − texture similarity", "autocorr_error": "autocorrelation error"},
    presets=("leather", "fabric", "wood", "plaster"), quick_presets=("leather", "wood"),
    grid=grid, prepare=prepare, point=point, extremes=extremes, extreme_point=extreme_point, label=label,
    group=lambda s: s["kind"], targets={}, fast_slack=0.02, version=1))
