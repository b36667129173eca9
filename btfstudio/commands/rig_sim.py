"""``btfstudio rig-sim``: run the simulated rig's devices in this process and print their URLs."""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time


def register(sub):
    p = sub.add_parser("rig-sim", help="run the simulated gonioreflectometer devices on loopback sockets",
                       description="Serve every device of a rig (sample robot, camera rail or lamp arm, lamp, "
                       "camera) on socket://127.0.0.1:PORT (or ptys) until interrupted. The first stdout line "
                       "is one JSON object with the URLs ({'urls': {device: url}, ...}).")
    p.add_argument("--rig", default="bonn", help="built-in rig (bonn, curet, yale) or TOML file")
    p.add_argument("--material", default="leather", help="virtual material preset of the sample")
    p.add_argument("--size", type=int, default=64, help="texture size of the material")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frame", default="480x360", help="raw frame size WxH")
    p.add_argument("--time-scale", type=float, default=1.0, help="physical durations x this factor")
    p.add_argument("--faults", help="fault spec, e.g. drop=0.05,garble=0.05,disconnect@robot=#20/1.0")
    p.add_argument("--mount-error", default="0,0,0", metavar="DX,DY,DEG",
                   help="holder mounted off by DX, DY mm and turned DEG° (the truth includes it; default exact)")
    p.add_argument("--pty", action="store_true", help="serve on pseudo-terminals instead of sockets")
    p.add_argument("--port-base", type=int, default=0, help="first TCP port (default: any free ports)")
    p.add_argument("--renderer", default=None, help=argparse.SUPPRESS)
    p.add_argument("--watch-stdin", action="store_true", help="exit when stdin closes (for a parent process)")
    p.add_argument("--duration", type=float, help="exit after this many seconds")
    p.set_defaults(func=run)


def run(args):
    from ..core.errors import InputError
    from ..hardware.sim.camera import SensorSpec
    from ..hardware.sim.server import RigSimulator
    try:
        w, h = (int(x) for x in args.frame.lower().split("x"))
        sensor = SensorSpec(width=w, height=h)
        mount = tuple(float(x) for x in args.mount_error.split(","))
        if len(mount) != 3:
            raise ValueError("three numbers")
    except ValueError as exc:
        raise InputError("--frame / --mount-error", "WxH with even sides (at least 8x8) / DX,DY,DEG",
                         f"{args.frame!r}, {args.mount_error!r} ({exc})") from None
    sim = RigSimulator(args.rig, material=args.material, size=args.size, seed=args.seed, sensor=sensor,
                       time_scale=args.time_scale, faults=args.faults, transport="pty" if args.pty else "socket",
                       renderer=args.renderer, mount_error=mount)
    if args.port_base:
        sim.ports = {name: args.port_base + i for i, name in enumerate(sim.devices)}
    sim.start()
    print(json.dumps(sim.info()), flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    if args.watch_stdin:
        def watch():
            try:
                while sys.stdin.buffer.read(1):
                    pass
            except Exception:
                pass
            stop.set()
        threading.Thread(target=watch, daemon=True).start()
    t_end = time.monotonic() + args.duration if args.duration else None
    try:
        while not stop.is_set():
            if t_end is not None and time.monotonic() > t_end:
                break
            stop.wait(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        sim.stop()
    return None
