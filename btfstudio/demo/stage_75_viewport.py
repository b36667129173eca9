"""Demo stage: the scene viewport (issue 15, thesis 4.1–4.3, 7.4.3, 8.2.5, figs 7.13–7.16, 9.2–9.3).

The car-armrest-like part wears the demo dataset in four sources under one camera and one point light:
the original tiled BTF, PLM, PLM-C and the probabilistic (MRF) model relit by parallax and bump mapping
from its tiled range map. Each source is evaluated per fragment (local angles per fragment, 3 × 3
barycentric interpolation from the precomputed direction lookup, mip levels from the sources' own
Gaussian pyramids). The report shows the four side by side, the difference original − PLM, and for each
source the share of covered pixels whose GL value equals the CPU reference within 1/255 (a small render).

Models come from the earlier stages (reflectance, MRF); a model that does not hold every view of the
dataset (the quick demo fits three) is fitted again here for all views with quick settings.
"""
from __future__ import annotations

TITLE = "Scene viewport: the armrest in the original BTF, PLM, PLM-C and the MRF model"
REQUIRES = ("dataset",)

SOURCES = ("original", "plm", "plmc", "mrf")


def _ensure_models(ctx, path):
    """Latest plm, plmc and MRF models of the dataset holding every view (fitted here when not)."""
    import json
    import warnings

    from ..core.models.reflectance.fitting import fit_model
    from ..core.store import open_dataset
    from ..render.sources import _model_dir
    notes = []
    with open_dataset(path, "a") as ds:
        V = ds.n_views
        for kind in ("plm", "plmc"):
            ok = False
            try:
                meta = json.loads((_model_dir(ds.path, kind) / "meta.json").read_text())
                ok = len(meta["attrs"]["views"]) == V
            except Exception:
                ok = False
            if not ok:
                opts = {"seed": ctx.seed, "max_iter": 20, "init_sample": 1024, "refine": 1, "mapping": "histogram"}
                if kind == "plmc":
                    opts["clusters"] = 32 if ctx.quick else 64
                fit_model(ds, kind, **opts)
                notes.append(f"{kind.upper()} fitted here for all {V} views (quick settings)")
    try:
        _model_dir(path, "mrf")
    except Exception:
        from ..core.models.mrf.model import fit_btf_model
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fit_btf_model(path, "car2d", n_levels=2, orders=(1, 2), seed=ctx.seed)
        notes.append("2D CAR model fitted here")
    return notes


def run(ctx, section):
    import time

    import numpy as np

    from ..render.renderer import Renderer, _encode
    from ..render.scene import ViewOptions, compare_scene

    path = ctx.state["dataset"]
    notes = _ensure_models(ctx, path)
    w, h = (240, 180) if ctx.quick else (360, 270)
    opts = ViewOptions(mesh="armrest", size=(w, h), camera=(58.0, 245.0, 0.0), light=(38.0, 150.0, 600.0),
                       exposure=1.0, seed=ctx.seed)
    scene, skipped = compare_scene(path, SOURCES, opts)
    r = Renderer()
    try:
        t0 = time.perf_counter()
        frames, ms, fetches, pics = {}, {}, {}, []
        for s in SOURCES:
            if s not in scene.materials:
                continue
            frames[s] = r.draw(scene, s, (w, h))
            f = r.draw(scene, s, (w, h))   # the second draw: without the driver's compilation
            ms[s] = round(f.ms, 1)
            fetches[s] = r.source(scene, s).fetches
            pics.append(r.present(frames[s], exposure=scene.exposure, background=scene.background))
        t_all = time.perf_counter() - t0
        gap = np.full((h, 4, 3), 255, np.uint8)
        strip = np.concatenate(sum(([p, gap] for p in pics), [])[:-1], axis=1)
        names = [s for s in SOURCES if s in frames]
        section.text(
            f"The armrest ({r.mesh(scene.objects[0].mesh).n_faces} triangles, UVs in mm of a "
            f"{r.source(scene, 'original').sample_mm:g} mm sample) seen from θ={scene.camera.theta:g}°, "
            f"φ={scene.camera.phi:g}° and lit by a point light from θ={scene.light.theta:g}°, "
            f"φ={scene.light.phi:g}°; every source is evaluated per fragment at the fragment's own view and "
            f"light directions in its tangent frame, interpolated over the 3 × 3 nearest measured directions "
            f"with pair_weights' barycentric weights from the precomputed lookup, and mip-mapped from its own "
            f"Gaussian pyramid. " + (" ".join(notes) + ". " if notes else "") +
            (f"Skipped: {', '.join(s for s, _ in skipped)} (no model). " if skipped else ""))
        section.image("armrest-four-sources", strip, caption=" | ".join(names) +
                      f" (one camera, one light, {w}×{h} each, exposure +{scene.exposure:g} stops)")
        if "original" in frames and "plm" in frames:
            gain = 10.0
            diff = r.present_difference(frames["original"], frames["plm"], gain, exposure=scene.exposure,
                                        background=scene.background)
            section.image("difference-original-plm", diff,
                          caption=f"|original − PLM| of the display values × {gain:g} (viridis; colour bar at the "
                                  f"right: 0 at the bottom, {1 / gain:.2f} at the top)")
        # GL against the CPU reference, per source, on a small render
        rows, agree = [], {}
        for s in names:
            img, mask = r.read_linear(scene, s, (96, 72))
            ref, rmask, _ = r.reference(scene, s, (96, 72))
            both = mask & rmask
            d = np.abs(_encode(img * 2 ** scene.exposure) - _encode(ref * 2 ** scene.exposure)).max(-1)[both] * 255
            agree[s] = float(np.mean(d <= 1.0))
            rows.append([s, str(fetches[s]), f"{ms[s]:.0f}", f"{100 * agree[s]:.2f} %", f"{d.max():.3f}"])
        section.table(rows, ["source", "texture fetches / fragment", f"ms per {w}×{h} frame (llvmpipe)",
                             "GL = CPU within 1/255", "largest difference (1/255)"])
        section.text(f"Renderer: {r.ctx.info.get('GL_RENDERER')}; preparation and drawing took {t_all:.1f} s. "
                     f"Frame times at 1280×720 against fetch-matched baselines: btfstudio bench viewport --json.")
    finally:
        r.release()
    for s in names:
        section.figure(f"ms_{s}", ms[s])
        section.figure(f"gl_cpu_within_1_{s}", round(agree[s], 5))
    section.figure("sources", len(names))
    ctx.state["viewport"] = {"sources": names, "size": [w, h]}
