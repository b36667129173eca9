"""Demo stage: a real-measurement path, end to end, on the demo material (issue 20).

The head-on view of the demo dataset is exported as a DiLiGenT folder (16-bit linear PNGs, light
directions, random light intensities multiplied in, ground-truth normals), its mask replaced by a disc
(as a photographed object would have), and imported back with ``btfstudio import photometric``: the
light vectors are kept exactly, the intensities divided out, the mask and the true normals stored.
The range map of the imported set (masked photometric stereo and masked Poisson integration) is
compared with the range map of the original dataset under the same mask: the errors inside the mask
agree, and nothing outside it is solved.
"""
from __future__ import annotations

TITLE = "Real measurements in: a photometric-stereo set (DiLiGenT layout) with a mask"
REQUIRES = ("dataset",)


def run(ctx, section):
    import numpy as np

    from ..core import rangemap as R
    from ..core.formats.photometric import describe_photometric, export_diligent, import_photometric
    from ..core.store import open_dataset
    from ..core.truth import attach_truth

    src = ctx.state["dataset"]
    work = ctx.work / "photometric"
    work.mkdir(parents=True, exist_ok=True)
    folder = work / "diligent"
    exp = export_diligent(src, folder, view=0, intensities="random", seed=ctx.seed, overwrite=True)
    with open_dataset(src) as ds:
        H, W = ds.height, ds.width
        truth = ds.load_derived("ground_truth") if ds.has_derived("ground_truth") else None
        height = truth.array("height") if truth is not None and "height" in truth.array_names else None
    yy, xx = np.mgrid[0:H, 0:W]
    r = 0.42 * min(H, W)
    mask = (xx - (W - 1) / 2) ** 2 + (yy - (H - 1) / 2) ** 2 < r * r
    import cv2
    cv2.imwrite(str(folder / "mask.png"), mask.astype(np.uint8) * 255)
    desc = describe_photometric(folder)
    back = work / "imported.btfd"
    imp = import_photometric(folder, back, overwrite=True)
    if height is not None:   # DiLiGenT has no depth file: attach the true heights (sample widths -> pixels)
        np.save(work / "height.npy", height)
        attach_truth(back, depth=work / "height.npy", depth_scale=float(W))
    orig = R.range_map_from_dataset(src, view=(0.0, 0.0), mask=mask, save=False)
    res = R.range_map_from_dataset(back, save=False)
    section.text(f"Exported view 0 of the demo dataset as a DiLiGenT folder ({len(exp.get('files', [])) or desc.get('lights')} "
                 f"images, random light intensities in [0.5, 1.5] multiplied in), replaced its mask by a disc of "
                 f"{int(mask.sum())} of {H * W} pixels, and imported it back: layout {imp.get('layout')}, "
                 f"intensities divided out: {imp.get('intensities_divided')}, mask pixels {imp.get('mask_pixels')}, "
                 f"ground truth stored: {bool(imp.get('ground_truth'))}. Both range maps are solved and "
                 f"integrated inside the mask only; errors are inside the mask.")
    rows = []
    for label, rr in (("original dataset, same mask", orig), ("imported DiLiGenT set", res)):
        e = rr.errors.get("normal_error_deg", {})
        rows.append([label, f"{e.get('mean', float('nan')):.3f}", f"{e.get('median', float('nan')):.3f}",
                     str(e.get("pixels", "")), f"{rr.errors.get('height_rmse_relative', float('nan')):.4f}"])
    section.table(rows, header=["range map of", "mean normal error (°)", "median (°)", "pixels compared",
                                "height RMSE / true std"])
    section.image("imported normals", R.normal_rgb(np.nan_to_num(res.normals)),
                  caption="normals of the imported set (black outside the mask)", srgb=False)
    e0, e1 = orig.errors.get("normal_error_deg", {}), res.errors.get("normal_error_deg", {})
    section.figure("photometric_set_mask_pixels", int(mask.sum()))
    section.figure("photometric_set_solved_outside_mask", int(np.isfinite(res.height[~mask]).sum()))
    if e0 and e1:
        section.figure("normal_error_mean_deg_original", round(float(e0["mean"]), 4))
        section.figure("normal_error_mean_deg_imported", round(float(e1["mean"]), 4))
    ctx.state["photometric_set"] = str(back)
