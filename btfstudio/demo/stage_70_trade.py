"""Demo stage: the speed/accuracy trade, measured on the demo dataset (issue "The speed/accuracy trade").

Two stages' grids run on the demo dataset itself (the quick photometric grid, a short reflectance grid; the
numerical extremes with the photometric grid, and with the reflectance grid too outside ``--quick``) (:func:`btfstudio.core.trade.sweep.sweep`,
stored in it as ``trade-photometric`` and ``trade-reflectance``): photometric stereo and integration settings
against the material's true normals, and every reflectance codec (LM, PLM, PLM-C, per-view PCA, whole-BTF
CIELab PCA, per-view VQ, the tiled original) on the bytes–MAE axes. The report plots every point with its
non-dominated front and knee, lists the fronts, the extremes' outcome, and the ``--quality`` presets the full
bench measured (``btfstudio/resources/trade/presets.json``) with the commit that measured them.
"""
from __future__ import annotations

TITLE = "Trade: speed, size and accuracy of every setting, measured (fronts and presets)"
REQUIRES = ("dataset",)

#: the demo's reflectance grid (a few points of each codec, so that the stage stays short)
DEMO_REFLECTANCE = [
    {"codec": "lm", "start_mode": "peak+median", "max_iter": 40},
    {"codec": "plm", "refine": 0, "mapping": "histogram"},
    {"codec": "plm", "refine": 1, "refine_domain": "encoded-l1"},
    {"codec": "plmc", "clusters": 32, "index_mode": "rgb", "refine": 0},
    {"codec": "plmc", "clusters": 128, "index_mode": "rgb", "refine": 0},
    {"codec": "pca", "k": 1}, {"codec": "pca", "k": 3},
    {"codec": "labpca", "components": [1, 1, 1]}, {"codec": "labpca", "components": [4, 1, 1]},
    {"codec": "vq", "clusters": 8}, {"codec": "vq", "clusters": 32},
    {"codec": "tile", "tile": 8},
]


def run(ctx, section):
    from ..core.store import open_dataset
    from ..core.trade import fronts as FR
    from ..core.trade.plot import front_plot
    from ..core.trade.presets import load_presets
    from ..core.trade.sweep import get_stage, sweep

    figures = {}
    with open_dataset(ctx.state["dataset"], "a") as ds:
        preset = ds.material or "demo"
        for name, x, err in (("photometric", "wall_s", "normal_error_deg"), ("reflectance", "bytes", "mae")):
            stage = get_stage(name)
            r = sweep(ds, stage, preset, quick=True, seed=ctx.seed,
                      settings=DEMO_REFLECTANCE if name == "reflectance" else None,
                      extremes=name == "photometric" or not ctx.quick)
            pts = r["points"]
            data = [p for p in pts if p["input"] == "data"]
            front = FR.pareto_front(data, x, err)
            ext = FR.extremes_summary(pts)
            section.text(f"{stage.title}: {len(data)} settings measured on the demo dataset ({r['measured']} points "
                         f"measured now, {r['reused']} reused from its stored sweep), plus {ext['points']} runs on the "
                         f"numerical extremes: {ext['finite']} finite, {ext['flagged']} flagged, {ext['failed']} "
                         f"failed, {ext['silent_nonfinite']} silent NaN/inf.")
            section.image(f"{name}-front", front_plot(data, x, err, title=f"{name}: {x} vs {err}",
                                                      xlabel="wall time (s)" if x == "wall_s" else "stored bytes",
                                                      ylabel=err),
                          f"{name}: every setting (colour = group), the front in red, its knee ringed")
            section.table([[p["label"], f"{p[x]:.4g}", f"{p[err]:.4g}", p["status"]] for p in front],
                          ["on the front", x, err, "status"])
            figures[f"{name}_settings"] = len(data)
            figures[f"{name}_front_points"] = len(front)
            figures[f"{name}_extremes_failed"] = ext["failed"]
            figures[f"{name}_silent_nonfinite"] = ext["silent_nonfinite"] + ext["data_silent_nonfinite"]
    presets = load_presets()
    rows = []
    for target, t in presets.get("targets", {}).items():
        for q in ("fast", "balanced", "best"):
            e = t.get("qualities", {}).get(q)
            if e:
                rows.append([target, q, e["label"], f"{e['wall_s']:.3g}", f"{e.get(t['error'], float('nan')):.4g}",
                             t.get("commit") or "?"])
    if rows:
        section.text("The --quality presets of the command line and the panels: points of the fronts measured by the "
                     "full bench (btfstudio bench trade --write-presets), means over its presets.")
        section.table(rows, ["target", "quality", "setting", "wall s", "error", "commit"])
    else:
        section.text("No measured --quality presets in this installation (btfstudio bench trade --write-presets).")
    figures["quality_presets"] = len(rows)
    for k, v in figures.items():
        section.figure(k, v)
