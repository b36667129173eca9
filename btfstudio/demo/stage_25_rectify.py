"""Demo stage: rectify the simulated capture session into a BTF dataset (thesis sec. 3.3, sub-pixel)."""
from __future__ import annotations

TITLE = "Rectification of the raw capture (markers / Hough lines, homography, area-correct warp)"
REQUIRES = ("session",)


def run(ctx, section):
    import numpy as np

    from ..core.rectify.holder import HolderSpec
    from ..core.rectify.frame import RectifyParams, apply_h, draw_detection, sample_to_output
    from ..core.rectify.batch import rectify_session, session_records
    from ..core.rectify.session import open_session_or_folder

    session = open_session_or_folder(ctx.state["session"])
    out = ctx.work / "rectified.btfd"
    size = int(ctx.size)
    params = RectifyParams(size=size)
    res = rectify_session(session, out, params=params, keep_images=2, colour="wb")
    st = res["stats"]
    section.text(f"{res['frames']} raw frames of the session were decoded (linear camera RGB with the as-shot "
                 f"white balance, black/white levels, no gamma, divided by the exposure time), the holder found ({', '.join(f'{k}: {v}' for k, v in st['methods'].items())}"
                 f"), the homography fitted with RANSAC and every frame warped to {size}² with area-correct "
                 f"anti-aliasing: {res['written']} images written into {out.name}, {len(res['flagged'])} frames "
                 f"flagged and kept out.")
    # registration error against the simulator's ground truth (the truth is used only here, to score)
    spec = HolderSpec()
    R = sample_to_output(spec, size)
    g = np.linspace(-spec.sample_mm / 2, spec.sample_mm / 2, 11)
    X, Y = np.meshgrid(g, g)
    grid = np.c_[X.ravel(), Y.ravel()]
    import json
    state = json.loads((out / "rectify_state.json").read_text())
    recs = session_records(session)[1]
    errs, rows = [], []
    for r in recs:
        e = state["frames"].get(str(r.get("index")))
        truth = (r.get("truth") or {})
        Ht = truth.get("homography_mm_to_px", truth.get("homography"))
        if e is None or e.get("H") is None or Ht is None:
            continue
        err = np.linalg.norm(apply_h(R @ np.linalg.inv(np.array(e["H"])), apply_h(np.array(Ht), grid))
                             - apply_h(R, grid), axis=1)
        errs.append(float(np.sqrt(np.mean(err ** 2))))
        if len(rows) < 12:
            rows.append([r["index"], f"{r['theta_v']:.0f}°/{r['phi_v']:.0f}°", e["method"],
                         e["stats"].get("markers_found"), f"{e['stats'].get('residual_rmse_px', float('nan')):.3f}",
                         f"{e['stats'].get('registration_estimate_px', float('nan')):.4f}", f"{errs[-1]:.4f}"])
    if errs:
        section.figure("registration_rmse_px (vs truth)", float(np.sqrt(np.mean(np.square(errs)))))
        section.figure("registration_max_px (vs truth)", float(np.max(errs)))
    if st["residual_rmse_px"]:
        section.figure("residual_rmse_px (mean)", st["residual_rmse_px"]["mean"])
    section.figure("frames_written", res["written"])
    section.figure("frames_flagged", len(res["flagged"]))
    if rows:
        section.table(rows, ["frame", "θv/φv", "method", "markers", "residual RMSE raw px",
                             "predicted registration px", "registration vs truth px"])
    for p in res.get("previews", {}).get("ok", [])[:2]:
        e = p["entry"]
        section.image(f"raw-{e['index']}", draw_detection(p["raw"], p["detection"], spec, max_side=640),
                      f"raw frame {e['index']} (view {e['view']}, light {e['light']}) with the detected holder",
                      srgb=False)
        img = p["rectified"]
        section.image(f"rectified-{e['index']}", img / max(1e-6, float(np.percentile(img, 99.5))),
                      f"rectified {size}² (sample frame: +x right, +y up)")
    if res["flagged"]:
        section.table([[f.get("index"), f.get("file"), ", ".join(f.get("flags") or [])] for f in res["flagged"][:20]],
                      ["frame", "file", "flags"])
    else:
        section.text("No frame was flagged (markers missing, blur, saturation or residual).")
    ctx.state["rectified"] = str(out)
