"""Demo stage: write a few views and lights in every exchange format, read them back, browse the data.

Uses the material stage's dataset when there is one (``ctx.state['dataset']``), else builds a small
seeded Lambertian bump texture itself, so the stage also runs alone (``btfstudio demo --only formats``).
"""
from __future__ import annotations

TITLE = "Exchange formats: UTIA, UBO2003, UBO2014 - export, re-import, browse"
REQUIRES = ()


def _fallback_dataset(ctx):
    """A seeded bumpy Lambertian texture on the sparse sampling (a few hundred ms)."""
    import numpy as np
    from scipy.ndimage import gaussian_filter

    from ..core.geometry import sparse, sph_to_vec_deg
    from ..core.store import create_dataset, provenance_step
    n = 24 if ctx.quick else 48
    rng = np.random.default_rng(ctx.seed)
    h = gaussian_filter(rng.standard_normal((n, n)), 2.0, mode="wrap") * 6.0
    gy, gx = np.gradient(h)
    nrm = np.stack([-gx, gy, np.ones_like(h)], -1)      # +y is up = decreasing row
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    tint = np.array([0.75, 0.5, 0.3])
    albedo = tint * (0.4 + 1.2 * gaussian_filter(rng.random((n, n)), 3.0, mode="wrap"))[..., None]
    s = sparse()
    path = ctx.work / "formats-source.btfd"
    ds = create_dataset(path, s, s, n, n, material="bumps (formats demo)", overwrite=True,
                        provenance=provenance_step("demo-fallback", {"seed": ctx.seed, "size": n}))
    L = sph_to_vec_deg(s.theta_deg, s.phi_deg)
    for v in range(len(s)):
        for l in range(len(s)):
            shade = np.clip(nrm @ L[l], 0, None)[..., None]
            half = (L[l] + L[v]) / np.linalg.norm(L[l] + L[v])
            spec = 0.4 * np.clip(nrm @ half, 0, None)[..., None] ** 30 * (shade > 0)
            ds.write_image(v, l, (albedo * shade + spec).astype(np.float32))
    ds.close()
    return path


