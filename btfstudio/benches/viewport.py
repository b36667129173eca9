"""``btfstudio bench viewport``: frame times of every source on the armrest, against fetch-matched baselines.

For each source (original, lm, plm, plmc, mrf, and plain = one texture fetch per fragment) the armrest
is drawn at ``--size`` (1280×720) from the same camera and light, ``--repeats`` times after a warm-up
frame (the driver compiles shaders on first use), and the median frame time is ``ms[source]``. In the
same loop, interleaved frame by frame so that machine load cancels out, a trivial shader making as many
texture fetches per fragment as the source's nominal count (``fetches[source]``: lookups, parameters,
mapping tables, images; ``fetch_mix``: filtered fetches from the source's own atlas, spread over its
pages so the memory traffic is alike, and integer texelFetch lookups) draws the same armrest:
``baseline_ms[source]``, and ``ratios[source] = ms / baseline_ms`` is what the source's arithmetic adds
to its fetches (target ≤ 1.5). ``cpu_ms`` / ``cpu_ratios`` are the same with the process's CPU time
(llvmpipe renders on CPU threads; CPU time is far less disturbed by other processes than wall time on a
shared machine), minimum over the repeats.
``fetches_mean`` is the average per covered fragment, measured on the fragment data: the lookup walk
adds 3 fetches a step near cell boundaries.

``interactive_fps``: an orbit (3° a frame) at 1280×720 with :class:`AdaptiveResolution` (80 ms target,
scale ≥ 0.125) drawing (``sync=False``) and presenting into a 1280×720 framebuffer, one ``finish`` per
frame, per source; ``interactive_fps_4panes`` the same with four panes (original | PLM | PLM-C | MRF,
640×360 each), as the Compare panel does. The renderer's interactive path (deferred shading through a
G-buffer shared by the panes) is measured against ``interactive_baseline``: the same orbit with the
forward pass (``deferred=False``, the path before the G-buffer: the source's shader on every triangle),
interleaved frame by frame with it, each with its own adaptive resolution; ``interactive_speedup`` =
fps / baseline fps. ``--parts interactive`` runs only this part (``speedup`` is then its 4-pane figure).

Data: ``--dataset`` (a dataset holding lm, plm, plmc and MRF models), else a leather preset at 32² over
sparse × sparse directions is simulated and its models fitted with quick settings into ``--work``
(reused when present).
"""
from __future__ import annotations

import os
import time
import warnings
from pathlib import Path

import numpy as np

STAGE = "viewport"
HELP = "viewport frame times per source at 1280x720 on the armrest, fetch-matched baselines, interactive fps"

SOURCES = ("original", "lm", "plm", "plmc", "mrf")


def add_arguments(p):
    p.add_argument("--dataset", default=None, help="dataset with fitted lm, plm, plmc and MRF models")
    p.add_argument("--work", default=None, help="folder for the generated dataset (default: a temporary one)")
    p.add_argument("--size", default="1280x720")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--orbit-frames", type=int, default=24)
    p.add_argument("--mesh", default="armrest")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--parts", default="frames,interactive",
                   help="comma-separated: frames (ms per source, fetch-matched), interactive (orbit fps)")
    p.add_argument("--upsample", choices=("linear", "nearest"), default="linear",
                   help="how the interactive frames are enlarged to the viewport")


def prepare_dataset(work: Path, seed: int = 0) -> Path:
    """A small simulated leather dataset with quickly fitted LM, PLM, PLM-C and 2D CAR models."""
    from ..core.geometry import sparse
    from ..core.materials import simulate_dataset
    from ..core.models.mrf.model import fit_btf_model
    from ..core.models.reflectance.fitting import fit_model
    from ..core.store import open_dataset
    p = Path(work) / "viewport_leather.btfd"
    if not (p / "btf.json").exists():
        simulate_dataset("leather", 32, sparse(), sparse(), p, seed=seed, overwrite=True)
    with open_dataset(p, "a") as ds:
        for kind, o in (("lm", {}), ("plm", {"refine": 1, "mapping": "histogram"}),
                        ("plmc", {"refine": 1, "mapping": "histogram", "clusters": 32})):
            if not ds.has_derived(f"model-{kind}"):
                fit_model(ds, kind, max_iter=20, init_sample=1024, seed=seed, **o)
    if not (p / "derived" / "model-car2d").is_dir():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fit_btf_model(p, "car2d", n_levels=2, orders=(1, 2), range_tile=24, seed=seed)
    return p


