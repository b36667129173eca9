"""Demo stage: the built-in virtual material, rendered with a sparse plan (issue 3).

Makes the leather preset at ``ctx.size`` (32 with ``ctx.quick``), renders it for the sparse ×
sparse plan (15 × 15 images; 7 × 7 with ``ctx.quick``) into ``ctx.work/material.btfd`` with its
ground truth, and puts the dataset path, the :class:`Material` and the preset name into
``ctx.state`` for the later stages. The report shows a contact sheet and the ground-truth maps.
"""
from __future__ import annotations

TITLE = "Virtual material: procedural sample, ground-truth BTF render"
REQUIRES = ()

PRESET = "leather"


def run(ctx, section):
    import time

    import numpy as np

    from ..core.geometry import sampling, sparse
    from ..core.materials import contact_sheet, make_material, simulate_dataset

    size = 32 if ctx.quick else int(ctx.size)
    plan = sampling("rings:0/1,30/3,60/3") if ctx.quick else sparse()
    t0 = time.perf_counter()
    mat = make_material(PRESET, size, seed=ctx.seed)
    t_mat = time.perf_counter() - t0
    out = ctx.work / "material.btfd"
    t0 = time.perf_counter()
    ds = simulate_dataset(mat, size, plan, plan, out, seed=ctx.seed, overwrite=True)
    t_sim = time.perf_counter() - t0
    n = int(ds.written.sum())
    ctx.state["dataset"] = str(out)
    ctx.state["material"] = mat
    ctx.state["preset"] = PRESET
    section.text(f"Preset {PRESET!r} ({mat.description}), seed {ctx.seed}, {size}×{size} px; "
                 f"{ds.n_views} views × {ds.n_lights} lights = {n} images rendered with masking/parallax, "
                 f"cast shadows and inter-reflection, stored with the ground truth as the derived product "
                 f"'ground_truth'. Images are linear reflectance factors (white Lambertian lit head-on = 1).")
    sheet_mat = mat if size >= 96 else make_material(PRESET, 96 if ctx.quick else 128, seed=ctx.seed)
    section.image("contact sheet", contact_sheet(sheet_mat),
                  caption="(θv/φv, θl/φl) pairs: head-on, oblique and grazing light, grazing views "
                          f"(shown at {sheet_mat.size}² for legibility)")
    h = mat.height
    hn = (h - h.min()) / max(float(np.ptp(h)), 1e-12)
    nrm = mat.normals * 0.5 + 0.5
    p = mat.params
    tiles = [np.repeat(hn[..., None], 3, 2), nrm, mat.albedo / max(float(mat.albedo.max()), 1e-6),
             np.repeat((p["specular"] / max(float(p["specular"].max()), 1e-6))[..., None], 3, 2),
             np.repeat((p["roughness_x"] / max(float(p["roughness_x"].max()), 1e-6))[..., None], 3, 2)]
    zoom = max(1, 128 // size)
    tiles = [np.kron(t, np.ones((zoom, zoom, 1))) for t in tiles]
    gap = np.ones((size * zoom, 2, 3))
    strip = np.concatenate(sum(([t, gap] for t in tiles), [])[:-1], axis=1)
    section.image("ground truth", np.round(np.clip(strip, 0, 1) * 255).astype(np.uint8),
                  caption="ground truth: height, normals, albedo, specular albedo, roughness (each normalised)")
    # ABRDFs of two pixels (thesis fig. 2.5): views down, lights across; a grain top and a crease
    iy, ix = np.unravel_index(np.argmax(h), h.shape)
    jy, jx = np.unravel_index(np.argmin(h), h.shape)
    a1, a2 = ds.read_abrdf(int(iy), int(ix)), ds.read_abrdf(int(jy), int(jx))
    scale = max(1, 240 // max(a1.shape[:2]))
    up = [np.kron(a, np.ones((scale, scale, 1))) for a in (a1, a2)]
    sep = np.ones((up[0].shape[0], 4, 3))
    section.image("abrdf", np.concatenate([up[0], sep, up[1]], axis=1),
                  caption=f"ABRDF (rows: {ds.n_views} views, columns: {ds.n_lights} lights) of the highest "
                          f"pixel {int(iy), int(ix)} and the lowest {int(jy), int(jx)}: shadowing and "
                          f"masking make them differ and break reciprocity (thesis fig. 2.5)")
    # thesis fig. 2.6: at a grazing view a rectified pixel shows another surface point, some hidden
    from ..core.materials import prepare_view
    vc = prepare_view(mat, 75.0, 0.0)
    cols = np.arange(size)[None, :]
    shift = np.abs(vc.cc - cols)
    seen = np.zeros(mat.shape, bool)
    seen[np.round(vc.rr).astype(int) % size, np.round(vc.cc).astype(int) % size] = True
    section.figure("parallax_px_mean_at_75deg", round(float(shift.mean()), 3))
    section.figure("surface_hidden_fraction_at_75deg", round(1.0 - float(seen.mean()), 3))
    section.figure("preset", PRESET)
    section.figure("size", size)
    section.figure("images", n)
    section.figure("seconds_material", round(t_mat, 3))
    section.figure("seconds_render", round(t_sim, 3))
    section.figure("images_per_s", round(n / t_sim, 1) if t_sim > 0 else None)
    section.figure("height_range_sample_widths", [round(float(h.min()), 5), round(float(h.max()), 5)])