def run(ctx, section):
    import time

    import numpy as np

    from ..core.browse import abrdf_image, direction_label
    from ..core.colour import to_srgb8
    from ..core.display import auto_exposure, to_display
    from ..core.formats import describe, export_dataset, import_dataset
    from ..core.store import open_dataset

    src_path = ctx.state.get("dataset")
    origin = "the material stage's dataset"
    if src_path is None:
        src_path = _fallback_dataset(ctx)
        origin = "a small built-in bump texture (no material stage ran)"
    out = ctx.work / "formats"
    out.mkdir(parents=True, exist_ok=True)
    with open_dataset(src_path) as src:
        nv, nl = (3, 4) if ctx.quick else (5, 8)
        views = list(np.linspace(0, src.n_views - 1, min(nv, src.n_views)).round().astype(int))
        lights = list(np.linspace(0, src.n_lights - 1, min(nl, src.n_lights)).round().astype(int))
        ref = np.stack([np.stack([src.read_image(v, l) for l in lights]) for v in views])   # (v, l, H, W, 3)
        peak = float(ref.max())
        exposure = 1.0 if peak <= 1.0 else 1.0 / peak       # 8-bit formats hold [0, 1]
        section.text(f"Source: {origin}, {src.n_views} views × {src.n_lights} lights of {src.height}×{src.width}. "
                     f"Exported {len(views)} views × {len(lights)} lights in each format"
                     + (f" (8-bit formats scaled by {exposure:.3g} so the peak {peak:.3g} fits)" if exposure != 1 else "")
                     + ", then imported each back into a new dataset.")
        runs = [("UTIA folder, 8-bit sRGB PNG", "utia", out / "utia-png", {"encoding": "png", "exposure": exposure}, True),
                ("UTIA folder, half-float EXR", "utia", out / "utia-exr", {"encoding": "exr"}, False),
                ("UBO2003 zip, JPEG q95", "ubo2003", out / "ubo2003.zip", {"quality": 95, "exposure": exposure}, True),
                ("UBO2014 DFMF, half factors, full rank", "ubo2014", out / "dfmf.btf",
                 {"layout": "dfmf", "scalar_size": 2, "seed": ctx.seed}, False),
                ("UBO2014 BDI, half ABRDFs", "ubo2014", out / "bdi.btf", {"layout": "bdi"}, False)]
        rows = []
        imported = {}
        for label, kind, dst, kw, eight_bit in runs:
            t0 = time.perf_counter()
            export_dataset(src, kind, dst, views=views, lights=lights, overwrite=True, **kw) if kind == "utia" else \
                export_dataset(src, kind, dst, views=views, lights=lights, **kw)
            back = dst.with_name(dst.name.replace(".", "-") + ".btfd")
            seen = describe(dst)                       # what `btfstudio info SRC` says before the import
            info = import_dataset(kind, dst, back, overwrite=True)
            secs = time.perf_counter() - t0
            with open_dataset(back) as b:
                got = np.stack([b.read_reflectance_field(v) for v in range(b.n_views)])
                dirs_ok = (np.allclose(b.views.angles_deg, src.views.angles_deg[views], atol=1e-6)
                           and np.allclose(b.lights.angles_deg, src.lights.angles_deg[lights], atol=1e-6))
            if eight_bit:
                d8 = np.abs(to_srgb8(got).astype(int) - to_srgb8(ref, exposure).astype(int))
                err8 = int(d8.max())
                err = f"max {err8}, mean {d8.mean():.2f} (8-bit sRGB units)"
                section.figure(f"{label.split(',')[0].split()[0].lower()}_mean_err_8bit", round(float(d8.mean()), 3))
                key = "max_err_8bit"
                val = err8
            else:
                val = float(np.abs(got - ref).max())
                err = f"{val:.2e} (linear)"
                key = "max_abs_err"
            nbytes = sum(f.stat().st_size for f in dst.rglob("*") if f.is_file()) if dst.is_dir() else dst.stat().st_size
            described = all(seen[k] == info[k] for k in ("views", "lights", "height", "width"))
            rows.append([label, f"{nbytes / 1024:.1f} KiB", f"{info['views']}×{info['lights']}",
                         f"{info['height']}×{info['width']}", "yes" if described else "NO",
                         "yes" if dirs_ok else "NO", err, f"{secs:.2f}"])
            slug = label.split(",")[0].split()[0].lower() + "_" + kw.get("encoding", kw.get("layout", "jpeg"))
            section.figure(f"{slug}_{key}", val)
            section.figure(f"{slug}_directions_match", bool(dirs_ok))
            section.figure(f"{slug}_described_before_import", bool(described))
            imported[label] = back
        section.table(rows, ["format", "size on disk", "views×lights", "image", "info before import agrees",
                             "directions match",
                             "max error vs source", "seconds (export+import)"])
        # a UTIA export of the imported UTIA folder is identical to it
        again = out / "utia-png-again"
        export_dataset(imported[runs[0][0]], "utia", again, encoding="png", overwrite=True)
        first = sorted(p for p in (out / "utia-png").rglob("*.png"))
        same = all(p.read_bytes() == (again / p.relative_to(out / "utia-png")).read_bytes() for p in first)
        section.figure("utia_reexport_byte_identical", bool(same))
        section.text(f"Re-exporting the imported UTIA PNG dataset gives {len(first)} files that are "
                     f"{'byte-identical' if same else 'NOT identical'} to the first export.")

        # browse: one image with its angles, and one pixel's ABRDF (thesis fig. 2.4)
        v, l = views[len(views) // 2], lights[len(lights) // 2]
        img = src.read_image(v, l)
        stops = auto_exposure(img)
        tv, pv = src.views.angles_deg[v]
        tl, pl = src.lights.angles_deg[l]
        big = np.repeat(np.repeat(img, max(1, 192 // src.height), 0), max(1, 192 // src.width), 1)
        section.image("browsed-image", to_display(big, stops),
                      f"image [view {direction_label(v, tv, pv)}, light {direction_label(l, tl, pl)}]")
        y, x = src.height // 2, src.width // 2
        cell = max(2, 240 // max(src.n_views, src.n_lights))
        ab = abrdf_image(src, y, x, cell=cell)
        section.image("abrdf", to_display(ab, auto_exposure(ab)),
                      f"ABRDF of pixel (y={y}, x={x}): views across ({src.n_views}), lights down ({src.n_lights}), "
                      "rings of increasing θ (thesis fig. 2.4)")
        section.figure("abrdf_shape", list(ab.shape[:2]))
