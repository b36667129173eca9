"""Demo stage: a sparse capture on the simulated gonioreflectometer (issue 4).

Runs the Bonn-like rig simulator (devices on loopback sockets, the built-in material on the marker holder)
and the capture engine for a few view x light directions into ``ctx.work/capture``, then sets
``ctx.state['session']`` for the rectification stage. The report gives planned and captured frames, the
time taken, the planned duration of the same plan and of bonn81 x bonn81 on the real rig, and a raw frame.
"""
from __future__ import annotations

TITLE = "Capture on the simulated gonioreflectometer (drivers, kinematics, resumable engine)"
REQUIRES = ()


def run(ctx, section):
    import shutil
    import time

    import numpy as np

    from ..core.rectify.raw import read_raw
    from ..hardware.capture import open_session, run_capture
    from ..hardware.kinematics import load_rig
    from ..hardware.plans import make_plan

    plan = "rings:0/1,45/3" if ctx.quick else "rings:0/1,30/3,60/3"
    frame = (320, 240) if ctx.quick else (384, 288)
    out = ctx.work / "capture"
    if out.exists():
        shutil.rmtree(out)
    preset = ctx.state.get("preset", "leather")
    size = 32 if ctx.quick else int(ctx.size)
    t0 = time.perf_counter()
    res = run_capture(out, plan=plan, rig="bonn", material=preset, size=size, seed=ctx.seed, frame=frame,
                      time_scale=0.002, order="optimize", order_time_s=0.5)
    secs = time.perf_counter() - t0
    ctx.state["session"] = str(out)
    s = open_session(out)
    rig = load_rig("bonn")
    d = s.meta["planned_duration"]
    section.text(f"Bonn-like rig (fixed lamp, camera on a rail, 3-axis sample robot), simulated devices on "
                 f"loopback sockets at time scale 0.002, material {preset!r} at {size}², raw frames "
                 f"{frame[0]}×{frame[1]} RGGB 12-bit DNG. Plan {plan} × itself, ordered to minimise motion "
                 f"time: {res['captured']}/{res['planned']} frames captured in {secs:.1f} s "
                 f"({res['state']}); on the real rig this plan takes {d['total_s'] / 60:.1f} min.")
    section.figure("planned", res["planned"])
    section.figure("captured", res["captured"])
    section.figure("duplicates", res["duplicates"])
    section.figure("capture_seconds", round(secs, 2))
    section.figure("planned_duration_min (real rig)", round(d["total_s"] / 60, 2))
    o = s.plan.ordering
    section.figure("motion_s optimised / naive order", f"{o['motion_s']:.0f} / {o['naive_motion_s']:.0f}")
    if not ctx.quick:
        b = make_plan(rig, "bonn81", order="nn")
        bd = b.duration(rig)
        section.figure("bonn81x81 planned duration h (real rig)", round(bd["total_h"], 2))
        section.text(f"bonn81 × bonn81 (6561 frames) on the same rig: {bd['total_h']:.1f} h planned "
                     f"({bd['motion_s'] / 3600:.1f} h motion in nearest-neighbour order against "
                     f"{b.ordering['naive_motion_s'] / 3600:.1f} h view by view, plus {bd['frames_s'] / 3600:.1f} h "
                     "of exposure and camera readout); the thesis reports about 14 h at Bonn (sec. 3.3).")
    recs = list(s.frames())
    rows = []
    for r in recs[:: max(1, len(recs) // 6)][:6]:
        rows.append([r["index"], f"{r['theta_l']:.0f}/{r['phi_l']:.0f}", f"{r['theta_v']:.0f}/{r['phi_v']:.0f}",
                     ", ".join(f"{k}={v:.2f}" for k, v in r["reported"]["robot"].items()),
                     f"{r['reported']['rail']['angle']:.2f}", f"{r['t_done'] - r['t_start']:.3f}"])
    section.table(rows, ["frame", "θl/φl", "θv/φv", "robot (reported °)", "rail °", "s"])
    # a raw frame, demosaiced (linear camera RGB with the as-shot white balance)
    pick = max(recs, key=lambda r: r["theta_v"])
    fr = read_raw(out / pick["file"], colour="wb")
    img = fr.image / max(1e-6, float(np.percentile(fr.image, 99.5)))
    section.image("raw frame", np.clip(img, 0, 1), caption=f"raw frame {pick['index']} (θl={pick['theta_l']:.0f}°, "
                  f"φl={pick['phi_l']:.0f}°, θv={pick['theta_v']:.0f}°, φv={pick['phi_v']:.0f}°), demosaiced")
