"""Trade stage ``rectify``: holder detection and homography settings against the true homographies.

A simulated camera (:mod:`btfstudio.core.rectify.sim`) photographs the holder with the dataset's own
texture in the sample square (the head-on image under the light nearest θ 45°) from a few view directions,
each with a random pose error (so the truth differs from the nominal model), lens blur, shot and read
noise; every view is rendered with the printed markers and without them (the thesis's Hough method).
Each point rectifies every view with :func:`btfstudio.core.rectify.frame.rectify_frame` (what
``btfstudio rectify`` runs per frame, warp included) under its :class:`~btfstudio.core.rectify.frame.RectifyParams`:

``registration_px``
    where a 21 × 21 grid of sample points lands in the rectified image against where it should, RMS over
    the views, **in pixels of a 256-pixel rectification** (an error at another ``size`` is scaled by
    256 / size, so settings of different sizes compare); a view whose holder is not found counts in
    ``views_failed`` and flags the point.
``bytes``
    one rectified image (size² × 3 float32), what every (view, light) slot of the dataset stores.
"""
from __future__ import annotations

import numpy as np

from ..sweep import PointOutput, Stage, register

REF_SIZE = 256


def grid(quick: bool) -> list[dict]:
    sides = (600, 1200) if quick else (1200, 2400)
    g = []
    for d in sides:
        for it in ((2,) if quick else (1, 2)):
            g.append({"method": "markers", "refine": "lines", "refine_iterations": it, "detect_max_side": d})
        g.append({"method": "markers", "refine": "subpix", "detect_max_side": d})
        g.append({"method": "markers", "refine": "none", "detect_max_side": d})
        for hr in (True, False):
            g.append({"method": "hough", "hough_refine": hr, "detect_max_side": d})
    if not quick:
        g += [{"method": "markers", "refine": "lines", "refine_iterations": 2, "detect_max_side": 2400, "size": s}
              for s in (128, 512)]
    return g


def label(s: dict) -> str:
    if s["method"] == "hough":
        t = "hough" + ("" if s.get("hough_refine", True) else " (no LS refinement)")
    else:
        t = f"markers, {s.get('refine', 'lines')}" + (f"×{s['refine_iterations']}" if s.get("refine") == "lines" else "")
    return f"{t}, detect ≤ {s['detect_max_side']} px" + (f", {s['size']} px" if "size" in s else "")


def params_of(s: dict):
    """The :class:`RectifyParams` of a setting (the other knobs at their defaults)."""
    from ...rectify.frame import RectifyParams
    kw = {k: v for k, v in s.items() if k in RectifyParams.__dataclass_fields__}
    return RectifyParams(**kw).check()


class Inputs:
    def __init__(self, frames, spec, grid_pts):
        self.frames, self.spec, self.grid = frames, spec, grid_pts


def _camera(quick):
    return (1000, 750, 2100.0) if quick else (2000, 1500, 4200.0)


def _render(tex, T, theta, phi, cam, seed, markers_seed, **kw):
    from ...rectify.sim import camera_homography, render_frame
    w, h, f = cam
    Hn = camera_homography(theta, phi, width=w, height=h, focal_px=f)
    Ht = camera_homography(theta, phi, width=w, height=h, focal_px=f, jitter_mm=1.0, jitter_deg=0.3, seed=seed)
    img = render_frame(tex, T, Ht, width=w, height=h, psf_px=0.7, full_well=2000.0, read_noise=0.004,
                       seed=markers_seed, **{"illumination": 0.9, **kw})
    return img, Ht, Hn


def prepare(ds, quick, seed):
    from ...rectify.holder import HolderSpec, render_holder
    spec = HolderSpec()
    v = int(ds.views.nearest(0.0, 0.0))
    sample = ds.read_image(v, int(ds.lights.nearest(45.0, 0.0)))
    sample = np.clip(sample / max(float(np.percentile(sample, 99.5)), 1e-6) * 0.8, 0.0, 1.0)
    ppm = 7.0 if quick else 14.0
    tex_m, T = render_holder(spec, sample, ppm, markers=True)
    tex_h, _ = render_holder(spec, sample, ppm, markers=False)
    cam = _camera(quick)
    views = ((0.0, 0.0), (60.0, 150.0)) if quick else ((0.0, 0.0), (30.0, 60.0), (60.0, 150.0), (75.0, 240.0))
    frames = []
    for i, (t, p) in enumerate(views):
        img_m, Ht, Hn = _render(tex_m, T, t, p, cam, seed * 1000 + i, seed * 7919 + 2 * i)
        img_h, _, _ = _render(tex_h, T, t, p, cam, seed * 1000 + i, seed * 7919 + 2 * i + 1)
        frames.append({"markers": img_m, "plain": img_h, "H_true": Ht, "H_nominal": Hn, "view": (t, p)})
    g = np.linspace(-spec.sample_mm / 2, spec.sample_mm / 2, 21)
    X, Y = np.meshgrid(g, g)
    return Inputs(frames, spec, np.c_[X.ravel(), Y.ravel()])


