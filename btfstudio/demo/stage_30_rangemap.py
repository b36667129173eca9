"""Demo stage: range map of the head-on view of the demo dataset (issue 6, thesis 5.2.3 and 7.2).

Robust photometric stereo on all lights of the head-on view, DCT Poisson integration, stored in the
dataset as the derived products ``normal_map``, ``albedo`` and ``range_map``; the report shows the
maps, a 3-D rendering of the range map, the normal error against the material's ground truth, and
the three integration methods compared. ``ctx.state['rangemap']`` gets the height array (sample widths).
"""
from __future__ import annotations

TITLE = "Range map: photometric stereo and normal integration"
REQUIRES = ("dataset",)


def run(ctx, section):
    import time

    import numpy as np

    from ..core import rangemap as R
    from ..core.rangemap.photometric import angular_error_deg
    from ..core.store import open_dataset

    t0 = time.perf_counter()
    res_ls = R.range_map_from_dataset(ctx.state["dataset"], view=(0.0, 0.0), method="dct", robust=False,
                                      save=False)
    res = R.range_map_from_dataset(ctx.state["dataset"], view=(0.0, 0.0), method="dct", robust=True)
    dt = time.perf_counter() - t0
    ctx.state["rangemap"] = res.height
    ctx.state["normal_map"] = res.normals
    with open_dataset(ctx.state["dataset"]) as ds:
        truth = R.load_ground_truth(ds)
        spacing, units = R.height_spacing(ds)
        n_views, n_lights = ds.n_views, len(res.light_indices)
    section.text(f"View θ={res.view_deg[0]:g}°, φ={res.view_deg[1]:g}° with its {n_lights} lights: robust "
                 f"photometric stereo (per-pixel rejection of shadowed and specular readings, Tukey "
                 f"reweighting), then DCT Poisson integration (Neumann boundary). Heights in {units}. "
                 f"Saved as derived products {res.saved}. Errors are over all pixels, cast shadows included.")
    section.image("normal map", R.normal_rgb(res.normals), caption="estimated normals, RGB = (n+1)/2", srgb=False)
    section.image("albedo", res.albedo, caption="estimated albedo (linear, shown in sRGB)")
    section.image("range map", R.height_gray(res.height), caption="estimated range map (normalised)")
    section.image("range map 3d", R.relief_3d(res.height, spacing=spacing),
                  caption="range map rendered as a 3-D surface (3× relief, view θ=55°)")
    section.figure("n_lights", n_lights)
    section.figure("seconds", round(dt, 3))
    section.figure("valid_fraction", round(float(np.mean(res.valid)), 4))
    if truth is not None:
        e = angular_error_deg(res.normals, truth["normals"])
        e_ls = angular_error_deg(res_ls.normals, truth["normals"])
        section.image("normal error", R.error_rgb(e, vmax=10.0),
                      caption="angular error vs ground truth, 0° black … 10° white")
        section.image("true range map", R.height_gray(truth["height"]), caption="ground-truth height (normalised)")
        section.figure("mean_angular_error_deg_robust", round(float(np.mean(e)), 3))
        section.figure("mean_angular_error_deg_ls", round(float(np.mean(e_ls)), 3))
        cm = R.compare_methods(res.normals, spacing=spacing, true_height=truth["height"])
        cm_c = R.compare_methods(res.normals, methods=("fc",), spacing=spacing, true_height=truth["height"],
                                 fc_kernel="central")
        sd = float(np.std(truth["height"]))
        rows = [[m, f"{v['rmse'] / sd:.3f}", f"{v['seconds'] * 1000:.1f}"] for m, v in cm.items()]
        rows.append(["fc (central-difference kernel)", f"{cm_c['fc']['rmse'] / sd:.3f}",
                     f"{cm_c['fc']['seconds'] * 1000:.1f}"])
        section.table(rows, header=["integration", "height RMSE / true std", "ms"])
        for m, v in cm.items():
            section.figure(f"height_rmse_relative_{m}", round(v["rmse"] / sd, 4))
    if res.warnings:
        section.text("Numerical warnings: " + "; ".join(res.warnings))