def _median_ms(fn, n):
    ts = []
    for _ in range(n):
        ts.append(fn())
    return float(np.median(ts))


def mean_fetches(renderer, scene, name, size=(320, 180)) -> float:
    """Average texture fetches per covered, lit fragment of a source (lookup walks counted), from the
    fragment data at a reduced size."""
    src = renderer.source(scene, name)
    fd = renderer.fragment_data(scene, size, name)
    sel = np.flatnonzero(fd.mask & (fd.att > 0))
    if sel.size == 0 or not src.uses_lookup:
        return float(src.fetches)
    _, _, sv = src.view_lut.weights(fd.view_vectors(sel), return_steps=True)
    _, _, sl = src.light_lut.weights(fd.light_vectors(sel), return_steps=True)
    walk = 3.0 * (sv + sl)
    n = np.full(sel.size, float(src.fetches)) + walk
    return float(n.mean())


def run(args) -> dict:
    from ..render.renderer import Renderer
    from ..render.scene import ViewOptions, compare_scene, parse_size
    from ..render.sources import PlainSource
    load0 = os.getloadavg()[0]
    W, H = parse_size(args.size)
    if args.dataset:
        ds = Path(args.dataset)
    else:
        import tempfile
        work = Path(args.work or tempfile.mkdtemp(prefix="btf_viewport_"))
        work.mkdir(parents=True, exist_ok=True)
        ds = prepare_dataset(work, args.seed)
    opts = ViewOptions(mesh=args.mesh, size=(W, H), camera=(60.0, 250.0, 0.0), light=(40.0, 140.0, 600.0),
                       seed=args.seed)
    scene, skipped = compare_scene(ds, ("original", "lm", "plm", "plmc", "mrf"), opts)
    r = Renderer()
    res: dict = {"size": [W, H], "mesh": args.mesh, "dataset": str(ds), "renderer": r.ctx.info.get("GL_RENDERER"),
                 "gl_version": r.ctx.info.get("GL_VERSION"), "load_average_at_start": round(load0, 2),
                 "skipped": skipped,
                 "baseline": "fetch-matched: the same armrest drawn by a trivial shader making the source's nominal "
                             "fetches per fragment (fetch_mix: filtered fetches from the source's own atlas spread "
                             "over its pages, integer texelFetch lookups; shaders/src_plain.glsl), interleaved "
                             "frame by frame with the source"}
    parts = {x.strip() for x in str(args.parts).split(",") if x.strip()}
    try:
        names = [s for s in SOURCES if s in scene.materials]
        plain = PlainSource(ds)
        srcs = {s: r.source(scene, s) for s in names}
        srcs["plain"] = plain
        cover = float(r.draw(scene, plain, (W, H)).read()[1].mean())
        res["coverage"] = round(cover, 4)
        if "frames" in parts:
            res.update(frame_times(r, scene, srcs, W, H, args.repeats))
        if "interactive" in parts:
            r.upsample = args.upsample
            res.update(interactive(r, scene, srcs, W, H, args.orbit_frames))
            if "frames" not in parts:
                res["baseline"] = res["interactive_baseline"]["what"]
                res["speedup"] = res["interactive_speedup"]["4panes"]
    finally:
        r.release()
    res["load_average_at_end"] = round(os.getloadavg()[0], 2)
    return res


def frame_times(r, scene, srcs, W, H, repeats) -> dict:
    """ms per source at full size against the fetch-matched baselines (interleaved frame by frame)."""
    from ..render.sources import FetchSource
    ms, base_ms, ratios, fetches, fmean, cpu, cpu_base, cpu_ratios = ({} for _ in range(8))

    def timed(s):
        c0 = time.process_time()
        f = r.draw(scene, s, (W, H))
        return f.ms, (time.process_time() - c0) * 1e3
    for s, src in srcs.items():
        b = FetchSource(src.fetches, src)
        timed(src)   # warm-up (the driver compiles on first draw)
        timed(b)
        ta, tb = [], []
        for _ in range(max(1, repeats)):
            ta.append(timed(src))
            tb.append(timed(b))
        ta, tb = np.array(ta), np.array(tb)
        ms[s], base_ms[s] = round(float(np.median(ta[:, 0])), 2), round(float(np.median(tb[:, 0])), 2)
        ratios[s] = round(ms[s] / max(base_ms[s], 1e-9), 3)
        cpu[s], cpu_base[s] = round(float(ta[:, 1].min()), 2), round(float(tb[:, 1].min()), 2)
        cpu_ratios[s] = round(cpu[s] / max(cpu_base[s], 1e-9), 3)
        fetches[s] = int(src.fetches)
        fmean[s] = round(mean_fetches(r, scene, src), 2)
        b.release()
    return {"ms": ms, "baseline_ms": base_ms, "ratios": ratios, "fetches": fetches, "fetches_mean": fmean,
            "fetch_mix": {s: src.fetch_mix for s, src in srcs.items()},
            "cpu_ms": cpu, "baseline_cpu_ms": cpu_base, "cpu_ratios": cpu_ratios,
            "speedup": {s: round(base_ms[s] / max(ms[s], 1e-9), 3) for s in ms},
            "max_ratio": max(ratios.values()), "max_cpu_ratio": max(cpu_ratios.values()), "target_ratio": 1.5}


