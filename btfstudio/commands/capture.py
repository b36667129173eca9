"""``btfstudio capture``: run a measurement plan on the (simulated) rig into a resumable session folder."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from ..core.errors import InputError
from . import _options as O


def register(sub):
    p = sub.add_parser("capture", help="capture a BTF measurement plan on the rig (or its simulator)",
                       description="Capture a plan into SESSION (session.json, journal.jsonl, frames/*.dng). "
                       "A capture killed at any moment continues with --resume SESSION, losing no frame and "
                       "taking none twice. Exit status: 0 done, 3 paused (device fault or operator), 4 aborted.")
    p.add_argument("--sim", action="store_true", help="use the built-in simulated rig (default when no --urls)")
    p.add_argument("--rig", default="bonn", help="rig TOML file or built-in name (bonn, curet, yale); its "
                   "[devices] table gives the device URLs for a real rig")
    p.add_argument("--urls", help="JSON object or file {device: url} (e.g. printed by `btfstudio rig-sim`)")
    p.add_argument("--plan", default="sparse", help="bonn81, medium, sparse, rings:θ/n,..., VIEWS:LIGHTS, or a "
                   "CSV/JSON file of (θl, φl, θv, φv) rows (default sparse)")
    p.add_argument("--subset", type=int, help="keep this many pairs of the plan, drawn with --seed")
    p.add_argument("--order", default="optimize", choices=["optimize", "nn", "given"],
                   help="frame order: minimise motion time (nearest neighbour + 2-opt), nn only, or as listed")
    p.add_argument("--order-time", type=float, default=3.0, help="seconds allowed for the 2-opt ordering")
    p.add_argument("--out", help="session folder to create (or to resume with --resume)")
    p.add_argument("--resume", nargs="?", const=True, default=False, metavar="SESSION",
                   help="continue an interrupted session (SESSION or --out)")
    p.add_argument("--material", default="leather", help="virtual material preset of the simulated sample")
    p.add_argument("--size", type=int, default=64, help="texture size of the simulated material")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frame", default="480x360", help="simulated raw frame size WxH (even)")
    p.add_argument("--time-scale", type=float, default=None,
                   help="simulated durations x this factor (default 0.01 with the simulator, 1 with devices)")
    p.add_argument("--faults", help="simulator fault spec, e.g. drop=0.05,garble=0.05,stall@robot=0.02")
    p.add_argument("--mount-error", default="0,0,0", metavar="DX,DY,DEG",
                   help="simulated holder mounted off by DX, DY mm and turned DEG° (in the truth only)")
    p.add_argument("--renderer", help=O.HIDDEN, default=None)
    p.add_argument("--exposure", type=float, help="exposure time in seconds (default: the rig's [timing])")
    p.add_argument("--max-retries", type=int, default=3, help="recovery attempts per frame before pausing")
    p.add_argument("--timeout", type=float, help="seconds to wait for each device reply")
    O.add_quiet(p)
    O.add_json(p)
    p.set_defaults(func=run)


def _urls(arg):
    if not arg:
        return None
    p = Path(arg)
    text = p.read_text() if p.is_file() else arg
    try:
        d = json.loads(text.strip().splitlines()[-1] if p.is_file() else text)
    except ValueError:
        raise InputError("--urls", "a JSON object {device: url} or a file holding one", repr(arg[:80])) from None
    return d.get("urls", d)


def run(args):
    from ..hardware.capture import run_capture
    resume = bool(args.resume)
    out = args.resume if isinstance(args.resume, str) else args.out
    if not out:
        raise InputError("capture", "--out SESSION (or --resume SESSION)", "no session folder")
    try:
        w, h = (int(x) for x in args.frame.lower().split("x"))
    except ValueError:
        raise InputError("--frame", "WxH such as 480x360", repr(args.frame)) from None
    try:
        mount = tuple(float(x) for x in args.mount_error.split(","))
        assert len(mount) == 3
    except (ValueError, AssertionError):
        raise InputError("--mount-error", "DX,DY,DEG such as 1.5,-0.8,0.4", repr(args.mount_error)) from None
    urls = _urls(args.urls)
    sim = args.sim or urls is None
    if not args.sim and urls is None:
        from ..hardware.kinematics import load_rig
        rig = load_rig(args.rig)
        if rig.device_urls:
            urls, sim = rig.device_urls, False
    prog = O.progress_for(args, "capture")

    def on_event(rec):
        if rec.get("event") in ("fault", "pause", "abort") and not args.json:
            print(f"\ncapture: {rec['event']}: {rec.get('error') or rec.get('reason', '')}", file=sys.stderr)
    res = run_capture(out, plan=args.plan, rig=args.rig, sim=sim, resume=resume, urls=urls, material=args.material,
                      size=args.size, seed=args.seed, frame=(w, h),
                      time_scale=args.time_scale if args.time_scale is not None else (0.01 if sim else 1.0), faults=args.faults,
                      renderer=args.renderer, mount_error=mount, exposure_s=args.exposure, order=args.order,
                      order_time_s=args.order_time, subset=args.subset, max_retries=args.max_retries,
                      timeout=args.timeout, progress=prog, on_event=on_event)
    if not args.json:
        print(f"capture {res['state']}: {res['captured']}/{res['planned']} frames in {res['seconds']:.1f} s "
              f"(planned duration on the real rig {res['planned_duration_h']:.2f} h)"
              + (f"; {res['reason']}" if res["reason"] else ""), file=sys.stderr)
        if res["state"] != "done":
            print(f"resume with: btfstudio capture --resume {out}", file=sys.stderr)
    return res, {"done": 0, "paused": 3, "aborted": 4}[res["state"]]
