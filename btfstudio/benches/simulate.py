"""``btfstudio bench simulate``: render a bonn81 × bonn81 BTF (6561 images) of a preset at 128².

Issue 3 target: the full render in ≤ 5 minutes on the 2-core development machine.

``seconds`` is the wall time of :func:`~btfstudio.core.materials.simulate_dataset` streaming every
image into a dataset in a temporary folder (written, flushed, then deleted); ``--no-write`` renders
into memory only (the images are discarded) to separate rendering from disk time. The material is
made before the timing starts and the numba kernels are loaded/compiled by a warm-up render.

Baseline (same run): the naive path, one :func:`render_image` call per (view, light) pair, which
redoes the view ray march for every image; timed on ``--baseline-images`` pairs and extrapolated
(``speedup`` = its time per image over ours).
With ``--limit N`` only the first N images (view-major) are rendered and ``seconds_extrapolated``
scales the time to the full set. ``single_256_ms_median`` times one 256² image (θl = 60°, θv = 75°;
median of 5, new directions each time, material and kernels prepared beforehand).
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time

import numpy as np

STAGE = "simulate"
HELP = "render bonn81 x bonn81 (6561 images) of a material at 128² against the 5-minute target"

TARGET_SECONDS = 300.0


def add_arguments(p):
    p.add_argument("--preset", default="leather", help="material preset (default leather)")
    p.add_argument("--size", type=int, default=128, help="image side (default 128)")
    p.add_argument("--directions", default="bonn81", help="view and light sampling (default bonn81)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--limit", type=int, default=0, help="render only the first N images and extrapolate")
    p.add_argument("--no-write", action="store_true", help="render into memory only (no dataset)")
    p.add_argument("--baseline-images", type=int, default=40,
                   help="pairs the naive per-image baseline is timed on (0: skip)")
    p.add_argument("--tmp", default=None, help="folder for the temporary dataset (default: system temp)")


def run(args) -> dict:
    from ..core.geometry import Sampling, sampling
    from ..core.materials import make_material, render_image, simulate_dataset
    from ..core.materials.render import _shade_view, prepare_view

    dirs = sampling(args.directions)
    n_total = len(dirs) ** 2
    mat = make_material(args.preset, args.size, args.seed)
    render_image(mat, 30, 0, 30, 180)  # warm-up: kernels, packed maps, openness
    n = n_total if args.limit <= 0 else min(args.limit, n_total)
    pairs = [(v, l) for v in range(len(dirs)) for l in range(len(dirs))][:n]
    tmpdir = None
    t0 = time.perf_counter()
    if args.no_write:
        vc_idx, vc = -1, None
        for v, l in pairs:
            if v != vc_idx:
                vc, vc_idx = prepare_view(mat, dirs.theta_deg[v], dirs.phi_deg[v]), v
            _shade_view(mat, vc, dirs.theta_deg[l], dirs.phi_deg[l], shadows=True, subsurface=None,
                        interreflection=None, step_px=0.5, shadow_softness_px=0.35)
        seconds = time.perf_counter() - t0
    else:
        tmpdir = tempfile.mkdtemp(prefix="bench-simulate-", dir=args.tmp)
        try:
            if n == n_total:
                views = lights = dirs
            else:  # the first n images in view-major order: whole views plus a partial one
                nv = int(np.ceil(n / len(dirs)))
                views = Sampling.from_angles(dirs.name + "-views", dirs.angles_deg[:nv])
                lights = dirs
            t0 = time.perf_counter()
            ds = simulate_dataset(mat, args.size, views, lights, os.path.join(tmpdir, "b.btfd"))
            seconds = time.perf_counter() - t0
            n = int(ds.written.sum())
        finally:
            shutil.rmtree(tmpdir, ignore_errors=True)
    per_image = seconds / max(n, 1)
    result = {"preset": args.preset, "size": args.size, "images": n, "seconds": round(seconds, 3),
              "images_per_s": round(n / seconds, 2) if seconds > 0 else None,
              "directions": args.directions, "written": not args.no_write,
              "seconds_extrapolated": round(per_image * n_total, 1), "images_total": n_total,
              "target_seconds": TARGET_SECONDS, "meets_target": per_image * n_total <= TARGET_SECONDS}
    if args.baseline_images > 0:
        rng = np.random.default_rng(args.seed)
        sel = rng.choice(n_total, size=min(args.baseline_images, n_total), replace=False)
        t1 = time.perf_counter()
        for k in sel:
            v, l = divmod(int(k), len(dirs))
            render_image(mat, dirs.theta_deg[l], dirs.phi_deg[l], dirs.theta_deg[v], dirs.phi_deg[v])
        b = (time.perf_counter() - t1) / len(sel)
        result.update({"baseline": "render_image per pair (view march redone per image), no writing",
                       "baseline_seconds_extrapolated": round(b * n_total, 1),
                       "speedup_vs_baseline": round(b / per_image, 2) if per_image > 0 else None})
        result["speedup"] = result["speedup_vs_baseline"]
    # one 256² image (issue: "well under a second"), grazing view, median of 5
    big = make_material(args.preset, 256, args.seed)
    render_image(big, 30, 0, 30, 180)
    ts = []
    for k in range(5):
        t2 = time.perf_counter()
        render_image(big, 60, 72.0 * k, 75, 90 + 72.0 * k)
        ts.append(time.perf_counter() - t2)
    result["single_256_ms_median"] = round(1e3 * sorted(ts)[2], 1)
    return result