def orbit(r, scene, panes, fbo, frames, paths=(None, False)):
    """An orbit (3° a frame) drawing ``panes`` [(source, (w, h), viewport)] and presenting them into
    ``fbo``, one ``finish`` per frame, for each ``deferred`` setting of ``paths`` interleaved frame by frame,
    each with its own :class:`AdaptiveResolution` (80 ms, ≥ 1/8). Returns {path: (fps, mean scale, ms)}."""
    from ..render.renderer import AdaptiveResolution
    state = {d: (AdaptiveResolution(80.0, 0.125), [], []) for d in paths}
    cam = scene.camera
    try:
        for k in range(frames):
            scene.camera = cam.orbit(dphi=3.0 * (k + 1))
            for d in paths:
                ar, times, scales = state[d]
                sc = ar.scale(True)
                t0 = time.perf_counter()
                for src, size, vp in panes:
                    f = r.draw(scene, src, size, scale=sc, sync=False, deferred=d)
                    r.present(f, fbo, vp)
                    del f
                r.ctx.finish()
                dt = (time.perf_counter() - t0) * 1e3
                ar.update(dt, sc)
                times.append(dt)
                scales.append(sc)
    finally:
        scene.camera = cam
    out = {}
    for d, (_, times, scales) in state.items():
        steady = times[4:] if len(times) > 8 else times
        sc = scales[4:] if len(scales) > 8 else scales
        out[d] = (round(1000.0 / float(np.mean(steady)), 2), round(float(np.mean(sc)), 3),
                  round(float(np.mean(steady)), 1))
    return out


def interactive(r, scene, srcs, W, H, frames) -> dict:
    from ..render.scene import COMPARE_SOURCES
    col = r.ctx.texture((W, H), 4)
    fbo = r.ctx.framebuffer([col])
    res = {}
    try:
        for s in list(srcs) + ["4panes"]:
            if s == "4panes":
                names = [p for p in COMPARE_SOURCES if p in srcs]
                panes = [(srcs[p], (W // 2, H // 2), ((i % 2) * (W // 2), (1 - i // 2) * (H // 2), W // 2, H // 2))
                         for i, p in enumerate(names)]
            else:
                panes = [(srcs[s], (W, H), (0, 0, W, H))]
            res[s] = orbit(r, scene, panes, fbo, frames)
    finally:
        fbo.release()
        col.release()
    fps = {s: v[None][0] for s, v in res.items()}
    base = {s: v[False][0] for s, v in res.items()}
    return {"interactive_fps": {s: v for s, v in fps.items() if s != "4panes"},
            "interactive_fps_4panes": fps["4panes"],
            "interactive_scale": {s: v[None][1] for s, v in res.items()},
            "interactive_frame_ms": {s: v[None][2] for s, v in res.items()},
            "interactive_min_fps": min(fps.values()), "target_fps": 10.0, "upsample": r.upsample,
            "interactive_baseline": {
                "what": "the same orbit with the forward pass (deferred=False: the source's shader on every "
                        "triangle, as before the G-buffer), interleaved frame by frame, own adaptive resolution",
                "fps": {s: v for s, v in base.items() if s != "4panes"}, "fps_4panes": base["4panes"],
                "scale": {s: v[False][1] for s, v in res.items()},
                "frame_ms": {s: v[False][2] for s, v in res.items()}},
            "interactive_speedup": {s: round(fps[s] / max(base[s], 1e-9), 2) for s in fps}}