def _reg_err(H_est, H_true, R, pts):
    from ...rectify.frame import apply_h
    q = apply_h(H_true, pts)
    est = apply_h(R @ np.linalg.inv(H_est), q)
    return np.linalg.norm(est - apply_h(R, pts), axis=1)


def _run(frames, spec, grid_pts, s):
    import time
    from ...rectify.frame import rectify_frame, sample_to_output
    P = params_of(s)
    R = sample_to_output(spec, P.size)
    errs, flags, failed, walls, cpus, outs = [], [], 0, 0.0, 0.0, []
    for fr in frames:
        img = fr["plain"] if s["method"] == "hough" else fr["markers"]
        t0, c0 = time.perf_counter(), time.process_time()
        r = rectify_frame(img, spec=spec, params=P, hint_H=fr["H_nominal"] if s["method"] == "hough" else None)
        walls += time.perf_counter() - t0
        cpus += time.process_time() - c0
        if r.H is None:
            failed += 1
            flags.append(f"view {fr['view']}: no homography ({', '.join(r.flags) or 'not found'})")
            continue
        if not r.ok:
            flags.append(f"view {fr['view']}: {', '.join(r.flags)}")
        if fr.get("H_true") is not None:
            errs.append(_reg_err(r.H, fr["H_true"], R, grid_pts) * (REF_SIZE / P.size))
        if r.image is not None:
            outs.append(r.image)
    rms = [float(np.sqrt(np.mean(e ** 2))) for e in errs]
    m = {"registration_px": float(np.sqrt(np.mean(np.concatenate(errs) ** 2))) if errs else float("nan"),
         "registration_px_worst_view": max(rms) if rms else float("nan"), "views_failed": failed,
         "bytes": int(P.size * P.size * 3 * 4), "wall_s": walls, "cpu_s": cpus}
    return PointOutput(m, outs + errs, flags)


def point(inp: Inputs, s: dict) -> PointOutput:
    return _run(inp.frames, inp.spec, inp.grid, s)


def extremes(quick: bool, seed: int) -> dict:
    from ...rectify.holder import HolderSpec, render_holder
    spec = HolderSpec()
    tex_m, T = render_holder(spec, None, 7.0, markers=True)
    tex_h, _ = render_holder(spec, None, 7.0, markers=False)
    cam = (1000, 750, 2100.0)
    g = np.linspace(-spec.sample_mm / 2, spec.sample_mm / 2, 21)
    X, Y = np.meshgrid(g, g)
    grid_pts = np.c_[X.ravel(), Y.ravel()]

    def frames(theta, phi, k, **kw):
        img_m, Ht, Hn = _render(tex_m, T, theta, phi, cam, seed + k, seed + 2 * k, **kw)
        img_h, _, _ = _render(tex_h, T, theta, phi, cam, seed + k, seed + 2 * k + 1, **kw)
        return [{"markers": img_m, "plain": img_h, "H_true": Ht, "H_nominal": Hn, "view": (theta, phi)}]
    const = frames(0.0, 0.0, 0)[0]
    const = dict(const, markers=np.full_like(const["markers"], 0.5), plain=np.full_like(const["plain"], 0.5),
                 H_true=None)
    return {"black": (frames(0.0, 0.0, 1, illumination=0.0), spec, grid_pts),
            "saturated": (frames(0.0, 0.0, 2, illumination=25.0), spec, grid_pts),
            "constant": ([const], spec, grid_pts),
            "near_singular": (frames(89.0, 30.0, 3), spec, grid_pts),
            "grazing": (frames(85.0, 30.0, 4), spec, grid_pts)}


def extreme_point(x, s: dict) -> PointOutput:
    frames, spec, grid_pts = x
    return _run(frames, spec, grid_pts, s)


STAGE = register(Stage(
    name="rectify", title="Rectification: holder detection and homography",
    errors=("registration_px",), error_labels={"registration_px": "registration RMSE (px at 256²)"},
    presets=("leather", "foil", "wood"), quick_presets=("leather", "foil"),
    grid=grid, prepare=prepare, point=point, extremes=extremes, extreme_point=extreme_point, label=label,
    group=lambda s: "rectify", targets={"rectify": "rectify"}, fast_slack=0.1, version=1,
    preset_ok=lambda s: "size" not in s))    # the output size is the user's choice, not a quality
