"""``btfstudio bench capture``: planned duration of a full capture (against the view-by-view order and the
thesis' 14 h at Bonn), and the simulated rig's capture throughput.

Figures:

* ``bonn81_planned_h`` — bonn81 x bonn81 (6561 frames) on the Bonn-like rig with the motion-minimising order
  and moves overlapping the camera readout; ``bonn81_naive_order_h`` the same plan view by view;
  ``bonn81_sequential_naive_h`` view by view with nothing overlapped (the baseline engine, same run);
  ``thesis_bonn_h`` = 14.
* ``motion_h_optimised`` / ``motion_h_naive`` and the saving.
* ``sim_frames_per_s`` — a sparse subset captured end to end on the simulator (sockets, rendering, DNG,
  journal) at ``--time-scale``, with ``--frame`` raw frames.
* ``speedup`` — ``bonn81_sequential_naive_h`` over ``bonn81_planned_h`` (the baseline engine over ours).
"""
from __future__ import annotations

import tempfile
import time

STAGE = "capture"
HELP = "planned bonn81 capture duration vs view-by-view order and the thesis; simulated capture throughput"


def add_arguments(p):
    p.add_argument("--plan", default="bonn81", help="plan whose duration is planned (default bonn81)")
    p.add_argument("--order-time", type=float, default=10.0, help="seconds for the 2-opt ordering")
    p.add_argument("--frames", type=int, default=30, help="frames of the simulated throughput run")
    p.add_argument("--frame", default="480x360", help="raw frame size of the throughput run")
    p.add_argument("--time-scale", type=float, default=0.001)


def run(args):
    from ..hardware.capture import run_capture
    from ..hardware.kinematics import load_rig
    from ..hardware.plans import make_plan, route_time
    rig = load_rig("bonn")
    t0 = time.perf_counter()
    best = make_plan(rig, args.plan, order="optimize", time_limit_s=args.order_time)
    t_plan = time.perf_counter() - t0
    naive = make_plan(rig, args.plan, order="given")
    db, dn = best.duration(rig), naive.duration(rig)
    home = rig.position_vector(rig.home_positions())
    w, h = (int(x) for x in args.frame.lower().split("x"))
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = run_capture(f"{d}/s", plan="sparse", subset=args.frames, frame=(w, h), time_scale=args.time_scale,
                          order="nn")
        secs = time.perf_counter() - t0
    from ._common import speedup
    seq_h = (dn["sequential_s"] + dn["warmup_s"]) / 3600
    return {
        "baseline": "the same plan view by view with nothing overlapped (bonn81_sequential_naive_h)",
        "speedup": speedup(seq_h, db["total_h"]),
        "plan": args.plan, "frames": len(best),
        "bonn81_planned_h": round(db["total_h"], 3),
        "bonn81_naive_order_h": round(dn["total_h"], 3),
        "bonn81_sequential_naive_h": round((dn["sequential_s"] + dn["warmup_s"]) / 3600, 3),
        "thesis_bonn_h": 14.0,
        "motion_h_optimised": round(route_time(rig, best.positions, home) / 3600, 3),
        "motion_h_naive": round(route_time(rig, naive.positions, home) / 3600, 3),
        "motion_saving": round(1 - route_time(rig, best.positions, home) / route_time(rig, naive.positions, home), 3),
        "per_frame_s": db["per_frame_s"], "planning_s": round(t_plan, 2),
        "sim_frames": res["captured"], "sim_seconds": round(secs, 2),
        "sim_frames_per_s": round(res["captured"] / secs, 2), "sim_frame": [w, h], "sim_time_scale": args.time_scale,
    }
