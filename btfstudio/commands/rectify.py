"""``btfstudio rectify SESSION --size N --out DATASET``: raw capture frames -> rectified BTF dataset."""
from __future__ import annotations

import sys
from pathlib import Path


def register(sub):
    from ..cli import add_json_flag
    p = sub.add_parser("rectify", help="rectify a capture session's raw frames into a BTF dataset")
    p.add_argument("session", help="capture session folder (journal.jsonl + frames/)")
    p.add_argument("--out", required=True, help="dataset folder to create or continue")
    p.add_argument("--size", type=int, default=256, help="rectified image side in px (default 256)")
    p.add_argument("--method", choices=("auto", "markers", "hough"), default="auto",
                   help="holder detection: ArUco markers, the thesis' Hough lines, or markers then Hough")
    p.add_argument("--refine", choices=("lines", "subpix", "none"), default="lines",
                   help="marker corner refinement (edge-line fits are the most accurate)")
    p.add_argument("--min-markers", type=int, default=4)
    p.add_argument("--max-residual", type=float, default=1.0, help="flag frames above this RMSE (raw px)")
    p.add_argument("--max-blur", type=float, default=3.0, help="flag frames above this edge blur sigma (px)")
    p.add_argument("--max-saturated", type=float, default=0.01, help="flag above this clipped fraction")
    p.add_argument("--min-signal", type=float, default=0.02, help="flag frames darker than this (99.9th pct)")
    p.add_argument("--supersample", type=int, default=0, help="warp supersampling (0 = automatic, area-correct)")
    p.add_argument("--detect-max-side", type=int, default=2400, help="detect on a copy at most this large")
    p.add_argument("--demosaic", choices=("bilinear", "half"), default="bilinear")
    p.add_argument("--colour", choices=("raw", "wb"), default="raw", help="camera raw RGB or white-balanced")
    p.add_argument("--flat", help="flat-field frame (uniform target) to divide by")
    p.add_argument("--dark", help="dark frame to subtract")
    p.add_argument("--no-exposure-normalise", action="store_true",
                   help="keep raw fractions of the white level (do not divide by exposure x gain)")
    p.add_argument("--views", help="view sampling name (default: from the session)")
    p.add_argument("--lights", help="light sampling name (default: from the session)")
    p.add_argument("--dtype", choices=("float32", "float16"), default="float32")
    p.add_argument("--material", default="")
    p.add_argument("--follow", type=float, default=0.0,
                   help="keep rectifying new frames of a running capture until none came for this many s")
    p.add_argument("--lens", default="session",
                   help="lens distortion undone before the homography: a rig TOML with a [lens] table "
                        "(btfstudio calibrate lens), 'session' (default: the session's rig.toml [lens], if any) "
                        "or 'none'")
    p.add_argument("--quiet", action="store_true")
    from .batch import add_scheduler_flag
    add_scheduler_flag(p)
    add_json_flag(p)
    p.set_defaults(func=run)


def open_session_any(path):
    """The capture engine's Session when the hardware package provides it, else the folder itself."""
    try:
        from ..hardware.capture import open_session
    except ImportError:
        return Path(path)
    try:
        return open_session(path)
    except Exception:
        return Path(path)


def run(args):
    from ..core.geometry import sampling
    from ..core.progress import terminal_progress
    from ..core.rectify.frame import RectifyParams
    from ..core.rectify.batch import rectify_session

    params = RectifyParams(size=args.size, method=args.method, refine=args.refine, min_markers=args.min_markers,
                           max_residual_px=args.max_residual, max_blur_px=args.max_blur,
                           max_saturated_fraction=args.max_saturated, min_signal=args.min_signal,
                           supersample=args.supersample, detect_max_side=args.detect_max_side).check()
    kw = {}
    if args.views:
        kw["views"] = sampling(args.views)
    if args.lights:
        kw["lights"] = sampling(args.lights)
    if args.scheduler:
        return _rectify_on_cluster(args, params)
    session = open_session_any(args.session)
    res = rectify_session(session, args.out, params=params, flat=args.flat, dark=args.dark,
                          normalise_exposure=not args.no_exposure_normalise, demosaic=args.demosaic,
                          colour=args.colour, dtype=args.dtype, material=args.material, follow=args.follow,
                          progress=terminal_progress("rectify", quiet=args.quiet or args.json),
                          lens=None if args.lens == "none" else args.lens, **kw)
    if not args.json:
        print(f"rectified {res['written']}/{res['planned_slots']} slots into {res['dataset']} "
              f"({res['processed']} processed, {res['skipped']} unchanged, {len(res['flagged'])} flagged)",
              file=sys.stderr)
        for f in res["flagged"][:50]:
            print(f"  flagged frame {f.get('index')} {f.get('file')}: {', '.join(f.get('flags') or [])}",
                  file=sys.stderr)
    return res


def _rectify_on_cluster(args, params):
    """``--scheduler``: rectification as batch tasks (a plan task, one task per --frames-per-task frames,
    a finishing task); the same dataset as without the flag."""
    from ..core.errors import InputError
    from .batch import run_single_stage
    if args.follow:
        raise InputError("--follow", "no --follow with --scheduler (a batch rectifies the frames there are)",
                         repr(args.follow))
    out = Path(args.out).resolve()
    opts = dict(params.to_dict())
    opts.update(flat=args.flat, dark=args.dark, normalise_exposure=not args.no_exposure_normalise,
                demosaic=args.demosaic, colour=args.colour, dtype=args.dtype, material=args.material,
                views=args.views, lights=args.lights, lens=args.lens)
    opts = {k: v for k, v in opts.items() if v is not None}
    work = out.parent / f".{out.name}.batch"
    source = {"name": out.stem, "session": str(Path(args.session).resolve()), "out": str(out)}
    report, part = run_single_stage(source, "source", {}, args.scheduler, work, result="finish",
                                    source_options={"rectify": opts}, quiet=args.quiet or args.json)
    res = dict(part, dataset=str(out), scheduler=report["scheduler"], workers=report["workers"],
               tasks=report["tasks"], seconds=report["seconds"])
    if not args.json:
        print(f"rectified {res['written']}/{res['planned_slots']} slots into {out} ({res['processed']} processed, "
              f"{res['flagged']} flagged) on {res['scheduler']}", file=sys.stderr)
    return res
